"""The pipeline: wires the stages over a source and writes a run's results folder.

At this stage it reads and validates every frame of the source and writes the ground truth,
the configuration used and a report; odometry, loop closure and semantics plug in here."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import numpy as np
import psutil

from slam.config import SlamConfig, dump_config
from slam.errors import InputError
from slam.sources.base import Source
from slam.trajectory import poses_at, write_text_atomic, write_tum
from slam.types import Trajectory


def prepare_out_dir(out: Path, overwrite: bool) -> Path:
    """Create the results folder; refuse a non-empty one unless `overwrite`."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(out, "exists and is not a folder")
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise InputError(out, "results folder is not empty (use --overwrite to replace it)")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def run_pipeline(source: Source, config: SlamConfig, out: Path, *, overwrite: bool = False, progress: bool = False) -> str:
    out = prepare_out_dir(out, overwrite)
    write_text_atomic(out / "config.yaml", dump_config(config))
    stamps: list[float] = []
    t0 = time.perf_counter()
    frames = iter(source)
    if progress:
        from rich.progress import track

        frames = track(frames, total=len(source), description="frames")
    for frame in frames:
        stamps.append(frame.stamp_s)
    elapsed_s = time.perf_counter() - t0
    report = {
        "source": str(source.path),
        "format": source.format,
        "frames": len(stamps),
        "problems": source.problems,
        "seconds": round(elapsed_s, 3),
        "frames_per_second": round(len(stamps) / elapsed_s, 2) if elapsed_s > 0 else None,
        "peak_memory_mb": round(psutil.Process().memory_info().rss / 2**20, 1),
    }
    gt = source.ground_truth
    if gt is not None and stamps:
        mask, poses = poses_at(gt, np.array(stamps), config.source.sync_tolerance_s)
        write_tum(out / "groundtruth.tum", Trajectory(np.array(stamps)[mask], poses))
        report["groundtruth_frames"] = int(mask.sum())
    write_text_atomic(out / "report.json", json.dumps(report, indent=2) + "\n")
    return f"{len(stamps)} frames read from {source.path} in {elapsed_s:.1f} s; results in {out}"
