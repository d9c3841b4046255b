"""Scoring a localisation in a map's own frame (issue 20's rule): the map run's trajectory is
aligned to its ground truth once (SE(3), Umeyama); that same transform carries the localised
trajectory into the ground truth's frame, where its position error is measured with no new
alignment of its own."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slam.evaluation.trajectory import associate
from slam.se3 import transform_points, umeyama_alignment
from slam.trajectory import read_tum
from slam.types import Trajectory


@dataclass(frozen=True)
class MapFrameError:
    frames: int  # localised frames with a ground-truth pose
    rmse_m: float  # position RMSE in the map frame (no alignment of their own), m
    median_m: float
    max_m: float
    T_gt_map: np.ndarray  # (4, 4): the map run's alignment to its ground truth


def map_alignment(estimate: Trajectory, ground_truth: Trajectory, max_dt_s: float = 0.02) -> np.ndarray:
    """T_gt_map: the SE(3) that best carries `estimate`'s positions onto the ground truth's."""
    ia, ib = associate(estimate.stamps_s, ground_truth.stamps_s, max_dt_s)
    R, t, _ = umeyama_alignment(estimate.positions_m[ia], ground_truth.positions_m[ib])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def error_in_map_frame(localised: Trajectory, ground_truth: Trajectory, T_gt_map: np.ndarray, max_dt_s: float = 0.02) -> MapFrameError:
    ia, ib = associate(localised.stamps_s, ground_truth.stamps_s, max_dt_s)
    p = transform_points(T_gt_map, localised.positions_m[ia])
    e = np.linalg.norm(p - ground_truth.positions_m[ib], axis=1)
    if not len(e):
        return MapFrameError(0, float("nan"), float("nan"), float("nan"), T_gt_map)
    return MapFrameError(len(e), float(np.sqrt(np.mean(e**2))), float(np.median(e)), float(e.max()), T_gt_map)


def score_localisation(map_run: str | Path, localisation_run: str | Path, reference: str | Path | None = None) -> MapFrameError:
    """The localisation run's error in the map's frame, from the two results folders (each with
    trajectory.tum, and groundtruth.tum unless `reference`, a TUM file of the whole recording
    such as 7-Scenes' pgt-sfm.tum, is the ground truth of both)."""
    map_run, loc = Path(map_run), Path(localisation_run)
    gt_map = read_tum(reference) if reference is not None else read_tum(map_run / "groundtruth.tum")
    gt_loc = read_tum(reference) if reference is not None else read_tum(loc / "groundtruth.tum")
    T = map_alignment(read_tum(map_run / "trajectory.tum"), gt_map)
    return error_in_map_frame(read_tum(loc / "trajectory.tum"), gt_loc, T)
