"""The SSD family (semantics/ssd.py, semantics/ssd_train.py), labelled folders and `slam train-detector`."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import numpy as np
import pytest
import torch

from slam.config import load_config, load_tools_config
from slam.errors import InputError
from semantics.boxes import iou_matrix
from semantics.detector import make_detector
from semantics.ssd import (
    ENCODINGS,
    WEIGHTS_DIR,
    WEIGHTS_FORMAT,
    FusedSsdDetector,
    PostProcess,
    SsdArch,
    SsdDetector,
    SsdMeta,
    SsdNet,
    cxcywh_to_xyxy,
    decode_offsets,
    default_boxes,
    detections_from_outputs,
    encode_input,
    encode_offsets,
    fuse_decision,
    fuse_detections,
    load_weights,
    save_weights,
    to_tensor,
    xyxy_to_cxcywh,
)
from semantics.ssd_train import MIN_NEGATIVES, Augment, augment, match_defaults, multibox_loss, train_ssd
from tests.conftest import boxes_found, run_slam, small_synth_config

SMALL = ["training.ssd_input_width_px=128", "training.ssd_input_height_px=96", "training.ssd_batch_size=4",
         "training.warmup_iterations=5", "training.threads=1"]  # fmt: skip


# --------------------------------------------------------------------------- default boxes, offsets


@pytest.mark.parametrize("hw", [(240, 320), (97, 131)])
def test_default_boxes_match_the_network_outputs(hw):
    arch = SsdArch(input_width_px=hw[1], input_height_px=hw[0], num_classes=3)
    net = SsdNet(arch).eval()
    with torch.no_grad():
        loc, logits = net(torch.zeros(1, 3, *hw))
    d = default_boxes(arch)
    assert loc.shape == (1, len(d), 4) and logits.shape == (1, len(d), 4)
    if hw == (240, 320):
        assert arch.feature_map_sizes() == [(30, 40), (15, 20), (8, 10), (4, 5), (2, 3)]
        assert len(d) == 30 * 40 * 4 + (15 * 20 + 8 * 10 + 4 * 5 + 2 * 3) * 6 == 7236


def test_default_box_values():
    arch = SsdArch(320, 240, 16)  # scale 0.07 of the shorter side on the stride-8 map
    d = default_boxes(arch)
    np.testing.assert_allclose(d[0], [0.5 / 40, 0.5 / 30, 0.07 * 240 / 320, 0.07], rtol=1e-6)
    np.testing.assert_allclose(d[1, 2:], [math.sqrt(0.07 * 0.15) * 240 / 320, math.sqrt(0.07 * 0.15)], rtol=1e-6)
    q = math.sqrt(2.0)  # ratio 2: wider, then taller
    np.testing.assert_allclose(d[2, 2:], [0.07 * 240 * q / 320, 0.07 / q], rtol=1e-6)
    np.testing.assert_allclose(d[3, 2:], [0.07 * 240 / q / 320, 0.07 * q], rtol=1e-6)
    np.testing.assert_allclose(d[4, :2], [1.5 / 40, 0.5 / 30], rtol=1e-6)  # next cell to the right
    first16 = 30 * 40 * 4  # first box of the stride-16 map
    np.testing.assert_allclose(d[first16], [0.5 / 20, 0.5 / 15, 0.15 * 240 / 320, 0.15], rtol=1e-6)


def test_offsets_round_trip():
    rng = np.random.default_rng(3)
    defaults = default_boxes(SsdArch(320, 240, 16))[rng.choice(7236, 50, replace=False)]
    gt = np.column_stack([rng.uniform(0.1, 0.9, (50, 2)), rng.uniform(0.02, 0.8, (50, 2))])
    np.testing.assert_allclose(decode_offsets(encode_offsets(gt, defaults), defaults), gt, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(encode_offsets(defaults, defaults), 0.0, atol=1e-6)
    # a box shifted by half the default's width and twice as high: (0.5 / 0.1, 0, 0, log 2 / 0.2)
    g = defaults[:1].copy()
    g[0, 0] += 0.5 * g[0, 2]
    g[0, 3] *= 2.0
    np.testing.assert_allclose(encode_offsets(g, defaults[:1])[0], [5.0, 0.0, 0.0, math.log(2) / 0.2], rtol=1e-5, atol=1e-5)
    xyxy = np.array([[10.0, 20.0, 50.0, 100.0]])
    np.testing.assert_allclose(xyxy_to_cxcywh(xyxy), [[30.0, 60.0, 40.0, 80.0]])
    np.testing.assert_allclose(cxcywh_to_xyxy(xyxy_to_cxcywh(xyxy)), xyxy)


def test_matching_positives_and_best_default_rule():
    d = default_boxes(SsdArch(320, 240, 16))
    k = 5000  # a stride-16 default box
    gt = cxcywh_to_xyxy(d[k : k + 1].astype(np.float64))
    offsets, labels = match_defaults(gt, np.array([2]), d, 0.5)
    assert labels[k] == 3  # class 2 -> label 3 (0 is background)
    np.testing.assert_allclose(offsets[k], 0.0, atol=1e-5)
    ious = iou_matrix(gt, cxcywh_to_xyxy(d))[0]
    np.testing.assert_array_equal(labels > 0, ious >= 0.5)
    assert np.all(offsets[labels == 0] == 0)
    # a box too small for any default box at IoU 0.5 still gets its best default box
    tiny = np.array([[0.500, 0.500, 0.505, 0.507]])
    _, labels = match_defaults(tiny, np.array([0]), d, 0.5)
    best = int(np.argmax(iou_matrix(tiny, cxcywh_to_xyxy(d))[0]))
    assert np.flatnonzero(labels).tolist() == [best] and labels[best] == 1
    _, labels = match_defaults(np.zeros((0, 4)), np.zeros(0, np.int64), d, 0.5)
    assert not labels.any()


def test_multibox_loss_exact_with_hard_negatives():
    A = 40
    logits = torch.zeros(1, A, 2)
    v = torch.linspace(-3.0, 3.0, A - 1)  # negatives: background logit 0, object logit v -> CE = log(1 + e^v)
    logits[0, 1:, 1] = v
    labels = torch.zeros(1, A, dtype=torch.long)
    labels[0, 0] = 1  # one positive with logits (0, 0): CE = log 2
    pred = torch.zeros(1, A, 4)
    target = torch.zeros(1, A, 4)
    target[0, 0] = torch.tensor([1.0, 0.0, 0.0, 0.5])  # smooth L1: 0.5 + 0 + 0 + 0.125
    box, cls = multibox_loss(pred, logits, target, labels, neg_pos_ratio=3.0)
    assert float(box) == pytest.approx(0.625)
    n_neg = max(3, MIN_NEGATIVES)  # the hardest negatives are the largest v
    hardest = np.sort(np.log1p(np.exp(v.numpy().astype(np.float64))))[::-1][:n_neg]
    assert float(cls) == pytest.approx(math.log(2) + hardest.sum(), rel=1e-5)
    # with 10 positives, 30 negatives: ratio 3 beats the minimum
    labels[0, :10] = 1
    _, cls10 = multibox_loss(pred, logits, target, labels, neg_pos_ratio=3.0)
    ce_pos = np.log1p(np.exp(-np.concatenate([[0.0], v.numpy()[:9]])))  # CE of label 1 with logits (0, v)
    ce_neg = np.sort(np.log1p(np.exp(v.numpy()[9:].astype(np.float64))))[::-1][:30]
    assert float(cls10) == pytest.approx((ce_pos.sum() + ce_neg.sum()) / 10, rel=1e-5)


# --------------------------------------------------------------------------- post-processing and fusions


def _defaults_px() -> np.ndarray:
    return np.array([[0.25, 0.25, 0.2, 0.2], [0.27, 0.25, 0.2, 0.2], [0.75, 0.75, 0.2, 0.4]])


def test_detections_from_outputs_decodes_thresholds_and_suppresses():
    probs = np.array([[0.1, 0.9, 0.0], [0.3, 0.7, 0.0], [0.5, 0.1, 0.4]])  # background first
    offsets = np.zeros((3, 4))
    post = PostProcess(score_threshold=0.3, nms_iou=0.45, top_k=200, max_detections=100)
    b, s, c = detections_from_outputs(offsets, probs, _defaults_px(), post, (200, 100))
    # box 1 overlaps box 0 (IoU 36/44 > 0.45) in the same class and is suppressed
    np.testing.assert_allclose(s, [0.9, 0.4], rtol=1e-6)
    np.testing.assert_array_equal(c, [0, 1])
    np.testing.assert_allclose(b, [[30, 15, 70, 35], [130, 55, 170, 95]], atol=1e-4)
    b, s, c = detections_from_outputs(offsets, probs, _defaults_px(), PostProcess(0.3, 0.9, 200, 100), (200, 100))
    np.testing.assert_allclose(s, [0.9, 0.7, 0.4], rtol=1e-6)
    b, s, c = detections_from_outputs(offsets, probs, _defaults_px(), PostProcess(0.3, 0.9, 1, 100), (200, 100))
    np.testing.assert_allclose(s, [0.9, 0.4], rtol=1e-6)  # top_k 1 per class
    assert len(detections_from_outputs(offsets, probs, _defaults_px(), PostProcess(0.95, 0.45, 200, 100), (200, 100))[1]) == 0


def test_decision_level_fusion_exact():
    loc_a = np.array([[1.0, 2.0, 3.0, 4.0]])
    loc_b = np.array([[3.0, 2.0, 1.0, 0.0]])
    p_a = np.array([[0.8, 0.2]])
    p_b = np.array([[0.4, 0.6]])
    loc, p = fuse_decision(loc_a, p_a, loc_b, p_b, 0.25)
    np.testing.assert_allclose(loc, [[2.5, 2.0, 1.5, 1.0]])
    np.testing.assert_allclose(p, [[0.5, 0.5]])
    # network a alone (0.2) is below a 0.3 threshold, the equal-weight fusion (0.4) is above it
    defaults = np.array([[0.5, 0.5, 0.2, 0.2]])
    post = PostProcess(0.3, 0.45, 200, 100)
    zero = np.zeros((1, 4))
    assert len(detections_from_outputs(zero, p_a, defaults, post, (100, 100))[1]) == 0
    _, s, _ = detections_from_outputs(*fuse_decision(zero, p_a, zero, p_b, 0.5), defaults, post, (100, 100))
    np.testing.assert_allclose(s, [0.4])
    # offsets averaged: a says +1 (centre moves 0.1 * w), b says -1 -> the default box itself
    one = np.array([[1.0, 0.0, 0.0, 0.0]])
    b, _, _ = detections_from_outputs(*fuse_decision(one, p_b, -one, p_b, 0.5), defaults, post, (100, 100))
    np.testing.assert_allclose(b, [[40, 40, 60, 60]], atol=1e-4)
    with pytest.raises(ValueError):
        fuse_decision(loc_a, p_a, np.zeros((2, 4)), np.zeros((2, 2)), 0.5)


def test_detection_level_fusion_exact():
    a = (np.array([[0, 0, 10, 10], [20, 20, 30, 30]], np.float32), np.array([0.9, 0.5], np.float32), np.array([0, 1]))
    b = (np.array([[1, 0, 11, 10], [50, 50, 60, 60], [0, 0, 10, 10]], np.float32), np.array([0.8, 0.7, 0.6], np.float32), np.array([0, 1, 1]))
    boxes, scores, cls = fuse_detections(a, b, nms_iou=0.45, max_detections=100)
    # b's first box overlaps a's first (IoU 90/110) in class 0 and goes; class 1 boxes do not overlap
    np.testing.assert_allclose(scores, [0.9, 0.7, 0.6, 0.5])
    np.testing.assert_array_equal(cls, [0, 1, 1, 1])
    np.testing.assert_allclose(boxes[0], [0, 0, 10, 10])
    np.testing.assert_allclose(boxes[1], [50, 50, 60, 60])
    boxes, scores, cls = fuse_detections(a, b, nms_iou=0.95, max_detections=2)
    np.testing.assert_allclose(scores, [0.9, 0.8])
    empty = (np.zeros((0, 4)), np.zeros(0), np.zeros(0, np.int64))
    assert len(fuse_detections(empty, empty, 0.45, 10)[1]) == 0


def test_encodings_are_the_semantics_encodings():
    from semantics.encodings import input_fusion_rgbd, jet_depth, rgb_overlaid_jet

    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (24, 32, 3), dtype=np.uint8)
    depth = rng.uniform(0.5, 4.0, (24, 32)).astype(np.float32)
    depth[:4] = 0
    np.testing.assert_array_equal(encode_input(rgb, depth, "rgb"), rgb)
    np.testing.assert_array_equal(encode_input(rgb, depth, "depth_jet", 8.0), jet_depth(depth, 8.0))
    np.testing.assert_array_equal(encode_input(rgb, depth, "depth_overlay", 8.0, 0.6, 1.4), rgb_overlaid_jet(rgb, depth, 0.6, 1.4))
    np.testing.assert_array_equal(encode_input(rgb, depth, "rgbd_input_fusion", 8.0), input_fusion_rgbd(rgb, depth, 8.0))
    with pytest.raises(ValueError):
        encode_input(rgb, depth, "thermal")
    x = to_tensor(rgb[None])
    assert x.shape == (1, 3, 24, 32) and float(x[0, 0, 0, 0]) == pytest.approx((rgb[0, 0, 0] - 127.5) / 64.0)


def test_augment_keeps_boxes_on_their_objects():
    img = np.zeros((96, 128, 3), np.uint8)
    img[20:50, 30:70] = (255, 0, 0)
    boxes = np.array([[30.0, 20.0, 70.0, 50.0]])
    rng = np.random.default_rng(1)
    for _ in range(20):
        out, b, c = augment(img, boxes, np.array([4]), "rgb", Augment(crop_prob=0.7, crop_min_scale=0.5, flip_prob=0.5), rng)
        assert out.shape == img.shape and c.tolist() == [4] and len(b) == 1
        x1, y1, x2, y2 = np.round(b[0]).astype(int)
        inside = out[y1 + 2 : y2 - 2, x1 + 2 : x2 - 2, 0]
        assert inside.size and inside.min() > 200  # the red object is still inside its box


# --------------------------------------------------------------------------- training


@dataclass
class _Frame:
    rgb: np.ndarray
    depth_m: np.ndarray
    boxes_xyxy: np.ndarray
    class_ids: np.ndarray


def _rectangle_frames(n: int, seed: int) -> list[_Frame]:
    """Frames of a grey noisy wall at 3 m with a red square (class 0) and a blue tall bar (class 1) at 1 m."""
    rng = np.random.default_rng(seed)
    frames = []
    for _ in range(n):
        rgb = rng.integers(90, 140, (96, 128, 3)).astype(np.uint8)
        depth = np.full((96, 128), 3.0, np.float32)
        boxes, ids = [], []
        for cls, (w, h, colour) in enumerate([(24, 24, (220, 30, 30)), (12, 40, (30, 30, 220))]):
            x, y = int(rng.integers(0, 128 - w)), int(rng.integers(0, 96 - h))
            rgb[y : y + h, x : x + w] = colour
            depth[y : y + h, x : x + w] = 1.0
            boxes.append([x, y, x + w, y + h])
            ids.append(cls)
        frames.append(_Frame(rgb, depth, np.array(boxes, np.float32), np.array(ids)))
    return frames


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny SSD-RGB trained for 120 iterations on rectangles (a few seconds)."""
    cfg = load_tools_config([], SMALL + ["training.ssd_lr=0.01"]).training
    out = tmp_path_factory.mktemp("ssd") / "tiny_rgb.pt"
    result = train_ssd(_rectangle_frames(24, 0), ("square", "bar"), "rgb", cfg, epochs=20, seed=0, out=out)
    return result, out


