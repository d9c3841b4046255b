"""Input checks: each issue is found on frames damaged by slam.perturb's own faults, on real
7-Scenes and synthetic frames, and no issue is raised on the clean frames."""

from __future__ import annotations

import json
import time
from collections import deque
from dataclasses import replace

import numpy as np
import pytest

from slam.config import load_config
from slam.input_checks import InputMonitor, measure
from slam.perturb import PerturbedSource, parse_fault, plan_frames
from slam.sources import open_source

# each pixel fault in its own range of frames, with healthy frames between for the running medians
PIXEL_FAULTS = ["black@20-25", "zero_depth@40-45", "depth_holes:0.3@60-70", "noise:0.05@80-90", "blur:15@100-120", "noise:0.01@140-150"]
EXPECTED = {"black": [[20, 24]], "no_depth": [[40, 44]], "depth_holes": [[60, 69]], "noise": [[80, 89], [140, 149]]}


def _source(path, n):
    return open_source(path, load_config(overrides=[f"source.max_frames={n}"]))


def _monitor_over(frames, config=None):
    mon = InputMonitor(config or load_config().input_checks)
    checks = [mon.check(f) for f in frames]
    return mon, checks


def test_no_false_alarm_on_300_clean_real_frames(redkitchen):
    mon, checks = _monitor_over(_source(redkitchen, 300))
    assert len(checks) == 300
    assert mon.report() == {}
    assert not any(c.skip or c.issues for c in checks)


def test_pixel_faults_found_on_real_frames(redkitchen):
    faults = [parse_fault(s) for s in PIXEL_FAULTS]
    mon, checks = _monitor_over(PerturbedSource(_source(redkitchen, 160), faults, seed=1))
    rep = mon.report()
    for issue, ranges in EXPECTED.items():
        assert rep[issue]["ranges"] == ranges, issue
        assert rep[issue]["frames"] == sum(b - a + 1 for a, b in ranges)
        assert rep[issue]["description"]
    # real Kinect frames are already soft: a 15 px motion blur is found on most of its frames
    blurred = [i for i, c in enumerate(checks) if "blur" in c.issues]
    assert all(100 <= i < 120 for i in blurred) and len(blurred) >= 15
    assert set(rep) == set(EXPECTED) | {"blur"}
    assert not any(c.skip for c in checks)


def test_stamp_faults_on_real_frames(redkitchen):
    n = 200
    faults = [parse_fault(s) for s in ("drop:0.1", "duplicate:0.05", "reorder:0.05@100-")]
    src = PerturbedSource(_source(redkitchen, n), faults, seed=1)
    plan = plan_frames(np.arange(n) / 30.0, src.faults, np.random.default_rng([1, 3]))  # what perturb wrote
    mon, checks = _monitor_over(src)
    skipped = [i for i, c in enumerate(checks) if c.skip]
    # skipped frames are exactly the repeated and backward stamps of the plan
    latest, expected_skip = -1.0, []
    for k, o in enumerate(plan):
        if o.stamp_s <= latest + 1e-9:
            expected_skip.append(k)
        else:
            latest = o.stamp_s
    assert skipped == expected_skip and len(skipped) > 5
    rep = mon.report()
    assert rep["duplicate_stamp"]["frames"] == sum(plan[k] == plan[k - 1] for k in range(1, len(plan)))
    backward = [r[0] for r in rep["out_of_order_stamp"]["ranges"]]
    assert len(backward) >= 5 and min(backward) >= 100 - 25  # reorder only from source frame 100 on
    # every gap the drops left (two or more frame intervals between kept frames) is reported
    kept = [o for o, c in zip(plan, checks) if not c.skip]
    gaps = {k for k in range(1, len(kept)) if kept[k].rgb_index - kept[k - 1].rgb_index >= 2 and kept[k].stamp_s - kept[k - 1].stamp_s > 1.9 / 30}
    kept_index = [k for k, c in enumerate(checks) if not c.skip]
    reported = {kept_index.index(i) for i, c in enumerate(checks) if "stamp_gap" in c.issues}
    assert gaps and gaps - reported <= {1, 2, 3, 4, 5}  # before min_history_frames intervals there is no median yet
    assert reported <= gaps


