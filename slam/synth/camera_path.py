"""Camera paths through a synthetic house: smooth walking tours with revisits, as `T_world_cam` poses.

In every room the camera walks two touching loops (a figure eight around the room centre P: the
first clockwise, the second anticlockwise, both passing P heading the same way), then walks to the
next room through the corridor; after the last room it walks back to the first room and starts
again. Returning to P after each loop revisits earlier views, so a default sequence holds at
least two revisits. The view turns towards the walls by up to `look_outward_deg` away from P
and looks along the path at P; height, pitch and roll oscillate slowly. Poses follow the
OpenCV optical convention (x right, y down, z forward) in the z-up world of the house.
With `bare_wall_s` > 0 the first loop turns the view straight at the first room's west wall,
kept bare of furniture and pictures, for that long: a stretch where features vanish.

Session K >= 2 (`session`) walks the same tour with another start, size and posture, all drawn
from rng (seed, 1, K) (`session_walk`): it starts at phase `start_phase` of the first room's figure
eight (0 = P before loop A, 0.5 = P before loop B; drawn in 0.15-0.4 or 0.65-0.9, inside a loop),
walks on to the end of the third figure eight there, then tours on like session 1; the loops are
`lobe_scale` (0.85-1) times as large and walked that much slower (so the view turns as fast as in
session 1), height and pitch are offset (+-8 cm, +-3 deg) and the views turn outwards by up to
5 deg more or less. So session K sees the rooms from nearly the places and directions session 1
does, at other moments and in another order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from slam.synth.layout import House

_DS_M = 0.01  # sampling step of the dense path, m


def _lobe(centre: np.ndarray, r: float, theta0: float, sign: int, outward_rad: float):
    """Loop of radius r from angle theta0; sign -1 clockwise. Returns points and view offsets."""
    n = max(int(2 * np.pi * r / _DS_M), 16)
    th = theta0 + sign * np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    pts = centre + r * np.stack([np.cos(th), np.sin(th)], 1)
    s = np.linspace(0.0, 1.0, n, endpoint=False)
    # clockwise: the outside is to the left of the motion (+), anticlockwise to the right (-)
    offset = -sign * outward_rad * np.sin(np.pi * s)
    return pts, offset


def _segment(a: np.ndarray, b: np.ndarray):
    n = max(int(np.linalg.norm(b - a) / _DS_M), 1)
    s = np.linspace(0.0, 1.0, n, endpoint=False)[:, None]
    return a + (b - a) * s, np.zeros(n)


def _s_curve(a: np.ndarray, b: np.ndarray):
    """From a to b, heading along x at both ends (cosine blend in y)."""
    n = max(int(np.linalg.norm(b - a) / _DS_M), 2)
    u = np.linspace(0.0, 1.0, n, endpoint=False)
    x = a[0] + (b[0] - a[0]) * u
    y = a[1] + (b[1] - a[1]) * (1 - np.cos(np.pi * u)) / 2
    return np.stack([x, y], 1), np.zeros(n)


def _arc(centre: np.ndarray, r: float, theta0: float, sweep: float):
    """Part of a loop without a view offset (entering or leaving the figure eight)."""
    n = max(int(abs(sweep) * r / _DS_M), 4)
    th = theta0 + sweep * np.linspace(0.0, 1.0, n, endpoint=False)
    return centre + r * np.stack([np.cos(th), np.sin(th)], 1), np.zeros(n)


def _bare_wall_offsets(offsets: np.ndarray, width: float) -> np.ndarray:
    """Turn the view of the first loop straight at the wall beside its far side (s = 0.5) for
    `width` of the loop, with cosine ramps of 0.2 loop either side."""
    s = np.linspace(0.0, 1.0, len(offsets), endpoint=False)
    d = np.abs(s - 0.5) - width / 2
    ramp = 0.2
    w = np.where(d <= 0, 1.0, np.where(d < ramp, 0.5 * (1 + np.cos(np.pi * np.clip(d / ramp, 0, 1))), 0.0))
    return offsets + (np.pi / 2 - offsets) * w


@dataclass(frozen=True)
class SessionWalk:
    """How session K's walk differs from session 1's (session 1: phase 0, scale 1, no offsets)."""

    start_phase: float  # where the first figure eight starts, fraction of it (0 = P before loop A)
    lobe_scale: float  # loop radius / path_lobe_radius_m and speed / speed_m_s, ratio (<= 1: furniture keeps its clearance)
    height_offset_m: float  # added to camera_height_m, m
    pitch_offset_deg: float  # added to pitch_deg, deg
    outward_offset_deg: float  # added to look_outward_deg, deg


FIRST_WALK = SessionWalk(0.0, 1.0, 0.0, 0.0, 0.0)


def session_walk(session: int, rng: np.random.Generator) -> SessionWalk:
    """Session `session`'s walk parameters, drawn from `rng` (session 1: FIRST_WALK, no draw)."""
    if session == 1:
        return FIRST_WALK
    half, phase, scale, dz, dpitch, dout = rng.uniform([0.0, 0.15, 0.85, -0.08, -3.0, -5.0], [1.0, 0.4, 1.0, 0.08, 3.0, 5.0])
    phase += 0.5 if half >= 0.5 else 0.0  # in loop A or in loop B, never at P where session 1 starts
    return SessionWalk(round(float(phase), 4), round(float(scale), 4), round(float(dz), 4), round(float(dpitch), 3), round(float(dout), 3))


