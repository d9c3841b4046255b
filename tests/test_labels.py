"""Per-point class distributions of §4.3: exact distributions on small arrays, voxelisation,
fusion over keyframes (from scratch; the live map: tests/test_live_map.py), and one real 7-Scenes keyframe."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from slam.config import load_config
from slam.types import CameraIntrinsics, Detections
from semantics.labels import (
    backproject_voxels,
    box_likelihood,
    fuse,
    label_keyframe,
    label_keyframe_with_config,
    update_distributions,
    uniform,
)

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
KITCHEN = SHARED / "data" / "7scenes-redkitchen"
MODEL = SHARED / "models" / "yolox-nano" / "yolox_nano.onnx"

CAM = CameraIntrinsics(fx=10.0, fy=10.0, cx=2.5, cy=1.5, width=6, height=4)


def _dets(boxes, scores, classes):
    return Detections(np.array(boxes, np.float32).reshape(-1, 4), np.array(scores, np.float32),
                      np.array(classes, np.int64), 0.0)


def _label(depth, dets, n_classes=3, voxel=1e-4, max_d=4.0, boost=0.1):
    return label_keyframe(0, depth, CAM, dets, n_classes, voxel_size_m=voxel, max_distance_m=max_d,
                          background_boost=boost)


def test_box_likelihood():
    np.testing.assert_allclose(box_likelihood(1, 0.7, 4), [0.1, 0.7, 0.1, 0.1])


def test_exact_distributions_on_a_small_depth_image():
    # 4 x 6 image; depth 1 m except one hole (0) and one pixel beyond the 4 m maximum
    depth = np.ones((4, 6), np.float32)
    depth[0, 5] = 0.0
    depth[3, 0] = 5.0
    # box A: class 0, score 0.8, pixels u 0-2, v 0-1; box B: class 1, score 0.6, pixels u 2-3, v 1-2
    dets = _dets([[0, 0, 3, 2], [2, 1, 4, 3]], [0.8, 0.6], [0, 1])
    obs = _label(depth, dets)
    assert len(obs) == 22  # 24 pixels - hole - beyond max distance
    pix = {(int(u), int(v)): d for (u, v), d in zip(np.floor(obs.pixels_uv), obs.distributions)}
    assert (5, 0) not in pix and (0, 3) not in pix
    a = [0.8, 0.2 / 3, 0.2 / 3, 0.2 / 3]  # uniform x A's likelihood, normalised
    b = [0.4 / 3, 0.6, 0.4 / 3, 0.4 / 3]
    ab = np.array(a) * np.array(b)
    ab /= ab.sum()
    bg = np.array([0.25, 0.25, 0.25, 0.275]) / 1.025  # background +10 %
    np.testing.assert_allclose(pix[(0, 0)], a)
    np.testing.assert_allclose(pix[(3, 2)], b)
    np.testing.assert_allclose(pix[(2, 1)], ab)  # inside both boxes
    np.testing.assert_allclose(ab, np.array([24, 9, 2, 2]) / 37)  # 0.96 : 0.36 : 0.08 : 0.08
    np.testing.assert_allclose(pix[(5, 3)], bg)
    np.testing.assert_allclose(bg, [0.243902439, 0.243902439, 0.243902439, 0.268292683], rtol=1e-8)
    np.testing.assert_allclose(obs.distributions.sum(axis=1), 1.0)
    # points are in the camera frame: pixel (0, 0) at depth 1 is at ((0 - 2.5) / 10, (0 - 1.5) / 10, 1)
    i = int(np.flatnonzero((np.floor(obs.pixels_uv) == [0, 0]).all(axis=1))[0])
    np.testing.assert_allclose(obs.points_cam[i], [-0.25, -0.15, 1.0])


def test_repeated_updates_and_background_boost_compound():
    p = uniform(1, 2)  # 2 classes + background
    uv = np.array([[0.5, 0.5]])
    empty = _dets(np.zeros((0, 4)), [], [])
    for _ in range(2):
        p = update_distributions(p, uv, empty, 0.1)
    expected = np.array([1, 1, 1.21]) / 3.21
    np.testing.assert_allclose(p[0], expected)
    p = update_distributions(p, uv, _dets([[0, 0, 1, 1]], [0.9], [1]), 0.1)
    e = expected * [0.05, 0.9, 0.05]
    np.testing.assert_allclose(p[0], e / e.sum(), rtol=1e-6)  # scores are float32
    # a score of 1 is clipped, so no label reaches exactly 0
    p = update_distributions(uniform(1, 2), uv, _dets([[0, 0, 1, 1]], [1.0], [0]), 0.1, max_box_score=0.99)
    np.testing.assert_allclose(p[0], [0.99, 0.005, 0.005])
    with pytest.raises(ValueError, match="class id"):
        update_distributions(uniform(1, 2), uv, _dets([[0, 0, 1, 1]], [0.5], [2]), 0.1)


def test_voxel_downsampling_of_a_wall():
    cam = CameraIntrinsics(fx=100.0, fy=100.0, cx=9.5, cy=9.5, width=20, height=20)
    depth = np.full((20, 20), 1.01, np.float32)  # x, y from -0.0955 to 0.0955 m
    pts, uv = backproject_voxels(depth, cam, 0.05, 4.0)
    assert pts.shape == (16, 3)  # 4 x 4 voxels of 5 cm
    np.testing.assert_allclose(pts[:, 2], 1.01)
    xs = np.unique(np.round(pts[:, 0], 6))
    # pixel columns per voxel: x in [-0.1,-0.05): u 0..4 ; [-0.05,0): u 5..9 ; [0,0.05): 10..14 ; [0.05,0.1): 15..19
    np.testing.assert_allclose(xs, (np.array([2, 7, 12, 17]) - 9.5) * 1.01 / 100, atol=1e-9)
    # projections land on the mean pixel of the voxel (box coordinates: + 0.5)
    np.testing.assert_allclose(np.unique(np.round(uv[:, 0], 6)), [2.5, 7.5, 12.5, 17.5], atol=1e-9)
    # stride 2 samples u, v = 0, 2, ..., 18; nothing beyond max distance
    pts2, _ = backproject_voxels(depth, cam, 0.05, 4.0, stride_px=2)
    assert len(pts2) == 16
    assert len(backproject_voxels(depth, cam, 0.05, 1.0)[0]) == 0


def test_fuse_multiplies_keyframes_in_shared_voxels():
    depth = np.full((4, 6), 1.01, np.float32)  # points 0.101 m apart, away from 4 cm voxel edges
    obs0 = _label(depth, _dets([[0, 0, 6, 4]], [0.8], [0]))
    obs1 = _label(depth, _dets(np.zeros((0, 4)), [], []))
    obs1 = type(obs1)(1, obs1.points_cam - [0.5, 0, 0], obs1.pixels_uv, obs1.distributions)
    T1 = np.eye(4)
    T1[0, 3] = 0.5  # keyframe 1 sits 0.5 m right of keyframe 0: its points land on keyframe 0's
    poses = {0: np.eye(4), 1: T1}
    pts, dist = fuse({0: obs0, 1: obs1}, poses, voxel_size_m=0.04)
    assert pts.shape == (24, 3)
    fused = np.array([0.8, 0.2 / 3, 0.2 / 3, 0.2 / 3]) * (np.array([0.25, 0.25, 0.25, 0.275]) / 1.025)
    np.testing.assert_allclose(dist, np.tile(fused / fused.sum(), (24, 1)), rtol=1e-6)
    np.testing.assert_allclose(np.sort(pts[:, 0]), np.sort(obs0.points_cam[:, 0]))
    pts2, _ = fuse([obs0, obs1], poses, 0.04)  # a list of observations: the same map
    np.testing.assert_array_equal(pts2, pts)
    # keyframe 1 moved (after an optimisation): the voxels split
    T1b = T1.copy()
    T1b[1, 3] = 0.33
    pts3, dist3 = fuse({0: obs0, 1: obs1}, {0: np.eye(4), 1: T1b}, 0.04)
    assert pts3.shape == (48, 3)
    np.testing.assert_allclose(np.sort(dist3[:, 0]), [0.25 / 1.025] * 24 + [0.8] * 24, rtol=1e-6)
    with pytest.raises(ValueError, match="no pose"):
        fuse({0: obs0, 1: obs1}, {0: np.eye(4)}, 0.04)


def test_real_keyframe_from_7scenes():
    """Frame 0: the ONNX boxes (table 0.84, chairs, a cup on the table) turn the depth into
    labelled points: table points where only the table box lies, background in no box."""
    if not (KITCHEN / "frame-000000.depth.png").exists():
        pytest.skip(f"needs {KITCHEN} (../shared reference data)")
    from slam.sources.base import depth_mm_to_m
    from slam.sources.images import read_depth_raw

    cfg = load_config().semantics
    depth = depth_mm_to_m(read_depth_raw(KITCHEN / "frame-000000.depth.png"))
    cam = CameraIntrinsics(585.0, 585.0, 320.0, 240.0, 640, 480)
    cls = cfg.classes
    # the boxes the ONNX detector gives on this frame (test_semantics_detect checks them)
    dets = _dets([[202, 152, 637, 479], [419, 143, 549, 210], [366, 163, 402, 201], [172, 121, 306, 364]],
                 [0.84, 0.74, 0.67, 0.53], [cls.index("table"), cls.index("chair"), cls.index("cup"), cls.index("chair")])
    obs = label_keyframe_with_config(0, depth, cam, dets, cfg)
    n = len(obs)
    assert 2000 < n < 40000, n
    assert obs.distributions.shape == (n, len(cls) + 1)
    np.testing.assert_allclose(obs.distributions.sum(axis=1), 1.0)
    assert np.all(obs.points_cam[:, 2] <= cfg.labels.max_distance_m) and np.all(obs.points_cam[:, 2] > 0)
    u, v = obs.pixels_uv[:, 0], obs.pixels_uv[:, 1]
    arg = obs.distributions.argmax(axis=1)
    table_only = (u > 420) & (u < 630) & (v > 260) & (v < 470)
    no_box = (u < 160) | (v < 110)
    assert table_only.sum() > 200 and no_box.sum() > 200
    assert np.all(arg[table_only] == cls.index("table"))
    assert np.all(arg[no_box] == len(cls))  # background
    b = 1.0 + cfg.labels.background_boost  # uniform, then background x (1 + boost), normalised
    np.testing.assert_allclose(obs.distributions[no_box, -1], b / (len(cls) + b))
    # the table top is ~1-2.5 m in front of the camera
    z = obs.points_cam[table_only, 2]
    assert 0.8 < np.median(z) < 2.5
    # with the real detector instead of the listed boxes, the same holds
    if MODEL.exists():
        from slam.sources.images import read_rgb
        from semantics.detector import make_detector

        d = make_detector(f"onnx:{MODEL}", cfg).detect(read_rgb(KITCHEN / "frame-000000.color.jpg"), depth, 0.0)
        obs2 = label_keyframe_with_config(0, depth, cam, d, cfg)
        assert len(obs2) == n  # same depth, same points
        agree = (obs2.distributions.argmax(axis=1) == arg).mean()
        assert agree > 0.98, agree
