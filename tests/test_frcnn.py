"""The Faster R-CNN family (semantics/frcnn.py, semantics/frcnn_train.py) and `slam train-detector --arch frcnn*`."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from slam.config import load_config, load_tools_config
from slam.errors import InputError
from semantics.boxes import iou_matrix, nms
from semantics.detector import make_detector
from semantics.frcnn import (
    ARCHS,
    WEIGHTS_DIR,
    WEIGHTS_FORMAT,
    FrcnnArch,
    FrcnnDetector,
    FrcnnMeta,
    FrcnnNet,
    anchor_boxes,
    decode_deltas,
    encode_deltas,
    load_weights,
    roi_align,
    save_weights,
)
from semantics.frcnn_train import RPN_BATCH, head_targets, rpn_targets, train_frcnn
from tests.conftest import boxes_found, run_slam, small_synth_config
from tests.test_ssd import _rectangle_frames

SMALL = ["training.frcnn_input_width_px=128", "training.frcnn_input_height_px=96", "training.frcnn_batch_size=4",
         "training.warmup_iterations=5", "training.frcnn_lr=0.01"]  # fmt: skip


# --------------------------------------------------------------------------- geometry


def _bilinear(f: np.ndarray, u: float, v: float) -> float:
    """Hand bilinear interpolation of a 2-D array at column u, row v (inside the cell centres)."""
    u0, v0 = int(np.floor(u)), int(np.floor(v))
    a, b = u - u0, v - v0
    return float((1 - a) * (1 - b) * f[v0, u0] + a * (1 - b) * f[v0, u0 + 1] + (1 - a) * b * f[v0 + 1, u0] + a * b * f[v0 + 1, u0 + 1])


def test_roi_align_is_bilinear_at_the_sample_points():
    rng = np.random.default_rng(0)
    f = rng.normal(size=(2, 3, 5, 6)).astype(np.float32)  # 2 images, 3 channels, 5 rows, 6 columns
    feats = torch.from_numpy(f)
    wh = (60, 50)  # input px: cell (i, j) holds the value at ((j + 0.5) * 10, (i + 0.5) * 10)
    roi = torch.tensor([[13.0, 7.0, 33.0, 27.0]])
    one = roi_align(feats, [roi, torch.zeros((0, 4))], wh, size=1, sampling=1)
    # one sample at the RoI centre (23, 17): column 23 / 10 - 0.5 = 1.8, row 17 / 10 - 0.5 = 1.2
    assert one.shape == (1, 3, 1, 1)
    for c in range(3):
        assert float(one[0, c, 0, 0]) == pytest.approx(_bilinear(f[0, c], 1.8, 1.2), abs=1e-5)
    # 2 x 2 bins of 2 x 2 samples: bin (0, 1) of image 1 averages x in {25.5, 30.5}, y in {9.5, 14.5}
    two = roi_align(feats, [torch.zeros((0, 4)), roi], wh, size=2, sampling=2)
    want = np.mean([_bilinear(f[1, 2], x / 10 - 0.5, y / 10 - 0.5) for x in (25.5, 30.5) for y in (9.5, 14.5)])
    assert two.shape == (1, 3, 2, 2) and float(two[0, 2, 0, 1]) == pytest.approx(want, abs=1e-5)
    # a sample left of the first cell centre takes the border column's value
    edge = roi_align(feats, [torch.tensor([[0.0, 10.0, 2.0, 20.0]])], wh, size=1, sampling=1)
    assert float(edge[0, 0, 0, 0]) == pytest.approx(_bilinear(f[0, 0], 0.0, 1.0), abs=1e-5)


def test_anchors_and_box_deltas_round_trip():
    arch = FrcnnArch("frcnn", 160, 120, 3)
    a = anchor_boxes(arch)
    rows, cols = arch.feature_size()
    assert (rows, cols) == (8, 10) and a.shape == (rows * cols * arch.anchors_per_cell, 4)
    w, h = a[:, 2] - a[:, 0], a[:, 3] - a[:, 1]
    np.testing.assert_allclose(np.sqrt(w * h)[:15], np.repeat(arch.anchor_sizes_px, 3), rtol=1e-5)
    np.testing.assert_allclose((h / w)[:3], arch.anchor_ratios, rtol=1e-5)
    np.testing.assert_allclose((a[0, :2] + a[0, 2:]) / 2, [8.0, 7.5], atol=1e-5)  # cell centre (0.5 * 160 / 10, 0.5 * 120 / 8)
    net = FrcnnNet(arch).eval()
    with torch.no_grad():
        obj, deltas = net.rpn(net.features(torch.zeros(1, 3, 120, 160)))
    assert obj.shape == (1, len(a)) and deltas.shape == (1, len(a), 4)
    rng = np.random.default_rng(1)
    xy = rng.uniform(0, 100, (50, 2))
    boxes = np.concatenate([xy, xy + rng.uniform(3, 60, (50, 2))], axis=1)
    ref = a[rng.integers(0, len(a), 50)]
    d = encode_deltas(boxes, ref)
    np.testing.assert_allclose(decode_deltas(d, ref), boxes, atol=1e-3)
    np.testing.assert_allclose(encode_deltas(ref, ref), 0.0, atol=1e-5)


def test_nms_max_keep_is_the_first_of_full_nms():
    rng = np.random.default_rng(2)
    xy = rng.uniform(0, 100, (200, 2))
    boxes = np.concatenate([xy, xy + rng.uniform(5, 40, (200, 2))], axis=1)
    scores = rng.integers(0, 30, 200).astype(float)  # ties too
    full = nms(boxes, scores, 0.5)
    np.testing.assert_array_equal(nms(boxes, scores, 0.5, max_keep=10), full[:10])
    np.testing.assert_array_equal(nms(boxes, scores, 0.5, max_keep=10_000), full)


def test_sampling_of_rpn_and_head_targets():
    arch = FrcnnArch("frcnn", 160, 120, 3)
    a = anchor_boxes(arch)
    rng = np.random.default_rng(3)
    gt = a[[500, 900]].astype(np.float64)  # two boxes that are anchors
    labels, deltas = rpn_targets(gt, a, rng)
    assert labels[500] == 1 and labels[900] == 1 and (labels >= 0).sum() == RPN_BATCH
    np.testing.assert_allclose(deltas[[500, 900]], 0.0, atol=1e-5)
    pos = labels == 1
    assert iou_matrix(a[pos], gt).max(axis=1).min() >= 0.7 - 1e-6 or pos.sum() == 2
    assert iou_matrix(a[labels == 0], gt).max() < 0.3
    empty_labels, _ = rpn_targets(np.zeros((0, 4)), a, rng)
    assert (empty_labels == 1).sum() == 0 and (empty_labels == 0).sum() == RPN_BATCH
    rois, lab, d = head_targets(a[:300], gt, np.array([2, 0]), rng)
    assert len(rois) == 64 and 2 <= (lab > 0).sum() <= 16 and set(np.unique(lab)) <= {0, 1, 3}
    fg = lab > 0
    np.testing.assert_allclose(decode_deltas(d[fg], rois[fg]), gt[np.where(lab[fg] == 3, 0, 1)], atol=1e-3)


# --------------------------------------------------------------------------- training, weights, detector


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny F-R-CNN trained for 200 iterations on rectangles (about 30 s)."""
    cfg = load_tools_config([], SMALL).training
    out = tmp_path_factory.mktemp("frcnn") / "tiny.pt"
    frames = _rectangle_frames(16, 0)
    result = train_frcnn(frames, ("square", "bar"), "frcnn", cfg, epochs=50, seed=0, threads=1, out=out)
    return result, out, frames


