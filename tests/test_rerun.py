"""The rerun recording (slam/rerun_log.py): real 7-Scenes frames logged, the .rrd read back with
rerun's own chunk reader; entity paths, row counts, the one timeline and logged values checked."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

rr = pytest.importorskip("rerun", reason="rerun-sdk is not installed (pyproject pins rerun-sdk==0.41.0)")

from slam.config import load_config  # noqa: E402
from slam.rerun_log import RerunLogger, read_recording_counts  # noqa: E402

FRAMES = 12


def _chunks(path: Path):
    from rerun.chunk import RrdReader

    return list(RrdReader(str(path)).stream())


def _column(chunks, entity: str, name: str) -> list:
    """All values of one component column of an entity, in logging order."""
    values = []
    for ch in chunks:
        if ch.entity_path != entity:
            continue
        batch = ch.to_record_batch()
        if name in batch.schema.names:
            rows = batch.column(name).to_pylist()
            order = np.argsort(batch.column("time").to_pylist()) if "time" in batch.schema.names else range(len(rows))
            values.extend(rows[i] for i in order)
    return values


def test_recording_of_real_frames_reads_back(redkitchen: Path, tmp_path: Path) -> None:
    from slam.sources import open_dataset

    cfg = load_config([], [f"source.max_frames={FRAMES}", "rerun.image_every_n_frames=2", "rerun.trajectory_every_n_frames=4"])
    names = cfg.semantics.classes
    src = open_dataset(redkitchen, cfg)
    gt = src.ground_truth
    path = tmp_path / "run.rrd"
    kf_ids = []
    with RerunLogger(cfg.rerun, names).open(path) as log:
        for frame in src:
            T = gt.T_world_cam[frame.index]
            boxes = np.array([[100, 120, 220, 260], [300, 50, 380, 200]], dtype=float) + frame.index
            log.log_frame(frame.rgb, frame.depth_m, boxes, T, frame.stamp_s, camera=frame.camera, box_class_ids=[0, 5])
            if frame.index % 4 == 0:
                log.log_keyframe(frame.index, frame.stamp_s, T)
                kf_ids.append(frame.index)
        log.log_loop(frame.stamp_s, kf_ids[-1], kf_ids[0], True)
        log.log_loop(frame.stamp_s, kf_ids[-1], kf_ids[1], False)
        d = frame.depth_m[::16, ::16]
        v, u = np.nonzero(d > 0)
        z = d[v, u]
        c = frame.camera
        pts = np.stack([(u * 16 - c.cx) / c.fx * z, (v * 16 - c.cy) / c.fy * z, z], axis=1)
        pts = pts @ T[:3, :3].T + T[:3, 3]
        classes = np.where(z < 1.5, 1, len(names))  # near points "table", the rest background
        log.log_map(frame.stamp_s, pts, class_ids=classes)
        log.log_landmarks(frame.stamp_s, [[0.1, 0.2, 1.0], [0.5, 0.0, 2.0]], [[0.4, 0.3, 0.4], [0.1, 0.1, 0.2]], ["table", "cup"], [1, 5])

    counts = read_recording_counts(path)
    images = (FRAMES + 1) // 2
    assert counts["/world/camera"] == FRAMES
    assert counts["/world/camera/image/rgb"] == images
    assert counts["/world/camera/image/depth"] == images
    assert counts["/world/camera/image/boxes"] == images
    assert counts["/world/camera/image"] == 1  # the pinhole, static
    assert counts["/world/keyframes"] == len(kf_ids)
    assert counts["/world/loops"] == 2
    assert counts["/world/map"] == 1 and counts["/world/landmarks"] == 1
    assert counts["/world/trajectory"] >= FRAMES // 4

    chunks = _chunks(path)
    timelines = {t for ch in chunks for t in ch.timeline_names}
    assert timelines == {cfg.rerun.timeline}  # one timeline, no log_time / log_tick
    # the last camera pose, the boxes, the map size and the landmark labels as logged
    trans = _column(chunks, "/world/camera", "Transform3D:translation")
    np.testing.assert_allclose(trans[-1][0], gt.T_world_cam[FRAMES - 1][:3, 3], atol=1e-5)
    labels = _column(chunks, "/world/camera/image/boxes", "Boxes2D:labels")
    assert labels[0] == ["chair", "cup"]
    positions = _column(chunks, "/world/map", "Points3D:positions")
    assert len(positions[0]) == len(pts) > 500
    assert _column(chunks, "/world/landmarks", "Boxes3D:labels")[0] == ["table", "cup"]
    depth_meter = _column(chunks, "/world/camera/image/depth", "DepthImage:meter")
    assert depth_meter[0] == [pytest.approx(1000.0)]
    with pytest.raises(KeyError, match="log both keyframes"):
        RerunLogger(cfg.rerun, names).log_loop(0.0, 7, 3, True)
