"""The run's map (slam/pipeline/map.py): one store of keyframes that the loop detector reads, this
session's keyframes apart from a saved map's, observations and landmarks kept there."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from backend.graph import PoseGraph
from frontend.features import FeatureExtractor
from frontend.loops import LoopDetector
from frontend.odometry import Keyframe
from slam.config import load_config
from slam.pipeline.map import Map
from slam.types import CameraIntrinsics, OdometryEdge

KITCHEN = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "7scenes-redkitchen"
CAM = CameraIntrinsics(585.0, 585.0, 320.0, 240.0, 640, 480)


@pytest.fixture(scope="module")
def features():
    """Real ORB features of three 7-Scenes frames."""
    if not (KITCHEN / "frame-000020.color.jpg").exists():
        pytest.skip(f"needs {KITCHEN} (../shared reference data)")
    from slam.sources.base import depth_mm_to_m
    from slam.sources.images import read_depth_raw, read_rgb

    ex = FeatureExtractor(load_config().features, CAM)
    return [ex.extract(read_rgb(KITCHEN / f"frame-{i:06d}.color.jpg"),
                       depth_mm_to_m(read_depth_raw(KITCHEN / f"frame-{i:06d}.depth.png"))) for i in (0, 10, 20)]


def test_keyframes_have_one_store_that_the_loop_detector_reads(features):
    cfg = load_config()
    live = Map(PoseGraph(cfg.backend))
    detector = LoopDetector(cfg.loops, CAM, keyframes=live.keyframes)
    T = np.eye(4)
    T[0, 3] = 0.1
    prior = Keyframe(0, 0, 0.0, features[0])
    live.add_prior_keyframe(prior, np.eye(4), None)
    live.add_keyframe(Keyframe(1, 10, 1.0, features[1]), T, OdometryEdge(0, 1, T, np.full(6, 0.01)))
    live.add_keyframe(Keyframe(2, 20, 2.0, features[2]), T @ T, OdometryEdge(1, 2, T, np.full(6, 0.01)))
    for k in (1, 2):
        detector.process(live.keyframe(k))
    assert detector.keyframe(0) is prior and set(detector.keyframes) == {0, 1, 2} == set(live.keyframes)
    assert dict(live.keyframe_stamps_s) == {1: 1.0, 2: 2.0} and dict(live.keyframe_frames) == {1: 10, 2: 20}
    assert live.num_session_keyframes == 2 and live.has_edge(1, 2) and not live.has_edge(0, 2)
    assert np.allclose(live.pose(2), T @ T, atol=1e-6) and set(live.poses()) == {0, 1, 2}
    with pytest.raises(TypeError):  # the views are read-only: only the map's methods change it
        live.keyframes[3] = prior  # type: ignore[index]
    documents = len(detector.database.documents())
    with pytest.raises(KeyError, match="not in the store"):  # the detector never stores a keyframe itself
        detector.process(Keyframe(3, 30, 3.0, features[0]))
    assert len(detector.database.documents()) == documents and 3 not in live.keyframes  # and indexes nothing


def test_a_detector_of_its_own_keeps_what_it_processes(features):
    cfg = load_config()
    detector = LoopDetector(cfg.loops, CAM)
    kf = Keyframe(5, 0, 0.0, features[0])
    detector.process(kf)
    assert detector.keyframe(5) is kf and list(detector.keyframes) == [5]


def test_observations_and_landmarks_are_kept_in_the_map():
    from semantics.labels import label_keyframe
    from semantics.landmarks import LandmarkMap
    from slam.types import Detections

    cfg = load_config()
    live = Map(PoseGraph(cfg.backend))
    assert live.landmarks is None and len(live.observations) == 0
    depth = np.full((48, 64), 2.0, np.float32)
    cam = CameraIntrinsics(60.0, 60.0, 32.0, 24.0, 64, 48)
    det = Detections(np.array([[10, 10, 40, 30]], np.float32), np.array([0.9], np.float32), np.array([0]), 0.0)
    obs = label_keyframe(4, depth, cam, det, 3, voxel_size_m=0.05, max_distance_m=4.0, background_boost=0.1)
    live.add_observation(4, obs)
    lmap = LandmarkMap(cfg.landmarks, ("chair", "table"))
    live.set_landmarks(lmap)
    assert live.observations[4] is obs and live.landmarks is lmap
