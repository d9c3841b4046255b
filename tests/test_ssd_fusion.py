"""The SSD fusions of §4.1.2: detection level as one NMS over both networks' candidates, class-specific
decision level with learned per-class weights (their JSON file), and the thesis-mapping preset."""

from __future__ import annotations

import json

import numpy as np
import pytest

from slam.config import CONFIG_DIR, config_file, load_config
from slam.errors import InputError
from semantics.detector import make_detector
from semantics.fusion_weights import (
    FusionWeights,
    choose_class_weights,
    default_path,
    file_sha256,
    load_fusion_weights,
    save_fusion_weights,
)
from semantics.ssd import (
    WEIGHTS_DIR,
    FusedSsdDetector,
    PostProcess,
    candidates_from_outputs,
    detections_from_outputs,
    fuse_decision,
    fuse_detections,
    nms_detections,
)
from slam.learn_fusion import learn_fusion_weights
from tests.conftest import run_slam, small_synth_config

RGB, DEPTH, OVERLAY = (WEIGHTS_DIR / f"ssd_{e}.pt" for e in ("rgb", "depth_jet", "depth_overlay"))
needs_weights = pytest.mark.skipif(not (RGB.exists() and DEPTH.exists() and OVERLAY.exists()), reason="shipped SSD weights missing")


def _dets(boxes, scores):
    return np.array(boxes, np.float32), np.array(scores, np.float32), np.zeros(len(scores), np.int64)


def test_single_nms_keeps_a_box_that_nms_per_network_first_loses():
    # a1 overlaps a2 (IoU 0.54) and b1 (IoU 0.54); a2 and b1 overlap little (IoU 0.25)
    a = _dets([[0, 0, 10, 10], [3, 0, 13, 10]], [0.8, 0.7])
    b = _dets([[-3, 0, 7, 10]], [0.9])
    _, pooled, _ = fuse_detections(a, b, nms_iou=0.45, max_detections=100)
    np.testing.assert_allclose(pooled, [0.9, 0.7])  # b1 removes a1, so a2 survives
    per_network = [nms_detections(*d, 0.45, 100) for d in (a, b)]
    _, two_stage, _ = fuse_detections(*per_network, nms_iou=0.45, max_detections=100)
    np.testing.assert_allclose(two_stage, [0.9])  # a1 removed a2 inside A before b1 removed a1


def test_candidates_then_nms_are_detections():
    probs = np.array([[0.1, 0.9, 0.0], [0.3, 0.7, 0.0], [0.5, 0.1, 0.4]])
    defaults = np.array([[0.25, 0.25, 0.2, 0.2], [0.27, 0.25, 0.2, 0.2], [0.75, 0.75, 0.2, 0.4]])
    post = PostProcess(0.3, 0.45, 200, 100)
    b, s, c = candidates_from_outputs(np.zeros((3, 4)), probs, defaults, post, (200, 100))
    assert len(s) == 3  # every (box, class) above 0.3, no NMS yet
    d = detections_from_outputs(np.zeros((3, 4)), probs, defaults, post, (200, 100))
    for x, y in zip(nms_detections(b, s, c, 0.45, 100), d):
        np.testing.assert_allclose(x, y)


def test_class_specific_decision_fusion_exact():
    loc_a, loc_b = np.array([[1.0, 0.0, 0.0, 0.0]]), np.array([[-1.0, 0.0, 0.0, 0.0]])
    p_a, p_b = np.array([[0.2, 0.7, 0.1]]), np.array([[0.4, 0.1, 0.5]])
    loc, p = fuse_decision(loc_a, p_a, loc_b, p_b, np.array([1.0, 0.25]))
    assert loc.shape == (1, 2, 4)
    np.testing.assert_allclose(loc[0, 0], [1, 0, 0, 0])  # class 0: network a alone
    np.testing.assert_allclose(loc[0, 1], [-0.5, 0, 0, 0])  # class 1: 0.25 a + 0.75 b
    np.testing.assert_allclose(p, [[0.2 * 0.625 + 0.4 * 0.375, 0.7, 0.25 * 0.1 + 0.75 * 0.5]], rtol=1e-6)
    # each class's box is decoded from its own offsets
    defaults = np.array([[0.5, 0.5, 0.2, 0.2]])
    b, s, c = detections_from_outputs(loc, p, defaults, PostProcess(0.3, 0.45, 200, 100), (100, 100))
    np.testing.assert_array_equal(c, [0, 1])
    np.testing.assert_allclose(b[0], [42, 40, 62, 60], atol=1e-4)
    np.testing.assert_allclose(b[1], [39, 40, 59, 60], atol=1e-4)
    with pytest.raises(ValueError):
        fuse_decision(loc_a, p_a, loc_b, p_b, np.array([0.5, 0.5, 0.5]))


def test_choose_class_weights_best_ap_ties_near_half_and_missing_classes():
    ap = {0.0: {"a": 0.2, "b": 0.5, "c": float("nan")}, 0.5: {"a": 0.4, "b": 0.5, "c": float("nan")}, 1.0: {"a": 0.6, "b": 0.3, "c": float("nan")}}
    assert choose_class_weights(ap, ["a", "b", "c"]) == (1.0, 0.5, 0.5)


