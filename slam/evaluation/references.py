"""One estimate against several ground truths: a row per reference with the SE(3) ATE, the
Sim(3) ATE and its scale, and the RPE. Where two pseudo ground truths exist (7-Scenes: the
KinectFusion poses and the COLMAP SfM poses of Brachmann et al., ICCV 2021), score against both
and show both; neither is the truth below the few centimetres they disagree by."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from slam.config import EvaluationConfig
from slam.errors import InputError
from slam.evaluation.trajectory import TrajectoryMetrics, evaluate_trajectory
from slam.trajectory import read_tum
from slam.types import Trajectory


@dataclass(frozen=True)
class ReferenceScore:
    """The estimate scored against one reference: SE(3) and Sim(3) alignments."""

    name: str  # how the reference is shown (its path, or a label)
    se3: TrajectoryMetrics
    sim3: TrajectoryMetrics


def score_against(est: Trajectory, gt: Trajectory, name: str, config: EvaluationConfig) -> ReferenceScore:
    """`evaluate_trajectory` with and without scale, with the configuration's tolerances.
    Raises ValueError when fewer than 3 poses match."""
    kw = dict(rpe_delta_frames=config.rpe_delta_frames, rpe_delta_s=config.rpe_delta_s)
    se3 = evaluate_trajectory(est, gt, config.association_max_dt_s, with_scale=False, **kw)
    sim3 = evaluate_trajectory(est, gt, config.association_max_dt_s, with_scale=True, **kw)
    return ReferenceScore(name, se3, sim3)


def score_files(est_path: str | Path, gt_paths: list[Path], config: EvaluationConfig) -> list[ReferenceScore]:
    """One `ReferenceScore` per ground-truth file, in the given order."""
    est = read_tum(est_path)
    out = []
    for gt_path in gt_paths:
        try:
            out.append(score_against(est, read_tum(gt_path), str(gt_path), config))
        except ValueError as exc:
            raise InputError(est_path, f"{exc} in {gt_path}") from None
    return out


def format_reference_table(scores: list[ReferenceScore]) -> str:
    """A fixed-width table, one row per reference: matched poses, ATE RMSE (SE(3)), ATE RMSE
    (Sim(3)) and scale, RPE over the configured frames (translation, rotation), in cm / deg."""
    header = ("reference", "matched", "ATE SE(3) cm", "ATE Sim(3) cm", "scale", "RPE cm", "RPE deg")
    rows = [header]
    for s in scores:
        rows.append(
            (
                s.name,
                str(s.se3.matched),
                f"{s.se3.ate_rmse_m * 100:.3f}",
                f"{s.sim3.ate_rmse_m * 100:.3f}",
                f"{s.sim3.scale:.4f}",
                f"{s.se3.rpe_trans_rmse_m * 100:.3f}",
                f"{s.se3.rpe_rot_rmse_deg:.4f}",
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = []
    for r in rows:
        cells = [r[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(r[1:], widths[1:])]
        lines.append("  ".join(cells))
    if scores:
        lines.append(f"(RPE over {scores[0].se3.rpe_delta_frames} frame(s), SE(3)-aligned estimate)")
    return "\n".join(lines)
