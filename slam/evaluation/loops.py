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
- *Pooled* over several runs (`pool_loop_evaluations`): the candidates of every run, each judged
  against its own run's ground truth, and the loop queries of every run, swept as one set: one
  precision-recall curve and one recall at 100 % precision for the whole suite.
- *Another system's detector* (`evaluate_detector_loops`): its candidates (all of them count as
  accepted) judged against a ground-truth trajectory as above, the frames being the ground truth's
  stamps; or (`evaluate_matrix_loops`) against a ground-truth match matrix as NewCollege and
  CityCentre publish it (entry i, j non-zero: image i revisits image j; taken both ways): a
  candidate (i, j) is true when entry (i, j) or (j, i) is set, the loop queries are the images i
  with a set entry for an earlier image j < i, and no time gap applies.
File reading lives in slam/evaluation/report.py, not here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from slam.config import EvaluationConfig
from slam.se3 import invert, relative, rotation_angle_deg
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
    scores: np.ndarray  # (N,) the candidates' scores
    judged: np.ndarray  # (N,) bool: accepted and with ground truth (the positives at the lowest threshold)
    query_ids: np.ndarray  # (N,) the loop query each candidate answers (0..loop_queries-1), -1 for none
    truth: str = "pose"  # "pose" (ground-truth poses) or "matrix" (a ground-truth match matrix)
    runs: int = 1  # runs (or detector files) pooled into this evaluation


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
    *,
    check_poses: bool = True,
) -> LoopEvaluation:
    """Score a run's verified loop candidates against ground truth (definitions: module docstring;
    thresholds and the stamp tolerance `association_max_dt_s` from `params`).
    `keyframes` are the run's (optimised) keyframe poses, `gt` the ground-truth trajectory;
    without `check_poses` (a detector that estimates no poses) no pose agreement is computed."""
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

    sweep = pr_sweep(scores, acc, is_true, cand_query, len(query_stamps))

    # accepted loops: estimated relative pose vs ground truth
    pose_err_m = np.full(n, np.nan)
    pose_err_deg = np.full(n, np.nan)
    me_q, Eq = poses_at(keyframes, candidates.query_stamps_s, tol)
    me_m, Em = poses_at(keyframes, candidates.match_stamps_s, tol)
    EQ = np.full((n, 4, 4), np.nan)
    EM = np.full((n, 4, 4), np.nan)
    EQ[me_q], EM[me_m] = Eq, Em
    check = acc & me_q & me_m & check_poses
    if check.any():
        rel_est = relative(EM[check], EQ[check])
        rel_gt = relative(GM[check], GQ[check])
        E = invert(rel_gt) @ rel_est
        pose_err_m[check] = np.linalg.norm(E[:, :3, 3], axis=1)
        pose_err_deg[check] = rotation_angle_deg(E[:, :3, :3])
    agrees = check & (pose_err_m <= params.loop_pose_max_error_m) & (pose_err_deg <= params.loop_pose_max_error_deg)

    return LoopEvaluation(
        candidates=n,
        accepted=int(accepted.sum()),
        candidates_with_gt=int(has_gt.sum()),
        true_candidates=int(is_true.sum()),
        **sweep,
        keyframes=len(keyframes),
        keyframes_with_gt=int(mk.sum()),
        gt_loop_pairs=len(pairs),
        loop_queries=len(query_stamps),
        is_true=is_true,
        pose_error_m=pose_err_m,
        pose_error_deg=pose_err_deg,
        pose_agrees=agrees,
        params=params,
        scores=scores,
        judged=acc,
        query_ids=cand_query,
    )


def pr_sweep(
    scores: np.ndarray, judged: np.ndarray, is_true: np.ndarray, query_ids: np.ndarray, loop_queries: int
) -> dict:
    """Precision/recall as the score threshold sweeps over the judged candidates' scores (module
    docstring): the curve, the operating point (every judged candidate) and recall at 100 %
    precision, as the LoopEvaluation fields of those names."""
    scores = np.asarray(scores, dtype=np.float64)

    def point(mask: np.ndarray) -> tuple[float, float, int, int]:
        tp = int(np.sum(mask & is_true))
        fp = int(np.sum(mask & ~is_true))
        prec = tp / (tp + fp) if tp + fp else float("nan")
        found = np.unique(query_ids[mask & is_true & (query_ids >= 0)])
        rec = len(found) / loop_queries if loop_queries else float("nan")
        return prec, rec, tp, fp

    thresholds = np.unique(scores[judged])[::-1]
    curve = [point(judged & (scores >= tau)) for tau in thresholds]
    curve_p = np.array([c[0] for c in curve])
    curve_r = np.array([c[1] for c in curve])
    perfect = np.nonzero(curve_p == 1.0)[0]
    if len(perfect):
        recall_p = np.nan_to_num(curve_r[perfect])  # NaN when no keyframe has a true partner
        r100 = float(recall_p.max())
        # the lowest threshold reaching that recall at precision 1
        tau100 = float(thresholds[perfect[recall_p == r100]].min())
    else:
        r100, tau100 = 0.0, float("nan")
    prec, rec, tp, fp = point(judged)
    return dict(true_positives=tp, false_positives=fp, precision=prec, recall=rec,
                recall_at_100_precision=r100, threshold_at_100_precision=tau100,
                curve_thresholds=thresholds, curve_precision=curve_p, curve_recall=curve_r)


