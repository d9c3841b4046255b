"""Loop closing, in one place: candidate -> geometric verification -> graph gate -> expansion and
merge confirmation -> segment merge -> after-correction hooks.

`LoopCloser.on_keyframe(kf)` runs it for each new keyframe (already in the pose graph):
1. candidates: the bag-of-words detector (frontend/loops.py `LoopDetector.process`) proposes
   earlier keyframes; keyframes added to other map segments (merged since or not) may be
   candidates although recent;
2. geometric verification, in the detector (`verify_loop`): a `LoopConstraint` or a reason;
   `refine` (dense.refine_loops) then aligns the two keyframes densely from its pose: the gate
   sees the aligned pose, and once the loop is accepted the alignment enters as an edge too;
3. the graph gate (backend/graph.py `PoseGraph.add_loop`): innovation and trial optimisation, or,
   for a loop between two map segments, a held merge proposal;
4. expansion: when the previous keyframe closed a loop to m and this one's candidates did not,
   this keyframe is verified against m's neighbours (`loops.expand_neighbours`), nearest first,
   until one is accepted (a revisit goes on where the last loop left it), by descriptors and, where
   they fail on every neighbour, by projection from the pose the graph gives it; backward expansion:
   when this keyframe closed a loop and the one before closed none (a revisit's first keyframe,
   often turned too far for descriptor matching), that one is verified against m's neighbours by
   projection from the pose the graph now gives it (`loops.expand_backward`), and so on back;
   merge confirmation: a loop held between two segments waits for a second one; the neighbours
   of its two keyframes are verified against each other (`relocalisation.merge_neighbours`), and
   while it is pending every new keyframe of the query's segment is tried against the match's
   neighbours;
5. segment merge: the graph moves the newer segment onto the older one when a second loop agrees;
6. after every accepted loop (the graph moved): map reuse re-reads the poses
   (frontend/reuse.py `invalidate`) and the after-correction hooks run (the semantics stage's
   re-anchoring, `SemanticStage.on_optimised`).

Every verified candidate leaves a `LoopRecord` (slam/pipeline/records.py) in `records`, in the
order verified; loops.csv and report.json's "loops" section are written from them.

The closer needs only the detector's and the graph's methods (duck-typed), so tests drive it
with a real `LoopDetector` and `PoseGraph` and no run.
"""

from __future__ import annotations

from contextlib import nullcontext
from typing import Callable, Sequence

import numpy as np

from slam.config import LoopsConfig, RelocalisationConfig
from slam.pipeline.records import LoopRecord, LoopSource
from slam.se3 import relative
from slam.types import LoopConstraint, OdometryEdge

# an after-correction hook: (stage its time is counted under, callable run after the graph moved)
CorrectionHook = tuple[str, Callable[[], None]]


