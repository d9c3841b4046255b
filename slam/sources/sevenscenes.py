"""7-Scenes-style folders: frame-XXXXXX.color.jpg / .depth.png (mm, 0 and 65535 invalid) /
.pose.txt (camera-to-world 4x4), camera-intrinsics.txt (3x3 K); frame i is at i / fps."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Iterator

import numpy as np

from slam.config import SlamConfig
from slam.errors import InputError
from slam.sources.base import Source, check_frame_shapes, depth_mm_to_m, select_frames
from slam.sources.images import read_depth_raw, read_rgb
from slam.types import CameraIntrinsics, RGBDFrame, SourceInfo, Trajectory

_COLOR = re.compile(r"^frame-(\d+)\.color\.(jpg|png)$")


def is_sevenscenes(path: Path) -> bool:
    return path.is_dir() and any(_COLOR.match(p.name) for p in path.iterdir())


class SevenScenesSource(Source):
    format = "7scenes"
    depth_registered = False  # two uncalibrated Kinect cameras: colour and depth slightly misaligned

    def __init__(self, path: Path, config: SlamConfig) -> None:
        self.path = Path(path)
        self._config = config
        entries = sorted(
            (int(m.group(1)), p) for p in self.path.iterdir() if (m := _COLOR.match(p.name))
        )
        if not entries:
            raise InputError(self.path, "no frame-XXXXXX.color.jpg files in this folder")
        entries = select_frames(entries, config.source, self.path)
        self._numbers = [n for n, _ in entries]
        self._colour = [p for _, p in entries]
        self._fps = config.source.sevenscenes_fps
        self._camera, self._camera_origin = self._read_intrinsics()
        self._set_focal_lengths(config.source.sevenscenes_depth_focal_px, config.source.sevenscenes_colour_focal_px)
        self._gt = self._read_poses()

    def _set_focal_lengths(self, depth_px: float | None, colour_px: float | None) -> None:
        """The two Kinect cameras' own focal lengths where the configuration gives them
        (config/7scenes.yaml says where each comes from): the depth camera's replaces the file's,
        the colour camera becomes a second camera (same principal point, zero baseline)."""
        c = self._camera
        if depth_px is not None:
            self._camera = CameraIntrinsics(depth_px, depth_px, c.cx, c.cy, c.width, c.height)
            self._camera_origin += ", focal length source.sevenscenes_depth_focal_px"
        if colour_px is not None:
            d = self._camera
            self._colour_camera = CameraIntrinsics(colour_px, colour_px, d.cx, d.cy, d.width, d.height)
            self._colour_camera_origin = "source.sevenscenes_colour_focal_px"

    def _read_intrinsics(self) -> tuple[CameraIntrinsics, str]:
        k_path = self.path / "camera-intrinsics.txt"
        first = read_rgb(self._colour[0])
        h, w = first.shape[:2]
        if k_path.exists():
            try:
                K = np.loadtxt(k_path)
            except ValueError:
                raise InputError(k_path, "not a 3x3 matrix of numbers") from None
            if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
                raise InputError(k_path, f"expected a 3x3 K with positive focal lengths, got shape {K.shape}")
            return CameraIntrinsics(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), w, h), "file"
        if self._config.camera is not None:
            return self._config.camera.intrinsics(), "config"
        raise InputError(self.path, "no camera-intrinsics.txt and no camera in the configuration (--config 7scenes.yaml)")

    def _read_poses(self) -> Trajectory | None:
        stamps, poses = [], []
        for n in self._numbers:
            p = self.path / f"frame-{n:06d}.pose.txt"
            if not p.exists():
                return None if not poses else self._partial_gt_error(p)
            try:
                T = np.loadtxt(p)
            except ValueError:
                raise InputError(p, "not a 4x4 matrix of numbers") from None
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise InputError(p, f"expected a finite 4x4 pose, got shape {T.shape}")
            stamps.append(n / self._fps)
            poses.append(_nearest_rigid(p, T))
        return Trajectory(np.array(stamps), np.array(poses))

    def _partial_gt_error(self, p: Path):
        raise InputError(p, "pose file missing while earlier frames have one")

    def __len__(self) -> int:
        return len(self._colour)

    @property
    def stamps_s(self) -> np.ndarray:
        return np.array(self._numbers, dtype=np.float64) / self._fps

    def __iter__(self) -> Iterator[RGBDFrame]:
        for index, (n, colour) in enumerate(zip(self._numbers, self._colour)):
            rgb = read_rgb(colour)
            depth_path = self.path / f"frame-{n:06d}.depth.png"
            depth = depth_mm_to_m(read_depth_raw(depth_path))
            check_frame_shapes(depth_path, rgb, depth, self._camera)
            yield RGBDFrame(index, n / self._fps, rgb, depth, self._camera)

    def info(self) -> SourceInfo:
        return SourceInfo(
            path=str(self.path),
            format=self.format,
            frame_count=len(self),
            camera=self._camera,
            camera_origin=self._camera_origin,
            colour_camera=self._colour_camera,
            colour_camera_origin=self._colour_camera_origin,
            depth_encoding="16-bit PNG, millimetres (0 and 65535 invalid)",
            duration_s=(self._numbers[-1] - self._numbers[0]) / self._fps,
            has_ground_truth=self._gt is not None,
        )


def _nearest_rigid(path: Path, T: np.ndarray) -> np.ndarray:
    """`T` with its rotation block replaced by the nearest rotation (SVD). KinectFusion's poses
    drift from orthonormal in float32 (singular values 0.9998 by the end of redkitchen): the
    transpose is then not the inverse: two consecutive frames' relative rotation taken with it
    came out 1.1 deg too large (median; up to 1.8)."""
    U, S, Vt = np.linalg.svd(T[:3, :3])
    if np.linalg.det(U @ Vt) < 0 or S.min() < 0.9 or S.max() > 1.1:
        raise InputError(path, f"the rotation block is not a rotation (singular values {np.round(S, 3).tolist()})")
    out = T.copy()
    out[:3, :3] = U @ Vt
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out
