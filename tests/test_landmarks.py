"""Object landmarks: segmentation of boxes into object observations, association across keyframes,
re-anchoring and duplicate merging after a pose change, landmark factors in the pose graph, and
real 7-Scenes frames with the ONNX detector (one landmark per physical object)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from backend.graph import LandmarkMeasurement, PoseGraph
from slam.config import load_config
from slam.types import CameraIntrinsics, Detections, OdometryEdge
from semantics.labels import label_keyframe
from semantics.landmarks import LandmarkMap, ObjectObservation, segment_objects
from tests.test_backend import _T, _square  # the square walk with biased odometry

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
KITCHEN = SHARED / "data" / "7scenes-redkitchen"
MODEL = SHARED / "models" / "yolox-nano" / "yolox_nano.onnx"
CAM = CameraIntrinsics(100.0, 100.0, 49.5, 39.5, 100, 80)


def _cfg(**landmarks):
    return load_config(overrides=[f"landmarks.{k}={v}" for k, v in landmarks.items()])


def _dets(boxes, scores, classes):
    return Detections(np.array(boxes, np.float32).reshape(-1, 4), np.array(scores, np.float32),
                      np.array(classes, np.int64), 0.0)


def _box_obs(kf_id: int, centre_cam, size=(0.3, 0.3, 0.3), class_id=0, n=6, score=0.9, sigma=0.03):
    """An object observation of a cube of points in a keyframe's camera frame."""
    g = (np.arange(n) + 0.5) / n - 0.5
    pts = np.stack(np.meshgrid(g, g, g), axis=-1).reshape(-1, 3) * np.array(size) + np.asarray(centre_cam, float)
    dist = np.full(4, 0.1)
    dist[class_id] = 0.7
    return ObjectObservation(kf_id, class_id, score, -1, np.zeros(4), pts, pts.mean(axis=0), dist,
                             np.full(3, sigma))


# --- segmentation --------------------------------------------------------------------------------


def test_object_in_front_of_a_wall_is_segmented_from_its_box():
    """A 20 x 20 px square at 1.5 m in front of a wall at 3 m; its box is larger than the object.
    The observation holds only the object's points (the wall through the box is cut off by the
    depth band), centroid on the object; a box of the same class on the same object is no second
    object; a weak box makes none."""
    cfg = _cfg()
    depth = np.full((80, 100), 3.0, np.float32)
    depth[30:50, 40:60] = 1.5
    dets = _dets([[35, 25, 65, 55], [38, 28, 62, 52], [0, 0, 20, 20]], [0.9, 0.8, 0.1], [1, 1, 0])
    obs = label_keyframe(3, depth, CAM, dets, 2, voxel_size_m=0.02, max_distance_m=4.0, background_boost=0.1)
    objs = segment_objects(obs, dets, CAM, cfg.landmarks, cfg.depth_noise)
    assert len(objs) == 1
    o = objs[0]
    assert o.kf_id == 3 and o.class_id == 1 and o.score == pytest.approx(0.9)
    assert np.all(np.abs(o.points_cam[:, 2] - 1.5) < 0.02)
    # the object spans u 40-60 px, v 30-50 px at 1.5 m: x in [-0.14, 0.16], y in [-0.14, 0.16]
    np.testing.assert_allclose(o.centroid_cam, [0.0075, 0.0075, 1.5], atol=0.02)
    assert o.distribution.argmax() == 1 and o.distribution.sum() == pytest.approx(1.0)
    # depth sigma: base + quadratic z^2, combined with the view term (15 % of a 0.3 m extent)
    depth_sigma = 0.002 + 0.0025 * 1.5**2 + 0.003  # depth_noise at 1.5 m + landmarks.centroid_depth_sigma_extra_m
    view = 0.15 * np.ptp(o.points_cam, axis=0).max()
    np.testing.assert_allclose(o.sigmas_cam, [view, view, np.hypot(view, depth_sigma)], rtol=1e-9)


def test_objects_mode_labels_the_object_and_leaves_the_wall_through_its_box_background():
    """semantics.labels.mode objects: the same scene relabelled from its object observation. The
    box-level rule gives the wall pixels inside the box the box's class too; relabelled, only the
    object's points carry it, every other point (the wall in the box included) is background."""
    from semantics.labels import relabel_by_objects

    cfg = _cfg()
    depth = np.full((80, 100), 3.0, np.float32)
    depth[30:50, 40:60] = 1.5
    dets = _dets([[35, 25, 65, 55]], [0.9], [1])
    obs = label_keyframe(3, depth, CAM, dets, 2, voxel_size_m=0.02, max_distance_m=4.0, background_boost=0.1)
    objs = segment_objects(obs, dets, CAM, cfg.landmarks, cfg.depth_noise)
    wall_in_box = (np.abs(obs.points_cam[:, 2] - 3.0) < 0.05) & (obs.pixels_uv[:, 0] >= 35) & (obs.pixels_uv[:, 0] < 65) \
        & (obs.pixels_uv[:, 1] >= 25) & (obs.pixels_uv[:, 1] < 55)
    on_object = np.abs(obs.points_cam[:, 2] - 1.5) < 0.05
    assert wall_in_box.sum() > 20 and np.all(obs.distributions[wall_in_box].argmax(axis=1) == 1)  # box rule: the class
    new = relabel_by_objects(obs, objs, 0.1)
    assert np.array_equal(new.points_cam, obs.points_cam) and np.allclose(new.distributions.sum(axis=1), 1.0)
    assert np.all(new.distributions[on_object].argmax(axis=1) == 1)
    np.testing.assert_allclose(new.distributions[on_object], obs.distributions[on_object])  # the one box: the same update
    assert np.all(new.distributions[wall_in_box].argmax(axis=1) == 2)  # background
    np.testing.assert_allclose(new.distributions[~on_object], obs.distributions[~on_object & ~wall_in_box][:1].repeat((~on_object).sum(), 0))


def _floor_lamp_scene(box):
    """A floor lamp 0.3-0.5 m in front of a wall at 3.4 m: its shade (rows 10-25, columns 35-65)
    at 2.9 m, its 4 px pole (columns 48-52, down to row 70) at 3.1 m; one lamp box."""
    depth = np.full((80, 100), 3.4, np.float32)
    depth[10:25, 35:65] = 2.9
    depth[25:70, 48:52] = 3.1
    dets = _dets([box], [0.9], [1])
    obs = label_keyframe(3, depth, CAM, dets, 2, voxel_size_m=0.02, max_distance_m=4.0, background_boost=0.1)
    return obs, dets