def test_synthetic_frames_clean_and_damaged(small_synth):
    clean, checks = _monitor_over(_source(small_synth, 360))
    assert clean.report() == {} and len(checks) >= 200
    faults = [parse_fault(s) for s in PIXEL_FAULTS + ["blur:9@160-180"]]
    mon, _ = _monitor_over(PerturbedSource(_source(small_synth, 200), faults, seed=1))
    rep = mon.report()
    for issue, ranges in EXPECTED.items():
        assert rep[issue]["ranges"] == ranges, issue
    assert rep["blur"]["ranges"] == [[100, 119], [160, 179]]  # the synthetic frames are sharp: every blurred frame found


def test_saturated_and_thresholds_from_config(redkitchen):
    frames = list(_source(redkitchen, 12))
    white = [replace(f, rgb=np.full_like(f.rgb, 255)) if 8 <= f.index < 10 else f for f in frames]
    mon, checks = _monitor_over(white)
    assert [c.issues for c in checks[8:10]] == [("saturated",), ("saturated",)]
    assert mon.report()["saturated"]["ranges"] == [[8, 9]]
    # a threshold above every real frame's mean grey makes every frame "black"
    cfg = load_config(overrides=["input_checks.black_max_grey=200"]).input_checks
    mon, checks = _monitor_over(frames, cfg)
    assert mon.report()["black"]["frames"] == 12
    off = load_config(overrides=["input_checks.enabled=false"]).input_checks
    mon, checks = _monitor_over(PerturbedSource(_source(redkitchen, 12), [parse_fault("black")]), off)
    assert mon.report() == {} and not any(c.issues for c in checks)


def test_lasting_scene_change_is_relearned(redkitchen):
    """A blur that lasts longer than relearn_after_frames becomes the new normal."""
    cfg = load_config(overrides=["input_checks.relearn_after_frames=10"]).input_checks
    src = PerturbedSource(_source(redkitchen, 60), [parse_fault("blur:21@20-")], seed=0)
    mon, checks = _monitor_over(src, cfg)
    flagged = [i for i, c in enumerate(checks) if "blur" in c.issues]
    assert flagged[0] == 20 and 10 <= len(flagged) <= 20 and max(flagged) < 45


def _colour_later(frames, n, start, end):
    """Frames start..end-1 get the colour of n frames later (depth n frames earlier than its
    colour: the opposite of `desync:n`), stamps and depth unchanged; a real re-pairing of frames."""
    ahead: deque = deque()
    for f in frames:
        ahead.append(f)
        if len(ahead) > n:
            g = ahead.popleft()
            yield replace(g, rgb=f.rgb) if start <= g.index < end else g
    yield from ahead


def _desync_frames(checks):
    return [i for i, c in enumerate(checks) if "desync" in c.issues]


def test_desync_found_on_synthetic_frames(small_synth):
    """Depth 3 frames ahead of its colour (slam.perturb's own desync:3) on frames 100-159 of the
    synthetic walk: flagged on most of them with lag +3; colour 3 frames ahead: lag -3; the clean
    walk has its best edge alignment at lag 0 (its clean run has no issue at all:
    test_synthetic_frames_clean_and_damaged)."""
    cfg = load_config().input_checks
    k = cfg.desync_max_lag_frames
    mon = InputMonitor(cfg)
    best = []
    for f in _source(small_synth, 200):
        assert "desync" not in mon.check(f).issues
        if mon.last_lag_scores:
            s = mon.last_lag_scores
            best.append(max(s, key=s.get))
    assert len(best) > 150 and np.mean(np.array(best) == 0) > 0.9
    assert mon.desync_peak_ratio() > cfg.desync_min_peak  # registered depth: one sharp peak

    mon = InputMonitor(cfg)
    checks, own_best = [], []  # each frame's verdict, and its own best lag where it is flagged
    for f in PerturbedSource(_source(small_synth, 200), [parse_fault("desync:3@100-160")], seed=1):
        checks.append(mon.check(f))
        if "desync" in checks[-1].issues:
            s = mon.last_lag_scores
            own_best.append(max(s, key=s.get))
    flagged = _desync_frames(checks)
    assert len(flagged) >= 40 and 100 <= min(flagged) and max(flagged) < 160 + k, flagged
    assert all(abs(b - 3) <= 1 for b in own_best) and np.median(own_best) == 3
    # the odometry's 3D residuals leave out the flagged frames, and those that already vote for a
    # lag before the window agrees (from the desync's 4th frame: its lag needs 3 frames behind it)
    doubted = [i for i, c in enumerate(checks) if not c.depth_trusted]
    assert set(flagged) <= set(doubted) and min(i for i in doubted if i >= 100) <= 104 < min(flagged), doubted
    assert sum(1 for i in doubted if i < 95 or i > 170) <= 5  # the clean frames keep their depth
    rep = mon.report()
    assert set(rep) == {"desync"} and not any(c.skip for c in checks)
    assert rep["desync"]["lag_frames"] == 3 and rep["desync"]["frames"] == len(flagged)
    assert "3 frames later" in rep["desync"]["description"]

    mon, checks = _monitor_over(_colour_later(_source(small_synth, 200), 3, 100, 160))
    flagged = _desync_frames(checks)
    assert len(flagged) >= 40 and 100 <= min(flagged) and max(flagged) < 160 + k, flagged
    assert mon.report()["desync"]["lag_frames"] == -3 and "3 frames earlier" in mon.report()["desync"]["description"]

    # the thresholds are the config's: a lag ratio no frame reaches votes for lag 0 only
    strict = load_config(overrides=["input_checks.desync_lag_ratio=50"]).input_checks
    mon, checks = _monitor_over(PerturbedSource(_source(small_synth, 200), [parse_fault("desync:3@100-160")], seed=1), strict)
    assert _desync_frames(checks) == [] and mon.report() == {}