@needs_weights
def test_fusion_weights_file_round_trip_and_use(tmp_path):
    names = make_detector(f"ssd:{RGB}", load_config().semantics).class_names
    w = tuple(round(0.1 * (i % 11), 1) for i in range(len(names)))
    fw = FusionWeights((RGB.name, DEPTH.name), (file_sha256(RGB), file_sha256(DEPTH)), names, w, ("v1",), {"mAP_learned": 0.5})
    path = tmp_path / "w.fusion.json"
    save_fusion_weights(path, fw)
    assert load_fusion_weights(path) == fw
    cfg = load_config(overrides=["semantics.fusion.level=decision", f"semantics.fusion.decision_class_weights={path}"]).semantics
    det = make_detector(f"ssd:{RGB},{DEPTH}", cfg)
    np.testing.assert_allclose(det.weight_a, w)
    assert det.name.startswith("decision-learned")
    off = make_detector(f"ssd:{RGB},{DEPTH}", load_config(overrides=["semantics.fusion.level=decision", "semantics.fusion.decision_class_weights=none"]).semantics)
    assert off.weight_a == 0.5 and off.class_weights_path is None
    # the same file under the auto name beside copies of the weights is found
    for p in (RGB, DEPTH):
        (tmp_path / p.name).write_bytes(p.read_bytes())
    save_fusion_weights(default_path(tmp_path / RGB.name, tmp_path / DEPTH.name), fw)
    auto = FusedSsdDetector(tmp_path / RGB.name, tmp_path / DEPTH.name, load_config(overrides=["semantics.fusion.level=decision"]).semantics)
    np.testing.assert_allclose(auto.weight_a, w)


@needs_weights
def test_foreign_fusion_weights_are_refused(tmp_path):
    names = make_detector(f"ssd:{RGB}", load_config().semantics).class_names
    fw = FusionWeights((RGB.name, OVERLAY.name), (file_sha256(RGB), file_sha256(OVERLAY)), names, (0.5,) * len(names))
    other_pair = tmp_path / "other.json"
    save_fusion_weights(other_pair, fw)
    not_json = tmp_path / "weights.json"
    not_json.write_bytes(RGB.read_bytes())
    other_format = tmp_path / "fmt.json"
    other_format.write_text(json.dumps({**json.loads(fw.to_json()), "format": "something-else"}))
    short = tmp_path / "short.json"
    short.write_text(json.dumps({**json.loads(fw.to_json()), "weight_a": [0.5]}))
    for path, words in ((other_pair, "other networks"), (not_json, "not a readable JSON file"), (other_format, "format"), (short, "one weight per class")):
        cfg = load_config(overrides=["semantics.fusion.level=decision", f"semantics.fusion.decision_class_weights={path}"]).semantics
        with pytest.raises(InputError, match=words):
            make_detector(f"ssd:{RGB},{DEPTH}", cfg)
    res = run_slam("learn-fusion", "--a", "rgb", "--b", "depth_jet", "--data", str(tmp_path / "missing"))
    assert res.returncode == 2 and "labelled folder does not exist" in res.stderr


@needs_weights
def test_learned_weights_are_at_least_as_good_on_their_frames(tmp_path):
    from slam.synth import write_sequence

    seq = tmp_path / "seq"
    write_sequence(seq, small_synth_config(seed=77, frames=10))
    fw = learn_fusion_weights("rgb", "depth_jet", [seq], load_config())
    assert fw.sha256 == (file_sha256(RGB), file_sha256(DEPTH)) and len(fw.weight_a) == len(fw.class_names)
    assert all(w in [round(0.1 * i, 1) for i in range(11)] for w in fw.weight_a)
    assert fw.validation["mAP_learned"] >= fw.validation["mAP_fixed_0.5"] - 1e-6


@needs_weights
def test_detection_fusion_pools_candidates_into_one_nms(tmp_path):
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (120, 160, 3), np.uint8)
    depth = rng.uniform(0.5, 4.0, (120, 160)).astype(np.float32)
    cfg = load_config(overrides=["semantics.detection.score_threshold=0.05"]).semantics
    det = make_detector(f"ssd:{RGB},{DEPTH}", cfg)
    got = det.detect(rgb, depth, 0.0)
    post = PostProcess.from_config(cfg)
    cands = [candidates_from_outputs(*n.outputs(rgb, depth), n.defaults, post, (160, 120)) for n in (det.a, det.b)]
    want = fuse_detections(*cands, cfg.detection.nms_iou, cfg.network.max_detections)
    np.testing.assert_allclose(got.scores, want[1], rtol=1e-6)
    np.testing.assert_allclose(got.boxes_xyxy, want[0], atol=1e-3)


def test_thesis_mapping_preset_loads_by_name_and_path():
    assert config_file("thesis-mapping") == CONFIG_DIR / "thesis-mapping.yaml"
    for name in ("thesis-mapping", "thesis-mapping.yaml", str(CONFIG_DIR / "thesis-mapping.yaml")):
        cfg = load_config([name])
        assert cfg.semantics.detector == "ssd:rgb,depth_jet" and cfg.semantics.fusion.level == "detection"
        assert cfg.semantics.detection.every_n_frames >= 100000 and cfg.semantic_stage.detect_on_keyframes
        assert cfg.semantics.labels.mode == "boxes" != load_config().semantics.labels.mode  # the thesis' box rule
    if RGB.exists() and DEPTH.exists():
        det = make_detector(None, cfg.semantics)
        assert isinstance(det, FusedSsdDetector) and det.mode == "detection"
