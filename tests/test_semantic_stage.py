"""The semantics stage (slam/semantic_stage.py) driven like the pipeline drives it: real 7-Scenes frames, the
ONNX detector, a real PoseGraph fed with ground-truth odometry edges; and the disabled stage (detector none)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from backend.graph import PoseGraph
from slam.config import load_config
from slam.semantic_stage import SemanticStage, up_axis_name
from slam.types import CameraIntrinsics, OdometryEdge, RGBDFrame

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
KITCHEN = SHARED / "data" / "7scenes-redkitchen"
MODEL = SHARED / "models" / "yolox-nano" / "yolox_nano.onnx"
CAM = CameraIntrinsics(585.0, 585.0, 320.0, 240.0, 640, 480)
SIGMAS = np.array([1e-3] * 3 + [1e-3] * 3)  # rad, rad, rad, m, m, m


def _kitchen_frame(i: int) -> tuple[RGBDFrame, np.ndarray]:
    from slam.sources.base import depth_mm_to_m
    from slam.sources.images import read_depth_raw, read_rgb

    rgb = read_rgb(KITCHEN / f"frame-{i:06d}.color.jpg")
    depth = depth_mm_to_m(read_depth_raw(KITCHEN / f"frame-{i:06d}.depth.png"))
    return RGBDFrame(i, i / 30.0, rgb, depth, CAM), np.loadtxt(KITCHEN / f"frame-{i:06d}.pose.txt")


@pytest.fixture(scope="module")
def kitchen_run(tmp_path_factory):
    """Frames 0-150, a keyframe every 10th frame (frame 80 promoted one frame late, as odometry
    does: it becomes a keyframe while frame 81 is processed), poses from ground truth expressed in
    the first camera's frame (the run's world), odometry edges between consecutive keyframes."""
    if not MODEL.exists() or not (KITCHEN / "frame-000150.color.jpg").exists():
        pytest.skip(f"needs {MODEL} and {KITCHEN} (../shared reference data)")
    cfg = load_config()
    stage = SemanticStage(cfg, CAM, f"onnx:{MODEL}")
    graph = PoseGraph(cfg.backend)
    out = tmp_path_factory.mktemp("run")
    T0_inv = None
    prev: tuple[int, np.ndarray] | None = None
    stamps: dict[int, float] = {}
    poses_gt: dict[int, np.ndarray] = {}
    tracked = []

    def add_kf(i: int) -> None:
        nonlocal prev
        edge = None if prev is None else OdometryEdge(prev[0], i, np.linalg.inv(prev[1]) @ poses_gt[i], SIGMAS)
        graph.add_keyframe(i, poses_gt[i], edge)
        stamps[i] = i / 30.0
        prev = (i, poses_gt[i])
        stage.on_keyframe(i, i, graph)

    for i in range(151):
        frame, T = _kitchen_frame(i)
        T0_inv = np.linalg.inv(T) if T0_inv is None else T0_inv
        poses_gt[i] = T0_inv @ T
        new = [i] if i % 10 == 0 and i != 80 else []
        tracked.append(stage.on_frame(frame, new))
        if i == 81:
            add_kf(80)  # the previous frame, promoted
        if new:
            add_kf(i)
    report = stage.finish(out, graph, stamps)
    return stage, graph, out, report, tracked, poses_gt


def test_kitchen_landmarks_and_map_are_exported(kitchen_run):
    """The table with the mug on it and the chairs by it (looked at in frames 0-150, see
    tests/test_landmarks.py): landmarks.json holds one table, at least one chair and one cup,
    the cup above the table (up = -y of the first camera); semantic_map.ply reads back with the
    class ids of those objects, in the frame of the graph's poses."""
    from slam.export import read_landmarks_json, read_semantic_map_ply

    stage, graph, out, report, _, poses = kitchen_run
    lms = read_landmarks_json(out / "landmarks.json")
    by_class: dict[str, list] = {}
    for lm in lms:
        by_class.setdefault(lm.class_name, []).append(lm)
    assert len(by_class.get("table", [])) == 1, {k: len(v) for k, v in by_class.items()}
    assert len(by_class.get("chair", [])) >= 1 and len(by_class.get("cup", [])) == 1
    table, cup = by_class["table"][0], by_class["cup"][0]
    up = -poses[0][:3, 1]
    assert (cup.centroid_m - table.centroid_m) @ up > 0.03
    assert np.linalg.norm(cup.centroid_m - table.centroid_m) < 0.8
    assert table.observations >= 8 and cup.observations >= 8
    assert 0.8 < table.box_size_m.max() < 2.0 and cup.box_size_m.max() < 0.4
    doc = json.loads((out / "landmarks.json").read_text())
    assert doc["up_axis"] == "-y" and report["up_axis"] == "-y"
    for lm in doc["landmarks"]:
        assert lm["keyframe_stamps_s"] == pytest.approx([k / 30.0 for k in lm["keyframes"]], abs=1e-6)
    assert report["landmarks"] == len(lms) and report["landmarks_by_class"]["table"] == 1
    # every landmark in the file is a variable of the graph, near its exported centroid (the graph
    # estimates it from bearing-range factors under a robust kernel, the map by the weighted mean)
    in_graph = graph.landmark_positions()
    for lm in lms:
        assert lm.id in in_graph and np.linalg.norm(in_graph[lm.id] - lm.centroid_m) < 0.25, lm.id

    smap = read_semantic_map_ply(out / "semantic_map.ply")
    names = list(smap.class_names)
    assert names == list(stage.class_names) + ["background"]
    assert len(smap.points_m) == report["map_points"] > 1000
    assert smap.class_ids.max() < len(names)
    counts = np.bincount(smap.class_ids, minlength=len(names))
    for c in ("table", "chair"):  # the cup (~10 cm, on the table) wins no 5 cm voxel of the fused map
        assert counts[names.index(c)] >= 5, (c, counts)
    # the map and the landmarks agree: inside the table landmark's box most map points are table
    # (outside it the box-shaped labels also catch the floor and walls behind the table)
    local = (smap.points_m - table.box_centre_m) @ table.box_rotation
    inside = np.all(np.abs(local) <= table.box_size_m / 2, axis=1)
    in_counts = np.bincount(smap.class_ids[inside], minlength=len(names))
    assert inside.sum() > 100 and in_counts.argmax() == names.index("table"), in_counts


