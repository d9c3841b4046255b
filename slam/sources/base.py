"""The source interface: every RGB-D sequence (bag, dataset folder, synthetic world) becomes a
lazy stream of `RGBDFrame`s with one camera, plus ground truth where the source has it."""

from __future__ import annotations

import abc
from pathlib import Path
from typing import Iterator

import numpy as np

from slam.errors import InputError
from slam.types import CameraIntrinsics, RGBDFrame, SourceInfo, Trajectory


class Source(abc.ABC):
    """A sequence of registered colour/depth frames. Iterating reads frames lazily, so memory
    stays flat whatever the sequence's size; iterating again starts from the beginning."""

    path: Path
    format: str
    _camera: CameraIntrinsics  # set by each source's constructor
    _gt: Trajectory | None = None
    # whether each depth pixel is measured along the colour pixel's ray (depth registered to the
    # colour camera): the odometry's 3D residuals (`odometry.depth_residual: auto`) need it
    depth_registered: bool = True
    # the colour camera where the source knows it apart from `camera` (the depth camera, which
    # lifts depth): a bag with a depth CameraInfo beside unregistered depth; None = `camera`
    _colour_camera: CameraIntrinsics | None = None
    _colour_camera_origin: str = ""

    @property
    def camera(self) -> CameraIntrinsics:
        return self._camera

    @property
    def colour_camera(self) -> CameraIntrinsics | None:
        return self._colour_camera

    @abc.abstractmethod
    def __len__(self) -> int:
        """Number of frames the stream yields (paired, within `max_frames`)."""

    @abc.abstractmethod
    def __iter__(self) -> Iterator[RGBDFrame]: ...

    @property
    @abc.abstractmethod
    def stamps_s(self) -> np.ndarray:
        """Stamps (s) of the frames the stream yields, known without decoding images."""

    @property
    def ground_truth(self) -> Trajectory | None:
        """Ground-truth `T_world_cam` with its own stamps (not necessarily the frames'), or None."""
        return self._gt

    @property
    def problems(self) -> list[str]:
        """Problems met while reading (a damaged tail, unpaired frames): reported, not fatal."""
        return []

    @abc.abstractmethod
    def info(self) -> SourceInfo: ...


def frame_range(spec: str) -> slice:
    """The slice of a `source.frames` value "A:B" (either bound may be empty or negative)."""
    a, b = (part.strip() for part in spec.split(":"))
    return slice(int(a) if a else None, int(b) if b else None)


def select_frames(items: list, config, path: Path | str) -> list:
    """The frames a source yields out of all it holds: `config.frames` (A:B, Python slice rules)
    then `config.max_frames`; a range that selects no frame is an InputError."""
    n = len(items)
    if config.frames:
        items = items[frame_range(config.frames)]
        if not items:
            raise InputError(path, f"frames {config.frames.strip()} selects no frame of the {n} it holds")
    if config.max_frames:
        items = items[: config.max_frames]
    return items


def check_frame_shapes(path: Path | str, rgb: np.ndarray, depth: np.ndarray, camera: CameraIntrinsics) -> None:
    """Colour and depth must match each other and the camera: a clear error otherwise."""
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise InputError(path, f"colour image has shape {rgb.shape}, expected HxWx3")
    if rgb.shape[:2] != depth.shape[:2]:
        raise InputError(
            path,
            f"colour is {rgb.shape[1]}x{rgb.shape[0]} but depth is {depth.shape[1]}x{depth.shape[0]}",
        )
    if (camera.width, camera.height) != (rgb.shape[1], rgb.shape[0]):
        raise InputError(
            path,
            f"images are {rgb.shape[1]}x{rgb.shape[0]} but the intrinsics are for "
            f"{camera.width}x{camera.height}",
        )


def depth_mm_to_m(depth_mm: np.ndarray) -> np.ndarray:
    """uint16 millimetres (0 and 65535 invalid) to float32 metres with 0 = no depth."""
    depth = depth_mm.astype(np.float32) * np.float32(0.001)
    depth[depth_mm == 65535] = 0.0
    return depth


def depth_m_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """float32 metres (0 = none, NaN tolerated) to uint16 millimetres, 0 = no depth."""
    mm = np.nan_to_num(depth_m, nan=0.0, posinf=0.0, neginf=0.0) * 1000.0
    return np.clip(np.rint(mm), 0, 65534).astype(np.uint16)
