"""Writing a file so that a reader never sees half of it: through a temporary file beside it and
a rename (base layer: every writer of the project's outputs uses it)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable


def write_atomic(path: str | Path, write: Callable[[Path], object]) -> None:
    """`write(tmp)` writes a temporary file beside `path`, which then replaces `path` in one
    rename; the temporary file is removed when writing fails or is interrupted."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text_atomic(path: str | Path, text: str) -> None:
    """`write_atomic` of a text."""
    write_atomic(path, lambda tmp: tmp.write_text(text))


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """`write_atomic` of bytes."""
    write_atomic(path, lambda tmp: tmp.write_bytes(data))
