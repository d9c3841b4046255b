"""Replace one benchmark script's marked section of a markdown file (BENCHMARKS.md), keeping the rest.

Each script owns the text between its two marker lines, `<!-- NAME: begin -->` and
`<!-- NAME: end -->`; rerunning it replaces only that. A file without the markers gets the
section appended (a new file: just the section)."""

from __future__ import annotations

from pathlib import Path


def markers(name: str) -> tuple[str, str]:
    return f"<!-- {name}: begin -->", f"<!-- {name}: end -->"


def write_section(path: str | Path, name: str, text: str) -> None:
    """Put `text` (without markers) between NAME's markers in `path`, atomically."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from slam.atomic_files import write_text_atomic

    path = Path(path)
    begin, end = markers(name)
    block = f"{begin}\n{text.strip()}\n{end}\n"
    old = path.read_text() if path.exists() else ""
    if begin in old and end in old.split(begin, 1)[1]:
        head, rest = old.split(begin, 1)
        tail = rest.split(end, 1)[1].lstrip("\n")
        new = head + block + ("\n" + tail if tail else "")
    else:
        new = (old.rstrip() + "\n\n" if old.strip() else "") + block
    write_text_atomic(path, new)
