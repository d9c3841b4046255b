"""Loop-closure evaluation, pure functions: which candidates are true, ground-truth loop pairs,
precision/recall as the score threshold sweeps, recall at 100 % precision, loop pose agreement.

Definitions (the `slam eval loops` table follows them):
- A loop candidate (query_stamp, match_stamp) is *true* when the ground-truth poses of its two
  frames are within `loop_true_max_distance_m` (camera centres) and `loop_true_max_angle_deg` (angle of the relative
  rotation) of each other. Truth is geometric only; the time gap is not asked of a candidate.
- *Ground-truth loop pairs* are keyframe pairs (q, m) with m earlier than q by at least
  `loop_min_time_gap_s` that are within the same thresholds. A *loop query* is a keyframe that has at
  least one such earlier partner: the detector should find a loop there.
- At score threshold tau the *positives* are the candidates accepted by the run with
  score >= tau (candidates whose stamps have no ground truth are left out: they cannot be judged). precision(tau) = true positives / positives (per candidate);
  recall(tau) = loop queries with at least one true positive whose query stamp is theirs /
  loop queries (per query keyframe, as in DBoW2's evaluation: one correct loop per revisiting
  keyframe is enough). The sweep takes every distinct score of an accepted candidate, from the
  highest down; the lowest threshold is the run's own operating point (every accepted candidate).
- *Recall at 100 % precision* is the largest recall over thresholds whose precision is 1 (0 when
  the highest-scoring accepted candidate is already false or nothing was accepted).
- An accepted loop's *pose agrees* with the ground truth when the estimated relative pose
  T_match_query (from the run's keyframe poses) differs from the ground truth's by at most
  `loop_pose_max_error_m` and `loop_pose_max_error_deg`.
File reading lives in slam/evaluation/report.py, not here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam.config import EvaluationConfig
from slam.evaluation.trajectory import rotation_angle_deg
from slam.trajectory import poses_at
from slam.types import Trajectory


@dataclass(frozen=True)
class LoopCandidates:
    """The rows of a run's loops.csv (one per geometrically verified candidate)."""

    query_stamps_s: np.ndarray  # (N,) s
    match_stamps_s: np.ndarray  # (N,) s
    scores: np.ndarray  # (N,) place-recognition score
    inliers: np.ndarray  # (N,) int
    accepted: np.ndarray  # (N,) bool, accepted by the backend

    def __len__(self) -> int:
        return len(self.scores)


@dataclass(frozen=True)
class LoopEvaluation:
    """Precision/recall of a run's loop candidates against ground truth (see module docstring)."""

    candidates: int
    accepted: int
    candidates_with_gt: int  # candidates whose two stamps have ground truth
    true_candidates: int  # among all verified candidates (accepted or not)
    true_positives: int  # accepted and true (operating point)
    false_positives: int  # accepted and false
    precision: float  # at the operating point (NaN when nothing was accepted)
    recall: float  # at the operating point
    recall_at_100_precision: float
    threshold_at_100_precision: float  # lowest score threshold with precision 1 (NaN if none)
    keyframes: int
    keyframes_with_gt: int
    gt_loop_pairs: int
    loop_queries: int  # keyframes with at least one true earlier partner
    curve_thresholds: np.ndarray  # (K,) descending scores
    curve_precision: np.ndarray  # (K,)
    curve_recall: np.ndarray  # (K,)
    is_true: np.ndarray  # (N,) bool per candidate (False where ground truth is missing)
    pose_error_m: np.ndarray  # (N,) accepted loops' relative pose error vs GT (NaN otherwise)
    pose_error_deg: np.ndarray  # (N,)
    pose_agrees: np.ndarray  # (N,) bool: accepted, has GT and agrees
    params: EvaluationConfig