def test_training_loss_falls_and_detects_training_boxes(trained):
    result, out, frames = trained
    losses = np.array(result.losses)
    assert len(losses) == result.iterations == 200 and result.epochs_done == 50
    assert losses[-10:].mean() < 0.4 * losses[:10].mean()
    det = make_detector(f"frcnn:{out}", load_config([], ["semantics.detection.score_threshold=0.3"]).semantics)
    assert isinstance(det, FrcnnDetector) and det.class_names == ("square", "bar")
    hits = 0
    for f in frames[:8]:
        big_rgb = np.repeat(np.repeat(f.rgb, 2, axis=0), 2, axis=1)  # any frame size: twice the input here
        big_depth = np.repeat(np.repeat(f.depth_m, 2, axis=0), 2, axis=1)
        d = det.detect(big_rgb, big_depth, 3.0)
        assert d.boxes_xyxy.dtype == np.float32 and d.stamp_s == 3.0 and d.class_ids.max(initial=0) < 2
        for box, cls in zip(f.boxes_xyxy * 2, f.class_ids):
            same = d.boxes_xyxy[d.class_ids == cls]
            hits += bool(len(same) and iou_matrix(box[None], same).max() >= 0.5)
    assert hits >= 8  # of 16 training objects (15 on the reference machine)


