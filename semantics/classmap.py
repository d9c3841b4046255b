"""The map from a detector's own class names (COCO for YOLOX models) to the project's classes."""

from __future__ import annotations

from pathlib import Path

import yaml

from slam.config import CONFIG_DIR
from slam.errors import InputError


def resolve_config_file(name: str | Path) -> Path:
    """A path as given, or else the file of that name in config/."""
    path = Path(name)
    if not path.exists() and not path.is_absolute() and (CONFIG_DIR / path).exists():
        return CONFIG_DIR / path
    return path


def load_class_map(path: str | Path, classes: tuple[str, ...] | list[str]) -> dict[str, int | None]:
    """{source class name: index into `classes` or None (dropped)} from a YAML file with one
    mapping `coco_to_project: {name: project_class | null}`. Every target must be in `classes`."""
    path = resolve_config_file(path)
    if not path.exists():
        raise InputError(path, "class map file does not exist")
    try:
        data = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"class map cannot be read ({exc.__class__.__name__})") from None
    table = data.get("coco_to_project") if isinstance(data, dict) else None
    if not isinstance(table, dict) or not table:
        raise InputError(path, "expected a mapping 'coco_to_project: {name: class or null}'")
    index = {name: i for i, name in enumerate(classes)}
    out: dict[str, int | None] = {}
    for name, target in table.items():
        if target is None:
            out[str(name)] = None
        elif str(target) in index:
            out[str(name)] = index[str(target)]
        else:
            raise InputError(path, f"'{name}' maps to '{target}', which is not in semantics.classes")
    return out


def read_class_names(path: str | Path) -> list[str]:
    """Class names one per line (e.g. coco_classes.txt beside an ONNX model), in output order."""
    path = Path(path)
    try:
        names = [line.strip() for line in path.read_text().splitlines() if line.strip()]
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"class names cannot be read ({exc.__class__.__name__})") from None
    if not names:
        raise InputError(path, "no class names in this file")
    return names
