"""slam/se3.py: the twist exponential and logarithm, inverses of stacks, point transforms."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from slam import se3


def _random_poses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    T[:, :3, 3] = rng.normal(0.0, 2.0, (n, 3))
    return T


def test_exp_log_round_trip_and_matches_scipy_rotation():
    rng = np.random.default_rng(1)
    for xi in [np.zeros(6), np.r_[1e-12, 0, 0, 0.1, 0.2, 0.3], *rng.normal(0.0, 1.0, (20, 6))]:
        T = se3.exp(xi)
        assert np.allclose(T[:3, :3], Rotation.from_rotvec(xi[:3]).as_matrix(), atol=1e-12)
        assert np.allclose(se3.exp(se3.log(T)), T, atol=1e-9)
        if np.linalg.norm(xi[:3]) < np.pi:  # the logarithm's rotation is the one of angle <= pi
            assert np.allclose(se3.log(T), xi, atol=1e-9)


def test_invert_relative_and_angles_on_stacks():
    T_w_a, T_w_b = _random_poses(5, 2), _random_poses(5, 3)
    assert np.allclose(se3.invert(T_w_a) @ T_w_a, np.eye(4), atol=1e-12)
    assert np.allclose(se3.invert(T_w_a[0]), np.linalg.inv(T_w_a[0]), atol=1e-12)
    T_a_b = se3.relative(T_w_a, T_w_b)
    assert np.allclose(T_w_a @ T_a_b, T_w_b, atol=1e-12)
    deg = se3.rotation_angle_deg(T_a_b[:, :3, :3])
    assert deg.shape == (5,)
    assert np.allclose([np.degrees(se3.rotation_angle_rad(T)) for T in T_a_b], deg, atol=1e-6)


def test_transform_points_and_umeyama_recover_a_pose():
    T = _random_poses(1, 4)[0]
    pts = np.random.default_rng(5).normal(0.0, 1.0, (50, 3))
    moved = se3.transform_points(T, pts)
    assert np.allclose(se3.transform_points(se3.invert(T), moved), pts, atol=1e-12)
    R, t, s = se3.umeyama_alignment(pts, moved)
    assert np.allclose(se3.from_rotation_translation(R, t), T, atol=1e-9) and s == 1.0
    assert np.allclose(se3.skew(np.array([1.0, 2.0, 3.0])) @ pts[0], np.cross([1.0, 2.0, 3.0], pts[0]))


def test_skew_of_one_vector_is_the_stacked_one_entry_for_entry():
    w = np.random.default_rng(6).normal(0.0, 1.0, (20, 3)) * np.logspace(-12, 0, 20)[:, None]
    stacked = se3.skew(w)
    for i in range(len(w)):  # the one-vector fast path: the same floats, not merely close ones
        assert np.array_equal(se3.skew(w[i]), stacked[i])
        assert np.allclose(se3.skew(w[i]) @ w[(i + 1) % len(w)], np.cross(w[i], w[(i + 1) % len(w)]), rtol=1e-12, atol=0)


def test_rotation_angle_resolves_tiny_and_large_angles():
    """atan2 of sine and cosine: arccos of the trace reads a 1e-10 rad rotation as 0 or ~2e-8."""
    for angle in (0.0, 1e-10, 1e-6, 0.5, 3.0, np.pi):
        T = se3.exp(np.r_[angle * np.array([0.6, 0.0, 0.8]), 0.0, 0.0, 0.0])
        assert abs(se3.rotation_angle_rad(T) - angle) <= 1e-12 * max(1.0, angle)
