"""Semi-dense direct alignment of a tracked frame with its keyframe (`dense.frame_method: direct`).

The pixels of the keyframe with a strong intensity gradient and depth are lifted into 3D once
per keyframe. A frame's pose in the keyframe is then found by Gauss-Newton on two residuals of
each such point, coarse to fine on a two-level pyramid of the frame: the frame's intensity
where the point projects minus the keyframe's (photometric), and the frame's depth there minus
the point's depth in the frame (geometric, its sigma the run's `depth_noise` at that depth), each divided by its sigma and weighted by Huber's
kernel. The Jacobians are analytic (left perturbation of T_cam_kf, rotation first); the frame's
intensity, depth and their gradients are read at the projections with `cv2.remap`.

Open3D's RGB-D odometry (frontend/dense.py) does the same over every pixel and rebuilds its
pyramids on each call: about 100 ms per frame on this project's CPUs, where this is a few ms,
which is what makes refining every frame affordable.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from frontend.alignment_gate import correction_believed
from frontend.depth_images import downsample_depth
from slam.config import DenseConfig, DepthNoiseConfig
from slam.se3 import exp, invert, rotation_angle_rad
from slam.types import CameraIntrinsics


@dataclass(frozen=True)
class _Level:
    """One pyramid level of an image: grey in [0, 1] and its gradients (per pixel) as one
    3-channel image; depth in m (0 = none, and across a depth edge), its gradients and a
    1/0 depth mask as one 4-channel image; the camera at this level."""

    grey: np.ndarray  # (H, W, 3) float32: grey, d/du, d/dv
    depth: np.ndarray  # (H, W, 4) float32: depth_m, d/du, d/dv, has depth
    camera: CameraIntrinsics


@dataclass(frozen=True)
class DirectReference:
    """A keyframe's selected points per level (coarsest first): 3D in the keyframe camera (m)
    and their intensity."""

    points_m: tuple[np.ndarray, ...]
    intensity: tuple[np.ndarray, ...]


@dataclass(frozen=True)
class DirectResult:
    ok: bool
    T_kf_cam: np.ndarray  # the refined pose (the guess when not ok)
    correction_m: float  # how far the alignment moved the guess (refused ones too), m
    correction_deg: float  # ... and turned it, deg
    used_fraction: float  # of the finest level's points, with both residuals read
    reason: str = ""


def _gradients(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Central differences per pixel (0 at the border)."""
    dx, dy = np.zeros_like(img), np.zeros_like(img)
    dx[:, 1:-1] = 0.5 * (img[:, 2:] - img[:, :-2])
    dy[1:-1, :] = 0.5 * (img[2:, :] - img[:-2, :])
    return dx, dy


