"""`slam batch`: every sequence one Ray task (slam/batch/task.py) on a local Ray instance or an
existing cluster, the summary written at the end whatever happened.

- Each task reserves `cpus_per_run` Ray CPUs, so a node of C CPUs runs at most C / cpus_per_run
  at once (which bounds the memory). With `batch.reuse_workers` (the default) a worker process
  runs one sequence after another, so the imports (torch, Open3D, GTSAM: seconds) are paid once
  per worker, not once per sequence; each run resets the process's peak-memory mark at its start
  (slam/pipeline/outputs.py), so report.json's peak memory is still that run's own. Without it
  every sequence gets a fresh worker process (`max_calls=1`).
- The local Ray instance starts its workers at `batch.worker_niceness` (0: as `slam run`), not at
  Ray's 15, with which any other process on the machine takes the CPU from a run first.
- A task whose worker process dies (killed, out of memory) is started again by Ray, up to
  `max_retries` times; a sequence that fails (bad input, an exception) is its row with the
  one-line error, and the others go on.
- Ctrl-C stops scheduling: the tasks not started are cancelled, the running ones get SIGINT
  (Ray's cancel), which stops a run after its frame and writes its outputs (the pipeline's own
  SIGINT behaviour); they get `stop_wait_s` for that (a second Ctrl-C stops waiting), then the
  summary is written with every sequence's row.
- `resume` skips the sequences whose run folder's report.json says "end of input" (their rows
  come from the earlier summary.csv, else from the run folder) and runs the rest again.
Ray is imported here only, and only when a batch runs.
"""

from __future__ import annotations

import shutil
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Sequence

from slam.batch.manifest import BatchItem
from slam.batch.rows import COMPLETE, read_summary_csv, run_finished, run_row
from slam.batch.summary import write_summary
from slam.progress import Progress
from slam.batch.task import run_item
from slam.config import BatchConfig
from slam.errors import InputError

INTERRUPTED = "interrupted"  # not run, or no result back, after Ctrl-C


@dataclass(frozen=True)
class BatchResult:
    rows: list[dict]
    interrupted: bool
    summary_csv: Path
    summary_html: Path


def _ray_task(item: BatchItem, batch_dir: Path) -> dict:
    """The Ray task: `run_item` with the node it runs on (IP and the node id's first 8 digits:
    two nodes of one machine share the IP)."""
    import ray

    node = f"{ray.util.get_node_ip_address()} {ray.get_runtime_context().get_node_id()[:8]}"
    return run_item(item, batch_dir, node)


def prepare_batch_dir(batch_dir: Path, resume: bool, overwrite: bool) -> Path:
    """Create DIR; refuse one holding a batch unless `resume` (go on) or `overwrite` (its runs,
    attempts and summary are removed first)."""
    batch_dir = Path(batch_dir).absolute()
    if batch_dir.exists() and not batch_dir.is_dir():
        raise InputError(batch_dir, "exists and is not a folder")
    ours = [batch_dir / n for n in ("runs", "tasks", "summary.csv", "summary.html")]
    if any(p.exists() for p in ours) and not resume:
        if not overwrite:
            raise InputError(batch_dir, "holds a batch already (--resume goes on with it, --overwrite starts again)")
        for p in ours:
            shutil.rmtree(p) if p.is_dir() else p.unlink(missing_ok=True)
    batch_dir.mkdir(parents=True, exist_ok=True)  # runs/ and tasks/ come with the first run
    return batch_dir


def _resumed_row(item: BatchItem, batch_dir: Path, earlier: dict[str, dict]) -> dict:
    row = dict(earlier.get(item.name) or {})
    if row.get("status") != COMPLETE:
        row = {"name": item.name, "status": COMPLETE, "error": "", "input": str(item.path),
               **run_row(batch_dir / "runs" / item.name, item.evaluation)}
    row["resumed"] = "yes"
    return row


