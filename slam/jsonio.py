"""Reading JSON files with a one-line `InputError` that names the file (shared by every reader of
the project's JSON files: detections, landmarks, objects, reports)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from slam.errors import InputError


def read_json(path: str | Path, what: str = "JSON file") -> Any:
    """The parsed content of `path`; InputError when it is missing or not readable JSON."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, f"{what} does not exist")
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(path, f"not a readable JSON file ({exc.__class__.__name__})") from None
