"""Value types shared by every stage: camera, frame, trajectory.

This module imports numpy only and no stage; frontend, backend and semantics may import it.
Conventions (DESIGN.md): OpenCV optical camera frame, poses are 4x4 `T_world_cam` in metres,
`rgb` is HxWx3 uint8 in RGB order, `depth_m` is HxW float32 metres with 0 for "no depth".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

# world axis names (config `landmarks.up_axis`, landmarks.json `up_axis`) -> unit vectors
AXIS_VECTORS: dict[str, tuple[float, float, float]] = {
    "x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0),
    "-x": (-1.0, 0.0, 0.0), "-y": (0.0, -1.0, 0.0), "-z": (0.0, 0.0, -1.0),
}


class StrEnum(str, Enum):
    """An enum whose members are their string values: they compare equal to, format as and
    serialise to JSON as those strings (enum.StrEnum, which needs Python 3.11)."""

    __str__ = str.__str__
    __format__ = str.__format__
    __hash__ = str.__hash__  # a member is found under its string in a dict, and the other way round


class TrackMethod(StrEnum):
    """How a frame got its pose (frontend/odometry.py `TrackResult.method`, slam/tracking_loss.py)."""

    INIT = "init"  # the first frame
    PNP = "pnp"
    ICP = "icp"
    LOST = "lost"  # no pose
    RELOC = "reloc"  # restarted against an old keyframe
    SEGMENT = "segment"  # restarted as the first keyframe of a new map segment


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
    colour_camera: CameraIntrinsics | None = None  # the colour camera where it is not `camera` (the depth one)
    colour_camera_origin: str = ""


# --- values passed between frontend, backend and the pipeline -------------------------------


@dataclass(frozen=True)
class OdometryEdge:
    """Relative motion between two consecutive keyframes, from the frontend, for the graph.
    `T_from_to` is the pose of keyframe `to_kf` in the camera frame of `from_kf`.
    `sigmas` are 1-sigma uncertainties, rotation first (rad, 3), then translation (m, 3)."""

    from_kf: int
    to_kf: int
    T_from_to: np.ndarray  # (4, 4)
    sigmas: np.ndarray  # (6,) rad, rad, rad, m, m, m


@dataclass(frozen=True)
class PointTracks:
    """Observations of `num_tracks` world points seen by several keyframes, one row per
    (keyframe, keypoint) (frontend.tracks builds them, the final bundle adjustment uses them)."""

    track: np.ndarray  # (M,) int, track index 0 .. num_tracks-1
    kf_id: np.ndarray  # (M,) int
    uv_px: np.ndarray  # (M, 2) float64, keypoint in the colour image, px
    level_scale: np.ndarray  # (M,) float64, pyramid scale of the keypoint (1 = finest), ratio
    depth_m: np.ndarray  # (M,) float64, measured depth of the keypoint, NaN where none, m
    p_world_m: np.ndarray  # (num_tracks, 3) float64, initial world point (from its nearest observation with depth), m

    @property
    def num_tracks(self) -> int:
        return len(self.p_world_m)

    def __len__(self) -> int:
        return len(self.track)


@dataclass(frozen=True)
class LoopConstraint:
    """A verified loop candidate: `T_match_query` is the pose of keyframe `query_kf` in the camera
    frame of keyframe `match_kf`, from PnP between the two. Sigmas ordered as in OdometryEdge."""

    query_kf: int
    match_kf: int
    T_match_query: np.ndarray  # (4, 4)
    sigmas: np.ndarray  # (6,)
    score: float  # place-recognition score (normalised BoW similarity)
    inliers: int  # PnP inliers of the geometric verification
    # (6, 6) the same ordering, the full covariance whose diagonal `sigmas` is (loops.full_covariance);
    # None: independent sigmas
    covariance: np.ndarray | None = None


# --- values passed from semantics to the pipeline -------------------------------------------


@dataclass(frozen=True)
class Detections:
    """2D detection boxes of one frame. `boxes_xyxy[i]` = (x1, y1, x2, y2) in image pixels
    (continuous coordinates, x right, y down; the pixel (u, v) covers [u, u+1) x [v, v+1)),
    `class_ids[i]` indexes the detector's `class_names`, `scores[i]` is in [0, 1]."""

    boxes_xyxy: np.ndarray  # (N, 4) float32, px
    scores: np.ndarray  # (N,) float32, [0, 1]
    class_ids: np.ndarray  # (N,) int64, index into the detector's class list
    stamp_s: float  # seconds, the frame's stamp

    def __post_init__(self) -> None:
        n = len(self.scores)
        if self.boxes_xyxy.shape != (n, 4) or self.class_ids.shape != (n,):
            raise ValueError(
                f"Detections needs (N,4) boxes, (N,) scores and (N,) class ids, got "
                f"{self.boxes_xyxy.shape}, {self.scores.shape}, {self.class_ids.shape}"
            )

    def __len__(self) -> int:
        return len(self.scores)

    @staticmethod
    def empty(stamp_s: float) -> "Detections":
        return Detections(
            np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64), stamp_s
        )


@dataclass(frozen=True)
class TrackedBox:
    """One box carried from frame to frame by the box tracker (thesis §4.2)."""

    box_xyxy: np.ndarray  # (4,) float32, px, as in Detections
    class_id: int  # index into the detector's class list
    score: float  # score after the update rule (boosted when re-detected, halved when not)
    avg_score: float  # moving average of `score` over the last W frames
    track_id: int  # stable id while the box is tracked
    age: int  # frames since the track started (0 = created in this frame)
    detected: bool  # True when a detection confirmed the box in this frame


@dataclass(frozen=True)
class TrackedBoxes:
    """The tracker's boxes at one frame."""

    stamp_s: float  # seconds
    boxes: tuple[TrackedBox, ...] = ()

    def __len__(self) -> int:
        return len(self.boxes)

    def as_detections(self, use_average: bool = True) -> Detections:
        """The boxes as Detections, scored by the moving average (or the raw score)."""
        if not self.boxes:
            return Detections.empty(self.stamp_s)
        return Detections(
            np.array([b.box_xyxy for b in self.boxes], np.float32).reshape(-1, 4),
            np.array([b.avg_score if use_average else b.score for b in self.boxes], np.float32),
            np.array([b.class_id for b in self.boxes], np.int64),
            self.stamp_s,
        )