def test_carried_lag_is_paired_by_geometry(small_synth):
    """A lag of 3 carried over frames without depth-edge evidence (FrameCheck.depth_lag_scored
    False), with the motion prior's agreement with the last frame's depth deciding
    (slam/pipeline/resync.py): during desync:3@100-160 every such frame is still given the depth
    delivered 3 frames before it, its own instant's; after the delay (160-190) every one keeps its
    own depth. The motion prior here is the ground truth's velocity of the last two frames."""
    from frontend.fallback_check import FallbackChecker
    from frontend.features import FeatureExtractor
    from slam.input_checks import FrameCheck
    from slam.pipeline.reading import ReadFrame
    from slam.pipeline.resync import DepthResync
    from slam.se3 import invert

    config = load_config()
    base = _source(small_synth, 195)
    gt = base.ground_truth.T_world_cam
    clean = {f.index: f.depth_m for f in _source(small_synth, 195)}
    extractor = FeatureExtractor(config.features, base.camera)
    checker = FallbackChecker(config.odometry, base.camera)
    resync = DepthResync(config.input_checks.desync_max_lag_frames, True, config.input_checks.desync_geometry_margin)
    carried = FrameCheck(False, (), False, 3, depth_lag_scored=False)
    repaired, kept, previous = [], [], None
    for f in PerturbedSource(_source(small_synth, 195), [parse_fault("desync:3@100-160")], seed=1):
        i = f.index
        item = ReadFrame(f, extractor.extract(f.rgb, f.depth_m), 0.0)
        if not (105 <= i < 190) or previous is None:
            resync.apply(item, 0, extractor)
        else:
            T_cam_last = invert(invert(gt[i - 2]) @ gt[i - 1])  # the prior: the last two frames' motion again
            agreement = lambda depth_m: checker.depth_agreement(previous, depth_m, T_cam_last)  # noqa: E731
            out, own_instant = resync.apply(item, carried.depth_lag_frames, extractor, agreement)
            assert own_instant
            (kept if out is item else repaired).append(i)
            assert np.array_equal(out.frame.depth_m, clean[i]) or 160 <= i < 163, i  # 160-162: both are
        previous = clean[i]  # the last frame's depth, as paired right
    assert [i for i in repaired if i < 160] == list(range(105, 160))
    assert [i for i in kept if i >= 163] == list(range(163, 190))
    assert resync.kept_by_geometry == kept
    assert resync.kept_since(105) and resync.kept_since(kept[-1]) and not resync.kept_since(kept[-1] + 1)


