"""Keyframe selection: a tracked frame becomes a keyframe when it has moved or turned far enough
from the current keyframe, when the overlap drops (PnP inliers below a floor, or below a fraction
of the inliers of the first frame tracked against the keyframe, so low-texture scenes do not
flood the graph with keyframes), or when the keyframe is too old."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam.config import KeyframesConfig
from slam.types import TrackMethod


@dataclass(frozen=True)
class KeyframeDecision:
    new_keyframe: bool
    reason: str  # "translation", "rotation", "inliers", "overlap", "age", "tracking", or "" when none


class KeyframeSelector:
    """Pure decision logic; the odometry owns the keyframes themselves."""

    def __init__(self, config: KeyframesConfig) -> None:
        self.config = config

    def decide(
        self,
        T_kf_cam: np.ndarray,
        method: TrackMethod,
        inliers: int,
        reference_inliers: int,
        frames_since_keyframe: int,
    ) -> KeyframeDecision:
        """`method` is how the frame was tracked (PNP or ICP; lost frames are not offered); `inliers` its PnP inliers
        against the keyframe; `reference_inliers` those of the first frame tracked against the
        keyframe (0 = none yet)."""
        c = self.config
        if method == TrackMethod.ICP:
            # features failed against this keyframe: a new keyframe gives them a fresh start
            return KeyframeDecision(frames_since_keyframe >= c.min_frames, "tracking")
        if inliers < c.min_inliers:
            return KeyframeDecision(True, "inliers")
        if reference_inliers > 0 and inliers < c.min_inlier_fraction * reference_inliers:
            return KeyframeDecision(True, "overlap")
        if frames_since_keyframe >= c.max_frames:
            return KeyframeDecision(True, "age")
        if frames_since_keyframe < c.min_frames:
            return KeyframeDecision(False, "")
        dist_m = float(np.linalg.norm(T_kf_cam[:3, 3]))
        if dist_m > c.max_translation_m:
            return KeyframeDecision(True, "translation")
        cos = (np.trace(T_kf_cam[:3, :3]) - 1.0) / 2.0
        angle_deg = float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
        if angle_deg > c.max_rotation_deg:
            return KeyframeDecision(True, "rotation")
        return KeyframeDecision(False, "")