def pool_loop_evaluations(evaluations: Sequence[LoopEvaluation]) -> LoopEvaluation:
    """Several runs' evaluations as one (module docstring): counts summed, candidates
    concatenated, each run's loop queries kept apart, the threshold sweep over all of them."""
    if not evaluations:
        raise ValueError("no evaluation to pool")
    offsets = np.cumsum([0] + [ev.loop_queries for ev in evaluations[:-1]])
    query_ids = np.concatenate([np.where(ev.query_ids >= 0, ev.query_ids + off, -1)
                                for ev, off in zip(evaluations, offsets)]).astype(int)

    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(ev, name) for ev in evaluations])

    def total(name: str) -> int:
        return int(sum(getattr(ev, name) for ev in evaluations))

    scores, judged, is_true = cat("scores"), cat("judged"), cat("is_true")
    loop_queries = total("loop_queries")
    truths = {ev.truth for ev in evaluations}
    return LoopEvaluation(
        candidates=total("candidates"), accepted=total("accepted"),
        candidates_with_gt=total("candidates_with_gt"), true_candidates=total("true_candidates"),
        **pr_sweep(scores, judged, is_true, query_ids, loop_queries),
        keyframes=total("keyframes"), keyframes_with_gt=total("keyframes_with_gt"),
        gt_loop_pairs=total("gt_loop_pairs"), loop_queries=loop_queries,
        is_true=is_true, pose_error_m=cat("pose_error_m"), pose_error_deg=cat("pose_error_deg"),
        pose_agrees=cat("pose_agrees"), params=evaluations[0].params,
        scores=scores, judged=judged, query_ids=query_ids,
        truth=truths.pop() if len(truths) == 1 else "pose and matrix", runs=total("runs"),
    )


def evaluate_detector_loops(candidates: LoopCandidates, gt: Trajectory, params: EvaluationConfig) -> LoopEvaluation:
    """Another system's loop candidates (every one counts as accepted) against a ground-truth
    trajectory: truth by pose distance, loop queries among the ground truth's stamps."""
    every = LoopCandidates(candidates.query_stamps_s, candidates.match_stamps_s, candidates.scores,
                           candidates.inliers, np.ones(len(candidates), dtype=bool))
    return evaluate_loops(every, gt, gt, params, check_poses=False)


def evaluate_matrix_loops(
    query_index: np.ndarray, match_index: np.ndarray, scores: np.ndarray, matrix: np.ndarray, params: EvaluationConfig
) -> LoopEvaluation:
    """Another system's loop candidates as image indices (0-based) against a ground-truth match
    matrix (module docstring); every candidate counts as accepted. An index outside the matrix
    raises ValueError."""
    n = len(scores)
    truth = np.asarray(matrix) != 0
    if truth.ndim != 2 or truth.shape[0] != truth.shape[1]:
        raise ValueError(f"the match matrix must be square, got shape {truth.shape}")
    truth = truth | truth.T
    size = truth.shape[0]
    q = np.asarray(query_index, dtype=int)
    m = np.asarray(match_index, dtype=int)
    outside = (q < 0) | (q >= size) | (m < 0) | (m >= size)
    if outside.any():
        k = int(np.nonzero(outside)[0][0])
        raise ValueError(f"candidate {k + 1} ({q[k]}, {m[k]}) is outside the {size}x{size} match matrix")
    is_true = truth[q, m] if n else np.zeros(0, dtype=bool)
    earlier = np.tril(truth, k=-1)  # (i, j) with j < i
    queries = np.nonzero(earlier.any(axis=1))[0]
    query_of = np.full(size, -1)
    query_of[queries] = np.arange(len(queries))
    judged = np.ones(n, dtype=bool)
    nan = np.full(n, np.nan)
    return LoopEvaluation(
        candidates=n, accepted=n, candidates_with_gt=n, true_candidates=int(is_true.sum()),
        **pr_sweep(np.asarray(scores, dtype=np.float64), judged, is_true, query_of[q] if n else np.zeros(0, int), len(queries)),
        keyframes=size, keyframes_with_gt=size, gt_loop_pairs=int(earlier.sum()), loop_queries=len(queries),
        is_true=is_true, pose_error_m=nan, pose_error_deg=nan.copy(), pose_agrees=np.zeros(n, dtype=bool),
        params=params, scores=np.asarray(scores, dtype=np.float64), judged=judged,
        query_ids=query_of[q] if n else np.zeros(0, int), truth="matrix",
    )
