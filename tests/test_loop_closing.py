"""Loop closing (slam/pipeline/loop_closing.py) driven without a run: the real bag-of-words
detector, geometric verification and GTSAM pose graph, over keyframes that see a synthetic room
(3D points with ORB-like descriptors) from a camera walking a circle twice with drifting odometry."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from backend.graph import LoopVerdict, PoseGraph
from frontend.features import FrameFeatures
from frontend.loops import LoopDetector, VerificationReason
from frontend.odometry import Keyframe
from frontend.pnp import project
from slam.se3 import invert
from slam.config import load_config
from slam.pipeline.clock import StageClock
from slam.pipeline.loop_closing import LoopCloser
from slam.pipeline.records import LOOPS_CSV_HEADER, LoopSource
from slam.types import CameraIntrinsics, OdometryEdge

CAM = CameraIntrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
SIGMAS = np.array([0.01] * 3 + [0.02] * 3)  # rad, m
KF_PER_LAP = 24
DRIFT_DEG, DRIFT_M = 0.25, 0.01


def _room(rng, n=6000):
    """Points on the walls of a 6 m x 6 m room, 2.5 m high, each with its own descriptor."""
    side = rng.integers(0, 4, n)
    s = rng.uniform(-3, 3, n)
    h = rng.uniform(-1.2, 1.2, n)
    p = np.zeros((n, 3))
    p[side == 0] = np.c_[s, h, np.full(n, 3.0)][side == 0]
    p[side == 1] = np.c_[s, h, np.full(n, -3.0)][side == 1]
    p[side == 2] = np.c_[np.full(n, 3.0), h, s][side == 2]
    p[side == 3] = np.c_[np.full(n, -3.0), h, s][side == 3]
    return p, rng.integers(0, 256, size=(n, 32), dtype=np.uint8)


def _pose_on_circle(i: int) -> np.ndarray:
    """T_world_cam of keyframe i: on a 1 m circle, looking outwards (camera y down = world y)."""
    a = 2 * np.pi * i / KF_PER_LAP
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("y", a).as_matrix()
    T[:3, 3] = [np.sin(a), 0.0, np.cos(a)]
    return T


def _keyframe(kf_id, T_world_cam, points, descriptors, rng):
    T_cam_world = invert(T_world_cam)
    uv, z = project(T_cam_world, points, CAM.K)
    seen = (z > 0.3) & (uv[:, 0] >= 0) & (uv[:, 0] < CAM.width) & (uv[:, 1] >= 0) & (uv[:, 1] < CAM.height)
    p_cam = points[seen] @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    n = int(seen.sum())
    feats = FrameFeatures(uv[seen] + rng.normal(0, 0.3, (n, 2)), descriptors[seen], p_cam, np.ones(n, bool),
                          np.ones(n), rng.uniform(1, 2, n))
    return Keyframe(kf_id, 10 * kf_id, float(kf_id), feats)


def _drifting_edge(a, b, T_a, T_b):
    """The odometry edge a -> b with a 0.25 deg yaw and 1 cm error (half its sigmas or less, always the
    same way): the circle drifts open."""
    drift = np.eye(4)
    drift[:3, :3] = Rotation.from_euler("y", DRIFT_DEG, degrees=True).as_matrix()
    drift[:3, 3] = [DRIFT_M, 0.0, 0.0]
    return OdometryEdge(a, b, invert(T_a) @ T_b @ drift, SIGMAS)


def _walk(laps: float, seed: int = 3):
    rng = np.random.default_rng(seed)
    points, descriptors = _room(rng)
    cfg = load_config()
    detector = LoopDetector(cfg.loops, CAM)
    graph = PoseGraph(cfg.backend)
    corrections = []
    decided = []
    clock = StageClock()
    closer = LoopCloser(detector, graph, cfg.loops, cfg.relocalisation, clock=clock,
                        after_correction=[("semantics", lambda: corrections.append(graph.num_loops_accepted))],
                        on_decided=lambda r, stamp_s: decided.append((r.query_kf, r.accepted, stamp_s)))
    truth = {}
    for i in range(int(laps * KF_PER_LAP)):
        truth[i] = _pose_on_circle(i)
        kf = _keyframe(i, truth[i], points, descriptors, rng)
        edge = None if i == 0 else _drifting_edge(i - 1, i, truth[i - 1], truth[i])
        guess = truth[0] if edge is None else graph.pose(i - 1) @ edge.T_from_to
        graph.add_keyframe(i, guess, edge)
        closer.on_keyframe(kf, kf.stamp_s)
    return closer, graph, truth, corrections, decided, clock


def _position_error_m(graph, truth, kf_id):
    return float(np.linalg.norm(graph.pose(kf_id)[:3, 3] - truth[kf_id][:3, 3]))


def test_loop_closer_closes_the_circle_and_records_every_verified_candidate():
    closer, graph, truth, corrections, decided, clock = _walk(1.6)
    records = closer.records
    accepted = [r for r in records if r.accepted]
    assert accepted, "the revisit closed no loop"
    # every accepted loop joins the second lap to the first, about one lap apart
    for r in accepted:
        assert r.query_kf >= KF_PER_LAP - 2 and abs((r.query_kf - r.match_kf) - KF_PER_LAP) <= 3
        assert r.verification == VerificationReason.OK and r.decision.accepted and r.query_frame == 10 * r.query_kf
    # the first loop had to pass the full gate (the drift was there); later ones fit the corrected estimate
    assert accepted[0].decision.verdict == LoopVerdict.CONSISTENT
    assert {r.decision.verdict for r in accepted[1:]} <= {LoopVerdict.FITS_ESTIMATE, LoopVerdict.CONSISTENT}
    # the hooks: one correction per accepted loop, in order; each verified candidate reported once
    assert corrections == list(range(1, len(accepted) + 1))
    assert [(q, a) for q, a, _ in decided] == [(r.query_kf, r.accepted) for r in records if r.verified]
    assert closer.partner[accepted[-1].query_kf] == accepted[-1].match_kf
    # the drift (about 11 cm a lap) is gone where the loops are
    drift_free = PoseGraph(load_config().backend)  # the same keyframes without loops, for comparison
    for i in range(KF_PER_LAP + 1):
        e = None if i == 0 else _drifting_edge(i - 1, i, truth[i - 1], truth[i])
        drift_free.add_keyframe(i, truth[0] if e is None else drift_free.pose(i - 1) @ e.T_from_to, e)
    assert _position_error_m(drift_free, truth, KF_PER_LAP) > 0.08
    assert _position_error_m(graph, truth, KF_PER_LAP) < 0.03
    # the report section and loops.csv rows come from the same records
    report = closer.report()
    assert report["verified"] == len(report["decisions"]) == sum(r.verified for r in records)
    assert report["accepted"] == graph.num_loops_accepted == len(accepted)
    assert len(report["candidates"]) == len(records) == report["verified"] + sum(report["geometric_failures"].values())
    row = accepted[0].csv_row().split(",")
    assert len(row) == len(LOOPS_CSV_HEADER.split(",")) and row[-1] == "true" and float(row[0]) == accepted[0].query_stamp_s
    assert clock.seconds["loops"] > 0 and clock.seconds["backend"] > 0


def test_loop_closer_expands_a_loop_to_the_next_keyframe():
    """A revisit goes on where the last loop left it: the keyframe after an accepted loop, when
    its own candidates close none (here: the bag of words is off for it), is verified against the
    match's neighbours, nearest first (source "expansion")."""
    closer, graph, truth, *_ = _walk(1.3)
    last = max(truth)
    assert closer.partner[last] == last - KF_PER_LAP
    rng = np.random.default_rng(9)
    points, descriptors = _room(np.random.default_rng(3))
    k = last + 1
    truth[k] = _pose_on_circle(k)
    kf = _keyframe(k, truth[k], points, descriptors, rng)
    e = _drifting_edge(k - 1, k, truth[k - 1], truth[k])
    graph.add_keyframe(k, graph.pose(k - 1) @ e.T_from_to, e)
    closer.detector.config = closer.detector.config.model_copy(update={"enabled": False})
    queries = closer.detector.queries
    new = closer.on_keyframe(kf, kf.stamp_s)
    assert closer.detector.queries == queries  # no bag-of-words query
    assert new and all(r.source == LoopSource.EXPANSION and r.query_kf == k for r in new)
    assert new[-1].accepted and new[-1].match_kf in (k - KF_PER_LAP, k - KF_PER_LAP - 1, k - KF_PER_LAP + 1)
    # nearest the previous loop's match first
    m = last - KF_PER_LAP
    assert [abs(r.match_kf - m) for r in new] == sorted(abs(r.match_kf - m) for r in new)