@pytest.mark.parametrize("box", [[33, 8, 67, 72], [30, 6, 62, 74]])  # around the lamp; shifted left, cutting the shade
def test_a_free_standing_object_is_not_the_wall_behind_it(box):
    """The lamp's central box part is mostly the wall between its pole's two sides, so the most
    central cluster is the wall: without the free-standing test, that is the object. With it, the
    wall goes on past the box and is no candidate: the shade and pole are. A box cut into the
    shade (the detector's box off by 3 px) still gives the lamp."""
    obs, dets = _floor_lamp_scene(box)
    cfg = _cfg()
    off = segment_objects(obs, dets, CAM, cfg.landmarks, cfg.depth_noise)
    assert len(off) == 1 and np.median(off[0].points_cam[:, 2]) == pytest.approx(3.4, abs=0.02)
    on = segment_objects(obs, dets, CAM, cfg.landmarks, cfg.depth_noise, free_standing=True)
    assert len(on) == 1
    z = on[0].points_cam[:, 2]
    assert np.all(z < 3.2)  # no wall point
    assert (np.abs(z - 3.1) < 0.02).sum() >= 0.8 * 4 * 45  # the pole,
    assert (np.abs(z - 2.9) < 0.02).sum() >= 0.5 * 15 * 30  # and the shade (or the part the box holds)


def test_an_object_flush_with_the_wall_keeps_its_box_points():
    """A picture on the wall (the same depth as the wall around it): one cluster that goes on past
    its box, nothing in the box that does not, so the rule changes nothing."""
    depth = np.full((80, 100), 3.0, np.float32)
    dets = _dets([[30, 20, 70, 50]], [0.9], [1])
    obs = label_keyframe(3, depth, CAM, dets, 2, voxel_size_m=0.02, max_distance_m=4.0, background_boost=0.1)
    cfg = _cfg()
    runs = [segment_objects(obs, dets, CAM, cfg.landmarks, cfg.depth_noise, free_standing=on) for on in (False, True)]
    assert [len(r) for r in runs] == [1, 1]
    assert np.array_equal(runs[0][0].point_index, runs[1][0].point_index)
    assert len(runs[1][0].point_index) >= 0.9 * 40 * 30


# --- association, re-anchoring, merging ------------------------------------------------------------


def test_landmarks_below_min_confidence_are_not_confirmed():
    """Confidence = mean observation score x (1 - 0.5^n): a cup seen 3 times at score 0.4 (0.35)
    stays unconfirmed under min_confidence 0.4, a chair seen 3 times at 0.9 (0.79) is confirmed;
    a fourth sighting at 0.9 lifts the cup to 0.52 (min_observations 3: the confidence decides)."""
    lmap = LandmarkMap(_cfg(up_axis="-y", min_observations=3).landmarks, ("chair", "table", "cup"))
    poses = {k: np.eye(4) for k in range(4)}
    for k in range(3):
        lmap.update(k, [_box_obs(k, (0.0, 0.0, 2.0)), _box_obs(k, (1.0, 0.0, 2.0), class_id=2, score=0.4)], poses)
    assert [lm.class_name for lm in lmap.landmarks()] == ["chair"]
    cup = next(lm for lm in lmap.landmarks(confirmed_only=False) if lm.class_name == "cup")
    assert cup.confidence == pytest.approx(0.4 * (1 - 0.5**3))
    lmap.update(3, [_box_obs(3, (1.0, 0.0, 2.0), class_id=2, score=0.9)], poses)
    assert sorted(lm.class_name for lm in lmap.landmarks()) == ["chair", "cup"]


@pytest.mark.parametrize("chair_centre_x_m, chair_score, chair_views, exported", [
    (0.05, 0.5, 3, ["table"]),  # a chair box over the desk in three views: the desk's better supported
    (0.05, 0.95, 5, ["chair", "table"]),  # a more confident chair (0.92 vs 0.89), more desk views: split, both kept
    (0.9, 0.5, 3, ["chair", "table"]),  # a chair beside the desk, boxes apart: two objects
])
def test_a_landmark_coinciding_with_a_better_supported_one_of_another_class_is_not_confirmed(
        chair_centre_x_m, chair_score, chair_views, exported):
    """A desk seen by six keyframes at score 0.9 and a chair landmark whose box takes most of the
    desk's volume (IoU over `other_class_box_iou`): one object the detector also called a chair.
    The chair is left out only when the desk has both more observations and a higher confidence;
    both landmarks stay in the map (unconfirmed, not deleted)."""
    lmap = LandmarkMap(_cfg(up_axis="-y", min_observations=3).landmarks, ("chair", "table", "cup"))
    poses = {k: np.eye(4) for k in range(6)}
    for k in range(6):
        obs = [_box_obs(k, (0.0, 0.0, 3.0), size=(1.2, 0.8, 0.9), class_id=1, score=0.9)]
        if k < chair_views:
            obs.append(_box_obs(k, (chair_centre_x_m, 0.05, 3.0), size=(1.0, 0.7, 0.8), class_id=0, score=chair_score))
        lmap.update(k, obs, poses)
    assert sorted(lm.class_name for lm in lmap.landmarks(confirmed_only=False)) == ["chair", "table"]
    assert sorted(lm.class_name for lm in lmap.landmarks()) == exported