def _first_room_walk(house: House, r: float, out: float, walk: SessionWalk, lead_m: float, bare_wall: float):
    """Session K's start: the figure eight of the first room from phase walk.start_phase to the end
    of the third figure eight, after a lead-in of `lead_m` along it. Returns (points, offsets);
    with `bare_wall` > 0 (fraction of a loop) every loop A turns the view at the bare wall."""
    P = house.rooms[0].centre_xy
    la, oa = _lobe(P - [r, 0.0], r, 0.0, -1, out)
    if bare_wall > 0:
        oa = _bare_wall_offsets(oa, bare_wall)
    lb, ob = _lobe(P + [r, 0.0], r, np.pi, +1, out)
    pts = np.concatenate([la, lb] * 4)  # the first copy holds the lead-in
    offs = np.concatenate([oa, ob] * 4)
    n = len(la) + len(lb)
    start = n + int(round(walk.start_phase * n)) - int(lead_m / _DS_M)
    return pts[start : 4 * n], offs[start : 4 * n]


def tour_2d(house: House, cfg, length_m: float, lead_m: float = 1.0, walk: SessionWalk = FIRST_WALK) -> tuple[np.ndarray, np.ndarray]:
    """Dense 2D tour points (N,2) and view offsets (N,) rad, at least `length_m` long after a
    lead-in of `lead_m` (the tour proper starts at index lead_m / 0.01).

    A room visit: enter (from a door along a cosine S-curve onto the top of a loop, then a
    quarter loop into P), loop A (clockwise, west of P), loop B (anticlockwise, east of P), leave
    (a quarter loop onto the bottom of a loop, then an S-curve to the door). All pieces meet with
    the same heading, so the path is smooth without heavy filtering. A `walk` other than
    FIRST_WALK starts in the first room's figure eight at its phase (see _first_room_walk)."""
    r = cfg.path_lobe_radius_m * walk.lobe_scale
    out = np.deg2rad(np.clip(cfg.look_outward_deg + walk.outward_offset_deg, 0.0, 90.0))
    pts, offs = [], []
    total = 0.0

    def add(p, o):
        nonlocal total
        pts.append(p)
        offs.append(o)
        total += len(p) * _DS_M

    rooms = house.rooms
    P0 = rooms[0].centre_xy
    order = list(range(len(rooms))) + list(range(len(rooms) - 2, 0, -1))  # there and back
    k = 0
    prev = None
    if walk == FIRST_WALK:
        lp, lo = _lobe(P0 + [r, 0.0], r, np.pi, +1, out)
        n_lead = int(lead_m / _DS_M)
        add(lp[-n_lead:], lo[-n_lead:])  # lead-in: the end of loop B, so the start is like later passes
    else:  # the first room's figure eights from the session's phase on, then leave as below
        bare = cfg.bare_wall_s * cfg.speed_m_s * walk.lobe_scale / (2 * np.pi * r) if cfg.bare_wall_s > 0 else 0.0
        add(*_first_room_walk(house, r, out, walk, lead_m, bare))
        _leave(add, rooms, 0, order[1 % len(order)], r)
        prev, k = (0 if order[1 % len(order)] != 0 else None), 1
    while total < length_m:
        i = order[k % len(order)]
        nxt = order[(k + 1) % len(order)]
        room = rooms[i]
        P = room.centre_xy
        cA, cB = P - [r, 0.0], P + [r, 0.0]
        west = np.array([room.x0_m, 0.0])
        east = np.array([room.x0_m + room.width_m, 0.0])
        if prev is not None and prev < i:  # from the west door onto the top of loop A
            add(*_s_curve(west, cA + [0.0, r]))
            add(*_arc(cA, r, np.pi / 2, -np.pi / 2))
        elif prev is not None and prev > i:  # from the east door onto the top of loop B
            add(*_s_curve(east, cB + [0.0, r]))
            add(*_arc(cB, r, np.pi / 2, np.pi / 2))
        la, oa = _lobe(cA, r, 0.0, -1, out)
        if k == 0 and cfg.bare_wall_s > 0:
            oa = _bare_wall_offsets(oa, cfg.bare_wall_s * cfg.speed_m_s / (2 * np.pi * r))
        add(la, oa)
        add(*_lobe(cB, r, np.pi, +1, out))
        _leave(add, rooms, i, nxt, r)
        prev = i if nxt != i else None
        k += 1
    return np.concatenate(pts), np.concatenate(offs)


