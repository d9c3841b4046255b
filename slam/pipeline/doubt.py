"""Dense edges taken out again when a colour-depth delay's start or end is seen late.

The input checks see a colour-depth delay only where the view has depth edges
(slam/input_checks.py). A delay that begins while the camera faces a wall goes unseen until the
view shows edges again; one that ends there has its lag carried on, and frames after its end are
given depth of another instant. The first frame with evidence then says where the change may have
happened (`FrameCheck.lag_unseen_from`: the first of the frames without evidence). The keyframes
made in between were taken as paired right: their depth was aligned densely (frontend/dense.py)
with their neighbours and in their loops, and those alignments entered the pose graph with sigmas
of a few millimetres. On the seed-1 house with `desync:2@180-240` (unseen on walls for frames
155-199), keyframe 181's depth is that of frame 183; its dense loop edges to keyframes 0 and
339-357 err by 14.8-16.4 cm and its dense keyframe edges by up to 15 cm, ATE 3.50 cm (clean 0.09).

`DenseWithdrawal` keeps the dense keyframe edges that entered the graph (each keyframe's odometry
edge that a dense alignment replaced, with the sparse edge it replaced; the extra dense keyframe
edges; the loop closer keeps its refined loops: `LoopCloser.take_refined`) and, on such a frame,
takes out those of the keyframes made since `lag_unseen_from` with the refined loops that touch
them (refine edge and loop factor; the odometry edges go back to their sparse estimates),
optimises the graph and makes the dense aligner forget those keyframes. Their
covisibility edges and the loops that were not refined stay. Which of those keyframes really had
depth of another instant is not told apart (a geometric test at the delay's start does not
separate: slam/pipeline/resync.py), so all of them lose their dense edges. Nothing is withdrawn
where the resync's geometry already placed a carried lag's end among those frames (frames that
kept their own depth: `DepthResync.kept_since`), nor on clean input, where no delay is seen.
"""

from __future__ import annotations

from slam.types import OdometryEdge


class DenseWithdrawal:
    """The dense edges in the graph, by keyframe, and their withdrawal (module docstring)."""

    def __init__(self) -> None:
        self._extra: list[OdometryEdge] = []  # dense keyframe edges with older keyframes
        self._odometry: dict[int, tuple[OdometryEdge, OdometryEdge]] = {}  # kf -> (dense odometry edge, the sparse one)
        self.withdrawn: list[dict] = []  # report.json depth_resync.withdrawn

    def note_keyframe(self, sparse: OdometryEdge | None, used: OdometryEdge | None, extra: list[OdometryEdge]) -> None:
        """A keyframe entered the graph with odometry edge `used` (the dense alignment's, when it
        replaced the `sparse` one) and the dense `extra` edges."""
        if used is not None and sparse is not None and used is not sparse:
            self._odometry[int(used.to_kf)] = (used, sparse)
        self._extra += extra

    def withdraw(self, graph, dense, kf_ids: set[int], refined: list[tuple[OdometryEdge, OdometryEdge]],
                 from_frame: int, at_frame: int) -> dict:
        """Take out the dense edges of keyframes `kf_ids` (those made from frame `from_frame` on)
        and the `refined` loops that touch them (LoopCloser.take_refined: each loop's refine edge
        and the loop factor measured by the refinement); the graph is optimised
        (backend.graph.PoseGraph.replace_edges) and `dense` forgets them. The entry it adds to
        `withdrawn` (its "keyframes": their ids)."""
        touches = lambda e: int(e.from_kf) in kf_ids or int(e.to_kf) in kf_ids  # noqa: E731
        extra = [e for e in self._extra if touches(e)]
        edges, loops = [e for e, _ in refined], [lp for _, lp in refined]
        odometry = [self._odometry.pop(k) for k in sorted(kf_ids) if k in self._odometry]
        old = extra + edges + loops + [d for d, _ in odometry]
        gone = {id(e) for e in graph.replace_edges(old, [s for _, s in odometry])} if old else set()
        self._extra = [e for e in self._extra if not touches(e)]
        dense.forget(kf_ids)
        count = lambda es: sum(id(e) in gone for e in es)  # noqa: E731
        entry = {"seen_at_frame": int(at_frame), "from_frame": int(from_frame), "keyframes": sorted(kf_ids),
                 "keyframe_edges": count(extra), "loop_edges": count(edges), "loops": count(loops),
                 "odometry_edges_restored": count([d for d, _ in odometry])}
        self.withdrawn.append(entry)
        return entry