def test_observations_associate_and_a_corrected_pose_merges_the_duplicate():
    """One object seen from keyframes 0, 1, 2: with keyframe 2's pose off by 0.8 m the third view
    starts a second landmark; once the pose is corrected the re-anchoring merges it back."""
    cfg = _cfg(up_axis="-y", min_observations=1)
    lmap = LandmarkMap(cfg.landmarks, ("chair", "table", "cup"))
    poses = {0: np.eye(4), 1: _T(0.3, (0.5, 0.0, 0.0)), 2: _T(-0.4, (-0.6, 0.0, 0.2))}
    obj_world = np.array([0.2, 0.1, 2.0])

    def seen_from(k, T_true):
        c = (np.linalg.inv(T_true) @ np.append(obj_world, 1.0))[:3]
        return _box_obs(k, c)

    assert lmap.update(0, [seen_from(0, poses[0])], poses).assigned == (0,)
    assert lmap.update(1, [seen_from(1, poses[1])], poses).assigned == (0,)
    wrong = dict(poses)
    wrong[2] = _T(0.0, (0.8, 0.0, 0.0)) @ poses[2]
    up = lmap.update(2, [seen_from(2, poses[2])], wrong)
    assert up.assigned == (1,) and up.created == (1,) and up.merged == ()
    assert len(lmap.landmarks()) == 2
    merged = lmap.reanchor(poses)
    assert merged == [(0, 1)]
    assert lmap.recomputed == [1]  # only the landmark seen by the moved keyframe
    (lm,) = lmap.landmarks()
    assert lm.id == 0 and lm.n_observations == 3 and lm.keyframes == (0, 1, 2)
    np.testing.assert_allclose(lm.centroid_m, obj_world, atol=1e-9)
    np.testing.assert_allclose(lm.box_centre_m, obj_world, atol=1e-9)
    # three yawed copies of a cube (points 0.25 m apart at the ends): vertical extent exact, the
    # horizontal ones between the cube's side and its union's diagonal
    assert lm.extent_m[2] == pytest.approx(0.25) and np.all((lm.extent_m[:2] > 0.25) & (lm.extent_m[:2] < 0.36))
    np.testing.assert_allclose(lm.rotation[:, 2], [0, -1, 0], atol=1e-12)
    assert lm.confidence == pytest.approx(0.9 * (1 - 0.5**3))
    # centroid covariance: three observations of 3 cm isotropic noise
    np.testing.assert_allclose(lm.covariance_m2, np.eye(3) * 0.03**2 / 3, atol=1e-12)


def test_landmarks_are_associated_only_within_a_map_segment():
    """Two chairs 0.7 m apart. Keyframes 0 and 1 (segment 0) see chair A; keyframes 2 and 3
    start segment 2 after a tracking loss, its frame unrelated, and see chair B where their
    guessed poses put it 0.10 m from A: a match within one segment, none across two. Once the
    segments are joined (2's poses moved to the truth, one segment), B is a landmark of its own
    beside A, and a third view of A from the joined segment goes to A."""
    cfg = _cfg(up_axis="-y", min_observations=1)
    lmap = LandmarkMap(cfg.landmarks, ("chair", "table", "cup"))
    chair_a, chair_b = np.array([0.0, 0.0, 2.0]), np.array([0.7, 0.0, 2.0])
    truth = {0: np.eye(4), 1: _T(0.2, (0.3, 0.0, 0.0)), 2: _T(-0.1, (0.9, 0.0, 0.1)), 3: _T(0.1, (1.1, 0.0, 0.0)), 4: _T(0.0, (0.2, 0.0, 0.2))}
    guessed = dict(truth)  # segment 2's frame: off by the distance between the chairs (less 0.10 m)
    for k in (2, 3):
        guessed[k] = _T(0.0, (-0.6, 0.0, 0.0)) @ truth[k]

    def seen_from(k, obj):
        return _box_obs(k, (np.linalg.inv(truth[k]) @ np.append(obj, 1.0))[:3])

    split = {0: 0, 1: 0, 2: 2, 3: 2, 4: 0}
    assert lmap.update(0, [seen_from(0, chair_a)], guessed, segments=split).assigned == (0,)
    assert lmap.update(1, [seen_from(1, chair_a)], guessed, segments=split).assigned == (0,)
    # without the segments the guessed poses would match B to A's landmark
    other = LandmarkMap(cfg.landmarks, ("chair", "table", "cup"))
    for k in (0, 1):
        other.update(k, [seen_from(k, chair_a)], guessed)
    assert other.update(2, [seen_from(2, chair_b)], guessed).assigned == (0,)
    up = lmap.update(2, [seen_from(2, chair_b)], guessed, segments=split)
    assert up.assigned == (1,) and up.created == (1,)
    assert lmap.update(3, [seen_from(3, chair_b)], guessed, segments=split).assigned == (1,)
    assert lmap.merge_duplicates(guessed, segments=split) == []  # coincident, but in two segments
    joined = dict.fromkeys(truth, 0)
    assert lmap.reanchor(truth, segments=joined) == []  # at the true poses: two chairs
    assert lmap.update(4, [seen_from(4, chair_a)], truth, segments=joined).assigned == (0,)
    by_id = {lm.id: lm for lm in lmap.landmarks()}
    assert by_id[0].keyframes == (0, 1, 4) and by_id[1].keyframes == (2, 3)
    np.testing.assert_allclose(by_id[1].box_centre_m, chair_b, atol=1e-9)


def test_reanchor_moves_landmarks_rigidly_and_keeps_two_objects_seen_together():
    """Two chairs 0.35 m apart seen together by both keyframes stay two landmarks (never merged,
    though within the gate); moving every pose by one rigid motion moves every landmark by it."""
    cfg = _cfg(up_axis="-y", min_observations=2)
    lmap = LandmarkMap(cfg.landmarks, ("chair", "table", "cup"))
    poses = {0: np.eye(4), 1: _T(0.2, (0.3, 0.0, 0.1))}
    chairs = [np.array([0.0, 0.0, 2.0]), np.array([0.35, 0.0, 2.0])]
    for k in (0, 1):
        obs = [_box_obs(k, (np.linalg.inv(poses[k]) @ np.append(c, 1))[:3], size=(0.3, 0.3, 0.3)) for c in chairs]
        lmap.update(k, obs, poses)
    lms = lmap.landmarks()
    assert len(lms) == 2 and all(lm.n_observations == 2 for lm in lms)
    before = {lm.id: lm for lm in lms}
    G = _T(0.7, (1.0, -0.5, 3.0))
    moved = {k: G @ T for k, T in poses.items()}
    assert lmap.reanchor(moved) == []
    assert sorted(lmap.recomputed) == [0, 1]
    for lm in lmap.landmarks():
        b = before[lm.id]
        np.testing.assert_allclose(lm.centroid_m, G[:3, :3] @ b.centroid_m + G[:3, 3], atol=1e-9)
        np.testing.assert_allclose(lm.covariance_m2, G[:3, :3] @ b.covariance_m2 @ G[:3, :3].T, atol=1e-12)
        # the points are voxelised on the world grid for the extent: equal up to a voxel
        np.testing.assert_allclose(lm.extent_m, b.extent_m, atol=cfg.landmarks.map_voxel_size_m)
    assert lmap.reanchor(moved) == [] and lmap.recomputed == []  # nothing moved: nothing recomputed
    nudged = {k: _T(0.0, (0.0005, 0.0, 0.0)) @ T for k, T in moved.items()}  # 0.5 mm < 2 mm tolerance
    assert lmap.reanchor(nudged) == [] and lmap.recomputed == []
    nudged[1] = _T(0.0, (0.005, 0.0, 0.0)) @ moved[1]  # 5 mm: both landmarks saw keyframe 1
    lmap.reanchor(nudged)
    assert sorted(lmap.recomputed) == [0, 1]


