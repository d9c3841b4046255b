"""Files and tables of `slam eval`: reads trajectories, a run's loops.csv and keyframes, calls the
pure metrics (trajectory.py, loops.py), formats their tables and writes the PR curve PNG."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from slam.config import EvaluationConfig
from slam.errors import InputError
from slam.evaluation.loops import LoopCandidates, LoopEvaluation, evaluate_loops
from slam.evaluation.trajectory import TrajectoryMetrics, evaluate_trajectory
from slam.trajectory import read_tum
from slam.atomic_files import write_atomic

LOOPS_CSV_HEADER = ["query_stamp", "match_stamp", "score", "inliers", "accepted"]
_TRUE = {"1", "true", "yes"}
_FALSE = {"0", "false", "no"}


def evaluate_trajectory_files(
    est_path: str | Path, gt_path: str | Path, config: EvaluationConfig, *, with_scale: bool = False
) -> TrajectoryMetrics:
    """`evaluate_trajectory` on two TUM files with the configuration's tolerances."""
    est, gt = read_tum(est_path), read_tum(gt_path)
    try:
        return evaluate_trajectory(
            est,
            gt,
            config.association_max_dt_s,
            with_scale=with_scale,
            rpe_delta_frames=config.rpe_delta_frames,
            rpe_delta_s=config.rpe_delta_s,
        )
    except ValueError as exc:
        raise InputError(est_path, f"{exc} in {gt_path}") from None


def format_trajectory_metrics(m: TrajectoryMetrics) -> str:
    align = "Sim(3)" if m.with_scale else "SE(3)"
    rows = [
        ("matched poses", f"{m.matched} (estimate {m.est_count}, ground truth {m.gt_count})"),
        ("alignment", f"Umeyama {align}" + (f", scale {m.scale:.6f}" if m.with_scale else "")),
        ("ATE RMSE", f"{m.ate_rmse_m:.6f} m"),
        ("ATE mean", f"{m.ate_mean_m:.6f} m"),
        ("ATE median", f"{m.ate_median_m:.6f} m"),
        ("ATE max", f"{m.ate_max_m:.6f} m"),
        ("ATE std", f"{m.ate_std_m:.6f} m"),
        (
            f"RPE {m.rpe_delta_frames} frame(s)",
            f"{m.rpe_trans_rmse_m:.6f} m, {m.rpe_rot_rmse_deg:.4f} deg RMSE ({m.rpe_pairs} pairs)",
        ),
        (
            f"RPE {m.rpe_delta_s:g} s",
            f"{m.rpe_time_trans_rmse_m:.6f} m, {m.rpe_time_rot_rmse_deg:.4f} deg RMSE ({m.rpe_time_pairs} pairs)"
            if m.rpe_time_pairs
            else "no pose pair that far apart",
        ),
    ]
    return _table(rows)


def read_loops_csv(path: str | Path) -> LoopCandidates:
    """A run's loops.csv: header exactly `query_stamp,match_stamp,score,inliers,accepted`."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "loops file does not exist")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot be read ({exc.__class__.__name__})") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows or [c.strip() for c in rows[0]] != LOOPS_CSV_HEADER:
        raise InputError(path, f"header must be exactly {','.join(LOOPS_CSV_HEADER)}")
    q, m, s, n, a = [], [], [], [], []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != 5:
            raise InputError(path, f"line {lineno} has {len(row)} columns, expected 5")
        flag = row[4].strip().lower()
        if flag not in _TRUE | _FALSE:
            raise InputError(path, f"line {lineno}: accepted must be 0/1 or true/false, got {row[4]!r}")
        try:
            values = [float(row[0]), float(row[1]), float(row[2])]
            inl = int(float(row[3]))
        except ValueError:
            raise InputError(path, f"line {lineno} is not numeric") from None
        if not all(math.isfinite(v) for v in values):
            raise InputError(path, f"line {lineno} has a non-finite value")
        q.append(values[0])
        m.append(values[1])
        s.append(values[2])
        n.append(inl)
        a.append(flag in _TRUE)
    return LoopCandidates(
        np.array(q, dtype=np.float64),
        np.array(m, dtype=np.float64),
        np.array(s, dtype=np.float64),
        np.array(n, dtype=int),
        np.array(a, dtype=bool),
    )


def evaluate_run_loops(
    run_dir: str | Path, config: EvaluationConfig, gt_path: str | Path | None = None
) -> LoopEvaluation:
    """`evaluate_loops` on RUN_DIR/loops.csv and RUN_DIR/keyframes.tum against RUN_DIR/groundtruth.tum
    (or `gt_path`)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(run_dir, "run folder does not exist")
    if gt_path is None:
        gt_path = run_dir / "groundtruth.tum"
        if not gt_path.exists():
            raise InputError(gt_path, "no ground truth in the run (its source had none): give --gt GT.tum")
    candidates = read_loops_csv(run_dir / "loops.csv")
    keyframes = read_tum(run_dir / "keyframes.tum")
    gt = read_tum(gt_path)
    return evaluate_loops(candidates, keyframes, gt, config)


