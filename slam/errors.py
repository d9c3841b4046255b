"""The one error type for bad input: it names the file and the problem in one line."""

from __future__ import annotations

from pathlib import Path


class InputError(Exception):
    """Bad input (file, folder, bag, configuration). The CLI prints `error: <path>: <problem>`
    and exits with status 2, without a traceback."""

    def __init__(self, path: str | Path | None, problem: str) -> None:
        # one line whatever the path holds (a `--set` value may carry a newline)
        self.path = str(path).replace("\r", "\\r").replace("\n", "\\n") if path is not None else None
        self.problem = " ".join(str(problem).split())  # always one line
        super().__init__(str(self))

    def __str__(self) -> str:
        return f"{self.path}: {self.problem}" if self.path else self.problem
