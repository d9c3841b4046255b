"""ORB features on the colour image, each keypoint lifted to 3D in the camera frame with the depth map.

Keypoints without valid depth (none measured, out of range, or on a depth edge where colour and
depth disagree most — 7-Scenes' two Kinect cameras are slightly misaligned) are kept: they still
serve as 2D observations for matching and PnP, only their 3D point is NaN.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import cv2
import numpy as np

from slam.config import FeaturesConfig
from slam.types import CameraIntrinsics

from frontend.hamming import nearest
from frontend.pnp import project


POPCOUNT = np.array([bin(i).count("1") for i in range(256)], np.uint8)  # set bits of each byte value


@dataclass(frozen=True)
class FrameFeatures:
    """Keypoints of one frame. Pixel coordinates are in the full-resolution image."""

    keypoints_px: np.ndarray  # (N, 2) float64, u, v
    descriptors: np.ndarray  # (N, 32) uint8, ORB
    points_cam_m: np.ndarray  # (N, 3) float64, camera frame, NaN where no depth
    has_depth: np.ndarray  # (N,) bool
    level_scale: np.ndarray  # (N,) float64, pyramid scale of the keypoint (1 = finest), ratio
    response: np.ndarray  # (N,) float64, detector response (larger = stronger corner)

    def __len__(self) -> int:
        return len(self.keypoints_px)

    @property
    def num_with_depth(self) -> int:
        return int(self.has_depth.sum())

    def strongest(self, n: int) -> np.ndarray:
        """Indices of the `n` keypoints with the largest response."""
        if len(self.response) <= n:
            return np.arange(len(self.response))
        return np.sort(np.argpartition(-self.response, n)[:n])


def colour_camera(camera: CameraIntrinsics, config: FeaturesConfig) -> CameraIntrinsics:
    """The colour camera: the source's intrinsics with the focal lengths scaled by
    `colour_focal_scale` (1 = colour and depth registered to the same camera)."""
    s = config.colour_focal_scale
    if s == 1.0:
        return camera
    return CameraIntrinsics(camera.fx * s, camera.fy * s, camera.cx, camera.cy, camera.width, camera.height)


def lift_to_3d(
    keypoints_px: np.ndarray,
    depth_m: np.ndarray,
    camera: CameraIntrinsics,
    config: FeaturesConfig,
    colour: CameraIntrinsics | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """3D points (N,3, NaN = none) and a validity mask for pixel positions, from `depth_m`.
    A point is valid when the depth at its pixel lies in [min_depth_m, max_depth_m] and the
    (2r+1)^2 window around it is complete and spans less than `max_depth_spread` of its depth.
    `camera` is the depth image's; when the keypoints come from a `colour` camera with other
    focal lengths (unregistered, zero baseline) the depth is read where the colour ray meets the
    depth image and the point lies on the colour ray."""
    h, w = depth_m.shape
    n = len(keypoints_px)
    pts = np.full((n, 3), np.nan)
    if n == 0:
        return pts, np.zeros(0, dtype=bool)
    ray = camera if colour is None else colour
    xn = (keypoints_px[:, 0] - ray.cx) / ray.fx
    yn = (keypoints_px[:, 1] - ray.cy) / ray.fy
    u_raw = np.rint(xn * camera.fx + camera.cx).astype(np.int64)
    v_raw = np.rint(yn * camera.fy + camera.cy).astype(np.int64)
    inside = (u_raw >= 0) & (u_raw < w) & (v_raw >= 0) & (v_raw < h)
    u = np.clip(u_raw, 0, w - 1)
    v = np.clip(v_raw, 0, h - 1)
    z = depth_m[v, u].astype(np.float64)
    ok = inside & (z >= config.min_depth_m) & (z <= config.max_depth_m)
    r = config.depth_window_px
    if r > 0:
        offs = np.arange(-r, r + 1)
        uu = np.clip(u[:, None, None] + offs[None, None, :], 0, w - 1)
        vv = np.clip(v[:, None, None] + offs[None, :, None], 0, h - 1)
        win = depth_m[vv, uu].reshape(n, -1)
        complete = np.all(win > 0, axis=1)
        spread = win.max(axis=1) - win.min(axis=1)
        ok &= complete & (spread <= config.max_depth_spread * np.maximum(z, 1e-6))
    zz = z[ok]
    pts[ok, 0] = xn[ok] * zz
    pts[ok, 1] = yn[ok] * zz
    pts[ok, 2] = zz
    return pts, ok


class FeatureExtractor:
    """ORB on the grey image (optionally downscaled), capped at `max_features`, lifted with depth.
    `camera` is the source's (depth) camera; keypoints are in `colour_camera(camera, config)`."""

    def __init__(self, config: FeaturesConfig, camera: CameraIntrinsics) -> None:
        self.config = config
        self.camera = camera
        self.colour = colour_camera(camera, config)
        if config.opencv_threads > 0:
            cv2.setNumThreads(config.opencv_threads)
        self._orb = cv2.ORB_create(
            nfeatures=config.max_features,
            scaleFactor=config.scale_factor,
            nlevels=config.pyramid_levels,
            fastThreshold=config.fast_threshold,
        )

    def extract(self, rgb: np.ndarray, depth_m: np.ndarray) -> FrameFeatures:
        return self.extract_grey(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), depth_m)

    def extract_grey(self, grey: np.ndarray, depth_m: np.ndarray) -> FrameFeatures:
        """`extract` of a frame already turned grey (cv2.COLOR_RGB2GRAY)."""
        s = self.config.image_scale
        if s != 1.0:
            grey = cv2.resize(grey, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
        kps, des = self._orb.detectAndCompute(grey, None)
        if des is None or len(kps) == 0:
            return FrameFeatures(
                np.zeros((0, 2)), np.zeros((0, 32), np.uint8), np.zeros((0, 3)), np.zeros(0, bool), np.zeros(0), np.zeros(0)
            )
        uv = cv2.KeyPoint_convert(kps).astype(np.float64)
        if s != 1.0:
            uv = (uv + 0.5) / s - 0.5
        level = np.array([k.octave & 0xFF for k in kps], dtype=np.float64)
        scale = self.config.scale_factor**level / s
        response = np.array([k.response for k in kps], dtype=np.float64)
        pts, ok = lift_to_3d(uv, depth_m, self.camera, self.config, self.colour)
        return FrameFeatures(uv, des, pts, ok, scale, response)


def match_descriptors(
    query: np.ndarray, train: np.ndarray, ratio: float, max_bits: int
) -> tuple[np.ndarray, np.ndarray]:
    """Lowe-ratio matching of binary descriptors: (query indices, train indices).
    Each train descriptor is used at most once (the closest query wins)."""
    if len(query) < 2 or len(train) < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    distance_bits, ids = nearest(query, train, k=2)
    best, second = distance_bits[:, 0], distance_bits[:, 1]
    qi_a = np.flatnonzero((best <= max_bits) & (best < ratio * second))
    if len(qi_a) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    ti_a, d_a = ids[qi_a, 0], best[qi_a]
    order = np.lexsort((d_a, ti_a))  # by train index, then distance
    ti_sorted = ti_a[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = ti_sorted[1:] != ti_sorted[:-1]
    keep = order[first]
    keep.sort()
    return qi_a[keep], ti_a[keep]


def match_by_projection(
    projected_px: np.ndarray, descriptors: np.ndarray, scale: np.ndarray, frame: FrameFeatures, radius_px: float, max_bits: int
) -> tuple[np.ndarray, np.ndarray]:
    """Search by projection: each of N points, projected at `projected_px` (N,2) with its
    `descriptors` (N,32) and pyramid `scale` (N,), is matched to the `frame` keypoint nearest in
    descriptor distance within `radius_px` x scale and `max_bits`; each keypoint used once (the
    closer descriptor wins). Returns (frame keypoint indices, point indices)."""
    from scipy.spatial import cKDTree

    empty = np.zeros(0, np.int64)
    if len(projected_px) == 0 or len(frame) == 0:
        return empty, empty
    near = cKDTree(frame.keypoints_px).query_ball_point(projected_px, r=radius_px * scale)
    counts = np.fromiter(map(len, near), dtype=np.int64, count=len(near))
    pi = np.repeat(np.arange(len(projected_px)), counts)
    if len(pi) == 0:
        return empty, empty
    ki = np.fromiter(itertools.chain.from_iterable(near), dtype=np.int64, count=len(pi))
    bits = POPCOUNT[np.bitwise_xor(descriptors[pi], frame.descriptors[ki])].sum(axis=1, dtype=np.int64)
    ok = bits <= max_bits
    pi, ki, bits = pi[ok], ki[ok], bits[ok]
    for by_point in (True, False):  # best keypoint per point, then best point per keypoint
        key = pi if by_point else ki
        order = np.lexsort((bits, key))
        first = np.ones(len(order), bool)
        first[1:] = key[order][1:] != key[order][:-1]
        keep = order[first]
        pi, ki, bits = pi[keep], ki[keep], bits[keep]
    return ki, pi


def match_projected(
    T_cam_ref: np.ndarray, ref: FrameFeatures, ref_idx: np.ndarray, frame: FrameFeatures, K: np.ndarray,
    size: tuple[int, int], radius_px: float, max_bits: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`match_by_projection` of `ref`'s keypoints `ref_idx` (with 3D points) projected into
    `frame` with `T_cam_ref`, those in front of the camera and inside its `size` (width, height
    px): (frame keypoint indices, positions into `ref_idx`, the matched points' projections)."""
    uv, z = project(T_cam_ref, ref.points_cam_m[ref_idx], K)
    w, h = size
    seen = np.flatnonzero((z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h))
    fi, pi = match_by_projection(uv[seen], ref.descriptors[ref_idx[seen]], ref.level_scale[ref_idx[seen]], frame, radius_px, max_bits)
    return fi, seen[pi], uv[seen[pi]]
