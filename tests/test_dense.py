"""Dense refinement (frontend/dense.py) on a small real synthetic sequence: the refined relative
poses are closer to ground truth than the sparse (PnP) ones, and a far-off guess is refused."""

from __future__ import annotations

import numpy as np
import pytest

from slam.se3 import exp, invert, rotation_angle_rad

from .conftest import small_synth_config


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    """12 frames of the default walk at 320x240, with their ground-truth poses."""
    from slam.config import load_config
    from slam.sources import open_dataset
    from slam.synth import write_sequence
    from slam.trajectory import read_tum

    out = tmp_path_factory.mktemp("dense") / "seq"
    write_sequence(out, small_synth_config(frames=12))
    frames = list(open_dataset(out, load_config()))
    gt = read_tum(out / "groundtruth.tum")
    return frames, list(gt.T_world_cam)


def _aligner(frames, **overrides):
    from frontend.dense import DenseAligner
    from slam.config import load_config

    cfg = load_config().dense.model_copy(update=overrides)
    return DenseAligner(cfg, frames[0].camera)


def _error_cm(T_est, T_gt):
    E = invert(T_gt) @ T_est
    return 100 * float(np.linalg.norm(E[:3, 3])), float(np.degrees(rotation_angle_rad(E)))


@pytest.mark.parametrize("method", ["open3d", "direct"])
def test_dense_frames_closer_to_ground_truth_than_sparse(walk, method):
    """The real ORB + PnP odometry tracks frames 1-11 against keyframe 0 (or later keyframes);
    every dense refinement of a frame's pose in its keyframe (Open3D's, or the direct one of
    frontend/direct.py) beats the sparse pose, and on average by more than 3x."""
    from frontend.features import FeatureExtractor
    from frontend.odometry import VisualOdometry
    from slam.config import load_config

    frames, gt = walk
    cfg = load_config()
    cam = frames[0].camera
    extractor = FeatureExtractor(cfg.features, cam)
    odometry = VisualOdometry(cfg.odometry, cfg.keyframes, cam, depth_camera=cam, depth_noise=cfg.depth_noise)
    dense = _aligner(frames, scale=1.0, refine_frames=True, frame_method=method)
    kf_frame, sparse_cm, dense_cm = {}, [], []
    for f in frames:
        dense.remember_frame(f.index, f.rgb, f.depth_m)
        track = odometry.track(f, extractor.extract(f.rgb, f.depth_m))
        for kf in track.new_keyframes:
            kf_frame[kf.kf_id] = kf.frame_index
            dense.keyframe_edges(kf.kf_id, kf.frame_index, {})
        if track.T_kf_cam is None or kf_frame.get(track.kf_id) == f.index:
            continue
        T_gt = invert(gt[kf_frame[track.kf_id]]) @ gt[f.index]
        r = dense.refine_frame(track.kf_id, f.index, track.T_kf_cam)
        assert r is not None and r.ok, r
        sparse_cm.append(_error_cm(track.T_kf_cam, T_gt)[0])
        dense_cm.append(_error_cm(r.T_target_source, T_gt)[0])
    assert len(dense_cm) >= 8
    sparse_cm, dense_cm = np.array(sparse_cm), np.array(dense_cm)
    assert np.all(dense_cm <= sparse_cm + 0.02), (sparse_cm, dense_cm)
    assert dense_cm.mean() * 3 < sparse_cm.mean(), (sparse_cm, dense_cm)
    # cm; the direct alignment reads 10000 of the keyframe's 76800 pixels (measured: 0.22 cm at most)
    assert dense_cm.max() < {"open3d": 0.2, "direct": 0.3}[method]


