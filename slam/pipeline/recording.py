"""What a run shows while it runs besides the progress bar (slam/progress.py): the rerun recording (`--rerun`, `--rerun-spawn`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slam.config import SlamConfig


def open_recording(config: SlamConfig, path: Path | None, spawn: bool):
    """A RerunLogger for `--rerun FILE.rrd` / `--rerun-spawn`, or None."""
    if path is None and not spawn:
        return None
    from slam.rerun_log import RerunLogger

    logger = RerunLogger(config.rerun, config.semantics.classes)
    return logger.spawn() if spawn else logger.open(path)


def record_frame(rec, frame, tracked, T_world_cam: np.ndarray) -> None:
    boxes = ids = None
    if tracked is not None and len(tracked):
        boxes = np.array([b.box_xyxy for b in tracked.boxes], dtype=np.float64)
        ids = [b.class_id for b in tracked.boxes]
    rec.log_frame(frame.rgb, frame.depth_m, boxes, T_world_cam, frame.stamp_s, camera=frame.camera, box_class_ids=ids)


def record_loop(rec, record, stamp_s: float, graph) -> None:
    """A decided loop (slam/pipeline/records.py LoopRecord): the corrected keyframes when accepted."""
    if record.accepted:
        rec.update_keyframes(stamp_s, graph.poses())
    rec.log_loop(stamp_s, record.query_kf, record.match_kf, record.accepted)


def record_map(rec, out: Path, stamp_s: float, config: SlamConfig) -> None:
    """The exported semantic map and landmarks, at the end of the recording."""
    from slam.report.files import read_landmarks, read_semantic_map

    smap = read_semantic_map(out)
    if smap is not None and len(smap):
        rec.log_map(stamp_s, smap.points_m, colours=smap.colours, class_ids=smap.class_ids)
    landmarks = read_landmarks(out, config.semantics.classes) or []
    if landmarks:
        rec.log_landmarks(
            stamp_s,
            np.array([lm.box_centre_m if lm.box_centre_m is not None else lm.centroid_m for lm in landmarks]),
            np.array([lm.extent_m if lm.extent_m is not None else np.full(3, 0.1) for lm in landmarks]),
            [lm.label for lm in landmarks],
            [lm.class_id if lm.class_id is not None else 0 for lm in landmarks],
        )
