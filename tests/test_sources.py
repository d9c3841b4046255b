"""Dataset-folder sources (7-Scenes, TUM) on real frames, and colour/depth association."""

from __future__ import annotations

import re
import shutil

import cv2
import numpy as np
import pytest

from slam.config import load_config
from slam.errors import InputError
from slam.sources import open_dataset, open_source
from slam.trajectory import associate_stamps as associate

from .conftest import run_slam


def test_associate_is_one_to_one_within_tolerance():
    a = np.array([0.0, 0.033, 0.066, 0.100, 0.500])
    b = np.array([0.001, 0.030, 0.031, 0.099, 0.300])
    pairs = associate(a, b, 0.02)
    assert pairs == [(0, 0), (1, 2), (3, 3)] or pairs == [(0, 0), (1, 1), (3, 3)]
    assert len({j for _, j in pairs}) == len(pairs)
    assert associate(a, b, 1e-4) == []


def test_sevenscenes_reads_real_frames(redkitchen):
    src = open_source(redkitchen, load_config())
    info = src.info()
    assert info.format == "7scenes" and info.frame_count == 1000
    cam = src.camera
    assert (cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height) == (585.0, 585.0, 320.0, 240.0, 640, 480)
    assert src.ground_truth is not None and len(src.ground_truth) == 1000
    np.testing.assert_allclose(src.ground_truth.T_world_cam[0], np.loadtxt(redkitchen / "frame-000000.pose.txt"), atol=1e-4)
    # the file's rotations are orthonormal to only 2e-4 (KinectFusion in float32); the source's are exact
    R = src.ground_truth.T_world_cam[:, :3, :3]
    assert np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max() < 1e-12
    assert np.abs(np.linalg.svd(np.loadtxt(redkitchen / "frame-000999.pose.txt")[:3, :3])[1] - 1).max() > 1e-4
    frame = next(iter(src))
    raw = cv2.imread(str(redkitchen / "frame-000000.depth.png"), cv2.IMREAD_UNCHANGED)
    valid = (raw > 0) & (raw < 65535)
    assert frame.rgb.shape == (480, 640, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth_m.dtype == np.float32
    np.testing.assert_array_equal(np.rint(frame.depth_m * 1000).astype(np.uint16)[valid], raw[valid])
    assert np.all(frame.depth_m[~valid] == 0)
    assert not np.isnan(frame.depth_m).any()
    bgr = cv2.imread(str(redkitchen / "frame-000000.color.jpg"))
    np.testing.assert_array_equal(frame.rgb, bgr[:, :, ::-1])
    assert frame.stamp_s == 0.0


def test_max_frames_limits_the_stream(redkitchen):
    src = open_source(redkitchen, load_config(overrides=["source.max_frames=7"]))
    frames = list(src)
    assert len(src) == 7 and len(frames) == 7
    assert frames[-1].stamp_s == pytest.approx(6 / 30)


@pytest.mark.parametrize("spec, expected", [("3:7", range(3, 7)), ("-2:", range(998, 1000)), (":2", range(0, 2)), ("10:", None)])
def test_frames_select_a_range_with_stamps_unchanged(redkitchen, spec, expected):
    full = open_source(redkitchen, load_config())
    src = open_source(redkitchen, load_config(overrides=[f"source.frames='{spec}'", "source.max_frames=5"]))
    expected = list(range(10, 15)) if expected is None else list(expected)  # max_frames applies after the range
    assert len(src) == len(expected)
    np.testing.assert_array_equal(src.stamps_s, full.stamps_s[expected])
    if spec == "3:7":
        frames = list(src)
        assert [f.index for f in frames] == [0, 1, 2, 3] and frames[0].stamp_s == pytest.approx(3 / 30)


def test_a_range_that_selects_nothing_or_is_malformed_is_refused(redkitchen):
    with pytest.raises(InputError, match="selects no frame of the 1000"):
        open_source(redkitchen, load_config(overrides=["source.frames='2000:3000'"]))
    r = run_slam("run", "--dataset", redkitchen, "--frames", "5-9", "--out", "unused")
    assert r.returncode == 2 and "frames" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def _tum_folder(tmp_path, redkitchen, n=6, name="seq"):
    """A TUM folder made from real 7-Scenes frames, depth rescaled to 1/5000 m, stamps jittered."""
    root = tmp_path / name
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    rgb_lines, depth_lines, gt_lines = ["# colour"], ["# depth"], ["# gt"]
    for i in range(n):
        t = 100.0 + i / 30.0
        shutil.copy(redkitchen / f"frame-{i:06d}.color.jpg", root / "rgb" / f"{t:.6f}.jpg")
        mm = cv2.imread(str(redkitchen / f"frame-{i:06d}.depth.png"), cv2.IMREAD_UNCHANGED)
        mm[mm == 65535] = 0
        cv2.imwrite(str(root / "depth" / f"{t + 0.004:.6f}.png"), (mm.astype(np.uint32) * 5).astype(np.uint16))
        rgb_lines.append(f"{t:.6f} rgb/{t:.6f}.jpg")
        depth_lines.append(f"{t + 0.004:.6f} depth/{t + 0.004:.6f}.png")
        gt_lines.append(f"{t:.6f} {i * 0.01} 0 0 0 0 0 1")
    depth_lines.append("200.000000 depth/extra.png")  # a depth image with no colour partner
    (root / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    (root / "depth.txt").write_text("\n".join(depth_lines) + "\n")
    (root / "groundtruth.txt").write_text("\n".join(gt_lines) + "\n")
    return root


def test_tum_folder_pairs_and_scales_depth(tmp_path, redkitchen):
    root = _tum_folder(tmp_path, redkitchen, name="rgbd_dataset_freiburg1_test")
    src = open_dataset(root, load_config())
    assert len(src) == 6
    assert src.info().unpaired_depth == 1 and src.problems
    assert src.camera.fx == pytest.approx(517.3)  # from config/tum-freiburg1.yaml by the folder name
    frames = list(src)
    raw = cv2.imread(str(redkitchen / "frame-000003.depth.png"), cv2.IMREAD_UNCHANGED)
    valid = (raw > 0) & (raw < 65535)
    np.testing.assert_allclose(frames[3].depth_m[valid], raw[valid] / 1000.0, atol=1e-6)
    assert frames[3].stamp_s == pytest.approx(100.1)
    assert src.ground_truth is not None and len(src.ground_truth) == 6


def test_tum_intrinsics_from_camera_yaml_then_config(tmp_path, redkitchen):
    root = _tum_folder(tmp_path, redkitchen, name="plain")
    with pytest.raises(InputError, match="no intrinsics"):
        open_dataset(root, load_config())
    assert open_dataset(root, load_config(["kinect.yaml"])).camera.fx == 525.0
    (root / "camera.yaml").write_text("camera: {fx: 600, fy: 601, cx: 319.5, cy: 239.5, width: 640, height: 480}\n")
    assert open_dataset(root, load_config()).camera.fy == 601.0


def test_depth_registration_decides_the_depth_residual(tmp_path, redkitchen):
    """7-Scenes' depth is not registered to its colour (two uncalibrated cameras), a TUM folder's
    is; a bag says so by its depth topic's name, which `slam convert` keeps. `odometry.depth_residual:
    auto` follows (`resolve_auto`, which run_pipeline applies before it writes config.yaml); an
    explicit value stays."""
    from slam.pipeline import resolve_auto
    from slam.sources import open_bag
    from slam.sources.bag_writer import write_bag

    cfg = load_config([], ["source.max_frames=3", "odometry.depth_residual=auto"])
    kitchen = open_dataset(redkitchen, cfg)
    tum = open_dataset(_tum_folder(tmp_path, redkitchen, name="rgbd_dataset_freiburg1_test"), cfg)
    assert kitchen.depth_registered is False and tum.depth_registered is True
    assert resolve_auto(cfg, kitchen).odometry.depth_residual is False
    assert resolve_auto(cfg, tum).odometry.depth_residual is True
    forced = load_config([], ["odometry.depth_residual=true"])
    assert resolve_auto(forced, kitchen).odometry.depth_residual is True  # an explicit value stays
    for src, topic in ((kitchen, "/camera/depth/image_raw"), (tum, "/camera/depth_registered/image_raw")):
        bag = tmp_path / f"{src.format}.bag"
        write_bag(src, bag, format="ros1", compressed=False)
        back = open_bag(bag, cfg)
        assert back.depth_topic == topic and back.depth_registered is src.depth_registered
    info = run_slam("info", redkitchen)
    assert info.returncode == 0  # the table's key column is as wide as its longest key
    assert re.search(r"^depth registered +no \(colour and depth cameras not aligned\)$", info.stdout, re.M)