def _normal_equations(A: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A^T A, A^T e) by numpy's own sums, not BLAS: a threaded BLAS sums in another order on
    another thread count (a 1-CPU `slam batch` task and `slam run` on 2 cores gave other
    trajectories)."""
    cols = np.ascontiguousarray(A.T)
    H = np.empty((cols.shape[0], cols.shape[0]))
    for i in range(len(cols)):
        for j in range(i, len(cols)):
            H[i, j] = H[j, i] = np.sum(cols[i] * cols[j])
    return H, np.array([np.sum(c * e) for c in cols])


class DirectAligner:
    """Frame-to-keyframe direct alignment on images at `dense.scale` (module docstring)."""

    def __init__(self, config: DenseConfig, camera: CameraIntrinsics, depth_noise: DepthNoiseConfig) -> None:
        self.config = config
        self.depth_noise = depth_noise
        self.camera = camera  # at dense.scale (the finest level)
        self.levels = len(config.direct_iterations_per_level)

    def pyramid(self, grey_u8: np.ndarray, depth_m: np.ndarray) -> list[_Level]:
        """The levels of one image (coarsest first); `grey_u8` and `depth_m` at the finest."""
        grey = grey_u8.astype(np.float32) / 255.0
        depth = np.asarray(depth_m, np.float32)
        out, cam = [], self.camera
        for level in range(self.levels):
            if level:
                cam = cam.scaled(0.5)
                grey = cv2.resize(grey, (cam.width, cam.height), interpolation=cv2.INTER_AREA)
                depth = downsample_depth(depth, cam.width, cam.height, self.config.max_depth_spread_m)
            gx, gy = _gradients(grey)
            dx, dy = _gradients(depth)
            edge = (np.abs(dx) > self.config.depth_diff_max_m) | (np.abs(dy) > self.config.depth_diff_max_m)
            d = np.where(edge, 0.0, depth).astype(np.float32)  # no depth across a depth edge
            out.append(_Level(np.dstack([grey, gx, gy]), np.dstack([d, dx, dy, (d > 0).astype(np.float32)]), cam))
        return out[::-1]

    def reference(self, levels: list[_Level]) -> DirectReference:
        """The keyframe's points: per level the `direct_points` pixels of strongest intensity
        gradient among those with depth in range (ties in raster order)."""
        c = self.config
        pts, vals = [], []
        for lv in levels:
            d = lv.depth[..., 0]
            ok = (d > c.min_depth_m) & (d < c.max_depth_m)
            mag = np.hypot(lv.grey[..., 1], lv.grey[..., 2])
            idx = np.flatnonzero(ok.ravel())
            n = min(c.direct_points, len(idx))
            if n < len(idx):
                order = np.argsort(-mag.ravel()[idx], kind="stable")
                idx = np.sort(idx[order[:n]])
            v, u = np.divmod(idx, lv.camera.width)
            z = d.ravel()[idx].astype(np.float64)
            cam = lv.camera
            pts.append(np.stack([(u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z], axis=1))
            vals.append(lv.grey[..., 0].ravel()[idx].astype(np.float64))
        return DirectReference(tuple(pts), tuple(vals))

    def align(
        self, ref: DirectReference, frame: list[_Level], T_kf_cam_guess: np.ndarray, guess_sigmas: np.ndarray | None = None
    ) -> DirectResult:
        """The frame's pose in the keyframe, from the guess; refused when too few points are
        read, the correction is not believed (frontend/alignment_gate.py: within the guess's own
        `guess_sigmas`, or without them `max_correction_m` / `max_correction_deg`), the steps
        made the robust cost worse, or the last step still moves more than `max_final_step_m` /
        `max_final_step_deg`."""
        c = self.config
        T_cam_kf = invert(np.asarray(T_kf_cam_guess, np.float64))
        used, costs, step = 0.0, [], None  # costs: the finest level's robust cost before each of its steps
        for level, iterations in enumerate(c.direct_iterations_per_level):
            for _ in range(iterations):
                step, used, cost = self._step(ref.points_m[level], ref.intensity[level], frame[level], T_cam_kf)
                if level == self.levels - 1:
                    costs.append(cost)
                if step is None:
                    break
                T_cam_kf = exp(step) @ T_cam_kf
                if np.linalg.norm(step[3:]) < 1e-5 and np.linalg.norm(step[:3]) < 1e-5:
                    break
        T = invert(T_cam_kf)
        correction = invert(np.asarray(T_kf_cam_guess, np.float64)) @ T
        corr_m, corr_deg = float(np.linalg.norm(correction[:3, 3])), float(np.degrees(rotation_angle_rad(correction)))
        reason = ""
        if used < c.min_correspondence_fraction:
            reason = "correspondences"
        elif len(costs) > 1 and costs[-1] > 1.01 * costs[0]:
            reason = "residual"  # the steps made the fit worse: not a minimum near the guess
        elif step is None or np.linalg.norm(step[3:]) > c.max_final_step_m or np.degrees(np.linalg.norm(step[:3])) > c.max_final_step_deg:
            reason = "not converged"  # still moving at the last step
        elif not correction_believed(correction, c.max_correction_m, c.max_correction_deg, c, guess_sigmas):
            reason = "correction"
        return DirectResult(not reason, T if not reason else np.asarray(T_kf_cam_guess, np.float64).copy(), corr_m, corr_deg, used, reason)

    def _step(self, pts_kf: np.ndarray, intensity: np.ndarray, lv: _Level, T_cam_kf: np.ndarray):
        """One Gauss-Newton step (twist, rotation first; None when too few points are read),
        the fraction of points with both residuals read, and the mean robust cost there."""
        c, cam = self.config, lv.camera
        R, t = T_cam_kf[:3, :3], T_cam_kf[:3, 3]  # P = R pts + t by columns: no BLAS (`_normal_equations`)
        P = np.stack([pts_kf[:, 0] * R[i, 0] + pts_kf[:, 1] * R[i, 1] + pts_kf[:, 2] * R[i, 2] + t[i] for i in range(3)], 1)
        X, Y, Z = P[:, 0], P[:, 1], np.maximum(P[:, 2], 1e-6)
        u, v = cam.fx * X / Z + cam.cx, cam.fy * Y / Z + cam.cy
        inside = (P[:, 2] > c.min_depth_m) & (u >= 0) & (v >= 0) & (u <= cam.width - 1) & (v <= cam.height - 1)
        mu, mv = u.astype(np.float32).reshape(-1, 1), v.astype(np.float32).reshape(-1, 1)
        read = lambda img: cv2.remap(img, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT).reshape(len(P), -1).astype(np.float64).T  # noqa: E731
        g, gx, gy = read(lv.grey)
        d, dx, dy, has_d = read(lv.depth)
        d_valid = has_d > 0.999
        r_i = g - intensity
        r_d = d - Z
        use_d = inside & d_valid & (np.abs(r_d) < c.depth_diff_max_m)
        use_i = inside
        n_used = float(np.count_nonzero(use_i & use_d)) / max(len(P), 1)
        if np.count_nonzero(use_i) < 6:
            return None, n_used, float("inf")
        # d(u, v)/dP (2 x 3 per point) and dP/dxi = [-[P]x | I]
        iz = 1.0 / Z
        du = np.stack([cam.fx * iz, np.zeros_like(Z), -cam.fx * X * iz * iz], 1)
        dv = np.stack([np.zeros_like(Z), cam.fy * iz, -cam.fy * Y * iz * iz], 1)

        def twist_rows(a: np.ndarray) -> np.ndarray:  # a (N, 3) = d residual / dP -> (N, 6)
            cross = np.stack([Y * a[:, 2] - Z * a[:, 1], Z * a[:, 0] - X * a[:, 2], X * a[:, 1] - Y * a[:, 0]], 1)
            return np.concatenate([cross, a], axis=1)  # a . (w x P) = w . (P x a)

        J_i = twist_rows(gx[:, None] * du + gy[:, None] * dv) / c.direct_intensity_sigma
        sigma_d = self.depth_noise.sigma_m(Z)[:, None]
        J_d = twist_rows(dx[:, None] * du + dy[:, None] * dv - np.array([0.0, 0.0, 1.0])) / sigma_d
        e_i, e_d = r_i / c.direct_intensity_sigma, r_d / sigma_d[:, 0]
        k = c.direct_huber
        w_i = np.where(use_i, np.minimum(1.0, k / np.maximum(np.abs(e_i), 1e-12)), 0.0)
        w_d = np.where(use_d, np.minimum(1.0, k / np.maximum(np.abs(e_d), 1e-12)), 0.0)
        A = np.concatenate([J_i * np.sqrt(w_i)[:, None], J_d * np.sqrt(w_d)[:, None]])
        e = np.concatenate([e_i * np.sqrt(w_i), e_d * np.sqrt(w_d)])
        H, b = _normal_equations(A, e)
        huber = lambda x, use: np.where(use, np.where(np.abs(x) <= k, 0.5 * x * x, k * np.abs(x) - 0.5 * k * k), 0.0)  # noqa: E731
        cost = float(np.sum(huber(e_i, use_i)) + np.sum(huber(e_d, use_d))) / max(len(P), 1)
        try:
            return -np.linalg.solve(H, b), n_used, cost
        except np.linalg.LinAlgError:
            return None, n_used, cost
