"""Camera pose from 3D-2D correspondences: PnP RANSAC, Gauss-Newton refinement, covariance.

Pose convention: `T_cam_ref` maps points of the reference frame into the camera that observed the
pixels. Perturbations are on the left, `T = exp(xi) T_cam_ref` with xi = (rotation rad, translation m);
for the inverse `T_ref_cam` this is the right perturbation by -xi, which is the tangent space
GTSAM's BetweenFactorPose3(ref, cam) uses, so the covariance carries over as it is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from slam import se3
from slam.config import DepthNoiseConfig


def project(T_cam_ref: np.ndarray, points_ref_m: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N,2) of reference points seen by the camera, and their depth (N,) in it."""
    P = se3.transform_points(T_cam_ref, points_ref_m)
    z = P[:, 2]
    zs = np.where(np.abs(z) < 1e-9, 1e-9, z)
    uv = np.empty((len(P), 2))
    uv[:, 0] = K[0, 0] * P[:, 0] / zs + K[0, 2]
    uv[:, 1] = K[1, 1] * P[:, 1] / zs + K[1, 2]
    return uv, z


@dataclass(frozen=True)
class PnPResult:
    T_cam_ref: np.ndarray  # (4,4)
    inliers: np.ndarray  # (M,) indices into the correspondences given
    covariance: np.ndarray  # (6,6) of the left perturbation (rot rad, trans m)
    rms_px: float  # RMS reprojection error of the inliers, px
    depth_refused: bool = False  # the camera's depth was refused by the pose check (`depth_max_pose_chi2`)

    @property
    def num_inliers(self) -> int:
        return len(self.inliers)