def test_a_delay_first_seen_after_walls_says_where_it_may_have_begun(small_synth):
    """Frames 64-75 of the walk face walls with too few depth edges to score a lag. A delay that
    begins among them (desync:2@66-130) is seen at the first frame with evidence, which says that
    it may have begun at the first frame after the last one with evidence
    (FrameCheck.lag_unseen_from: slam/pipeline/doubt.py withdraws the dense edges since); one that
    ends among them is said so too. A delay that begins and ends where it is seen at once
    (desync:2@100-160), and the clean walk, say nothing."""
    mon, checks = _monitor_over(PerturbedSource(_source(small_synth, 140), [parse_fault("desync:2@66-130")], seed=1))
    said = [(i, c.lag_unseen_from) for i, c in enumerate(checks) if c.lag_unseen_from is not None]
    assert len(said) == 1, said
    at, since = said[0]
    assert 66 < at <= 80 and since <= 66 < at and checks[at].depth_lag_frames == 2
    assert checks[since - 1].depth_lag_scored and not any(c.depth_lag_scored for c in checks[since:at])
    for faults in ([parse_fault("desync:2@100-160")], []):
        _, checks = _monitor_over(PerturbedSource(_source(small_synth, 170), faults, seed=1))
        assert all(c.lag_unseen_from is None for c in checks)
    # and a delay that ends among them (desync:2@40-70): its lag, carried over them, may have outlasted it
    _, checks = _monitor_over(PerturbedSource(_source(small_synth, 110), [parse_fault("desync:2@40-70")], seed=1))
    said = [(i, c.lag_unseen_from) for i, c in enumerate(checks) if c.lag_unseen_from is not None]
    assert len(said) == 1 and said[0][1] <= 70 < said[0][0] <= 85, said
    assert checks[said[0][1]].depth_lag_frames == 2 and checks[said[0][0]].depth_lag_frames == 0
    off = load_config(overrides=["input_checks.desync_doubt_unseen=false"]).input_checks
    _, checks = _monitor_over(PerturbedSource(_source(small_synth, 140), [parse_fault("desync:2@66-130")], seed=1), off)
    assert all(c.lag_unseen_from is None for c in checks)


def test_a_delay_seen_late_has_its_keyframes_repaired_from_where_the_depth_jumped(small_synth, tmp_path):
    """End to end (`slam perturb`, `slam run`) with desync:2@66-130, first seen at frame 74
    after frames without evidence from about 64: the depth stream's jump places the delay's start
    at frame 66 (report.json `onset_frame`). The keyframes made before it keep their dense edges;
    those made later lose theirs (doubted in the saved map) and are given the depth delivered 2
    frames before them and aligned again: each has a dense edge again, and every edge with the
    millimetre sigmas of a dense alignment that touches a keyframe made since frame 64 is within
    5 mm and 0.3 deg of the true relative pose (the withdrawn ones stood on depth 2 frames late)."""
    from scipy.spatial.transform import Rotation

    from slam.maps.format import read_map
    from slam.trajectory import read_tum

    from .conftest import run_slam

    damaged, out = tmp_path / "damaged", tmp_path / "run"
    assert run_slam("perturb", small_synth, damaged, "--fault", "desync:2@66-130", "--seed", "0").returncode == 0
    res = run_slam("run", "--dataset", damaged, "--out", out, "--set", "source.max_frames=140")
    assert res.returncode == 0, res.stderr[-2000:]
    [entry] = json.loads((out / "report.json").read_text())["depth_resync"]["withdrawn"]
    assert entry["from_frame"] <= 66 < entry["seen_at_frame"] <= 80 and entry["onset_frame"] == 66
    assert entry["repaired"] and set(entry["repaired"]) <= set(entry["keyframes"]) and entry["repaired_edges"] >= 1
    assert entry["odometry_edges_restored"] + entry["keyframe_edges"] >= 1  # the late-paired edges were taken out
    kf_traj, gt = read_tum(out / "keyframes.tum"), read_tum(damaged / "groundtruth.txt")
    first_s = gt.stamps_s[0]
    lines = (out / "graph.g2o").read_text().splitlines()
    vertices = [int(p[1]) for p in (l.split() for l in lines if l.startswith("VERTEX"))]
    frame_of = {v: round((s - first_s) * 15) for v, s in zip(vertices, kf_traj.stamps_s)}
    since = {v for v, f in frame_of.items() if entry["from_frame"] <= f < entry["seen_at_frame"]}
    assert since == set(entry["keyframes"]) | set(entry["kept"])
    assert all(frame_of[v] < 66 for v in entry["kept"]) and all(frame_of[v] >= 68 for v in entry["repaired"])
    saved = {k.kf_id: k.depth_trusted for k in read_map(out / "map").keyframes}
    assert not any(saved[k] for k in entry["keyframes"])  # the saved map says their (lifted) depth is doubted
    T_gt = {v: gt.T_world_cam[int(np.argmin(np.abs(gt.stamps_s - kf_traj.stamps_s[i])))] for i, v in enumerate(vertices)}
    realigned = set()
    for p in (l.split() for l in lines if l.startswith("EDGE")):
        a, b = int(p[1]), int(p[2])
        info = np.array(p[10:31], float)
        dense = (1 / np.sqrt(info[[0, 6, 11]])).min() <= 0.003  # translation sigmas, m
        if dense and (a in since or b in since):
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = Rotation.from_quat(np.array(p[6:10], float)).as_matrix(), np.array(p[3:6], float)
            err = np.linalg.inv(np.linalg.inv(T_gt[a]) @ T_gt[b]) @ T
            assert np.linalg.norm(err[:3, 3]) < 0.005 and np.degrees(np.arccos(np.clip((np.trace(err[:3, :3]) - 1) / 2, -1, 1))) < 0.3, p[:3]
            realigned |= {a, b}
    assert set(entry["repaired"]) <= realigned