def test_training_loss_falls(trained):
    result, out = trained
    losses = np.array(result.losses)
    assert len(losses) == result.iterations == 120 and result.epochs_done == 20
    assert losses[-6:].mean() < 0.4 * losses[:6].mean()
    assert out.exists() and result.meta.training["iterations"] == 120


def test_training_is_deterministic_for_a_seed():
    cfg = load_tools_config([], SMALL).training
    frames = _rectangle_frames(8, 1)
    runs = [train_ssd(frames, ("square", "bar"), "depth_overlay", cfg, epochs=2, seed=s).losses for s in (7, 7, 8)]
    assert len(runs[0]) == 4
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


def test_training_time_limit_saves_what_it_has(tmp_path):
    cfg = load_tools_config([], SMALL).training
    out = tmp_path / "limited.pt"
    r = train_ssd(_rectangle_frames(8, 2), ("square", "bar"), "rgbd_input_fusion", cfg, epochs=1000, seed=0,
                  max_minutes=0.02, out=out)  # fmt: skip
    assert r.stopped_by_time and 0 < r.iterations < 2000 and r.seconds < 10
    _, meta = load_weights(out)
    assert meta.training["stopped_by_time"] and meta.training["iterations"] == r.iterations


def test_trained_weights_detect_and_round_trip(trained):
    result, out = trained
    model, meta = load_weights(out)
    assert meta.class_names == ("square", "bar") and meta.encoding == "rgb" and meta.arch.input_width_px == 128
    for k, v in result.model.state_dict().items():
        assert torch.equal(v, model.state_dict()[k])
    cfg = load_config([], ["semantics.detection.score_threshold=0.2"]).semantics
    det = make_detector(f"ssd:{out}", cfg)
    assert isinstance(det, SsdDetector) and det.class_names == ("square", "bar")
    hits = 0
    test_frames = _rectangle_frames(10, 99)
    for f in test_frames:
        # the detector takes any frame size: here twice the network's input
        big_rgb = np.repeat(np.repeat(f.rgb, 2, axis=0), 2, axis=1)
        big_depth = np.repeat(np.repeat(f.depth_m, 2, axis=0), 2, axis=1)
        d = det.detect(big_rgb, big_depth, 5.0)
        assert d.boxes_xyxy.dtype == np.float32 and d.stamp_s == 5.0
        for box, cls in zip(f.boxes_xyxy * 2, f.class_ids):
            same = d.boxes_xyxy[d.class_ids == cls]
            hits += bool(len(same) and iou_matrix(box[None], same).max() >= 0.5)
    assert hits >= 5  # of 20 objects, after 120 iterations of training (9 on the reference machine)
    for mode in ("detection", "decision"):
        cfg2 = load_config([], ["semantics.detection.score_threshold=0.2", f"semantics.fusion.level={mode}"]).semantics
        fused = make_detector(f"ssd:{out},{out}", cfg2)
        assert isinstance(fused, FusedSsdDetector)
        f = test_frames[0]
        one, two = det.detect(f.rgb, f.depth_m, 0.0), fused.detect(f.rgb, f.depth_m, 0.0)
        # a network fused with itself finds what it finds alone
        np.testing.assert_allclose(np.sort(two.scores), np.sort(one.scores), rtol=1e-5)