def _leave(add, rooms, i: int, nxt: int, r: float) -> None:
    """From P (after loop B) of room i to the door towards room nxt and through the corridor."""
    room = rooms[i]
    P = room.centre_xy
    cA, cB = P - [r, 0.0], P + [r, 0.0]
    west = np.array([room.x0_m, 0.0])
    east = np.array([room.x0_m + room.width_m, 0.0])
    if nxt > i:  # leave east: quarter of loop B to its bottom, S-curve to the east door
        add(*_arc(cB, r, np.pi, np.pi / 2))
        add(*_s_curve(cB - [0.0, r], east))
        add(*_segment(east, np.array([rooms[nxt].x0_m, 0.0])))
    elif nxt < i:  # leave west: quarter of loop A to its bottom, S-curve to the west door
        add(*_arc(cA, r, 0.0, -np.pi / 2))
        add(*_s_curve(cA - [0.0, r], west))
        add(*_segment(west, np.array([rooms[nxt].x0_m + rooms[nxt].width_m, 0.0])))


def pose_from_angles(position_m: np.ndarray, yaw: float, pitch: float, roll: float) -> np.ndarray:
    """T_world_cam of an optical camera at `position_m` looking along (yaw, pitch), rolled by roll."""
    f = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)])
    right = np.cross(f, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(f, right)
    c, s = np.cos(roll), np.sin(roll)
    x_c = c * right + s * down
    y_c = -s * right + c * down
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x_c, y_c, f, position_m
    return T


def camera_path(house: House, cfg, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(stamps_s (N,), T_world_cam (N,4,4)) for cfg.frames frames at cfg.fps_hz and cfg.speed_m_s,
    for session cfg.session (its walk drawn first from rng, see session_walk)."""
    n = cfg.frames
    t = np.arange(n) / cfg.fps_hz
    walk = session_walk(cfg.session, rng)
    speed = cfg.speed_m_s * walk.lobe_scale
    s_needed = speed * t[-1] + 2.0
    lead_m = 1.0
    pts, offs = tour_2d(house, cfg, s_needed + 4 * cfg.path_smoothing_m, lead_m, walk)
    sigma = cfg.path_smoothing_m / _DS_M
    smooth = gaussian_filter1d(pts, sigma, axis=0, mode="nearest")
    seg = np.linalg.norm(np.diff(smooth, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    tangent = np.gradient(smooth, axis=0)
    heading = np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))
    yaw_dense = gaussian_filter1d(heading + offs, 0.05 / _DS_M, mode="nearest")
    s = arc[int(lead_m / _DS_M)] + speed * t
    x = np.interp(s, arc, smooth[:, 0])
    y = np.interp(s, arc, smooth[:, 1])
    yaw = np.interp(s, arc, yaw_dense)
    ph = rng.uniform(0, 2 * np.pi, 3)
    z = cfg.camera_height_m + walk.height_offset_m + cfg.height_amplitude_m * np.sin(2 * np.pi * t / 6.1 + ph[0])
    pitch = np.deg2rad(cfg.pitch_deg + walk.pitch_offset_deg + cfg.pitch_amplitude_deg * np.sin(2 * np.pi * t / 7.3 + ph[1]))
    roll = np.deg2rad(cfg.roll_amplitude_deg * np.sin(2 * np.pi * t / 5.2 + ph[2]))
    T = np.stack([pose_from_angles(np.array([x[k], y[k], z[k]]), yaw[k], pitch[k], roll[k]) for k in range(n)])
    return cfg.start_stamp_s + t, T
