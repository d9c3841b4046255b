"""Free-space evidence against a placement: map landmarks that the robot's own depth says are
not where the placement puts them (slam/localize/constellation.py uses it in its verdict).

Placed by T_map_local, 27 points filling the inner 70 % of a map landmark's oriented box
project into each local keyframe's depth image. A point *seen through* has a measured depth
beyond its own by more than `margin_m` (the camera saw past the place the object should fill);
a point *met* has a measured depth within `margin_m` of its own; a point behind something
nearer, or on a pixel without depth, tells nothing. A keyframe sees free space at the landmark
when at least `min_points` of its points tell and `free_fraction` of those are seen through
(a chair's box is half empty between its legs, never four fifths). A landmark is *missing* when
at least `min_views` keyframes see free space at it, and more than half of those whose depth
tells. A copy of a furniture group in another house (a desk with its monitor and chairs, a sofa
with its cushions) matches well by classes and shape; the rest of the map around it then lies
where the robot saw free space.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np

from slam.se3 import invert, transform_points
from slam.types import CameraIntrinsics

_GRID = np.array(list(product((-1.0, 0.0, 1.0), repeat=3))) * 0.35  # x box size: the inner 70 %


@dataclass(frozen=True)
class DepthView:
    """One local keyframe: its pose T_local_cam (4, 4) and depth image (H, W), m, 0 = none."""

    T_local_cam: np.ndarray
    depth_m: np.ndarray


@dataclass(frozen=True)
class Boxes:
    """Oriented boxes in the map frame: centres (N, 3) m, sizes (N, 3) m, rotations (N, 3, 3)
    map_from_box (columns = box axes)."""

    centres_m: np.ndarray
    sizes_m: np.ndarray
    rotations: np.ndarray

    def points(self) -> np.ndarray:
        """(N, 27, 3) points filling the inner 70 % of each box, map frame."""
        local = _GRID[None] * self.sizes_m[:, None, :]
        return self.centres_m[:, None, :] + np.einsum("nij,nkj->nki", self.rotations, local)


@dataclass(frozen=True)
class FreeSpaceCheck:
    """The local keyframes' depth with the camera that measured it (module docstring)."""

    views: tuple[DepthView, ...]
    camera: CameraIntrinsics
    margin_m: float = 0.3
    free_fraction: float = 0.8
    min_points: int = 9
    min_views: int = 2
    max_range_m: float = 4.0

    def _view_verdicts(self, pts_map: np.ndarray, T_map_cam: np.ndarray, depth_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,) bool each: whether this view sees free space at each box, whether its depth tells."""
        p = transform_points(invert(T_map_cam), pts_map)  # (N, 27, 3)
        z = p[..., 2]
        cam = self.camera
        ok = (z > 0.2) & (z < self.max_range_m)
        zs = np.where(ok, z, 1.0)
        u = np.round(cam.fx * p[..., 0] / zs + cam.cx).astype(int)
        v = np.round(cam.fy * p[..., 1] / zs + cam.cy).astype(int)
        h, w = depth_m.shape
        ok &= (u >= 0) & (u < w) & (v >= 0) & (v < h)
        d = np.where(ok, depth_m[np.clip(v, 0, h - 1), np.clip(u, 0, w - 1)], 0.0)
        ok &= d > 0
        through = ok & (d > z + self.margin_m)
        met = ok & (np.abs(d - z) <= self.margin_m)
        tell = through.sum(1) + met.sum(1)
        tells = tell >= self.min_points
        return tells & (through.sum(1) >= self.free_fraction * tell), tells

    def missing(self, boxes: Boxes, T_map_local: np.ndarray) -> np.ndarray:
        """(N,) bool: the boxes whose landmarks are missing under T_map_local."""
        pts = boxes.points()
        free = np.zeros(len(pts), int)
        told = np.zeros(len(pts), int)
        for view in self.views:
            f, t = self._view_verdicts(pts, T_map_local @ view.T_local_cam, view.depth_m)
            free += f
            told += t
        return (free >= self.min_views) & (2 * free > told)
