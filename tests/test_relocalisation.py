"""Tracking loss end to end on the first 200 frames of the default synthetic walk (frames
167-183 revisit the start): a blackout (colour and depth gone for 2 s while the camera turns
60 deg) and a kidnap (60 frames cut: the camera jumps 1.4 m into a part of the room not seen
yet). Lost frames get no pose; relocalisation against the keyframe database is tried on every
frame and fails (nothing seen overlaps), so after `relocalisation.timeout_s` a new map segment
starts, which the revisit merges into the first. Bound: no false loop, and the ATE of the
estimated frames within 1 cm of the clean run's."""

from __future__ import annotations

import json

import pytest

from slam.config import load_config
from slam.evaluation.loops import evaluate_loops
from slam.evaluation.report import read_loops_csv
from slam.evaluation.trajectory import evaluate_trajectory
from slam.perturb import parse_fault, perturb
from slam.pipeline import run_pipeline
from slam.sources import open_dataset
from slam.trajectory import read_tum



@pytest.fixture(scope="module")
def seq(small_synth):
    return small_synth


def _run(src_dir, out):
    cfg = load_config()
    run_pipeline(open_dataset(src_dir, cfg), cfg, out)
    report = json.loads((out / "report.json").read_text())
    est, gt = read_tum(out / "trajectory.tum"), read_tum(out / "groundtruth.tum")
    ate = evaluate_trajectory(est, gt).ate_rmse_m
    loops = evaluate_loops(read_loops_csv(out / "loops.csv"), read_tum(out / "keyframes.tum"), gt, cfg.evaluation)
    return report, est, ate, loops


@pytest.fixture(scope="module")
def clean(seq, tmp_path_factory):
    return _run(seq, tmp_path_factory.mktemp("clean"))


def _damaged(seq, tmp_path, *faults):
    cfg = load_config()
    bad = tmp_path / "bad"
    perturb(open_dataset(seq, cfg), bad, [parse_fault(f) for f in faults], fmt="tum")
    return _run(bad, tmp_path / "run")


def test_clean_revisit_is_followed_loop_by_loop(clean):
    """On the clean walk every revisit keyframe closes a loop; the one whose bag-of-words
    candidates fail is found by verifying it against the neighbours of the previous keyframe's
    match (`loops.expand_neighbours`: score 0, no bag-of-words behind it), and it is true."""
    report, _, _, loops = clean
    accepted = [d for d in report["loops"]["decisions"] if d["accepted"]]
    partner = {d["query_kf"]: d["match_kf"] for d in accepted}
    expanded = [d for d in accepted if d["score"] == 0.0]
    assert expanded and all(d["query_kf"] - 1 in partner for d in expanded)
    assert all(abs(d["match_kf"] - partner[d["query_kf"] - 1]) <= load_config().loops.expand_neighbours for d in expanded)
    assert loops.false_positives == 0 and loops.recall_at_100_precision == 1.0


def test_blackout_frames_get_no_pose_and_tracking_comes_back(seq, clean, tmp_path):
    report, est, ate, loops = _damaged(seq, tmp_path, "black@60-90", "zero_depth@60-90")
    tracking = report["tracking"]
    assert tracking["lost_frames"] == [[60, 89]]
    assert report["frames"] == 200 and len(est) == 170  # no pose made up for the 30 dark frames
    (episode,) = tracking["lost_episodes"]
    assert episode["first_frame"] == 60 and episode["outcome"] == "new segment" and episode["restart_frame"] == 90
    assert len(tracking["merges"]) == 1 and len(tracking["segments"]) == 1  # one map at the end
    assert loops.false_positives == 0
    assert ate < clean[2] + 0.01, (ate, clean[2])


def test_kidnap_relocalises_or_merges_and_keeps_the_map_whole(seq, clean, tmp_path):
    # at frame 40 the camera jumps 60 frames (1.4 m) ahead, into a part of the room not yet seen
    report, est, ate, loops = _damaged(seq, tmp_path, "kidnap:60@40")
    tracking = report["tracking"]
    assert report["frames"] == 140
    (episode,) = tracking["lost_episodes"]
    assert episode["first_frame"] == 40 and episode["outcome"] == "new segment"
    assert episode["relocalisation_tries"] >= 20  # every lost frame was tried against the database
    assert len(tracking["merges"]) == 1 and len(tracking["segments"]) == 1
    assert loops.false_positives == 0
    assert ate < clean[2] + 0.01, (ate, clean[2])
