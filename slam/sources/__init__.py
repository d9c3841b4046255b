"""Sequence sources behind one factory: `open_source(path, config)` returns a `Source` for a
ROS1 bag, a ROS2 bag (.db3 / .mcap, file or folder), a TUM folder or a 7-Scenes folder."""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

from slam.config import CONFIG_DIR, SlamConfig, load_config
from slam.errors import InputError
from slam.sources.base import Source

__all__ = ["Source", "open_source", "open_bag", "open_dataset", "sensor_config_files", "load_source_config"]


def _is_bag(path: Path) -> bool:
    if path.is_file():
        return path.suffix in (".bag", ".db3", ".mcap")
    return path.is_dir() and (path / "metadata.yaml").exists()


def open_bag(path: str | Path, config: SlamConfig) -> Source:
    from slam.sources.rosbag import BagSource

    path = Path(path)
    if not path.exists():
        raise InputError(path, "does not exist")
    return BagSource(path, config)


def open_dataset(path: str | Path, config: SlamConfig) -> Source:
    from slam.sources.sevenscenes import SevenScenesSource, is_sevenscenes
    from slam.sources.tum import TumSource, is_tum

    path = Path(path)
    if not path.exists():
        raise InputError(path, "does not exist")
    if not path.is_dir():
        raise InputError(path, "is a file, a dataset is a folder (use --bag for bags)")
    if not any(path.iterdir()):
        raise InputError(path, "folder is empty")
    if is_tum(path):
        return TumSource(path, config)
    if is_sevenscenes(path):
        return SevenScenesSource(path, config)
    raise InputError(path, "not a dataset folder: neither rgb.txt+depth.txt (TUM) nor frame-*.color.jpg (7-Scenes)")


def open_source(path: str | Path, config: SlamConfig) -> Source:
    """Any source, by what the path holds."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "does not exist")
    if _is_bag(path):
        return open_bag(path, config)
    if path.is_file():
        raise InputError(path, "not a bag (.bag, .db3, .mcap) and not a dataset folder")
    return open_dataset(path, config)


def sensor_config_files(path: str | Path) -> list[Path]:
    """The sensor configuration a sequence is run with by default, under the user's files:
    `config/7scenes.yaml` (the colour camera's calibration) for a 7-Scenes folder, else none."""
    from slam.sources.sevenscenes import is_sevenscenes

    path = Path(path)
    return [CONFIG_DIR / "7scenes.yaml"] if is_sevenscenes(path) else []


def load_source_config(
    path: str | Path | None, files: Iterable[str | Path] = (), overrides: Iterable[str] = ()
) -> SlamConfig:
    """`load_config` for running `path`: the defaults (and $SLAM_CONFIG), then the sequence's sensor file
    (`sensor_config_files`), then `files`, then the `section.key=value` overrides."""
    sensor = sensor_config_files(path) if path is not None and Path(path).is_dir() else []
    return load_config([*sensor, *files], list(overrides))


def with_source_colour_camera(config: SlamConfig, source: Source) -> SlamConfig:
    """The configuration with the source's own colour camera (a bag's colour CameraInfo beside
    the depth camera's): `features.colour_focal_scale` = colour fx / depth fx, which
    frontend.features.colour_camera applies (same principal point, zero baseline). A scale the
    configuration already sets (not 1) stays."""
    colour = source.colour_camera
    if colour is None or config.features.colour_focal_scale != 1.0:
        return config
    scale = colour.fx / source.camera.fx
    features = config.features.model_copy(update={"colour_focal_scale": scale})
    return config.model_copy(update={"features": features})
