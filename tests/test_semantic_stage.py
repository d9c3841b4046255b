"""The semantics stage (slam/semantic_stage.py) driven like the pipeline drives it: real 7-Scenes frames, the
ONNX detector, a real PoseGraph fed with ground-truth odometry edges; and the disabled stage (detector none)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from backend.graph import PoseGraph
from frontend.features import FeatureExtractor
from frontend.odometry import Keyframe
from slam.config import load_config
from slam.pipeline.map import Map
from slam.semantic_stage import SemanticStage, up_axis_name
from slam.types import CameraIntrinsics, OdometryEdge, RGBDFrame

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
KITCHEN = SHARED / "data" / "7scenes-redkitchen"
MODEL = SHARED / "models" / "yolox-nano" / "yolox_nano.onnx"
CAM = CameraIntrinsics(585.0, 585.0, 320.0, 240.0, 640, 480)
SIGMAS = np.array([1e-3] * 3 + [1e-3] * 3)  # rad, rad, rad, m, m, m


def _attached_map(cfg, stage: SemanticStage) -> Map:
    """A run's map (an empty pose graph) the stage is attached to, as the pipeline builds it."""
    live_map = Map(PoseGraph(cfg.backend))
    stage.attach_map(live_map)
    return live_map


def _add_keyframe(live_map: Map, cfg, i: int, T_world_kf: np.ndarray, edge) -> None:
    """Frame `i` as keyframe `i` (its real ORB features) into the map at `T_world_kf`."""
    frame, _ = _kitchen_frame(i)
    feats = FeatureExtractor(cfg.features, CAM).extract(frame.rgb, frame.depth_m)
    live_map.add_keyframe(Keyframe(i, i, i / 30.0, feats), T_world_kf, edge)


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
    live_map = _attached_map(cfg, stage)
    graph = live_map.graph
    out = tmp_path_factory.mktemp("run")
    T0_inv = None
    prev: tuple[int, np.ndarray] | None = None
    poses_gt: dict[int, np.ndarray] = {}
    tracked = []

    def add_kf(i: int) -> None:
        nonlocal prev
        edge = None if prev is None else OdometryEdge(prev[0], i, np.linalg.inv(prev[1]) @ poses_gt[i], SIGMAS)
        _add_keyframe(live_map, cfg, i, poses_gt[i], edge)
        prev = (i, poses_gt[i])
        stage.on_keyframe(i, i)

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
    report = stage.finish(out)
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
    # every landmark in the file is a variable of the graph, at its position there (one source)
    in_graph = graph.landmark_positions()
    for lm in lms:
        assert lm.id in in_graph and np.linalg.norm(in_graph[lm.id] - lm.centroid_m) < 1e-5, lm.id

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
    """Detector on keyframe frames and every semantics.detection.every_n_frames (5) frames, boxes tracked on
    all 151 frames, 16 keyframes labelled (the promoted one from the frame before), thumbnails of
    every 5th keyframe with their boxes in thumbnails/boxes.json."""
    from slam.report.files import thumbnail_paths

    stage, _, out, report, tracked, _ = kitchen_run
    assert report["enabled"] and report["frames"] == 151
    assert report["frames_detected"] == 31  # frames 0, 5, ..., 150
    assert report["keyframes_labelled"] == 16 and report["keyframes_missed"] == []
    assert 80 in stage.map.observations and len(stage.map.observations[80]) > 500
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


@pytest.fixture(scope="module")
def drift_loop_run(kitchen_run, tmp_path_factory):
    """Frames 0-80 with odometry that drifts 3 cm per keyframe along camera x from keyframe 20 on;
    a loop 80 -> 0 with the true relative pose is accepted and on_optimised re-anchors (the state
    right after it is kept: landmarks and live map), then the stage finishes. A rerun recording
    is attached: the live map is logged every 4th keyframe and after the loop."""
    from slam.rerun_log import RerunLogger
    from slam.types import LoopConstraint

    poses_gt = kitchen_run[5]
    cfg = load_config([], ["rerun.map_every_n_keyframes=4"])
    stage = SemanticStage(cfg, CAM, f"onnx:{MODEL}")
    out = tmp_path_factory.mktemp("drift")
    recorder = RerunLogger(cfg.rerun, stage.class_names).open(out / "live.rrd")
    stage.attach_recorder(recorder)
    live_map = _attached_map(cfg, stage)
    graph = live_map.graph
    sigmas = np.array([0.01] * 3 + [0.06] * 3)  # rad, m: the drift fits the odometry's noise
    drift = np.eye(4)
    drift[0, 3] = 0.03
    prev = None
    for i in range(81):
        frame, _ = _kitchen_frame(i)
        stage.on_frame(frame, [i] if i % 10 == 0 else [])
        if i % 10:
            continue
        if prev is None:
            _add_keyframe(live_map, cfg, i, poses_gt[i], None)
        else:
            T_rel = np.linalg.inv(poses_gt[prev]) @ poses_gt[i]
            _add_keyframe(live_map, cfg, i, poses_gt[i], OdometryEdge(prev, i, T_rel @ drift if i >= 20 else T_rel, sigmas))
        prev = i
        stage.on_keyframe(i, i)
    before = {
        "table": next(lm for lm in stage.landmark_map.landmarks() if lm.class_name == "table"),
        "poses": graph.poses(),
        "map": tuple(np.array(a) for a in stage.live_map.map()),
        "events": len(stage.reanchor_events),
    }
    loop = LoopConstraint(80, 0, np.linalg.inv(poses_gt[0]) @ poses_gt[80], np.array([0.01] * 3 + [0.03] * 3), 0.5, 200)
    assert graph.add_loop(loop).accepted
    stage.on_optimised()
    after = {
        "poses": graph.poses(),
        "positions": graph.landmark_positions(),
        "landmarks": stage.landmark_map.landmarks(confirmed_only=False),
        "recomputed": list(stage.landmark_map.recomputed),
        "map": tuple(np.array(a) for a in stage.live_map.map()),
        "pose_used": {k: stage.live_map.pose_used(k) for k in stage.live_map.keyframe_ids},
        "kf_points": {k: stage.live_map.keyframe_points_m(k) for k in stage.live_map.keyframe_ids},
        "events": list(stage.reanchor_events),
    }
    recorder.close()
    report = stage.finish(out)
    return stage, graph, before, after, report, out