def test_landmark_centroid_is_the_graphs_position_when_the_graph_holds_it():
    """One source of landmark positions: with the graph's positions handed in, a landmark's
    centroid is the graph's (not the weighted mean of its observations); a landmark the graph
    does not hold keeps the weighted mean; the gate keeps testing against the weighted mean
    (`mean_centroid_m`). A graph position that moved (poses unchanged, even by less than the
    re-anchoring tolerance) becomes the centroid as it is, without recomputing the landmark."""
    cfg = _cfg(up_axis="-y", min_observations=1)
    lmap = LandmarkMap(cfg.landmarks, ("chair", "table", "cup"))
    poses = {0: np.eye(4), 1: _T(0.1, (0.2, 0.0, 0.0))}
    chair, table = np.array([0.0, 0.0, 2.0]), np.array([1.0, 0.0, 2.5])
    local = lambda k, c: (np.linalg.inv(poses[k]) @ np.append(c, 1))[:3]  # noqa: E731
    lmap.update(0, [_box_obs(0, local(0, chair)), _box_obs(0, local(0, table), class_id=1)], poses)
    mean = {lm.id: lm.centroid_m.copy() for lm in lmap.landmarks()}
    graph_chair = chair + [0.01, -0.02, 0.015]  # the graph's L(0): not the mean of the observations
    up = lmap.update(1, [_box_obs(1, local(1, chair)), _box_obs(1, local(1, table), class_id=1)], poses, {0: graph_chair})
    assert up.assigned == (0, 1)
    np.testing.assert_array_equal(lmap.landmark(0).centroid_m, graph_chair)
    np.testing.assert_allclose(lmap.landmark(1).centroid_m, mean[1], atol=1e-9)  # not in the graph: the mean
    assert np.linalg.norm(lmap.landmark(0).centroid_m - mean[0]) > 0.02
    np.testing.assert_allclose(lmap.landmark(0).mean_centroid_m, mean[0], atol=1e-9)  # both views agree
    assert lmap.reanchor(poses, {0: graph_chair + [0.001, 0, 0]}) == [] and lmap.recomputed == []  # 1 mm < 2 mm
    np.testing.assert_array_equal(lmap.landmark(0).centroid_m, graph_chair + [0.001, 0, 0])
    assert lmap.reanchor(poses, {0: graph_chair + [0.004, 0, 0], 1: table}) == [] and lmap.recomputed == []
    np.testing.assert_allclose(lmap.landmark(0).centroid_m, graph_chair + [0.004, 0, 0])
    np.testing.assert_array_equal(lmap.landmark(1).centroid_m, table)
    np.testing.assert_allclose(lmap.landmark(1).mean_centroid_m, mean[1], atol=1e-9)


# --- landmarks in the pose graph --------------------------------------------------------------------




def _graph_with_landmarks(use_landmarks: bool, merge_pairs: bool = False) -> tuple[PoseGraph, list[np.ndarray], np.ndarray]:
    """The square of test_backend with biased odometry; landmarks on a ring outside it, each
    observed (with 1 cm noise) by every keyframe that has it 0.3-3.5 m in front. `merge_pairs`:
    only the first four and the last four keyframes observe landmarks, and the last ones give
    them new ids (k + 100), as if the association had missed them."""
    gt = _square()
    rng = np.random.default_rng(4)
    ang = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    lms = np.stack([1.0 + 2.2 * np.cos(ang), -0.3 + 0.2 * np.sin(3 * ang), 1.0 + 2.2 * np.sin(ang)], axis=1)
    # observations here are precise (1 cm noise, 2 cm sigmas): no floor on their sigmas
    graph = PoseGraph(load_config(overrides=["backend.landmark_min_sigma_m=0"]).backend)
    bias = _T(np.deg2rad(0.7), (0.01, 0.0, 0.0))
    added: set[int] = set()
    for i, T in enumerate(gt):
        edge = None if i == 0 else OdometryEdge(i - 1, i, np.linalg.inv(gt[i - 1]) @ T @ bias, np.full(6, 0.02))
        graph.add_keyframe(i, T, edge)
        if not use_landmarks or (merge_pairs and 3 < i < 13):
            continue
        meas = []
        for k, p in enumerate(lms):
            p_cam = (np.linalg.inv(T) @ np.append(p, 1.0))[:3]
            if not (0.3 < p_cam[2] < 3.5 and abs(p_cam[0]) < p_cam[2]):
                continue
            lm_id = k + 100 if merge_pairs and i >= 13 else k
            if lm_id not in added:
                T_est = graph.pose(i)
                graph.add_landmark(lm_id, (T_est @ np.append(p_cam, 1.0))[:3])
                added.add(lm_id)
            meas.append(LandmarkMeasurement(lm_id, p_cam + rng.normal(0, 0.01, 3), np.full(3, 0.02)))
        graph.add_landmark_observations(i, meas)
    return graph, gt, lms


def _errors(graph: PoseGraph, gt: list[np.ndarray]) -> np.ndarray:
    poses = graph.poses()
    return np.array([np.linalg.norm(poses[i][:3, 3] - gt[i][:3, 3]) for i in range(len(gt))])


