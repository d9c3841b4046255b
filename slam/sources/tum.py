"""TUM RGB-D folders: rgb.txt and depth.txt (`stamp path` lines), optional groundtruth.txt
(TUM trajectory), depth PNGs in units of 1/5000 m. Intrinsics from `camera.yaml` in the folder
(a configuration fragment with a `camera:` section, as the synthetic generator writes), else
from `config/tum-freiburgN.yaml` by the folder's name, else from the configuration."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Iterator

import numpy as np
import yaml

from slam.config import CONFIG_DIR, CameraConfig, SlamConfig, load_config
from slam.errors import InputError
from slam.sources.base import Source, check_frame_shapes, select_frames
from slam.trajectory import associate_stamps
from slam.sources.images import read_depth_raw, read_rgb
from slam.trajectory import read_tum
from slam.types import CameraIntrinsics, RGBDFrame, SourceInfo


def is_tum(path: Path) -> bool:
    return path.is_dir() and (path / "rgb.txt").exists() and (path / "depth.txt").exists()


def read_list(path: Path) -> list[tuple[float, Path]]:
    """A TUM file list: `stamp relative/path` per line, # comments."""
    if not path.exists():
        raise InputError(path, "file list does not exist")
    entries = []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) < 2:
            raise InputError(path, f"line {lineno} needs 'stamp filename'")
        try:
            stamp = float(parts[0])
        except ValueError:
            raise InputError(path, f"line {lineno}: '{parts[0]}' is not a timestamp") from None
        entries.append((stamp, path.parent / parts[1]))
    entries.sort(key=lambda e: e[0])
    return entries


class TumSource(Source):
    format = "tum"

    def __init__(self, path: Path, config: SlamConfig) -> None:
        self.path = Path(path)
        self._scale = config.source.tum_depth_scale
        rgb = read_list(self.path / "rgb.txt")
        depth = read_list(self.path / "depth.txt")
        if not rgb:
            raise InputError(self.path / "rgb.txt", "lists no images")
        if not depth:
            raise InputError(self.path / "depth.txt", "lists no images")
        pairs = associate_stamps(np.array([s for s, _ in rgb]), np.array([s for s, _ in depth]), config.source.sync_tolerance_s)
        self.unpaired_rgb = len(rgb) - len(pairs)
        self.unpaired_depth = len(depth) - len(pairs)
        pairs = select_frames(pairs, config.source, self.path) if pairs else pairs
        self._pairs = [(rgb[i][0], rgb[i][1], depth[j][1]) for i, j in pairs]
        if not self._pairs:
            raise InputError(self.path, f"no colour image has a depth image within {config.source.sync_tolerance_s} s")
        for _, rp, dp in self._pairs:  # a missing file is an error now, not after 10 minutes
            if not rp.exists():
                raise InputError(self.path / "rgb.txt", f"names {rp.relative_to(self.path)}, which does not exist")
            if not dp.exists():
                raise InputError(self.path / "depth.txt", f"names {dp.relative_to(self.path)}, which does not exist")
        self._camera, self._camera_origin = self._intrinsics(config)
        gt_path = self.path / "groundtruth.txt"
        self._gt = read_tum(gt_path) if gt_path.exists() else None

    def _intrinsics(self, config: SlamConfig) -> tuple[CameraIntrinsics, str]:
        own = self.path / "camera.yaml"
        if own.exists():
            data = yaml.safe_load(own.read_text()) or {}
            try:
                return CameraConfig.model_validate(data.get("camera")).intrinsics(), "camera.yaml"
            except Exception as exc:  # pydantic ValidationError, wrong type
                raise InputError(own, f"bad camera section: {str(exc).splitlines()[0]}") from None
        m = re.search(r"freiburg([123])", self.path.resolve().name)
        if m:
            cam = load_config([CONFIG_DIR / f"tum-freiburg{m.group(1)}.yaml"]).camera
            assert cam is not None
            return cam.intrinsics(), f"config/tum-freiburg{m.group(1)}.yaml"
        if config.camera is not None:
            return config.camera.intrinsics(), "config"
        raise InputError(
            self.path,
            "no intrinsics: no camera.yaml in the folder, no freiburgN in its name, no camera in the configuration",
        )

    @property
    def problems(self) -> list[str]:
        out = []
        if self.unpaired_rgb or self.unpaired_depth:
            out.append(f"{self.unpaired_rgb} colour and {self.unpaired_depth} depth images had no partner")
        return out

    def __len__(self) -> int:
        return len(self._pairs)

    @property
    def stamps_s(self) -> np.ndarray:
        return np.array([stamp for stamp, _, _ in self._pairs], dtype=np.float64)

    def __iter__(self) -> Iterator[RGBDFrame]:
        for index, (stamp, rp, dp) in enumerate(self._pairs):
            rgb = read_rgb(rp)
            depth = read_depth_raw(dp).astype(np.float32) / np.float32(self._scale)
            check_frame_shapes(dp, rgb, depth, self._camera)
            yield RGBDFrame(index, stamp, rgb, depth, self._camera)

    def info(self) -> SourceInfo:
        return SourceInfo(
            path=str(self.path),
            format=self.format,
            frame_count=len(self),
            camera=self._camera,
            camera_origin=self._camera_origin,
            depth_encoding=f"16-bit PNG, 1/{self._scale:g} m",
            duration_s=self._pairs[-1][0] - self._pairs[0][0],
            has_ground_truth=self._gt is not None,
            unpaired_rgb=self.unpaired_rgb,
            unpaired_depth=self.unpaired_depth,
        )