class LoopCloser:
    """Owns loop closing for a run (module docstring). `clock`, when given, is a
    `slam.pipeline.clock.StageClock`: the closer's work is timed under "loops" (detection and
    verification) and "backend" (the graph), each hook under its own stage."""

    def __init__(
        self, detector, graph, loops: LoopsConfig, relocalisation: RelocalisationConfig, *,
        reuse=None, after_correction: Sequence[CorrectionHook] = (), on_decided: Callable[[LoopRecord, float], None] | None = None,
        clock=None, records: list[LoopRecord] | None = None,
        refine: Callable[[LoopConstraint], tuple[LoopConstraint, OdometryEdge | None]] | None = None,
    ) -> None:
        self.detector = detector
        self.graph = graph
        self.loops = loops
        self.relocalisation = relocalisation
        self.reuse = reuse
        self.after_correction = list(after_correction)
        self.on_decided = on_decided  # called for each verified candidate with the graph's decision (rerun)
        self.clock = clock
        # a verified loop -> the constraint the graph's gate sees and an edge to add once it is
        # accepted (dense.refine_loops: frontend.dense.refined_loop)
        self.refine = refine
        # (query, match) -> (its refine edge, the loop factor's measurement as an edge match -> query), while held
        self._loop_edges: dict[tuple[int, int], tuple[OdometryEdge, OdometryEdge]] = {}
        self.loop_edges = 0  # refine edges added to the graph
        self._refined: list[tuple[OdometryEdge, OdometryEdge]] = []  # those pairs of accepted loops (`take_refined`)
        self.records: list[LoopRecord] = [] if records is None else records  # appended to, in the order verified
        self.geometric_failures: dict[str, int] = {}  # by verification reason
        self.partner: dict[int, int] = {}  # query keyframe -> match keyframe of its last accepted loop

    # --- the steps -----------------------------------------------------------------------------

    def on_keyframe(self, kf, stamp_s: float) -> list[LoopRecord]:
        """Close loops for `kf` (a frontend Keyframe already in the graph); `stamp_s` is the
        stamp of the frame under way (for the recording). Returns the records it added."""
        first = len(self.records)
        closed_before = set(self.partner)
        graph = self.graph
        with self._stage("loops"):
            verifications = self.detector.process(kf, self._untied(kf.kf_id))
            if self.reuse is not None:  # map reuse searches the same keyframe store
                self.reuse.add(kf.kf_id)
        for v in verifications:
            decision = self.offer(v, stamp_s)
            if decision is not None and decision.merge_pending:
                self.confirm_merge(decision, stamp_s)
        if kf.kf_id not in self.partner:
            self.expand(kf.kf_id, stamp_s, {v.candidate.match_kf for v in verifications})
        # backward from every keyframe that closed its first loop here: the previous keyframe's
        # loop (verified with this one's query) too, else the one before it is never tried
        for q in sorted(set(self.partner) - closed_before | {kf.kf_id}):
            self.expand_backward(q, stamp_s)
        for held in graph.pending_merge_loops():
            segment = graph.segment_of(kf.kf_id)
            if held.query_kf != kf.kf_id and graph.segment_of(held.query_kf) == segment != graph.segment_of(held.match_kf):
                self.confirm_merge(held, stamp_s, [kf.kf_id])
        return self.records[first:]

    def _untied(self, kf_id: int) -> frozenset[int]:
        """The keyframes that may be candidates of `kf_id` although recent: those added to another
        map segment than its own, merged since or not (no odometry ties them to it, so a loop to
        one of them is news even a second later: a kidnap's new segment meets the keyframes just
        before the jump)."""
        graph = self.graph
        if graph.num_segments == 1 and not graph.merges:
            return frozenset()
        origin = graph.origin_segment_of(kf_id)
        return frozenset(k for k in graph.keyframe_ids if graph.origin_segment_of(k) != origin)

    def offer(self, v, stamp_s: float, source: LoopSource = LoopSource.BOW, hooks: bool = True):
        """Record a verification and offer its constraint to the graph; the graph's decision
        (None when geometry failed). An accepted loop runs the after-correction hooks (unless
        `hooks` is False: the caller runs them once after several); one that merged two segments
        first ties their seam (`link_seam`)."""
        record = self._record(v, source)
        self.records.append(record)
        if v.constraint is None:
            self.geometric_failures[v.reason] = self.geometric_failures.get(v.reason, 0) + 1
            return None
        graph, c = self.graph, v.constraint
        edge = None
        if self.refine is not None:
            with self._stage("dense"):
                c, edge = self.refine(c)
        seg_q, seg_m = graph.segment_of(c.query_kf), graph.segment_of(c.match_kf)
        before = graph.segments() if seg_q != seg_m else None
        with self._stage("backend"):
            decision = graph.add_loop(c)
        record.decision, record.accepted, record.reason = decision, bool(decision.accepted), decision.reason
        if edge is not None and (decision.accepted or decision.merge_pending):
            self._loop_edges[(c.query_kf, c.match_kf)] = (edge, OdometryEdge(c.match_kf, c.query_kf, c.T_match_query, c.sigmas))
        if decision.merge_pending:
            record.merge_pending = True
        if decision.accepted:
            self._add_loop_edges([(c.query_kf, c.match_kf), decision.confirms])
            self.partner[c.query_kf] = c.match_kf
            if before is not None:  # the two segments are one now
                self.link_seam(before[seg_q], before[seg_m], stamp_s)
            if hooks:
                self.graph_moved()
        if decision.confirms is not None:  # the held loop between the two segments is accepted with this one
            c = v.constraint
            for held in self.records:
                if (held.query_kf, held.match_kf) == decision.confirms and held.merge_pending:
                    held.confirm(f"{decision.reason} (confirmed by the loop {c.query_kf}->{c.match_kf})")
        if self.on_decided is not None:
            self.on_decided(record, stamp_s)
        return decision

    def verify_and_offer(
        self, query_kf: int, match_kf: int, stamp_s: float, source: LoopSource, by_projection: bool = False, hooks: bool = True
    ) -> bool:
        """Verify two keyframes directly (no bag-of-words candidate; `by_projection`: matched by
        projection from the graph's relative pose of the two) and offer the result to the graph;
        whether it was accepted."""
        with self._stage("loops"):
            T_pred = None
            if by_projection:  # from where the graph puts the query
                T_pred = relative(self.graph.pose(match_kf), self.graph.pose(query_kf))
            v = self.detector.verify_pair(query_kf, match_kf, T_pred)
        d = self.offer(v, stamp_s, source, hooks)
        return d is not None and d.accepted

    def expand(self, kf_id: int, stamp_s: float, tried: set[int]) -> None:
        """The keyframe before `kf_id` closed a loop to m and `kf_id`'s own candidates did not:
        verify it against m's neighbours (none tried already) until one is accepted."""
        prev = kf_id - 1
        if prev in self.partner and self.graph.has_keyframe(prev):
            self._expand_to(kf_id, prev, stamp_s, LoopSource.EXPANSION, tried)

    def expand_backward(self, kf_id: int, stamp_s: float) -> None:
        """`kf_id` closed a loop to m and the keyframe before it closed none: verify that one
        against m's neighbours by projection from the pose the graph now gives it, until one is
        accepted; then on back along the revisit while they pass (`loops.expand_backward`)."""
        q = kf_id
        while self.loops.expand_backward and q in self.partner and q - 1 not in self.partner and self.graph.has_keyframe(q - 1):
            if not self._expand_to(q - 1, q, stamp_s, LoopSource.BACKWARD):
                return
            q -= 1

    def _expand_to(self, query_kf: int, closed_kf: int, stamp_s: float, source: LoopSource, tried: set[int] = frozenset()) -> bool:
        """Verify `query_kf` against the neighbours of the match m of `closed_kf`'s accepted loop
        (`loops.expand_neighbours` each side, nearest first, none in `tried`, old enough), all
        three in one segment, offering them until one is accepted; whether one was."""
        n, graph = self.loops.expand_neighbours, self.graph
        m, segment = self.partner[closed_kf], graph.segment_of(query_kf)
        if n <= 0 or graph.segment_of(closed_kf) != segment or graph.segment_of(m) != segment:
            return False
        stamp = self._stamp_s
        near = [
            k for k in graph.keyframe_ids
            if abs(k - m) <= n and k not in tried and k != query_kf and graph.segment_of(k) == segment
            and (stamp(query_kf) - stamp(k) >= self.loops.exclude_recent_s or graph.origin_segment_of(k) != graph.origin_segment_of(query_kf))
        ]
        near.sort(key=lambda k: abs(k - m))
        if source != LoopSource.BACKWARD and any(self.verify_and_offer(query_kf, k, stamp_s, source) for k in near):
            return True
        # backward: by projection only; forward: by projection where descriptors failed on every
        # neighbour (the loop of the keyframe before already corrected this one's pose)
        return source in (LoopSource.BACKWARD, LoopSource.EXPANSION) and any(
            self.verify_and_offer(query_kf, k, stamp_s, source, by_projection=True) for k in near)

    def confirm_merge(self, held, stamp_s: float, query_kfs: list[int] | None = None) -> None:
        """A loop between two map segments waits for a second one: verify the neighbours of
        its two keyframes against each other (`relocalisation.merge_neighbours` on each side,
        within each one's segment) and offer those that pass, until the merge is accepted.
        `query_kfs` replaces the query's neighbours (a new keyframe of the query's segment: while
        the merge is pending each one is tried against the match's neighbours too, since the
        bag of words may rank look-alike places above them)."""
        n, graph = self.relocalisation.merge_neighbours, self.graph
        q, m = held.query_kf, held.match_kf
        ids = graph.keyframe_ids
        if query_kfs is None:
            near_q = [k for k in ids if 0 < abs(k - q) <= n and graph.segment_of(k) == graph.segment_of(q)]
        else:
            near_q = query_kfs
        near_m = [k for k in ids if abs(k - m) <= n and graph.segment_of(k) == graph.segment_of(m)]
        for q2 in sorted(near_q, key=lambda k: abs(k - q)):
            for m2 in sorted(near_m, key=lambda k: abs(k - m)):
                if graph.segment_of(q2) == graph.segment_of(m2):
                    return  # merged meanwhile
                if self.verify_and_offer(q2, m2, stamp_s, LoopSource.MERGE):
                    return

    def link_seam(self, kfs_a: Sequence[int], kfs_b: Sequence[int], stamp_s: float) -> int:
        """Two segments (keyframes `kfs_a`, `kfs_b`) have just merged through two loops: tie
        them where else they meet, so that the merged one is not placed by those two alone.
        Pairs of one keyframe of each that the merged poses put within `loops.max_translation_m`
        and `max_rotation_deg`, and no edge joins yet, are verified by projection, nearest first
        (distance in m + angle in deg / 100), each keyframe in one loop at most, until
        `relocalisation.merge_seam_links` are accepted (through the graph's gate like any loop)
        or 4x that many were tried. The after-correction hooks are left to the caller. Returns
        the loops accepted."""
        n, graph, lc = self.relocalisation.merge_seam_links, self.graph, self.loops
        if n <= 0 or not len(kfs_a) or not len(kfs_b):
            return 0
        a, b = np.asarray(kfs_a), np.asarray(kfs_b)
        Ta = np.stack([graph.pose(k) for k in a])
        Tb = np.stack([graph.pose(k) for k in b])
        dist_m = np.linalg.norm(Ta[:, None, :3, 3] - Tb[None, :, :3, 3], axis=2)
        # relative rotation angle from the trace of Ra^T Rb
        cos = (np.einsum("ikl,jkl->ij", Ta[:, :3, :3], Tb[:, :3, :3]) - 1.0) / 2.0
        angle_deg = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
        near = (dist_m <= lc.max_translation_m) & (angle_deg <= lc.max_rotation_deg)
        order = sorted(zip(*np.nonzero(near)), key=lambda ij: dist_m[ij] + angle_deg[ij] / 100.0)
        used: set[int] = set()
        accepted = tried = 0
        for i, j in order:
            ka, kb = int(a[i]), int(b[j])
            if ka in used or kb in used or graph.has_edge(min(ka, kb), max(ka, kb)):
                continue
            if accepted >= n or tried >= 4 * n:
                break
            tried += 1
            if self.verify_and_offer(max(ka, kb), min(ka, kb), stamp_s, LoopSource.SEAM, by_projection=True, hooks=False):
                used.update((ka, kb))
                accepted += 1
        return accepted

    # --- what it did -----------------------------------------------------------------------------

    @property
    def accepted(self) -> int:
        return self.graph.num_loops_accepted

    @property
    def rejected(self) -> int:
        return self.graph.num_loops_rejected

    def report(self) -> dict:
        """report.json's "loops" section."""
        verified = [r for r in self.records if r.verified]
        return {
            "queries": self.detector.queries,
            "candidates_verified": self.detector.candidates,
            "geometric_failures": self.geometric_failures,
            "verified": len(verified),
            "accepted": self.graph.num_loops_accepted,
            "rejected": self.graph.num_loops_rejected,
            "decisions": [r.decision_entry() for r in verified],
            "candidates": [r.candidate_entry() for r in self.records],
        }

    # --- helpers ---------------------------------------------------------------------------------

    def _add_loop_edges(self, pairs) -> None:
        """The refine edges of accepted loops (query, match), into the graph (segments merged)."""
        refined = [self._loop_edges.pop(p) for p in pairs if p is not None and p in self._loop_edges]
        if refined:
            with self._stage("backend"):
                self.loop_edges += self.graph.add_edges([edge for edge, _ in refined])
            self._refined += refined

    def take_refined(self, kf_ids: set[int]) -> list[tuple[OdometryEdge, OdometryEdge]]:
        """The accepted refined loops touching keyframes `kf_ids`, as (refine edge, loop factor's
        measurement) pairs, no longer this closer's (slam/pipeline/doubt.py takes them out of the graph)."""
        touches = [int(e.from_kf) in kf_ids or int(e.to_kf) in kf_ids for e, _ in self._refined]
        taken = [r for r, t in zip(self._refined, touches) if t]
        self._refined = [r for r, t in zip(self._refined, touches) if not t]
        return taken

    def graph_moved(self) -> None:
        """After the graph moved (an accepted loop, or a withdrawal: slam/pipeline/doubt.py): map
        reuse re-reads the poses and the after-correction hooks run."""
        if self.reuse is not None:
            self.reuse.invalidate()
        for stage, hook in self.after_correction:
            with self._stage(stage):
                hook()

    def _record(self, v, source: LoopSource) -> LoopRecord:
        q, m = v.candidate.query_kf, v.candidate.match_kf
        kq, km = self.detector.keyframe(q), self.detector.keyframe(m)
        return LoopRecord(q, m, kq.frame_index, km.frame_index, kq.stamp_s, km.stamp_s,
                          v.candidate.score, int(v.inliers), v.reason, source)

    def _stamp_s(self, kf_id: int) -> float:
        return self.detector.keyframe(kf_id).stamp_s

    def _stage(self, name: str):
        return nullcontext() if self.clock is None else self.clock(name)