def test_landmark_observations_remove_odometry_drift():
    plain, gt, _ = _graph_with_landmarks(False)
    with_lm, _, lms = _graph_with_landmarks(True)
    e0, e1 = _errors(plain, gt), _errors(with_lm, gt)
    assert e0[-1] > 0.2  # ~27 cm of drift at the end without landmarks
    assert e1[-1] < e0[-1] / 5 and e1.max() < 0.06, (e0[-1], e1)
    pos = with_lm.landmark_positions()
    assert len(pos) >= 10 and with_lm.num_landmark_observations > 40
    err = [np.linalg.norm(pos[k] - lms[k]) for k in pos]
    assert max(err) < 0.08, err


def test_merging_duplicate_landmarks_closes_the_loop():
    """Seen at the start and again at the end of the square under other ids, the objects do not
    tie the end to the start (odometry drift stays); merging each duplicate pair closes the loop."""
    graph, gt, lms = _graph_with_landmarks(True, merge_pairs=True)
    before = _errors(graph, gt)[-1]
    pos = graph.landmark_positions()
    pairs = [(k, k + 100) for k in range(len(lms)) if k in pos and k + 100 in pos]
    assert len(pairs) >= 3
    for keep, drop in pairs:
        graph.merge_landmarks(keep, drop)
    after = _errors(graph, gt)[-1]
    pos2 = graph.landmark_positions()
    assert all(drop not in pos2 and keep in pos2 for keep, drop in pairs)
    assert before > 0.2 and after < before / 3, (before, after)  # 24 cm -> 6 cm
    for keep, _ in pairs:
        assert np.linalg.norm(pos2[keep] - lms[keep]) < 0.08
    with pytest.raises(ValueError, match="never added"):
        graph.add_landmark_observation(3, 999, np.array([0.0, 0.0, 1.0]), np.full(3, 0.02))


# --- real frames ---------------------------------------------------------------------------------------


def _kitchen_run(segments, keyframe_every: int, cfg):
    """Detection (every semantics.detection.every_n_frames) + median flow + labelling + landmarks over the
    frame ranges in `segments` (the tracker restarts at each), a keyframe every
    `keyframe_every` frames with its ground-truth pose. Returns the map, the poses and the
    confirmed landmarks after each segment."""
    from slam.sources.base import depth_mm_to_m
    from slam.sources.images import read_depth_raw, read_rgb
    from semantics.detector import make_detector
    from semantics.labels import label_keyframe_with_config
    from semantics.tracking import BoxTracker

    sc = cfg.semantics
    cam = CameraIntrinsics(585.0, 585.0, 320.0, 240.0, 640, 480)
    det = make_detector(f"onnx:{MODEL}", sc)
    lmap = LandmarkMap(cfg.landmarks, sc.classes)
    poses: dict[int, np.ndarray] = {}
    snapshots = []
    for frames in segments:
        tracker = BoxTracker(sc.tracking)
        for i in frames:
            rgb = read_rgb(KITCHEN / f"frame-{i:06d}.color.jpg")
            d = det.detect(rgb, None, i / 30) if i % sc.detection.every_n_frames == 0 else None
            boxes = tracker.update(rgb, d, i / 30)
            if i % keyframe_every == 0:
                depth = depth_mm_to_m(read_depth_raw(KITCHEN / f"frame-{i:06d}.depth.png"))
                poses[i] = np.loadtxt(KITCHEN / f"frame-{i:06d}.pose.txt")
                kobs = label_keyframe_with_config(i, depth, cam, boxes.as_detections(), sc)
                lmap.update(i, segment_objects(kobs, boxes, cam, cfg.landmarks, cfg.depth_noise), poses)
        snapshots.append(lmap.landmarks())
    return lmap, poses, snapshots


@pytest.fixture(scope="module")
def kitchen():
    if not MODEL.exists() or not (KITCHEN / "frame-000999.color.jpg").exists():
        pytest.skip(f"needs {MODEL} and {KITCHEN} (../shared reference data)")
    return _kitchen_run([range(151), range(900, 1000)], 10, _cfg(up_axis="none"))


def _by_class(lms):
    out = {}
    for lm in lms:
        out.setdefault(lm.class_name, []).append(lm)
    return out


def _no_duplicates(lms, min_gap_m=0.3):
    for group in _by_class(lms).values():
        for i, a in enumerate(group):
            for b in group[i + 1:]:
                assert np.linalg.norm(a.centroid_m - b.centroid_m) > min_gap_m, (a.class_name, a.id, b.id)


def test_kitchen_one_landmark_per_object(kitchen):
    """Frames 0-150 of redkitchen (looked at: the dining table with a mug on it, the chair beside
    it on the left, the chair behind it, the front chair's back at the bottom edge in the first
    frames only; then the counter), ONNX every 5th frame, median flow between, a keyframe every
    10th frame with its ground-truth pose: one confirmed landmark for the table, one for the cup,
    one each for the two chairs, no duplicates; the cup lies on the table."""
    _, poses, (lms, _) = kitchen
    by_class = _by_class(lms)
    assert len(by_class.get("table", [])) == 1 and len(by_class.get("cup", [])) == 1, by_class.keys()
    chairs = by_class.get("chair", [])
    assert len(chairs) == 2, [(c.centroid_m, c.keyframes) for c in chairs]
    _no_duplicates(lms)
    table, cup = by_class["table"][0], by_class["cup"][0]
    assert table.n_observations >= 8 and cup.n_observations >= 8  # seen in frames 0-80
    assert all(c.n_observations >= 5 for c in chairs)
    # the cup sits on the table top: inside the table's box grown by 10 cm, above its centre
    local = table.rotation.T @ (cup.centroid_m - table.box_centre_m)
    assert np.all(np.abs(local) <= table.extent_m / 2 + 0.10), (local, table.extent_m)
    up = -poses[0][:3, 1]  # the first camera is roughly upright: its -y is about up
    assert (cup.centroid_m - table.centroid_m) @ up > 0.03
    assert 0.8 < table.extent_m.max() < 2.0 and cup.extent_m.max() < 0.4


