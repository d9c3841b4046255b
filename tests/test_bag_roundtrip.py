"""`slam convert` of the real 7-Scenes folder to ROS1 and ROS2 bags, raw and compressed, read
back through the bag source: `slam info` reports the sequence and every frame equals the source
(colour exactly for raw and PNG, within JPEG loss otherwise; depth exactly in millimetres)."""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest

from slam.config import load_config
from slam.sources import open_source

from .conftest import run_slam

# (format, compressed, output name, frames converted: the whole sequence once, the first 250 for
# the other writers, which share the frame loop and differ in encoding and container)
CASES = [
    ("ros1", False, "redkitchen.bag", 250),
    ("ros1", True, "redkitchen-compressed.bag", 1000),
    ("ros2", False, "redkitchen-ros2", 250),
    ("ros2", True, "redkitchen-ros2-compressed", 250),
]


def _info_fields(text: str) -> dict[str, str]:
    return {m.group(1).strip(): m.group(2).strip() for m in re.finditer(r"^(\S[^\n]*?)\s{2,}(.*)$", text, re.M)}


def _assert_same_frames(folder, bag, exact_colour: bool, max_frames: int | None = None) -> int:
    cfg = load_config(overrides=[f"source.max_frames={max_frames}"] if max_frames else [])
    n = 0
    worst_mean = 0.0
    for a, b in zip(open_source(folder, cfg), open_source(bag, cfg), strict=True):
        assert abs(a.stamp_s - b.stamp_s) < 1e-6
        np.testing.assert_array_equal(np.rint(a.depth_m * 1000), np.rint(b.depth_m * 1000))
        if exact_colour:
            np.testing.assert_array_equal(a.rgb, b.rgb)
        else:
            diff = np.abs(a.rgb.astype(np.int16) - b.rgb.astype(np.int16))
            worst_mean = max(worst_mean, float(diff.mean()))
        n += 1
    assert worst_mean < 3.0, f"JPEG colour differs by {worst_mean:.2f} on average"
    return n


@pytest.mark.slow
@pytest.mark.parametrize("fmt,compressed,name,frames", CASES)
def test_convert_sequence_and_read_back(tmp_path, redkitchen, fmt, compressed, name, frames):
    out = tmp_path / name
    args = ["convert", redkitchen, out, "--format", fmt] + (["--compressed"] if compressed else [])
    res = run_slam(*args, *(["--set", f"source.max_frames={frames}"] if frames < 1000 else []))
    assert res.returncode == 0, res.stderr
    assert f"wrote {frames} frames" in res.stdout
    info = run_slam("info", out)
    assert info.returncode == 0, info.stderr
    fields = _info_fields(info.stdout)
    assert fields["format"] == fmt
    assert fields["frames"] == str(frames)
    assert fields["resolution"] == "640x480"
    # two CameraInfos: the depth camera's and the colour camera's (both focal lengths from config/7scenes.yaml)
    assert fields["depth intrinsics"].startswith("fx=575.8 fy=575.8 cx=320 cy=240 (from camera_info /camera/depth/camera_info)")
    assert fields["colour intrinsics"].startswith("fx=525.505 fy=525.505 cx=320 cy=240 (from camera_info /camera/rgb/camera_info)")
    assert fields["ground truth"] == "yes"
    assert ("compressedDepth" in fields["depth"]) == compressed
    assert _assert_same_frames(redkitchen, out, exact_colour=not compressed, max_frames=frames) == frames
    src = open_source(out, load_config())
    cut = load_config(overrides=[f"source.max_frames={frames}"])
    gt_bag, gt_folder = src.ground_truth, open_source(redkitchen, cut).ground_truth
    # positions exactly; rotations as the unit quaternion of PoseStamped stores them (the
    # dataset's matrices are orthonormal only to ~2e-4)
    np.testing.assert_allclose(gt_bag.T_world_cam[:, :3, 3], gt_folder.T_world_cam[:, :3, 3], atol=1e-8)
    np.testing.assert_allclose(gt_bag.T_world_cam[:, :3, :3], gt_folder.T_world_cam[:, :3, :3], atol=5e-4)
    shutil.rmtree(out) if out.is_dir() else out.unlink()


