"""Tests of slam/evaluation: ATE/RPE against evo on the same files, loop precision/recall on
constructed runs from the real 7-Scenes ground truth, and the `slam eval` commands."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from slam.config import load_config, load_tools_config
from slam.errors import InputError
from slam.evaluation.loops import LoopCandidates, evaluate_loops, relative_pose_gap
from slam.evaluation.report import evaluate_run_loops, read_loops_csv
from slam.evaluation.trajectory import associate, evaluate_trajectory
from slam.se3 import umeyama_alignment
from slam.trajectory import read_tum, write_tum
from slam.atomic_files import write_text_atomic
from slam.types import Trajectory

from .conftest import REDKITCHEN, run_slam

EVAL = load_tools_config().evaluation

evo_sync = pytest.importorskip("evo.core.sync")
from evo.core import metrics as evo_metrics  # noqa: E402
from evo.tools import file_interface as evo_files  # noqa: E402


@pytest.fixture(scope="module")
def kitchen_gt() -> Trajectory:
    if not REDKITCHEN.is_dir():
        pytest.skip(f"{REDKITCHEN} is absent (the real 7-Scenes frames live in ../shared)")
    from slam.sources import open_dataset

    gt = open_dataset(REDKITCHEN, load_config()).ground_truth
    assert gt is not None and len(gt) == 1000
    return gt


def _perturbed(gt: Trajectory, seed: int, keep: int | None, jitter_s: float) -> Trajectory:
    """The ground truth with random-walk position/rotation drift, in another world frame, with
    `keep` random poses kept and stamps jittered by up to `jitter_s`."""
    rng = np.random.default_rng(seed)
    idx = np.arange(len(gt)) if keep is None else np.sort(rng.choice(len(gt), keep, replace=False))
    T = gt.T_world_cam[idx].copy()
    T[:, :3, 3] += np.cumsum(rng.normal(0.0, 0.002, (len(idx), 3)), axis=0)
    drift_rot = Rotation.from_rotvec(np.cumsum(rng.normal(0.0, 0.001, (len(idx), 3)), axis=0))
    T[:, :3, :3] = drift_rot.as_matrix() @ T[:, :3, :3]
    G = np.eye(4)
    G[:3, :3] = Rotation.from_euler("xyz", [0.3, -1.0, 2.0]).as_matrix()
    G[:3, 3] = [1.0, 2.0, -3.0]
    stamps = gt.stamps_s[idx] + rng.uniform(-jitter_s, jitter_s, len(idx))
    return Trajectory(stamps, G @ T)


def _evo(gt_path: Path, est_path: Path, *, scale: bool = False):
    """evo's APE (aligned, translation part) and RPE (all pairs) on the files."""
    ref = evo_files.read_tum_trajectory_file(str(gt_path))
    est = evo_files.read_tum_trajectory_file(str(est_path))
    ref, est = evo_sync.associate_trajectories(ref, est, max_diff=0.02)
    aligned = copy.deepcopy(est)
    aligned.align(ref, correct_scale=scale)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, aligned))
    stat = evo_metrics.StatisticsType
    out = {k: ape.get_statistic(getattr(stat, k)) for k in ("rmse", "mean", "median", "max")}
    out["matched"] = est.num_poses

    def rpe(relation, delta):
        r = evo_metrics.RPE(relation, delta=delta, delta_unit=evo_metrics.Unit.frames, all_pairs=True)
        r.process_data((ref, aligned if scale else est))
        return r.get_statistic(stat.rmse)

    return out, rpe


