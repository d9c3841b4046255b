"""Dense edges taken out again, and keyframes re-paired, when a colour-depth delay's start or end is seen late.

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
covisibility edges and the loops that were not refined stay. Nothing is withdrawn where the
resync's geometry already placed a carried lag's end among those frames (frames that kept their
own depth: `DepthResync.kept_since`), nor on clean input, where no delay is seen.

Where the change happened is told by the depth stream itself (`UnseenStretch`): on each frame
without evidence, the agreement of its depth with the last frame's, carried by the motion prior
(`VisualOdometry.prior_depth_agreement`), is 0.99-0.998 while the lag stays what it is, whatever
it is, and falls on the one frame where the stream jumps by the lag's change (on the walk above,
0.93 at frame 180 against a median of 0.997; on the default walk with `desync:2@66-130`, 0.74 at
frame 66 against 0.99). The frame that falls `desync_onset_drop` under the stretch's median is the
change (`onset_frame`); a change of one frame's motion seldom falls that far (0.996 there), and
then the change is put where the depth changed least: the frame at which the last frame's own
depth agrees at least as well as the frame's (none: the change stays unplaced). With the change placed:
- the keyframes made before it keep their dense edges (their depth was paired right);
- the later ones are withdrawn and re-paired: each keyframe made on a frame without evidence
  kept its colour and the depths delivered with its frame and the `max_lag` frames before (at the
  dense aligner's scale, the newest `desync_stash_keyframes`), and is given the one the new lag names,
  delivered `lag` frames before it. It is aligned again, from the graph's pose, with the newest
  keyframe before it whose depth is believed (a dense edge), and stays a dense neighbour and loop
  partner with that depth;
- a keyframe within the lag of the jump, whose own instant's depth was never delivered, is
  aligned photometrically (Open3D's colour term) with the believed keyframes on either side,
  their depth warping their pixels into it (its own nearest depth, the first delivered after the
  jump, only pairs pixels). On the walk above: keyframe 181 (depth of frame 183) is aligned so,
  keyframes 192 and 197 are re-paired, those of frames 158-170 keep their edges; ATE 0.53 -> 0.11 cm.
Their stored keypoints were lifted with the old depth, so the saved map still calls them doubted.
With the change unplaced every keyframe since the first frame without evidence loses its dense
edges.

A lag that rises where the view has evidence is seen as it happens, but the frames within the
rise from the frame where the stream jumped ahead never had depth of their own instant, and their
votes say anything (on the seed-1 house with `desync:3@120-180`, 2, 0, 0 on frames 120-122, so
frames 121 and 122 kept depth 3 frames ahead, trusted, and the keyframe made on frame 122 was
2.7 cm off). Once the risen lag is confirmed, the frame where the depth delivered with it agrees
least with the depth delivered with the frame before (`UnseenStretch.note_lag`) is where the
stream jumped; the keyframes made within the rise from it lose their dense edges, are doubted,
and are aligned photometrically with their neighbours, as a keyframe within the lag of an unseen
jump (`steps.doubt_jump_gap`). No jump shown: nothing is done.
"""

from __future__ import annotations

from collections import OrderedDict, deque

import numpy as np

from slam.config import InputChecksConfig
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


