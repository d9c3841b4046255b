"""The loop gate of the pose graph (`PoseGraph.add_loop`).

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
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import X

from backend.factors import checked_sigmas, chi2_at, loop_factors, pose3
from slam.types import LoopConstraint, OdometryEdge, StrEnum


class LoopVerdict(StrEnum):
    """What the graph did with a loop, as a value (`LoopDecision.reason` says it in words, with its numbers)."""

    FITS_ESTIMATE = "fits estimate"  # accepted: the loop's residual at the current estimate is under the gate
    CONSISTENT = "consistent"  # accepted after the innovation and trial-optimisation checks
    MISSING_KEYFRAME = "missing keyframe"
    SAME_KEYFRAME = "same keyframe"
    INNOVATION = "innovation"  # rejected: innovation chi2 over the gate
    RESIDUAL = "residual"  # rejected: the loop's residual after the trial optimisation over the gate
    ERROR_INCREASE = "error increase"  # rejected: the graph error rose by more than the gate allows
    MERGE_PENDING = "merge pending"  # held between two segments, awaiting a second loop
    MERGE_DISAGREES = "merge disagrees"  # held instead of the earlier proposal it disagrees with
    MERGE_TOO_FAR = "merge too far"  # rejected: the merge moves the segment farther than the camera can have gone
    MERGE_RESIDUAL = "merge residual"  # rejected: a loop's residual after the merged optimisation over the gate
    MERGED = "merged"  # accepted: two segments merged (with the held loop it confirms)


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
    verdict: LoopVerdict | None = None


class LoopGate:
    """The loop-gating part of `backend.graph.PoseGraph` (its state lives there)."""

    def edge_chi2(self, edge: OdometryEdge) -> float:
        """Chi-square (6 dof) of a relative-pose measurement between two keyframes in the graph
        at the current estimate, under the edge's own sigmas (the test `add_loop` puts a loop to
        before its fast path)."""
        a, b = int(edge.from_kf), int(edge.to_kf)
        gaussian = gtsam.noiseModel.Diagonal.Sigmas(checked_sigmas(edge.sigmas, "edge"))
        factor = gtsam.BetweenFactorPose3(X(a), X(b), pose3(edge.T_from_to), gaussian)
        return chi2_at(factor, {a: self._pose_of(a), b: self._pose_of(b)})

    @property
    def gate_chi2(self) -> float:
        """The loop gate: chi-square (6 dof) quantile `loop_gate_probability`."""
        return self._gate_chi2

    def add_loop(self, loop: LoopConstraint) -> LoopDecision:
        """Gate `loop` (module docstring) and, if consistent, add it with the robust noise model
        of the configuration and optimise. Returns the decision with its numbers."""
        q, m = int(loop.query_kf), int(loop.match_kf)

        def reject(verdict: LoopVerdict, reason: str, **numbers: float) -> LoopDecision:
            self._loops_rejected += 1
            return LoopDecision(False, reason, q, m, gate_chi2=self._gate_chi2, verdict=verdict, **numbers)

        missing = [k for k in (q, m) if k not in self._kf_set]
        if missing:
            return reject(LoopVerdict.MISSING_KEYFRAME, f"keyframe {missing[0]} is not in the graph")
        if q == m:
            return reject(LoopVerdict.SAME_KEYFRAME, "a loop needs two different keyframes")
        checked_sigmas(loop.sigmas, "loop")
        if self._segment[q] != self._segment[m]:
            return self._merge_segments(loop)
        measured, sigmas, check_factor, factor = loop_factors(loop, self.config)
        gate = self._gate_chi2
        T_m, T_q = self._pose_of(m), self._pose_of(q)
        T_rel = T_m.between(T_q)
        residual_now = chi2_at(check_factor, {m: T_m, q: T_q})  # the loop's chi2 at the current estimate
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
                verdict=LoopVerdict.FITS_ESTIMATE,
            )

        # 1. innovation against the current estimate with the graph's relative-pose covariance
        residual = gtsam.Pose3.Logmap(measured.between(T_rel))
        cov_rel = self._relative_covariance(m, q, T_rel)
        cov_loop = np.diag(sigmas**2) if loop.covariance is None else np.asarray(loop.covariance, np.float64)
        innovation = float(residual @ np.linalg.solve(cov_rel + cov_loop, residual))
        if not innovation <= gate:
            return reject(
                LoopVerdict.INNOVATION, f"innovation chi2 {innovation:.1f} over gate {gate:.1f}", innovation_chi2=innovation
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
            return reject(LoopVerdict.RESIDUAL, f"residual chi2 after optimisation {residual_chi2:.1f} over gate {gate:.1f}", **numbers)
        if not 2.0 * error_increase <= gate:
            return reject(LoopVerdict.ERROR_INCREASE, f"graph error increase {error_increase:.1f} over gate {gate / 2:.1f}", **numbers)

        # commit: iSAM2 is re-seeded with the whole graph linearised at the trial optimum (it cannot
        # move existing linearisation points otherwise), then iterated to convergence.
        self._graph.add(factor)
        self._reseed(self._graph, result, self.config.loop_update_iterations - 1)
        self._edges.append((m, q, measured, sigmas))
        self._loops_accepted += 1
        return LoopDecision(True, "consistent", q, m, gate_chi2=gate, verdict=LoopVerdict.CONSISTENT, **numbers)

    @property
    def num_loops_accepted(self) -> int:
        return self._loops_accepted

    @property
    def num_loops_rejected(self) -> int:
        return self._loops_rejected

    def _relative_covariance(self, m: int, q: int, T_rel: gtsam.Pose3) -> np.ndarray:
        """Covariance (6x6, tangent of T_rel, rotation first) of T_match_query = T_m^-1 T_q from
        the iSAM2 joint marginal of the two keyframes: with right perturbations, the relative pose's
        error is xi_q - Ad(T_rel^-1) xi_m."""
        joint = self._isam.jointMarginalCovariance(gtsam.KeyVector([X(m), X(q)]))
        S_mm, S_mq, S_qq = joint.at(X(m), X(m)), joint.at(X(m), X(q)), joint.at(X(q), X(q))
        A = T_rel.inverse().AdjointMap()
        cov = A @ S_mm @ A.T - A @ S_mq - S_mq.T @ A.T + S_qq
        return 0.5 * (cov + cov.T)