def test_kitchen_loop_end_sees_the_same_landmarks(kitchen):
    """Frames 900-999 come back to the table (looked at: the mug and a small cup on the table, the
    two chairs behind it, the chair on the left at the edge from frame 970, two screens on the
    wall): the table, the cup and both chairs of the start are observed again by their own
    landmarks; the table stays one landmark, the second cup, the second chair behind the table and
    the two screens are one each, no duplicates. Re-anchoring with every pose moved rigidly moves every landmark with them."""
    lmap, poses, (start, end) = kitchen
    by_id = {lm.id: lm for lm in end}
    for lm in start:
        if lm.class_name in ("table", "cup", "chair"):
            assert max(by_id[lm.id].keyframes) >= 900, (lm.class_name, lm.id, by_id[lm.id].keyframes)
    by_class = _by_class(end)
    assert len(by_class["table"]) == 1 and len(by_class["cup"]) == 2 and len(by_class["monitor"]) == 2
    assert len(by_class["chair"]) == 3, [(c.id, c.centroid_m, c.keyframes) for c in by_class["chair"]]
    _no_duplicates(end)
    G = _T(0.5, (0.2, 0.1, -0.3))
    before = {lm.id: lm.centroid_m for lm in lmap.landmarks(confirmed_only=False)}
    assert lmap.reanchor({k: G @ T for k, T in poses.items()}) == []
    for lm in lmap.landmarks(confirmed_only=False):
        np.testing.assert_allclose(lm.centroid_m, G[:3, :3] @ before[lm.id] + G[:3, 3], atol=1e-9)


def test_loop_closure_merges_the_objects_seen_again():
    """Objects on a ring around the drifting square, seen through LandmarkMap + PoseGraph
    (slam/objects.py) from the first and the last four keyframes: at the end of the square the drift (~27 cm) makes the objects of the start
    look like new ones; once the true loop is accepted, re-anchoring merges every duplicate, in
    the map and in the graph, and each object is one landmark near its true position."""
    from slam.objects import add_keyframe_objects, reanchor_objects
    from slam.types import LoopConstraint

    cfg = _cfg(up_axis="-y", min_observations=1)
    gt = _square()
    ang = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    objs = np.stack([1.0 + 2.2 * np.cos(ang), np.zeros(8), 1.0 + 2.2 * np.sin(ang)], axis=1)
    lmap = LandmarkMap(cfg.landmarks, ("chair", "table", "cup"))
    graph = PoseGraph(cfg.backend)
    bias = _T(np.deg2rad(0.7), (0.01, 0.0, 0.0))
    visible: set[int] = set()
    for i, T in enumerate(gt):
        edge = None if i == 0 else OdometryEdge(i - 1, i, np.linalg.inv(gt[i - 1]) @ T @ bias, np.full(6, 0.02))
        graph.add_keyframe(i, T, edge)
        seen = []
        for k, p in enumerate(objs if i <= 3 or i >= 13 else []):  # objects only near the start
            c = (np.linalg.inv(T) @ np.append(p, 1.0))[:3]
            if 0.3 < c[2] < 3.5 and abs(c[0]) < c[2]:
                seen.append(_box_obs(i, c, size=(0.2, 0.2, 0.2), class_id=k % 3, sigma=0.01))
                visible.add(k)
        add_keyframe_objects(lmap, graph, i, seen)
    objs = objs[sorted(visible)]
    drifted = len(lmap.landmarks())
    assert len(objs) >= 4 and drifted > len(objs)  # duplicates before the loop
    n = len(gt) - 1
    decision = graph.add_loop(LoopConstraint(n, 0, np.linalg.inv(gt[0]) @ gt[n], np.full(6, 0.01), 0.9, 100))
    assert decision.accepted, decision.reason
    merged = reanchor_objects(lmap, graph)
    assert len(merged) == drifted - len(objs)
    lms = lmap.landmarks()
    assert len(lms) == len(objs) and len(graph.landmark_positions()) == len(objs)
    for lm in lms:
        err = np.linalg.norm(objs - lm.centroid_m, axis=1)
        assert err.min() < 0.08 and lm.class_id == sorted(visible)[int(np.argmin(err))] % 3
    for lm_id, p in graph.landmark_positions().items():
        assert np.linalg.norm(p - lmap.landmark(lm_id).centroid_m) < 0.05


def test_the_far_side_of_an_object_joins_its_landmark_and_a_neighbour_does_not():
    """Three keyframes see the front of a 0.3 m object (their centroids agree: the landmark's
    mean is tight), a fourth its back 0.2 m deeper: the partial-view offset does not average out
    over the views, so the back joins the landmark; a same-class object 0.5 m away does not."""
    cfg = _cfg(min_observations=1)
    lmap = LandmarkMap(cfg.landmarks, ("lamp", "chair", "table"))
    poses = {k: np.eye(4) for k in range(5)}
    for k in range(3):
        assert lmap.update(k, [_box_obs(k, (0.0, 0.0, 2.0), size=(0.3, 0.3, 0.02), sigma=0.045)], poses).assigned == (0,)
    back = lmap.update(3, [_box_obs(3, (0.0, 0.0, 2.2), size=(0.3, 0.3, 0.02), sigma=0.045)], poses)
    assert back.assigned == (0,) and back.created == ()
    other = lmap.update(4, [_box_obs(4, (0.5, 0.0, 2.1), size=(0.3, 0.3, 0.02), sigma=0.045)], poses)
    assert other.created == (1,)
    assert [lm.n_observations for lm in lmap.landmarks()] == [4, 1]


def _floor_standing_obs(kf_id: int, floor_in_front_m: float) -> ObjectObservation:
    """A 0.4 m cube standing on the floor (z = 0, up z; world = camera frame) with a strip of
    floor points in front of it (-y) reaching `floor_in_front_m` out, as a box's lower part catches."""
    g = (np.arange(8) + 0.5) / 8
    cube = np.stack(np.meshgrid(g, g, g), axis=-1).reshape(-1, 3) * 0.4 + np.array([-0.2, -0.2, 0.06])
    gx, gy = np.meshgrid(np.linspace(-0.2, 0.2, 8), np.linspace(-0.2 - floor_in_front_m, -0.2, 16))
    floor = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, 0.01)], axis=1)
    pts = np.concatenate([cube, floor])
    dist = np.array([0.7, 0.1, 0.1, 0.1])
    return ObjectObservation(kf_id, 0, 0.9, -1, np.zeros(4), pts, pts.mean(axis=0), dist, np.full(3, 0.03))