def test_accepted_loop_reanchors_the_landmarks(kitchen_run, drift_loop_run):
    """After the loop, on_optimised re-anchored: every landmark is anchored at the graph's current
    poses, its centroid is the graph's L(k) (the one source of landmark positions), and the table
    moves towards where the ground-truth run put it."""
    gt_table = next(lm for lm in kitchen_run[0].landmark_map.landmarks() if lm.class_name == "table")
    stage, graph, before, after, report, _ = drift_loop_run
    assert after["recomputed"]
    held = [lm for lm in after["landmarks"] if lm.id in after["positions"]]
    assert len(held) >= 5
    for lm in held:
        np.testing.assert_array_equal(lm.centroid_m, after["positions"][lm.id])
    table_before = before["table"]
    table = next(lm for lm in after["landmarks"] if lm.id == table_before.id)
    assert np.linalg.norm(table.centroid_m - table_before.centroid_m) > 0.003  # the loop moved it
    err_before = np.linalg.norm(table_before.centroid_m - gt_table.centroid_m)
    err_after = np.linalg.norm(table.centroid_m - gt_table.centroid_m)
    assert err_after < err_before, (err_before, err_after)  # towards the ground-truth run's table
    assert report["reanchors"] == 1 and report["landmarks_by_class"].get("table") == 1


def test_loop_moves_the_live_map_with_its_keyframes(drift_loop_run):
    """Mid-run, right after the loop (before finish): the keyframes the loop moved by more than
    5 cm were re-fused at their new poses, their points in the live map within 1 mm of the new
    pose applied to their keyframe-local points (voxels only they fill: the map's own point),
    and the whole live map is the one fused from scratch at the poses it holds."""
    from semantics.labels import fuse, voxel_keys
    from semantics.live_map import pose_shift_m

    stage, graph, before, after, _, _ = drift_loop_run
    tol = stage.sc.labels.reanchor_tolerance_m
    ids = sorted(after["pose_used"])
    shift = dict(zip(ids, pose_shift_m(np.stack([before["poses"][k] for k in ids]), np.stack([after["poses"][k] for k in ids]))))
    far = [k for k in ids if shift[k] > 0.05]
    assert len(far) >= 3 and min(far) <= 40, shift  # keyframes labelled long before the loop
    loop_event = after["events"][-1]
    assert loop_event["trigger"] == "loop" and loop_event["frame_index"] == 80
    assert loop_event["keyframes_moved"] >= len(far) and loop_event["max_point_shift_m"] > 0.05
    for k in ids:  # every keyframe is within the tolerance of its graph pose; the moved ones exactly there
        assert pose_shift_m(after["pose_used"][k][None], after["poses"][k][None])[0] <= tol
    voxel = stage.sc.labels.voxel_size_m
    pts, dist = after["map"]
    at = {int(key): i for i, key in enumerate(voxel_keys(pts, voxel))}
    checked = 0
    for k in far:
        T = after["poses"][k]
        expected = stage.map.observations[k].points_cam @ T[:3, :3].T + T[:3, 3]
        assert np.max(np.linalg.norm(after["kf_points"][k] - expected, axis=1)) < 1e-3
        others = np.concatenate([voxel_keys(after["kf_points"][j], voxel) for j in ids if j != k])
        keys = voxel_keys(expected, voxel)
        own = ~np.isin(keys, others)
        for key in np.unique(keys[own]):
            assert np.linalg.norm(pts[at[int(key)]] - expected[keys == key].mean(axis=0)) < 1e-3
            checked += 1
        old = before["poses"][k]
        old_pts = stage.map.observations[k].points_cam @ old[:3, :3].T + old[:3, 3]
        assert np.min(np.linalg.norm(old_pts - expected, axis=1)) > 0.03  # they did move
    assert checked > 100
    ref_pts, ref_dist = fuse(stage.map.observations, after["pose_used"], voxel)
    assert ref_pts.shape == pts.shape
    assert np.max(np.linalg.norm(ref_pts - pts, axis=1)) < 1e-3 and np.max(np.abs(ref_dist - dist)) < 1e-6
    assert len(before["map"][0]) != len(pts) or np.max(np.linalg.norm(before["map"][0] - pts, axis=1)) > 0.05


