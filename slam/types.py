"""Value types shared by every stage: camera, frame, trajectory.

This module imports numpy only and no stage; frontend, backend and semantics may import it.
Conventions (DESIGN.md): OpenCV optical camera frame, poses are 4x4 `T_world_cam` in metres,
`rgb` is HxWx3 uint8 in RGB order, `depth_m` is HxW float32 metres with 0 for "no depth".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole camera, pixels. Colour and depth are registered to the same camera."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @property
    def K(self) -> np.ndarray:
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    def scaled(self, factor: float) -> "CameraIntrinsics":
        """The same camera for an image resized by `factor` (0.5 = half resolution)."""
        return CameraIntrinsics(
            fx=self.fx * factor,
            fy=self.fy * factor,
            cx=(self.cx + 0.5) * factor - 0.5,
            cy=(self.cy + 0.5) * factor - 0.5,
            width=int(round(self.width * factor)),
            height=int(round(self.height * factor)),
        )


@dataclass(frozen=True)
class RGBDFrame:
    """One registered colour + depth pair from a source."""

    index: int  # 0-based position in the stream
    stamp_s: float  # seconds (the colour image's stamp)
    rgb: np.ndarray  # HxWx3 uint8, RGB order
    depth_m: np.ndarray  # HxW float32, metres, 0 = no depth
    camera: CameraIntrinsics


@dataclass(frozen=True)
class Trajectory:
    """Timestamped camera poses: `T_world_cam[i]` is the pose at `stamps_s[i]`."""

    stamps_s: np.ndarray  # (N,) float64, seconds, increasing
    T_world_cam: np.ndarray  # (N, 4, 4) float64, metres

    def __post_init__(self) -> None:
        if self.stamps_s.ndim != 1 or self.T_world_cam.shape != (len(self.stamps_s), 4, 4):
            raise ValueError(
                f"Trajectory needs (N,) stamps and (N,4,4) poses, got {self.stamps_s.shape} "
                f"and {self.T_world_cam.shape}"
            )

    def __len__(self) -> int:
        return len(self.stamps_s)

    @property
    def positions_m(self) -> np.ndarray:
        return self.T_world_cam[:, :3, 3]


@dataclass(frozen=True)
class SourceInfo:
    """What `slam info` prints about a source."""

    path: str
    format: str  # "ros1", "ros2", "tum", "7scenes", "synthetic"
    frame_count: int
    camera: CameraIntrinsics | None
    camera_origin: str  # where the intrinsics came from: "camera_info", "config", "file"
    depth_encoding: str  # e.g. "16UC1 (mm)", "32FC1 (m)", "compressedDepth 16UC1 (mm)", "png x5000"
    duration_s: float
    has_ground_truth: bool
    rgb_topic: str | None = None
    depth_topic: str | None = None
    info_topic: str | None = None
    other_topics: tuple[str, ...] = ()
    unpaired_rgb: int = 0
    unpaired_depth: int = 0
    extra: dict = field(default_factory=dict)