@pytest.mark.parametrize("band_m", [0.0, 0.05])
def test_floor_in_front_of_an_object_is_not_part_of_its_box(band_m):
    """With the floor known, points within `floor_band_m` of it are left out of the extent and the
    box (of a class that is no floor class) that reached into the band extends to the floor: the
    box centre is the cube's; without the band the floor strip drags it 15 cm forward."""
    cfg = _cfg(up_axis="z", min_observations=1, floor_band_m=band_m, map_voxel_size_m=0.03)
    lmap = LandmarkMap(cfg.landmarks, ("box", "chair", "table"))
    poses = {k: np.eye(4) for k in range(3)}
    for k in range(3):
        lmap.update(k, [_floor_standing_obs(k, 0.6)], poses)
    lmap.set_ground(np.array([0.0, 0.0, 1.0]), 0.0, poses)
    (lm,) = lmap.landmarks()
    centre_error_m = np.linalg.norm(lm.box_centre_m - np.array([0.0, 0.0, 0.2]))
    if band_m > 0:
        assert centre_error_m < 0.04 and lm.box_centre_m[2] - lm.extent_m[2] / 2 == pytest.approx(0.0)
    else:
        assert centre_error_m > 0.15


def _cube_obs(kf_id: int, floor_in_front_m: float = 0.0, column_only: bool = False) -> ObjectObservation:
    """The 0.4 m cube of `_floor_standing_obs` (all of it, or only its front corner column, 0.1 x
    0.05 m, as a box at the image corner catches it) with `floor_in_front_m` of floor strip."""
    g = (np.arange(8) + 0.5) / 8
    cube = np.stack(np.meshgrid(g, g, g), axis=-1).reshape(-1, 3) * 0.4 + np.array([-0.2, -0.2, 0.06])
    if column_only:
        cube = cube[(cube[:, 0] > 0.1) & (cube[:, 1] < -0.15)]
    parts = [cube]
    if floor_in_front_m > 0:
        gx, gy = np.meshgrid(np.arange(-0.2, 0.2 + 1e-9, 0.025), np.arange(-0.2 - floor_in_front_m, -0.2 + 1e-9, 0.025))
        parts.append(np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, 0.01)], axis=1))
    pts = np.concatenate(parts)
    dist = np.array([0.7, 0.1, 0.1, 0.1])
    return ObjectObservation(kf_id, 0, 0.9, -1, np.zeros(4), pts, pts.mean(axis=0), dist, np.full(3, 0.03))


def test_a_corner_view_that_is_mostly_floor_merges_with_its_object_on_the_ground():
    """Three views of a cube on the floor and two (seen apart) of its corner column with a 0.8 m
    floor strip in front (a box at the image corner): two landmarks, the second mostly floor, no
    duplicate under the run's up axis. With the floor known its strip leaves the extent, the
    column lies inside the cube's box, and `merge_duplicates` makes them one landmark (of 5 views)."""
    cfg = _cfg(up_axis="z", min_observations=1, map_voxel_size_m=0.03)
    lmap = LandmarkMap(cfg.landmarks, ("box", "chair", "table"))
    poses = {k: np.eye(4) for k in range(5)}
    for k in range(3):
        lmap.update(k, [_cube_obs(k)], poses)
    for k in (3, 4):
        lmap.update(k, [_cube_obs(k, floor_in_front_m=0.8, column_only=True)], poses)
    assert [lm.n_observations for lm in lmap.landmarks()] == [3, 2]
    assert lmap.merge_duplicates(poses) == []
    lmap.set_ground(np.array([0.0, 0.0, 1.0]), 0.0, poses)
    assert lmap.merge_duplicates(poses) == [(0, 1)]
    (lm,) = lmap.landmarks()
    assert lm.n_observations == 5 and np.linalg.norm(lm.box_centre_m - np.array([0.0, 0.0, 0.23])) < 0.05


def _wall_obs(kf_id: int, x_max_m: float) -> ObjectObservation:
    """Points of a wall at 2 m depth from x = -0.3 m to `x_max_m` (a 0.6 m picture from -0.3 to
    0.3 m, then bare wall), 0.4 m high, with the box those points project to in CAM."""
    gx, gy = np.meshgrid(np.arange(-0.3, x_max_m + 1e-9, 0.01), np.arange(-0.2, 0.2 + 1e-9, 0.01))
    pts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, 2.0)], axis=1)
    u, v = CAM.fx * pts[:, 0] / 2.0 + CAM.cx, CAM.fy * pts[:, 1] / 2.0 + CAM.cy
    box = np.array([u.min(), v.min(), u.max(), v.max()])
    dist = np.array([0.7, 0.1, 0.1, 0.1])
    return ObjectObservation(kf_id, 0, 0.9, -1, box, pts, pts.mean(axis=0), dist, np.full(3, 0.03), CAM)


@pytest.mark.parametrize("fraction", [0.0, 0.5])
def test_wall_beside_a_picture_that_one_box_catches_is_not_its_extent(fraction):
    """Three views of a picture; the third one's box reaches 0.3 m past it onto the wall. The wall
    strip is in every view's image but in one box: with `box_support_fraction` 0.5 it is left out
    of the extent (0.6 m wide, centred on the picture); without, the box is 0.9 m wide."""
    cfg = _cfg(up_axis="-y", min_observations=1, box_support_fraction=fraction)
    lmap = LandmarkMap(cfg.landmarks, ("picture", "chair", "table"))
    poses = {k: np.eye(4) for k in range(3)}
    for k in range(3):
        lmap.update(k, [_wall_obs(k, 0.6 if k == 2 else 0.3)], poses)
    (lm,) = lmap.landmarks()
    if fraction > 0:
        assert lm.extent_m[0] == pytest.approx(0.6, abs=0.04) and abs(lm.box_centre_m[0]) < 0.02
    else:
        assert lm.extent_m[0] > 0.8 and lm.box_centre_m[0] > 0.1