def test_kitchen_stage_counts_tracking_and_thumbnails(kitchen_run):
    """Detector on keyframe frames and every detect_every_n_frames (5) frames, boxes tracked on
    all 151 frames, 16 keyframes labelled (the promoted one from the frame before), thumbnails of
    every 5th keyframe with their boxes in thumbnails/boxes.json."""
    from slam.report.files import thumbnail_paths

    stage, _, out, report, tracked, _ = kitchen_run
    assert report["enabled"] and report["frames"] == 151
    assert report["frames_detected"] == 31  # frames 0, 5, ..., 150
    assert report["keyframes_labelled"] == 16 and report["keyframes_missed"] == []
    assert 80 in stage.observations and len(stage.observations[80]) > 500
    assert all(t is not None for t in tracked) and sum(len(t) > 0 for t in tracked) > 140
    assert report["object_observations"] >= 30
    assert set(report["stage_ms"]) >= {"detect", "track", "label", "segment", "landmarks", "fuse", "export"}
    thumbs = thumbnail_paths(out)
    assert [p.name for p in thumbs] == [f"{k / 30.0:017.6f}.jpg" for k in (0, 50, 100, 150)]
    boxes = json.loads((out / "thumbnails" / "boxes.json").read_text())
    assert [e["kf_id"] for e in boxes["keyframes"]] == [0, 50, 100, 150]
    first = boxes["keyframes"][0]
    assert first["image"] == thumbs[0].name and first["image_width_px"] == 640
    assert {b["class"] for b in first["boxes"]} >= {"table", "cup"}
    for b in first["boxes"]:
        x1, y1, x2, y2 = b["box_xyxy"]
        assert 0 <= x1 < x2 <= 640 and 0 <= y1 < y2 <= 480
    import cv2

    img = cv2.imread(str(thumbs[0]))
    assert img.shape[1] == load_config().report.thumbnail_width_px


