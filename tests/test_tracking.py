"""Median-flow box tracking and the thesis' update rule (§4.2): exact numbers on small cases,
known motions on a synthetic texture, and boxes carried over 10 real 7-Scenes frames."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from slam.config import load_config
from slam.types import Detections, TrackedBoxes
from semantics.boxes import inside_fraction_matrix, iou, iou_matrix
from semantics.tracking import BoxTracker, Track, apply_update_rule, grid_points, median_flow, without_stale_copies

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
MODEL = SHARED / "models" / "yolox-nano" / "yolox_nano.onnx"
KITCHEN = SHARED / "data" / "7scenes-redkitchen"


def _cfg(**kw):
    """The box tracker's configuration (semantics.tracking) with `kw` changed."""
    return load_config().semantics.tracking.model_copy(update=kw)


def _dets(boxes, scores, classes, stamp=0.0):
    return Detections(np.array(boxes, np.float32).reshape(-1, 4), np.array(scores, np.float32),
                      np.array(classes, np.int64), stamp)


def _track(box, cls, score, tid, window=15):
    return Track(np.array(box, np.float32), cls, score, tid, window, history=[score])


# --- update rule, exact numbers -------------------------------------------------------------


def test_matched_detection_gains_half_the_tracked_score_and_replaces_the_box():
    cfg = _cfg()
    tracks = [_track([0, 0, 100, 100], 0, 0.6, 7)]
    det = _dets([[5, 0, 105, 100]], [0.5], [0])  # IoU 95/105 = 0.905 > 0.7
    out, nid = apply_update_rule(tracks, det, cfg, next_id=8)
    assert nid == 8 and len(out) == 1
    t = out[0]
    assert t.track_id == 7 and t.detected
    assert t.score == pytest.approx(0.5 + 0.5 * 0.6)  # 0.8
    np.testing.assert_array_equal(t.box_xyxy, [5, 0, 105, 100])
    assert list(t.history) == pytest.approx([0.6, 0.8])
    assert t.avg_score == pytest.approx(0.7)


def test_unmatched_tracks_are_halved_and_new_detections_start_tracks():
    cfg = _cfg()
    tracks = [_track([0, 0, 100, 100], 0, 0.6, 0), _track([200, 200, 300, 300], 1, 0.9, 1)]
    det = _dets(
        [[30, 0, 130, 100],  # class 0, IoU 70/130 = 0.54 < 0.7: a new track
         [200, 200, 300, 300]],  # class 2 on top of the class-1 track: other class, a new track
        [0.5, 0.4], [0, 2],
    )
    out, nid = apply_update_rule(tracks, det, cfg, next_id=2)
    assert nid == 4
    by_id = {t.track_id: t for t in out}
    assert by_id[0].score == pytest.approx(0.3) and not by_id[0].detected
    assert by_id[1].score == pytest.approx(0.45) and not by_id[1].detected
    assert by_id[2].score == pytest.approx(0.5) and by_id[2].class_id == 0 and by_id[2].age == 0
    assert by_id[3].score == pytest.approx(0.4) and by_id[3].class_id == 2


def test_inside_fraction_matrix():
    f = inside_fraction_matrix([[0, 0, 10, 10], [5, 5, 5, 9]], [[5, 0, 20, 10], [0, 0, 100, 100]])
    np.testing.assert_allclose(f, [[0.5, 1.0], [0.0, 0.0]])  # a degenerate box is inside nothing


def test_stale_copies_inside_a_confirmed_box_are_left_out():
    """The case the drop:0.1 fault met on the default walk (keyframe 45): a chair track the
    detector no longer confirms, drifted inside the new detection of the same chair (IoU 0.57,
    under semantics.tracking.match_iou, so the update rule kept both)."""
    cfg = _cfg()
    tracks = [_track([54, 222, 128, 435], 0, 0.9, 25), _track([300, 100, 340, 200], 0, 0.9, 3),
              _track([10, 230, 60, 300], 2, 0.9, 4)]
    det = _dets([[0, 222, 127, 435]], [0.9], [0])
    out, _ = apply_update_rule(tracks, det, cfg, next_id=28)
    assert len(out) == 4 and {t.track_id: t.detected for t in out} == {25: False, 3: False, 4: False, 28: True}
    boxes = TrackedBoxes(0.0, tuple(t.value() for t in out))
    kept = without_stale_copies(boxes, 0.5)
    # 25 (99 % inside detection 28, same class) goes; 3 (elsewhere) and 4 (inside, other class) stay
    assert sorted(b.track_id for b in kept.boxes) == [3, 4, 28]
    assert len(without_stale_copies(boxes, 1.0)) == 4  # 25 is 73/74 inside, not wholly: kept
    # a drifted track grown round its object (the demo's keyframe 15: a monitor 93 x 118 px round
    # the new 69 x 49 px detection): the confirmed box lies inside it, so it is a copy too
    grown = TrackedBoxes(0.0, (_track([54, 182, 147, 300], 1, 0.45, 5).value(), _track([73, 187, 142, 236], 1, 1.0, 6).value()))
    grown = TrackedBoxes(0.0, (replace(grown.boxes[0], detected=False), grown.boxes[1]))
    assert [b.track_id for b in without_stale_copies(grown, 0.5).boxes] == [6]
    carried, _ = apply_update_rule(out, None, cfg, next_id=29)  # no detector run: nothing confirmed
    assert len(without_stale_copies(TrackedBoxes(0.0, tuple(t.value() for t in carried)), 0.5)) == 4