def _slab_obs(kf_id: int, x0_m: float, x1_m: float, class_id: int = 0, depth_m: float = 3.0) -> ObjectObservation:
    """An observation of a box-shaped object's part x in [x0, x1] (0.8 m high, 0.8 m deep) on a
    5 cm grid, in a keyframe's camera frame (x right, z forward)."""
    xs, ys, zs = np.arange(x0_m, x1_m + 1e-9, 0.05), np.arange(-0.4, 0.401, 0.05), depth_m + np.arange(-0.4, 0.401, 0.05)
    pts = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1).reshape(-1, 3)
    dist = np.full(4, 0.1)
    dist[class_id] = 0.7
    return ObjectObservation(kf_id, class_id, 0.9, -1, np.zeros(4), pts, pts.mean(axis=0), dist, np.full(3, 0.03))


@pytest.mark.parametrize("parts, merged", [
    (((-1.1, 0.4), (-0.4, 1.1)), True),  # a 2.2 m sofa's two ends, seen apart: one surface
    (((-0.46, -0.01), (0.01, 0.46)), False),  # two 0.45 m chairs side by side, 2 cm apart
])
def test_two_ends_of_one_object_seen_apart_merge_and_neighbours_do_not(parts, merged):
    """Keyframes 0-1 see one part, 2-3 the other, first with a pose 1.5 m off (a kidnap's new
    segment) so that they start a second landmark; once the poses agree the re-anchoring merges
    the two when they share a surface (most of the smaller one's points within cluster_radius_m
    of the other's), which the box and centroid tests (disabled here) would not show."""
    cfg = _cfg(min_observations=1, overlap_fraction=1.0, max_association_distance_m=0.5)
    lmap = LandmarkMap(cfg.landmarks, ("sofa", "chair", "table"))
    poses = {k: np.eye(4) for k in range(4)}
    wrong = {k: (_T(0.0, (1.5, 0.0, 0.0)) if k >= 2 else np.eye(4)) for k in range(4)}
    for k in range(4):
        lmap.update(k, [_slab_obs(k, *parts[k // 2])], wrong)
    assert len(lmap.landmarks()) == 2
    assert lmap.reanchor(poses) == ([(0, 1)] if merged else [])
    assert len(lmap.landmarks()) == (1 if merged else 2)


@pytest.mark.parametrize("second_centre_x_m, one", [
    (0.02, True),  # the detector split one chair into two boxes in keyframe 0: the boxes coincide
    (0.6, False),  # two chairs side by side, seen together: two landmarks
])
def test_two_landmarks_seen_together_are_one_only_where_their_boxes_coincide(second_centre_x_m, one):
    """Keyframe 0 has two chair observations (joint assignment: two landmarks, seen together);
    keyframes 1-2 see the first again. Solid objects share no volume: where each box lies mostly
    inside the other's (`coincident_box_fraction`) the two are one object and merge, keeping the
    one with more observations; 0.6 m apart they stay two."""
    cfg = _cfg(up_axis="-y", min_observations=1)
    lmap = LandmarkMap(cfg.landmarks, ("chair", "table", "sofa"))
    poses = {k: np.eye(4) for k in range(3)}
    first = lmap.update(0, [_box_obs(0, (0.0, 0.0, 2.0), size=(0.5, 0.5, 0.5)),
                            _box_obs(0, (second_centre_x_m, 0.0, 2.0), size=(0.46, 0.5, 0.5))], poses)
    assert first.assigned == ((0, 0) if one else (0, 1))  # each started one; split: merged at once
    merged = list(first.merged)
    merged += [m for k in (1, 2) for m in lmap.update(k, [_box_obs(k, (0.0, 0.0, 2.0), size=(0.5, 0.5, 0.5))], poses).merged]
    assert lmap.merge_duplicates(poses) == []  # nothing left to merge
    found = lmap.landmarks()
    assert len(found) == (1 if one else 2)
    if one:
        assert merged == [(0, 1)] and found[0].keyframes == (0, 1, 2) and found[0].n_observations == 3
        assert len(lmap.observations(0)) == 4  # both of keyframe 0's
    else:
        assert merged == [] and [lm.keyframes for lm in found] == [(0, 1, 2), (0,)]


def test_a_new_session_splits_an_object_moved_by_less_than_association_reaches():
    """Prior session (keyframes 0-3): a lamp (a 0.3 m cube of points). New session (keyframes
    4-7): the lamp 0.45 m to the side, where association joined its views to the prior landmark.
    `split_moved` splits it: the prior landmark keeps the prior views and its place, a new one
    stands at the new place (session_changes then finds the prior one gone and the object moved).
    Moved by a third of its size, its new views lie inside the prior box: one landmark stays."""
    cfg = _cfg(min_observations=1)
    poses = {k: np.eye(4) for k in range(8)}
    lamp, lamp_new = (1.0, 0.0, 2.0), (1.45, 0.0, 2.0)
    lmap = LandmarkMap(cfg.landmarks, ("box", "lamp", "table"))
    lmap.restore(0, [_box_obs(k, (0.0, 0.0, 2.0)) for k in range(8)], poses)  # a box seen by both sessions, unmoved
    lmap.restore(2, [_box_obs(k, lamp, class_id=1) for k in range(4)] + [_box_obs(k, lamp_new, class_id=1) for k in range(4, 8)], poses)
    assert lmap.split_moved(4, poses) == [(2, 3)]
    assert lmap.landmark(0).n_observations == 8
    assert lmap.landmark(2).keyframes == (0, 1, 2, 3) and np.linalg.norm(lmap.landmark(2).centroid_m - lamp) < 0.01
    assert lmap.landmark(3).keyframes == (4, 5, 6, 7) and np.linalg.norm(lmap.landmark(3).centroid_m - lamp_new) < 0.01
    near = LandmarkMap(cfg.landmarks, ("box", "lamp", "table"))
    near.restore(0, [_box_obs(k, lamp, class_id=1) for k in range(4)] + [_box_obs(k, (1.1, 0.0, 2.0), class_id=1) for k in range(4, 8)], poses)
    assert near.split_moved(4, poses) == [] and near.landmark(0).n_observations == 8
    off = LandmarkMap(_cfg(min_observations=1, session_split_max_inside=0.0).landmarks, ("box", "lamp", "table"))
    off.restore(2, [_box_obs(k, lamp, class_id=1) for k in range(4)] + [_box_obs(k, lamp_new, class_id=1) for k in range(4, 8)], poses)
    assert off.split_moved(4, poses) == [] and off.landmark(2).n_observations == 8