def test_weights_files_refuse_code_and_junk(tmp_path, trained):
    _, good = trained
    marker = tmp_path / "code_ran"

    class Evil:
        def __reduce__(self):
            return (os.mkdir, (str(marker),))

    evil = tmp_path / "evil.pt"
    torch.save({"format": WEIGHTS_FORMAT, "version": 1, "meta": "{}", "state_dict": {}, "x": Evil()}, evil)
    with pytest.raises(InputError, match="refused"):
        load_weights(evil)
    assert not marker.exists()
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a weights file at all")
    with pytest.raises(InputError, match="refused"):
        load_weights(junk)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(InputError, match="not an SSD weights file"):
        load_weights(other)
    model, meta = load_weights(good)
    wrong = tmp_path / "wrong.pt"
    save_weights(wrong, model, SsdMeta(SsdArch(128, 96, 5), "rgb", tuple("abcde")))
    with pytest.raises(InputError, match="do not fit"):
        load_weights(wrong)
    with pytest.raises(InputError, match="does not exist"):
        make_detector("ssd:/nonexistent/weights.pt", load_config([], []).semantics)
    with pytest.raises(InputError, match="expected ssd:WEIGHTS"):
        make_detector("ssd:a,b,c", load_config([], []).semantics)
    other_classes = tmp_path / "other_classes.pt"
    save_weights(other_classes, model, SsdMeta(meta.arch, "depth_jet", ("square", "circle")))
    with pytest.raises(InputError, match="classes differ"):
        make_detector(f"ssd:{good},{other_classes}", load_config([], []).semantics)


