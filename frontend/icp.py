"""Depth-only odometry fallback: KISS-ICP between a keyframe's depth cloud and a frame's, tuned
for indoor range (KISS-ICP's defaults are for 100 m LiDAR: max_range 100 m, threshold 2 m).

Degeneracy: a view of one wall and the floor leaves ICP free to slide along them. Along the
translation directions the frame's normals hardly constrain (eigenvalue of the normal scatter
below `icp_degenerate_ratio` of the largest) the pose keeps the motion prior's translation, and
ICP decides the rest (solution remapping, Zhang, Kaess and Singh 2016, translation only).
Default walk with `blur:21@60-90`: ICP carried frames 64-70 along a wall, 10-26 cm off at 67-70,
and every fallback check believed them (ATE 2.20 cm). With the prior's translation along the
free directions (two at frame 67: from the true motion as the prior that pose is 0.1 cm off,
against 6.9 cm) frame 67's colour (21 px blur) correlates with the keyframe at 0.46, the check
refuses it, the frames after are lost and a new segment merges: ATE 0.08 cm. Where one
direction is free (frames 68-72) the slide stays: the drift there couples rotation and
translation.
Remapping along the 6 directions of the point-to-plane information instead (rotation too) moved
the twin-room walk's doorway poses enough to merge its second room into the first at a ratio of
0.01 (BENCHMARKS.md, 2026-12-25 second session), and is not used."""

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


def degenerate_directions(points_cam: np.ndarray, R_kf_cam: np.ndarray, voxel_m: float, ratio: float) -> np.ndarray:
    """(k,3) unit translation directions in the keyframe frame that the surface normals of
    `points_cam` hardly constrain: eigenvectors of the normals' scatter whose eigenvalue is
    below `ratio` of the largest (k = 0 for a well-constrained view). Open3D is imported here,
    on the first ICP pose, not with the module: importing it costs about 0.6 s, and a run that
    never falls back to ICP need not pay it."""
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_cam)).voxel_down_sample(voxel_m)
    if len(pc.points) < 10:
        return np.zeros((0, 3))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3.0 * voxel_m, max_nn=20))
    n_kf = np.asarray(pc.normals) @ R_kf_cam.T
    w, v = np.linalg.eigh(n_kf.T @ n_kf)
    return v[:, w < ratio * w[-1]].T


def keep_prior_along(T_icp: np.ndarray, T_prior: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """`T_icp` with its translation's components along `directions` (unit, orthogonal, in the
    same frame as the translation) replaced by `T_prior`'s."""
    T = T_icp.copy()
    for d in directions:
        T[:3, 3] += d * float(d @ (T_prior[:3, 3] - T_icp[:3, 3]))
    return T


class DepthICP:
    """Frame-to-keyframe ICP. The KISS-ICP map is seeded with the keyframe's cloud (at identity)
    and then also holds the frames registered against that keyframe: a small local map."""

    def __init__(self, config: OdometryConfig, camera: CameraIntrinsics) -> None:
        self.config = config
        self.camera = camera
        self._kiss: KissICP | None = None
        self._kf_id: int | None = None
        self.degenerate_directions = 0  # translation directions the last registration took from the prior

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
        T = self._align(points, T_kf_prev, T_kf_guess)
        corr = invert(T_kf_guess) @ T
        if (
            np.linalg.norm(corr[:3, 3]) > c.icp_max_correction_m
            or np.degrees(rotation_angle_rad(corr)) > c.icp_max_correction_deg
        ):
            self._kf_id = None  # its map now holds a bad frame
            return None
        return T

    def _align(self, points: np.ndarray, T_kf_prev: np.ndarray, T_kf_guess: np.ndarray) -> np.ndarray:
        """KISS-ICP's register_frame step by step, the degenerate directions' translation taken
        from `T_kf_guess` before the local map takes the frame at the pose."""
        kiss, c = self._kiss, self.config
        assert kiss is not None
        frame = kiss.preprocessor.preprocess(points, np.zeros(len(points)), np.eye(4))
        source, frame_downsample = kiss.voxelize(frame)
        sigma = kiss.adaptive_threshold.get_threshold()
        T = kiss.registration.align_points_to_map(
            points=source, voxel_map=kiss.local_map, initial_guess=T_kf_guess,
            max_correspondance_distance=3 * sigma, kernel=sigma,
        )
        T = np.asarray(T, dtype=np.float64)
        self.degenerate_directions = 0
        if c.icp_degenerate_ratio > 0.0:
            directions = degenerate_directions(frame, T[:3, :3], c.icp_voxel_size_m, c.icp_degenerate_ratio)
            T = keep_prior_along(T, T_kf_guess, directions)
            self.degenerate_directions = len(directions)
        kiss.adaptive_threshold.update_model_deviation(invert(T_kf_guess) @ T)
        kiss.local_map.update(frame_downsample, T)
        kiss.last_pose, kiss.last_delta = T, invert(T_kf_prev) @ T
        return T
