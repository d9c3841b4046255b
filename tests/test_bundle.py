"""Tests of the final bundle adjustment: point tracks across keyframes (frontend/tracks.py) and the
joint optimisation of keyframes, points and pose graph (backend/graph.py PoseGraph.bundle_adjust),
on a scene of known 3D points seen by a row of keyframes whose odometry drifts."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from backend.graph import PoseGraph
from frontend.features import FrameFeatures
from frontend.odometry import Keyframe
from frontend.tracks import build_tracks
from slam.config import load_config
from slam.types import CameraIntrinsics, OdometryEdge

CAMERA = CameraIntrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
SIGMAS = np.array([0.01] * 3 + [0.01] * 3)  # rad, m


def _pose(yaw_deg: float, x_m: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("y", yaw_deg, degrees=True).as_matrix()
    T[:3, 3] = (x_m, 0.0, 0.0)
    return T


def _scene(rng: np.random.Generator, n_keyframes: int = 12):
    """A wall of textured points 2-4 m ahead, walked past sideways: GT poses, points, descriptors."""
    n = 600
    p_world = np.column_stack([rng.uniform(-1.5, 3.0, n), rng.uniform(-1.0, 1.0, n), rng.uniform(2.0, 4.0, n)])
    descriptors = rng.integers(0, 256, (n, 32), dtype=np.uint8)
    poses = [_pose(1.5 * i, 0.15 * i) for i in range(n_keyframes)]
    return poses, p_world, descriptors


def _keyframe(kf_id: int, T_world_cam: np.ndarray, p_world: np.ndarray, descriptors: np.ndarray, rng) -> Keyframe:
    """What the camera at `T_world_cam` sees: keypoints with 0.15 px noise, depth with 0.1 % noise (well inside the 1 px gate),
    each point's descriptor with one random bit flipped."""
    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    p_cam = (p_world - t) @ R
    uv = p_cam[:, :2] / p_cam[:, 2:3] * CAMERA.fx + np.array([CAMERA.cx, CAMERA.cy])
    seen = (p_cam[:, 2] > 0.3) & (uv[:, 0] >= 0) & (uv[:, 0] < 640) & (uv[:, 1] >= 0) & (uv[:, 1] < 480)
    idx = np.flatnonzero(seen)
    uv = uv[idx] + rng.normal(0.0, 0.15, (len(idx), 2))
    z = p_cam[idx, 2] * (1.0 + rng.normal(0.0, 0.001, len(idx)))
    pts = np.column_stack([(uv[:, 0] - CAMERA.cx) / CAMERA.fx * z, (uv[:, 1] - CAMERA.cy) / CAMERA.fy * z, z])
    des = descriptors[idx].copy()
    des[np.arange(len(idx)), rng.integers(0, 32, len(idx))] ^= np.uint8(1)
    feats = FrameFeatures(uv, des, pts, np.ones(len(idx), bool), np.ones(len(idx)), np.ones(len(idx)))
    return Keyframe(kf_id, 10 * kf_id, float(kf_id), feats)


def _drifting_graph(poses: list[np.ndarray], config) -> PoseGraph:
    """Odometry that turns 0.02 deg and slides 1.5 mm too far per keyframe."""
    graph = PoseGraph(config.backend)
    graph.add_keyframe(0, poses[0], None)
    bias = _pose(0.02, 0.0015)
    for i in range(1, len(poses)):
        graph.add_keyframe(i, poses[i], OdometryEdge(i - 1, i, np.linalg.inv(poses[i - 1]) @ poses[i] @ bias, SIGMAS))
    return graph


def _errors_m(graph: PoseGraph, poses: list[np.ndarray]) -> np.ndarray:
    est = graph.poses()
    return np.array([np.linalg.norm(est[i][:3, 3] - T[:3, 3]) for i, T in enumerate(poses)])


def test_tracks_follow_points_across_keyframes_and_agree_with_the_graph() -> None:
    rng = np.random.default_rng(1)
    poses, p_world, des = _scene(rng)
    keyframes = {i: _keyframe(i, T, p_world, des, rng) for i, T in enumerate(poses)}
    config = load_config()
    pairs = [(i, i + 1) for i in range(len(poses) - 1)]
    tracks = build_tracks(keyframes, dict(enumerate(poses)), pairs, config.bundle, CAMERA)
    assert tracks.num_tracks > 300
    # points are followed through the chain of consecutive pairs: many tracks span 5+ keyframes
    lengths = np.bincount(tracks.track)
    assert np.sum(lengths >= 5) > 100
    # no track sees a keyframe twice, and every track's first point lies on its true 3D point
    for t in range(tracks.num_tracks):
        kfs = tracks.kf_id[tracks.track == t]
        assert len(np.unique(kfs)) == len(kfs)
    nearest = np.min(np.linalg.norm(tracks.p_world_m[:, None, :] - p_world[None, :, :], axis=2), axis=1)
    assert np.percentile(nearest, 95) < 0.05
    # a pose that disagrees with the matches by 2 deg gates nearly every match out
    wrong = {i: T @ _pose(2.0 * (i % 2), 0.0) for i, T in enumerate(poses)}
    assert build_tracks(keyframes, wrong, pairs, config.bundle, CAMERA).num_tracks < 0.05 * tracks.num_tracks


def test_bundle_adjustment_removes_odometry_drift() -> None:
    rng = np.random.default_rng(2)
    poses, p_world, des = _scene(rng)
    keyframes = {i: _keyframe(i, T, p_world, des, rng) for i, T in enumerate(poses)}
    config = load_config()
    graph = _drifting_graph(poses, config)
    before = _errors_m(graph, poses)
    tracks = build_tracks(keyframes, graph.poses(), graph.edge_pairs(), config.bundle, CAMERA)
    report = graph.bundle_adjust(tracks, CAMERA, config.bundle, depth_registered=True)
    after = _errors_m(graph, poses)
    assert before.max() > 0.012  # the drift is there: 1.2+ cm at the end
    assert after.max() < 0.25 * before.max()
    assert report["points"] > 300 and report["projection_factors"] == 0  # every keypoint has depth
    assert 0.9 * len(tracks) <= report["stereo_factors"] <= len(tracks) - report["outliers"]
    # the points stay in the graph: a later update keeps the adjusted poses
    graph.optimise()
    assert np.allclose(_errors_m(graph, poses), after, atol=1e-4)


def test_bundle_adjustment_without_tracks_leaves_the_graph_as_it_was() -> None:
    rng = np.random.default_rng(3)
    poses, _, _ = _scene(rng)
    config = load_config()
    graph = _drifting_graph(poses, config)
    before = graph.poses()
    empty = build_tracks({}, graph.poses(), graph.edge_pairs(), config.bundle, CAMERA)
    report = graph.bundle_adjust(empty, CAMERA, config.bundle)
    assert empty.num_tracks == 0 and report["points"] == 0
    for k, T in graph.poses().items():
        assert np.allclose(T, before[k], atol=1e-9)
