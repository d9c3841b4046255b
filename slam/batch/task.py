"""One sequence of a batch, run in-process as `slam run` runs it: open the source, run the
pipeline into DIR/runs/NAME/, and return the sequence's summary row. Nothing here imports Ray:
slam/batch/scheduler.py wraps `run_item` as the Ray task.

Each attempt first appends a line to DIR/tasks/NAME.attempts (JSON: pid, node, start time), so a
retried run (its worker process died) shows its attempts, and the process of a running one can
be found. A run that fails is a row with its one-line error, never an exception: one bad input
does not stop the batch."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from slam.batch.manifest import BatchItem
from slam.batch.rows import COMPLETE, run_row

STATUS_STOPPED = "stopped"
STATUS_FAILED = "failed"


def attempts_path(batch_dir: Path, name: str) -> Path:
    return Path(batch_dir) / "tasks" / f"{name}.attempts"


def record_attempt(batch_dir: Path, name: str, node: str) -> int:
    """Append this attempt to DIR/tasks/NAME.attempts; the number of attempts so far."""
    path = attempts_path(batch_dir, name)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        f.write(json.dumps({"pid": os.getpid(), "node": node, "start": round(time.time(), 3)}) + "\n")
    return len(path.read_text().splitlines())


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _run(item: BatchItem, run_dir: Path) -> tuple[str, str]:
    """Run the pipeline; (status, one-line error or "")."""
    from slam.errors import InputError
    from slam.pipeline import RunStopped, run_pipeline
    from slam.sources import open_source

    try:
        source = open_source(item.path, item.config)
        run_pipeline(source, item.config, run_dir, overwrite=True, progress=False)
    except InputError as exc:
        return STATUS_FAILED, f"error: {exc}"
    except RunStopped as exc:
        if exc.reason != "exception":  # SIGINT (Ctrl-C of the batch) or SIGTERM: partial outputs written
            return f"{STATUS_STOPPED} ({exc.reason})", exc.line()
        cause = exc.__cause__
        why = f"error: {cause}" if isinstance(cause, InputError) else exc.stopped.get("message") or "exception"
        return STATUS_FAILED, " ".join(f"{exc.line()}: {why}".split())
    except Exception as exc:  # any other failure of this sequence is its row, not the batch's end
        return STATUS_FAILED, _one_line(exc)
    return COMPLETE, ""


def run_item(item: BatchItem, batch_dir: Path, node: str = "") -> dict[str, Any]:
    """Run one sequence into `batch_dir`/runs/NAME/ and return its summary row."""
    t0 = time.perf_counter()
    attempts = record_attempt(batch_dir, item.name, node)
    run_dir = Path(batch_dir) / "runs" / item.name
    status, error = _run(item, run_dir)
    row: dict[str, Any] = {"name": item.name, "status": status, "error": error, "input": str(item.path)}
    try:
        row.update(run_row(run_dir, item.evaluation))
    except Exception as exc:  # the run's files are there, a metric of them is not: say so in the row
        row["error"] = (error + "; " if error else "") + f"summary: {_one_line(exc)}"
    row.update(wall_s=round(time.perf_counter() - t0, 2), node=node, attempts=attempts, resumed="no")
    return row