def test_desync_depth_is_repaired_with_its_colour(small_synth):
    """With depth 3 frames ahead of its colour on frames 100-159 (desync:3), the frames whose own
    vote finds the lag are given the depth delivered 3 frames before them, which is the clean
    walk's depth of their own instant, and their keypoints are lifted with it; no clean frame is
    given another's depth (slam/pipeline/resync.py)."""
    from frontend.features import FeatureExtractor
    from slam.pipeline.reading import ReadFrame
    from slam.pipeline.resync import DepthResync

    config = load_config()
    clean = {f.index: f for f in _source(small_synth, 200)}
    extractor = FeatureExtractor(config.features, next(iter(clean.values())).camera)
    mon, resync = InputMonitor(config.input_checks), DepthResync(config.input_checks.desync_max_lag_frames)
    own_instant = set()  # frames processed with the depth taken with their colour
    for f in PerturbedSource(_source(small_synth, 200), [parse_fault("desync:3@100-160")], seed=1):
        check = mon.check(f)
        item, _ = resync.apply(ReadFrame(f, extractor.extract(f.rgb, f.depth_m), 0.0), check.depth_lag_frames, extractor)
        if not np.array_equal(item.frame.depth_m, clean[f.index].depth_m):
            continue
        own_instant.add(f.index)
        if f.index in resync.resynced_frames[-1:]:  # given the depth of its instant: lifted with it
            expected = extractor.extract(f.rgb, clean[f.index].depth_m)
            assert np.array_equal(item.features.has_depth, expected.has_depth)
            assert np.allclose(item.features.points_cam_m[expected.has_depth], expected.points_cam_m[expected.has_depth])
    fault = set(range(100, 160))
    assert len(own_instant & fault) >= 50  # of 60; without the re-pairing none
    assert set(clean) - fault <= own_instant  # a clean frame keeps its own depth (or is given an equal one)
    assert len(resync.resynced_frames) >= 50 and all(100 <= i < 165 for i in resync.resynced_frames)
    off = DepthResync(config.input_checks.desync_max_lag_frames, enabled=False)  # input_checks.desync_resync=false
    first, second = (ReadFrame(clean[i], extractor.extract(clean[i].rgb, clean[i].depth_m), 0.0) for i in (120, 121))
    off.apply(first, 0, extractor)
    assert off.apply(second, 1, extractor) == (second, False) and off.resynced_frames == []


def test_desync_not_judged_on_unregistered_7scenes_depth(redkitchen):
    """7-Scenes depth is not registered to colour: no lag gives a sharp alignment peak, so the
    test is never judged there, clean (no false alarm) or 3 frames out of step (a known gap)."""
    cfg = load_config().input_checks
    mon, checks = _monitor_over(_source(redkitchen, 150))
    assert not _desync_frames(checks) and mon.report() == {}
    assert mon.desync_peak_ratio() < cfg.desync_min_peak
    mon, checks = _monitor_over(PerturbedSource(_source(redkitchen, 150), [parse_fault("desync:3@30-150")], seed=1))
    assert not _desync_frames(checks)
    assert mon.desync_peak_ratio() < cfg.desync_min_peak


def test_still_camera_is_no_desync_evidence(small_synth):
    """One frame repeated (new stamps): every lag scores the same, no frame is informative."""
    f = next(iter(_source(small_synth, 1)))
    mon = InputMonitor(load_config().input_checks)
    checks = [mon.check(replace(f, index=i, stamp_s=i / 15)) for i in range(40)]
    assert not any(c.issues for c in checks)
    s = mon.last_lag_scores
    assert s is not None and max(s.values()) == pytest.approx(min(s.values())) and max(s.values()) > 1.5
    assert mon.desync_peak_ratio() is None  # nothing informative seen