@pytest.mark.parametrize("keep, jitter_s", [(None, 0.0), (800, 0.005)])
def test_ate_and_rpe_equal_evo_on_7scenes(kitchen_gt: Trajectory, tmp_path: Path, keep, jitter_s) -> None:
    est_path, gt_path = tmp_path / "est.tum", tmp_path / "gt.tum"
    write_tum(est_path, _perturbed(kitchen_gt, 1, keep, jitter_s))
    write_tum(gt_path, kitchen_gt)

    ours = evaluate_trajectory(read_tum(est_path), read_tum(gt_path), 0.02, rpe_delta_frames=1)
    ref, rpe = _evo(gt_path, est_path)

    assert ours.matched == ref["matched"] == (keep or 1000)
    assert ours.ate_rmse_m == pytest.approx(ref["rmse"], abs=1e-6)
    assert ours.ate_mean_m == pytest.approx(ref["mean"], abs=1e-6)
    assert ours.ate_median_m == pytest.approx(ref["median"], abs=1e-6)
    assert ours.ate_max_m == pytest.approx(ref["max"], abs=1e-6)
    assert 0.005 < ours.ate_rmse_m < 0.2  # the drift is visible, not aligned away
    P = evo_metrics.PoseRelation
    assert ours.rpe_trans_rmse_m == pytest.approx(rpe(P.translation_part, 1), abs=1e-6)
    assert ours.rpe_rot_rmse_deg == pytest.approx(rpe(P.rotation_angle_deg, 1), abs=1e-6)
    ten = evaluate_trajectory(read_tum(est_path), read_tum(gt_path), 0.02, rpe_delta_frames=10)
    assert ten.rpe_trans_rmse_m == pytest.approx(rpe(P.translation_part, 10), abs=1e-6)
    assert ten.rpe_rot_rmse_deg == pytest.approx(rpe(P.rotation_angle_deg, 10), abs=1e-6)
    if keep is None:  # 30 Hz without gaps: RPE over 1 s is RPE over 30 frames
        assert ours.rpe_time_pairs == 1000 - 30
        assert ours.rpe_time_trans_rmse_m == pytest.approx(rpe(P.translation_part, 30), abs=1e-6)
        assert ours.rpe_time_rot_rmse_deg == pytest.approx(rpe(P.rotation_angle_deg, 30), abs=1e-6)
    if keep is None:  # the aligned estimate's distances to the GT are the per-pose ATE errors
        gap = np.linalg.norm(ours.aligned.positions_m - kitchen_gt.positions_m, axis=1)
        assert np.allclose(gap, ours.ate_errors_m, atol=1e-9)


def _spiral(n: int = 400) -> Trajectory:
    s = np.linspace(0.0, 4 * np.pi, n)
    T = np.repeat(np.eye(4)[None], n, axis=0)
    T[:, :3, 3] = np.stack([np.cos(s), np.sin(s), 0.1 * s], axis=1)
    T[:, :3, :3] = Rotation.from_euler("zyx", np.stack([s, 0.2 * np.sin(s), 0.1 * s], axis=1)).as_matrix()
    return Trajectory(np.arange(n) / 20.0, T)


def test_sim3_alignment_on_a_scaled_spiral_equals_evo(tmp_path: Path) -> None:
    gt = _spiral()
    rng = np.random.default_rng(3)
    T = gt.T_world_cam.copy()
    T[:, :3, 3] = 0.5 * T[:, :3, 3] + rng.normal(0.0, 0.01, (len(gt), 3))  # half scale, noisy
    est = Trajectory(gt.stamps_s.copy(), T)
    write_tum(tmp_path / "est.tum", est)
    write_tum(tmp_path / "gt.tum", gt)

    sim3 = evaluate_trajectory(read_tum(tmp_path / "est.tum"), read_tum(tmp_path / "gt.tum"), with_scale=True)
    se3 = evaluate_trajectory(read_tum(tmp_path / "est.tum"), read_tum(tmp_path / "gt.tum"))
    ref_sim3, _ = _evo(tmp_path / "gt.tum", tmp_path / "est.tum", scale=True)
    ref_se3, _ = _evo(tmp_path / "gt.tum", tmp_path / "est.tum", scale=False)

    assert sim3.scale == pytest.approx(2.0, rel=0.02)
    assert sim3.ate_rmse_m == pytest.approx(ref_sim3["rmse"], abs=1e-6)
    assert se3.ate_rmse_m == pytest.approx(ref_se3["rmse"], abs=1e-6)
    assert sim3.ate_rmse_m < 0.04 < 0.3 < se3.ate_rmse_m  # the scale error dominates without Sim(3)


def test_umeyama_recovers_a_known_transform() -> None:
    rng = np.random.default_rng(0)
    src = rng.normal(size=(50, 3))
    R = Rotation.from_rotvec([0.4, -0.2, 1.1]).as_matrix()
    t = np.array([0.5, -1.0, 2.0])
    R_est, t_est, s = umeyama_alignment(src, (R @ src.T).T + t)
    assert np.allclose(R_est, R, atol=1e-10) and np.allclose(t_est, t, atol=1e-10) and s == 1.0
    _, _, s2 = umeyama_alignment(src, 3.0 * (R @ src.T).T + t, with_scale=True)
    assert s2 == pytest.approx(3.0, abs=1e-10)


