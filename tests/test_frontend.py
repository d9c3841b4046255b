"""Frontend: PnP on synthetic points, depth lifting, matching, keyframe logic, and odometry (PnP
and the KISS-ICP fallback) on real 7-Scenes frames against their ground truth."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from frontend.features import FeatureExtractor, FrameFeatures, lift_to_3d, match_descriptors
from frontend.icp import DepthICP
from frontend.keyframes import KeyframeSelector
from frontend.odometry import VisualOdometry
from frontend.pnp import pose_chi2, project, sigmas_from_covariance, solve_pnp
from slam import se3
from slam.se3 import invert, rotation_angle_rad
from slam.config import DepthNoiseConfig, FeaturesConfig, KeyframesConfig, OdometryConfig, load_config
from slam.sources import open_dataset
from slam.types import CameraIntrinsics, OdometryEdge

CAM = CameraIntrinsics(585.0, 585.0, 320.0, 240.0, 640, 480)


def _pose(rotvec, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


def _scene(rng, n=300):
    """Points in front of a reference camera and a second camera that sees them."""
    uv = rng.uniform([20, 20], [620, 460], size=(n, 2))
    z = rng.uniform(0.8, 4.0, size=n)
    pts = np.stack([(uv[:, 0] - CAM.cx) / CAM.fx * z, (uv[:, 1] - CAM.cy) / CAM.fy * z, z], axis=1)
    T_cam_ref = _pose([0.05, -0.12, 0.03], [0.10, -0.04, 0.08])
    pix, _ = project(T_cam_ref, pts, CAM.K)
    return pts, pix, T_cam_ref


def test_se3_exp_and_invert():
    xi = np.array([0.3, -0.2, 0.1, 0.5, -1.0, 2.0])
    T = se3.exp(xi)
    assert np.allclose(T[:3, :3], Rotation.from_rotvec(xi[:3]).as_matrix(), atol=1e-12)
    assert np.allclose(invert(T) @ T, np.eye(4), atol=1e-12)
    assert rotation_angle_rad(T) == pytest.approx(np.linalg.norm(xi[:3]), abs=1e-9)


def test_pnp_recovers_known_pose_exactly_with_outliers():
    rng = np.random.default_rng(1)
    pts, pix, T_true = _scene(rng)
    bad = rng.choice(len(pix), size=90, replace=False)  # 30 % gross outliers
    pix = pix.copy()
    pix[bad] += rng.uniform(30, 120, size=(90, 2)) * rng.choice([-1, 1], size=(90, 2))
    res = solve_pnp(pts, pix, CAM.K, reprojection_px=2.0, iterations=200)
    assert res is not None
    err = invert(T_true) @ res.T_cam_ref
    assert np.linalg.norm(err[:3, 3]) < 1e-6
    assert rotation_angle_rad(err) < 1e-7
    assert set(res.inliers.tolist()) == set(range(len(pix))) - set(bad.tolist())


def test_pnp_with_pixel_noise_and_covariance():
    rng = np.random.default_rng(2)
    pts, pix, T_true = _scene(rng, n=400)
    noisy = pix + rng.normal(0, 0.5, size=pix.shape)
    guess = se3.exp(np.array([0.01, -0.01, 0.01, 0.02, 0.01, -0.02])) @ T_true
    res = solve_pnp(pts, noisy, CAM.K, reprojection_px=3.0, T_guess=guess)
    assert res is not None and res.num_inliers >= 395
    err = invert(T_true) @ res.T_cam_ref
    assert np.linalg.norm(err[:3, 3]) < 0.004  # m
    assert np.degrees(rotation_angle_rad(err)) < 0.1
    assert 0.3 < res.rms_px < 0.9
    # the covariance is positive definite and its sigmas bound the actual error at ~3 sigma
    assert np.all(np.linalg.eigvalsh(res.covariance) > 0)
    s = sigmas_from_covariance(res.covariance, 1.0, 0.0 + 1e-12, 1e-12)
    assert np.all(s[3:] < 0.01) and np.all(s[:3] < 0.005)
    assert np.linalg.norm(err[:3, 3]) < 5 * np.linalg.norm(s[3:])
    floored = sigmas_from_covariance(res.covariance, 2.0, 0.01, 0.05)
    assert np.all(floored[:3] >= 0.01) and np.all(floored[3:] >= 0.05)


def test_pnp_refuses_too_few_points():
    rng = np.random.default_rng(3)
    pts, pix, _ = _scene(rng, n=5)
    assert solve_pnp(pts, pix, CAM.K, min_inliers=6) is None


def test_lift_to_3d_plane_and_edges():
    cfg = FeaturesConfig()
    depth = np.full((480, 640), 2.0, dtype=np.float32)
    depth[:, 400:] = 3.0  # a depth step at u = 400
    depth[100:110, 100:110] = 0.0  # a hole
    kps = np.array([[320.0, 240.0], [399.0, 240.0], [500.0, 50.0], [105.0, 105.0], [102.0, 111.0]])
    pts, ok = lift_to_3d(kps, depth, CAM, cfg)
    assert ok.tolist() == [True, False, True, False, False]  # edge, hole and next to the hole: no depth
    assert np.allclose(pts[0], [0.0, 0.0, 2.0])
    assert np.allclose(pts[2], [(500 - 320) / 585 * 3.0, (50 - 240) / 585 * 3.0, 3.0])
    assert np.all(np.isnan(pts[1]))


def test_lift_to_3d_colour_ray_outside_the_depth_image_has_no_depth():
    """A wider colour camera (focal 0.9 x the depth camera's) sees past the depth image's border:
    such a keypoint gets no 3D point (it used to read the border pixel's depth)."""
    cfg = FeaturesConfig(depth_window_px=0)
    colour = CameraIntrinsics(585.0 * 0.9, 585.0 * 0.9, 320.0, 240.0, 640, 480)
    depth = np.full((480, 640), 2.0, dtype=np.float32)
    # u = 5 in colour lies at (5 - 320) / 0.9 + 320 = -30 in the depth image; u = 60 at 31
    kps = np.array([[5.0, 240.0], [60.0, 240.0], [320.0, 470.0]])
    pts, ok = lift_to_3d(kps, depth, CAM, cfg, colour)
    assert ok.tolist() == [False, True, False]  # v = 470 in colour is 496 in depth: outside too
    assert np.allclose(pts[1], [(60 - 320) / (585 * 0.9) * 2.0, 0.0, 2.0])


def test_match_descriptors_ratio_and_uniqueness():
    rng = np.random.default_rng(4)
    a = rng.integers(0, 256, size=(200, 32), dtype=np.uint8)
    b = a.copy()
    flip = rng.integers(0, 32, size=200)
    b[np.arange(200), flip] ^= 0x01  # one bit differs
    perm = rng.permutation(200)
    qi, ti = match_descriptors(a, b[perm], ratio=0.8, max_bits=64)
    assert len(qi) == 200
    assert np.array_equal(perm[ti], qi)
    assert len(set(ti.tolist())) == len(ti)
    # a train descriptor wanted by two queries is given to one only
    qi2, ti2 = match_descriptors(np.vstack([a[:1], a[:1]]), b, ratio=0.8, max_bits=64)
    assert len(qi2) == 1


def test_keyframe_selector_rules():
    c = KeyframesConfig(max_translation_m=0.25, max_rotation_deg=15, min_inliers=100, min_inlier_fraction=0.3,
                        max_frames=50, min_frames=3)
    sel = KeyframeSelector(c)
    I = np.eye(4)
    assert not sel.decide(I, "pnp", 400, 800, 10).new_keyframe
    assert sel.decide(_pose([0, 0, 0], [0.3, 0, 0]), "pnp", 400, 800, 10).reason == "translation"
    assert not sel.decide(_pose([0, 0, 0], [0.3, 0, 0]), "pnp", 400, 800, 2).new_keyframe  # too soon
    assert sel.decide(_pose([0, np.radians(20), 0], [0, 0, 0]), "pnp", 400, 800, 10).reason == "rotation"
    assert sel.decide(I, "pnp", 99, 800, 1).reason == "inliers"  # degrading tracking ignores min_frames
    assert sel.decide(I, "pnp", 200, 800, 10).reason == "overlap"  # 200 < 0.3 * 800 (first frame's inliers)
    assert not sel.decide(I, "pnp", 200, 0, 10).new_keyframe  # no reference yet
    assert sel.decide(I, "pnp", 400, 800, 50).reason == "age"
    assert sel.decide(I, "icp", 0, 800, 3).reason == "tracking"
    assert not sel.decide(I, "icp", 0, 800, 1).new_keyframe


def _frames(path, indices):
    cfg = load_config([], [f"source.max_frames={max(indices) + 1}"])
    src = open_dataset(path, cfg)
    want = set(indices)
    frames = {f.index: f for f in src if f.index in want}
    return src, [frames[i] for i in indices]


def test_odometry_tracks_real_frames_against_ground_truth(redkitchen):
    src, frames = _frames(redkitchen, list(range(0, 60)))
    cfg = load_config()
    fe = FeatureExtractor(cfg.features, src.camera)
    vo = VisualOdometry(cfg.odometry, cfg.keyframes, src.camera)
    kf_world = {}
    est = []
    for f in frames:
        feats = fe.extract(f.rgb, f.depth_m)
        assert len(feats) > 500 and feats.num_with_depth > 300
        r = vo.track(f, feats)
        for e in r.edges:
            kf_world[e.to_kf] = kf_world[e.from_kf] @ e.T_from_to
            assert e.sigmas.shape == (6,) and np.all(e.sigmas[:3] >= cfg.odometry.min_sigma_rot_rad)
        if r.method == "init":
            kf_world[r.kf_id] = np.eye(4)
        else:
            assert r.method == "pnp" and r.inliers >= cfg.odometry.min_inliers
        est.append(kf_world[r.kf_id] @ r.T_kf_cam)
    gt = src.ground_truth.T_world_cam[:60]
    assert len(kf_world) >= 2  # the camera moved enough for a new keyframe
    T_gt = invert(gt[0]) @ gt[59]
    err = invert(T_gt) @ est[59]
    assert np.linalg.norm(T_gt[:3, 3]) > 0.1  # it really moved
    assert np.linalg.norm(err[:3, 3]) < 0.03  # m, after 2 s of motion (measured 1.4 cm)
    assert np.degrees(rotation_angle_rad(err)) < 2.5  # measured 1.6 deg (7-Scenes GT is of the depth camera)


def test_icp_fallback_on_real_depth(redkitchen):
    src, (a, b) = _frames(redkitchen, [0, 25])
    cfg = load_config()
    gt = src.ground_truth.T_world_cam
    T_gt = invert(gt[0]) @ gt[25]
    icp = DepthICP(cfg.odometry, src.camera)
    T = icp.register(0, a.depth_m, b.depth_m, np.eye(4), np.eye(4))
    assert T is not None
    err = invert(T_gt) @ T
    assert np.linalg.norm(T_gt[:3, 3]) > 0.03
    assert np.linalg.norm(err[:3, 3]) < 0.02
    assert np.degrees(rotation_angle_rad(err)) < 1.5
    # a depth image with too few points is refused
    assert icp.register(0, a.depth_m, np.zeros_like(b.depth_m), np.eye(4), np.eye(4)) is None


def test_odometry_falls_back_to_icp_without_features(redkitchen):
    src, frames = _frames(redkitchen, [0, 4, 8])
    cfg = load_config()
    fe = FeatureExtractor(cfg.features, src.camera)
    vo = VisualOdometry(cfg.odometry, cfg.keyframes, src.camera)
    none = FrameFeatures(np.zeros((0, 2)), np.zeros((0, 32), np.uint8), np.zeros((0, 3)), np.zeros(0, bool), np.zeros(0), np.zeros(0))
    assert vo.track(frames[0], fe.extract(frames[0].rgb, frames[0].depth_m)).method == "init"
    r1 = vo.track(frames[1], none)  # a "bare wall": no keypoints at all
    r2 = vo.track(frames[2], none)
    assert r1.method == "icp" and r2.method == "icp"
    gt = src.ground_truth.T_world_cam
    T_gt = invert(gt[0]) @ gt[8]
    assert not r1.edges  # too soon for a keyframe; the second ICP frame may become one
    T_est = r2.edges[0].T_from_to if r2.edges else r2.T_kf_cam
    err = invert(T_gt) @ T_est
    assert np.linalg.norm(err[:3, 3]) < 0.03
    assert vo.stats.icp_attempts == 2
    # with the fallback off the same frames are lost: no pose is made up for them
    vo2 = VisualOdometry(OdometryConfig(icp_fallback=False), cfg.keyframes, src.camera)
    vo2.track(frames[0], fe.extract(frames[0].rgb, frames[0].depth_m))
    lost = vo2.track(frames[1], none)
    assert lost.method == "lost" and lost.T_kf_cam is None and not lost.new_keyframes and vo2.lost


def test_lost_tracking_stays_lost_until_restarted(redkitchen):
    """Lost frames get no pose, also when a later frame could be tracked again (the pipeline
    relocalises it with the stricter loop verification); `restart` makes a lost frame a
    keyframe, with or without an edge from the keyframe it was relocalised against."""
    src, frames = _frames(redkitchen, [0, 3, 6, 9, 12])
    cfg = load_config()
    fe = FeatureExtractor(cfg.features, src.camera)
    vo = VisualOdometry(OdometryConfig(icp_fallback=False), cfg.keyframes, src.camera)
    none = FrameFeatures(np.zeros((0, 2)), np.zeros((0, 32), np.uint8), np.zeros((0, 3)), np.zeros(0, bool), np.zeros(0), np.zeros(0))
    black = vo.track(frames[0], none)
    assert black.method == "lost" and black.kf_id == -1  # no map to start from a black frame
    assert vo.track(frames[0], fe.extract(frames[0].rgb, frames[0].depth_m)).method == "init"
    for f in frames[1:3]:  # the camera is covered for two frames while it moves on
        r = vo.track(f, none)
        assert r.method == "lost" and r.T_kf_cam is None and not r.edges
    again = vo.track(frames[3], fe.extract(frames[3].rgb, frames[3].depth_m))
    assert again.method == "lost" and again.T_kf_cam is None and vo.lost
    gt = src.ground_truth.T_world_cam
    # restart: a keyframe with the relocalisation's edge, or a new segment without one
    T = invert(gt[0]) @ gt[12]
    reloc = vo.restart(frames[4], fe.extract(frames[4].rgb, frames[4].depth_m), OdometryEdge(0, -1, T, np.full(6, 0.01)))
    assert reloc.method == "reloc" and len(reloc.new_keyframes) == 1 and np.allclose(reloc.T_kf_cam, np.eye(4))
    (edge,) = reloc.edges
    assert (edge.from_kf, edge.to_kf) == (0, reloc.kf_id) and np.allclose(edge.T_from_to, T)
    seg = vo.restart(frames[4], fe.extract(frames[4].rgb, frames[4].depth_m))
    assert seg.method == "segment" and not seg.edges and seg.kf_id == reloc.kf_id + 1


def _keyframe(kf_id, pix, pts_cam, descriptors):
    from frontend.odometry import Keyframe

    n = len(pix)
    feats = FrameFeatures(pix, descriptors, pts_cam, np.ones(n, bool), np.ones(n), np.ones(n))
    return Keyframe(kf_id, kf_id, float(kf_id), feats)


def test_covisibility_edge_recovers_relative_pose_and_checks_the_guess():
    from frontend.covisibility import CovisibilityEdges, keyframe_edge

    rng = np.random.default_rng(7)
    pts, pix_cam, T_cam_ref = _scene(rng)
    pix_ref, _ = project(np.eye(4), pts, CAM.K)
    des = rng.integers(0, 256, size=(len(pts), 32), dtype=np.uint8)
    pts_cam = pts @ T_cam_ref[:3, :3].T + T_cam_ref[:3, 3]
    ref = _keyframe(0, pix_ref, pts, des)
    cam = _keyframe(2, pix_cam + rng.normal(0, 0.3, pix_cam.shape), pts_cam, des)
    cfg = load_config().covisibility
    T_ref_cam = invert(T_cam_ref)
    guess = T_ref_cam @ _pose([0.0, 0.02, 0.0], [0.02, 0.0, -0.01])  # the graph's pose, 2 cm / 1 deg off
    edge, reason = keyframe_edge(ref, cam, guess, cfg, CAM.K)
    assert reason == "ok" and (edge.from_kf, edge.to_kf) == (0, 2)
    err = invert(T_ref_cam) @ edge.T_from_to
    assert np.linalg.norm(err[:3, 3]) < 2e-3 and np.degrees(rotation_angle_rad(err)) < 0.1
    assert np.all(edge.sigmas[:3] >= cfg.min_sigma_rot_rad) and np.all(edge.sigmas[3:] >= cfg.min_sigma_trans_m)
    # a guess 20 cm away: the matches fall outside the prior gate, or the pose is too far from it
    far = T_ref_cam @ _pose([0.0, 0.0, 0.0], [0.2, 0.0, 0.0])
    edge, reason = keyframe_edge(ref, cam, far, cfg, CAM.K)
    assert edge is None and reason in ("matches", "correction")
    # the tracker skips the odometry predecessor: keyframes 0, 1 (predecessor of 2), then 2
    covis = CovisibilityEdges(cfg, CAM)
    mid = _keyframe(1, pix_ref, pts, rng.integers(0, 256, size=(len(pts), 32), dtype=np.uint8))
    poses = {0: np.eye(4), 1: np.eye(4), 2: T_ref_cam}
    assert covis.process(ref, poses) == [] and covis.process(mid, poses) == []
    edges = covis.process(cam, poses)
    assert [(e.from_kf, e.to_kf) for e in edges] == [(0, 2)] and covis.attempts == 1


def test_rigid_ransac_recovers_pose_with_outliers():
    from frontend.pnp import depth_agreement, rigid_ransac

    rng = np.random.default_rng(3)
    pts, _, T_cam_ref = _scene(rng, 200)
    pts_cam = pts @ T_cam_ref[:3, :3].T + T_cam_ref[:3, 3]
    bad = rng.choice(200, size=60, replace=False)
    pts_cam[bad] += rng.uniform(0.3, 1.0, size=(60, 3))
    T = rigid_ransac(pts, pts_cam, 0.02, 100, 40)
    assert T is not None
    err = invert(T_cam_ref) @ T
    assert np.linalg.norm(err[:3, 3]) < 1e-9 and rotation_angle_rad(err) < 1e-9
    assert depth_agreement(T, pts, pts_cam, 0.02).sum() == 140
    assert rigid_ransac(pts[:30], pts_cam[:30], 0.02, 100, 40) is None  # too few points


def test_loop_verification_checks_depth_on_both_sides():
    """A candidate whose pixels fit a pose but whose query depth does not (as for an aliased
    texture on another wall) fails with "depth"; the same pair with consistent depth passes."""
    from frontend.bow import Candidate
    from frontend.loops import verify_loop

    rng = np.random.default_rng(11)
    pts, pix_q, T_q_m = _scene(rng, 300)  # match keyframe = reference, query = camera
    pix_m, _ = project(np.eye(4), pts, CAM.K)
    des = rng.integers(0, 256, size=(len(pts), 32), dtype=np.uint8)
    pts_q = pts @ T_q_m[:3, :3].T + T_q_m[:3, 3]
    cfg = load_config().loops
    match = _keyframe(0, pix_m, pts, des)
    cand = Candidate(5, 0, 1.0, 0.2, (0, 0))
    query = _keyframe(5, pix_q + rng.normal(0, 0.3, pix_q.shape), pts_q, des)
    v = verify_loop(query, match, cand, cfg, CAM.K)
    assert v.reason == "ok" and v.constraint is not None
    err = T_q_m @ v.constraint.T_match_query
    assert np.linalg.norm(err[:3, 3]) < 5e-3 and np.degrees(rotation_angle_rad(err)) < 0.2
    wrong = _keyframe(5, pix_q + rng.normal(0, 0.3, pix_q.shape), pts_q * 1.3, des)  # 30 % deeper
    v = verify_loop(wrong, match, cand, cfg, CAM.K)
    assert v.constraint is None and v.reason == "depth"


def test_a_verified_loop_pose_uses_the_depth_of_both_keyframes():
    """With 1.5 px keypoint noise and depth on both keyframes, the loop's pose refined with the
    query's own depth too (`loops.depth_residual`, the detector's `depth_noise`) lies closer to
    the truth than from pixels alone; a query whose depth is not trusted stays on pixels."""
    from frontend.bow import Candidate
    from frontend.loops import verify_loop
    from frontend.odometry import Keyframe

    rng = np.random.default_rng(12)
    cfg = load_config().loops
    errs = {False: [], True: []}
    for trial in range(6):
        pts, pix_q, T_q_m = _scene(rng, 300)
        pix_m, _ = project(np.eye(4), pts, CAM.K)
        des = rng.integers(0, 256, size=(len(pts), 32), dtype=np.uint8)
        pts_q = pts @ T_q_m[:3, :3].T + T_q_m[:3, 3]
        match = _keyframe(0, pix_m + rng.normal(0, 1.5, pix_m.shape), pts, des)
        query = _keyframe(5, pix_q + rng.normal(0, 1.5, pix_q.shape), pts_q, des)
        cand = Candidate(5, 0, 1.0, 0.2, (0, 0))
        for use in (False, True):
            v = verify_loop(query, match, cand, cfg, CAM.K, depth_noise=DepthNoiseConfig() if use else None)
            assert v.constraint is not None, (trial, use, v.reason)
            errs[use].append(np.linalg.norm((T_q_m @ v.constraint.T_match_query)[:3, 3]))
        untrusted = Keyframe(5, query.frame_index, query.stamp_s, query.features, depth_trusted=False)
        v = verify_loop(untrusted, match, cand, cfg, CAM.K, depth_noise=DepthNoiseConfig())
        assert np.linalg.norm((T_q_m @ v.constraint.T_match_query)[:3, 3]) == pytest.approx(errs[False][-1], abs=1e-9)
    assert np.mean(errs[True]) < 0.8 * np.mean(errs[False])


def test_a_loop_keeps_its_pnp_covariance_whole():
    """`loops.full_covariance`: the constraint carries the scaled PnP covariance with the floors'
    squares on its diagonal (its `sigmas` are that diagonal's roots), and the loop factor weighs a
    residual by it: along the direction where rotation and translation trade (a turn about y and
    a shift along x for points ahead) the whole covariance charges less than independent sigmas."""
    import gtsam

    from backend.factors import loop_factors
    from frontend.bow import Candidate
    from frontend.loops import verify_loop

    rng = np.random.default_rng(13)
    uv = rng.uniform([220, 160], [420, 320], size=(120, 2))  # a far wall: 200 x 160 px of it, 3.1-3.3 m away
    z = rng.uniform(3.1, 3.3, size=120)
    pts = np.stack([(uv[:, 0] - CAM.cx) / CAM.fx * z, (uv[:, 1] - CAM.cy) / CAM.fy * z, z], axis=1)
    T_q_m = _pose([0.02, -0.05, 0.01], [0.10, -0.02, 0.05])
    pix_q, _ = project(T_q_m, pts, CAM.K)
    pix_m, _ = project(np.eye(4), pts, CAM.K)
    des = rng.integers(0, 256, size=(len(pts), 32), dtype=np.uint8)
    pts_q = pts @ T_q_m[:3, :3].T + T_q_m[:3, 3]
    cfg = load_config()
    match, query = _keyframe(0, pix_m, pts, des), _keyframe(5, pix_q + rng.normal(0, 1.0, pix_q.shape), pts_q, des)
    c = verify_loop(query, match, Candidate(5, 0, 1.0, 0.2, (0, 0)), cfg.loops, CAM.K).constraint
    C = c.covariance
    assert C is not None and np.allclose(C, C.T) and np.all(np.linalg.eigvalsh(C) > 0)
    assert np.allclose(c.sigmas, np.sqrt(np.diag(C)))
    assert np.all(c.sigmas[:3] >= cfg.loops.min_sigma_rot_rad) and np.all(c.sigmas[3:] >= cfg.loops.min_sigma_trans_m)
    corr = C[1, 3] / np.sqrt(C[1, 1] * C[3, 3])  # yaw and x: strongly tied for points ahead
    assert abs(corr) > 0.5
    # a residual along the tied direction: chi2 under the whole covariance vs its diagonal
    xi = np.zeros(6)
    xi[1], xi[3] = np.sqrt(C[1, 1]), np.sign(corr) * np.sqrt(C[3, 3])
    values = gtsam.Values()
    values.insert(gtsam.symbol("x", 0), gtsam.Pose3())
    values.insert(gtsam.symbol("x", 5), gtsam.Pose3(c.T_match_query).retract(xi))
    whole = 2.0 * loop_factors(c, cfg.backend)[2].error(values)
    diagonal = 2.0 * loop_factors(replace(c, covariance=None), cfg.backend)[2].error(values)
    assert diagonal == pytest.approx(2.0, rel=0.05)  # one sigma on each of the two
    assert whole == pytest.approx(2.0 / (1.0 + abs(corr)), rel=0.05) and whole < 0.75 * diagonal
    off = verify_loop(query, match, Candidate(5, 0, 1.0, 0.2, (0, 0)), cfg.loops.model_copy(update={"full_covariance": False}), CAM.K)
    assert off.constraint.covariance is None


def test_depth_residual_sharpens_translation_under_pixel_noise():
    """With 2 px keypoint noise and exact depth in both frames, adding the 3D residual to the
    refinement brings the translation closer to the truth than pixels alone."""
    rng = np.random.default_rng(5)
    errs = {False: [], True: []}
    for _ in range(5):
        pts, pix, T_true = _scene(rng, 150)
        noisy = pix + rng.normal(0, 2.0, pix.shape)
        pts_cam = pts @ T_true[:3, :3].T + T_true[:3, 3]
        pts_cam[::4] = np.nan  # a quarter without depth in the camera
        for use in (False, True):
            res = solve_pnp(
                pts, noisy, CAM.K, reprojection_px=4.0, iterations=200,
                points_cam_m=pts_cam if use else None, depth_noise=DepthNoiseConfig() if use else None,
            )
            errs[use].append(np.linalg.norm((invert(T_true) @ res.T_cam_ref)[:3, 3]))
    assert np.mean(errs[True]) < 0.8 * np.mean(errs[False])
    assert np.mean(errs[True]) < 3e-3  # measured 1.9 mm (pixels alone 2.9 mm)


def test_depth_residual_is_left_out_when_the_two_depths_disagree():
    """The camera's own depth 8 cm off the reference's (colour and depth out of sync): the 3D
    residuals would pull the pose, so the refinement keeps to pixels and gives their pose."""
    rng = np.random.default_rng(6)
    pts, pix, T_true = _scene(rng, 150)
    noisy = pix + rng.normal(0, 1.0, pix.shape)
    pts_cam = pts @ T_true[:3, :3].T + T_true[:3, 3]
    kw = dict(reprojection_px=4.0, iterations=200)
    pixels = solve_pnp(pts, noisy, CAM.K, **kw)
    shifted = solve_pnp(pts, noisy, CAM.K, points_cam_m=pts_cam + [0.08, 0.0, 0.0], depth_noise=DepthNoiseConfig(), **kw)
    assert np.allclose(shifted.T_cam_ref, pixels.T_cam_ref, atol=1e-12)
    agreeing = solve_pnp(pts, noisy, CAM.K, points_cam_m=pts_cam, depth_noise=DepthNoiseConfig(), **kw)
    assert not np.allclose(agreeing.T_cam_ref, pixels.T_cam_ref, atol=1e-6)  # consistent depth does enter


def test_depth_that_passes_the_median_test_but_pulls_the_pose_is_refused():
    """The camera's depth 1.5 sigma off along x at every point (of another instant): the median
    test passes it, but the pose it gives lies far outside the pixels-only covariance (chi2
    about 200 here, consistent depth 0.1-0.6), so the refinement keeps to pixels; consistent
    depth still enters."""
    rng = np.random.default_rng(6)
    pts, pix, T_true = _scene(rng, 150)
    noisy = pix + rng.normal(0, 0.3, pix.shape)
    pts_cam = pts @ T_true[:3, :3].T + T_true[:3, 3]
    dn, kw = DepthNoiseConfig(), dict(reprojection_px=4.0, iterations=200, depth_max_pose_chi2=100.0)
    pixels = solve_pnp(pts, noisy, CAM.K, **kw)
    off = pts_cam + np.c_[1.5 * dn.sigma_m(pts_cam[:, 2]), np.zeros((len(pts), 2))]
    pulled = solve_pnp(pts, noisy, CAM.K, points_cam_m=off, depth_noise=dn, **kw)
    assert pulled.depth_refused and np.allclose(pulled.T_cam_ref, pixels.T_cam_ref, atol=1e-12)
    ungated = solve_pnp(pts, noisy, CAM.K, points_cam_m=off, depth_noise=dn, **dict(kw, depth_max_pose_chi2=math.inf))
    assert pose_chi2(ungated.T_cam_ref, pixels.T_cam_ref, pixels.covariance) > 150
    agreeing = solve_pnp(pts, noisy, CAM.K, points_cam_m=pts_cam, depth_noise=dn, **kw)
    assert not agreeing.depth_refused and not np.allclose(agreeing.T_cam_ref, pixels.T_cam_ref, atol=1e-6)


def test_the_default_pose_check_refuses_depth_that_pulls_as_far_as_one_frame_of_lag():
    """Under the default `depth_max_pose_chi2`, depth 0.85 sigma off along x (chi2 about 74
    here: between the at most 26 of tracked clean frames on the two test houses and the 93-98
    of the seed-1 house's desync:1 from frame 180, whose pose with depth was 5 cm off) is
    refused; 0.4 sigma off (chi2 about 17, as clean frames) still enters."""
    rng = np.random.default_rng(6)
    pts, pix, T_true = _scene(rng, 150)
    noisy = pix + rng.normal(0, 0.3, pix.shape)
    pts_cam = pts @ T_true[:3, :3].T + T_true[:3, 3]
    dn, kw = DepthNoiseConfig(), dict(reprojection_px=4.0, iterations=200)
    pixels = solve_pnp(pts, noisy, CAM.K, **kw)

    def with_depth(sigmas: float, chi2: float):
        off = pts_cam + np.c_[sigmas * dn.sigma_m(pts_cam[:, 2]), np.zeros((len(pts), 2))]
        return solve_pnp(pts, noisy, CAM.K, points_cam_m=off, depth_noise=dn, depth_max_pose_chi2=chi2, **kw)

    default = OdometryConfig().depth_max_pose_chi2
    far, near = with_depth(0.85, math.inf), with_depth(0.4, math.inf)
    assert 50 < pose_chi2(far.T_cam_ref, pixels.T_cam_ref, pixels.covariance) < 100
    assert pose_chi2(near.T_cam_ref, pixels.T_cam_ref, pixels.covariance) < 30
    assert with_depth(0.85, default).depth_refused and not with_depth(0.4, default).depth_refused


def test_a_wide_loop_needs_registered_depth_that_agrees_closely():
    """A loop turning 40 deg (over `loops.wide_rotation_deg`, under `max_rotation_deg`) passes
    with registered depth whose 3D points agree; it fails "wide" when the depth is not
    registered, or when the points agree only loosely (3 %: within the depth check's 5 %)."""
    from frontend.bow import Candidate
    from frontend.loops import verify_loop

    rng = np.random.default_rng(12)
    T_q_m = _pose([0.0, np.radians(40.0), 0.0], [0.3, 0.0, 0.1])  # query camera from match camera
    uv = rng.uniform([20, 20], [620, 460], size=(3000, 2))
    z = rng.uniform(1.5, 4.0, size=len(uv))
    pts = np.stack([(uv[:, 0] - CAM.cx) / CAM.fx * z, (uv[:, 1] - CAM.cy) / CAM.fy * z, z], axis=1)
    pix_q, z_q = project(T_q_m, pts, CAM.K)
    seen = (z_q > 0.5) & np.all((pix_q >= [0, 0]) & (pix_q < [640, 480]), axis=1)
    pts, pix_q = pts[seen][:300], pix_q[seen][:300]
    assert len(pts) == 300
    pix_m, _ = project(np.eye(4), pts, CAM.K)
    des = rng.integers(0, 256, size=(len(pts), 32), dtype=np.uint8)
    pts_q = pts @ T_q_m[:3, :3].T + T_q_m[:3, 3]
    cfg = load_config().loops
    assert cfg.wide_rotation_deg < 40.0 < cfg.max_rotation_deg
    match = _keyframe(0, pix_m, pts, des)
    cand = Candidate(5, 0, 1.0, 0.2, (0, 0))
    query = _keyframe(5, pix_q + rng.normal(0, 0.3, pix_q.shape), pts_q, des)
    v = verify_loop(query, match, cand, cfg, CAM.K, depth_registered=True)
    assert v.reason == "ok" and abs(np.degrees(rotation_angle_rad(v.constraint.T_match_query)) - 40.0) < 0.2
    assert verify_loop(query, match, cand, cfg, CAM.K, depth_registered=False).reason == "wide"
    loose = pts_q * (1.0 + rng.choice([-0.03, 0.03], size=(len(pts_q), 1)))
    v = verify_loop(_keyframe(5, query.features.keypoints_px, loose, des), match, cand, cfg, CAM.K, depth_registered=True)
    assert v.reason == "wide"


def test_match_by_projection_finds_the_points_near_their_projection():
    """Points projected 1 px off their keypoints are matched to them by descriptor within the
    radius; a point whose keypoint lies 10 px away, or whose descriptor is far, gets none; each
    keypoint is used once."""
    from frontend.features import match_by_projection

    rng = np.random.default_rng(8)
    n = 200
    pix = rng.uniform([20, 20], [620, 460], size=(n, 2))
    des = rng.integers(0, 256, size=(n, 32), dtype=np.uint8)
    frame = FrameFeatures(pix, des, np.full((n, 3), np.nan), np.zeros(n, bool), np.ones(n), np.ones(n))
    projected = pix + rng.normal(0, 0.7, pix.shape)
    projected[:20] += 10.0  # too far
    pdes = des.copy()
    pdes[20:40] = rng.integers(0, 256, size=(20, 32), dtype=np.uint8)  # another descriptor: ~128 bits off
    ki, pi = match_by_projection(projected, pdes, np.ones(n), frame, radius_px=4.0, max_bits=64)
    assert len(np.unique(ki)) == len(ki)
    assert np.array_equal(np.sort(pi), np.arange(40, n)) and np.array_equal(ki, pi)