def format_loop_evaluation(ev: LoopEvaluation) -> str:
    p = ev.params

    def pct(x: float) -> str:
        return "-" if np.isnan(x) else f"{100 * x:.1f} %"

    checked = ~np.isnan(ev.pose_error_m)
    pose_truth = f"GT poses within {p.loop_true_max_distance_m:g} m and {p.loop_true_max_angle_deg:g} deg"
    matrix_truth = "ground-truth match matrix (image i revisits image j)"
    rows = [
        ("loop truth", {"pose": pose_truth, "matrix": matrix_truth}.get(ev.truth, f"{pose_truth}; {matrix_truth}")),
        *([("runs pooled", str(ev.runs))] if ev.runs > 1 else []),
        ("keyframes", f"{ev.keyframes} ({ev.keyframes_with_gt} with ground truth)"),
        ("GT loop pairs", f"{ev.gt_loop_pairs}" + ("" if ev.truth == "matrix" else f" (time gap >= {p.loop_min_time_gap_s:g} s)")),
        ("loop queries", f"{ev.loop_queries} keyframes with a true earlier partner"),
        ("verified candidates", f"{ev.candidates} ({ev.true_candidates} true, {ev.candidates_with_gt} with GT)"),
        ("accepted", f"{ev.accepted}: {ev.true_positives} true, {ev.false_positives} false"),
        ("precision", pct(ev.precision)),
        ("recall", pct(ev.recall)),
        (
            "recall @ 100% precision",
            pct(ev.recall_at_100_precision)
            + ("" if np.isnan(ev.threshold_at_100_precision) else f" (score >= {ev.threshold_at_100_precision:.4g})"),
        ),
    ]
    if ev.truth == "pose" or checked.any():  # a detector's candidates carry no estimated pose
        rows.append((
            "accepted pose agrees",
            f"{int(ev.pose_agrees.sum())} of {int(checked.sum())} (within {p.loop_pose_max_error_m:g} m, "
            f"{p.loop_pose_max_error_deg:g} deg)",
        ))
    if checked.any():
        rows.append(
            ("pose error max", f"{np.nanmax(ev.pose_error_m):.4f} m, {np.nanmax(ev.pose_error_deg):.3f} deg")
        )
    return _table(rows)


def write_pr_curve_png(ev: LoopEvaluation, path: str | Path) -> None:
    """Precision over recall as the score threshold sweeps, written atomically as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, ax = plt.subplots(figsize=(5, 4), dpi=100)
    if len(ev.curve_thresholds):
        ax.plot(np.nan_to_num(ev.curve_recall), ev.curve_precision, marker="o")  # one point per threshold
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("recall (loop queries found)")
    ax.set_ylabel("precision (accepted candidates true)")
    ax.set_title(f"loop closure PR, recall@100%P = {100 * ev.recall_at_100_precision:.1f} %")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    try:
        write_atomic(path, lambda tmp: fig.savefig(tmp, format="png"))
    finally:
        plt.close(fig)


def _table(rows: list[tuple[str, str]]) -> str:
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
