"""The live semantic map (semantics/live_map.py): incremental fusion and re-anchoring against
`labels.fuse` from scratch, on labelled points of many keyframes that share voxels."""

from __future__ import annotations

import numpy as np
import pytest

from semantics.labels import KeyframeObservation, fuse
from semantics.live_map import LiveSemanticMap, pose_shift_m

VOXEL_M = 0.05
N_LABELS = 5


def _rot(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    import cv2

    return cv2.Rodrigues(np.asarray(axis, np.float64) * angle_rad)[0]


def _pose(rng, scale_m: float = 0.5) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = _rot(rng.normal(size=3), rng.uniform(0, 0.5))
    T[:3, 3] = rng.normal(size=3) * scale_m
    return T


def _observation(rng, kf_id: int, n: int = 400) -> KeyframeObservation:
    pts = rng.uniform([-0.6, -0.4, 0.5], [0.6, 0.4, 1.5], size=(n, 3))
    dist = rng.dirichlet(np.ones(N_LABELS) * 0.7, size=n) + 1e-9
    return KeyframeObservation(kf_id, pts, np.zeros((n, 2)), dist / dist.sum(axis=1, keepdims=True))


def _assert_same_map(live: LiveSemanticMap, obs: dict, poses: dict) -> None:
    pts, dist = live.map()
    ref_pts, ref_dist = fuse(obs, poses, VOXEL_M)
    assert pts.shape == ref_pts.shape and dist.shape == ref_dist.shape
    assert np.max(np.linalg.norm(pts - ref_pts, axis=1)) < 1e-9
    assert np.max(np.abs(dist - ref_dist)) < 1e-9


def test_live_map_equals_fusion_from_scratch_through_adds_reanchors_and_removals():
    """30 keyframes looking at one 1.2 m box of points (their voxels overlap), added one by one,
    with re-anchoring (tolerance 0) after random pose changes in between: at every step the map is
    `fuse` from scratch at the poses, points to 1e-9 m and distributions to 1e-9."""
    rng = np.random.default_rng(3)
    live = LiveSemanticMap(VOXEL_M, N_LABELS)
    obs, poses = {}, {}
    for k in range(30):
        obs[k] = _observation(rng, k)
        poses[k] = _pose(rng)
        live.add(obs[k], poses[k])
        if k % 5 == 4:  # an optimisation: a third of the keyframes move, the rest stay exactly
            moved = rng.choice(k + 1, size=(k + 1) // 3, replace=False)
            for j in moved:
                poses[j] = _pose(rng, 0.02) @ poses[j]
            r = live.reanchor(poses, 0.0)
            assert sorted(r.keyframes_moved) == sorted(int(j) for j in moved)
            assert r.points_refused == sum(len(obs[j]) for j in moved)
            _assert_same_map(live, obs, poses)
    _assert_same_map(live, obs, poses)
    assert live.reanchor(poses, 0.0).keyframes_moved == ()  # nothing moved: nothing re-fused
    for k in range(0, 30, 2):  # removals empty voxels exactly and compact the slots
        live.remove(k)
        del obs[k]
    live.compact()
    _assert_same_map(live, obs, poses)
    assert len(live) == len(fuse(obs, poses, VOXEL_M)[0])


def test_reanchor_refuses_only_keyframes_moved_beyond_the_tolerance():
    """Tolerance 5 mm: a keyframe moved by 1 mm keeps its contribution (pose used unchanged), one
    moved by 3 cm is re-fused at its new pose; the shift reported is the largest point shift."""
    rng = np.random.default_rng(5)
    live = LiveSemanticMap(VOXEL_M, N_LABELS)
    obs = {k: _observation(rng, k) for k in range(3)}
    poses = {k: _pose(rng) for k in range(3)}
    for k in range(3):
        live.add(obs[k], poses[k])
    new = dict(poses)
    small, big = np.eye(4), np.eye(4)
    small[0, 3], big[1, 3] = 0.001, 0.03
    new[0], new[2] = small @ poses[0], big @ poses[2]
    assert pose_shift_m(np.stack([poses[0], poses[2]]), np.stack([new[0], new[2]])) == pytest.approx([0.001, 0.03])
    r = live.reanchor(new, 0.005)
    assert r.keyframes_moved == (2,) and r.points_refused == len(obs[2])
    assert r.max_point_shift_m == pytest.approx(0.03, abs=1e-9)  # a translation moves every point by 3 cm
    np.testing.assert_array_equal(live.pose_used(0), poses[0])
    np.testing.assert_array_equal(live.pose_used(2), new[2])
    np.testing.assert_allclose(live.keyframe_points_m(2), obs[2].points_cam @ new[2][:3, :3].T + new[2][:3, 3])
    _assert_same_map(live, obs, {0: poses[0], 1: poses[1], 2: new[2]})  # at the poses it used


def test_live_map_rejects_observations_over_other_labels():
    live = LiveSemanticMap(VOXEL_M, N_LABELS)
    obs = KeyframeObservation(0, np.ones((2, 3)), np.zeros((2, 2)), np.full((2, 3), 1 / 3))
    with pytest.raises(ValueError, match="labels"):
        live.add(obs, np.eye(4))