def refine_pose(
    T_cam_ref: np.ndarray,
    points_ref_m: np.ndarray,
    pixels_px: np.ndarray,
    K: np.ndarray,
    level_scale: np.ndarray,
    iterations: int,
    huber_px: float,
    points_cam_m: np.ndarray | None = None,
    depth_noise: DepthNoiseConfig | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gauss-Newton with Huber weights on the reprojection error (scaled by pyramid level; pixel
    residuals count as whitened with a 1 px sigma). With `points_cam_m` (the same points measured
    in the camera by its own depth, NaN where none) and the depth camera's `depth_noise`, each
    such point also adds the 3D residual T p_ref - p_cam, whitened by its depth sigma and Huber-weighted at 2 sigma: depth on both sides then fixes translation,
    which pixels alone tie to rotation. Returns (T_cam_ref, 6x6 covariance, per-point error px)."""
    T = T_cam_ref.copy()
    fx, fy = K[0, 0], K[1, 1]
    info = 1.0 / level_scale**2
    H = np.eye(6)
    use3 = None
    if points_cam_m is not None and depth_noise is not None:
        use3 = np.all(np.isfinite(points_cam_m), axis=1)
        if use3.sum() < 3:
            use3 = None
        else:
            Q = points_cam_m[use3]
            info3 = 1.0 / depth_noise.sigma_m(Q[:, 2]) ** 2
    for it in range(iterations + 1):
        P = se3.transform_points(T, points_ref_m)
        z = np.maximum(P[:, 2], 1e-6)
        iz = 1.0 / z
        u = fx * P[:, 0] * iz + K[0, 2]
        v = fy * P[:, 1] * iz + K[1, 2]
        r = np.stack([u - pixels_px[:, 0], v - pixels_px[:, 1]], axis=1)  # (N,2)
        err = np.sqrt(np.sum(r**2, axis=1) * info)
        w = info * np.where(err <= huber_px, 1.0, huber_px / np.maximum(err, 1e-12))
        # d(u,v)/dP (N,2,3) and dP/dxi = [-[P]x, I] (N,3,6)
        X, Y = P[:, 0], P[:, 1]
        Ju = np.zeros((len(P), 2, 6))
        # rotation part: du/dP @ -[P]x ; translation part: du/dP
        Ju[:, 0, 0] = -fx * X * Y * iz**2
        Ju[:, 0, 1] = fx * (1 + X**2 * iz**2)
        Ju[:, 0, 2] = -fx * Y * iz
        Ju[:, 0, 3] = fx * iz
        Ju[:, 0, 5] = -fx * X * iz**2
        Ju[:, 1, 0] = -fy * (1 + Y**2 * iz**2)
        Ju[:, 1, 1] = fy * X * Y * iz**2
        Ju[:, 1, 2] = fy * X * iz
        Ju[:, 1, 4] = fy * iz
        Ju[:, 1, 5] = -fy * Y * iz**2
        J = Ju.reshape(-1, 6)
        w2 = np.repeat(w, 2)
        Jw = J * w2[:, None]
        H = Jw.T @ J
        g = Jw.T @ r.reshape(-1)
        if use3 is not None:
            P3 = P[use3]
            r3 = P3 - Q  # (M,3)
            e3 = np.sqrt(np.sum(r3**2, axis=1) * info3)
            w3 = info3 * np.where(e3 <= 2.0, 1.0, 2.0 / np.maximum(e3, 1e-12))
            J3 = np.zeros((len(P3), 3, 6))
            # -[P]x, rows x, y, z
            J3[:, 0, 1], J3[:, 0, 2] = P3[:, 2], -P3[:, 1]
            J3[:, 1, 0], J3[:, 1, 2] = -P3[:, 2], P3[:, 0]
            J3[:, 2, 0], J3[:, 2, 1] = P3[:, 1], -P3[:, 0]
            J3[:, :, 3:] = np.eye(3)
            J3 = J3.reshape(-1, 6)
            J3w = J3 * np.repeat(w3, 3)[:, None]
            H = H + J3w.T @ J3
            g = g + J3w.T @ r3.reshape(-1)
        if it == iterations:
            break
        try:
            dx = -np.linalg.solve(H + 1e-9 * np.eye(6), g)
        except np.linalg.LinAlgError:
            break
        T = se3.exp(dx) @ T
        if np.linalg.norm(dx) < 1e-9:
            break
    n = len(points_ref_m)
    sigma2 = float(np.sum(w * np.sum(r**2, axis=1))) / max(2 * n - 6, 1)
    try:
        cov = sigma2 * np.linalg.inv(H)
    except np.linalg.LinAlgError:
        cov = np.eye(6)
    err_px = np.sqrt(np.sum(r**2, axis=1))
    return T, cov, err_px


def pose_chi2(T_a: np.ndarray, T_b: np.ndarray, cov_b: np.ndarray) -> float:
    """Squared Mahalanobis distance of pose `T_a` from `T_b` under `cov_b`, the 6x6 covariance of
    `T_b`'s left perturbation (`refine_pose`'s): xi^T cov_b^-1 xi with T_a = exp(xi) T_b."""
    xi = se3.log(T_a @ se3.invert(T_b))
    try:
        return float(xi @ np.linalg.solve(cov_b, xi))
    except np.linalg.LinAlgError:
        return math.inf


def depth_agrees(
    T_cam_ref: np.ndarray, points_ref_m: np.ndarray, points_cam_m: np.ndarray, depth_noise: DepthNoiseConfig, max_median_sigma: float
) -> bool:
    """Whether the reference points moved by `T_cam_ref` meet the camera's own 3D points (NaN =
    none) to a median of `max_median_sigma` sigmas of the depth camera's noise."""
    Q = points_cam_m
    ok = np.all(np.isfinite(Q), axis=1)
    if ok.sum() < 3:
        return False
    P = se3.transform_points(T_cam_ref, points_ref_m[ok])
    e = np.linalg.norm(P - Q[ok], axis=1) / depth_noise.sigma_m(Q[ok, 2])
    return bool(np.median(e) <= max_median_sigma)