def test_measure_is_cheap_on_a_vga_frame(redkitchen):
    """Not a timing target (that is benchmarks/faults.py), a guard against an accidental
    full-resolution float pipeline: 640x480 must measure in a few milliseconds even on a busy machine."""
    f = next(iter(_source(redkitchen, 1)))
    cfg = load_config().input_checks
    t0 = time.perf_counter()
    for _ in range(20):
        measure(f.rgb, f.depth_m, cfg)
    assert (time.perf_counter() - t0) / 20 < 5e-3


@pytest.mark.parametrize("stamps,skips,issues", [
    ([0.0, 0.1, 0.1, 0.2], [False, False, True, False], [(), (), ("duplicate_stamp",), ()]),
    ([0.0, 0.1, 0.05, 0.2], [False, False, True, False], [(), (), ("out_of_order_stamp",), ()]),
])  # fmt: skip
def test_stamp_rules(redkitchen, stamps, skips, issues):
    f = next(iter(_source(redkitchen, 1)))
    mon = InputMonitor(load_config().input_checks)
    checks = [mon.check(replace(f, index=i, stamp_s=s)) for i, s in enumerate(stamps)]
    assert [c.skip for c in checks] == skips
    assert [c.issues for c in checks] == issues


def test_the_frame_where_the_depth_stream_jumped_places_an_unseen_lag_change():
    """`UnseenStretch.onset` (slam/pipeline/doubt.py) on the agreements measured on the default
    walk with desync:2@66-130 (frames 65-73: 0.74 at frame 66 against 0.99-0.998): frame 66. A
    stretch where every frame agrees alike (no jump shows) places the change where the last
    frame's own depth agrees at least as well as the frame's (the depth changed least: frame
    178 of the seed-1 house's desync:1@180-240, 0.9956 against 0.9962), else nowhere. Records
    go once enough frames with evidence followed. A lag rise seen as it happened names the frames
    of the rise that had no depth of their own instant (`note_lag`)."""
    from slam.config import InputChecksConfig
    from slam.pipeline.doubt import UnseenStretch

    config = InputChecksConfig()
    s = UnseenStretch(config)
    for i, a in zip(range(65, 74), (0.9981, 0.7415, 0.9976, 0.9979, 0.9958, 0.9964, 0.9971, 0.9943, 0.9931)):
        s.note_frame(i, (a, a - 0.1))
    assert s.onset(64, 74) == 66 and s.onset(67, 74) is None  # frames 67-73: moving, no jump
    s = UnseenStretch(config)
    for i, (a, b) in enumerate([(0.9973, 0.9965), (0.9978, 0.9971), (0.9956, 0.9962), (0.9975, 0.9761), (0.998, 0.9969)], start=176):
        s.note_frame(i, (a, b))
    assert s.onset(176, 181) == 178
    s.note_frame(181, None)
    s.note_keyframe(7, np.zeros((2, 2, 3), np.uint8), {178: np.ones((2, 2), np.float32)})
    assert s.repaired(7, 178) is not None and s.repaired(7, 179) is None
    for i in range(182, 182 + s.forget_after):
        s.note_frame(i, None)
    assert s.onset(176, 181) is None and s.repaired(7, 178) is None
    # a rise seen as it happened (the seed-1 house's desync:3@120-180 votes, all with evidence,
    # the delivered depth jumping at frame 120): once lag 3 is confirmed at frame 124, frames
    # 120-122 are the ones without depth of their instant; with no jump shown, none is named
    def said(lags, scored=lambda i: True, jump_at=120):
        s = UnseenStretch(config)
        out = {i: s.note_lag(i, lag, scored(i), 0.7 if i == jump_at else 0.99) for i, lag in zip(range(115, 115 + len(lags)), lags)}
        return {i: g for i, g in out.items() if g is not None}

    assert said((0, 0, 0, 0, 0, 2, 0, 0, 3, 3, 3, 3)) == {124: (120, 123)}
    assert said((0, 0, 0, 0, 0, 1, 1, 1)) == {121: (120, 121)}  # voted at once: frame 120 had none of its own
    assert said((0, 0, 0, 0, 0, 2, 0, 0, 3, 3, 3, 3), jump_at=None) == {}
    assert said((0, 0, 0, 0, 0, 0, 0, 0, 3, 3, 3, 3), scored=lambda i: not 119 <= i <= 121) == {}  # the unseen case's
