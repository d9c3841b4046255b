"""Plausibility of a fallback pose before the odometry believes it.

When PnP fails the depth-only ICP fallback (frontend/icp.py) may still return a pose: near the
motion prior by construction, since it starts there, and right or wrong alike on the planar walls
and floors of a house. After a kidnap (the camera carried elsewhere, or frames missing) ICP
settles on a wrong pose that is just as close to the prior as a right one. So a fallback pose
`T_kf_cam` (the frame in its keyframe) must also pass checks that do not come from ICP's own
objective:

* geometry, `fitness`: the fraction of the frame's depth points that lie, at that pose, within
  `fallback_fitness_distance_m` of a point of the keyframe's depth cloud (points the keyframe
  could not see count against it, so a view that left the keyframe fails as it should);
* photometry, `ncc`: the keyframe's textured depth pixels (grey gradient at least
  `fallback_min_gradient`) are carried into the frame with the pose and the
  grey values at both ends compared by zero-mean normalised cross-correlation, on images shrunk
  by `fallback_image_scale` and smoothed, so that blur, noise and a change of exposure keep a
  right pose above `fallback_min_ncc` while another place's texture falls below it; `overlap`
  is the fraction of the keyframe's sampled pixels that land in the frame. The true pose gives
  0.79-1.0 on the synthetic walks and 0.61-1.0 on 7-Scenes; the wrong poses ICP reaches after
  kidnaps mostly far less, but up to 0.82 where periodic floor tiles and papered walls look
  alike at a pose 80 deg off (benchmarks/fallback_checks.py; `kidnap:30@120` on the default walk
  went on 41 cm off);
* depth against the previous frame, `depth_previous`: the previous frame's depth pixels (which
  may be the keyframe's) carried into the frame at the relative pose the fallback pose implies
  must find the frame's depth there (within `fallback_previous_depth_tolerance_m`) for at least
  `fallback_min_depth_previous` of them. A frame later a right view has hardly changed, pixel
  for pixel, whatever ICP's drift from an older keyframe; a look-alike pose 80 deg off repeats
  the floor (a turn about the vertical maps the floor onto itself) but not the walls. The true
  pose gives 0.91-1.0 on the synthetic walks and 0.76-1.0 on 7-Scenes, the wrong ones that pass
  the keyframe checks 0.27-0.73 (benchmarks/fallback_checks.py).

None of these sees ICP drifting a few cm per frame on a view that constrains it poorly (one
wall under heavy blur, a texture-poor doorway): each frame agrees with the one before, and the
keyframe's grey values still correlate (BENCHMARKS.md, 2026-12-25).

A view with fewer than `fallback_min_textured_px` textured pixels in the frame (a bare wall)
cannot be judged by its grey values: there the geometry decides alone. A pose that fails any
check is no pose: the frame is lost and the pipeline relocalises it or starts
a new map segment (frontend/odometry.py, slam/tracking_loss.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from slam.config import OdometryConfig
from slam.types import CameraIntrinsics

from frontend.icp import depth_to_cloud
from frontend.pnp import project
from slam.se3 import invert, transform_points


@dataclass(frozen=True)
class FallbackCheck:
    """What the checks measured for one fallback pose."""

    fitness: float  # fraction of the frame's depth points near the keyframe's cloud at the pose
    overlap: float  # fraction of the keyframe's textured pixels that land inside the frame
    ncc: float  # zero-mean normalised cross-correlation of the smoothed grey values, -1..1 (NaN: too little texture to tell)
    passed: bool
    depth_previous: float = float("nan")  # fraction of the previous frame's depth pixels whose depth the frame repeats at the relative pose (NaN: no previous frame, or too few of its pixels land in the frame)


def small_grey(rgb: np.ndarray, scale: float) -> np.ndarray:
    """The colour image as float32 grey, shrunk by `scale` and smoothed (sigma 1 px there)."""
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    small = cv2.resize(grey, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return cv2.GaussianBlur(small.astype(np.float32), (5, 5), 1.0)


def ncc(a: np.ndarray, b: np.ndarray) -> float:
    """Zero-mean normalised cross-correlation of two equal-length samples (0 when flat)."""
    a = a - a.mean()
    b = b - b.mean()
    den = float(np.sqrt((a * a).sum() * (b * b).sum()))
    return float((a * b).sum() / den) if den > 1e-9 else 0.0


def passes(config: OdometryConfig, fitness: float, overlap: float, ncc_kf: float, depth_previous: float) -> bool:
    """The verdict on a fallback pose from its figures (NaN: that check abstains)."""
    c = config
    photometric_ok = bool(np.isnan(ncc_kf)) or (overlap >= c.fallback_min_overlap and ncc_kf >= c.fallback_min_ncc)
    previous_ok = bool(np.isnan(depth_previous)) or depth_previous >= c.fallback_min_depth_previous
    return fitness >= c.fallback_min_fitness and photometric_ok and previous_ok


class FallbackChecker:
    """Checks fallback poses against the current keyframe; caches that keyframe's cloud tree and
    shrunk image (one keyframe at a time)."""

    def __init__(self, config: OdometryConfig, depth_camera: CameraIntrinsics) -> None:
        self.config = config
        self.camera = depth_camera
        self.small_camera = depth_camera.scaled(config.fallback_image_scale)
        self._kf_id: int | None = None
        self._tree: cKDTree | None = None
        self._kf_grey: np.ndarray | None = None
        self._kf_points_m: np.ndarray | None = None  # keyframe pixels lifted, in the small image's grid
        self._kf_values: np.ndarray | None = None

    def _cloud(self, depth_m: np.ndarray) -> np.ndarray:
        c = self.config
        return depth_to_cloud(depth_m, self.camera, c.icp_stride_px, c.icp_min_range_m, c.icp_max_range_m)

    def _prepare(self, kf_id: int, kf_rgb: np.ndarray, kf_depth_m: np.ndarray) -> None:
        if self._kf_id == kf_id:
            return
        c, cam = self.config, self.small_camera
        kf_cloud_m = self._cloud(kf_depth_m)
        self._tree = cKDTree(kf_cloud_m) if len(kf_cloud_m) else None
        self._kf_grey = small_grey(kf_rgb, c.fallback_image_scale)
        depth_small = cv2.resize(kf_depth_m, (cam.width, cam.height), interpolation=cv2.INTER_NEAREST)
        gx = cv2.Sobel(self._kf_grey, cv2.CV_32F, 1, 0, ksize=3) / 8.0
        gy = cv2.Sobel(self._kf_grey, cv2.CV_32F, 0, 1, ksize=3) / 8.0
        textured = np.hypot(gx, gy) >= c.fallback_min_gradient  # grey levels per px of the small image
        v, u = np.nonzero((depth_small > 0) & textured)
        z = depth_small[v, u].astype(np.float64)
        self._kf_points_m = np.stack([(u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z], axis=1)
        self._kf_values = self._kf_grey[v, u]
        self._kf_id = kf_id

    def check(
        self,
        kf_id: int,
        kf_rgb: np.ndarray,
        kf_depth_m: np.ndarray,
        rgb: np.ndarray,
        depth_m: np.ndarray,
        T_kf_cam: np.ndarray,
        previous: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> FallbackCheck:
        """Check the pose `T_kf_cam` of the frame (`rgb`, `depth_m`) in keyframe `kf_id` (its
        `kf_rgb`, `kf_depth_m`); with `previous` = (depth_m, T_kf_prev) of the frame before it,
        also the depth against that frame at the relative pose."""
        c = self.config
        self._prepare(kf_id, kf_rgb, kf_depth_m)
        cloud_m = self._cloud(depth_m)
        fitness = 0.0
        if self._tree is not None and len(cloud_m):
            P_kf = transform_points(T_kf_cam, cloud_m)
            dist, _ = self._tree.query(P_kf, distance_upper_bound=c.fallback_fitness_distance_m)
            fitness = float(np.mean(np.isfinite(dist)))
        overlap, score = self._photometric(small_grey(rgb, c.fallback_image_scale), invert(T_kf_cam))
        depth_prev = float("nan")
        if previous is not None:
            prev_depth_m, T_kf_prev = previous
            depth_prev = self.depth_agreement(prev_depth_m, depth_m, invert(T_kf_cam) @ T_kf_prev)
        return FallbackCheck(fitness, overlap, score, passes(c, fitness, overlap, score, depth_prev), depth_prev)

    def depth_agreement(self, ref_depth_m: np.ndarray, depth_m: np.ndarray, T_cam_ref: np.ndarray) -> float:
        """The fraction of a reference frame's depth pixels (on the shrunk grid) that land in the
        frame at `T_cam_ref` where the frame's own depth is within `fallback_previous_depth_tolerance_m`
        (that times the range beyond 1 m) of theirs; those landing on a depth hole count against.
        NaN when fewer than 100 land in the frame."""
        cam = self.small_camera
        ref = cv2.resize(ref_depth_m, (cam.width, cam.height), interpolation=cv2.INTER_NEAREST)
        cur = cv2.resize(depth_m, (cam.width, cam.height), interpolation=cv2.INTER_NEAREST)
        uv, zc = project(T_cam_ref, depth_to_cloud(ref, cam, 1, 1e-6, np.inf), cam.K)
        ui, vi = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
        inside = (zc > 1e-6) & (ui >= 0) & (ui < cam.width) & (vi >= 0) & (vi < cam.height)
        if inside.sum() < 100:
            return float("nan")
        zm = cur[vi[inside], ui[inside]]
        ok = zm > 0
        z_pred = zc[inside][ok]
        agree = np.abs(zm[ok] - z_pred) < self.config.fallback_previous_depth_tolerance_m * np.maximum(1.0, z_pred)
        return float(agree.sum() / inside.sum())

    def _photometric(self, grey: np.ndarray, T_cam_kf: np.ndarray) -> tuple[float, float]:
        cam = self.small_camera
        if len(self._kf_points_m) == 0:
            return 0.0, float("nan")
        uv, z = project(T_cam_kf, self._kf_points_m, cam.K)
        u, v = uv[:, 0], uv[:, 1]
        inside = (z > 1e-6) & (u >= 0) & (u <= cam.width - 1) & (v >= 0) & (v <= cam.height - 1)
        overlap = float(np.mean(inside))
        if inside.sum() < self.config.fallback_min_textured_px:
            return overlap, float("nan")  # too little texture to tell: photometry abstains
        ui, vi = np.rint(u[inside]).astype(int), np.rint(v[inside]).astype(int)
        return overlap, ncc(self._kf_values[inside], grey[vi, ui])
