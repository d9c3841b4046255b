"""End to end: `slam run` on the first 150 real 7-Scenes frames (every output file, an ATE bound),
and `slam run --bag` on a bag written by write_bag giving the same trajectory as the folder."""

from __future__ import annotations

import json

import numpy as np
import pytest

from slam.config import load_config
from slam.errors import InputError
from slam.evaluation.trajectory import evaluate_trajectory
from slam.pipeline import LOOPS_CSV_HEADER, run_pipeline
from slam.sources import open_bag, open_dataset
from slam.trajectory import read_tum
from tests.conftest import run_slam

N = 150


@pytest.fixture(scope="module")
def run_dir(redkitchen, tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    res = run_slam("run", "--dataset", redkitchen, "--out", out, "--set", f"source.max_frames={N}", "--detector", "none")
    assert res.returncode == 0, res.stderr
    assert "150 frames" in res.stdout and "keyframes" in res.stdout
    return out


def test_run_writes_every_output(run_dir):
    for name in ("trajectory.tum", "keyframes.tum", "groundtruth.tum", "loops.csv", "graph.g2o", "config.yaml", "report.json"):
        assert (run_dir / name).is_file(), name
    est = read_tum(run_dir / "trajectory.tum")
    gt = read_tum(run_dir / "groundtruth.tum")
    assert len(est) == N and np.allclose(est.stamps_s, gt.stamps_s)
    assert np.allclose(est.stamps_s, np.arange(N) / 30.0, atol=1e-6)
    for line in (run_dir / "trajectory.tum").read_text().splitlines():
        assert len(line.split()) == 8
    kfs = read_tum(run_dir / "keyframes.tum")
    assert 3 <= len(kfs) < N and kfs.stamps_s[0] == 0.0
    assert set(np.round(kfs.stamps_s, 6)) <= set(np.round(est.stamps_s, 6))
    assert (run_dir / "loops.csv").read_text().splitlines()[0] == LOOPS_CSV_HEADER
    g2o = (run_dir / "graph.g2o").read_text()
    assert g2o.count("VERTEX_SE3:QUAT") == len(kfs) and g2o.count("EDGE_SE3:QUAT") >= len(kfs) - 1
    used = load_config([run_dir / "config.yaml"])
    assert used.source.max_frames == N
    # a plain `slam run --dataset` of a 7-Scenes folder runs with config/7scenes.yaml's two cameras
    seven = load_config(["7scenes.yaml"]).source
    assert used.features.colour_focal_scale == pytest.approx(seven.sevenscenes_colour_focal_px / seven.sevenscenes_depth_focal_px)
    report = json.loads((run_dir / "report.json").read_text())
    assert report["frames"] == N and report["keyframes"] == len(kfs)
    by = report["odometry"]["frames_by_method"]
    assert by["init"] == 1 and by["pnp"] + by["icp"] + by["lost"] == N - 1
    assert by["pnp"] >= N - 5  # textured kitchen: visual odometry nearly everywhere
    assert set(report["stage_ms"]) >= {"decode", "features", "odometry", "backend", "loops"}
    assert report["frames_per_second"] > 0 and 0 < report["peak_memory_mb"] < 4096
    # no loop in the first 5 s (the sweep never returns) and none accepted
    assert report["loops"]["accepted"] == 0


def test_run_ate_on_first_frames(run_dir):
    est = read_tum(run_dir / "trajectory.tum")
    gt = read_tum(run_dir / "groundtruth.tum")
    m = evaluate_trajectory(est, gt)
    assert m.matched == N
    assert m.ate_rmse_m < 0.03  # measured 1.9 cm
    # keyframe poses in keyframes.tum are the trajectory's poses at those stamps
    kfs = read_tum(run_dir / "keyframes.tum")
    idx = np.rint(kfs.stamps_s * 30).astype(int)
    assert np.allclose(kfs.T_world_cam, est.T_world_cam[idx], atol=1e-6)


def test_run_refuses_a_used_folder(redkitchen, run_dir):
    cfg = load_config([], ["source.max_frames=3"])
    with pytest.raises(InputError, match="not empty"):
        run_pipeline(open_dataset(redkitchen, cfg), cfg, run_dir)


def test_bag_gives_the_same_trajectory_as_the_folder(redkitchen, tmp_path):
    from slam.sources.bag_writer import write_bag

    cfg = load_config([], ["source.max_frames=40"])
    folder = open_dataset(redkitchen, cfg)
    bag = tmp_path / "kitchen.bag"
    assert write_bag(folder, bag, format="ros1", compressed=False) == 40
    run_pipeline(folder, cfg, tmp_path / "from-folder")
    run_pipeline(open_bag(bag, cfg), cfg, tmp_path / "from-bag")
    a = read_tum(tmp_path / "from-folder" / "trajectory.tum")
    b = read_tum(tmp_path / "from-bag" / "trajectory.tum")
    assert len(a) == len(b) == 40
    assert np.allclose(a.stamps_s, b.stamps_s, atol=1e-6)
    assert np.allclose(a.T_world_cam, b.T_world_cam, atol=1e-9)


def test_same_input_gives_the_same_trajectory(redkitchen, tmp_path):
    """Determinism: two runs in one process on the same frames give bit-identical trajectories,
    keyframes and loops, even with OpenCV's global RNG advanced and its thread count changed in
    between (RANSAC, matching and KISS-ICP must not depend on either)."""
    import cv2

    cfg = load_config([], ["source.max_frames=60"])
    run_pipeline(open_dataset(redkitchen, cfg), cfg, tmp_path / "a")
    cv2.randu(np.zeros((1000, 1), np.float32), 0.0, 1.0)  # advance cv2.theRNG()
    threads = cv2.getNumThreads()
    try:
        cv2.setNumThreads(2)
        run_pipeline(open_dataset(redkitchen, cfg), cfg, tmp_path / "b")
    finally:
        cv2.setNumThreads(threads)
    for name in ("trajectory.tum", "keyframes.tum", "loops.csv", "graph.g2o"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


def test_run_with_detector_records_rerun_and_writes_semantics(redkitchen, tmp_path):
    from tests.conftest import YOLOX

    if not YOLOX.exists():
        pytest.skip(f"{YOLOX} is absent")
    out, rrd = tmp_path / "run", tmp_path / "run.rrd"
    # 60 frames make few keyframes: landmarks seen by 3 of them are confirmed (and logged)
    res = run_slam("run", "--dataset", redkitchen, "--out", out, "--set", "source.max_frames=60",
                   "--set", "landmarks.min_observations=3", "--detector", f"onnx:{YOLOX}", "--rerun", rrd)
    assert res.returncode == 0, res.stderr
    for name in ("landmarks.json", "semantic_map.ply", "report.html", "report.json"):
        assert (out / name).exists(), name
    report = json.loads((out / "report.json").read_text())
    assert report["semantics"]["enabled"] and report["semantics"]["frames_detected"] > 0
    from slam.rerun_log import read_recording_counts

    counts = read_recording_counts(rrd)
    assert counts["/world/camera"] == 60
    assert counts["/world/keyframes"] == report["keyframes"]
    assert counts.get("/world/landmarks", 0) == 1
    # the live semantic map every rerun.map_every_n_keyframes labelled keyframes and after every
    # loop that moved it, then the written semantic_map.ply at the end
    sem = report["semantics"]
    loops = sum(e["trigger"] == "loop" for e in sem["reanchoring"]["events"])
    assert counts.get("/world/map", 0) == 1 + sem["keyframes_labelled"] // 10 + loops