def test_png_compressed_colour_is_lossless_and_mcap_storage_reads(tmp_path, redkitchen):
    out = tmp_path / "png-mcap"
    res = run_slam("convert", redkitchen, out, "--format", "ros2", "--storage", "mcap", "--compressed",
                   "--rgb-format", "png", "--set", "source.max_frames=25")
    assert res.returncode == 0, res.stderr
    assert any(p.suffix == ".mcap" for p in out.iterdir())
    assert _assert_same_frames(redkitchen, out, exact_colour=True, max_frames=25) == 25


def test_convert_refuses_to_overwrite(tmp_path, redkitchen):
    out = tmp_path / "a.bag"
    assert run_slam("convert", redkitchen, out, "--set", "source.max_frames=3").returncode == 0
    size = out.stat().st_size
    res = run_slam("convert", redkitchen, out, "--set", "source.max_frames=5")
    assert res.returncode == 2 and "exists already" in res.stderr and str(out) in res.stderr
    assert out.stat().st_size == size  # the existing bag is untouched
    assert run_slam("convert", redkitchen, out, "--set", "source.max_frames=5", "--overwrite").returncode == 0
    assert len(open_source(out, load_config())) == 5


@pytest.mark.parametrize("fmt", ["ros1", "ros2"])
def test_unregistered_depth_bag_carries_two_cameras(tmp_path, redkitchen, fmt):
    """`slam convert` of 7-Scenes writes the colour camera (config/7scenes.yaml) on
    /camera/rgb/camera_info and the depth camera on /camera/depth/camera_info; the bag source
    lifts depth with the depth one, `with_source_colour_camera` makes the colour one the
    features' camera, and `slam info` shows both. A registered source keeps one CameraInfo."""
    from slam.sources import load_source_config, open_dataset, with_source_colour_camera
    from slam.sources.bag_writer import write_bag

    suffix = ".bag" if fmt == "ros1" else ""
    out = tmp_path / f"two-{fmt}{suffix}"
    res = run_slam("convert", redkitchen, out, "--format", fmt, "--set", "source.max_frames=4")
    assert res.returncode == 0, res.stderr
    bag = open_source(out, load_config())
    assert bag.depth_info_topic == "/camera/depth/camera_info" and bag.depth_registered is False
    seven = load_source_config(redkitchen).source  # config/7scenes.yaml's two cameras
    assert (bag.camera.fx, bag.camera.cx) == (seven.sevenscenes_depth_focal_px, 320.0)
    expected = seven.sevenscenes_colour_focal_px / seven.sevenscenes_depth_focal_px
    assert bag.colour_camera is not None and bag.colour_camera.fx == pytest.approx(seven.sevenscenes_colour_focal_px)
    cfg = with_source_colour_camera(load_config(), bag)
    assert cfg.features.colour_focal_scale == pytest.approx(expected)
    mine = load_config(overrides=["features.colour_focal_scale=0.95"])
    assert with_source_colour_camera(mine, bag).features.colour_focal_scale == 0.95  # the user's stays
    fields = _info_fields(run_slam("info", out).stdout)
    assert fields["depth intrinsics"] == "fx=575.8 fy=575.8 cx=320 cy=240 (from camera_info /camera/depth/camera_info)"
    assert fields["colour intrinsics"].startswith("fx=525.5")
    assert "/camera/depth/camera_info" not in fields["other topics"]

    registered = open_dataset(redkitchen, load_config(overrides=["source.max_frames=2"]))
    registered.depth_registered = True  # as a TUM folder: one camera, one CameraInfo
    one = tmp_path / f"one-{fmt}{suffix}"
    write_bag(registered, one, format=fmt, colour_camera=bag.colour_camera)
    back = open_source(one, load_config())
    assert back.colour_camera is None and back.camera.fx == 585.0
    assert with_source_colour_camera(load_config(), back).features.colour_focal_scale == 1.0