def test_dense_keyframe_pair_recovers_perturbed_guess_and_refuses_a_far_one(walk):
    """Frames 0 and 6 as keyframes: from a guess 1.5 cm and 0.5 deg off the ground truth the
    alignment returns it within 1 mm; a guess 12 cm off is not believed (the gate: a correction over dense.max_correction_m)."""
    frames, gt = walk
    dense = _aligner(frames, scale=1.0)
    for i in (0, 6):
        dense.remember_frame(i, frames[i].rgb, frames[i].depth_m)
    dense.keyframe_edges(0, 0, {})
    T_gt = invert(gt[0]) @ gt[6]
    near = T_gt @ exp(np.array([0.005, -0.006, 0.004, 0.009, -0.008, 0.009]))
    res = dense.keyframe_edges(1, 6, {0: near})
    assert res[0].ok
    t_cm, r_deg = _error_cm(res[0].T_target_source, T_gt)
    assert t_cm < 0.1 and r_deg < 0.05, (t_cm, r_deg)
    assert np.all(res[0].sigmas > 0)
    far = T_gt @ exp(np.array([0.0, 0.0, 0.0, 0.12, 0.0, 0.0]))
    r = dense.align(dense.frame_image(6), dense._keyframes[0], far)
    assert not r.ok and r.reason in ("correction", "not converged", "correspondences", "open3d"), r
    np.testing.assert_allclose(r.T_target_source, far)  # the guess is kept


# sigmas (rad x3, m x3) of a PnP pose on a few blurred matches and of a well-matched one, as the
# odometry gives them (covariance x odometry.sigma_scale; seed-1 house, blur:15@120-150)
UNCERTAIN_SIGMAS = np.array([0.044, 0.046, 0.013, 0.168, 0.162, 0.035])
MATCHED_SIGMAS = np.array([0.004, 0.004, 0.002, 0.018, 0.032, 0.008])


def test_alignment_moves_an_uncertain_sparse_pose_beyond_the_fixed_bound(walk):
    """Frame 6, motion-blurred 8 px (slam perturb's blur), as a keyframe against keyframe 0 from
    a guess 9 cm and 1.1 deg off, over dense.max_correction_m (8 cm): with the sigmas of an
    uncertain PnP pose (the correction within dense.correction_sigmas of them) the alignment brings
    it within 5 mm (measured: 2.8 mm, the blur's); with a well-matched pose's sigmas, or none, the same guess is refused and
    kept (frontend/alignment_gate.py)."""
    import cv2

    frames, gt = walk
    blurred = cv2.filter2D(frames[6].rgb, -1, np.full((1, 8), 1.0 / 8, np.float32))
    T_gt = invert(gt[0]) @ gt[6]
    off = T_gt @ exp(np.array([0.0, 0.02, 0.0, 0.09, 0.0, 0.0]))  # a turn about y traded for a shift along x
    assert 8.5 < _error_cm(off, T_gt)[0] < 9.5
    dense = _aligner(frames, scale=1.0)
    dense.remember_frame(0, frames[0].rgb, frames[0].depth_m)
    dense.keyframe_edges(0, 0, {})
    dense.remember_frame(6, blurred, frames[6].depth_m)
    res = dense.keyframe_edges(1, 6, {0: off}, UNCERTAIN_SIGMAS)
    assert res[0].ok, res[0]
    t_cm, r_deg = _error_cm(res[0].T_target_source, T_gt)
    assert t_cm < 0.5 and r_deg < 0.1, (t_cm, r_deg)
    source = dense.image(blurred, frames[6].depth_m)
    for sigmas in (MATCHED_SIGMAS, None):
        r = dense.align(source, dense._keyframes[0], off, guess_sigmas=sigmas)
        assert not r.ok and r.reason == "correction", r
        np.testing.assert_allclose(r.T_target_source, off)


def test_alignment_gate_bounds():
    """frontend/alignment_gate.py: with the estimate's sigmas, within `correction_sigmas` of them
    and `correction_sigmas_max_m` (a 5 cm correction of a well-matched estimate is refused, a 9 cm
    one of an uncertain estimate believed); without, within the fixed bounds."""
    from frontend.alignment_gate import correction_believed
    from slam.config import load_config

    c = load_config().dense
    fixed = (c.max_correction_m, c.max_correction_deg)
    tiny = exp(np.array([0.0, 0.002, 0.0, 0.01, 0.0, 0.0]))
    five = exp(np.array([0.0, 0.01, 0.0, 0.05, 0.0, 0.0]))
    nine = exp(np.array([0.0, 0.02, 0.0, 0.09, 0.0, 0.0]))
    far = exp(np.array([0.0, 0.0, 0.0, 0.0, 0.21, 0.0]))  # within 2 of twice the uncertain sigmas, over 20 cm
    assert correction_believed(tiny, *fixed, c, MATCHED_SIGMAS)
    assert not correction_believed(five, *fixed, c, MATCHED_SIGMAS) and correction_believed(five, *fixed, c, None)
    assert correction_believed(nine, *fixed, c, UNCERTAIN_SIGMAS) and not correction_believed(nine, *fixed, c, None)
    assert not correction_believed(far, *fixed, c, UNCERTAIN_SIGMAS * 2)
    off = c.model_copy(update={"correction_sigmas": 0.0})
    assert not correction_believed(nine, *fixed, off, UNCERTAIN_SIGMAS) and correction_believed(five, *fixed, off, MATCHED_SIGMAS)


