"""`slam eval semantics` on a constructed run against a constructed objects.json (exact precision,
recall, median error, duplicates, point accuracy and IoU), and `slam eval detections` on two files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from slam.cli import app
from slam.config import load_tools_config
from slam.evaluation.semantics import evaluate_semantics_run, label_points, read_objects_json
from slam.export import write_landmarks_json, write_semantic_map_ply
from slam.trajectory import write_tum
from slam.types import Trajectory
from semantics.landmarks import Landmark

CLASSES = ("chair", "table", "sofa", "bed", "monitor", "cup")


def _obj(iid, cls, centre, size, yaw=0.0, frames=50):
    R = Rotation.from_euler("z", yaw).as_matrix()
    return {"instance_id": iid, "class": cls, "class_id": 0, "room": 0, "centroid_m": list(centre),
            "box": {"centre_m": list(centre), "size_m": list(size), "rotation": R.tolist(), "yaw_rad": yaw},
            "frames_with_box": frames}


OBJECTS = [
    _obj(1, "chair", (1.0, 0.0, 0.45), (0.5, 0.5, 0.9)),  # A
    _obj(2, "chair", (3.0, 1.0, 0.45), (0.5, 0.5, 0.9)),  # B: no landmark
    _obj(3, "desk", (2.0, 2.0, 0.4), (1.4, 0.8, 0.8), yaw=0.5),  # -> table
    _obj(4, "tv", (0.0, 3.0, 1.2), (0.9, 0.1, 0.5)),  # -> monitor
    _obj(5, "chair", (-2.0, 0.0, 0.45), (0.5, 0.5, 0.9), frames=3),  # C: seen in 3 frames only
    _obj(6, "lamp", (0.0, -2.0, 0.8), (0.3, 0.3, 1.6)),  # no project class: ignored
]


def _lm(i, cls, p, classes=CLASSES):
    d = np.full(len(classes) + 1, 0.02)
    d[classes.index(cls)] = 1 - 0.02 * len(classes)
    return Landmark(i, classes.index(cls), cls, 0.9, d, np.asarray(p, float), np.eye(3) * 1e-4, np.asarray(p, float),
                    np.full(3, 0.3), np.eye(3), 0.0, 4, (0, 1))


def _make(tmp_path, more_classes=False):
    """GT world and a run whose world frame is the GT's moved by G^-1 (so alignment is needed)."""
    gt_dir, run = tmp_path / "synth", tmp_path / "run"
    gt_dir.mkdir()
    run.mkdir()
    (gt_dir / "objects.json").write_text(json.dumps({"frame": "world", "objects": OBJECTS}))
    n = 30
    stamps = 100.0 + np.arange(n) / 15
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, 3] = np.stack([np.cos(stamps), np.sin(stamps), 0.1 * stamps - 10], axis=1)
    T[:, :3, :3] = Rotation.from_euler("z", stamps[:, None]).as_matrix()
    write_tum(gt_dir / "groundtruth.tum", Trajectory(stamps, T))
    G = np.eye(4)
    G[:3, :3] = Rotation.from_euler("xyz", [0.3, -0.2, 1.0]).as_matrix()
    G[:3, 3] = [0.5, -1.0, 2.0]
    Gi = np.linalg.inv(G)
    write_tum(run / "trajectory.tum", Trajectory(stamps, Gi @ T))

    def est(p):
        return Gi[:3, :3] @ np.asarray(p, float) + Gi[:3, 3]

    lms = [
        _lm(0, "chair", est((1.05, 0.0, 0.45))),  # A, 0.05 m
        _lm(1, "chair", est((1.0, 0.2, 0.45))),  # A again, 0.2 m: duplicate
        _lm(2, "table", est((2.1, 2.0, 0.4))),  # desk, 0.1 m
        _lm(3, "chair", est((-2.0, 0.0, 0.65))),  # C, 0.2 m: true positive, C not in recall
        _lm(4, "cup", est((5.0, 5.0, 1.0))),  # nothing there
        _lm(5, "monitor", est((0.0, 3.03, 1.2))),  # tv, 0.03 m
    ]
    classes = CLASSES
    if more_classes:  # a detector that also knows lamps and desks
        classes = CLASSES + ("lamp", "desk")
        lms = [_lm(lm.id, lm.class_name, lm.centroid_m, classes) for lm in lms]
        lms += [_lm(6, "lamp", est((0.0, -2.0, 0.85)), classes), _lm(7, "desk", est((2.0, 2.1, 0.4)), classes)]
    write_landmarks_json(run / "landmarks.json", lms, classes)
    # map points: 10 in chair A predicted chair, 5 + 5 in the desk predicted chair / table,
    # 10 far away predicted background, 2 far away predicted cup
    rng = np.random.default_rng(1)
    a = (1.0, 0.0, 0.45) + rng.uniform(-0.2, 0.2, (10, 3))
    desk = (2.0, 2.0, 0.4) + rng.uniform(-0.2, 0.2, (10, 3))
    far = (6.0, -6.0, 1.0) + rng.uniform(-0.5, 0.5, (12, 3))
    pts = np.concatenate([a, desk, far])
    pred = [0] * 10 + [0] * 5 + [1] * 5 + [len(CLASSES)] * 10 + [CLASSES.index("cup")] * 2
    dist = np.full((len(pts), len(CLASSES) + 1), 0.01)
    dist[np.arange(len(pts)), pred] = 0.9
    write_semantic_map_ply(run / "semantic_map.ply", np.array([est(p) for p in pts]), dist, CLASSES)
    return run, gt_dir


