"""Detectors: box geometry, the YOLOX ONNX pre/post-processing, the class map, the file detector,
the factory, and the ONNX model on real 7-Scenes frames (objects checked by eye in the JPEGs)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from slam.config import SemanticsConfig, load_config
from slam.errors import InputError
from semantics.boxes import batched_nms, box_pixel_mask, clip_boxes, iou, iou_matrix, nms
from semantics.classmap import load_class_map, read_class_names
from semantics.detector import Detector, make_detector
from semantics.file_detector import FileDetector, read_detections_json, write_detections_json
from semantics.onnx_yolox import decode, grids, letterbox

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
MODEL = SHARED / "models" / "yolox-nano" / "yolox_nano.onnx"
KITCHEN = SHARED / "data" / "7scenes-redkitchen"


def _cfg(**detection) -> SemanticsConfig:
    """The semantics configuration with `detection` keys (semantics.detection) changed."""
    sc = load_config().semantics
    return sc.model_copy(update={"detection": sc.detection.model_copy(update=detection)})


# --- boxes --------------------------------------------------------------------------------


def test_iou_exact_values():
    a = np.array([[0, 0, 10, 10]], float)
    b = np.array([[5, 0, 15, 10], [20, 20, 30, 30], [0, 0, 10, 10], [2, 2, 4, 4]], float)
    np.testing.assert_allclose(iou_matrix(a, b)[0], [50 / 150, 0.0, 1.0, 4 / 100])
    assert iou([0, 0, 0, 0], [0, 0, 0, 0]) == 0.0  # empty union


def test_nms_thesis_example_and_per_class():
    # two overlapping chair boxes 0.89 and 0.56 (thesis Fig. 3.6): IoU > 0.45 removes the 0.56 one
    boxes = np.array([[100, 100, 200, 300], [110, 105, 205, 310], [400, 100, 500, 300]], float)
    assert iou(boxes[0], boxes[1]) > 0.45
    np.testing.assert_array_equal(nms(boxes, [0.89, 0.56, 0.7], 0.45), [0, 2])
    # above the overlap the threshold keeps both
    np.testing.assert_array_equal(nms(boxes, [0.89, 0.56, 0.7], 0.95), [0, 2, 1])
    # a different class never suppresses
    np.testing.assert_array_equal(batched_nms(boxes, [0.89, 0.56, 0.7], [0, 1, 0], 0.45), [0, 2, 1])
    np.testing.assert_array_equal(batched_nms(boxes, [0.89, 0.56, 0.7], [0, 0, 0], 0.45), [0, 2])
    assert batched_nms(np.zeros((0, 4)), [], [], 0.45).shape == (0,)


def test_clip_and_pixel_mask():
    np.testing.assert_array_equal(clip_boxes([[-5, 3, 700, 500]], 640, 480), [[0, 3, 640, 480]])
    rows, cols = box_pixel_mask([1.4, 2.6, 3.6, 4.5], 10, 10)
    # pixel centres u + 0.5 in [1.4, 3.6): u = 1, 2, 3; v + 0.5 in [2.6, 4.5): v = 3
    assert (cols.start, cols.stop, rows.start, rows.stop) == (1, 4, 3, 4)


# --- configuration and class map ----------------------------------------------------------


def test_semantics_defaults_are_the_models():
    assert load_config().semantics == SemanticsConfig()
    with pytest.raises(InputError, match="semantics.tracking.window_frames"):
        load_config(overrides=["semantics.tracking.window_frames=0"])


def test_coco_class_map_covers_the_model_classes():
    classes = SemanticsConfig().classes
    cmap = load_class_map("coco_classes.yaml", classes)
    coco = read_class_names(SHARED / "models" / "yolox-nano" / "coco_classes.txt") if MODEL.exists() else list(cmap)
    assert len(coco) == 80 and list(cmap) == coco  # same names, same (output) order
    assert classes[cmap["diningtable"]] == "table"
    assert classes[cmap["tvmonitor"]] == "monitor"
    for same in ("chair", "sofa", "bed", "cup", "laptop"):
        assert classes[cmap[same]] == same
    assert cmap["person"] is None and cmap["car"] is None


def test_class_map_rejects_unknown_target(tmp_path):
    p = tmp_path / "map.yaml"
    p.write_text(yaml.safe_dump({"coco_to_project": {"chair": "throne"}}))
    with pytest.raises(InputError, match="throne"):
        load_class_map(p, ("chair",))
    with pytest.raises(InputError, match="does not exist"):
        load_class_map(tmp_path / "nope.yaml", ("chair",))


# --- YOLOX pre/post-processing ------------------------------------------------------------


def test_letterbox_layout():
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[..., 0] = 200  # red
    blob, r = letterbox(rgb, 416, 114)
    assert blob.shape == (1, 3, 416, 416) and blob.dtype == np.float32
    assert r == pytest.approx(0.65)  # 640 * 0.65 = 416, 480 * 0.65 = 312
    assert np.all(blob[0, 2, :312] == 200) and np.all(blob[0, 0, :312] == 0)  # BGR: red is channel 2
    assert np.all(blob[0, :, 312:] == 114)  # padding at the bottom


def test_grid_stride_decode_exact():
    grid, stride = grids(416)
    assert grid.shape == (52 * 52 + 26 * 26 + 13 * 13, 2)
    raw = np.zeros((len(grid), 85), np.float32)
    # one anchor on the stride-16 grid at cell (x=3, y=5): row 52*52 + 5*26 + 3
    row = 52 * 52 + 5 * 26 + 3
    raw[row, :5] = [0.5, 0.25, np.log(2.0), 0.0, 0.9]  # cx=(3.5)*16=56, cy=(5.25)*16=84, w=32, h=16
    raw[row, 5 + 56] = 0.8  # class 56 ("chair"): score 0.72
    raw[row, 5 + 41] = 0.5  # a weaker class on the same anchor is ignored
    boxes, scores, cls = decode(raw, 416, 0.5, 0.3, (640, 480))
    np.testing.assert_allclose(boxes, [[(56 - 16) / 0.5, (84 - 8) / 0.5, (56 + 16) / 0.5, (84 + 8) / 0.5]])
    np.testing.assert_allclose(scores, [0.72], rtol=1e-6)
    np.testing.assert_array_equal(cls, [56])
    # below the threshold nothing survives
    assert len(decode(raw, 416, 0.5, 0.8, (640, 480))[0]) == 0


# --- factory and file detector ------------------------------------------------------------


def test_factory_forms(tmp_path):
    cfg = SemanticsConfig()
    assert make_detector("none", cfg) is None
    assert make_detector(None, cfg) is None  # config default is none
    for bad in ("yolox:weights.pt", "yolo", "onnx:", "file"):
        with pytest.raises(InputError, match="unknown detector"):
            make_detector(bad, cfg)
    with pytest.raises(InputError, match="does not exist"):
        make_detector(f"onnx:{tmp_path / 'missing.onnx'}", cfg)
    bad_model = tmp_path / "bad.onnx"
    bad_model.write_bytes(b"not a model")
    with pytest.raises(InputError, match="cannot load"):
        make_detector(f"onnx:{bad_model}", cfg)


def _write(tmp_path, data) -> Path:
    p = tmp_path / "det.json"
    p.write_text(json.dumps(data))
    return p


def test_file_detector_matches_stamps_and_maps_classes(tmp_path):
    p = _write(tmp_path, {"frames": [
        {"stamp_s": 1.0, "boxes": [
            {"xyxy": [10, 20, 110, 220], "score": 0.9, "class": "chair"},
            {"xyxy": [0, 0, 50, 50], "score": 0.6, "class": "diningtable"},  # COCO name -> table
            {"xyxy": [5, 5, 60, 60], "score": 0.8, "class": "person"},  # mapped to null: skipped
        ]},
        {"stamp_s": 0.5, "boxes": []},
    ]})
    cfg = _cfg(file_stamp_tolerance_s=0.02)
    det = make_detector(f"file:{p}", cfg)
    assert isinstance(det, FileDetector) and isinstance(det, Detector) and len(det) == 2
    d = det.detect(None, None, 1.015)
    assert d.stamp_s == 1.015 and len(d) == 2
    np.testing.assert_array_equal(d.boxes_xyxy[0], [10, 20, 110, 220])
    assert [cfg.classes[c] for c in d.class_ids] == ["chair", "table"]
    np.testing.assert_allclose(d.scores, [0.9, 0.6])
    assert len(det.detect(None, None, 1.03)) == 0  # outside the tolerance
    assert len(det.detect(None, None, 0.5)) == 0  # a frame with no boxes
    # round trip through the writer
    out = tmp_path / "out.json"
    write_detections_json(out, [d], cfg.classes)
    back = read_detections_json(out, cfg.classes)
    np.testing.assert_allclose(back[0].boxes_xyxy, d.boxes_xyxy)
    np.testing.assert_array_equal(back[0].class_ids, d.class_ids)


@pytest.mark.parametrize(
    "frames, problem",
    [
        ([{"stamp_s": "x", "boxes": []}], "stamp_s"),
        ([{"stamp_s": 0, "boxes": [{"xyxy": [10, 10, 5, 20], "score": 0.5, "class": "cup"}]}], "x2 > x1"),
        ([{"stamp_s": 0, "boxes": [{"xyxy": [0, 0, 5, 5], "score": 1.5, "class": "cup"}]}], "score"),
        ([{"stamp_s": 0, "boxes": [{"xyxy": [0, 0, 5, 5], "score": 0.5, "class": "unicorn"}]}], "unicorn"),
        ([{"stamp_s": 0, "boxes": [{"xyxy": [0, 0, 5, 5], "score": 0.5, "class_id": 3}]}], "class_id"),
    ],
)
def test_file_detector_bad_input(tmp_path, frames, problem):
    p = _write(tmp_path, {"frames": frames})
    with pytest.raises(InputError, match=problem) as err:
        make_detector(f"file:{p}", SemanticsConfig())
    assert str(p) in str(err.value)


def test_file_detector_not_json(tmp_path):
    p = tmp_path / "det.json"
    p.write_text("{nope")
    with pytest.raises(InputError, match="JSON"):
        make_detector(f"file:{p}", SemanticsConfig())


# --- the real model on real frames --------------------------------------------------------


def _need_real():
    if not MODEL.exists() or not (KITCHEN / "frame-000250.color.jpg").exists():
        pytest.skip(f"needs {MODEL} and {KITCHEN} (../shared reference data)")


def _best(d, classes, name):
    k = classes.index(name)
    sel = np.flatnonzero(d.class_ids == k)
    return d.boxes_xyxy[sel], d.scores[sel]


def test_onnx_detects_kitchen_objects_on_real_frames():
    """Frame 0 (looked at): the dining table filling the lower right, a chair on the left, a
    chair behind the table, a white cup on the table at about (366-402, 163-201) px. Frame 250:
    the TV in the top-right corner, a cup at about (204-248, 306-360) px, the table, chairs."""
    _need_real()
    from slam.sources.images import read_depth_raw, read_rgb
    from slam.sources.base import depth_mm_to_m

    cfg = _cfg()
    det = make_detector(f"onnx:{MODEL}", cfg)
    assert det.class_names == cfg.classes
    expect = {
        0: {"cup": [366, 163, 402, 201], "table": [202, 152, 637, 479], "chair": [172, 121, 306, 364]},
        250: {"monitor": [477, 0, 640, 92], "cup": [204, 306, 248, 360], "table": [40, 306, 639, 478]},
    }
    for frame, objects in expect.items():
        rgb = read_rgb(KITCHEN / f"frame-{frame:06d}.color.jpg")
        depth = depth_mm_to_m(read_depth_raw(KITCHEN / f"frame-{frame:06d}.depth.png"))
        d = det.detect(rgb, depth, frame / 30.0)
        assert d.stamp_s == frame / 30.0
        assert d.boxes_xyxy.dtype == np.float32 and np.all(d.scores >= cfg.detection.score_threshold)
        assert np.all(d.boxes_xyxy[:, 2] <= 640) and np.all(d.boxes_xyxy[:, 0] >= 0)
        for name, box in objects.items():
            boxes, scores = _best(d, cfg.classes, name)
            assert len(boxes), f"frame {frame}: no {name}"
            assert iou_matrix(boxes, np.array([box])).max() > 0.7, (frame, name, boxes)
        # no class the kitchen does not have
        assert not {cfg.classes[c] for c in d.class_ids} & {"bed", "toilet", "sofa"}
    # a higher threshold keeps a subset
    strict = make_detector(f"onnx:{MODEL}", _cfg(score_threshold=0.7))
    d = strict.detect(read_rgb(KITCHEN / "frame-000000.color.jpg"), None, 0.0)
    assert 1 <= len(d) < 4 and np.all(d.scores >= 0.7)


# --- depth encodings (§4.1) -----------------------------------------------------------------

from semantics.encodings import (  # noqa: E402
    input_fusion_rgbd,
    jet_depth,
    normalised_grey,
    rgb_overlaid_depth,
    rgb_overlaid_jet,
)


def test_jet_depth_blue_near_red_far():
    depth = np.array([[0.0, 2.0, 4.0, 8.0, 12.0]], np.float32)
    jet = jet_depth(depth, 8.0)
    assert jet.shape == (1, 5, 3) and jet.dtype == np.uint8
    np.testing.assert_array_equal(jet[0, 0], [0, 0, 128])  # undefined / nearest: darkest blue
    np.testing.assert_array_equal(jet[0, 3], [128, 0, 0])  # max depth: darkest red
    np.testing.assert_array_equal(jet[0, 4], jet[0, 3])  # beyond max: clipped
    assert jet[0, 1, 2] > jet[0, 1, 0] and jet[0, 2, 1] > 200  # 2 m bluish, 4 m green


def test_rgb_overlaid_depth_exact():
    # grey levels 0, 255, 51, 102 -> normalised 0, 1, 0.2, 0.4 -> shifted 0.6, 1.4, 0.76, 0.92
    g = np.array([[0, 255], [51, 102]], np.uint8)
    rgb = np.repeat(g[..., None], 3, axis=2)
    np.testing.assert_allclose(normalised_grey(rgb), [[0.6, 1.4], [0.76, 0.92]])
    depth = np.array([[2.0, 0.0], [4.0, 0.0]], np.float32)  # mean of the defined depth: 3 m
    out = rgb_overlaid_depth(rgb, depth)
    np.testing.assert_allclose(out, [[2.0 * 0.6, 3.0 * 1.4 - 3.0], [4.0 * 0.76, 3.0 * 0.92 - 3.0]])
    jet = rgb_overlaid_jet(rgb, depth)
    assert jet.shape == (2, 2, 3)
    np.testing.assert_array_equal(jet[1, 0], [128, 0, 0])  # the largest value (3.04) is darkest red
    np.testing.assert_array_equal(jet[1, 1], [0, 0, 128])  # the smallest (-0.24) darkest blue
    # no defined depth at all: nothing to overlay
    assert np.all(rgb_overlaid_depth(rgb, np.zeros((2, 2))) == 0)


def test_input_fusion_rgbd_exact():
    rgb = np.array([[[10, 20, 31], [200, 0, 255]]], np.uint8)
    depth = np.array([[4.0, 0.0]])
    out = input_fusion_rgbd(rgb, depth, 8.0)
    np.testing.assert_array_equal(out, [[[10, 26, 128], [200, 128, 0]]])  # (20+31)/2 = 25.5 -> 26


def test_encodings_on_a_real_frame():
    if not (KITCHEN / "frame-000000.depth.png").exists():
        pytest.skip(f"needs {KITCHEN} (../shared reference data)")
    from slam.sources.base import depth_mm_to_m
    from slam.sources.images import read_depth_raw, read_rgb

    rgb = read_rgb(KITCHEN / "frame-000000.color.jpg")
    depth = depth_mm_to_m(read_depth_raw(KITCHEN / "frame-000000.depth.png"))
    holes = depth == 0
    assert 0 < holes.mean() < 0.5
    over = rgb_overlaid_depth(rgb, depth)
    mean = float(depth[~holes].astype(np.float64).mean())
    # defined pixels stay within [0.6, 1.4] x depth; holes carry texture within +-0.4 x mean
    ratio = over[~holes] / depth[~holes]
    assert ratio.min() >= 0.6 - 1e-9 and ratio.max() <= 1.4 + 1e-9 and ratio.std() > 0.05
    assert np.all(np.abs(over[holes]) <= 0.4 * mean + 1e-9) and over[holes].std() > 0.01
    for img in (jet_depth(depth, 8.0), rgb_overlaid_jet(rgb, depth), input_fusion_rgbd(rgb, depth, 8.0)):
        assert img.shape == (480, 640, 3) and img.dtype == np.uint8
