"""Depth-only odometry fallback: KISS-ICP between a keyframe's depth cloud and a frame's, tuned
for indoor range (KISS-ICP's defaults are for 100 m LiDAR: max_range 100 m, threshold 2 m)."""

from __future__ import annotations

import numpy as np
from kiss_icp.config import KISSConfig
from kiss_icp.kiss_icp import KissICP

from slam.config import OdometryConfig
from slam.types import CameraIntrinsics

from slam.se3 import invert, rotation_angle_rad


def depth_to_cloud(depth_m: np.ndarray, camera: CameraIntrinsics, stride_px: int, min_m: float, max_m: float) -> np.ndarray:
    """(N,3) float64 points in the camera frame from every `stride_px`-th pixel with valid depth."""
    d = depth_m[::stride_px, ::stride_px]
    v, u = np.nonzero((d >= min_m) & (d <= max_m))
    z = d[v, u].astype(np.float64)
    u = u * stride_px
    v = v * stride_px
    return np.stack([(u - camera.cx) / camera.fx * z, (v - camera.cy) / camera.fy * z, z], axis=1)


def kiss_config(config: OdometryConfig) -> KISSConfig:
    kc = KISSConfig()
    kc.data.max_range = config.icp_max_range_m
    kc.data.min_range = config.icp_min_range_m
    kc.data.deskew = False
    kc.mapping.voxel_size = config.icp_voxel_size_m
    kc.mapping.max_points_per_voxel = config.icp_max_points_per_voxel
    kc.adaptive_threshold.initial_threshold = config.icp_initial_threshold_m
    kc.adaptive_threshold.min_motion_th = config.icp_min_motion_m
    kc.registration.max_num_iterations = config.icp_max_iterations
    kc.registration.max_num_threads = 1
    return kc


class DepthICP:
    """Frame-to-keyframe ICP. The KISS-ICP map is seeded with the keyframe's cloud (at identity)
    and then also holds the frames registered against that keyframe: a small local map."""

    def __init__(self, config: OdometryConfig, camera: CameraIntrinsics) -> None:
        self.config = config
        self.camera = camera
        self._kiss: KissICP | None = None
        self._kf_id: int | None = None

    def cloud(self, depth_m: np.ndarray) -> np.ndarray:
        c = self.config
        return depth_to_cloud(depth_m, self.camera, c.icp_stride_px, c.icp_min_range_m, c.icp_max_range_m)

    def forget(self) -> None:
        """Drop the local map (it holds a frame whose pose was refused); rebuilt at the next call."""
        self._kf_id = None

    def register(
        self, kf_id: int, kf_depth_m: np.ndarray, depth_m: np.ndarray, T_kf_prev: np.ndarray, T_kf_guess: np.ndarray
    ) -> np.ndarray | None:
        """T_kf_cam of the frame with `depth_m`, or None when ICP has too few points or lands
        implausibly far from the prior `T_kf_guess`. `T_kf_prev` is the previous frame's pose."""
        c = self.config
        points = self.cloud(depth_m)
        if len(points) < c.icp_min_points:
            return None
        if self._kf_id != kf_id or self._kiss is None:
            kf_points = self.cloud(kf_depth_m)
            if len(kf_points) < c.icp_min_points:
                return None
            self._kiss = KissICP(kiss_config(c))
            self._kiss.register_frame(kf_points, np.zeros(len(kf_points)))
            self._kf_id = kf_id
        kiss = self._kiss
        kiss.last_pose = T_kf_prev.copy()
        kiss.last_delta = invert(T_kf_prev) @ T_kf_guess
        kiss.register_frame(points, np.zeros(len(points)))
        T = np.asarray(kiss.last_pose, dtype=np.float64).copy()
        corr = invert(T_kf_guess) @ T
        if (
            np.linalg.norm(corr[:3, 3]) > c.icp_max_correction_m
            or np.degrees(rotation_angle_rad(corr)) > c.icp_max_correction_deg
        ):
            self._kf_id = None  # its map now holds a bad frame
            return None
        return T