# --------------------------------------------------------------------------- labelled folders, CLI, shipped weights


@pytest.fixture(scope="module")
def synth_folder(tmp_path_factory):
    """A 24-frame synthetic sequence at 320 x 240 (about 2 s)."""
    from slam.synth import write_sequence

    out = tmp_path_factory.mktemp("synth") / "seq"
    write_sequence(out, small_synth_config(seed=99, frames=24))
    return out


def test_labelled_folder_reader(synth_folder, tmp_path):
    from slam.labelled_frames import folder_classes, read_labelled_folders

    cfg = load_config([], [])
    doc = json.loads((synth_folder / "boxes.json").read_text())
    names, frames = read_labelled_folders([synth_folder], cfg, size_wh=(160, 120))
    assert len(frames) == 24 and names == tuple(folder_classes([synth_folder]))
    assert list(names) == [c for c in doc["classes"] if any(b["class"] == c for f in doc["frames"] for b in f["boxes"])]
    f0, raw = frames[3], doc["frames"][3]["boxes"]
    assert f0.rgb.shape == (120, 160, 3) and f0.depth_m.shape == (120, 160) and len(f0.class_ids) == len(raw)
    x1, y1, x2, y2 = raw[0]["box_xyxy"]  # inclusive pixels at 320 x 240 -> continuous, halved
    np.testing.assert_allclose(f0.boxes_xyxy[0], [x1 / 2, y1 / 2, (x2 + 1) / 2, (y2 + 1) / 2])
    assert names[f0.class_ids[0]] == raw[0]["class"]
    # only some classes: the others' boxes are dropped
    _, frames = read_labelled_folders([synth_folder], cfg, class_names=(names[0],))
    assert all(np.all(f.class_ids == 0) for f in frames) and frames[0].rgb.shape == (240, 320, 3)
    bad = tmp_path / "bad"
    bad.mkdir()
    with pytest.raises(InputError, match="boxes.json does not exist"):
        read_labelled_folders([bad], cfg)
    (bad / "boxes.json").write_text(json.dumps({"frames": [{"stamp_s": 1.0, "boxes": [{"class": "chair"}]}]}))
    with pytest.raises(InputError, match="frame 0"):
        read_labelled_folders([bad], cfg)


