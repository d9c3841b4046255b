"""Map segments of the pose graph: held merge proposals, confirmed merges.

Map segments: when tracking is lost and relocalisation fails, the pipeline starts a new segment
(`add_keyframe(..., new_segment=True)`): a keyframe with its own prior and no edge to the rest, a
new connected part of the graph. A loop between two segments cannot be gated against odometry
(nothing links them yet, any single loop fits), so it is held as a merge proposal: the alignment
it implies (the transform that carries the newer segment into the older one's frame) must be
confirmed by a second loop between the same two segments, from another query keyframe, within
`merge_agreement_m` / `merge_agreement_deg`. Then the newer segment's poses and landmarks are
moved by that alignment, its prior is removed, both loops enter as robust factors, and the graph
is optimised as one (each loop's residual afterwards must still pass the gate). A proposal that
disagrees with the held one replaces it. A segment started with `lost_from` / `max_offset_m`
(where tracking was lost, how far the camera can have gone since) is merged only when the
alignment puts its first keyframe within that distance. Covisibility edges and landmark
observations never join two unjoined segments.
"""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from backend.factors import loop_factors, pose3
from backend.loop_gate import LoopDecision, LoopVerdict
from slam.se3 import invert, rotation_angle_rad
from slam.types import LoopConstraint


