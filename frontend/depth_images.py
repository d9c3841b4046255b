"""Depth images on the colour camera's grid and at lower resolution (the dense and direct
alignments' inputs)."""

from __future__ import annotations

import functools

import cv2
import numpy as np

from slam.types import CameraIntrinsics


def depth_on_colour_grid(depth_m: np.ndarray, depth_camera: CameraIntrinsics, colour: CameraIntrinsics) -> np.ndarray:
    """Depth image (m) resampled onto the colour camera's pixel grid, nearest neighbour: each
    colour pixel reads the depth where its ray meets the depth image (zero baseline)."""
    if depth_camera == colour:
        return depth_m
    map_u, map_v = _colour_grid_in_depth(depth_camera, colour)
    return cv2.remap(depth_m.astype(np.float32), map_u, map_v, cv2.INTER_NEAREST, borderValue=0.0)


@functools.lru_cache(maxsize=4)
def _colour_grid_in_depth(depth_camera: CameraIntrinsics, colour: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """(map_u, map_v) px: where each colour pixel's ray meets the depth image; one per camera
    pair (the maps are read-only)."""
    u = (np.arange(colour.width, dtype=np.float32) - colour.cx) / colour.fx * depth_camera.fx + depth_camera.cx
    v = (np.arange(colour.height, dtype=np.float32) - colour.cy) / colour.fy * depth_camera.fy + depth_camera.cy
    map_u, map_v = np.meshgrid(u, v)
    map_u.flags.writeable = map_v.flags.writeable = False
    return map_u, map_v


def downsample_depth(depth_m: np.ndarray, width: int, height: int, max_spread_m: float) -> np.ndarray:
    """Depth (m, 0 = none) resized to width x height by area averaging, as the colour is (so
    both keep the same pixel centres; nearest-neighbour depth would sit half a source pixel off):
    a target pixel keeps the mean of its source pixels when all have depth and their standard
    deviation is under `max_spread_m` (not across a depth edge), else 0."""
    d = np.asarray(depth_m, np.float32)
    area = lambda x: cv2.resize(x, (width, height), interpolation=cv2.INTER_AREA)  # noqa: E731
    valid, mean, mean_sq = area((d > 0).astype(np.float32)), area(d), area(d * d)
    mu = mean / np.maximum(valid, 1e-6)
    spread = np.sqrt(np.maximum(mean_sq / np.maximum(valid, 1e-6) - mu * mu, 0.0))
    return np.where((valid > 0.999) & (spread < max_spread_m), mu, 0.0).astype(np.float32)
