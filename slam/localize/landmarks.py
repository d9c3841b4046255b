"""`slam localize --landmarks`: a robot that holds only a map's object landmarks (a run's
landmarks.json) finds its pose from its own detections and depth (docs/localisation.md, "From
object landmarks alone").

1. The first `localize.landmark_seconds` of the source are mapped by the ordinary pipeline
   (slam.pipeline.run_pipeline, with the configured detector, landmarks seen by
   `localize.landmark_min_observations` keyframes kept) into OUT/local_run/: its
   landmarks.json holds the local landmarks, its keyframes.tum the local keyframe poses, both in
   the local run's world frame (its first camera's).
2. The local constellation is matched to the map's (slam/localize/constellation.py): T_map_local;
   the local keyframes' depth images (read again) tell where a placement puts map landmarks in
   what the robot saw as free space (slam/localize/visibility.py).
3. Localised: OUT/poses.tum holds every local keyframe, T_map_kf = T_map_local @ T_local_kf, in
   the landmarks' frame (and OUT/groundtruth.tum the source's ground truth at those stamps, where
   it has one). Not localised: no poses.tum is written at all (its absence is the answer).
   OUT/report.json says which in either case (`report_document`).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Iterator

import numpy as np
from scipy.spatial.transform import Rotation

from slam.config import SlamConfig, dump_config
from slam.errors import InputError
from slam.export import LandmarkRecord, landmarks_from_doc
from slam.jsonio import read_json
from slam.localize.constellation import Constellation, MatchParams, MatchResult, match_constellation, pose_covariance
from slam.localize.visibility import Boxes, DepthView, FreeSpaceCheck
from slam.sources.base import Source
from slam.trajectory import poses_at, read_tum, write_tum
from slam.atomic_files import write_text_atomic
from slam.types import RGBDFrame, Trajectory


class FirstSeconds(Source):
    """The frames of `base` whose stamps lie within `seconds` of its first frame's."""

    def __init__(self, base: Source, seconds: float) -> None:
        self.base = base
        self.path, self.format = base.path, base.format
        self.depth_registered = base.depth_registered
        self._camera, self._colour_camera = base.camera, base.colour_camera
        self._colour_camera_origin = base._colour_camera_origin
        self._gt = base.ground_truth
        stamps = base.stamps_s
        self._n = int(np.count_nonzero(stamps < stamps[0] + seconds)) if len(stamps) else 0

    def __len__(self) -> int:
        return self._n

    @property
    def stamps_s(self) -> np.ndarray:
        return self.base.stamps_s[: self._n]

    def __iter__(self) -> Iterator[RGBDFrame]:
        for k, frame in enumerate(self.base):
            if k >= self._n:
                break
            yield frame

    @property
    def problems(self) -> list[str]:
        return self.base.problems

    def info(self):
        return self.base.info()


def read_constellation(path: Path, what: str) -> tuple[Constellation, list[LandmarkRecord]]:
    """The landmarks of a landmarks.json as a Constellation (with the file's `up`) and the
    records (InputError naming the file when it is not a landmarks file)."""
    doc = read_json(path, what)
    records = landmarks_from_doc(doc, path)
    up = doc.get("up")
    try:
        up = None if up is None else np.array(up, np.float64).reshape(3)
    except (TypeError, ValueError):
        raise InputError(path, "'up' is not a 3-vector") from None
    if up is not None and not (np.all(np.isfinite(up)) and np.linalg.norm(up) > 0.5):
        raise InputError(path, "'up' is not a unit vector")
    con = Constellation(np.array([r.id for r in records], int), tuple(r.class_name for r in records),
                        np.array([r.centroid_m for r in records]).reshape(-1, 3),
                        np.array([r.covariance_m2 for r in records]).reshape(-1, 3, 3), up)
    return con, records


def match_params(config: SlamConfig) -> MatchParams:
    """The matcher's parameters from the `localize.landmark_*` keys."""
    c = config.localize
    return MatchParams(
        match_radius_m=c.landmark_match_radius_m, pair_tolerance_m=c.landmark_pair_tolerance_m,
        min_baseline_m=c.landmark_min_baseline_m, sigma_floor_m=c.landmark_sigma_floor_m,
        up_sigma_deg=c.landmark_up_sigma_deg, use_up=c.landmark_use_up, min_matches=c.landmark_min_matches,
        max_rms_m=c.landmark_max_rms_m, min_margin=c.landmark_min_margin,
        max_hypotheses=c.landmark_max_hypotheses, refine_modes=c.landmark_refine_modes,
        distinct_m=c.landmark_distinct_m, distinct_deg=c.landmark_distinct_deg, max_log10_nfa=c.landmark_max_log10_nfa,
        max_missing=c.landmark_max_missing, min_matched_fraction=c.landmark_min_matched_fraction)