def test_accepted_loop_reanchors_the_landmarks(kitchen_run, tmp_path):
    """Frames 0-80 with odometry that drifts 2 cm per keyframe along camera x from keyframe 30 on;
    a loop 80 -> 0 with the true relative pose is accepted, on_optimised re-anchors: every landmark
    is then anchored at the graph's current poses, and the table moves towards where the
    ground-truth run put it."""
    from slam.types import LoopConstraint

    _, _, _, _, _, poses_gt = kitchen_run
    gt_stage = kitchen_run[0]
    gt_table = next(lm for lm in gt_stage.landmark_map.landmarks() if lm.class_name == "table")
    cfg = load_config()
    stage = SemanticStage(cfg, CAM, f"onnx:{MODEL}")
    graph = PoseGraph(cfg.backend)
    sigmas = np.array([0.01] * 3 + [0.03] * 3)
    drift = np.eye(4)
    drift[0, 3] = 0.02
    prev = None
    for i in range(81):
        frame, _ = _kitchen_frame(i)
        stage.on_frame(frame, [i] if i % 10 == 0 else [])
        if i % 10:
            continue
        if prev is None:
            graph.add_keyframe(i, poses_gt[i], None)
        else:
            T_rel = np.linalg.inv(poses_gt[prev]) @ poses_gt[i]
            graph.add_keyframe(i, poses_gt[i], OdometryEdge(prev, i, T_rel @ drift if i >= 30 else T_rel, sigmas))
        prev = i
        stage.on_keyframe(i, i, graph)
    table_before = next(lm for lm in stage.landmark_map.landmarks() if lm.class_name == "table")
    loop = LoopConstraint(80, 0, np.linalg.inv(poses_gt[0]) @ poses_gt[80], np.array([0.01] * 3 + [0.03] * 3), 0.5, 200)
    assert graph.add_loop(loop).accepted
    stage.on_optimised(graph)
    assert stage.reanchors == 1 and stage.landmark_map.recomputed
    stage.landmark_map.reanchor(graph.poses())
    assert stage.landmark_map.recomputed == []  # already anchored at the optimised poses
    poses = graph.poses()
    for lm in stage.landmark_map.landmarks(confirmed_only=False):  # the information-weighted mean at the new poses
        obs = stage.landmark_map.observations(lm.id)
        infos = [poses[o.kf_id][:3, :3] @ np.diag(o.sigmas_cam**-2) @ poses[o.kf_id][:3, :3].T for o in obs]
        cents = [poses[o.kf_id][:3, :3] @ o.centroid_cam + poses[o.kf_id][:3, 3] for o in obs]
        expected = np.linalg.solve(np.sum(infos, axis=0), np.sum([I @ c for I, c in zip(infos, cents)], axis=0))
        np.testing.assert_allclose(lm.centroid_m, expected, atol=1e-6)
    table = stage.landmark_map.landmark(table_before.id)
    assert np.linalg.norm(table.centroid_m - table_before.centroid_m) > 0.003  # the loop moved it
    err_before = np.linalg.norm(table_before.centroid_m - gt_table.centroid_m)
    err_after = np.linalg.norm(table.centroid_m - gt_table.centroid_m)
    assert err_after < err_before, (err_before, err_after)  # towards the ground-truth run's table
    report = stage.finish(tmp_path, graph, {k: k / 30.0 for k in graph.keyframe_ids})
    assert report["reanchors"] == 1 and report["landmarks_by_class"].get("table") == 1


def test_keyframe_of_a_frame_no_longer_held_is_counted_not_labelled(tmp_path):
    """Only this and the previous frame are held: a keyframe of an older frame is reported missed."""
    if not MODEL.exists() or not (KITCHEN / "frame-000002.color.jpg").exists():
        pytest.skip(f"needs {MODEL} and {KITCHEN} (../shared reference data)")
    cfg = load_config()
    stage = SemanticStage(cfg, CAM, f"onnx:{MODEL}")
    graph = PoseGraph(cfg.backend)
    for i in range(3):
        stage.on_frame(_kitchen_frame(i)[0], [])
    graph.add_keyframe(0, np.eye(4), None)
    assert stage.on_keyframe(0, 0, graph) == 0
    report = stage.finish(tmp_path, graph, {0: 0.0})
    assert report["keyframes_missed"] == [0] and report["keyframes_labelled"] == 0
    assert report["frames_detected"] == 1 and report["landmarks"] == 0
    assert (tmp_path / "landmarks.json").exists()


def test_detector_none_disables_the_stage(tmp_path):
    """With the detector `none` every call is a no-op and finish writes nothing and says so."""
    cfg = load_config()
    stage = SemanticStage(cfg, CAM, "none")
    assert not stage.enabled
    assert not SemanticStage(cfg, CAM, None).enabled  # semantics.detector defaults to none
    graph = PoseGraph(cfg.backend)
    graph.add_keyframe(0, np.eye(4), None)
    frame = RGBDFrame(0, 0.0, np.zeros((480, 640, 3), np.uint8), np.ones((480, 640), np.float32), CAM)
    assert stage.on_frame(frame, [0]) is None
    assert stage.on_keyframe(0, 0, graph) == 0
    stage.on_optimised(graph)
    report = stage.finish(tmp_path, graph, {0: 0.0})
    assert report["enabled"] is False and report["files"] == [] and "detector none" in report["note"]
    assert list(tmp_path.iterdir()) == []


def test_up_axis_of_the_first_keyframe():
    """-y of the camera (OpenCV optical), snapped to the nearest world axis."""
    assert up_axis_name(np.eye(4)) == "-y"
    T = np.eye(4)
    T[:3, :3] = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float)  # camera y = world -z
    assert up_axis_name(T) == "z"
    c, s = np.cos(0.3), np.sin(0.3)  # pitched 0.3 rad: still -y
    T[:3, :3] = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    assert up_axis_name(T) == "-y"


def test_bad_detector_spec_is_an_input_error(tmp_path):
    """A detector the factory does not know, or a model file that is not there, fails at construction."""
    from slam.errors import InputError

    cfg = load_config()
    with pytest.raises(InputError, match="unknown detector"):
        SemanticStage(cfg, CAM, "yolo:whatever")
    with pytest.raises(InputError):
        SemanticStage(cfg, CAM, f"file:{tmp_path / 'missing.json'}")