class UnseenStretch:
    """What re-pairing the keyframes of frames without lag evidence needs (module docstring):
    each such frame's depth agreement with the last frame's (`VisualOdometry.prior_depth_agreement`),
    and for each keyframe made there its colour and the depths delivered with its frame and the
    `desync_max_lag_frames` before (at the dense aligner's scale), the newest
    `desync_stash_keyframes`. Its records go after `forget_after` frames with evidence: twice
    `desync_unseen_change_frames`, within which slam.input_checks tells a change (counting frames
    a little differently)."""

    def __init__(self, config: InputChecksConfig) -> None:
        self.max_lag = int(config.desync_max_lag_frames)
        self.forget_after = 2 * int(config.desync_unseen_change_frames)
        self.onset_drop = float(config.desync_onset_drop)
        self.stash_keyframes = int(config.desync_stash_keyframes)
        self._agreement: deque[tuple[int, float, float]] = deque(maxlen=4096)  # (frame index, its depth's agreement, the last frame's)
        self._stash: OrderedDict[int, tuple[np.ndarray, dict[int, np.ndarray]]] = OrderedDict()  # kf_id -> (colour, depths)
        self._informative = 0  # frames with evidence since the last without
        self._lags: deque[tuple[int, int, bool, float]] = deque(maxlen=2 * self.max_lag + 6)  # (frame index, lag, scored, jump)

    def note_frame(self, index: int, agreement: tuple[float, float] | None) -> None:
        """A frame without evidence of its own and its depth's agreement with the last frame's,
        and that of the last frame's own depth (NaN: none measured), or (None) one with evidence:
        after `forget_after` of those nothing kept is needed."""
        if agreement is None:
            self._informative += 1
            if self._informative == self.forget_after:
                self._agreement.clear()
                self._stash.clear()
            return
        self._informative = 0
        self._agreement.append((int(index), float(agreement[0]), float(agreement[1])))

    def note_lag(self, index: int, lag: int, scored: bool, jump: float) -> tuple[int, int] | None:
        """A frame's lag (`FrameCheck.depth_lag_frames`, `depth_lag_scored`) and the agreement of
        the depth delivered with it with the depth delivered with the frame before (`jump`, NaN:
        not measured). When it confirms a lag L that rose, seen as it happened, from L0 (the lag
        L frames before the first frame of it, with evidence on every frame since), and the
        delivered depth jumped on one frame J among those (`desync_onset_drop` under the median of the
        frames kept): the frames (J, J + L - L0), the ones that had no depth of their own instant
        (their votes are anything: on the seed-1 house with desync:3@120-180, 2, 0, 0 on frames
        120-122 and 3 from 123), those up to this frame. Else None."""
        self._lags.append((int(index), int(lag), bool(scored), float(jump)))
        h = {i: (l, sc, j) for i, l, sc, j in self._lags}
        first = int(index) - 1
        if lag <= 0 or h.get(first, (None,))[0] != lag or h.get(first - 1, (lag,))[0] == lag:
            return None
        base = h.get(first - lag - 1)
        if base is None or base[0] >= lag:
            return None
        if not all(h.get(i, (0, False))[1] for i in range(first - lag - 1, first + 1)):
            return None  # frames without evidence among them: the unseen case's (`onset`)
        jumps = [(h[i][2], i) for i in range(first - lag - 1, int(index) + 1) if i in h and np.isfinite(h[i][2])]
        every = [j for _, _, _, j in self._lags if np.isfinite(j)]
        if not jumps or min(jumps)[0] > float(np.median(every)) - self.onset_drop:
            return None
        start = min(jumps)[1]
        return start, min(start + lag - base[0], int(index) + 1)

    def note_keyframe(self, kf_id: int, rgb: np.ndarray, depths: dict[int, np.ndarray]) -> None:
        """A keyframe made on a frame without evidence: its colour and the candidate depths
        (delivered with frame index -> depth, both at the dense aligner's scale)."""
        self._stash[int(kf_id)] = (rgb, dict(depths))
        while len(self._stash) > self.stash_keyframes:
            self._stash.popitem(last=False)

    def onset(self, from_frame: int, at_frame: int) -> int | None:
        """The frame among `from_frame` .. `at_frame` - 1 where the depth stream jumped (the delay
        began or ended there): the one whose depth agrees least with the frame before it, when
        that falls `desync_onset_drop` under the median of those frames. Else (a jump of one frame's
        motion does not show) the frame where the camera's depth changed least, when the last
        frame's own depth agrees at least as well as the frame's: a wrong pairing there costs
        least. None when neither."""
        seen = [(i, a, b) for i, a, b in self._agreement if from_frame <= i < at_frame and np.isfinite(a)]
        if len(seen) < 3:
            return None
        i, a, _ = min(seen, key=lambda x: x[1])
        if a <= float(np.median([x[1] for x in seen])) - self.onset_drop:
            return i
        still = [(a - b, i) for i, a, b in seen if np.isfinite(b)]
        return min(still)[1] if still and min(still)[0] <= 0.0 else None

    def repaired(self, kf_id: int, delivered_with: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Keyframe `kf_id`'s colour with the depth delivered with frame `delivered_with`
        (scaled), None when not kept."""
        entry = self._stash.get(int(kf_id))
        if entry is None or int(delivered_with) not in entry[1]:
            return None
        return entry[0], entry[1][int(delivered_with)]