def free_space_check(head: Source, kf: Trajectory, config: SlamConfig) -> FreeSpaceCheck:
    """The local keyframes' depth images (read again from `head`), for the free-space check."""
    c = config.localize
    views = []
    for frame in head:
        k = int(np.argmin(np.abs(kf.stamps_s - frame.stamp_s))) if len(kf) else -1
        if k >= 0 and abs(kf.stamps_s[k] - frame.stamp_s) < 1e-6:
            views.append(DepthView(kf.T_world_cam[k], frame.depth_m))
    return FreeSpaceCheck(tuple(views), head.camera, margin_m=c.landmark_free_margin_m,
                          free_fraction=c.landmark_free_fraction, min_views=c.landmark_free_min_views)


def map_boxes(records: list[LandmarkRecord]) -> Boxes:
    """The oriented boxes of the map's landmarks (map frame), for the free-space check."""
    return Boxes(np.array([r.box_centre_m for r in records]).reshape(-1, 3),
                 np.array([r.box_size_m for r in records]).reshape(-1, 3),
                 np.array([r.box_rotation for r in records]).reshape(-1, 3, 3))


def local_run_config(config: SlamConfig) -> SlamConfig:
    """The local run's configuration: `landmarks.min_observations` from
    `localize.landmark_min_observations` (a few seconds make few keyframes)."""
    lm = config.landmarks.model_copy(update={"min_observations": config.localize.landmark_min_observations})
    return config.model_copy(update={"landmarks": lm})


def _r(x, nd: int = 6):
    return np.round(np.asarray(x, np.float64), nd).tolist()


def _pose_section(T_map_cam: np.ndarray, stamp_s: float, cov: np.ndarray, up: np.ndarray | None) -> dict:
    """report.json's `pose`: the last localised keyframe with its 6x6 covariance."""
    yaw_axis = (up / np.linalg.norm(up)) if up is not None else np.array([0.0, 0.0, 1.0])
    return {
        "stamp_s": round(float(stamp_s), 6), "T_map_cam": _r(T_map_cam),
        "position_m": _r(T_map_cam[:3, 3]), "quaternion_xyzw": _r(Rotation.from_matrix(T_map_cam[:3, :3]).as_quat(), 7),
        "covariance": _r(cov, 9),
        "covariance_order": "x y z (m), rotation vector x y z (rad), map frame, perturbation about the camera position",
        "position_sigma_m": _r(np.sqrt(np.clip(np.diag(cov)[:3], 0, None))),
        "yaw_sigma_deg": round(float(np.rad2deg(np.sqrt(max(float(yaw_axis @ cov[3:, 3:] @ yaw_axis), 0.0)))), 4),
    }


def report_document(result: MatchResult, local: Constellation, map_: Constellation, map_path: Path,
                    source: Source, n_frames: int, kf: Trajectory | None, params: MatchParams) -> dict:
    """report.json of `slam localize --landmarks` (docs/localisation.md lists the fields)."""
    best = result.best
    doc = {
        "mode": "landmarks", "landmarks": str(map_path), "source": str(source.path), "format": source.format,
        "frames": n_frames, "localised": bool(result.localised),
        "reason": result.reason or None,
        "local_landmarks": len(local), "map_landmarks": len(map_),
        "local_classes": sorted(set(local.classes)),
        "hypotheses": result.hypotheses,
        "modes": [{"matched": m.n_matched, "missing": len(m.missing), "rms_m": round(m.rms_m, 4), "log10_nfa": round(m.log10_nfa, 3)}
                  for m in result.modes],
        "matched": 0 if best is None else best.n_matched,
        "second_best_support": result.second_support,
        "residual_rms_m": None if best is None else round(best.rms_m, 4),
        "log10_nfa": None if best is None else round(best.log10_nfa, 3),
        "matches": [] if best is None else [
            {"map_id": int(map_.ids[j]), "local_id": int(local.ids[i]), "class": map_.classes[j], "residual_m": round(float(r), 4)}
            for (i, j), r in zip(best.pairs, best.residuals_m)],
        "missing": [] if best is None else [{"map_id": int(map_.ids[j]), "class": map_.classes[j]} for j in best.missing],
        "T_map_local": None if best is None else _r(best.T_map_local),
        "keyframes": 0,
    }
    if result.localised and kf is not None and len(kf):
        T_last = best.T_map_local @ kf.T_world_cam[-1]
        doc["keyframes"] = len(kf)
        doc["pose"] = _pose_section(T_last, float(kf.stamps_s[-1]), pose_covariance(best, local, map_, params, T_last), map_.up)
    return doc