def solve_pnp(
    points_ref_m: np.ndarray,
    pixels_px: np.ndarray,
    K: np.ndarray,
    *,
    level_scale: np.ndarray | None = None,
    reprojection_px: float = 3.0,
    iterations: int = 100,
    confidence: float = 0.99,
    refine_iterations: int = 8,
    huber_px: float = 2.0,
    min_inliers: int = 6,
    T_guess: np.ndarray | None = None,
    points_cam_m: np.ndarray | None = None,
    depth_noise: DepthNoiseConfig | None = None,
    depth_max_median_sigma: float = 2.0,
    depth_max_pose_chi2: float = math.inf,
) -> PnPResult | None:
    """PnP RANSAC (AP3P samples) then Gauss-Newton on the inliers (pixels only, inliers
    re-selected); None when it fails. `T_guess` (a prior T_cam_ref) seeds RANSAC with the
    iterative solver. `points_cam_m` and `depth_noise` add the camera's own depth to the last
    refinement (see `refine_pose`) when the two depths agree at the pixels' pose (a median 3D
    residual of at most `depth_max_median_sigma` sigmas) and the pose with depth lies within
    `depth_max_pose_chi2` (`pose_chi2`) of the pixels-only pose."""
    n = len(points_ref_m)
    if n < max(min_inliers, 6):
        return None
    if level_scale is None:
        level_scale = np.ones(n)
    obj = np.ascontiguousarray(points_ref_m, dtype=np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(pixels_px, dtype=np.float64).reshape(-1, 1, 2)
    try:
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            obj,
            img,
            K,
            None,
            iterationsCount=iterations,
            reprojectionError=reprojection_px,
            confidence=confidence,
            flags=cv2.SOLVEPNP_AP3P,
        )
    except cv2.error:
        ok = False
    T0 = None
    if ok and inl is not None and len(inl) >= 4:
        T0 = np.eye(4)
        T0[:3, :3] = cv2.Rodrigues(rvec)[0]
        T0[:3, 3] = tvec.ravel()
    candidates = [T for T in (T0, T_guess) if T is not None]
    if not candidates:
        return None
    # the better of RANSAC's pose and the prior (by inlier count) seeds the refinement
    best = None
    for T in candidates:
        uv, z = project(T, points_ref_m, K)
        e = np.linalg.norm(uv - pixels_px, axis=1) / level_scale
        m = (e < reprojection_px) & (z > 0)
        if best is None or m.sum() > best[1].sum():
            best = (T, m)
    T, mask = best
    return refine_inliers(
        T, points_ref_m, pixels_px, K, level_scale, mask, reprojection_px=reprojection_px, refine_iterations=refine_iterations,
        huber_px=huber_px, min_inliers=min_inliers, points_cam_m=points_cam_m, depth_noise=depth_noise,
        depth_max_median_sigma=depth_max_median_sigma, depth_max_pose_chi2=depth_max_pose_chi2,
    )


def refine_inliers(
    T_cam_ref: np.ndarray,
    points_ref_m: np.ndarray,
    pixels_px: np.ndarray,
    K: np.ndarray,
    level_scale: np.ndarray,
    mask: np.ndarray,
    *,
    reprojection_px: float,
    refine_iterations: int,
    huber_px: float,
    min_inliers: int,
    points_cam_m: np.ndarray | None = None,
    depth_noise: DepthNoiseConfig | None = None,
    depth_max_median_sigma: float = 2.0,
    depth_max_pose_chi2: float = math.inf,
) -> PnPResult | None:
    """From a pose and its inlier `mask` (RANSAC's, or every match near a predicted pose):
    Gauss-Newton on the inliers (pixels only), inliers re-selected within `reprojection_px`,
    twice; then the last refinement, with the camera's own 3D points when the two depths agree
    and the pose they give stays near the pixels' (see `solve_pnp`). None with fewer than
    `min_inliers` inliers."""
    T = T_cam_ref
    if mask.sum() < max(min_inliers, 6):
        return None
    for _ in range(2):  # refine on the inliers, re-select inliers, refine again (pixels only)
        T, cov, _ = refine_pose(T, points_ref_m[mask], pixels_px[mask], K, level_scale[mask], refine_iterations, huber_px)
        uv, z = project(T, points_ref_m, K)
        e = np.linalg.norm(uv - pixels_px, axis=1) / level_scale
        new_mask = (e < reprojection_px) & (z > 0)
        if new_mask.sum() < max(min_inliers, 6):
            return None
        if np.array_equal(new_mask, mask):
            break
        mask = new_mask
    if points_cam_m is not None and depth_noise is not None and not depth_agrees(
        T, points_ref_m[mask], points_cam_m[mask], depth_noise, depth_max_median_sigma
    ):
        points_cam_m = None  # the two depths disagree at the pixels' pose (out of sync, misregistered): pixels only
    T_px, cov_px = T, cov  # the pixels' pose and its covariance
    T, cov, err = refine_pose(
        T, points_ref_m[mask], pixels_px[mask], K, level_scale[mask], refine_iterations, huber_px,
        None if points_cam_m is None else points_cam_m[mask], depth_noise,
    )
    refused = points_cam_m is not None and pose_chi2(T, T_px, cov_px) > depth_max_pose_chi2
    if refused:  # the depth pulls the pose far beyond what the pixels allow (depth of another instant): pixels only
        T, cov, err = refine_pose(T_px, points_ref_m[mask], pixels_px[mask], K, level_scale[mask], refine_iterations, huber_px)
    inliers = np.flatnonzero(mask)
    rms = float(np.sqrt(np.mean(err**2)))
    return PnPResult(T, inliers, cov, rms, refused)