def _init_ray(address: str | None, worker_niceness: int) -> None:
    """Start a local Ray instance (its workers at `worker_niceness`), or join the cluster at
    `address` (whose workers keep the niceness the cluster was started with)."""
    import ray

    kwargs: dict[str, Any] = dict(log_to_driver=False, logging_level="warning")
    try:
        if address is None:
            ray.init(address="local", include_dashboard=False, _system_config={"worker_niceness": worker_niceness}, **kwargs)
        else:
            ray.init(address=address, **kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        msg = " ".join(str(exc).split())[:200]
        raise InputError(address or "local Ray", f"cannot start or join Ray ({type(exc).__name__}: {msg})") from None


def _failed_row(item: BatchItem, exc: BaseException, max_retries: int) -> dict:
    """The row of a task that returned no row: cancelled before it started, or its worker died in
    every attempt, or another Ray error."""
    import ray.exceptions as rex

    row = {"name": item.name, "status": "failed", "input": str(item.path)}
    if isinstance(exc, rex.TaskCancelledError):
        return {**row, "status": INTERRUPTED, "error": "not run: the batch was interrupted"}
    if isinstance(exc, (rex.WorkerCrashedError, rex.OutOfMemoryError, rex.NodeDiedError)):
        return {**row, "error": f"the worker died in each of {max_retries + 1} attempts ({type(exc).__name__})"}
    return {**row, "error": f"{type(exc).__name__}: {' '.join(str(exc).split())[:300]}"}


def _collect(refs: dict, items: dict[Any, BatchItem], rows: dict[str, dict], max_retries: int,
             on_row: Callable[[dict], None], timeout_s: float | None) -> None:
    """Wait for the tasks in `refs` (ObjectRef -> name) until all returned or `timeout_s`."""
    import ray

    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    while refs:
        left = None if deadline is None else deadline - time.monotonic()
        if left is not None and left <= 0:
            return
        done, _ = ray.wait(list(refs), num_returns=1, timeout=0.5 if left is None else min(0.5, left))
        for ref in done:
            name = refs.pop(ref)
            try:
                row = ray.get(ref)
            except Exception as exc:  # a Ray error of this task (retries spent, cancelled): its row
                row = _failed_row(items[name], exc, max_retries)
            rows[name] = row
            on_row(row)


def _run_tasks(todo: Sequence[BatchItem], batch_dir: Path, by_name: dict, rows: dict, address: str | None,
               settings: BatchConfig, on_row, echo) -> bool:
    """Start Ray, run `todo` as tasks, fill `rows`; whether Ctrl-C interrupted it."""
    import ray

    refs: dict = {}
    try:
        try:
            _init_ray(address, settings.worker_niceness)
            most = max((n["Resources"].get("CPU", 0.0) for n in ray.nodes() if n.get("Alive")), default=0.0)
            if settings.cpus_per_run > most:  # such a task would wait for ever
                raise InputError(None, f"--cpus-per-run {settings.cpus_per_run:g} is more than any Ray node has ({most:g} CPUs)")
            task = ray.remote(num_cpus=settings.cpus_per_run, max_retries=settings.max_retries, retry_exceptions=False,
                              max_calls=0 if settings.reuse_workers else 1)(_ray_task)
            for it in todo:
                refs[task.options(name=f"slam-batch-{it.name}").remote(it, batch_dir)] = it.name
            _collect(refs, by_name, rows, settings.max_retries, on_row, None)
            return False
        except KeyboardInterrupt:
            if not ray.is_initialized():
                return True
            echo(f"interrupted: no new run is started; the {len(refs)} unfinished ones are stopped and write their outputs")
            for ref in refs:
                ray.cancel(ref, force=False)
            try:
                _collect(refs, by_name, rows, settings.max_retries, on_row, settings.stop_wait_s)
            except KeyboardInterrupt:
                echo("interrupted again: the summary is written without the runs still under way")
            return True
    finally:
        if ray.is_initialized():
            ray.shutdown()


def run_batch(
    items: Sequence[BatchItem],
    batch_dir: Path,
    settings: BatchConfig,
    *,
    address: str | None = None,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = False,
    echo: Callable[[str], None] = lambda line: print(line, file=sys.stderr),
) -> BatchResult:
    """Run every item as a Ray task into `batch_dir`/runs/NAME/ and write the summary."""
    batch_dir = prepare_batch_dir(batch_dir, resume, overwrite)
    items = [replace(it, path=Path(it.path).absolute()) for it in items]  # workers have another cwd
    by_name = {it.name: it for it in items}
    earlier = read_summary_csv(batch_dir / "summary.csv") if resume else {}
    rows: dict[str, dict] = {}
    todo = []
    for it in items:
        if resume and run_finished(batch_dir / "runs" / it.name):
            rows[it.name] = _resumed_row(it, batch_dir, earlier)
        else:
            todo.append(it)
    if resume:
        echo(f"resume: {len(items) - len(todo)} of {len(items)} sequences finished already, {len(todo)} to run")
    bar = Progress(progress and bool(todo), len(todo), label="slam batch", elapsed=True)

    def on_row(row: dict) -> None:
        done = sum(1 for r in rows.values() if r.get("resumed") != "yes")
        line = f"[{done}/{len(todo)}] {row['name']}: {row['status']}" + (f" ({row['error']})" if row.get("error") else "")
        bar.advance(f"{row['name']}: {row['status']}")
        if not progress:
            echo(line)

    interrupted = False
    if todo:
        try:
            interrupted = _run_tasks(todo, batch_dir, by_name, rows, address, settings, on_row, echo)
        finally:
            bar.close()
    for it in items:  # a run with no result back: what its folder shows, if any
        if it.name not in rows:
            rows[it.name] = {"name": it.name, "status": INTERRUPTED, "error": "no result: the batch was interrupted",
                             "input": str(it.path), **run_row(batch_dir / "runs" / it.name, it.evaluation)}
    ordered = [rows[it.name] for it in items]
    csv_path, html_path = write_summary(batch_dir, ordered)
    return BatchResult(ordered, interrupted, csv_path, html_path)