def test_iou_threshold_is_strict_and_best_overlap_wins():
    cfg = _cfg(match_iou=0.7)
    # detection [0,0,100,100]; track A IoU 0.75, track B IoU 0.9, both class 0
    a = _track([0, 0, 100, 75], 0, 0.2, 0)
    b = _track([0, 0, 100, 90], 0, 0.4, 1)
    out, _ = apply_update_rule([a, b], _dets([[0, 0, 100, 100]], [0.3], [0]), cfg, 2)
    by_id = {t.track_id: t for t in out}
    assert by_id[1].score == pytest.approx(0.3 + 0.2) and by_id[1].detected
    assert by_id[0].score == pytest.approx(0.1) and not by_id[0].detected
    # exactly 0.7 does not match ("IoU > 0.7")
    t = _track([0, 0, 100, 70], 0, 0.4, 0)
    assert iou(t.box_xyxy, [0, 0, 100, 100]) == pytest.approx(0.7)
    out, nid = apply_update_rule([t], _dets([[0, 0, 100, 100]], [0.3], [0]), cfg, 1)
    assert nid == 2 and len(out) == 2


def test_score_cap_drop_below_min_and_carry_without_detector():
    cfg = _cfg(min_score=0.05)
    out, _ = apply_update_rule([_track([0, 0, 10, 10], 0, 0.8, 0)], _dets([[0, 0, 10, 10]], [0.9], [0]), cfg, 1)
    assert out[0].score == 1.0  # 0.9 + 0.4 capped at 1
    out, _ = apply_update_rule([_track([0, 0, 10, 10], 0, 0.08, 0)], Detections.empty(0.0), cfg, 1)
    assert out == []  # 0.04 < 0.05: dropped
    t = _track([0, 0, 10, 10], 0, 0.08, 0)
    out, _ = apply_update_rule([t], None, cfg, 1)  # the detector did not run: carried unchanged
    assert out[0].score == pytest.approx(0.08) and not out[0].detected and len(out[0].history) == 2


def test_moving_average_over_w_frames():
    cfg = _cfg(window_frames=3, min_score=0.01)
    tracks, nid = apply_update_rule([], _dets([[0, 0, 10, 10]], [0.8], [0]), cfg, 0)
    avgs = [tracks[0].avg_score]
    for _ in range(3):  # never re-detected: 0.4, 0.2, 0.1
        tracks, nid = apply_update_rule(tracks, Detections.empty(0.0), cfg, nid)
        avgs.append(tracks[0].avg_score)
    np.testing.assert_allclose(avgs, [0.8, 0.6, (0.8 + 0.4 + 0.2) / 3, (0.4 + 0.2 + 0.1) / 3])
    assert tracks[0].value().avg_score == pytest.approx(0.7 / 3)
    assert tracks[0].value().score == pytest.approx(0.1)


# --- median flow on known motions ---------------------------------------------------------------