def test_association_is_one_to_one_and_greedy_by_time_difference() -> None:
    ia, ib = associate(np.array([0.0, 0.012, 0.1, 0.5]), np.array([0.005, 0.095, 0.115, 0.9]), 0.02)
    # 0.0 and 0.012 both see 0.005: the closer (0.0) takes it; 0.1 takes 0.095 (5 ms) over 0.115
    assert ia.tolist() == [0, 2] and ib.tolist() == [0, 1]


def test_too_few_matches_is_an_error() -> None:
    gt = _spiral()
    late = Trajectory(gt.stamps_s + 100.0, gt.T_world_cam)
    with pytest.raises(ValueError, match="only 0 of 400"):
        evaluate_trajectory(late, gt)


# --- loops ------------------------------------------------------------------------------------

KF_FRAMES = list(range(0, 101, 10)) + [400, 430, 460] + [960, 970, 980, 990]
# (query frame, match frame, score, accepted); truth from the GT poses (checked in the test)
CANDIDATES = [
    (990, 0, 0.9, 1),  # true
    (980, 10, 0.8, 1),  # true, but its estimated pose is 0.3 m off
    (460, 0, 0.7, 1),  # false: too far from frame 0 (checked in the test)
    (970, 20, 0.6, 1),  # true
    (960, 430, 0.5, 0),  # false, rejected by the run
    (960, 30, 0.3, 0),  # true, rejected by the run
]


def _write_run(run_dir: Path, gt: Trajectory, with_gt: bool = True) -> None:
    run_dir.mkdir()
    G = np.eye(4)
    G[:3, :3] = Rotation.from_euler("xyz", [0.1, 0.5, -0.3]).as_matrix()
    G[:3, 3] = [0.2, -0.1, 1.0]
    T = G @ gt.T_world_cam[KF_FRAMES]  # another world frame: relative poses are unchanged
    T[KF_FRAMES.index(980), 0, 3] += 0.3
    write_tum(run_dir / "keyframes.tum", Trajectory(gt.stamps_s[KF_FRAMES].copy(), T))
    if with_gt:
        write_tum(run_dir / "groundtruth.tum", gt)
    rows = ["query_stamp,match_stamp,score,inliers,accepted"]
    for q, m, score, acc in CANDIDATES:
        rows.append(f"{gt.stamps_s[q]:.6f},{gt.stamps_s[m]:.6f},{score},{int(200 * score)},{acc}")
    write_text_atomic(run_dir / "loops.csv", "\n".join(rows) + "\n")


def test_loop_precision_recall_on_7scenes(kitchen_gt: Trajectory, tmp_path: Path) -> None:
    # the premises of the fixture, from the real GT poses
    T = kitchen_gt.T_world_cam
    d, a = relative_pose_gap(T[[990, 980, 970, 960, 460, 960]], T[[0, 10, 20, 30, 0, 430]])
    assert np.all(d[:4] <= 0.75) and np.all(a[:4] <= 45.0)
    assert d[4] > 0.75 or a[4] > 45.0
    assert d[5] > 0.75 or a[5] > 45.0

    _write_run(tmp_path / "run", kitchen_gt)
    ev = evaluate_run_loops(tmp_path / "run", EVAL)

    assert ev.keyframes == ev.keyframes_with_gt == len(KF_FRAMES)
    assert ev.loop_queries == 4  # 960..990 revisit 0..100; 400-460 are < 10 s from each other only
    assert ev.candidates == 6 and ev.accepted == 4 and ev.true_candidates == 4
    assert (ev.true_positives, ev.false_positives) == (3, 1)
    assert ev.precision == pytest.approx(0.75) and ev.recall == pytest.approx(0.75)
    assert ev.curve_thresholds.tolist() == [0.9, 0.8, 0.7, 0.6]
    assert ev.curve_precision.tolist() == pytest.approx([1.0, 1.0, 2 / 3, 0.75])
    assert ev.curve_recall.tolist() == pytest.approx([0.25, 0.5, 0.5, 0.75])
    assert ev.recall_at_100_precision == pytest.approx(0.5)
    assert ev.threshold_at_100_precision == pytest.approx(0.8)
    # pose agreement of accepted loops: 980 -> 10 is 0.3 m off in the estimate
    assert ev.pose_agrees.tolist() == [True, False, True, True, False, False]
    assert ev.pose_error_m[1] == pytest.approx(0.3, abs=0.05)
    assert np.isnan(ev.pose_error_m[4])  # not accepted: not checked


