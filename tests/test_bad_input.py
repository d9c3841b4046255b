"""Bad input ends with one line naming the file and the problem, exit status 2, no traceback —
and a damaged tail yields the frames before the damage, reported, not fatal."""

from __future__ import annotations

import shutil
import sqlite3

import cv2
import numpy as np
import pytest

from slam.config import load_config
from slam.errors import InputError
from slam.sources import open_source

from .bagtools import BagBuilder, simple_rgbd
from .conftest import run_slam


def assert_one_line_error(res, *needles: str) -> str:
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    err = res.stderr.strip()
    assert "Traceback" not in res.stderr
    assert len(err.splitlines()) == 1, err
    assert err.startswith("error: ")
    for n in needles:
        assert n in err, (n, err)
    return err


@pytest.fixture(params=[True, False], ids=["ros1", "ros2"])
def ros1(request):
    return request.param


def _bag_path(tmp_path, ros1: bool, name: str = "b"):
    return tmp_path / (f"{name}.bag" if ros1 else name)


def test_path_that_does_not_exist(tmp_path):
    missing = tmp_path / "nothing.bag"
    assert_one_line_error(run_slam("info", missing), str(missing), "does not exist")
    assert_one_line_error(run_slam("run", "--bag", missing, "--out", tmp_path / "o"), str(missing), "does not exist")


def test_file_that_is_not_a_bag(tmp_path):
    fake = tmp_path / "notes.bag"
    fake.write_text("these are not the bytes of a bag\n")
    assert_one_line_error(run_slam("info", fake), str(fake), "cannot be opened")
    other = tmp_path / "notes.txt"
    other.write_text("x")
    assert_one_line_error(run_slam("info", other), str(other), "not a bag")


