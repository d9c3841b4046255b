"""Configuration: the pydantic models of every section, YAML loading and `--set` overrides.

This is the one place in code where configuration is defined. `config/default.yaml` holds the
defaults (with units); sensor files and `--config FILE` override them, then `--set a.b=v`.
Unknown keys, wrong types and out-of-range values are `InputError`s that name the file and key.
Stages receive their own section (a frozen pydantic model) as a typed value.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from slam.errors import InputError

CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"
DEFAULT_CONFIG = CONFIG_DIR / "default.yaml"


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CameraConfig(_Section):
    """Pinhole intrinsics in pixels."""

    fx: float = Field(gt=0, description="focal length x, px")
    fy: float = Field(gt=0, description="focal length y, px")
    cx: float = Field(description="principal point x, px")
    cy: float = Field(description="principal point y, px")
    width: int = Field(gt=0, description="image width, px")
    height: int = Field(gt=0, description="image height, px")

    def intrinsics(self):
        from slam.types import CameraIntrinsics

        return CameraIntrinsics(**self.model_dump())


class SourceConfig(_Section):
    """How sequences are read."""

    rgb_topic: str | None = Field(None, description="colour topic override (bags)")
    depth_topic: str | None = Field(None, description="depth topic override (bags)")
    info_topic: str | None = Field(None, description="CameraInfo topic override (bags)")
    sync_tolerance_s: float = Field(
        0.02, gt=0, le=1.0, description="colour/depth pairing tolerance, s"
    )
    max_frames: int | None = Field(None, gt=0, description="read at most this many frames")
    tum_depth_scale: float = Field(5000.0, gt=0, description="TUM depth PNG value per metre")
    sevenscenes_fps: float = Field(30.0, gt=0, description="7-Scenes frame rate, Hz")


class SlamConfig(_Section):
    """The whole configuration."""

    source: SourceConfig = SourceConfig()
    camera: CameraConfig | None = Field(None, description="fallback intrinsics")


def _read_yaml(path: Path) -> dict[str, Any]:
    if not path.exists():
        raise InputError(path, "configuration file does not exist")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise InputError(path, f"not valid YAML{where}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot be read ({exc.__class__.__name__})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise InputError(path, "a configuration file must be a mapping of sections")
    return data


def _merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _apply_override(data: dict[str, Any], override: str) -> dict[str, Any]:
    if "=" not in override:
        raise InputError("--set", f"'{override}' is not of the form section.key=value")
    dotted, raw = override.split("=", 1)
    keys = [k for k in dotted.strip().split(".") if k]
    if not keys:
        raise InputError("--set", f"'{override}' names no key")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError:
        value = raw
    update: dict[str, Any] = {keys[-1]: value}
    for key in reversed(keys[:-1]):
        update = {key: update}
    return _merge(data, update)


def _validate(data: dict[str, Any], origin: str) -> SlamConfig:
    try:
        return SlamConfig.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(p) for p in err["loc"]) or "(top level)"
        if err["type"] == "extra_forbidden":
            problem = f"unknown key '{key}'"
        else:
            problem = f"key '{key}': {err['msg']} (got {err.get('input')!r})"
        more = len(exc.errors()) - 1
        if more:
            problem += f" (+{more} more)"
        raise InputError(origin, problem) from None


def load_config(
    files: Iterable[str | Path] = (), overrides: Iterable[str] = (), *, use_default: bool = True
) -> SlamConfig:
    """default.yaml, then each file in order, then each `section.key=value` override."""
    data: dict[str, Any] = _read_yaml(DEFAULT_CONFIG) if use_default else {}
    origin = str(DEFAULT_CONFIG)
    _validate(data, origin)
    for f in files:
        path = Path(f)
        if not path.exists() and not path.is_absolute() and (CONFIG_DIR / path).exists():
            path = CONFIG_DIR / path  # `--config 7scenes.yaml` finds config/7scenes.yaml
        data = _merge(data, _read_yaml(path))
        origin = str(path)
        _validate(data, origin)
    overrides = list(overrides)
    for ov in overrides:
        data = _apply_override(data, ov)
        _validate(data, f"--set {ov}")
    return _validate(data, origin)


def sensor_config(name: str) -> SlamConfig:
    """The defaults merged with `config/<name>.yaml` (used by sources for dataset intrinsics)."""
    return load_config([CONFIG_DIR / f"{name}.yaml"])


def dump_config(config: SlamConfig) -> str:
    """The configuration actually used, as YAML (written as `config.yaml` by every run)."""
    return yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False)


def reference_table(model: type[BaseModel] = SlamConfig, prefix: str = "") -> list[tuple[str, str, str]]:
    """(key, default, description) for every key, for documentation that cannot drift."""
    rows: list[tuple[str, str, str]] = []
    defaults = load_config().model_dump(mode="json")
    for name, field in model.model_fields.items():
        key = f"{prefix}{name}"
        ann = field.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            rows.extend(reference_table(ann, key + "."))
            continue
        value: Any = defaults
        for part in key.split("."):
            value = value.get(part) if isinstance(value, dict) else None
        rows.append((key, repr(value), field.description or ""))
    return rows