def test_loop_refined_densely_from_a_pose_the_keyframe_gate_refuses(walk):
    """A loop between keyframes of frames 0 and 11 whose PnP pose is 10 cm and 1.1 deg off (a
    far wall trades rotation for translation, as on the seed-1 house): the loop alignment (its
    own gate, 15 cm) brings it within 1 mm; the gate's constraint keeps the PnP covariance, and
    the edge for after the gate has sigmas tighter than the PnP floors; a keyframe whose images
    were not kept leaves the constraint as it was, with no edge."""
    from frontend.dense import refined_loop
    from slam.types import LoopConstraint

    frames, gt = walk
    dense = _aligner(frames, scale=1.0)
    for kf_id, i in ((0, 0), (1, 11)):
        dense.remember_frame(i, frames[i].rgb, frames[i].depth_m)
        dense.keyframe_edges(kf_id, i, {})
    T_gt = invert(gt[0]) @ gt[11]
    off = T_gt @ exp(np.array([0.0, 0.02, 0.0, 0.10, 0.0, 0.0]))  # rotation about y with translation along x
    assert _error_cm(off, T_gt)[0] > 9.0
    pnp = LoopConstraint(1, 0, off, np.array([0.01] * 3 + [0.02] * 3), 0.5, 80, np.diag([0.01] * 3 + [0.02] * 3) ** 2)
    assert not dense.align(dense.image(frames[11].rgb, frames[11].depth_m), dense._keyframes[0], off).ok  # the keyframe gate
    refined, edge = refined_loop(dense, pnp)
    t_cm, r_deg = _error_cm(refined.T_match_query, T_gt)
    assert t_cm < 0.1 and r_deg < 0.05, (t_cm, r_deg)
    assert refined.covariance is pnp.covariance and refined.sigmas is pnp.sigmas
    assert (edge.from_kf, edge.to_kf) == (0, 1)
    np.testing.assert_array_equal(edge.T_from_to, refined.T_match_query)
    assert np.all(edge.sigmas > 0) and np.all(edge.sigmas < pnp.sigmas / 4)
    assert dense.stats["loops"] == dense.stats["loops_used"] == 1
    unknown = LoopConstraint(2, 0, off, pnp.sigmas, 0.5, 80, pnp.covariance)
    same, no_edge = refined_loop(dense, unknown)
    assert same is unknown and no_edge is None


def test_downsampled_depth_keeps_pixel_centres():
    """A depth ramp downsampled by 2 equals the ramp at the 2x2 blocks' centres (area mean, not
    the top-left pixel), and a block across a depth edge is dropped."""
    from frontend.depth_images import downsample_depth

    u = np.arange(64, dtype=np.float32)
    ramp = np.tile(1.0 + 0.01 * u, (48, 1))
    small = downsample_depth(ramp, 32, 24, 0.05)
    np.testing.assert_allclose(small[0], 1.0 + 0.01 * (2 * np.arange(32) + 0.5), atol=1e-5)
    step = ramp.copy()
    step[:, 33:] += 1.0
    assert downsample_depth(step, 32, 24, 0.05)[0, 16] == 0.0