class Segments:
    """The map-segment part of `backend.graph.PoseGraph` (its state lives there)."""

    def _merge_segments(self, loop: LoopConstraint) -> LoopDecision:
        """A loop between two map segments (module docstring): hold it, or confirm a held one
        and optimise the two segments as one."""
        q, m = int(loop.query_kf), int(loop.match_kf)
        c = self.config
        seg_q, seg_m = self._segment[q], self._segment[m]
        keep, move = min(seg_q, seg_m), max(seg_q, seg_m)  # the older segment keeps its frame
        # T_keep_move: the pose of a `move`-segment keyframe in the `keep` segment's frame is T_keep_move @ T
        T_mq = np.asarray(loop.T_match_query, np.float64)
        T_q, T_m = self.pose(q), self.pose(m)
        if seg_q == move:
            T_keep_move = T_m @ T_mq @ invert(T_q)
        else:
            T_keep_move = T_q @ invert(T_mq) @ invert(T_m)
        pair = frozenset((keep, move))
        held = self._merge_pending.get(pair)

        def pending(verdict: LoopVerdict, reason: str) -> LoopDecision:
            self._merge_pending[pair] = (loop, T_keep_move)
            self._loops_rejected += 1
            return LoopDecision(False, reason, q, m, gate_chi2=self._gate_chi2, merge_pending=True, verdict=verdict)

        if held is None or int(held[0].query_kf) == q:
            return pending(LoopVerdict.MERGE_PENDING, f"merge of segments {keep} and {move} pending: awaiting a second loop to confirm it")
        # agreement of the two alignments, measured where it matters: at this loop's keyframe of the moved segment
        anchor = T_q if seg_q == move else T_m
        diff = invert(held[1] @ anchor) @ (T_keep_move @ anchor)
        dist_m = float(np.linalg.norm(diff[:3, 3]))
        angle_deg = float(np.degrees(rotation_angle_rad(diff)))
        if dist_m > c.merge_agreement_m or angle_deg > c.merge_agreement_deg:
            return pending(
                LoopVerdict.MERGE_DISAGREES,
                f"merge of segments {keep} and {move}: disagrees with the held loop by {dist_m:.2f} m, "
                f"{angle_deg:.1f} deg; holding this one instead"
            )
        # the camera cannot have gone farther while lost than the segment's bound
        anchor = self._segment_anchor.get(move)
        if anchor is not None and self._segment.get(anchor[0]) == keep:
            expected = self.pose(anchor[0]) @ anchor[1]
            aligned = T_keep_move @ self.pose(move)
            offset_m = float(np.linalg.norm(aligned[:3, 3] - expected[:3, 3]))
            if offset_m > anchor[2]:
                self._merge_pending.pop(pair, None)
                self._loops_rejected += 1
                return LoopDecision(
                    False, f"merge of segments {keep} and {move} would put segment {move}'s start {offset_m:.2f} m from "
                    f"where tracking was lost, over the {anchor[2]:.2f} m the camera can have moved", q, m,
                    gate_chi2=self._gate_chi2, verdict=LoopVerdict.MERGE_TOO_FAR,
                )
        # confirmed: move the segment, drop its prior, add both loops, optimise as one
        first = held[0]
        values = gtsam.Values()
        moved = [k for k in self._kf_ids if self._segment[k] == move]
        for k in self._kf_ids:
            T = self.pose(k)
            values.insert(X(k), pose3(T_keep_move @ T if k in moved else T))
        moved_set = set(moved)
        # every landmark variable of the graph: the reported ones and those merged away into
        # them (`merge_landmarks` ties them; their variables and factors stay)
        for lm in self._lm_variables():
            p = np.asarray(self._estimate.atPoint3(L(lm)), np.float64)
            if self._lm_segment.get(lm) == move:
                p = T_keep_move[:3, :3] @ p + T_keep_move[:3, 3]
            values.insert(L(lm), p)
        graph = gtsam.NonlinearFactorGraph()
        drop = self._segment_prior[move]
        index_map: dict[int, int] = {}
        for i in range(self._graph.size()):
            if i == drop:
                continue
            index_map[i] = graph.size()
            graph.push_back(self._graph.at(i))
        both = [(lp, *loop_factors(lp, c)) for lp in (first, loop)]  # (loop, measured, sigmas, check, robust)
        for *_, robust in both:
            graph.add(robust)
        lm_params = gtsam.LevenbergMarquardtParams()
        lm_params.setMaxIterations(c.loop_check_max_iterations)
        result = gtsam.LevenbergMarquardtOptimizer(graph, values, lm_params).optimize()
        worst = max(2.0 * check.error(result) for *_, check, _r in both)
        if not worst <= self._gate_chi2:
            self._merge_pending.pop(pair, None)
            self._loops_rejected += 1
            return LoopDecision(
                False, f"merge of segments {keep} and {move}: loop residual chi2 {worst:.1f} over gate "
                f"{self._gate_chi2:.1f} after optimisation", q, m, residual_chi2=worst, gate_chi2=self._gate_chi2,
                verdict=LoopVerdict.MERGE_RESIDUAL,
            )
        self._segment_prior = {s: index_map[i] for s, i in self._segment_prior.items() if s != move}
        for k in moved_set:
            self._segment[k] = keep
        for lm, s in list(self._lm_segment.items()):
            if s == move:
                self._lm_segment[lm] = keep
        self._reseed(graph, result, c.loop_update_iterations - 1)
        for lp, meas, s_lp, *_ in both:
            self._edges.append((int(lp.match_kf), int(lp.query_kf), meas, s_lp))
        self._merge_pending = {p: v for p, v in self._merge_pending.items() if move not in p}
        self._loops_rejected -= 1  # the held loop, counted as rejected while pending, is accepted now
        self._loops_accepted += 2
        self._merges.append({"kept_segment": keep, "merged_segment": move, "keyframes_moved": len(moved),
                             "loops": [[int(first.query_kf), int(first.match_kf)], [q, m]],
                             "alignment_disagreement_m": round(dist_m, 4), "alignment_disagreement_deg": round(angle_deg, 3)})
        return LoopDecision(
            True, f"segments {keep} and {move} merged", q, m, residual_chi2=worst, gate_chi2=self._gate_chi2,
            confirms=(int(first.query_kf), int(first.match_kf)), verdict=LoopVerdict.MERGED,
        )

    def segment_of(self, kf_id: int) -> int:
        """The map segment of keyframe `kf_id`, named by its first keyframe's id."""
        return self._segment[int(kf_id)]

    def origin_segment_of(self, kf_id: int) -> int:
        """The map segment keyframe `kf_id` was added to (its odometry chain), which a merge
        leaves as it was: two keyframes of different origins are tied by no odometry."""
        return self._origin_segment[int(kf_id)]

    def pending_merge_loops(self) -> list[LoopConstraint]:
        """The loops held between two map segments, each awaiting a second loop that agrees."""
        return [loop for loop, _ in self._merge_pending.values()]

    @property
    def num_segments(self) -> int:
        """Map segments (connected parts of the graph): one prior each."""
        return len(self._segment_prior)

    def segments(self) -> dict[int, list[int]]:
        """Keyframe ids of every map segment (a connected part of the graph), by segment id."""
        out: dict[int, list[int]] = {}
        for k in self._kf_ids:
            out.setdefault(self._segment[k], []).append(k)
        return out

    @property
    def merges(self) -> list[dict]:
        """Segment merges so far: kept and merged segment, keyframes moved, the two loops."""
        return [dict(m) for m in self._merges]