def test_rerun_shows_the_live_map_during_the_run(drift_loop_run):
    """The recording holds the live map of keyframes 4 and 8 (the 4th and 8th labelled) and the
    one right after the loop, the last equal to the live map then."""
    from rerun.chunk import RrdReader

    _, _, _, after, _, out = drift_loop_run
    rows = []
    for ch in RrdReader(str(out / "live.rrd")).stream():
        if ch.entity_path == "/world/map":
            batch = ch.to_record_batch()
            if "Points3D:positions" in batch.schema.names:
                times = batch.column("time").to_pylist()
                rows += list(zip(times, batch.column("Points3D:positions").to_pylist()))
    assert len(rows) == 3
    last = np.array(max(rows, key=lambda r: r[0])[1], np.float64)  # logged as float32
    np.testing.assert_allclose(last, after["map"][0], atol=1e-5)


def test_live_map_at_the_end_equals_fusion_from_scratch_at_the_final_poses(drift_loop_run):
    """The map finish wrote (semantic_map.ply) is the live map, and it equals the keyframe
    observations fused from scratch at the final poses: every point within 1 mm, distributions
    within 1e-6; report.json's semantics.reanchoring lists the events and their total time."""
    from semantics.labels import fuse
    from slam.export import read_semantic_map_ply

    stage, graph, _, _, report, out = drift_loop_run
    pts, dist = stage.live_map.map()
    ref_pts, ref_dist = fuse(stage.map.observations, graph.poses(), stage.sc.labels.voxel_size_m)
    assert pts.shape == ref_pts.shape and len(pts) > 1000
    assert np.max(np.linalg.norm(pts - ref_pts, axis=1)) < 1e-3
    assert np.max(np.abs(dist - ref_dist)) < 1e-6
    smap = read_semantic_map_ply(out / "semantic_map.ply")
    assert len(smap.points_m) == len(pts) == report["map_points"]
    np.testing.assert_array_equal(smap.class_ids, dist.argmax(axis=1))
    np.testing.assert_allclose(smap.points_m, pts, atol=1e-5)  # float32 in the file
    r = report["reanchoring"]
    assert r["tolerance_m"] == stage.sc.labels.reanchor_tolerance_m and r["checks"] >= 9
    triggers = [e["trigger"] for e in r["events"]]
    assert "loop" in triggers
    for e in r["events"]:
        assert set(e) >= {"frame_index", "keyframes_moved", "points_refused", "max_point_shift_m", "ms"}
        assert e["keyframes_moved"] > 0 and e["points_refused"] > 0
    assert r["ms"] >= sum(e["ms"] for e in r["events"]) - 0.5


def test_keyframe_of_a_frame_no_longer_held_is_counted_not_labelled(tmp_path):
    """Only this and the previous frame are held: a keyframe of an older frame is reported missed."""
    if not MODEL.exists() or not (KITCHEN / "frame-000002.color.jpg").exists():
        pytest.skip(f"needs {MODEL} and {KITCHEN} (../shared reference data)")
    cfg = load_config()
    stage = SemanticStage(cfg, CAM, f"onnx:{MODEL}")
    live_map = _attached_map(cfg, stage)
    for i in range(3):
        stage.on_frame(_kitchen_frame(i)[0], [])
    _add_keyframe(live_map, cfg, 0, np.eye(4), None)
    assert stage.on_keyframe(0, 0) == 0
    report = stage.finish(tmp_path)
    assert report["keyframes_missed"] == [0] and report["keyframes_labelled"] == 0
    assert report["frames_detected"] == 1 and report["landmarks"] == 0
    assert (tmp_path / "landmarks.json").exists()


def test_detector_none_disables_the_stage(tmp_path):
    """With the detector `none` every call is a no-op and finish writes nothing and says so."""
    cfg = load_config()
    stage = SemanticStage(cfg, CAM, "none")
    assert not stage.enabled
    assert not SemanticStage(cfg, CAM, None).enabled  # semantics.detector defaults to none
    live_map = _attached_map(cfg, stage)
    live_map.graph.add_keyframe(0, np.eye(4), None)
    frame = RGBDFrame(0, 0.0, np.zeros((480, 640, 3), np.uint8), np.ones((480, 640), np.float32), CAM)
    assert stage.on_frame(frame, [0]) is None
    assert stage.on_keyframe(0, 0) == 0
    stage.on_optimised()
    report = stage.finish(tmp_path)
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
