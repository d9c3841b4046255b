"""One summary row per sequence of a batch, from its run folder: report.json's counts and speed,
ATE/RPE against groundtruth.tum and loop precision where the run has ground truth."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from slam.config import EvaluationConfig
from slam.errors import InputError

COLUMNS = (
    "name", "status", "error", "frames", "keyframes", "ate_rmse_m", "rpe_trans_rmse_m", "rpe_rot_rmse_deg",
    "loops_accepted", "loops_true", "loops_false", "recall_at_100_precision", "frames_per_s",
    "peak_memory_mb", "landmarks", "wall_s", "node", "attempts", "resumed", "input",
)
COMPLETE = "complete"  # report.json says stopped.reason "end of input"


def read_report(run_dir: Path) -> dict | None:
    """RUN_DIR/report.json, or None when it is missing or unreadable (a run that never finished)."""
    try:
        return json.loads((Path(run_dir) / "report.json").read_text())
    except (OSError, ValueError):
        return None


def run_finished(run_dir: Path) -> bool:
    """Whether the run in `run_dir` read its whole input (what --resume skips)."""
    report = read_report(run_dir)
    return bool(report) and report.get("stopped", {}).get("reason") == "end of input"


def _ground_truth_metrics(run_dir: Path, config: EvaluationConfig) -> dict[str, Any]:
    from slam.evaluation.report import evaluate_run_loops, evaluate_trajectory_files

    out: dict[str, Any] = {}
    gt = run_dir / "groundtruth.tum"
    if not gt.exists():
        return out
    try:
        m = evaluate_trajectory_files(run_dir / "trajectory.tum", gt, config)
        out.update(ate_rmse_m=round(m.ate_rmse_m, 6), rpe_trans_rmse_m=round(m.rpe_trans_rmse_m, 6),
                   rpe_rot_rmse_deg=round(m.rpe_rot_rmse_deg, 4))
    except (InputError, ValueError):  # too few poses to align: left blank
        pass
    try:
        ev = evaluate_run_loops(run_dir, config)
        out.update(loops_true=ev.true_positives, loops_false=ev.false_positives,
                   recall_at_100_precision=round(ev.recall_at_100_precision, 4))
    except (InputError, ValueError):
        pass
    return out


def run_row(run_dir: Path, evaluation: EvaluationConfig) -> dict[str, Any]:
    """The columns a run folder gives (empty when it has no report.json); its ground-truth scores
    with the `evaluation` settings."""
    run_dir = Path(run_dir)
    report = read_report(run_dir)
    if report is None:
        return {}
    semantics = report.get("semantics") or {}
    row = {
        "frames": report.get("frames"),
        "keyframes": report.get("keyframes"),
        "loops_accepted": (report.get("loops") or {}).get("accepted"),
        "frames_per_s": report.get("frames_per_second"),
        "peak_memory_mb": report.get("peak_memory_mb"),
        "landmarks": semantics.get("landmarks") if semantics.get("enabled") else None,
    }
    row.update(_ground_truth_metrics(run_dir, evaluation))
    return row


def read_summary_csv(path: Path) -> dict[str, dict[str, str]]:
    """The rows of an earlier summary.csv by name (empty when there is none)."""
    import csv

    try:
        with open(path, newline="") as f:
            return {row["name"]: row for row in csv.DictReader(f) if row.get("name")}
    except (OSError, KeyError, csv.Error):
        return {}
