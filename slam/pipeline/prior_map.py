"""Multi-session mapping (`slam run --map RUN_DIR`): a saved map (slam/maps/) becomes the run's
starting state before its first frame, and the new session is one more map segment.

- Its keyframes (ids, features, documents, world poses) enter the run's map (slam/pipeline/map.py:
  the keyframe store and the pose graph) and the loop detector's database, so every new
  keyframe's bag-of-words query may find them (they are never "recent"). In the pose graph:
  the first keyframe of each saved segment with a prior at its saved pose, every other joined by
  the saved graph's edges (graph.g2o; those the chain of keyframes does not use join as extra
  edges), so the prior map keeps its frame and its shape.
- Its landmarks enter the landmark map and the graph as the prior session made them (each with
  its saved observations, no association anew): they stand before the new session's first
  keyframe, and the new session's observations associate with them as with any landmark.
- The new session's keyframes are numbered after the saved ones; its first keyframe starts a
  map segment of its own, which the loop closer merges into the prior map at the first verified
  inter-session loop a second one confirms (backend/segments.py, the same gates as any loop).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import gtsam
import numpy as np

from frontend.odometry import Keyframe
from semantics.landmarks import ObjectObservation
from slam.maps.saved_map import SavedMap
from slam.types import OdometryEdge

if TYPE_CHECKING:
    from slam.pipeline.steps import Stages


def saved_edges(graph_g2o: str) -> list[OdometryEdge]:
    """The between factors of a saved graph.g2o, as edges with their sigmas."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "graph.g2o"
        path.write_text(graph_g2o)
        graph, _ = gtsam.readG2o(str(path), True)
    edges = []
    for i in range(graph.size()):
        f = graph.at(i)
        if isinstance(f, gtsam.BetweenFactorPose3):
            a, b = (int(gtsam.Symbol(k).index()) if gtsam.Symbol(k).chr() else int(k) for k in f.keys())
            edges.append(OdometryEdge(a, b, f.measured().matrix(), np.asarray(f.noiseModel().sigmas(), np.float64)))
    return edges


def _graph_from_saved(st: "Stages", saved: SavedMap) -> None:
    edges = saved_edges(saved.graph_g2o)
    into: dict[int, list[OdometryEdge]] = {}
    for e in edges:
        into.setdefault(e.to_kf, []).append(e)
    added: set[int] = set()
    used: set[int] = set()
    for k in sorted(saved.keyframes, key=lambda k: k.kf_id):
        edge = next((e for e in into.get(k.kf_id, []) if e.from_kf in added), None)
        kf = Keyframe(k.kf_id, k.frame_index, k.stamp_s, k.features, k.depth_trusted)
        st.map.add_prior_keyframe(kf, k.T_world_kf, edge, new_segment=edge is None and bool(added))
        if edge is not None:
            used.add(id(edge))
        added.add(k.kf_id)
    extra = [e for e in edges if id(e) not in used and e.from_kf in added and e.to_kf in added]
    if extra:
        st.map.add_edges(extra)


def _objects(saved: SavedMap, camera) -> dict[int, list[ObjectObservation]]:
    """The saved object observations by landmark id."""
    o = saved.observations
    out: dict[int, list[ObjectObservation]] = {}
    for i in range(len(o)):
        pts = o.points_cam_m[o.points_start[i]: o.points_start[i + 1]].astype(np.float64)
        out.setdefault(int(o.landmark_id[i]), []).append(ObjectObservation(
            int(o.kf_id[i]), int(o.class_id[i]), float(o.score[i]), int(o.track_id[i]), o.box_xyxy[i].astype(np.float64),
            pts, o.centroid_cam_m[i].astype(np.float64), o.distribution[i].astype(np.float64),
            o.sigmas_cam_m[i].astype(np.float64), camera))
    return out


def load_prior_map(st: "Stages", saved: SavedMap) -> dict:
    """Put `saved` into the run's stages before its first frame (module docstring); the
    report.json section `prior_map` (what was loaded)."""
    _graph_from_saved(st, saved)  # the keyframes into the map (store and graph) first
    detector = st.loop_detector
    detector.vocabulary.load_words(saved.vocabulary_words)
    for k in saved.keyframes:
        detector.add_saved(st.map.keyframe(k.kf_id), k.words, k.word_tf)
    up_axis = (saved.landmarks or {}).get("up_axis")
    for lm_id, observations in sorted(_objects(saved, saved.camera).items()):
        observations = [o for o in observations if st.map.has_keyframe(o.kf_id)]
        if lm_id < 0:
            continue
        st.semantics.add_prior_landmark(lm_id, observations, up_axis)
    first = max((k.kf_id for k in saved.keyframes), default=-1) + 1
    st.odometry.start_ids_at(first)
    st.semantics.session_first_kf = first  # what moved or went since (semantics/session_changes.py)
    return {"keyframes": len(saved.keyframes), "words": int(len(saved.vocabulary_words)), "object_observations": len(saved.observations),
            "landmarks": len((saved.landmarks or {}).get("landmarks", [])), "segments": sorted({k.segment for k in saved.keyframes})}
