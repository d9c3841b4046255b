"""The saved map as a value: keyframes with their world poses and features, the bag-of-words
vocabulary and documents, the pose graph, segments, object landmarks and their observations,
and the camera. `saved_map_from_run` takes it from a finished run's stages; slam/maps/format.py
writes and reads it."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from frontend.features import FrameFeatures
from slam.errors import InputError
from slam.types import CameraIntrinsics

if TYPE_CHECKING:
    from slam.pipeline.steps import Stages

MAX_OBSERVATION_POINTS = 256  # an object observation's points kept in the map (an even subsample), count


@dataclass(frozen=True)
class MapKeyframe:
    """One keyframe of a saved map: its optimised pose in the map's world frame and its features
    (in its own camera frame, as the loop detector holds them)."""

    kf_id: int
    frame_index: int
    stamp_s: float
    segment: int  # map segment (backend/segments.py); one after every merge
    T_world_kf: np.ndarray  # (4, 4), metres
    features: FrameFeatures
    words: np.ndarray  # (W,) int64, unique bag-of-words ids of its document
    word_tf: np.ndarray  # (W,) float64, their term frequencies (sum 1)
    depth_trusted: bool = True


@dataclass(frozen=True)
class ObjectObservations:
    """Every object observation of the map's keyframes, one row each (semantics/landmarks.py
    ObjectObservation, with the landmark it was associated with); points concatenated."""

    kf_id: np.ndarray  # (O,) int64
    landmark_id: np.ndarray  # (O,) int64, the landmark it belongs to (confirmed or not yet: landmarks.json lists the confirmed)
    class_id: np.ndarray  # (O,) int64
    score: np.ndarray  # (O,) float64, [0, 1]
    track_id: np.ndarray  # (O,) int64
    box_xyxy: np.ndarray  # (O, 4) float64, px
    centroid_cam_m: np.ndarray  # (O, 3) float64, keyframe camera frame
    sigmas_cam_m: np.ndarray  # (O, 3) float64
    distribution: np.ndarray  # (O, C + 1) float64, background last
    points_start: np.ndarray  # (O + 1,) int64, rows of points_cam_m per observation
    points_cam_m: np.ndarray  # (P, 3) float32, keyframe camera frame (subsampled)

    def __len__(self) -> int:
        return len(self.kf_id)

    @staticmethod
    def empty(n_classes: int = 0) -> "ObjectObservations":
        z = np.zeros(0, np.int64)
        return ObjectObservations(z, z, z, np.zeros(0), z, np.zeros((0, 4)), np.zeros((0, 3)), np.zeros((0, 3)),
                                  np.zeros((0, n_classes + 1)), np.zeros(1, np.int64), np.zeros((0, 3), np.float32))


@dataclass(frozen=True)
class SavedMap:
    """Everything a later run needs to localise in, or extend, a run's map."""

    camera: CameraIntrinsics  # the depth camera (lifts depth), px
    colour_camera: CameraIntrinsics  # the camera of the keypoints, px
    depth_registered: bool
    keyframes: tuple[MapKeyframe, ...]
    vocabulary_words: np.ndarray  # (V, 32) uint8, the online vocabulary's words in id order
    word_radius_bits: int
    graph_g2o: str  # the pose graph (graph.g2o text)
    landmarks: dict | None  # landmarks.json's document (None: the run had no detector)
    observations: ObjectObservations
    info: dict = field(default_factory=dict)  # source, frames, stamps: what map.json says about the run


def check_camera(saved: SavedMap, camera: CameraIntrinsics, colour: CameraIntrinsics, map_path: Path) -> None:
    """The sequence must be seen by the map's camera: InputError otherwise."""
    def same(a: CameraIntrinsics, b: CameraIntrinsics) -> bool:
        return (a.width, a.height) == (b.width, b.height) and np.allclose(
            [a.fx, a.fy, a.cx, a.cy], [b.fx, b.fy, b.cx, b.cy], rtol=1e-4, atol=1e-3)

    for name, m, s in (("camera", saved.camera, camera), ("colour camera", saved.colour_camera, colour)):
        if not same(m, s):
            raise InputError(map_path, f"the map's {name} (fx={m.fx:g} fy={m.fy:g} cx={m.cx:g} cy={m.cy:g} {m.width}x{m.height}) "
                                       f"differs from the sequence's (fx={s.fx:g} fy={s.fy:g} cx={s.cx:g} cy={s.cy:g} {s.width}x{s.height})")


def _observations(st: "Stages") -> ObjectObservations:
    """The object observations of the run's landmark map (empty without one)."""
    lmap = st.map.landmarks
    if lmap is None:
        return ObjectObservations.empty()
    rows = [(lm.id, o) for lm in lmap.landmarks(confirmed_only=False) for o in lmap.observations(lm.id)]
    if not rows:
        return ObjectObservations.empty(len(st.semantics.class_names))
    pts, start = [], [0]
    for _, o in rows:
        p = np.asarray(o.points_cam, np.float32).reshape(-1, 3)
        if len(p) > MAX_OBSERVATION_POINTS:
            p = p[np.linspace(0, len(p) - 1, MAX_OBSERVATION_POINTS).astype(np.int64)]
        pts.append(p)
        start.append(start[-1] + len(p))
    col = lambda f, dt=np.float64: np.array([f(o) for _, o in rows], dt)  # noqa: E731
    return ObjectObservations(
        col(lambda o: o.kf_id, np.int64), np.array([lm for lm, _ in rows], np.int64), col(lambda o: o.class_id, np.int64),
        col(lambda o: o.score), col(lambda o: o.track_id, np.int64), col(lambda o: o.box_xyxy).reshape(-1, 4),
        col(lambda o: o.centroid_cam).reshape(-1, 3), col(lambda o: o.sigmas_cam).reshape(-1, 3),
        col(lambda o: o.distribution), np.array(start, np.int64), np.concatenate(pts).astype(np.float32),
    )


def saved_map_from_run(st: "Stages", landmarks_doc: dict | None, info: dict) -> SavedMap:
    """The map of a finished run (its slam.pipeline.map.Map): the graph's optimised poses of the
    keyframes, their documents (the loop detector's), the vocabulary, the graph, landmarks and
    observations."""
    import tempfile
    from pathlib import Path

    poses, graph, detector, store = st.map.poses(), st.map.graph, st.loop_detector, st.map.keyframes
    documents = detector.database.documents()
    keyframes = []
    for kf_id in sorted(k for k in store if k in poses):
        kf = store[kf_id]
        words, tf = documents[kf_id]
        keyframes.append(MapKeyframe(kf_id, kf.frame_index, kf.stamp_s, graph.segment_of(kf_id), poses[kf_id],
                                     kf.features, words, tf, kf.depth_trusted))
    with tempfile.TemporaryDirectory() as tmp:
        g2o = Path(tmp) / "graph.g2o"
        graph.write_g2o(g2o)
        graph_text = g2o.read_text()
    return SavedMap(
        camera=st.source.camera, colour_camera=st.colour, depth_registered=bool(st.source.depth_registered),
        keyframes=tuple(keyframes), vocabulary_words=detector.vocabulary.words.copy(),
        word_radius_bits=detector.vocabulary.radius_bits, graph_g2o=graph_text, landmarks=landmarks_doc,
        observations=_observations(st), info=info,
    )
