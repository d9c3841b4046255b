"""Rigid transforms: the project's one SE(3) module (base layer, imports only numpy and scipy).

Poses are 4x4 homogeneous matrices named `T_a_b`: they map points of frame b into frame a
(`p_a = T_a_b @ p_b`), so `T_a_c = T_a_b @ T_b_c`. Twists are xi = (rotation vector rad,
translation m), perturbing on the left: `T = exp(xi) @ T0` (frontend/pnp.py explains why this
is the tangent space GTSAM's BetweenFactorPose3 uses). Functions that take stacks accept
(..., 4, 4) or (..., 3, 3) arrays.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def skew(w: np.ndarray) -> np.ndarray:
    """Cross-product matrices of 3-vectors, (..., 3) -> (..., 3, 3): skew(w) @ v = w x v."""
    w = np.asarray(w, np.float64)
    if w.shape == (3,):  # one vector (the odometry's Gauss-Newton steps): the same entries, built directly
        x, y, z1 = w
        return np.array([[0.0, -z1, y], [z1, 0.0, -x], [-y, x, 0.0]])
    z = np.zeros(w.shape[:-1])
    return np.stack([np.stack([z, -w[..., 2], w[..., 1]], -1), np.stack([w[..., 2], z, -w[..., 0]], -1),
                     np.stack([-w[..., 1], w[..., 0], z], -1)], -2)


def exp(xi: np.ndarray) -> np.ndarray:
    """4x4 transform of the twist xi = (rotation vector rad, translation m)."""
    w, v = xi[:3], xi[3:]
    theta = float(np.linalg.norm(w))
    W = skew(w)
    I = np.eye(3)
    if theta < 1e-10:
        R = I + W
        V = I + 0.5 * W
    else:
        a = np.sin(theta) / theta
        b = (1 - np.cos(theta)) / theta**2
        c = (1 - a) / theta**2
        R = I + a * W + b * W @ W  # (b W) @ W, as before: the same rounding
        V = I + b * W + c * W @ W
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = V @ v
    return T


def log(T: np.ndarray) -> np.ndarray:
    """Twist (rotation vector rad, translation m) of a 4x4 transform; the inverse of `exp`."""
    R = T[:3, :3]
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    theta = float(np.arccos(c))
    if theta < 1e-10:
        w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
        V = np.eye(3) + 0.5 * skew(w)
    else:
        w = theta / (2 * np.sin(theta)) * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        W = skew(w)
        b = (1 - np.cos(theta)) / theta**2
        cc = (1 - np.sin(theta) / theta) / theta**2
        V = np.eye(3) + b * W + cc * W @ W
    return np.concatenate([w, np.linalg.solve(V, T[:3, 3])])


def mahalanobis(T_correction: np.ndarray, sigmas: np.ndarray) -> float:
    """Size of a small transform in multiples of per-axis `sigmas` (rotation rad x3, translation
    m x3, the order of `log`): sqrt(sum((log(T) / sigmas)^2))."""
    return float(np.sqrt(np.sum((log(T_correction) / np.asarray(sigmas, np.float64)) ** 2)))


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform or of a stack of them (..., 4, 4): (R^T, -R^T t)."""
    T = np.asarray(T, dtype=np.float64)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    Ti = np.zeros_like(T)
    Ti[..., :3, :3] = Rt
    Ti[..., :3, 3] = -(Rt @ T[..., :3, 3:4])[..., 0]
    Ti[..., 3, 3] = 1.0
    return Ti


def relative(T_w_a: np.ndarray, T_w_b: np.ndarray) -> np.ndarray:
    """T_a_b = T_w_a^-1 T_w_b, for single poses or stacks."""
    return invert(T_w_a) @ T_w_b


def from_rotation_translation(R: np.ndarray, t_m: np.ndarray) -> np.ndarray:
    """4x4 transform of a rotation matrix and a translation (m)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t_m, dtype=np.float64).reshape(3)
    return T


def rotation_angle_rad(T: np.ndarray) -> float:
    """Angle (rad, 0..pi) of a 4x4 transform's (or a 3x3 matrix's) rotation, from atan2(sin, cos):
    arccos of the trace alone cannot tell angles below ~2e-8 rad from 0 (a last-bit change of the
    trace near 3 reads as 2e-8 or 3e-8 rad, whichever BLAS kernel made the product)."""
    R = np.asarray(T)[:3, :3]
    sin2 = np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])  # 2 sin(angle)
    return float(np.arctan2(sin2, np.trace(R) - 1.0))  # (trace - 1) = 2 cos(angle)


def rotation_angle_deg(R: np.ndarray) -> np.ndarray:
    """Angle of the rotation(s) R ((3,3) or (N,3,3)), degrees, via the logarithm map."""
    return np.rad2deg(np.linalg.norm(Rotation.from_matrix(R).as_rotvec(), axis=-1))


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """(N, 3) points of frame b in frame a."""
    return points_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def umeyama_alignment(
    src_m: np.ndarray, dst_m: np.ndarray, with_scale: bool = False
) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares (R, t, s) with dst ~ s R src + t for (N, 3) point sets (Umeyama 1991);
    s = 1 unless `with_scale` (Sim(3))."""
    src = np.asarray(src_m, dtype=np.float64)
    dst = np.asarray(dst_m, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise ValueError(f"need two (N, 3) point sets, got {src.shape} and {dst.shape}")
    n = len(src)
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - mu_s, dst - mu_d
    var_s = float((xs**2).sum() / n)
    cov = xd.T @ xs / n
    U, d, Vt = np.linalg.svd(cov)
    if np.count_nonzero(d > np.finfo(d.dtype).eps) < 2:
        raise ValueError("degenerate point set (all points on a line or one point): no alignment")
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    s = float(np.trace(np.diag(d) @ S) / var_s) if with_scale else 1.0
    t = mu_d - s * R @ mu_s
    return R, t, s