def test_weights_round_trip_and_refusals(tmp_path, trained):
    result, good, _ = trained
    model, meta = load_weights(good)
    assert meta.class_names == ("square", "bar") and meta.arch.kind == "frcnn" and meta.arch.input_width_px == 128
    assert meta.training["iterations"] == 200
    for k, v in result.model.state_dict().items():
        assert torch.equal(v, model.state_dict()[k])
    assert good.stat().st_size < 10 * 1024 * 1024
    marker = tmp_path / "code_ran"

    class Evil:
        def __reduce__(self):
            return (os.mkdir, (str(marker),))

    evil = tmp_path / "evil.pt"
    torch.save({"format": WEIGHTS_FORMAT, "version": 1, "meta": "{}", "state_dict": {}, "x": Evil()}, evil)
    with pytest.raises(InputError, match="refused") as exc:
        load_weights(evil)
    assert "\n" not in str(exc.value) and str(evil) in str(exc.value)
    assert not marker.exists()
    ssd = tmp_path / "ssd.pt"  # another family's file is foreign here
    from semantics.ssd import SsdArch, SsdMeta, SsdNet, save_weights as save_ssd

    save_ssd(ssd, SsdNet(SsdArch(num_classes=2)), SsdMeta(SsdArch(num_classes=2), "rgb", ("a", "b")))
    with pytest.raises(InputError, match="not an F-R-CNN weights file"):
        load_weights(ssd)
    wrong = tmp_path / "wrong.pt"
    save_weights(wrong, model, FrcnnMeta(FrcnnArch("frcnn_d", 128, 96, 2), ("square", "bar")))
    with pytest.raises(InputError, match="do not fit"):
        load_weights(wrong)
    with pytest.raises(InputError, match="does not exist"):
        make_detector("frcnn:/nonexistent/w.pt", load_config([], []).semantics)
    with pytest.raises(InputError, match="expected frcnn:WEIGHTS"):
        make_detector(f"frcnn:{good},{good}", load_config([], []).semantics)


@pytest.mark.parametrize("kind", ARCHS)
def test_every_architecture_trains_a_step_and_saves(kind, tmp_path):
    cfg = load_tools_config([], SMALL).training
    out = tmp_path / f"{kind}.pt"
    r = train_frcnn(_rectangle_frames(4, 5), ("square", "bar"), kind, cfg, epochs=1, seed=0, threads=1, out=out)
    assert r.iterations == 1 and np.isfinite(r.losses[0])
    model, meta = load_weights(out)
    assert meta.arch.kind == kind and len(model.stacks) == (2 if kind == "frcnn_d" else 1)
    d = FrcnnDetector(out, load_config([], ["semantics.detection.score_threshold=0.0"]).semantics)
    f = _rectangle_frames(1, 6)[0]
    det = d.detect(f.rgb, f.depth_m, 1.0)
    assert len(det.scores) <= 100 and np.all(det.boxes_xyxy[:, 2] <= 128)


# --------------------------------------------------------------------------- CLI, shipped weights


@pytest.fixture(scope="module")
def synth_folder(tmp_path_factory):
    """A 16-frame synthetic sequence at 320 x 240 (about 2 s)."""
    from slam.synth import write_sequence

    out = tmp_path_factory.mktemp("synth") / "seq"
    write_sequence(out, small_synth_config(seed=98, frames=16))
    return out


def test_cli_train_detector_frcnn_d(synth_folder, tmp_path):
    out = tmp_path / "cli.pt"
    r = run_slam("train-detector", "--arch", "frcnn_d", "--data", synth_folder, "--out", out, "--epochs", "1", "--threads", "1",
                 "--set", "training.frcnn_batch_size=8")  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "F-R-CNN-D trained on 16 frames: 2 iterations" in r.stdout
    _, meta = load_weights(out)
    assert meta.arch.kind == "frcnn_d" and meta.arch.input_width_px == 160 and meta.training["frames"] == 16
    r = run_slam("train-detector", "--arch", "frcnn", "--encoding", "depth_jet", "--data", synth_folder, "--out", tmp_path / "x.pt")
    assert r.returncode == 2 and "--arch frcnn fixes its inputs" in r.stderr
    r = run_slam("train-detector", "--arch", "yolo", "--data", synth_folder, "--out", tmp_path / "y.pt")
    assert r.returncode == 2 and "unknown architecture 'yolo'" in r.stderr


SHIPPED = sorted(WEIGHTS_DIR.glob("frcnn*.pt")) if WEIGHTS_DIR.exists() else []


def test_shipped_weights_are_small_and_resolve():
    if not SHIPPED:
        pytest.skip(f"no shipped F-R-CNN weights in {WEIGHTS_DIR}")
    names = {"frcnn": "rgb", "frcnn_d": "d", "frcnn_rgbd_input": "rgbd_input"}
    for p in SHIPPED:
        assert p.stat().st_size < 10 * 1024 * 1024
        _, meta = load_weights(p)
        assert p.stem == meta.arch.kind
        det = make_detector(f"frcnn:{names[meta.arch.kind]}", load_config([], []).semantics)
        assert det.path == p and len(det.class_names) == meta.arch.num_classes


@pytest.mark.parametrize("weights", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_weights_detect_objects_on_a_synthetic_frame(weights, synth_folder):
    from slam.labelled_frames import read_labelled_folders

    cfg = load_config([], [])
    det = make_detector(f"frcnn:{weights}", cfg.semantics)
    _, frames = read_labelled_folders([synth_folder], cfg, class_names=det.class_names)
    assert boxes_found(det, frames[::2]) >= 3  # correct class at IoU >= 0.5 on a house the weights never saw