def sigmas_from_covariance(cov: np.ndarray, scale: float, min_rot_rad: float, min_trans_m: float) -> np.ndarray:
    """(6,) 1-sigma values, rotation first, scaled and floored."""
    s = np.sqrt(np.clip(np.diag(cov), 0.0, None)) * scale
    s[:3] = np.maximum(s[:3], min_rot_rad)
    s[3:] = np.maximum(s[3:], min_trans_m)
    return s


def rigid_transform(P_ref: np.ndarray, P_cam: np.ndarray) -> np.ndarray:
    """Least-squares rigid T_cam_ref (Kabsch/Umeyama without scale) with P_cam ~ T_cam_ref P_ref."""
    return rigid_transforms(P_ref[None], P_cam[None])[0]


def rigid_transforms(P_ref: np.ndarray, P_cam: np.ndarray) -> np.ndarray:
    """`rigid_transform` of each of K point sets at once: (K, n, 3) each -> (K, 4, 4)."""
    mr, mc = P_ref.mean(axis=1, keepdims=True), P_cam.mean(axis=1, keepdims=True)  # (K, 1, 3)
    U, _, Vt = np.linalg.svd((P_cam - mc).transpose(0, 2, 1) @ (P_ref - mr))
    U[np.linalg.det(U) * np.linalg.det(Vt) < 0, :, 2] *= -1.0  # a reflection: flip the weakest axis
    T = np.zeros((len(U), 4, 4))
    T[:, :3, :3] = U @ Vt
    T[:, :3, 3] = (mc - mr @ T[:, :3, :3].transpose(0, 2, 1))[:, 0]
    T[:, 3, 3] = 1.0
    return T


def depth_agreement(T_cam_ref: np.ndarray, P_ref: np.ndarray, P_cam: np.ndarray, ratio: float) -> np.ndarray:
    """Mask of 3D correspondences whose points agree under T_cam_ref within `ratio` of the depth:
    (N,) for one pose (4, 4), (K, N) for a stack of poses (K, 4, 4)."""
    R, t = T_cam_ref[..., :3, :3], T_cam_ref[..., None, :3, 3]
    r = P_ref @ np.swapaxes(R, -1, -2) + t - P_cam  # residuals, m
    return np.einsum("...i,...i->...", r, r) <= (ratio * np.maximum(P_cam[:, 2], 1e-6)) ** 2


def rigid_ransac(
    P_ref: np.ndarray, P_cam: np.ndarray, ratio: float, iterations: int, min_inliers: int
) -> np.ndarray | None:
    """3D-3D RANSAC (3-point Kabsch samples, a fixed seed so runs repeat exactly), refit on the
    inliers: T_cam_ref, or None with fewer than `min_inliers` agreeing within `ratio` of depth.
    Unlike PnP on a distant plane it has no two-fold ambiguity: depth fixes the plane's pose.
    All hypotheses are fitted and scored at once (the first with the most inliers wins)."""
    n = len(P_ref)
    if n < max(min_inliers, 3):
        return None
    rng = np.random.default_rng(0)
    samples = np.array([rng.choice(n, 3, replace=False) for _ in range(iterations)])
    A, B = P_ref[samples], P_cam[samples]  # (K, 3, 3)
    good = np.linalg.norm(np.cross(A[:, 1] - A[:, 0], A[:, 2] - A[:, 0]), axis=1) >= 1e-4
    if not np.any(good):
        return None
    agree = depth_agreement(rigid_transforms(A[good], B[good]), P_ref, P_cam, ratio)  # (K, n)
    counts = agree.sum(axis=1)
    k = int(np.argmax(counts))
    if counts[k] < min_inliers:
        return None
    best = agree[k]
    T = rigid_transform(P_ref[best], P_cam[best])
    m = depth_agreement(T, P_ref, P_cam, ratio)
    return rigid_transform(P_ref[m], P_cam[m]) if m.sum() >= 3 else T