def test_landmark_and_point_metrics_exact(tmp_path):
    run, gt_dir = _make(tmp_path)
    ev = evaluate_semantics_run(run, gt_dir, load_tools_config().evaluation, CLASSES)
    m = ev.landmarks
    assert ev.ate_rmse_m < 1e-6  # the run is the ground truth in another frame
    assert m.n_landmarks == 6 and m.true_positives == 4 and m.duplicates == 1
    assert m.n_objects == 4 and m.objects_found == 3  # A, B, desk, tv (C seen too rarely; lamp ignored)
    assert m.precision == pytest.approx(4 / 6) and m.recall == pytest.approx(3 / 4)
    assert m.median_error_m == pytest.approx((0.05 + 0.1) / 2, abs=1e-5)  # 0.03, 0.05, 0.1, 0.2
    assert m.per_class["chair"] == (3, 2, 2) and m.per_class["table"] == (1, 1, 1)
    p = ev.points
    assert p.n_points == 32
    assert p.accuracy == pytest.approx(25 / 32)
    assert p.iou["chair"] == pytest.approx(10 / 15) and p.iou["table"] == pytest.approx(5 / 10)
    assert p.iou["background"] == pytest.approx(10 / 12) and p.iou["cup"] == 0.0
    assert p.mean_iou == pytest.approx((10 / 15 + 0.5 + 10 / 12) / 3)
    # a tighter match distance turns the 0.2 m match into a miss
    tight = load_tools_config(overrides=["evaluation.landmark_match_distance_m=0.15"]).evaluation
    m2 = evaluate_semantics_run(run, gt_dir, tight, CLASSES).landmarks
    assert m2.true_positives == 3 and m2.duplicates == 0 and m2.precision == pytest.approx(3 / 6)


def test_the_runs_own_classes_decide_what_is_counted(tmp_path):
    """A detector with other classes (landmarks.json lists them): its lamp landmark is scored
    against the lamp, and its "desk" goes through the aliases like the ground truth's."""
    run, gt_dir = _make(tmp_path, more_classes=True)
    m = evaluate_semantics_run(run, gt_dir, load_tools_config().evaluation, CLASSES).landmarks
    assert m.n_objects == 5 and m.n_landmarks == 8  # the lamp counts now
    assert m.per_class["lamp"] == (1, 1, 1) and m.per_class["table"] == (2, 1, 1)  # the "desk" is a table: a duplicate
    assert m.duplicates == 2