def test_truncated_bag(tmp_path, ros1):
    bag = simple_rgbd(BagBuilder(ros1), n=20).write(_bag_path(tmp_path, ros1))
    target = bag if ros1 else next(bag.glob("*.db3"))
    data = target.read_bytes()
    target.write_bytes(data[: len(data) // 2])
    assert_one_line_error(run_slam("info", bag), str(bag), "cannot be opened")


def test_bag_without_colour_or_depth_lists_its_topics(tmp_path, ros1):
    no_colour = simple_rgbd(BagBuilder(ros1), colour=False).write(_bag_path(tmp_path, ros1, "nc"))
    assert_one_line_error(run_slam("info", no_colour), "no colour image topic", "/camera/depth/image_raw", "/camera/rgb/camera_info")
    no_depth = simple_rgbd(BagBuilder(ros1), depth=False).write(_bag_path(tmp_path, ros1, "nd"))
    assert_one_line_error(run_slam("info", no_depth), "no depth image topic", "/camera/rgb/image_raw")
    ok = simple_rgbd(BagBuilder(ros1)).write(_bag_path(tmp_path, ros1, "ok"))
    assert_one_line_error(run_slam("info", ok, "--rgb-topic", "/nope"), "has no topic /nope", "/camera/rgb/image_raw")


def test_unsupported_encodings(tmp_path, ros1):
    colour = simple_rgbd(BagBuilder(ros1), colour_encoding="yuv422").write(_bag_path(tmp_path, ros1, "c"))
    assert_one_line_error(run_slam("info", colour), str(colour), "unsupported colour encoding 'yuv422'")
    depth = simple_rgbd(BagBuilder(ros1), depth_encoding="8UC1").write(_bag_path(tmp_path, ros1, "d"))
    assert_one_line_error(run_slam("info", depth), str(depth), "unsupported depth encoding '8UC1'")


def test_32fc1_depth_in_metres_with_nan(tmp_path):
    b = BagBuilder(False)
    depth = np.full((48, 64), 1.25, dtype=np.float32)
    depth[0, :5] = np.nan
    for i in range(3):
        b.image("/camera/rgb/image_raw", 1 + i / 30, np.zeros((48, 64, 3), np.uint8), "bgr8")
        b.image("/camera/depth/image_raw", 1 + i / 30, depth, "32FC1")
        b.camera_info("/camera/rgb/camera_info", 1 + i / 30, 50, 50, 32, 24, 64, 48)
    frames = list(open_source(b.write(tmp_path / "f"), load_config()))
    assert len(frames) == 3
    assert frames[0].depth_m[0, 0] == 0.0 and frames[0].depth_m[10, 10] == pytest.approx(1.25)


def test_no_intrinsics_anywhere(tmp_path, ros1, redkitchen):
    bag = simple_rgbd(BagBuilder(ros1), info=False).write(_bag_path(tmp_path, ros1))
    assert_one_line_error(run_slam("info", bag), str(bag), "no intrinsics")
    cfg = tmp_path / "cam.yaml"
    cfg.write_text("camera: {fx: 50, fy: 50, cx: 32, cy: 24, width: 64, height: 48}\n")
    res = run_slam("info", bag, "--config", cfg)
    assert res.returncode == 0 and "(from config)" in res.stdout
    folder = tmp_path / "seven"
    folder.mkdir()
    for ext in ("color.jpg", "depth.png", "pose.txt"):
        shutil.copy(redkitchen / f"frame-000000.{ext}", folder / f"frame-000000.{ext}")
    with pytest.raises(InputError, match="camera-intrinsics.txt"):  # no intrinsics anywhere
        open_source(folder, load_config())
    # the CLI applies config/7scenes.yaml to 7-Scenes folders: its nominal K is the fallback, with
    # the file's two focal lengths
    res = run_slam("info", folder)
    assert res.returncode == 0, res.stderr
    assert "depth intrinsics   fx=575.8 fy=575.8 cx=320 cy=240 (from config, focal length source.sevenscenes_depth_focal_px)" in res.stdout
    assert "colour intrinsics  fx=525.505 fy=525.505 cx=320 cy=240 (from source.sevenscenes_colour_focal_px)" in res.stdout


def test_colour_and_depth_of_different_sizes(tmp_path, ros1, redkitchen):
    bag = simple_rgbd(BagBuilder(ros1), depth_size=(32, 24)).write(_bag_path(tmp_path, ros1))
    assert_one_line_error(run_slam("info", bag), str(bag), "colour is 64x48 but depth is 32x24")
    folder = tmp_path / "seven"
    folder.mkdir()
    shutil.copy(redkitchen / "camera-intrinsics.txt", folder)
    shutil.copy(redkitchen / "frame-000000.color.jpg", folder)
    small = cv2.imread(str(redkitchen / "frame-000000.depth.png"), cv2.IMREAD_UNCHANGED)[::2, ::2]
    cv2.imwrite(str(folder / "frame-000000.depth.png"), small)
    res = run_slam("run", "--dataset", folder, "--out", tmp_path / "out")
    assert_one_line_error(res, "frame-000000.depth.png", "colour is 640x480 but depth is 320x240")


def test_empty_folder_and_unknown_folder(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert_one_line_error(run_slam("info", empty), str(empty), "folder is empty")
    odd = tmp_path / "odd"
    odd.mkdir()
    (odd / "readme.txt").write_text("hi")
    assert_one_line_error(run_slam("info", odd), str(odd), "not a dataset folder")


def test_tum_list_naming_a_missing_image(tmp_path, redkitchen):
    root = tmp_path / "tum"
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    shutil.copy(redkitchen / "frame-000000.color.jpg", root / "rgb" / "1.jpg")
    shutil.copy(redkitchen / "frame-000000.depth.png", root / "depth" / "1.png")
    (root / "rgb.txt").write_text("1.0 rgb/1.jpg\n1.033 rgb/2.jpg\n")
    (root / "depth.txt").write_text("1.0 depth/1.png\n1.033 depth/2.png\n")
    (root / "camera.yaml").write_text("camera: {fx: 585, fy: 585, cx: 320, cy: 240, width: 640, height: 480}\n")
    assert_one_line_error(run_slam("info", root), str(root / "rgb.txt"), "rgb/2.jpg", "does not exist")


def test_unpaired_frames_are_counted_not_used(tmp_path):
    b = simple_rgbd(BagBuilder(True), n=6)
    b.image("/camera/rgb/image_raw", 5.0, np.zeros((48, 64, 3), np.uint8), "rgb8")  # no depth near 5 s
    src = open_source(b.write(tmp_path / "u.bag"), load_config())
    assert len(src) == 6 and src.info().unpaired_rgb == 1
    assert any("no partner" in p for p in src.problems)
    shifted = simple_rgbd(BagBuilder(True), n=6, depth_offset_s=0.015).write(tmp_path / "s.bag")
    assert len(open_source(shifted, load_config())) == 6
    assert_one_line_error(run_slam("info", shifted, "--set", "source.sync_tolerance_s=0.01"), "no colour message", "within 0.01 s")


def _corrupt_ros2_tail(bag, n_bad: int, keep_bytes: int) -> None:
    """Cut the payload of the last `n_bad` colour messages of a ROS2 sqlite bag."""
    db = next(bag.glob("*.db3"))
    con = sqlite3.connect(db)
    tid = con.execute("select id from topics where name = '/camera/rgb/image_raw'").fetchone()[0]
    ids = [r[0] for r in con.execute("select id from messages where topic_id = ? order by timestamp desc limit ?", (tid, n_bad))]
    for mid in ids:
        con.execute("update messages set data = substr(data, 1, ?) where id = ?", (keep_bytes, mid))
    con.commit()
    con.close()


@pytest.mark.parametrize("keep_bytes", [8, 200], ids=["header-cut", "payload-cut"])
def test_corrupt_tail_yields_frames_before_the_damage(tmp_path, keep_bytes):
    bag = simple_rgbd(BagBuilder(False), n=12).write(tmp_path / "damaged")
    _corrupt_ros2_tail(bag, 3, keep_bytes)
    src = open_source(bag, load_config())
    frames = list(src)
    assert len(frames) == 9
    assert any("damaged" in p or "cannot be decoded" in p for p in src.problems), src.problems
    out = tmp_path / "run"
    res = run_slam("run", "--bag", bag, "--out", out)
    assert res.returncode == 0, res.stderr
    import json

    report = json.loads((out / "report.json").read_text())
    assert report["frames"] == 9 and report["problems"]


def test_run_never_silently_overwrites(tmp_path, redkitchen):
    out = tmp_path / "out"
    out.mkdir()
    keep = out / "precious.txt"
    keep.write_text("earlier results")
    res = run_slam("run", "--dataset", redkitchen, "--out", out, "--set", "source.max_frames=2")
    assert_one_line_error(res, str(out), "not empty")
    assert keep.read_text() == "earlier results"


def test_sevenscenes_pose_that_is_not_a_rotation(tmp_path, redkitchen):
    folder = tmp_path / "seven"
    folder.mkdir()
    for ext in ("color.jpg", "depth.png"):
        shutil.copy(redkitchen / f"frame-000000.{ext}", folder / f"frame-000000.{ext}")
    shutil.copy(redkitchen / "camera-intrinsics.txt", folder / "camera-intrinsics.txt")
    T = np.loadtxt(redkitchen / "frame-000000.pose.txt")
    T[:3, :3] *= 2.0
    np.savetxt(folder / "frame-000000.pose.txt", T)
    pose = folder / "frame-000000.pose.txt"
    assert_one_line_error(run_slam("info", folder), str(pose), "not a rotation")
