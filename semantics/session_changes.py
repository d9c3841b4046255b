"""What changed between the sessions of one map (`slam run --map`): prior landmarks that are gone
from their place, and where the ones that moved went.

A landmark the prior sessions saw is *gone* when at least `landmarks.session_min_expected_views`
keyframes of the new session had its centroid in view (projected inside the image by
`session_view_margin`, in front of the camera within `semantics.label_max_distance_m`) and at
most `session_max_seen_fraction` of them observed it (a stray box on the spot where it stood is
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


def views_of(point_m: np.ndarray, poses: Sequence[np.ndarray], camera: CameraIntrinsics, margin: float, max_distance_m: float) -> int:
    """How many of the camera poses (T_world_cam) have `point_m` in view (module docstring)."""
    if not poses:
        return 0
    T = np.asarray(poses)
    p = np.einsum("nji,nj->ni", T[:, :3, :3], point_m[None, :] - T[:, :3, 3])  # into each camera
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = camera.fx * p[:, 0] / z + camera.cx
        v = camera.fy * p[:, 1] / z + camera.cy
    mu, mv = margin * camera.width, margin * camera.height
    inside = (z > 0.3) & (z <= max_distance_m) & (u >= mu) & (u < camera.width - mu) & (v >= mv) & (v < camera.height - mv)
    return int(inside.sum())


def session_changes(
    landmarks: Sequence, first_session_kf: int, poses: Mapping[int, np.ndarray], camera: CameraIntrinsics,
    min_expected_views: int, max_move_m: float, margin: float, max_distance_m: float, max_seen_fraction: float = 0.0,
) -> tuple[list, list[SessionChange]]:
    """(the landmarks to keep, the changes) for `landmarks` (semantics.landmarks.Landmark) of a
    map whose new session's keyframes are those from `first_session_kf` on."""
    new_poses = [np.asarray(T) for k, T in sorted(poses.items()) if k >= first_session_kf]
    prior = [lm for lm in landmarks if lm.keyframes and min(lm.keyframes) < first_session_kf]
    new_only = [lm for lm in landmarks if lm.keyframes and min(lm.keyframes) >= first_session_kf]
    gone = []
    for lm in prior:
        n = views_of(np.asarray(lm.centroid_m), new_poses, camera, margin, max_distance_m)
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
