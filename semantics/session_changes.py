"""What changed between the sessions of one map (`slam run --map`): prior landmarks that are gone
from their place, and where the ones that moved went.

A landmark the prior sessions saw is *gone* when at least `landmarks.session_min_expected_views`
keyframes of the new session had it in view (at least `session_min_visible_fraction` of its box's
projected rectangle inside the image, the box in front of the camera, its centre within
`semantics.labels.max_distance_m`) and at most `session_max_seen_fraction` of them observed it (a stray box on the spot where it stood is
not the object). A gone landmark has *moved*
when a landmark of its class that only the new session saw lies within `session_max_move_m`
(the nearest such, each used once): the object is then kept once, at its new place (the new
landmark, flagged with where it was), and the old one is dropped. A gone landmark with no such
partner is `missing`: it is no longer a landmark (the map says what is there now), and the
change keeps where it was. Pure: landmarks, poses and the camera in, decisions out.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from slam.se3 import invert, transform_points
from slam.types import CameraIntrinsics


@dataclass(frozen=True)
class SessionChange:
    """One landmark's change in the new session (landmarks.json `session_change`)."""

    kind: str  # "moved" (kept at its new place) or "missing" (no longer a landmark)
    landmark_id: int  # the landmark kept (moved), the one dropped (missing)
    class_name: str
    prior_landmark_id: int  # the prior sessions' landmark (the same id when missing)
    prior_centroid_m: np.ndarray  # (3,) world, m
    centroid_m: np.ndarray  # (3,) world, m: where it is now (the prior place when missing)
    views_without_observation: int  # new-session keyframes that had the prior place in view (a few may have seen it)

    def as_json(self) -> dict:
        return {"kind": self.kind, "prior_landmark_id": self.prior_landmark_id,
                "prior_centroid_m": [round(float(v), 6) for v in self.prior_centroid_m],
                "moved_m": round(float(np.linalg.norm(self.centroid_m - self.prior_centroid_m)), 4),
                "views_without_observation": self.views_without_observation}


def visible_fraction(box_centre_m: np.ndarray, extent_m: np.ndarray, rotation: np.ndarray, T_world_cam: np.ndarray,
                     camera: CameraIntrinsics, max_distance_m: float) -> float:
    """The fraction (0..1) of the oriented box's projected bounding rectangle (its 8 corners in the
    image) that lies inside the image; 0 when its centre is nearer than 0.3 m or beyond
    `max_distance_m` along the optical axis, or a corner is not in front of the camera (< 5 cm)."""
    signs = np.array([[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5) for sz in (-0.5, 0.5)])
    corners_w = box_centre_m + (signs * extent_m) @ rotation.T
    p = transform_points(invert(T_world_cam), np.vstack([box_centre_m, corners_w]))  # into the camera
    if not 0.3 < p[0, 2] <= max_distance_m or p[1:, 2].min() < 0.05:
        return 0.0
    u = camera.fx * p[:, 0] / p[:, 2] + camera.cx
    v = camera.fy * p[:, 1] / p[:, 2] + camera.cy
    return _inside(u, camera.width) * _inside(v, camera.height)


def _inside(x: np.ndarray, size: int) -> float:
    """The fraction of the span of corner coordinates x[1:] (px) within [0, size); for a span under
    a pixel (a box of no extent) whether the centre x[0] is."""
    lo, hi = float(x[1:].min()), float(x[1:].max())
    if hi - lo < 1.0:
        return float(0.0 <= x[0] < size)
    return max(0.0, min(hi, size) - max(lo, 0.0)) / (hi - lo)


def views_of(lm, poses: Sequence[np.ndarray], camera: CameraIntrinsics, min_visible_fraction: float, max_distance_m: float) -> int:
    """How many of the camera poses (T_world_cam) have landmark `lm` (box_centre_m, extent_m,
    rotation) in view: at least `min_visible_fraction` of its box (visible_fraction). A box, not
    its centroid with a fixed border: a small object whose centre lies near the image border is
    still mostly in view, and which side of a border band its centre fell on decided a view."""
    c, e, R = np.asarray(lm.box_centre_m, float), np.asarray(lm.extent_m, float), np.asarray(lm.rotation, float)
    return sum(1 for T in poses if visible_fraction(c, e, R, np.asarray(T), camera, max_distance_m) >= min_visible_fraction)


def session_changes(
    landmarks: Sequence, first_session_kf: int, poses: Mapping[int, np.ndarray], camera: CameraIntrinsics,
    min_expected_views: int, max_move_m: float, min_visible_fraction: float, max_distance_m: float, max_seen_fraction: float = 0.0,
) -> tuple[list, list[SessionChange]]:
    """(the landmarks to keep, the changes) for `landmarks` (semantics.landmarks.Landmark) of a
    map whose new session's keyframes are those from `first_session_kf` on."""
    new_poses = [np.asarray(T) for k, T in sorted(poses.items()) if k >= first_session_kf]
    prior = [lm for lm in landmarks if lm.keyframes and min(lm.keyframes) < first_session_kf]
    new_only = [lm for lm in landmarks if lm.keyframes and min(lm.keyframes) >= first_session_kf]
    gone = []
    for lm in prior:
        n = views_of(lm, new_poses, camera, min_visible_fraction, max_distance_m)
        seen = sum(1 for k in lm.keyframes if k >= first_session_kf)
        if n >= min_expected_views and seen <= max_seen_fraction * n:
            gone.append((lm, n))
    changes: list[SessionChange] = []
    dropped: set[int] = set()
    used: set[int] = set()
    for lm, n in sorted(gone, key=lambda g: -g[1]):
        partners = [c for c in new_only if c.class_id == lm.class_id and c.id not in used
                    and np.linalg.norm(np.asarray(c.centroid_m) - lm.centroid_m) <= max_move_m]
        if partners:
            c = min(partners, key=lambda c: np.linalg.norm(np.asarray(c.centroid_m) - lm.centroid_m))
            used.add(c.id)
            dropped.add(lm.id)
            changes.append(SessionChange("moved", c.id, lm.class_name, lm.id, np.asarray(lm.centroid_m), np.asarray(c.centroid_m), n))
        else:
            dropped.add(lm.id)
            changes.append(SessionChange("missing", lm.id, lm.class_name, lm.id, np.asarray(lm.centroid_m), np.asarray(lm.centroid_m), n))
    return [lm for lm in landmarks if lm.id not in dropped], changes