def relative_pose_gap(T_a: np.ndarray, T_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance between camera centres (m) and angle of the relative rotation (deg) for pose
    arrays (N,4,4) pairwise."""
    dist = np.linalg.norm(T_a[:, :3, 3] - T_b[:, :3, 3], axis=1)
    R_rel = np.transpose(T_a[:, :3, :3], (0, 2, 1)) @ T_b[:, :3, :3]
    return dist, rotation_angle_deg(R_rel)


def gt_loop_pairs(
    stamps_s: np.ndarray, T_world_cam: np.ndarray, params: EvaluationConfig
) -> np.ndarray:
    """(K, 2) index pairs (q, m), m earlier than q by at least min_time_gap_s, whose poses are
    within the distance and angle thresholds."""
    t = np.asarray(stamps_s, dtype=np.float64)
    pos = T_world_cam[:, :3, 3]
    R = T_world_cam[:, :3, :3]
    out = []
    for q in range(len(t)):
        m = np.nonzero(t <= t[q] - params.loop_min_time_gap_s)[0]
        if len(m) == 0:
            continue
        near = m[np.linalg.norm(pos[m] - pos[q], axis=1) <= params.loop_true_max_distance_m]
        if len(near) == 0:
            continue
        ang = rotation_angle_deg(np.transpose(R[near], (0, 2, 1)) @ R[q])
        out.extend((q, int(k)) for k in near[ang <= params.loop_true_max_angle_deg])
    return np.array(out, dtype=int).reshape(-1, 2)


def evaluate_loops(
    candidates: LoopCandidates,
    keyframes: Trajectory,
    gt: Trajectory,
    params: EvaluationConfig,
) -> LoopEvaluation:
    """Score a run's verified loop candidates against ground truth (definitions: module docstring;
    thresholds and the stamp tolerance `association_max_dt_s` from `params`).
    `keyframes` are the run's (optimised) keyframe poses, `gt` the ground-truth trajectory."""
    n = len(candidates)
    tol = params.association_max_dt_s
    accepted = np.asarray(candidates.accepted, dtype=bool)
    scores = np.asarray(candidates.scores, dtype=np.float64)

    # truth of each candidate from the GT poses at its two stamps
    mq, Gq = poses_at(gt, candidates.query_stamps_s, tol)
    mm, Gm = poses_at(gt, candidates.match_stamps_s, tol)
    has_gt = mq & mm
    is_true = np.zeros(n, dtype=bool)
    GQ = np.full((n, 4, 4), np.nan)
    GM = np.full((n, 4, 4), np.nan)
    GQ[mq], GM[mm] = Gq, Gm
    if has_gt.any():
        d, a = relative_pose_gap(GQ[has_gt], GM[has_gt])
        is_true[has_gt] = (d <= params.loop_true_max_distance_m) & (a <= params.loop_true_max_angle_deg)
    acc = accepted & has_gt  # a candidate without ground truth cannot be judged: left out

    # ground-truth loop pairs and loop queries among the run's keyframes
    mk, Gk = poses_at(gt, keyframes.stamps_s, tol)
    kf_stamps = keyframes.stamps_s[mk]
    pairs = gt_loop_pairs(kf_stamps, Gk, params)
    query_stamps = np.unique(kf_stamps[pairs[:, 0]]) if len(pairs) else np.zeros(0)

    # which loop query each candidate answers (nearest keyframe stamp within tolerance)
    cand_query = np.full(n, -1)
    if len(query_stamps) and n:
        gap = np.abs(np.asarray(candidates.query_stamps_s)[:, None] - query_stamps[None, :])
        nearest = gap.argmin(axis=1)
        ok = gap[np.arange(n), nearest] <= tol
        cand_query[ok] = nearest[ok]

    def point(mask: np.ndarray) -> tuple[float, float, int, int]:
        tp = int(np.sum(mask & is_true))
        fp = int(np.sum(mask & ~is_true))
        prec = tp / (tp + fp) if tp + fp else float("nan")
        found = np.unique(cand_query[mask & is_true & (cand_query >= 0)])
        rec = len(found) / len(query_stamps) if len(query_stamps) else float("nan")
        return prec, rec, tp, fp

    thresholds = np.unique(scores[acc])[::-1]
    curve = [point(acc & (scores >= tau)) for tau in thresholds]
    curve_p = np.array([c[0] for c in curve])
    curve_r = np.array([c[1] for c in curve])
    perfect = np.nonzero(curve_p == 1.0)[0]
    if len(perfect):
        recall_p = np.nan_to_num(curve_r[perfect])  # NaN when no keyframe has a true partner
        r100 = float(recall_p.max())
        # the lowest threshold reaching that recall at precision 1
        same = perfect[recall_p == r100]
        tau100 = float(thresholds[same].min())
    else:
        r100, tau100 = 0.0, float("nan")
    prec, rec, tp, fp = point(acc)

    # accepted loops: estimated relative pose vs ground truth
    pose_err_m = np.full(n, np.nan)
    pose_err_deg = np.full(n, np.nan)
    me_q, Eq = poses_at(keyframes, candidates.query_stamps_s, tol)
    me_m, Em = poses_at(keyframes, candidates.match_stamps_s, tol)
    EQ = np.full((n, 4, 4), np.nan)
    EM = np.full((n, 4, 4), np.nan)
    EQ[me_q], EM[me_m] = Eq, Em
    check = acc & me_q & me_m
    if check.any():
        rel_est = np.linalg.inv(EM[check]) @ EQ[check]
        rel_gt = np.linalg.inv(GM[check]) @ GQ[check]
        E = np.linalg.inv(rel_gt) @ rel_est
        pose_err_m[check] = np.linalg.norm(E[:, :3, 3], axis=1)
        pose_err_deg[check] = rotation_angle_deg(E[:, :3, :3])
    agrees = check & (pose_err_m <= params.loop_pose_max_error_m) & (pose_err_deg <= params.loop_pose_max_error_deg)

    return LoopEvaluation(
        candidates=n,
        accepted=int(accepted.sum()),
        candidates_with_gt=int(has_gt.sum()),
        true_candidates=int(is_true.sum()),
        true_positives=tp,
        false_positives=fp,
        precision=prec,
        recall=rec,
        recall_at_100_precision=r100,
        threshold_at_100_precision=tau100,
        keyframes=len(keyframes),
        keyframes_with_gt=int(mk.sum()),
        gt_loop_pairs=len(pairs),
        loop_queries=len(query_stamps),
        curve_thresholds=thresholds,
        curve_precision=curve_p,
        curve_recall=curve_r,
        is_true=is_true,
        pose_error_m=pose_err_m,
        pose_error_deg=pose_err_deg,
        pose_agrees=agrees,
        params=params,
    )
