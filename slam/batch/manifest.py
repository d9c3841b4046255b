"""The sequences of a batch: `slam batch` INPUTs (bags, dataset folders, manifest YAML files)
turned into `BatchItem`s, each with its own name and configuration.

A manifest is YAML: either a list of entries, or a mapping with `sequences:` (that list) and
optionally `defaults:` (one entry's keys but `path` and `name`, applied to every sequence before
its own). An entry is a path, or a mapping with
- `path` (required): a bag or dataset folder, relative to the manifest's folder unless absolute;
- `name`: the run folder's name under DIR/runs/ (default: the path's name without suffix);
- `config`: a YAML file or list of them (relative to the manifest, or a name in config/);
- `set`: a `section.key=value` override or list of them;
- `detector`: a detector spec (`--detector`);
- `frames`: N, the first N frames (source.max_frames), or a range "A:B" (quoted: YAML reads an
  unquoted 10:20 as a number), frames A to B-1 as `slam run --frames A:B` (source.frames).
Precedence, lowest first: the defaults (and $SLAM_CONFIG), the command's --config files, the manifest's
defaults and then the entry's config files, the command's --set and --detector, the defaults' and
then the entry's set, frames and detector: a sequence's own keys win.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import yaml

from slam.config import EvaluationConfig, SlamConfig, load_configs, named_config_file
from slam.sources import sensor_config_files
from slam.errors import InputError

ENTRY_KEYS = {"path", "name", "config", "set", "detector", "frames"}
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


@dataclass(frozen=True)
class BatchItem:
    """One sequence of a batch: where it is, its run folder's name, its run's configuration and
    the evaluation settings its summary row is scored with."""

    name: str
    path: Path
    config: SlamConfig
    evaluation: EvaluationConfig


def is_manifest(path: Path) -> bool:
    return path.suffix in (".yaml", ".yml") and path.is_file()


def _as_list(value: Any, key: str, origin: Path) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    if isinstance(value, list) and all(isinstance(v, str) for v in value):
        return list(value)
    raise InputError(origin, f"'{key}' must be a string or a list of strings")


def _config_path(value: str, base: Path) -> Path:
    """An entry's config file: relative to the manifest's folder, else a name in config/ as
    --config takes it (slam.config.named_config_file: 7scenes.yaml, thesis-mapping)."""
    path = Path(value)
    if path.is_absolute() or (base / path).exists():
        return path if path.is_absolute() else base / path
    return named_config_file(path) or base / path


def _frames_override(frames: Any, origin: Path) -> str:
    """The `--set` of an entry's `frames`: N (the first N frames, source.max_frames) or "A:B"
    (Python slice rules, as `slam run --frames A:B`, source.frames)."""
    if isinstance(frames, int) and not isinstance(frames, bool) and frames >= 1:
        return f"source.max_frames={frames}"
    if isinstance(frames, str) and re.fullmatch(r"\s*-?\d*\s*:\s*-?\d*\s*", frames):
        return f"source.frames='{frames.strip()}'"
    raise InputError(origin, f"'frames' must be a number of frames N or a range \"A:B\", got {frames!r}")


def _entry_overrides(entry: dict, base: Path, origin: Path) -> tuple[list[Path], list[str]]:
    """The config files and `--set` overrides an entry (or the defaults) asks for."""
    unknown = sorted(set(entry) - ENTRY_KEYS)
    if unknown:
        raise InputError(origin, f"unknown key '{unknown[0]}' in a sequence (known: {', '.join(sorted(ENTRY_KEYS))})")
    files = [_config_path(v, base) for v in _as_list(entry.get("config"), "config", origin)]
    sets = _as_list(entry.get("set"), "set", origin)
    frames = entry.get("frames")
    if frames is not None:
        sets.append(_frames_override(frames, origin))
    detector = entry.get("detector")
    if detector is not None:
        if not isinstance(detector, str):
            raise InputError(origin, "'detector' must be a detector spec such as none or onnx:MODEL.onnx")
        sets.append(f"semantics.detector={detector}")
    return files, sets


def _read_manifest(path: Path) -> tuple[dict, list]:
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise InputError(path, "not valid YAML" + (f" at line {mark.line + 1}" if mark is not None else "")) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot be read ({exc.__class__.__name__})") from None
    if isinstance(data, list):
        return {}, data
    if not isinstance(data, dict) or not isinstance(data.get("sequences"), list):
        raise InputError(path, "a manifest is a list of sequences or a mapping with a 'sequences' list")
    extra = sorted(set(data) - {"sequences", "defaults"})
    if extra:
        raise InputError(path, f"unknown key '{extra[0]}' (a manifest has 'sequences' and 'defaults')")
    defaults = data.get("defaults") or {}
    if not isinstance(defaults, dict) or {"path", "name"} & set(defaults):
        raise InputError(path, "'defaults' must be a mapping of sequence keys other than path and name")
    return defaults, data["sequences"]


def _manifest_entries(path: Path) -> list[tuple[Path, str | None, list[Path], list[str]]]:
    """(sequence path, explicit name, config files, overrides) of each manifest entry."""
    defaults, entries = _read_manifest(path)
    base = path.parent
    d_files, d_sets = _entry_overrides(defaults, base, path)
    out = []
    for k, entry in enumerate(entries, start=1):
        if isinstance(entry, str):
            entry = {"path": entry}
        if not isinstance(entry, dict) or not isinstance(entry.get("path"), str):
            raise InputError(path, f"sequence {k} has no 'path'")
        name = entry.get("name")
        if name is not None and (not isinstance(name, str) or not _NAME.match(name)):
            raise InputError(path, f"sequence {k}: name {name!r} must be letters, digits, '.', '_' or '-'")
        files, sets = _entry_overrides(entry, base, path)
        seq = Path(entry["path"])
        out.append((seq if seq.is_absolute() else base / seq, name, d_files + files, d_sets + sets))
    return out


def _default_name(path: Path) -> str:
    stem = path.name[: -len(path.suffix)] if path.suffix in (".bag", ".db3", ".mcap") else path.name
    return re.sub(r"[^A-Za-z0-9._-]", "_", stem).lstrip("._-") or "sequence"


def expand_inputs(
    inputs: Sequence[Path], config_files: Sequence[Path] = (), overrides: Sequence[str] = ()
) -> list[BatchItem]:
    """Every sequence of the INPUTs, in order, each with its validated configuration. Derived
    names that repeat get -2, -3, ...; an explicit manifest name that repeats is an error."""
    raw: list[tuple[Path, str | None, list[Path], list[str]]] = []
    for path in map(Path, inputs):
        if is_manifest(path):
            raw += _manifest_entries(path)
        else:
            raw.append((path, None, [], []))
    if not raw:
        raise InputError(inputs[0] if inputs else None, "no sequence to run")
    explicit = [name for _, name, _, _ in raw if name]
    taken: set[str] = set()
    for name in explicit:
        if name in taken:
            raise InputError(None, f"two sequences are named {name!r}: names must differ (they name the run folders)")
        taken.add(name)
    items = []
    for path, name, files, sets in raw:
        if name is None:
            stem, k = _default_name(path), 1
            name = stem
            while name in taken:
                k += 1
                name = f"{stem}-{k}"
            taken.add(name)
        cfg, tools = load_configs([*sensor_config_files(path), *config_files, *files], [*overrides, *sets])
        items.append(BatchItem(name, path, cfg, tools.evaluation))
    return items