def test_cli_train_detector(synth_folder, tmp_path):
    out = tmp_path / "cli.pt"
    r = run_slam("train-detector", "--data", synth_folder, "--out", out, "--encoding", "depth_overlay", "--epochs", "1",
                 "--threads", "1", "--set", "training.ssd_input_width_px=160", "--set", "training.ssd_input_height_px=120",
                 "--set", "training.ssd_batch_size=8")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "SSD-D+ trained on 24 frames: 3 iterations" in r.stdout
    model, meta = load_weights(out)
    assert meta.encoding == "depth_overlay" and meta.arch.input_width_px == 160 and meta.training["frames"] == 24
    r = run_slam("train-detector", "--data", synth_folder, "--out", out, "--epochs", "1")
    assert r.returncode == 2 and "exists (use --overwrite" in r.stderr
    r = run_slam("train-detector", "--data", synth_folder, "--out", tmp_path / "x.pt", "--encoding", "sonar")
    assert r.returncode == 2 and "unknown encoding 'sonar'" in r.stderr


SHIPPED = sorted(WEIGHTS_DIR.glob("ssd_*.pt")) if WEIGHTS_DIR.exists() else []


def test_shipped_weights_are_small_and_load():
    if not SHIPPED:
        pytest.skip(f"no shipped weights in {WEIGHTS_DIR}")
    assert sum(p.stat().st_size for p in SHIPPED) <= 10 * 1024 * 1024
    for p in SHIPPED:
        model, meta = load_weights(p)
        assert meta.encoding in ENCODINGS and p.name == f"ssd_{meta.encoding}.pt"
        det = make_detector(f"ssd:{meta.encoding}", load_config([], []).semantics)  # shipped name -> file
        assert det.net.path == p


@pytest.mark.parametrize("weights", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_weights_detect_objects_on_a_synthetic_frame(weights, synth_folder):
    from slam.labelled_frames import read_labelled_folders

    cfg = load_config([], [])
    det = make_detector(f"ssd:{weights}", cfg.semantics)
    _, frames = read_labelled_folders([synth_folder], cfg, class_names=det.class_names)
    assert boxes_found(det, frames[::3]) >= 3  # correct class at IoU >= 0.5 on a house the weights never saw
