"""The world's up direction and the floor's height, from the fused semantic map.

A run's world frame is its first camera's, so the up axis taken from that camera
(`semantic_stage.up_axis_from_first_keyframe`) is off the true vertical by the camera's pitch
and roll: 11 degrees on the demo's house, more on a hand-held sequence. Object extents about a
tilted axis are tilted boxes. Horizontal surfaces (floor, table tops, seats, shelves) show the
true vertical:

1. Normals of the map points: the least-variance axis of each point's 16 nearest neighbours
   (scipy's k-d tree), for the points whose 16th neighbour is within `ground_normal_radius_m`.
   (Open3D's estimate_normals gives the same, but importing Open3D costs 0.8 s a run.)
2. Starting from the prior up, the normals within each angle of `ground_cone_deg` in turn
   (sign-flipped towards up; 45, 30, 20, 10, 5 degrees: the first wide enough for a camera
   pitched down at a table, 28 degrees on 7-Scenes redkitchen) are averaged into a new up. At least `ground_min_points` must lie
   in each cone, else the prior stays and no floor is given.
3. The floor is the lowest height (along the new up) where horizontal points pile up: a 2 cm
   histogram of the horizontal points' heights, the lowest bin holding at least
   `ground_floor_fraction` of the fullest bin's count and lying at least
   `ground_min_camera_height_m` below every keyframe camera, then up to the peak of that pile
   (depth noise spreads a floor over a few bins), refined to the median height of the points
   within one bin of the peak.

What this serves: object landmarks of classes that stand on the floor extend down to it
(semantics/landmarks.py), since their bottoms (chair legs, table legs) rarely give depth points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam.config import LandmarksConfig

_BIN_M = 0.02


def _normals(points_m: np.ndarray, radius_m: float, k: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (M, 3) of the points with k neighbours within `radius_m`, and that mask (N,)."""
    from scipy.spatial import cKDTree

    k = min(k, len(points_m))
    dist, idx = cKDTree(points_m).query(points_m, k=k)
    dense = dist[:, -1] <= radius_m
    nb = points_m[idx[dense]]  # (M, k, 3)
    q = nb - nb.mean(axis=1, keepdims=True)
    _, V = np.linalg.eigh(q.transpose(0, 2, 1) @ q)
    return V[:, :, 0], dense


@dataclass(frozen=True)
class Ground:
    """The up direction the landmark extents use and the floor's height along it."""

    up: np.ndarray  # (3,) unit vector, world frame
    floor_height_m: float | None  # floor at {p : p . up = floor_height_m}; None: no floor found
    horizontal_points: int  # map points whose normals agree with `up`
    tilt_deg: float  # angle between `up` and the prior up


def estimate_ground(
    points_m: np.ndarray, up_prior: np.ndarray, camera_positions_m: np.ndarray, config: LandmarksConfig
) -> Ground:
    """`Ground` of world map points (N, 3) given the prior up (3,) and the keyframe camera
    positions (K, 3) (module docstring)."""
    prior = np.asarray(up_prior, np.float64) / np.linalg.norm(up_prior)
    pts = np.asarray(points_m, np.float64).reshape(-1, 3)
    none = Ground(prior, None, 0, 0.0)
    if len(pts) < config.ground_min_points:
        return none
    normals, dense = _normals(pts, config.ground_normal_radius_m)
    pts = pts[dense]
    if len(pts) < config.ground_min_points:
        return none
    up = prior
    sel = np.zeros(len(pts), bool)
    for cone_deg in config.ground_cone_deg:
        n = normals * np.sign(normals @ up)[:, None]
        sel = n @ up >= np.cos(np.radians(cone_deg))
        if sel.sum() < config.ground_min_points:
            return none
        up = n[sel].mean(axis=0)
        up /= np.linalg.norm(up)
    tilt = float(np.degrees(np.arccos(np.clip(up @ prior, -1.0, 1.0))))
    heights = pts[sel] @ up
    below = float(np.min(np.asarray(camera_positions_m, np.float64).reshape(-1, 3) @ up)) - config.ground_min_camera_height_m
    lo = np.floor(heights.min() / _BIN_M) * _BIN_M
    counts, edges = np.histogram(heights, bins=np.arange(lo, heights.max() + 2 * _BIN_M, _BIN_M))
    centres = (edges[:-1] + edges[1:]) / 2
    ok = np.flatnonzero((counts >= config.ground_floor_fraction * counts.max()) & (centres <= below))
    if len(ok) == 0:
        return Ground(up, None, int(sel.sum()), tilt)
    i = int(ok[0])
    while i + 1 < len(counts) and counts[i + 1] > counts[i] and centres[i + 1] <= below:
        i += 1  # up to the floor's peak (depth noise spreads it over a few bins)
    near = np.abs(heights - centres[i]) <= _BIN_M
    return Ground(up, float(np.median(heights[near])), int(sel.sum()), tilt)
