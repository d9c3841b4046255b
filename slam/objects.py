"""Connects object landmarks (semantics.landmarks.LandmarkMap) with their variables in the pose graph (backend.graph).

Per keyframe, after the keyframe is in the graph: `add_keyframe_objects` associates the
keyframe's object observations with the landmarks at the graph's current poses, declares the
new landmarks in the graph (initial guess: their world centroid), applies the duplicate merges
the association found, and adds one bearing-range factor per observation. After an
optimisation that moved poses (an accepted loop): `reanchor_objects` recomputes the landmarks
from the new poses and ties the duplicates that now coincide in the graph too. Both hand the
graph's landmark positions (`PoseGraph.landmark_positions`, L(k)) to the map: the landmarks'
centroids are the graph's (semantics/landmarks.py), one source of truth.
"""

from __future__ import annotations

from typing import Sequence

from backend.graph import LandmarkMeasurement, PoseGraph
from semantics.landmarks import LandmarkMap, LandmarkUpdate, ObjectObservation


def _segments(graph: PoseGraph) -> dict[int, int]:
    """The map segment of every keyframe in the graph: landmarks are associated and merged
    within one (semantics/landmarks.py `LandmarkMap.update`)."""
    return {k: graph.segment_of(k) for k in graph.keyframe_ids}


def _apply_merges(lmap: LandmarkMap, graph: PoseGraph, merged: Sequence[tuple[int, int]]) -> None:
    for keep, drop in merged:
        if not graph.has_landmark(drop):
            continue  # started in this update: its observation goes to `keep` directly
        if not graph.has_landmark(keep):
            graph.add_landmark(keep, lmap.landmark(keep).centroid_m)
        graph.merge_landmarks(keep, drop)


def add_keyframe_objects(
    lmap: LandmarkMap, graph: PoseGraph, kf_id: int, observations: Sequence[ObjectObservation]
) -> LandmarkUpdate:
    """Associate keyframe `kf_id`'s observations and add their factors (module docstring)."""
    update = lmap.update(kf_id, observations, graph.poses(), graph.landmark_positions(), _segments(graph))
    _apply_merges(lmap, graph, update.merged)
    for lm_id in dict.fromkeys(update.assigned):
        if not graph.has_landmark(lm_id):
            graph.add_landmark(lm_id, lmap.landmark(lm_id).centroid_m)
    graph.add_landmark_observations(
        kf_id, [LandmarkMeasurement(lm, o.centroid_cam, o.sigmas_cam) for o, lm in zip(observations, update.assigned)]
    )
    return update


def restore_objects(lmap: LandmarkMap, graph: PoseGraph, lm_id: int, observations: Sequence[ObjectObservation]) -> None:
    """A saved map's landmark `lm_id` and its observations (keyframes already in the graph)
    into the map and the graph as they were (no association)."""
    lmap.restore(lm_id, observations, graph.poses(), graph.landmark_positions())
    graph.add_landmark(lm_id, lmap.landmark(lm_id).centroid_m)
    for o in observations:
        graph.add_landmark_observations(o.kf_id, [LandmarkMeasurement(lm_id, o.centroid_cam, o.sigmas_cam)])


def merge_duplicate_objects(lmap: LandmarkMap, graph: PoseGraph) -> list[tuple[int, int]]:
    """Merge every duplicate pair at the graph's current poses (LandmarkMap.merge_duplicates),
    in both the map and the graph."""
    merged = lmap.merge_duplicates(graph.poses(), graph.landmark_positions(), _segments(graph))
    _apply_merges(lmap, graph, merged)
    return merged


def reanchor_objects(lmap: LandmarkMap, graph: PoseGraph) -> list[tuple[int, int]]:
    """Re-anchor the landmarks to the graph's current poses; merge the duplicates in both."""
    merged = lmap.reanchor(graph.poses(), graph.landmark_positions(), _segments(graph))
    _apply_merges(lmap, graph, merged)
    return merged
