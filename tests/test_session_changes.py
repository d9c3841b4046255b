"""What a new session of a saved map finds moved or missing (semantics/session_changes.py), on
landmarks placed in front of a real camera model."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from semantics.session_changes import session_changes, views_of, visible_fraction
from slam.types import CameraIntrinsics

CAM = CameraIntrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)


def _lm(lm_id, class_id, centroid, keyframes, extent_m=0.3):
    """A landmark: an axis-aligned cube of side extent_m at `centroid`."""
    c = np.array(centroid, float)
    return SimpleNamespace(id=lm_id, class_id=class_id, class_name=f"c{class_id}", centroid_m=c, box_centre_m=c,
                           extent_m=np.full(3, extent_m), rotation=np.eye(3), keyframes=tuple(keyframes))


def _poses(n, x0=0.0):
    """n cameras at x0.. looking along +z (OpenCV optical axes = world axes)."""
    out = []
    for i in range(n):
        T = np.eye(4)
        T[:3, 3] = [x0 + 0.05 * i, 0.0, 0.0]
        out.append(T)
    return out


def test_views_count_only_cameras_that_have_the_box_in_front_and_mostly_inside():
    poses = _poses(5)
    assert views_of(_lm(0, 0, [0.1, 0.0, 2.0], []), poses, CAM, 0.5, 4.0) == 5
    assert views_of(_lm(0, 0, [0.1, 0.0, -2.0], []), poses, CAM, 0.5, 4.0) == 0  # behind
    assert views_of(_lm(0, 0, [0.1, 0.0, 6.0], []), poses, CAM, 0.5, 4.0) == 0  # too far
    assert views_of(_lm(0, 0, [3.0, 0.0, 2.0], []), poses, CAM, 0.5, 4.0) == 0  # outside the image
    assert views_of(_lm(0, 0, [0.0, 0.0, 0.2], [], extent_m=0.1), poses, CAM, 0.5, 4.0) == 0  # nearer than 0.3 m


def test_a_box_near_the_border_is_in_view_by_the_part_of_it_inside():
    """A 30 cm cube 2 m ahead projects to a rectangle about 100 px high (its near face 85 px): with
    its centre 20 px above the bottom edge, inside the 10 % border band a centroid rule would
    refuse, 64 % of it is inside and it counts as in view; 60 px below the edge, none of it is."""
    T = np.eye(4)
    at_v = lambda v_px: np.array([0.0, (v_px - CAM.cy) * 2.0 / CAM.fy, 2.0])  # noqa: E731
    half_out = visible_fraction(at_v(460.0), np.full(3, 0.3), np.eye(3), T, CAM, 4.0)
    assert 0.6 < half_out < 0.7, half_out
    assert visible_fraction(at_v(540.0), np.full(3, 0.3), np.eye(3), T, CAM, 4.0) == 0.0
    assert visible_fraction(at_v(240.0), np.zeros(3), np.eye(3), T, CAM, 4.0) == 1.0  # no extent: its centre
    assert views_of(_lm(0, 0, at_v(460.0), []), [T], CAM, 0.5, 4.0) == 1


def test_a_moved_object_is_kept_once_at_its_new_place_and_a_missing_one_flagged():
    prior = list(range(10))  # keyframes 0-9 are the prior session's; 10-14 the new one's
    poses = {k: T for k, T in zip(range(10, 15), _poses(5))}
    chair_old = _lm(1, 3, [0.0, 0.0, 2.0], prior[:4])  # in view of the new session, not seen there
    chair_new = _lm(7, 3, [1.5, 0.0, 2.5], [11, 12, 13])  # only the new session saw it
    table = _lm(2, 5, [0.2, 0.1, 2.5], [*prior[:3], 12, 13])  # seen by both: unchanged
    box_gone = _lm(3, 4, [-0.2, 0.0, 3.0], prior[5:])  # in view, not seen, no box nearby: missing
    lamp_elsewhere = _lm(4, 6, [0.0, 0.0, -3.0], prior)  # never in view of the new session: no evidence
    kept, changes = session_changes([chair_old, chair_new, table, box_gone, lamp_elsewhere], 10, poses, CAM, 3, 4.0, 0.5, 4.0)
    assert [lm.id for lm in kept] == [7, 2, 4]  # the chair once, at its new place; the box gone
    by_kind = {c.kind: c for c in changes}
    assert set(by_kind) == {"moved", "missing"} and len(changes) == 2
    moved = by_kind["moved"]
    assert moved.landmark_id == 7 and moved.prior_landmark_id == 1 and moved.views_without_observation == 5
    assert abs(moved.as_json()["moved_m"] - np.linalg.norm([1.5, 0.0, 0.5])) < 1e-3
    assert by_kind["missing"].landmark_id == 3


def test_a_partner_must_be_of_the_same_class_and_near_enough():
    poses = {k: T for k, T in zip(range(10, 15), _poses(5))}
    old = _lm(1, 3, [0.0, 0.0, 2.0], [0, 1])
    other_class = _lm(5, 4, [0.5, 0.0, 2.0], [11, 12])
    far = _lm(6, 3, [0.0, 0.0, 9.0], [12, 13])
    kept, changes = session_changes([old, other_class, far], 10, poses, CAM, 3, 4.0, 0.5, 4.0)
    assert [c.kind for c in changes] == ["missing"] and {lm.id for lm in kept} == {5, 6}


def test_a_landmark_seen_in_few_of_the_views_that_had_it_is_gone_too():
    poses = {k: T for k, T in zip(range(10, 20), _poses(10))}
    stray = _lm(1, 3, [0.0, 0.0, 2.0], [0, 1, 2, 12])  # in view of 10 new keyframes, observed by 1
    steady = _lm(2, 5, [0.2, 0.0, 2.5], [0, 1, 12, 13, 14])  # observed by 3 of 10
    kept, changes = session_changes([stray, steady], 10, poses, CAM, 3, 4.0, 0.5, 4.0, max_seen_fraction=0.2)
    assert [(c.kind, c.landmark_id) for c in changes] == [("missing", 1)] and [lm.id for lm in kept] == [2]