def summary_line(report: dict, out: Path) -> str:
    head = f"{report['frames']} frames, {report['local_landmarks']} local landmarks, {report['hypotheses']} hypotheses"
    if not report["localised"]:
        return f"{head}: not localised ({report['reason']}); no pose written; results in {out}"
    pose = report["pose"]
    ids = ", ".join(f"{m['map_id']} {m['class']}" for m in report["matches"])
    sig = max(pose["position_sigma_m"])
    return (f"{head}: localised on {report['matched']} landmarks ({ids}), RMS {report['residual_rms_m']:.3f} m, "
            f"position sigma <= {sig:.3f} m, yaw sigma {pose['yaw_sigma_deg']:.2f} deg, "
            f"{report['keyframes']} keyframes in poses.tum; results in {out}")


def _write_poses(out: Path, kf: Trajectory, T_map_local: np.ndarray, source: Source, config: SlamConfig, report: dict) -> None:
    """poses.tum (map frame) and, where the source has ground truth, groundtruth.tum at its stamps."""
    write_tum(out / "poses.tum", Trajectory(kf.stamps_s, np.einsum("ij,njk->nik", T_map_local, kf.T_world_cam)))
    gt = source.ground_truth
    if gt is not None:
        mask, poses = poses_at(gt, kf.stamps_s, config.source.sync_tolerance_s)
        write_tum(out / "groundtruth.tum", Trajectory(kf.stamps_s[mask], poses))
        report["groundtruth_frames"] = int(mask.sum())


def localize_from_landmarks(source: Source, config: SlamConfig, landmarks_path: Path, out: Path, overwrite: bool) -> str:
    """Localise the start of `source` against the landmarks in `landmarks_path`, write `out`;
    the summary line (module docstring)."""
    from slam.pipeline.run import prepare_out_dir, run_pipeline

    landmarks_path = Path(landmarks_path)
    map_, records = read_constellation(landmarks_path, "landmarks file")
    if config.semantics.detector.strip().lower() == "none":
        raise InputError("--detector", "slam localize --landmarks needs a detector (semantics.detector is none): give --detector SPEC")
    out = prepare_out_dir(out, overwrite)
    write_text_atomic(out / "config.yaml", dump_config(config))
    started = (time.perf_counter(), time.process_time())
    head = FirstSeconds(source, config.localize.landmark_seconds)
    run_pipeline(head, local_run_config(config), out / "local_run")
    local_file = out / "local_run" / "landmarks.json"
    if local_file.is_file():
        local, _ = read_constellation(local_file, "local landmarks file")
    else:  # the local run confirmed no landmark
        local = Constellation(np.zeros(0, int), (), np.zeros((0, 3)), np.zeros((0, 3, 3)), None)
    kf = read_tum(out / "local_run" / "keyframes.tum")
    free_space = free_space_check(head, kf, config) if len(local) >= 2 else None
    boxes = map_boxes(records)
    params = match_params(config)
    result = match_constellation(local, map_, params, missing=None if free_space is None else (lambda T: free_space.missing(boxes, T)))
    report = report_document(result, local, map_, landmarks_path, source, len(head), kf, params)
    report["free_space_views"] = 0 if free_space is None else len(free_space.views)
    if result.localised:
        _write_poses(out, kf, result.best.T_map_local, source, config, report)
    report["seconds"] = round(time.perf_counter() - started[0], 3)
    report["cpu_seconds"] = round(time.process_time() - started[1], 3)
    write_text_atomic(out / "report.json", json.dumps(report, indent=1) + "\n")
    return summary_line(report, out)
