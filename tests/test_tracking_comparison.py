"""The tracking comparison's evaluation (slam/evaluation/tracking.py) and its benchmark script, on a
40-frame synthetic video: ground truth from boxes.json, moving averages equal to BoxTracker's own,
tracking that recovers frames the detector missed, and one short run of
benchmarks/tracking_comparison.py."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from slam.config import load_config, load_tools_config
from slam.evaluation.detections import evaluate_detections
from slam.evaluation.tracking import ground_truth_detections, moving_average_detections
from slam.sources import open_dataset
from slam.types import Detections
from semantics.tracking import BoxTracker

ROOT = Path(__file__).resolve().parents[1]
CLASSES = ("bed", "chair", "door", "lamp", "night stand", "pillow", "picture", "table", "desk", "sofa")


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    """40 consecutive frames at 320 x 240, 15 Hz (about 4 s to render)."""
    from slam.synth import write_sequence

    cfg = load_tools_config([], ["synth.seed=301", "synth.frames=40", "synth.width_px=320", "synth.height_px=240",
                           "synth.fx_px=262.5", "synth.fy_px=262.5"])  # fmt: skip
    out = tmp_path_factory.mktemp("trk") / "video"
    write_sequence(out, cfg.synth)
    return out


def _frames(video: Path):
    return list(open_dataset(video, load_config()))


def test_ground_truth_is_the_generators_boxes_of_the_given_classes(video):
    doc = json.loads((video / "boxes.json").read_text())
    gt = ground_truth_detections(video / "boxes.json", CLASSES)
    assert len(gt) == len(doc["frames"]) == 40
    for g, fr in zip(gt, doc["frames"]):
        assert g.stamp_s == pytest.approx(fr["stamp_s"])
        want = [b for b in fr["boxes"] if b["class"] in CLASSES]
        assert len(g) == len(want)
        for box, cls, b in zip(g.boxes_xyxy, g.class_ids, want):
            assert CLASSES[cls] == b["class"]
            x1, y1, x2, y2 = b["box_xyxy"]  # inclusive pixel indices -> continuous px
            np.testing.assert_allclose(box, [x1, y1, x2 + 1, y2 + 1])
    n_all = sum(len(g) for g in gt)
    big = ground_truth_detections(video / "boxes.json", CLASSES, min_side_px=30.0)
    n_big = sum(len(g) for g in big)
    assert 0 < n_big < n_all
    for g in big:
        assert np.all(g.boxes_xyxy[:, 2] - g.boxes_xyxy[:, 0] >= 30.0)
        assert np.all(g.boxes_xyxy[:, 3] - g.boxes_xyxy[:, 1] >= 30.0)


def _noisy_detections(gt: list[Detections], seed: int, keep_prob: float) -> list[Detections]:
    """The ground-truth boxes moved by a few px, with random scores, each kept with keep_prob."""
    rng = np.random.default_rng(seed)
    out = []
    for g in gt:
        keep = rng.random(len(g)) < keep_prob
        boxes = g.boxes_xyxy[keep] + rng.normal(0, 1.5, (int(keep.sum()), 4)).astype(np.float32)
        out.append(Detections(boxes.astype(np.float32), rng.uniform(0.2, 0.9, int(keep.sum())).astype(np.float32),
                              g.class_ids[keep], g.stamp_s))  # fmt: skip
    return out


def test_moving_average_from_one_run_equals_box_tracker_with_that_window(video):
    frames = _frames(video)
    gt = ground_truth_detections(video / "boxes.json", CLASSES, min_side_px=12.0)
    dets = _noisy_detections(gt, seed=1, keep_prob=0.8)
    sc = load_config().semantics
    runs = {}
    for w in (1, 5):
        tracker = BoxTracker(sc.tracking.model_copy(update={"window_frames": w}))
        runs[w] = [tracker.update(f.rgb, d, f.stamp_s) for f, d in zip(frames, dets)]
    # the window does not change what is tracked
    assert [[b.track_id for b in t.boxes] for t in runs[1]] == [[b.track_id for b in t.boxes] for t in runs[5]]
    w1 = moving_average_detections(runs[1], 1)
    w5 = moving_average_detections(runs[1], 5)
    differs = 0
    for a1, a5, t1, t5 in zip(w1, w5, runs[1], runs[5]):
        np.testing.assert_allclose(a1.scores, [b.score for b in t1.boxes], atol=1e-6)
        np.testing.assert_allclose(a5.scores, [b.avg_score for b in t5.boxes], atol=1e-6)
        np.testing.assert_array_equal(a5.boxes_xyxy, np.array([b.box_xyxy for b in t5.boxes]).reshape(-1, 4))
        differs += int(np.sum(np.abs(a5.scores - a1.scores) > 1e-3))
    assert max(b.age for t in runs[1] for b in t.boxes) >= 10  # tracks outlive the window
    assert differs > 20  # the average is not the raw score
    with pytest.raises(ValueError):
        moving_average_detections(runs[1], 0)


def test_tracking_recovers_boxes_on_frames_the_detector_missed(video):
    frames = _frames(video)
    gt = ground_truth_detections(video / "boxes.json", CLASSES, min_side_px=12.0)
    sc = load_config().semantics
    perfect = [Detections(g.boxes_xyxy, np.full(len(g), 0.8, np.float32), g.class_ids, g.stamp_s) for g in gt]
    assert evaluate_detections(perfect, gt, CLASSES).mAP == pytest.approx(1.0)
    # the detector finds nothing on every other frame
    gappy = [d if k % 2 == 0 else Detections.empty(d.stamp_s) for k, d in enumerate(perfect)]
    no_tracking = evaluate_detections(gappy, gt, CLASSES)
    tracker = BoxTracker(sc.tracking.model_copy(update={"window_frames": 1}))
    tracked = [tracker.update(f.rgb, d, f.stamp_s) for f, d in zip(frames, gappy)]
    with_tracking = evaluate_detections(moving_average_detections(tracked, 1), gt, CLASSES)
    assert no_tracking.mAP < 0.6  # recall stops at one half: 6 of the 11 recall points
    assert with_tracking.mAP > no_tracking.mAP + 0.25
    assert with_tracking.mAP > 0.9


def test_benchmark_script_runs_and_checks_its_moving_average(video, tmp_path):
    out = tmp_path / "r.json"
    md = tmp_path / "r.md"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "tracking_comparison.py"), "--video", str(video), "--frames", "25",
         "--nms-before", "0.3,0.05", "--windows", "5,15", "--min-gt-px", "12", "--json", str(out), "--markdown", str(md)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    doc = json.loads(out.read_text())
    assert doc["frames"] == 25 and doc["ground_truth_boxes"] > 50
    rows = doc["results"]
    assert [r["nms_before"] for r in rows] == [0.3, 0.05]
    assert rows[0]["checked_window"] == 15
    for r in rows:
        assert set(r["mAP"]) == {"no tracking", "MF", "MF + NMS after", "W=5", "W=15"}
        assert all(0.0 <= v <= 1.0 for v in r["mAP"].values())
        assert r["ms_track"]["MF"]["median"] > 0
    text = md.read_text()
    assert "Table 5.6" in text and "Table 5.7" in text and "Table 5.8" in text