def test_loop_thresholds_are_configurable(kitchen_gt: Trajectory, tmp_path: Path) -> None:
    _write_run(tmp_path / "run", kitchen_gt)
    strict = load_tools_config(overrides=["evaluation.loop_true_max_distance_m=0.2"]).evaluation
    ev = evaluate_run_loops(tmp_path / "run", strict)
    # the revisit is 0.23-0.4 m from the start: nothing is a true loop at 0.2 m
    assert ev.true_positives == 0 and ev.recall_at_100_precision == 0.0


def test_loops_with_nothing_accepted() -> None:
    gt = _spiral()
    cands = LoopCandidates(np.array([15.0]), np.array([0.0]), np.array([0.4]), np.array([30]), np.array([False]))
    ev = evaluate_loops(cands, gt, gt, EVAL)
    assert ev.accepted == 0 and np.isnan(ev.precision) and ev.recall_at_100_precision == 0.0
    assert len(ev.curve_thresholds) == 0


def test_accepted_loops_without_any_true_partner(kitchen_gt: Trajectory, tmp_path: Path) -> None:
    # keyframes from the first 100 frames only: no pair is 10 s apart, so no keyframe has a
    # true loop partner; an accepted candidate is then precision 1 (it is true) with recall NaN
    kf = Trajectory(kitchen_gt.stamps_s[:100:10].copy(), kitchen_gt.T_world_cam[:100:10].copy())
    cands = LoopCandidates(kf.stamps_s[[9]], kf.stamps_s[[0]], np.array([0.9]), np.array([120]), np.array([True]))
    ev = evaluate_loops(cands, kf, kitchen_gt, EVAL)
    assert ev.loop_queries == 0 and ev.accepted == 1 and ev.true_positives == 1
    assert ev.recall_at_100_precision == 0.0 and np.isnan(ev.recall)


def test_loops_csv_errors(tmp_path: Path) -> None:
    bad = tmp_path / "loops.csv"
    bad.write_text("query,match,score\n1,2,3\n")
    with pytest.raises(InputError, match="header must be exactly"):
        read_loops_csv(bad)
    bad.write_text("query_stamp,match_stamp,score,inliers,accepted\n1.0,0.0,0.5,40,maybe\n")
    with pytest.raises(InputError, match="line 2"):
        read_loops_csv(bad)
    bad.write_text("query_stamp,match_stamp,score,inliers,accepted\n")
    assert len(read_loops_csv(bad)) == 0


def test_cli_eval_loops_and_traj(kitchen_gt: Trajectory, tmp_path: Path) -> None:
    run = tmp_path / "run"
    _write_run(run, kitchen_gt)
    res = run_slam("eval", "loops", run)
    assert res.returncode == 0, res.stderr
    assert "recall @ 100% precision  50.0 % (score >= 0.8)" in res.stdout
    png = run / "loops_pr.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    write_tum(tmp_path / "est.tum", _perturbed(kitchen_gt, 2, None, 0.0))
    res = run_slam("eval", "traj", tmp_path / "est.tum", run / "groundtruth.tum")
    assert res.returncode == 0, res.stderr
    ate = evaluate_trajectory(read_tum(tmp_path / "est.tum"), kitchen_gt).ate_rmse_m
    assert f"ATE RMSE        {ate:.6f} m" in res.stdout


