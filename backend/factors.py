"""Factor-building helpers shared by the pose graph's modules: poses, sigmas, robust noise, chi-square."""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import X

from slam.config import BackendConfig
from slam.types import LoopConstraint


def pose3(T: np.ndarray) -> gtsam.Pose3:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"a pose must be a finite 4x4 matrix, got shape {T.shape}")
    return gtsam.Pose3(gtsam.Rot3.ClosestTo(T[:3, :3]), T[:3, 3].copy())


def chi2_at(factor, poses: dict[int, gtsam.Pose3]) -> float:
    """Chi-square of a Gaussian between factor at the keyframe poses given (by keyframe id):
    twice its GTSAM error."""
    values = gtsam.Values()
    for kf_id, pose in poses.items():
        values.insert(X(kf_id), pose)
    return float(2.0 * factor.error(values))


def checked_sigmas(sigmas: np.ndarray, what: str) -> np.ndarray:
    s = np.asarray(sigmas, dtype=np.float64).reshape(-1)
    if s.shape != (6,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ValueError(f"{what} sigmas must be 6 positive finite numbers (rad x3, m x3), got {sigmas!r}")
    return s


def robust(gaussian, kernel: str, width: float):
    """`gaussian` wrapped in the M-estimator `kernel` ("none", "cauchy", "huber", "dcs") of `width`."""
    est = gtsam.noiseModel.mEstimator
    if kernel == "none":
        return gaussian
    m_estimator = {"cauchy": est.Cauchy, "huber": est.Huber, "dcs": est.DCS}[kernel].Create(width)
    return gtsam.noiseModel.Robust.Create(m_estimator, gaussian)


def loop_factors(loop: LoopConstraint, config: BackendConfig):
    """(measured Pose3, sigmas, Gaussian factor, robust factor) of a loop constraint: a
    `BetweenFactorPose3` X(match) -> X(query); the Gaussian one checks residuals, the robust one
    (`loop_robust_kernel`) enters the graph."""
    sigmas = checked_sigmas(loop.sigmas, "loop")
    measured = pose3(loop.T_match_query)
    if loop.covariance is None:
        gaussian = gtsam.noiseModel.Diagonal.Sigmas(sigmas)
    else:  # correlated: PnP against a far wall trades rotation for translation
        gaussian = gtsam.noiseModel.Gaussian.Covariance(np.asarray(loop.covariance, np.float64))
    m, q = int(loop.match_kf), int(loop.query_kf)
    check = gtsam.BetweenFactorPose3(X(m), X(q), measured, gaussian)
    noise = robust(gaussian, config.loop_robust_kernel, config.loop_robust_width)
    return measured, sigmas, check, gtsam.BetweenFactorPose3(X(m), X(q), measured, noise)