def test_points_in_rotated_boxes_take_the_smallest_box(tmp_path):
    (tmp_path / "objects.json").write_text(json.dumps({"objects": [
        _obj(1, "desk", (0, 0, 0.4), (2.0, 0.4, 0.8), yaw=np.pi / 2),  # long along y after the yaw
        _obj(2, "tv", (0, 0.5, 0.7), (0.2, 0.2, 0.2)),  # inside the desk's box
    ]}))
    objs = read_objects_json(tmp_path / "objects.json", load_tools_config().evaluation.semantic_class_aliases)
    pts = np.array([[0.0, 0.9, 0.4], [0.9, 0.0, 0.4], [0.0, 0.5, 0.7], [0.0, 0.0, 0.82], [0.0, 0.0, 0.84]])
    lab = label_points(pts, objs, CLASSES, margin_m=0.03)
    bg = len(CLASSES)
    assert lab.tolist() == [CLASSES.index("table"), bg, CLASSES.index("monitor"), CLASSES.index("table"), bg]  # margin 3 cm above 0.8 m


def test_cli_eval_semantics_and_detections(tmp_path):
    run, gt_dir = _make(tmp_path)
    runner = CliRunner()
    res = runner.invoke(app, ["eval", "semantics", str(run), "--gt", str(gt_dir)])
    assert res.exit_code == 0, res.output
    assert "landmark precision" in res.output and "66.7 %" in res.output and "75.0 %" in res.output
    # detections: two ground-truth chairs in one frame, one found (0.9), one false positive (0.8):
    # precision 1 up to recall 0.5, so the 11-point AP is 6/11
    gt = {"frames": [{"stamp_s": 1.0, "boxes": [{"xyxy": [0, 0, 10, 10], "score": 1, "class": "chair"},
                                                 {"xyxy": [50, 50, 70, 80], "score": 1, "class": "chair"}]}]}
    pred = {"frames": [{"stamp_s": 1.0, "boxes": [{"xyxy": [0, 0, 10, 11], "score": 0.9, "class": "chair"},
                                                   {"xyxy": [20, 20, 30, 30], "score": 0.8, "class": "chair"}]}]}
    (tmp_path / "gt.json").write_text(json.dumps(gt))
    (tmp_path / "pred.json").write_text(json.dumps(pred))
    res = runner.invoke(app, ["eval", "detections", str(tmp_path / "pred.json"), str(tmp_path / "gt.json")])
    assert res.exit_code == 0, res.output
    assert f"{100 * 6 / 11:.2f} %" in res.output and "mAP (11point, IoU 0.5, 1 frames)" in res.output


def test_recall_counts_objects_seen_from_within_depth_range(tmp_path):
    """With the sequence's boxes.json, an object counts in recall only for the frames that box it
    with the camera within `landmark_max_gt_distance_m` of its box: the camera circles 1 m around
    the origin, inside chair A's reach; chair B, the desk and the tv stay 1.2-2 m away or more."""
    run, gt_dir = _make(tmp_path)
    stamps = 100.0 + np.arange(30) / 15
    frames = [{"index": i, "stamp_s": float(s), "boxes": [{"instance_id": iid} for iid in (1, 2, 3, 4, 6)] +
               ([{"instance_id": 5}] if i < 3 else [])} for i, s in enumerate(stamps)]
    (gt_dir / "boxes.json").write_text(json.dumps({"frames": frames}))
    far = evaluate_semantics_run(run, gt_dir, load_tools_config().evaluation, CLASSES).landmarks
    assert far.n_objects == 4 and far.objects_found == 3  # 4 m: as without boxes.json
    near_cfg = load_tools_config(overrides=["evaluation.landmark_max_gt_distance_m=1.0"]).evaluation
    near = evaluate_semantics_run(run, gt_dir, near_cfg, CLASSES).landmarks
    assert near.n_objects == 1 and near.objects_found == 1 and near.recall == 1.0  # chair A only
    assert near.true_positives == far.true_positives == 4  # what a landmark matches is unchanged
    objs = read_objects_json(gt_dir / "objects.json", near_cfg.semantic_class_aliases)
    from slam.evaluation.semantics import distance_to_box_m
    a = next(o for o in objs if o.instance_id == 1)
    assert distance_to_box_m(np.array([[1.0, 0.0, 0.45], [2.25, 0.0, 0.45], [1.0, 1.25, 1.9]]), a) == pytest.approx([0.0, 1.0, np.sqrt(2.0)])