def test_loop_closer_merges_a_new_segment_with_two_agreeing_loops():
    """The second lap starts as a new map segment (as after a tracking loss), 2 m off: its first
    loop into the first lap is held, a second agreeing one merges the segments, and the merged
    keyframes land where they are."""
    rng = np.random.default_rng(5)
    points, descriptors = _room(rng)
    cfg = load_config()
    detector = LoopDetector(cfg.loops, CAM)
    graph = PoseGraph(cfg.backend)
    closer = LoopCloser(detector, graph, cfg.loops, cfg.relocalisation)
    truth = {}
    offset = np.eye(4)
    offset[:3, 3] = [2.0, 0.0, -1.0]
    start = KF_PER_LAP + 2
    for i in range(start + 8):
        truth[i] = _pose_on_circle(i)
        kf = _keyframe(i, truth[i], points, descriptors, rng)
        if i in (0, start):
            graph.add_keyframe(i, truth[i] if i == 0 else offset @ truth[i], None, new_segment=i == start)
        else:
            e = OdometryEdge(i - 1, i, invert(truth[i - 1]) @ truth[i], SIGMAS)
            graph.add_keyframe(i, graph.pose(i - 1) @ e.T_from_to, e)
        closer.on_keyframe(kf, kf.stamp_s)
    assert graph.num_segments == 1 and len(graph.merges) == 1
    held = [r for r in closer.records if r.merge_pending is not None]
    assert held and all(r.accepted and r.merge_pending is False for r in held)  # confirmed, not pending
    assert "confirmed by the loop" in held[0].reason and held[0].decision.verdict == LoopVerdict.MERGE_PENDING
    assert [r.decision.verdict for r in closer.records if r.verified].count(LoopVerdict.MERGED) == 1
    assert _position_error_m(graph, truth, start + 7) < 0.05  # the 2.2 m offset is gone


