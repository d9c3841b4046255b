"""The up direction and the floor from a map's horizontal surfaces (semantics/ground.py), and
floor-standing landmark boxes reaching down to the floor (semantics/landmarks.py)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from semantics.ground import estimate_ground
from semantics.landmarks import _rest_on_floor
from slam.config import load_config


def _room(rng, floor=True):
    """World points (z up) of a room: floor at z = 0, a 0.74 m table top, two walls; 3 cm grid
    with 5 mm noise."""
    g = np.arange(0, 4, 0.03)
    parts = []
    if floor:
        x, y = np.meshgrid(g, g)
        parts.append(np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1))
    x, y = np.meshgrid(np.arange(1, 2.5, 0.03), np.arange(1, 1.8, 0.03))
    parts.append(np.stack([x.ravel(), y.ravel(), np.full(x.size, 0.74)], 1))
    x, z = np.meshgrid(g, np.arange(0.05, 2.5, 0.03))
    parts.append(np.stack([x.ravel(), np.zeros(x.size), z.ravel()], 1))
    parts.append(np.stack([np.zeros(x.size), x.ravel(), z.ravel()], 1))
    P = np.concatenate(parts)
    return P + rng.normal(0, 0.005, P.shape)


def test_up_and_floor_from_a_tilted_world():
    """The run's world is a camera pitched 25 degrees and rolled 5: the prior up (its -y) is off
    the true vertical by that; the estimate recovers it and the floor 1.3 m below the camera."""
    rng = np.random.default_rng(0)
    cfg = load_config().landmarks
    R = Rotation.from_euler("xy", [-90 - 25, 5], degrees=True).as_matrix()  # world_from_run rotation
    t = np.array([2.0, 2.0, 1.3])  # camera position in the room
    P_room = _room(rng)
    P_run = (P_room - t) @ R  # room -> run frame
    true_up_run = R.T @ np.array([0, 0, 1.0])
    prior = np.array([0, -1.0, 0])
    assert np.degrees(np.arccos(true_up_run @ prior)) > 20
    g = estimate_ground(P_run, prior, np.zeros((1, 3)), cfg)
    assert np.degrees(np.arccos(np.clip(g.up @ true_up_run, -1, 1))) < 1.0
    assert g.floor_height_m is not None and abs(g.floor_height_m - (-1.3)) < 0.02  # not the table top
    assert abs(g.tilt_deg - np.degrees(np.arccos(true_up_run @ prior))) < 1.0


def test_no_floor_below_the_cameras_gives_none():
    """Without a floor (only a table top and walls), the table top 0.56 m below the camera is the
    lowest pile: with ground_min_camera_height_m 0.6 it does not count, and no floor is given."""
    rng = np.random.default_rng(1)
    cfg = load_config(overrides=["landmarks.ground_min_camera_height_m=0.6"]).landmarks
    P = _room(rng, floor=False)
    g = estimate_ground(P, np.array([0, 0, 1.0]), np.array([[2.0, 2.0, 1.3]]), cfg)
    assert np.degrees(np.arccos(np.clip(g.up[2], -1, 1))) < 1.0
    assert g.floor_height_m is None
    few = estimate_ground(P[:50], np.array([0, 0, 1.0]), np.array([[2.0, 2.0, 1.3]]), cfg)
    assert few.floor_height_m is None and np.allclose(few.up, [0, 0, 1.0])


def test_a_chair_box_reaches_the_floor_only_when_near_it():
    up = np.array([0, 0, 1.0])
    centre, size = np.array([1.0, 2.0, 0.75]), np.array([0.5, 0.5, 0.6])  # seat and back seen: 0.45-1.05 m
    c, s = _rest_on_floor(centre, size, up, 0.0, 0.6)
    assert np.allclose(c, [1.0, 2.0, 0.525]) and np.allclose(s, [0.5, 0.5, 1.05])
    c, s = _rest_on_floor(np.array([1.0, 2.0, 1.5]), size, up, 0.0, 0.6)  # 1.2 m up: on a shelf
    assert np.allclose(c, [1.0, 2.0, 1.5]) and np.allclose(s, size)
