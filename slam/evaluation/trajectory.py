"""Trajectory error metrics, pure functions: stamp association, Umeyama alignment, ATE and RPE.

The numbers follow evo and the TUM RGB-D tools: `evo_ape tum GT EST -a` (translation part, SE(3)
Umeyama alignment without scale) gives the ATE here, `evo_rpe tum GT EST --all_pairs -d N -u f`
(translation part / rotation angle in degrees) the RPE over N poses. File reading lives in
slam/evaluation/report.py, not here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam.se3 import invert, relative, rotation_angle_deg, umeyama_alignment
from slam.trajectory import associate_stamps
from slam.types import Trajectory


def associate(stamps_a_s: np.ndarray, stamps_b_s: np.ndarray, max_dt_s: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one stamp association as in the TUM tools (`slam.trajectory.associate_stamps`),
    as index arrays (ia, ib) ordered by `stamps_a_s`."""
    matches = associate_stamps(stamps_a_s, stamps_b_s, max_dt_s)
    ia = np.array([i for i, _ in matches], dtype=int)
    ib = np.array([j for _, j in matches], dtype=int)
    return ia, ib


def relative_pose_errors(
    T_gt: np.ndarray, T_est: np.ndarray, pairs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """RPE of index pairs (i, j) (TUM RGB-D paper): E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j).
    Returns (translation errors m, rotation errors deg), one per pair."""
    if len(pairs) == 0:
        return np.zeros(0), np.zeros(0)
    i, j = pairs[:, 0], pairs[:, 1]
    Q_rel = relative(T_gt[i], T_gt[j])
    P_rel = relative(T_est[i], T_est[j])
    E = invert(Q_rel) @ P_rel
    return np.linalg.norm(E[:, :3, 3], axis=1), rotation_angle_deg(E[:, :3, :3])


def pairs_by_frames(n: int, delta: int) -> np.ndarray:
    """All index pairs (i, i + delta), as evo's `all_pairs=True` and the TUM tools."""
    i = np.arange(max(n - delta, 0))
    return np.stack([i, i + delta], axis=1) if len(i) else np.zeros((0, 2), dtype=int)


def pairs_by_time(stamps_s: np.ndarray, delta_s: float, max_dt_s: float) -> np.ndarray:
    """Index pairs (i, j): j is the pose whose stamp is closest to stamps[i] + delta_s, kept when
    that stamp is within `max_dt_s` of it (increasing stamps)."""
    t = np.asarray(stamps_s, dtype=np.float64)
    if len(t) < 2:
        return np.zeros((0, 2), dtype=int)
    target = t + delta_s
    k = np.clip(np.searchsorted(t, target), 1, len(t) - 1)
    j = np.where(np.abs(t[k - 1] - target) <= np.abs(t[k] - target), k - 1, k)
    keep = (np.abs(t[j] - target) <= max_dt_s) & (j > np.arange(len(t)))
    return np.stack([np.nonzero(keep)[0], j[keep]], axis=1)


def _rmse(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2))) if len(x) else float("nan")


@dataclass(frozen=True)
class TrajectoryMetrics:
    """ATE after alignment and RPE of an estimate against ground truth (metres, degrees)."""

    ate_rmse_m: float
    ate_mean_m: float
    ate_median_m: float
    ate_max_m: float
    ate_std_m: float
    rpe_trans_rmse_m: float  # over `rpe_delta_frames` poses
    rpe_rot_rmse_deg: float
    rpe_delta_frames: int
    rpe_pairs: int
    rpe_time_trans_rmse_m: float  # over `rpe_delta_s` seconds (NaN when no pair that far apart)
    rpe_time_rot_rmse_deg: float
    rpe_delta_s: float
    rpe_time_pairs: int
    matched: int  # associated pose pairs
    est_count: int
    gt_count: int
    with_scale: bool
    scale: float  # 1.0 unless Sim(3)
    T_gt_est: np.ndarray  # (4, 4) alignment applied to the estimate (rotation * scale, translation)
    aligned: Trajectory  # the matched estimate poses after alignment, at the estimate's stamps
    ate_errors_m: np.ndarray  # (matched,) per-pose position error


def evaluate_trajectory(
    est: Trajectory,
    gt: Trajectory,
    max_dt_s: float = 0.02,
    *,
    with_scale: bool = False,
    rpe_delta_frames: int = 1,
    rpe_delta_s: float = 1.0,
) -> TrajectoryMetrics:
    """Associate stamps (`associate`, within `max_dt_s`), align the matched estimate positions
    to the ground truth (Umeyama SE(3), or Sim(3) with `with_scale`), and compute ATE (position
    error after alignment) and RPE (unaffected by the alignment; pairs over `rpe_delta_frames`
    matched poses and over `rpe_delta_s` seconds). Raises ValueError when fewer than 3 poses match."""
    ie, ig = associate(est.stamps_s, gt.stamps_s, max_dt_s)
    if len(ie) < 3:
        raise ValueError(
            f"only {len(ie)} of {len(est)} estimated poses have a ground-truth stamp within "
            f"{max_dt_s} s (need 3)"
        )
    P = est.T_world_cam[ie]
    Q = gt.T_world_cam[ig]
    R, t, s = umeyama_alignment(P[:, :3, 3], Q[:, :3, 3], with_scale)
    S = np.eye(4)
    S[:3, :3] = s * R
    S[:3, 3] = t
    aligned = np.array(P)
    aligned[:, :3, :3] = R @ P[:, :3, :3]
    aligned[:, :3, 3] = (s * (R @ P[:, :3, 3].T)).T + t
    err = np.linalg.norm(aligned[:, :3, 3] - Q[:, :3, 3], axis=1)

    pairs_f = pairs_by_frames(len(ie), rpe_delta_frames)
    tr_f, rot_f = relative_pose_errors(Q, _scaled(P, s), pairs_f)
    pairs_t = pairs_by_time(est.stamps_s[ie], rpe_delta_s, max_dt_s)
    tr_t, rot_t = relative_pose_errors(Q, _scaled(P, s), pairs_t)
    return TrajectoryMetrics(
        ate_rmse_m=_rmse(err),
        ate_mean_m=float(err.mean()),
        ate_median_m=float(np.median(err)),
        ate_max_m=float(err.max()),
        ate_std_m=float(err.std()),
        rpe_trans_rmse_m=_rmse(tr_f),
        rpe_rot_rmse_deg=_rmse(rot_f),
        rpe_delta_frames=rpe_delta_frames,
        rpe_pairs=len(pairs_f),
        rpe_time_trans_rmse_m=_rmse(tr_t),
        rpe_time_rot_rmse_deg=_rmse(rot_t),
        rpe_delta_s=rpe_delta_s,
        rpe_time_pairs=len(pairs_t),
        matched=len(ie),
        est_count=len(est),
        gt_count=len(gt),
        with_scale=with_scale,
        scale=s,
        T_gt_est=S,
        aligned=Trajectory(est.stamps_s[ie].copy(), aligned),
        ate_errors_m=err,
    )


def _scaled(T: np.ndarray, s: float) -> np.ndarray:
    """Poses with translations scaled by s (the Sim(3) estimate's metric RPE)."""
    if s == 1.0:
        return T
    out = np.array(T)
    out[:, :3, 3] *= s
    return out