def _kidnap_walk(seam_links: int):
    """The circle walked once and a half, its keyframes 0.25 s apart (every keyframe "recent" to
    every other for the bag of words' 10 s), with a kidnap: keyframes from `start` on are a new
    map segment, 2 m off, that goes on from 4 keyframes further along the circle and closes it."""
    rng = np.random.default_rng(5)
    points, descriptors = _room(rng)
    cfg = load_config(overrides=[f"relocalisation.merge_seam_links={seam_links}"])
    detector = LoopDetector(cfg.loops, CAM)
    graph = PoseGraph(cfg.backend)
    closer = LoopCloser(detector, graph, cfg.loops, cfg.relocalisation)
    offset = np.eye(4)
    offset[:3, 3] = [2.0, 0.0, -1.0]
    start, jump = 10, 4
    truth = {}
    for i in range(start + KF_PER_LAP):
        truth[i] = _pose_on_circle(i if i < start else i + jump)
        f = _keyframe(i, truth[i], points, descriptors, rng)
        kf = Keyframe(i, f.frame_index, 0.25 * i, f.features)
        if i in (0, start):
            graph.add_keyframe(i, truth[i] if i == 0 else offset @ truth[i], None, new_segment=i == start)
        else:
            e = _drifting_edge(i - 1, i, truth[i - 1], truth[i])
            graph.add_keyframe(i, graph.pose(i - 1) @ e.T_from_to, e)
        closer.on_keyframe(kf, kf.stamp_s)
    return closer, graph, truth, cfg


def test_a_merged_segment_is_tied_along_its_seam_and_by_loops_to_recent_keyframes_of_the_other():
    """After a kidnap the new segment and the old one are joined by the merge's two loops; then
    (a) their other keyframe pairs that the merged poses put near each other are verified for more
    loops (source "merge seam", `relocalisation.merge_seam_links`), and (b) a keyframe of either
    may be a candidate of the other's although recent: no odometry ties them."""
    closer, graph, truth, cfg = _kidnap_walk(seam_links=6)
    assert graph.num_segments == 1 and len(graph.merges) == 1
    seam = [r for r in closer.records if r.source == LoopSource.SEAM]
    accepted = [r for r in seam if r.accepted]
    assert 1 <= len(accepted) <= 6 and len(seam) <= 4 * 6
    ends = [k for r in accepted for k in (r.query_kf, r.match_kf)]
    assert len(ends) == len(set(ends))  # each keyframe in one seam loop at most
    assert all(graph.origin_segment_of(r.query_kf) != graph.origin_segment_of(r.match_kf) for r in accepted)
    # after the merge, bag-of-words loops from the new segment into the old one's recent keyframes
    merged_at = next(i for i, r in enumerate(closer.records) if r.verified and r.decision.verdict == LoopVerdict.MERGED)
    later = [r for r in closer.records[merged_at:] if r.accepted and r.source == LoopSource.BOW
             and graph.origin_segment_of(r.query_kf) != graph.origin_segment_of(r.match_kf)]
    assert later and all(r.query_stamp_s - r.match_stamp_s < cfg.loops.exclude_recent_s for r in later)
    # the two segments' keyframes where they meet are placed right relative to each other (the
    # new one started 2.2 m off)
    near = [(a, b) for a in truth for b in truth if a < b and graph.origin_segment_of(a) != graph.origin_segment_of(b)
            and np.linalg.norm(truth[a][:3, 3] - truth[b][:3, 3]) < 0.75]
    assert len(near) > 20
    for a, b in near:
        err = invert(graph.pose(a)) @ graph.pose(b) @ invert(invert(truth[a]) @ truth[b])
        assert np.linalg.norm(err[:3, 3]) < 0.03
    # without the seam's loops: fewer loops tie the two segments
    closer0, graph0, *_ = _kidnap_walk(seam_links=0)
    assert not any(r.source == LoopSource.SEAM for r in closer0.records)
    assert graph0.num_loops_accepted < graph.num_loops_accepted