def test_slam_run_with_dense_refinement_is_closer_to_ground_truth(tmp_path):
    """`slam run` on 40 frames of the walk at 320x240: with dense keyframes and frames aligned at
    full resolution (the default's 320x240 pixels for 640x480 input) and the gate widened to
    8 cm / 3 deg (the sparse keyframe edges of these small images are 2.6-4.7 cm off, which the
    default 3 cm gate refuses to correct), every keyframe pair and frame is aligned and believed
    (report.json `dense`) and the trajectory's ATE is under a fifth of the sparse run's
    (measured: 2.01 -> 0.06 cm)."""
    import json

    from slam.evaluation.trajectory import evaluate_trajectory
    from slam.synth import write_sequence
    from slam.trajectory import read_tum

    from .conftest import run_slam

    seq = tmp_path / "seq"
    write_sequence(seq, small_synth_config(frames=40))
    ate = {}
    for name, sets in (("sparse", ["dense.enabled=false"]), ("dense", ["dense.refine_frames=true", "dense.scale=1.0",
                                                                     "dense.max_correction_m=0.08", "dense.max_correction_deg=3"])):
        out = tmp_path / name
        args = ["run", "--dataset", seq, "--out", out, "--detector", "none", "--set", "bundle.enabled=false"]
        res = run_slam(*args, *(x for s in sets for x in ("--set", s)))
        assert res.returncode == 0, res.stderr
        m = evaluate_trajectory(read_tum(out / "trajectory.tum"), read_tum(out / "groundtruth.tum"))
        ate[name] = m.ate_rmse_m
        report = json.loads((out / "report.json").read_text())
        if name == "dense":
            d = report["dense"]
            assert d["enabled"] and d["keyframe_pairs"] >= 3 and d["keyframe_pairs_used"] == d["keyframe_pairs"], d
            assert d["frames_used"] >= 30 and d["extra_edges"] >= 1, d
            assert report["stage_ms"]["dense"] > 0
        else:
            assert report["dense"] == {"enabled": False}
    assert ate["dense"] < 0.2 * ate["sparse"], ate


def test_dense_runs_do_not_depend_on_the_thread_count(tmp_path):
    """`slam run` with dense keyframes believed, under OMP_NUM_THREADS=1 and =2 (a 1-CPU Ray task
    against a 2-core machine): byte-identical trajectories. Open3D's odometry sums pixels with
    OpenMP reductions whose rounding follows the thread count; frontend/dense.py runs it on one
    thread (before that, these two runs differed from the first keyframe pair on)."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    from slam.synth import write_sequence

    seq = tmp_path / "seq"
    write_sequence(seq, small_synth_config(frames=24))
    exe = Path(sys.executable).parent / "slam"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "slam.cli"]
    for threads in ("1", "2"):
        args = ["run", "--dataset", str(seq), "--out", str(tmp_path / threads), "--detector", "none",
                "--set", "dense.scale=1.0", "--set", "bundle.enabled=false"]
        res = subprocess.run(cmd + args, capture_output=True, text=True, timeout=600, env=dict(os.environ, OMP_NUM_THREADS=threads))
        assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "1" / "report.json").read_text())["dense"]["keyframe_pairs_used"] >= 1
    assert (tmp_path / "1" / "trajectory.tum").read_bytes() == (tmp_path / "2" / "trajectory.tum").read_bytes()


def test_depth_resampled_onto_the_colour_grid_along_the_rays():
    """A colour pixel reads the depth where its ray meets the depth image (zero baseline): with the
    depth camera's focal length 1.1x the colour camera's, colour pixel u reads depth pixel
    cx + 1.1 (u - cx); the same cameras give the same (cached) grid."""
    from frontend.depth_images import depth_on_colour_grid
    from slam.types import CameraIntrinsics

    depth_cam = CameraIntrinsics(110.0, 110.0, 40.0, 30.0, 80, 60)
    colour = CameraIntrinsics(100.0, 100.0, 40.0, 30.0, 80, 60)
    u, v = np.meshgrid(np.arange(80, dtype=np.float32), np.arange(60, dtype=np.float32))
    depth = (1.0 + u / 100.0 + v / 1000.0).astype(np.float32)  # encodes the depth pixel it came from
    out = depth_on_colour_grid(depth, depth_cam, colour)
    assert out[30, 40] == depth[30, 40]
    assert out[30, 70] == depth[30, round(40 + 1.1 * 30)] and out[50, 40] == depth[round(30 + 1.1 * 20), 40]
    assert out[30, 12] == depth[30, round(40 - 1.1 * 28)]  # 9.2 -> 9 (no pixel at a rounding edge)
    assert np.array_equal(depth_on_colour_grid(depth, depth_cam, colour), out)
    assert depth_on_colour_grid(depth, colour, colour) is depth
