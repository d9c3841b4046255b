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

from slam.config import load_config, load_tools_config
from slam.evaluation.loops import evaluate_loops
from slam.evaluation.report import read_loops_csv
from slam.evaluation.trajectory import evaluate_trajectory
from slam.perturb import parse_fault, perturb
from slam.pipeline import run_pipeline
from slam.sources import open_dataset
from slam.trajectory import read_tum
from slam.types import Trajectory



@pytest.fixture(scope="module")
def seq(small_synth):
    return small_synth


def _run(src_dir, out):
    cfg = load_config()
    run_pipeline(open_dataset(src_dir, cfg), cfg, out)
    report = json.loads((out / "report.json").read_text())
    est, gt = read_tum(out / "trajectory.tum"), read_tum(out / "groundtruth.tum")
    ate = evaluate_trajectory(est, gt).ate_rmse_m
    loops = evaluate_loops(read_loops_csv(out / "loops.csv"), read_tum(out / "keyframes.tum"), gt, load_tools_config().evaluation)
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
    """On the clean walk every revisit keyframe closes a loop; those whose bag-of-words
    candidates fail are found by verifying them against the neighbours of the match of the
    keyframe next to them (`loops.expand_neighbours`: score 0, no bag-of-words behind it) — the
    one after a loop by descriptors, the one before (the revisit's first, turned 40 deg from its
    partner) by projection from the pose the loop gives it (`loops.expand_backward`) — and they
    are true."""
    report, _, _, loops = clean
    accepted = [d for d in report["loops"]["decisions"] if d["accepted"]]
    partner = {d["query_kf"]: d["match_kf"] for d in accepted}
    expanded = [d for d in accepted if d["score"] == 0.0]
    n = load_config().loops.expand_neighbours
    assert expanded
    for d in expanded:
        q = d["query_kf"]
        near = [partner[k] for k in (q - 1, q + 1) if k in partner and partner[k] is not None]
        assert any(abs(d["match_kf"] - m) <= n for m in near), d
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


def test_kidnap_where_the_fallbacks_would_settle_on_a_wrong_pose(seq, clean, tmp_path):
    """A short version of benchmarks/fault_sweep.py. At frame 100 the camera jumps 30 frames
    (0.7 m); PnP against the keyframe fails, PnP against the previous frame promoted to keyframe
    fits 32 matches near the prediction to a pose 0.2 m from it, and the depth ICP converges near
    the prior on the room's walls: two wrong poses (the first was believed, and the rest of the
    360-frame walk went on 45 cm off). The fallback checks (frontend/fallback_check.py) refuse
    both: the frames from the jump on are lost and reported, none gets a made-up pose, and a new
    segment starts that is as accurate in its own frame as the clean run (this short walk ends
    before it meets the first segment again)."""
    report, est, ate, loops = _damaged(seq, tmp_path, "kidnap:30@100")
    tracking, odo = report["tracking"], report["odometry"]
    (episode,) = tracking["lost_episodes"]
    assert episode["first_frame"] == 100 and episode["outcome"] == "new segment", episode
    assert not any(a <= 100 <= b for a, b in odo["icp_frames"]), odo  # no ICP pose believed at the jump
    refused = {c["kind"] for c in odo["fallback_checks"] if c["frame_index"] == 100 and not c["passed"]}
    assert refused >= {"promoted", "icp"}, odo["fallback_checks"]  # ("weak" too where the first PnP fitted a pose)
    lost = sum(b - a + 1 for a, b in tracking["lost_frames"])
    assert len(est) + lost == report["frames"]  # every frame without a pose is reported
    assert loops.false_positives == 0
    stamps = open_dataset(tmp_path / "bad", load_config()).stamps_s
    gt = read_tum(tmp_path / "run" / "groundtruth.tum")
    for segment in tracking["segments"]:  # each segment in its own frame
        a, b = stamps[segment["first_frame"]], stamps[segment["last_frame"]]
        keep = (est.stamps_s >= a - 1e-6) & (est.stamps_s <= b + 1e-6)
        part = Trajectory(est.stamps_s[keep], est.T_world_cam[keep])
        seg_ate = evaluate_trajectory(part, gt).ate_rmse_m
        assert seg_ate < max(3 * clean[2], clean[2] + 0.01) and seg_ate < 0.05, (segment, seg_ate, clean[2])


def test_blackout_where_a_look_alike_would_relocalise_the_frame(seq, clean, tmp_path):
    """After a 3 s blackout (frames 120-164) the first frame back verifies against keyframe 3
    (frame 23) with 42 inliers at a pose 53 cm and 72 deg from the truth: a look-alike patch. It
    passes the loop verification and the reach bound, and believed it had bent the whole walk
    (43 cm ATE on the 360-frame walk). A relocalisation now also needs a neighbour of its
    keyframe to verify the frame, matched by projection from the implied pose
    (`relocalisation.confirm_neighbours`); the look-alike's neighbours fail their depth check.
    Bound: whatever relocalises is right, and the walk keeps the clean run's accuracy."""
    report, est, ate, loops = _damaged(seq, tmp_path, "black@120-165", "zero_depth@120-165")
    tracking = report["tracking"]
    assert tracking["lost_frames"] == [[120, 164]]
    (episode,) = tracking["lost_episodes"]
    assert episode["outcome"] in ("relocalised", "new segment"), episode
    assert loops.false_positives == 0
    assert ate < clean[2] + 0.01, (ate, clean[2])