def _texture(h=240, w=320, seed=0):
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, (h // 4, w // 4), dtype=np.uint8)
    return cv2.GaussianBlur(cv2.resize(img, (w, h), interpolation=cv2.INTER_CUBIC), (5, 5), 1.0)


def test_grid_points_cover_the_box():
    p = grid_points(np.array([0, 0, 10, 20]), 2)
    np.testing.assert_allclose(p, [[2.5, 5], [7.5, 5], [2.5, 15], [7.5, 15]])


def test_median_flow_recovers_translation_and_scale():
    cfg = _cfg()
    img = _texture()
    shifted = cv2.warpAffine(img, np.float32([[1, 0, 4.0], [0, 1, -3.0]]), (320, 240), borderMode=cv2.BORDER_REFLECT)
    boxes = np.array([[100, 80, 180, 160], [40, 40, 90, 100]], np.float32)
    moved, ok = median_flow(img, shifted, boxes, cfg)
    assert ok.all()
    np.testing.assert_allclose(moved, boxes + [4, -3, 4, -3], atol=0.15)
    # zoom by 1.1 about (160, 120): the centred box grows by 1.1 and stays centred
    A = cv2.getRotationMatrix2D((160, 120), 0.0, 1.1)
    zoomed = cv2.warpAffine(img, A, (320, 240), borderMode=cv2.BORDER_REFLECT)
    moved, ok = median_flow(img, zoomed, np.array([[120, 80, 200, 160]], np.float32), cfg)
    assert ok.all()
    b = moved[0]
    np.testing.assert_allclose([b[2] - b[0], b[3] - b[1]], [88, 88], atol=0.5)  # 80 px x 1.1
    np.testing.assert_allclose([(b[0] + b[2]) / 2, (b[1] + b[3]) / 2], [160, 120], atol=1.0)
    # an unrelated image: the forward-backward check fails the track
    moved, ok = median_flow(img, _texture(seed=1), boxes, cfg)
    assert not ok.any()
    np.testing.assert_array_equal(moved, boxes)


def test_tracker_drops_lost_tracks_and_keeps_ids():
    cfg = _cfg()
    img = _texture()
    tr = BoxTracker(cfg)
    out = tr.update(img, _dets([[100, 80, 180, 160]], [0.9], [3]), 0.0)
    assert [b.track_id for b in out.boxes] == [0] and out.boxes[0].age == 0
    shifted = cv2.warpAffine(img, np.float32([[1, 0, 2.0], [0, 1, 1.0]]), (320, 240), borderMode=cv2.BORDER_REFLECT)
    out = tr.update(shifted, None, 0.1)
    b = out.boxes[0]
    assert b.track_id == 0 and b.age == 1 and not b.detected and b.score == pytest.approx(0.9)
    np.testing.assert_allclose(b.box_xyxy, [102, 81, 182, 161], atol=0.15)
    out = tr.update(_texture(seed=5), None, 0.2)
    assert len(out) == 0 and tr.last_failed == 1
    d = out.as_detections()
    assert len(d) == 0 and d.stamp_s == 0.2


# --- real frames ----------------------------------------------------------------------------------


def test_boxes_tracked_over_ten_real_frames_stay_on_their_objects():
    """Frames 200-210 and 250-260 of redkitchen (the camera pans; the cup moves ~45 px and ~30 px):
    ONNX boxes at the first frame, carried by median flow alone for 10 frames, overlap the ONNX
    detections of the last frame far better than the boxes left where they were."""
    if not MODEL.exists() or not (KITCHEN / "frame-000260.color.jpg").exists():
        pytest.skip(f"needs {MODEL} and {KITCHEN} (../shared reference data)")
    from slam.sources.images import read_rgb
    from semantics.detector import make_detector

    cfg = load_config().semantics
    det = make_detector(f"onnx:{MODEL}", cfg)
    for start, names in ((200, ("cup", "chair")), (250, ("cup", "chair"))):
        tr = BoxTracker(cfg.tracking)
        rgb = read_rgb(KITCHEN / f"frame-{start:06d}.color.jpg")
        d0 = det.detect(rgb, None, start / 30)
        tr.update(rgb, d0, start / 30)
        for i in range(start + 1, start + 11):
            rgb = read_rgb(KITCHEN / f"frame-{i:06d}.color.jpg")
            out = tr.update(rgb, None, i / 30)
        d1 = det.detect(rgb, None, (start + 10) / 30)
        for name in names:
            k = cfg.classes.index(name)
            first = d0.boxes_xyxy[d0.class_ids == k][0]  # the strongest box of that class
            track = next(b for b in out.boxes if b.class_id == k and b.age == 10)
            targets = d1.boxes_xyxy[d1.class_ids == k]
            tracked_iou = iou_matrix([track.box_xyxy], targets).max()
            static_iou = iou_matrix([first], targets).max()
            assert tracked_iou > 0.75, (start, name, track.box_xyxy, targets)
            assert tracked_iou > static_iou + 0.2, (start, name, tracked_iou, static_iou)


def test_detect_every_fifth_frame_keeps_object_tracks_and_boosts_them():
    """Frames 0-60 (looked at: the dining table, a chair behind it and the cup on it stay in view),
    ONNX every 5th frame, tracking in between: the table, chair and cup keep the track ids they
    got at frame 0, their repeated re-detections push the scores to the cap, and the moving
    average stays high; boxes detected once (a passing book or bottle) fade and are dropped."""
    if not MODEL.exists() or not (KITCHEN / "frame-000060.color.jpg").exists():
        pytest.skip(f"needs {MODEL} and {KITCHEN} (../shared reference data)")
    from slam.sources.images import read_rgb
    from semantics.detector import make_detector

    cfg = load_config(overrides=["semantics.detection.every_n_frames=5"]).semantics
    det = make_detector(f"onnx:{MODEL}", cfg)
    tr = BoxTracker(cfg.tracking)
    first = None
    for i in range(61):
        rgb = read_rgb(KITCHEN / f"frame-{i:06d}.color.jpg")
        d = det.detect(rgb, None, i / 30) if i % cfg.detection.every_n_frames == 0 else None
        out = tr.update(rgb, d, i / 30)
        if i == 0:
            first = {cfg.classes[b.class_id]: b.track_id for b in out.boxes if cfg.classes[b.class_id] in ("table", "cup")}
            first["chair"] = next(b.track_id for b in out.boxes if cfg.classes[b.class_id] == "chair")
    by_id = {b.track_id: b for b in out.boxes}
    for name in ("table", "chair", "cup"):
        b = by_id[first[name]]  # still the same track after 60 frames
        assert cfg.classes[b.class_id] == name and b.age == 60
        assert b.avg_score > 0.8, (name, b.avg_score)
    ages = sorted(b.age for b in out.boxes)
    assert len(out) <= 6 and ages[-3:] == [60, 60, 60]
    assert not {cfg.classes[b.class_id] for b in out.boxes} & {"book", "bottle"}