def test_cli_errors_are_one_line(kitchen_gt: Trajectory, tmp_path: Path) -> None:
    run = tmp_path / "run"
    _write_run(run, kitchen_gt, with_gt=False)
    res = run_slam("eval", "loops", run)
    assert res.returncode == 2 and res.stderr.count("\n") == 1
    assert "groundtruth.tum" in res.stderr and "--gt" in res.stderr
    res = run_slam("eval", "loops", run, "--gt", tmp_path / "missing.tum")
    assert res.returncode == 2 and "missing.tum: trajectory file does not exist" in res.stderr
    res = run_slam("eval", "loops", run, "--gt", tmp_path)  # a folder (a synthetic sequence) for the file
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "is a folder, not a TUM trajectory file" in res.stderr
    (tmp_path / "far.tum").write_text("1000.0 0 0 0 0 0 0 1\n1001.0 0 0 0 0 0 0 1\n")
    res = run_slam("eval", "traj", tmp_path / "far.tum", run / "keyframes.tum")
    assert res.returncode == 2 and res.stderr.startswith("error: ") and res.stderr.count("\n") == 1
    assert "only 0 of 2" in res.stderr


def _circle_walk(n: int = 120) -> Trajectory:
    """A camera going once round a 1.5 m circle at 30 Hz, looking at its centre, bobbing 10 cm."""
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, 3] = np.stack([1.5 * np.cos(a), 1.5 * np.sin(a), 0.1 * np.sin(3.0 * a)], axis=1)
    T[:, :3, :3] = Rotation.from_euler("zx", np.stack([a + np.pi / 2, np.full(n, 0.2)], axis=1)).as_matrix()
    return Trajectory(np.arange(n) / 30.0, T)


def test_cli_eval_traj_two_references(tmp_path: Path) -> None:
    """`--gt A --gt B`: one row per reference in the given order, each with its own SE(3) ATE,
    Sim(3) ATE and scale; reference B is the walk 12 % larger (a reference with another scale)."""
    truth = _circle_walk()
    rng = np.random.default_rng(3)
    G = np.eye(4)
    G[:3, :3] = Rotation.from_euler("xyz", [0.2, -0.4, 1.1]).as_matrix()
    G[:3, 3] = [0.5, -2.0, 0.3]
    est_T = G @ truth.T_world_cam
    est_T[:, :3, 3] += rng.normal(0.0, 0.004, (len(truth), 3))
    big = truth.T_world_cam.copy()
    big[:, :3, 3] *= 1.12
    write_tum(tmp_path / "est.tum", Trajectory(truth.stamps_s.copy(), est_T))
    write_tum(tmp_path / "a.tum", truth)
    write_tum(tmp_path / "b.tum", Trajectory(truth.stamps_s.copy(), big))

    res = run_slam("eval", "traj", tmp_path / "est.tum", "--gt", tmp_path / "a.tum", "--gt", tmp_path / "b.tum")
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0].split()[:3] == ["reference", "matched", "ATE"]
    rows = [ln.split() for ln in lines[1:3]]
    assert [Path(r[0]).name for r in rows] == ["a.tum", "b.tum"]
    est = read_tum(tmp_path / "est.tum")
    for row, ref in zip(rows, ("a.tum", "b.tum")):
        gt = read_tum(tmp_path / ref)
        se3 = evaluate_trajectory(est, gt, EVAL.association_max_dt_s)
        sim3 = evaluate_trajectory(est, gt, EVAL.association_max_dt_s, with_scale=True)
        assert row[1] == "120"
        assert float(row[2]) == pytest.approx(se3.ate_rmse_m * 100, abs=6e-4)
        assert float(row[3]) == pytest.approx(sim3.ate_rmse_m * 100, abs=6e-4)
        assert float(row[4]) == pytest.approx(sim3.scale, abs=6e-5)
    assert float(rows[0][2]) < 1.0 < float(rows[1][2])  # the 12 % larger reference: 10 cm off in SE(3)
    assert float(rows[1][3]) < 1.0 and float(rows[1][4]) == pytest.approx(1.12, abs=0.01)

    # the positional form with one --gt more is the same table; a missing reference is one line
    res2 = run_slam("eval", "traj", tmp_path / "est.tum", tmp_path / "a.tum", "--gt", tmp_path / "b.tum")
    assert res2.returncode == 0 and res2.stdout == res.stdout
    res = run_slam("eval", "traj", tmp_path / "est.tum", "--gt", tmp_path / "a.tum", "--gt", tmp_path / "none.tum")
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "none.tum" in res.stderr
    res = run_slam("eval", "traj", tmp_path / "est.tum")
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "no reference trajectory" in res.stderr
