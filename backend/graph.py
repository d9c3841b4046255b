"""The keyframe pose graph: GTSAM iSAM2 over `X(i)` poses with odometry and gated robust loop factors.

Keys are `gtsam.symbol_shorthand.X(kf_id)` for keyframe poses, `L(lm_id)` (Point3, world
frame, m) for object landmarks and, after the final bundle adjustment (`bundle_adjust`), `P(t)`
(Point3, world frame, m) for the points of ORB tracks across keyframes. The first keyframe gets a tight prior, each later one a `BetweenFactorPose3` from the
previous keyframe (Gaussian, sigmas rotation rad first, then translation m, as GTSAM orders Pose3's
tangent). iSAM2 is updated once per keyframe.

A loop constraint is committed only when it is consistent with the graph (`add_loop`):
1. innovation gate: the residual of the loop measurement against the current estimate, weighted
   by the loop's covariance plus the graph's marginal covariance of the relative pose (iSAM2 joint
   marginal of the two keyframes), is a chi-square (6 dof) value that must stay under the
   `loop_gate_probability` quantile;
2. trial optimisation: on a copy of the graph plus the robust loop factor, Levenberg-Marquardt from
   the current estimate; the loop's own (non-robust) residual chi-square afterwards and twice the
   increase of the graph error (GTSAM's error is half the chi-square) must both stay under the same
   quantile. A robust kernel lets an outlier loop sit with a large residual instead of bending the
   graph, so check 2 also catches an outlier that check 1 missed.
Only then is the factor committed: iSAM2 is re-seeded from the trial optimum (a batch step, once
per accepted loop) and iterated. A loop whose own residual at the current estimate is already
under the gate skips both steps, since both would pass: the innovation (step 1) weights the same
residual by a larger covariance, so it is smaller; and as the estimate minimises the graph error,
adding the loop raises the optimum's error by at most half that residual and leaves the loop at
most that residual (step 2). It enters by an incremental iSAM2 update. That keeps the cost of the
many loops of a revisit (after its first one removed the drift) from growing with the graph: no
joint marginal (whose cost grows with the Bayes tree between the two keyframes), no trial copy.
The estimate itself is computed lazily: single poses from iSAM2 (`calculateEstimatePose3`), the
whole estimate only when asked for (`poses()`, cached until the next update). A rejected loop
never enters the graph, so the poses stay exactly as they were.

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

Object landmarks: each keyframe observation of landmark k is a `BearingRangeFactor3D` between
X(kf) and L(k): the bearing (Unit3) and range of the object's centroid in the keyframe's camera
frame. Its noise comes from the observation's camera-frame sigmas (x, y, z; depth noise grows
with range squared): the range sigma is the covariance along the bearing, the (isotropic)
bearing sigma the mean of the two across it divided by the range; the robust kernel
`landmark_robust_kernel` wraps it. A landmark enters iSAM2 with its first observation (from the
guess of `add_landmark`). `merge_landmarks(keep, drop)` ties two landmarks found to be one
object with a zero `BetweenFactorPoint3` (sigma `landmark_merge_sigma_m`); later observations
of `drop` go to `keep`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, P, X
from scipy.stats import chi2

from slam.config import BackendConfig, BundleConfig
from slam.trajectory import write_atomic
from slam.types import CameraIntrinsics, LoopConstraint, OdometryEdge, PointTracks

# baseline of the virtual stereo pair of the bundle adjustment's depth factors: any positive value
# gives the same information (its sigma scales with it); this keeps disparities in pixels, m
_VIRTUAL_BASELINE_M = 0.1


@dataclass(frozen=True)
class LoopDecision:
    """What `PoseGraph.add_loop` did with a loop constraint, and the numbers it decided on.
    Chi-square values are dimensionless (6 dof); NaN where the check did not run."""

    accepted: bool
    reason: str
    query_kf: int
    match_kf: int
    innovation_chi2: float = float("nan")  # residual vs current estimate, full covariance
    residual_chi2: float = float("nan")  # loop's own residual after the trial optimisation
    error_increase: float = float("nan")  # graph error after - before (GTSAM units: chi2 / 2)
    gate_chi2: float = float("nan")  # the bound all three were held to (error: 2x increase)
    # a loop between two map segments: held ("merge pending") until a second one confirms it;
    # when this loop confirmed a held one, that loop (query_kf, match_kf) was accepted too
    merge_pending: bool = False
    confirms: tuple[int, int] | None = None


@dataclass(frozen=True)
class LandmarkMeasurement:
    """One keyframe's observation of landmark `lm_id`: the object's centroid in the keyframe's
    camera frame (OpenCV optical, m) and its 1-sigma along camera x, y, z (m)."""

    lm_id: int
    p_cam_m: np.ndarray  # (3,)
    sigmas_m: np.ndarray  # (3,)


def _pose3(T: np.ndarray) -> gtsam.Pose3:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"a pose must be a finite 4x4 matrix, got shape {T.shape}")
    return gtsam.Pose3(gtsam.Rot3.ClosestTo(T[:3, :3]), T[:3, 3].copy())


def _chi2_at(factor, poses: dict[int, gtsam.Pose3]) -> float:
    """Chi-square of a Gaussian between factor at the keyframe poses given (by keyframe id):
    twice its GTSAM error."""
    values = gtsam.Values()
    for kf_id, pose in poses.items():
        values.insert(X(kf_id), pose)
    return float(2.0 * factor.error(values))


def _sigmas(sigmas: np.ndarray, what: str) -> np.ndarray:
    s = np.asarray(sigmas, dtype=np.float64).reshape(-1)
    if s.shape != (6,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ValueError(f"{what} sigmas must be 6 positive finite numbers (rad x3, m x3), got {sigmas!r}")
    return s


class PoseGraph:
    """Keyframe poses `T_world_cam` optimised incrementally by iSAM2 (see the module docstring)."""

    def __init__(self, config: BackendConfig) -> None:
        self.config = config
        self._isam = gtsam.ISAM2(self._isam_params())
        self._graph = gtsam.NonlinearFactorGraph()  # every committed factor (trial checks, error)
        self._values: gtsam.Values | None = gtsam.Values()  # the estimate, computed when asked for (None: stale)
        self._poses_cache: dict[int, np.ndarray] | None = None
        self._kf_ids: list[int] = []
        self._kf_set: set[int] = set()
        # (from_kf, to_kf, measurement, Gaussian sigmas) of every committed between factor, for g2o
        self._edges: list[tuple[int, int, gtsam.Pose3, np.ndarray]] = []
        self._pairs: set[tuple[int, int]] = set()  # keyframe pairs of self._edges[:self._pairs_seen]
        self._pairs_seen = 0
        self._gate_chi2 = float(chi2.ppf(config.loop_gate_probability, 6))
        self._loops_accepted = 0
        self._loops_rejected = 0
        self._lm_pending: dict[int, np.ndarray] = {}  # landmarks added but not yet observed
        self._lm_in_graph: set[int] = set()
        self._lm_alias: dict[int, int] = {}  # merged (dropped) landmark -> the one kept
        self._lm_observations = 0
        self._extra_edges = 0
        # map segments: root keyframe id of each keyframe's segment; the prior factor of each
        # segment (its index in self._graph); held merge proposals by segment pair
        self._segment: dict[int, int] = {}
        self._segment_prior: dict[int, int] = {}
        self._merge_pending: dict[frozenset, tuple[LoopConstraint, np.ndarray]] = {}
        self._merges: list[dict] = []
        self._segment_anchor: dict[int, tuple[int, np.ndarray, float]] = {}  # segment -> lost_from kf, T_kf_cam, bound
        self._lm_segment: dict[int, int] = {}  # landmark -> segment of its first observation
        self._lm_cross_segment_skipped = 0

    # --- building the graph ------------------------------------------------------------------

    def add_keyframe(
        self, kf_id: int, T_world_cam_guess: np.ndarray, edge: OdometryEdge | None, *, new_segment: bool = False,
        lost_from: tuple[int, np.ndarray] | None = None, max_offset_m: float | None = None,
    ) -> None:
        """Add keyframe `kf_id`. The first one, and the first of a new map segment
        (`new_segment`), take no edge: each is anchored at `T_world_cam_guess` by a prior. Every
        other one needs the `OdometryEdge` from a keyframe already in the graph (the previous one,
        or the one it was relocalised against); its initial value is that keyframe's current
        (possibly loop-corrected) estimate composed with the edge, so `T_world_cam_guess` (an
        odometry-frame pose) only anchors priors.

        A new segment may say where tracking was lost: `lost_from` (keyframe id, T_kf_cam of
        the last frame with a pose) and `max_offset_m`, how far from there the segment's first
        keyframe can be (the distance the camera can have moved while lost). A merge that would
        put it farther is refused: in a house with look-alike rooms, that is a loop into the
        wrong room."""
        kf_id = int(kf_id)
        if kf_id in self._kf_set:
            raise ValueError(f"keyframe {kf_id} is already in the graph")
        factors = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        if not self._kf_ids or new_segment:
            if edge is not None:
                raise ValueError("the first keyframe of a segment takes no odometry edge")
            c = self.config
            prior_sigmas = np.array([c.prior_rotation_sigma_rad] * 3 + [c.prior_translation_sigma_m] * 3)
            pose = _pose3(T_world_cam_guess)
            factors.add(
                gtsam.PriorFactorPose3(X(kf_id), pose, gtsam.noiseModel.Diagonal.Sigmas(prior_sigmas))
            )
            self._segment_prior[kf_id] = self._graph.size()
            self._segment[kf_id] = kf_id
            if lost_from is not None and max_offset_m is not None and int(lost_from[0]) in self._kf_set:
                self._segment_anchor[kf_id] = (int(lost_from[0]), np.asarray(lost_from[1], np.float64).copy(), float(max_offset_m))
        else:
            if edge is None:
                raise ValueError(f"keyframe {kf_id} needs an odometry edge from a keyframe in the graph")
            prev = int(edge.from_kf)
            if prev not in self._kf_set or edge.to_kf != kf_id:
                raise ValueError(
                    f"odometry edge {edge.from_kf}->{edge.to_kf} does not join a keyframe in the graph to {kf_id}"
                )
            sigmas = _sigmas(edge.sigmas, "odometry")
            measured = _pose3(edge.T_from_to)
            factors.add(
                gtsam.BetweenFactorPose3(
                    X(prev), X(kf_id), measured, gtsam.noiseModel.Diagonal.Sigmas(sigmas)
                )
            )
            pose = self._pose_of(prev).compose(measured)
            self._edges.append((prev, kf_id, measured, sigmas))
            self._segment[kf_id] = self._segment[prev]
        values.insert(X(kf_id), pose)
        self._graph.push_back(factors)
        self._isam.update(factors, values)
        self._changed()
        self._kf_ids.append(kf_id)
        self._kf_set.add(kf_id)

    def add_edges(self, edges: Sequence[OdometryEdge]) -> int:
        """Add extra (Gaussian) between factors joining keyframes already in the graph, e.g. the
        frontend's covisibility edges, in one iSAM2 update; returns how many were added. Unlike a
        loop they are not gated: the frontend checks them against the current estimate."""
        factors = gtsam.NonlinearFactorGraph()
        added = []
        for e in edges:
            a, b = int(e.from_kf), int(e.to_kf)
            missing = [k for k in (a, b) if k not in self._kf_set]
            if missing:
                raise ValueError(f"keyframe {missing[0]} is not in the graph")
            if a == b:
                raise ValueError("an edge needs two different keyframes")
            if self._segment[a] != self._segment[b]:
                continue  # segments are joined only by confirmed loops (add_loop), never by an edge
            sigmas = _sigmas(e.sigmas, "edge")
            measured = _pose3(e.T_from_to)
            factors.add(gtsam.BetweenFactorPose3(X(a), X(b), measured, gtsam.noiseModel.Diagonal.Sigmas(sigmas)))
            added.append((a, b, measured, sigmas))
        if not added:
            return 0
        self._graph.push_back(factors)
        self._isam.update(factors, gtsam.Values())
        self._changed()
        self._edges.extend(added)
        self._extra_edges += len(added)
        return len(added)

    @property
    def num_extra_edges(self) -> int:
        return self._extra_edges

    def has_edge(self, a: int, b: int) -> bool:
        """Whether a between factor (odometry, extra edge or loop) joins keyframes `a` and `b`."""
        for f, t, _, _ in self._edges[self._pairs_seen:]:
            self._pairs.add((min(f, t), max(f, t)))
        self._pairs_seen = len(self._edges)
        a, b = int(a), int(b)
        return (min(a, b), max(a, b)) in self._pairs

    def edge_chi2(self, edge: OdometryEdge) -> float:
        """Chi-square (6 dof) of a relative-pose measurement between two keyframes in the graph
        at the current estimate, under the edge's own sigmas (the test `add_loop` puts a loop to
        before its fast path)."""
        a, b = int(edge.from_kf), int(edge.to_kf)
        gaussian = gtsam.noiseModel.Diagonal.Sigmas(_sigmas(edge.sigmas, "edge"))
        factor = gtsam.BetweenFactorPose3(X(a), X(b), _pose3(edge.T_from_to), gaussian)
        return _chi2_at(factor, {a: self._pose_of(a), b: self._pose_of(b)})

    @property
    def gate_chi2(self) -> float:
        """The loop gate: chi-square (6 dof) quantile `loop_gate_probability`."""
        return self._gate_chi2

    def add_loop(self, loop: LoopConstraint) -> LoopDecision:
        """Gate `loop` (module docstring) and, if consistent, add it with the robust noise model
        of the configuration and optimise. Returns the decision with its numbers."""
        q, m = int(loop.query_kf), int(loop.match_kf)

        def reject(reason: str, **numbers: float) -> LoopDecision:
            self._loops_rejected += 1
            return LoopDecision(False, reason, q, m, gate_chi2=self._gate_chi2, **numbers)

        missing = [k for k in (q, m) if k not in self._kf_set]
        if missing:
            return reject(f"keyframe {missing[0]} is not in the graph")
        if q == m:
            return reject("a loop needs two different keyframes")
        sigmas = _sigmas(loop.sigmas, "loop")
        if self._segment[q] != self._segment[m]:
            return self._merge_segments(loop, sigmas)
        measured = _pose3(loop.T_match_query)
        gaussian = gtsam.noiseModel.Diagonal.Sigmas(sigmas)
        gate = self._gate_chi2
        factor = gtsam.BetweenFactorPose3(X(m), X(q), measured, self._loop_noise(gaussian))
        check_factor = gtsam.BetweenFactorPose3(X(m), X(q), measured, gaussian)
        T_m, T_q = self._pose_of(m), self._pose_of(q)
        T_rel = T_m.between(T_q)
        residual_now = _chi2_at(check_factor, {m: T_m, q: T_q})  # the loop's chi2 at the current estimate
        if residual_now <= gate:
            # The loop already fits the current estimate (the usual case once a revisit's first
            # loop has removed the drift). Then every check below passes, so none is run:
            # 1. the innovation r' (C + S)^-1 r, with C the graph's relative-pose covariance (PSD),
            #    is at most the loop's own r' S^-1 r = residual_now <= gate;
            # 2. since the estimate minimises the graph's error, adding the loop raises the
            #    optimum's error by at most residual_now / 2 and leaves the loop a residual of at
            #    most residual_now. An incremental iSAM2 update is enough (no joint marginal, no
            #    copy, no LM, no re-seeding): this path costs the same at any graph size but for
            #    iSAM2's own update.
            self._graph.add(factor)
            new = gtsam.NonlinearFactorGraph()
            new.add(factor)
            self._isam.update(new, gtsam.Values())
            self._changed()
            self._edges.append((m, q, measured, sigmas))
            self._loops_accepted += 1
            return LoopDecision(
                True, f"consistent (fits the current estimate: residual chi2 {residual_now:.1f}, an upper bound of the innovation)",
                q, m, residual_chi2=residual_now, error_increase=residual_now / 2, gate_chi2=gate,
            )

        # 1. innovation against the current estimate with the graph's relative-pose covariance
        residual = gtsam.Pose3.Logmap(measured.between(T_rel))
        cov_rel = self._relative_covariance(m, q, T_rel)
        innovation = float(residual @ np.linalg.solve(cov_rel + np.diag(sigmas**2), residual))
        if not innovation <= gate:
            return reject(
                f"innovation chi2 {innovation:.1f} over gate {gate:.1f}", innovation_chi2=innovation
            )

        # 2. trial optimisation on a copy; the iSAM2 graph is untouched until accepted. First with
        # the Gaussian loop (a robust kernel evaluated at the drifted estimate would down-weight
        # every true loop whose drift exceeds a few loop sigmas), then with the robust one from there.
        lm_params = gtsam.LevenbergMarquardtParams()
        lm_params.setMaxIterations(self.config.loop_check_max_iterations)
        result = self._estimate
        for loop_factor in (check_factor, factor):
            trial = gtsam.NonlinearFactorGraph(self._graph)
            trial.add(loop_factor)
            result = gtsam.LevenbergMarquardtOptimizer(trial, result, lm_params).optimize()
        error_increase = float(trial.error(result) - self._graph.error(self._estimate))
        residual_chi2 = float(2.0 * check_factor.error(result))
        numbers = dict(
            innovation_chi2=innovation, residual_chi2=residual_chi2, error_increase=error_increase
        )
        if not residual_chi2 <= gate:
            return reject(f"residual chi2 after optimisation {residual_chi2:.1f} over gate {gate:.1f}", **numbers)
        if not 2.0 * error_increase <= gate:
            return reject(f"graph error increase {error_increase:.1f} over gate {gate / 2:.1f}", **numbers)

        # commit: iSAM2 is re-seeded with the whole graph linearised at the trial optimum (it cannot
        # move existing linearisation points otherwise), then iterated to convergence.
        self._graph.add(factor)
        self._isam = gtsam.ISAM2(self._isam_params())
        self._isam.update(self._graph, result)
        for _ in range(self.config.loop_update_iterations - 1):
            self._isam.update()
        self._changed()
        self._edges.append((m, q, measured, sigmas))
        self._loops_accepted += 1
        return LoopDecision(True, "consistent", q, m, gate_chi2=gate, **numbers)

    def _merge_segments(self, loop: LoopConstraint, sigmas: np.ndarray) -> LoopDecision:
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
            T_keep_move = T_m @ T_mq @ np.linalg.inv(T_q)
        else:
            T_keep_move = T_q @ np.linalg.inv(T_mq) @ np.linalg.inv(T_m)
        pair = frozenset((keep, move))
        held = self._merge_pending.get(pair)

        def pending(reason: str) -> LoopDecision:
            self._merge_pending[pair] = (loop, T_keep_move)
            self._loops_rejected += 1
            return LoopDecision(False, reason, q, m, gate_chi2=self._gate_chi2, merge_pending=True)

        if held is None or int(held[0].query_kf) == q:
            return pending(f"merge of segments {keep} and {move} pending: awaiting a second loop to confirm it")
        # agreement of the two alignments, measured where it matters: at this loop's keyframe of the moved segment
        anchor = T_q if seg_q == move else T_m
        diff = np.linalg.inv(held[1] @ anchor) @ (T_keep_move @ anchor)
        dist_m = float(np.linalg.norm(diff[:3, 3]))
        angle_deg = float(np.degrees(np.arccos(np.clip((np.trace(diff[:3, :3]) - 1) / 2, -1, 1))))
        if dist_m > c.merge_agreement_m or angle_deg > c.merge_agreement_deg:
            return pending(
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
                    gate_chi2=self._gate_chi2,
                )
        # confirmed: move the segment, drop its prior, add both loops, optimise as one
        first = held[0]
        values = gtsam.Values()
        moved = [k for k in self._kf_ids if self._segment[k] == move]
        for k in self._kf_ids:
            T = self.pose(k)
            values.insert(X(k), _pose3(T_keep_move @ T if k in moved else T))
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
        loop_factors = []
        for lp in (first, loop):
            s_lp = _sigmas(lp.sigmas, "loop")
            meas = _pose3(lp.T_match_query)
            gaussian = gtsam.noiseModel.Diagonal.Sigmas(s_lp)
            loop_factors.append(
                (lp, meas, s_lp, gtsam.BetweenFactorPose3(X(lp.match_kf), X(lp.query_kf), meas, gaussian),
                 gtsam.BetweenFactorPose3(X(lp.match_kf), X(lp.query_kf), meas, self._loop_noise(gaussian)))
            )
        for *_, robust in loop_factors:
            graph.add(robust)
        lm_params = gtsam.LevenbergMarquardtParams()
        lm_params.setMaxIterations(c.loop_check_max_iterations)
        result = gtsam.LevenbergMarquardtOptimizer(graph, values, lm_params).optimize()
        worst = max(2.0 * check.error(result) for *_, check, _r in loop_factors)
        if not worst <= self._gate_chi2:
            self._merge_pending.pop(pair, None)
            self._loops_rejected += 1
            return LoopDecision(
                False, f"merge of segments {keep} and {move}: loop residual chi2 {worst:.1f} over gate "
                f"{self._gate_chi2:.1f} after optimisation", q, m, residual_chi2=worst, gate_chi2=self._gate_chi2,
            )
        self._graph = graph
        self._segment_prior = {s: index_map[i] for s, i in self._segment_prior.items() if s != move}
        for k in moved_set:
            self._segment[k] = keep
        for lm, s in list(self._lm_segment.items()):
            if s == move:
                self._lm_segment[lm] = keep
        self._isam = gtsam.ISAM2(self._isam_params())
        self._isam.update(self._graph, result)
        for _ in range(c.loop_update_iterations - 1):
            self._isam.update()
        self._changed()
        for lp, meas, s_lp, *_ in loop_factors:
            self._edges.append((int(lp.match_kf), int(lp.query_kf), meas, s_lp))
        self._merge_pending = {p: v for p, v in self._merge_pending.items() if move not in p}
        self._loops_rejected -= 1  # the held loop, counted as rejected while pending, is accepted now
        self._loops_accepted += 2
        self._merges.append({"kept_segment": keep, "merged_segment": move, "keyframes_moved": len(moved),
                             "loops": [[int(first.query_kf), int(first.match_kf)], [q, m]],
                             "alignment_disagreement_m": round(dist_m, 4), "alignment_disagreement_deg": round(angle_deg, 3)})
        return LoopDecision(
            True, f"segments {keep} and {move} merged", q, m, residual_chi2=worst, gate_chi2=self._gate_chi2,
            confirms=(int(first.query_kf), int(first.match_kf)),
        )

    def optimise(self) -> float:
        """A batch Levenberg-Marquardt optimisation of the whole graph from the current estimate,
        iSAM2 re-seeded from its result (the run's end: the incremental updates leave the
        estimate within the relinearisation threshold of the optimum). Returns the graph error."""
        if not self._kf_ids:
            return 0.0
        return self._optimise_from(self._estimate, self.config.loop_check_max_iterations)

    def _optimise_from(self, initial: gtsam.Values, max_iterations: int, graph: gtsam.NonlinearFactorGraph | None = None) -> float:
        """Batch Levenberg-Marquardt of every committed factor (or of `graph`, which then
        replaces them) from `initial` (all variables), iSAM2 re-seeded from the result; returns
        the graph error. Nothing changes when the optimisation fails."""
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(max_iterations)
        graph = self._graph if graph is None else graph
        result = gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()
        isam = gtsam.ISAM2(self._isam_params())
        isam.update(graph, result)
        self._graph, self._isam = graph, isam
        self._changed()
        return float(self._graph.error(self._estimate))

    def edge_pairs(self) -> list[tuple[int, int]]:
        """Keyframe pairs (from, to) of every committed between factor: odometry, extra edges, loops."""
        return [(a, b) for a, b, _, _ in self._edges]

    def bundle_adjust(self, tracks: PointTracks, camera: CameraIntrinsics, config: BundleConfig, depth_registered: bool = True) -> dict:
        """Add the world points of `tracks` (`P(t)`) with one factor per observation, then
        optimise the whole graph. An observation with depth is a `GenericStereoFactor3D` on a
        virtual stereo pair (right u = u - fx b / z, as ORB-SLAM2 treats RGB-D keypoints): its
        right-u sigma adds the depth sigma's disparity to the pixel sigma; depth not
        `depth_registered` to colour gets `unregistered_depth_sigma_scale` times the depth sigma.
        One without depth is a `GenericProjectionFactorCal3_S2`. Pixel sigmas grow with
        the keypoint's pyramid scale; every factor is Huber-robust. After each Levenberg-Marquardt
        pass, observations whose chi-square exceeds the `outlier_probability` quantile are
        dropped (and points left with fewer than two), `outlier_passes` times; then a last pass.
        The points stay in the graph, so a later update (a landmark merge) keeps the adjusted
        structure. Returns counts and the graph error before and after."""
        c = config
        known = np.isin(tracks.kf_id, np.array(sorted(self._kf_set), np.int64))
        baseline_m = _VIRTUAL_BASELINE_M
        K_mono = gtsam.Cal3_S2(camera.fx, camera.fy, 0.0, camera.cx, camera.cy)
        K_stereo = gtsam.Cal3_S2Stereo(camera.fx, camera.fy, 0.0, camera.cx, camera.cy, baseline_m)
        huber = gtsam.noiseModel.mEstimator.Huber.Create(c.huber_px)
        depth_scale = 1.0 if depth_registered else c.unregistered_depth_sigma_scale
        track_of, factors, sigmas, dofs = [], [], [], []
        for t, k, (u, v), scale, z in zip(
            tracks.track[known].tolist(), tracks.kf_id[known].tolist(), tracks.uv_px[known],
            tracks.level_scale[known].tolist(), tracks.depth_m[known].tolist(),
        ):
            sigma_px = c.pixel_sigma_px * scale
            if np.isfinite(z) and z > 0:
                sigma_z = depth_scale * (c.depth_sigma_base_m + c.depth_sigma_quadratic_per_m * z * z)
                sig = np.array([sigma_px, float(np.hypot(sigma_px, camera.fx * baseline_m * sigma_z / (z * z))), sigma_px])
                noise = gtsam.noiseModel.Robust.Create(huber, gtsam.noiseModel.Diagonal.Sigmas(sig))
                measured = gtsam.StereoPoint2(float(u), float(u - camera.fx * baseline_m / z), float(v))
                factors.append(gtsam.GenericStereoFactor3D(measured, noise, X(k), P(t), K_stereo))
            else:
                sig = np.array([sigma_px, sigma_px])
                noise = gtsam.noiseModel.Robust.Create(huber, gtsam.noiseModel.Isotropic.Sigma(2, sigma_px))
                factors.append(gtsam.GenericProjectionFactorCal3_S2(gtsam.Point2(float(u), float(v)), noise, X(k), P(t), K_mono))
            track_of.append(t)
            sigmas.append(sig)
            dofs.append(len(sig))
        if not factors:
            return {"points": 0, "stereo_factors": 0, "projection_factors": 0, "outliers": 0,
                    "graph_error_before": self.total_error(), "graph_error_after": self.total_error()}
        track_of = np.array(track_of, np.int64)
        dofs = np.array(dofs)
        gate = np.where(dofs == 3, chi2.ppf(c.outlier_probability, 3), chi2.ppf(c.outlier_probability, 2))
        keep = np.ones(len(factors), dtype=bool)
        error_before = self.total_error()
        estimate = gtsam.Values(self._estimate)
        for t in np.unique(track_of).tolist():
            estimate.insert(P(t), gtsam.Point3(*tracks.p_world_m[t]))
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(c.max_iterations)
        outliers = 0
        for _ in range(c.outlier_passes):
            trial = gtsam.NonlinearFactorGraph(self._graph)
            for i in np.flatnonzero(keep).tolist():
                trial.add(factors[i])
            estimate = gtsam.LevenbergMarquardtOptimizer(trial, estimate, params).optimize()
            for i in np.flatnonzero(keep).tolist():
                e = np.asarray(factors[i].unwhitenedError(estimate)) / sigmas[i]
                if float(e @ e) > gate[i]:
                    keep[i] = False
                    outliers += 1
            counts = np.bincount(track_of[keep], minlength=tracks.num_tracks)
            keep &= counts[track_of] >= 2
        graph = gtsam.NonlinearFactorGraph(self._graph)
        for i in np.flatnonzero(keep).tolist():
            graph.add(factors[i])
        points = np.unique(track_of[keep])
        for t in np.setdiff1d(np.unique(track_of), points).tolist():
            estimate.erase(P(t))  # a point left with no factor would make the system singular
        error_after = self._optimise_from(estimate, c.max_iterations, graph)  # commits only when it succeeds
        stereo = int(np.sum(keep & (dofs == 3)))
        return {"points": int(len(points)), "stereo_factors": stereo, "projection_factors": int(keep.sum()) - stereo,
                "outliers": outliers, "graph_error_before": error_before, "graph_error_after": error_after}

    def add_landmark(self, lm_id: int, p_world_guess_m: np.ndarray) -> None:
        """Declare landmark `lm_id` with an initial world position (m); it enters the graph with
        its first observation."""
        lm_id = int(lm_id)
        if lm_id in self._lm_pending or lm_id in self._lm_in_graph or lm_id in self._lm_alias:
            raise ValueError(f"landmark {lm_id} is already in the graph")
        p = np.asarray(p_world_guess_m, np.float64).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"a landmark position must be 3 finite numbers (m), got {p_world_guess_m!r}")
        self._lm_pending[lm_id] = p

    def add_landmark_observation(self, kf_id: int, lm_id: int, p_cam_m: np.ndarray, sigmas_m: np.ndarray) -> None:
        """One observation (see `add_landmark_observations`)."""
        self.add_landmark_observations(kf_id, [LandmarkMeasurement(lm_id, p_cam_m, sigmas_m)])

    def add_landmark_observations(self, kf_id: int, measurements: Sequence[LandmarkMeasurement]) -> None:
        """Add keyframe `kf_id`'s observations of landmarks (bearing-range factors, module
        docstring) in one iSAM2 update."""
        kf_id = int(kf_id)
        if kf_id not in self._kf_set:
            raise ValueError(f"keyframe {kf_id} is not in the graph")
        factors = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        kept = []
        for m in measurements:
            lm = self._resolve_landmark(int(m.lm_id))
            if lm not in self._lm_in_graph and lm not in self._lm_pending:
                raise ValueError(f"landmark {m.lm_id} was never added (add_landmark)")
            if self._lm_segment.get(lm, self._segment[kf_id]) != self._segment[kf_id]:
                # segments are joined only by confirmed loops: an object association across
                # unjoined segments (their frames are unrelated) must not link them
                self._lm_cross_segment_skipped += 1
                continue
            kept.append(m)
            factors.add(self._landmark_factor(kf_id, lm, m.p_cam_m, m.sigmas_m))
            if lm in self._lm_pending and not values.exists(L(lm)):
                values.insert(L(lm), self._lm_pending[lm])
        if factors.size() == 0:
            return
        self._graph.push_back(factors)
        self._isam.update(factors, values)
        self._changed()
        measurements = kept
        for m in measurements:
            lm = self._resolve_landmark(int(m.lm_id))
            self._lm_pending.pop(lm, None)
            self._lm_in_graph.add(lm)
            self._lm_segment.setdefault(lm, self._segment[kf_id])
        self._lm_observations += len(measurements)

    def merge_landmarks(self, keep: int, drop: int) -> None:
        """Landmarks `keep` and `drop` are one object: tie them (module docstring); `drop` is no
        longer reported and its later observations go to `keep`."""
        keep, drop = self._resolve_landmark(int(keep)), self._resolve_landmark(int(drop))
        if keep == drop:
            return
        for k in (keep, drop):
            if k not in self._lm_in_graph and k not in self._lm_pending:
                raise ValueError(f"landmark {k} is not in the graph")
        if keep in self._lm_in_graph and drop in self._lm_in_graph and self._lm_segment[keep] != self._lm_segment[drop]:
            self._lm_cross_segment_skipped += 1  # not tied across unjoined segments (see observations)
            return
        self._lm_alias[drop] = keep
        if drop in self._lm_pending:  # never observed: nothing to tie
            del self._lm_pending[drop]
            return
        tie = gtsam.BetweenFactorPoint3(
            L(keep), L(drop), gtsam.Point3(0.0, 0.0, 0.0),
            gtsam.noiseModel.Isotropic.Sigma(3, self.config.landmark_merge_sigma_m),
        )
        factors = gtsam.NonlinearFactorGraph()
        factors.add(tie)
        values = gtsam.Values()
        if keep in self._lm_pending:  # `keep` never observed: it enters tied to `drop`
            values.insert(L(keep), self._estimate.atPoint3(L(drop)))
            del self._lm_pending[keep]
            self._lm_segment[keep] = self._lm_segment[drop]
        self._graph.push_back(factors)
        self._isam.update(factors, values)
        self._changed()
        self._lm_in_graph.discard(drop)
        self._lm_in_graph.add(keep)

    # --- reading the graph -------------------------------------------------------------------

    def landmark_positions(self) -> dict[int, np.ndarray]:
        """Current optimised world position (3,) m of every landmark in the graph (merged-away
        landmarks excluded), by landmark id."""
        return {k: np.asarray(self._estimate.atPoint3(L(k)), np.float64).copy() for k in sorted(self._lm_in_graph)}

    def has_keyframe(self, kf_id: int) -> bool:
        return int(kf_id) in self._kf_set

    def has_landmark(self, lm_id: int) -> bool:
        """Whether `lm_id` was added (observed or not; merged-away ids count: they resolve to
        the landmark they were merged into)."""
        lm = self._resolve_landmark(int(lm_id))
        return lm in self._lm_in_graph or lm in self._lm_pending

    @property
    def num_landmark_observations(self) -> int:
        return self._lm_observations

    @property
    def num_cross_segment_landmark_links_skipped(self) -> int:
        """Landmark observations and merges refused because they would join unjoined segments."""
        return self._lm_cross_segment_skipped

    def poses(self) -> dict[int, np.ndarray]:
        """Current optimised `T_world_cam` (4x4, m) of every keyframe, by keyframe id (a new dict;
        the matrices are shared until the next update and must not be changed)."""
        if self._poses_cache is None:
            self._poses_cache = {k: self._estimate.atPose3(X(k)).matrix() for k in self._kf_ids}
        return dict(self._poses_cache)

    def pose(self, kf_id: int) -> np.ndarray:
        """Current optimised `T_world_cam` (4x4, m) of keyframe `kf_id`."""
        if int(kf_id) not in self._kf_set:
            raise KeyError(f"keyframe {kf_id} is not in the graph")
        return self._pose_of(int(kf_id)).matrix()

    @property
    def keyframe_ids(self) -> list[int]:
        return list(self._kf_ids)

    def segment_of(self, kf_id: int) -> int:
        """The map segment of keyframe `kf_id`, named by its first keyframe's id."""
        return self._segment[int(kf_id)]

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

    def total_error(self) -> float:
        """GTSAM error of the whole graph at the current estimate (half the weighted chi-square,
        robust kernels applied to loop factors)."""
        return float(self._graph.error(self._estimate))

    @property
    def num_loops_accepted(self) -> int:
        return self._loops_accepted

    @property
    def num_loops_rejected(self) -> int:
        return self._loops_rejected

    def write_g2o(self, path: str | Path) -> None:
        """Write the graph with GTSAM's g2o writer (atomically): one VERTEX_SE3:QUAT per keyframe
        with its keyframe id as vertex id, one EDGE_SE3:QUAT per odometry edge and accepted loop
        (Gaussian information; g2o has no robust kernels and GTSAM's writer skips the prior)."""
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        for k in self._kf_ids:
            values.insert(k, self._estimate.atPose3(X(k)))
        for a, b, measured, sigmas in self._edges:
            graph.add(gtsam.BetweenFactorPose3(a, b, measured, gtsam.noiseModel.Diagonal.Sigmas(sigmas)))
        write_atomic(path, lambda tmp: gtsam.writeG2o(graph, values, str(tmp)))

    # --- helpers -----------------------------------------------------------------------------

    @property
    def _estimate(self) -> gtsam.Values:
        """iSAM2's current estimate of every variable, computed on first use after an update (the
        full estimate costs O(variables); a run mostly needs single poses: `_pose_of`)."""
        if self._values is None:
            self._values = self._isam.calculateEstimate()
        return self._values

    def _pose_of(self, kf_id: int) -> gtsam.Pose3:
        """One keyframe's current estimate, without computing the others."""
        if self._values is not None:
            return self._values.atPose3(X(kf_id))
        return self._isam.calculateEstimatePose3(X(kf_id))

    def _changed(self) -> None:
        """After every iSAM2 update (or re-seeding): the estimate and the poses are stale."""
        self._values = None
        self._poses_cache = None

    def _isam_params(self) -> gtsam.ISAM2Params:
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self.config.relinearize_threshold)
        params.relinearizeSkip = self.config.relinearize_skip
        return params

    def _lm_variables(self) -> list[int]:
        """Ids of every landmark variable in the graph, merged-away ones included."""
        return sorted(lm for lm in {*self._lm_in_graph, *self._lm_alias} if self._estimate.exists(L(lm)))

    def _resolve_landmark(self, lm_id: int) -> int:
        while lm_id in self._lm_alias:
            lm_id = self._lm_alias[lm_id]
        return lm_id

    def _landmark_factor(self, kf_id: int, lm: int, p_cam_m: np.ndarray, sigmas_m: np.ndarray):
        p = np.asarray(p_cam_m, np.float64).reshape(-1)
        s = np.asarray(sigmas_m, np.float64).reshape(-1)
        r = float(np.linalg.norm(p)) if p.shape == (3,) else 0.0
        if p.shape != (3,) or not np.all(np.isfinite(p)) or r <= 1e-6:
            raise ValueError(f"a landmark observation needs a finite non-zero camera-frame point (m), got {p_cam_m!r}")
        if s.shape != (3,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise ValueError(f"landmark sigmas must be 3 positive finite numbers (m), got {sigmas_m!r}")
        s = np.maximum(s, self.config.landmark_min_sigma_m)
        b = p / r
        var_range = float(b @ (s**2 * b))
        var_across = max((float(np.sum(s**2)) - var_range) / 2.0, 1e-12)
        bearing_sigma = np.sqrt(var_across) / r
        gaussian = gtsam.noiseModel.Diagonal.Sigmas(np.array([bearing_sigma, bearing_sigma, np.sqrt(var_range)]))
        noise = self._robust(gaussian, self.config.landmark_robust_kernel, self.config.landmark_robust_width)
        return gtsam.BearingRangeFactor3D(X(kf_id), L(lm), gtsam.Unit3(p), r, noise)

    @staticmethod
    def _robust(gaussian, kernel: str, width: float):
        est = gtsam.noiseModel.mEstimator
        if kernel == "none":
            return gaussian
        m_estimator = {"cauchy": est.Cauchy, "huber": est.Huber, "dcs": est.DCS}[kernel].Create(width)
        return gtsam.noiseModel.Robust.Create(m_estimator, gaussian)

    def _loop_noise(self, gaussian):
        return self._robust(gaussian, self.config.loop_robust_kernel, self.config.loop_robust_width)

    def _relative_covariance(self, m: int, q: int, T_rel: gtsam.Pose3) -> np.ndarray:
        """Covariance (6x6, tangent of T_rel, rotation first) of T_match_query = T_m^-1 T_q from
        the iSAM2 joint marginal of the two keyframes: with right perturbations, the relative pose's
        error is xi_q - Ad(T_rel^-1) xi_m."""
        joint = self._isam.jointMarginalCovariance(gtsam.KeyVector([X(m), X(q)]))
        S_mm, S_mq, S_qq = joint.at(X(m), X(m)), joint.at(X(m), X(q)), joint.at(X(q), X(q))
        A = T_rel.inverse().AdjointMap()
        cov = A @ S_mm @ A.T - A @ S_mq - S_mq.T @ A.T + S_qq
        return 0.5 * (cov + cov.T)
