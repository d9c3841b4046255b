"""The live map of a run: what the run knows, owned in one place.

`Map` holds
- the keyframes, with their ORB features (frontend.odometry.Keyframe): the one store that the loop
  detector's verification, relocalisation, the final bundle adjustment and the saved map read
  (a saved map's keyframes, when the run extends one, and this session's);
- the pose graph (backend.graph.PoseGraph): keyframe poses, odometry / covisibility / dense /
  reuse / loop edges, map segments and the landmark variables L(k); the map is the only writer
  of keyframes and plain edges, the loop closer the only one of loops (through `graph`);
- the keyframes' semantic observations (semantics.labels.KeyframeObservation, keyframe-local
  class distributions, which the live semantic map fuses at the graph's poses) and the object
  landmarks (semantics.landmarks.LandmarkMap), both written by the semantics stage.

Stages change it through its methods (`add_keyframe`, `add_prior_keyframe`, `doubt_depth`, `add_edges`,
`add_observation`, `set_landmarks`) and read it through the others; the pipeline's steps
(slam/pipeline/steps.py) call them.
"""

from __future__ import annotations

from dataclasses import replace
from types import MappingProxyType
from typing import TYPE_CHECKING, Iterable, Mapping

import numpy as np

if TYPE_CHECKING:
    from backend.graph import PoseGraph
    from frontend.odometry import Keyframe
    from semantics.labels import KeyframeObservation
    from semantics.landmarks import LandmarkMap
    from slam.types import OdometryEdge


class Map:
    """The keyframes, the pose graph, the semantic observations and the landmarks of one run."""

    def __init__(self, graph: PoseGraph) -> None:
        self.graph = graph
        self._keyframes: dict[int, Keyframe] = {}
        self._stamps_s: dict[int, float] = {}  # this session's keyframes: kf_id -> stamp, s
        self._frames: dict[int, int] = {}  # this session's keyframes: kf_id -> frame index
        self._observations: dict[int, KeyframeObservation] = {}
        self._landmarks: LandmarkMap | None = None

    # --- keyframes ---------------------------------------------------------------------------
    def add_keyframe(self, kf: Keyframe, T_world_guess: np.ndarray, edge: OdometryEdge | None, *, new_segment: bool = False,
                     lost_from: int | None = None, max_offset_m: float | None = None) -> None:
        """A keyframe of this session: into the store and the graph (with its odometry `edge`,
        None for the first keyframe of a map segment; `T_world_guess` its initial pose;
        `lost_from` / `max_offset_m` where tracking was lost and how far from there a new
        segment's start can be: backend.graph.PoseGraph.add_keyframe)."""
        self.graph.add_keyframe(kf.kf_id, T_world_guess, edge, new_segment=new_segment, lost_from=lost_from, max_offset_m=max_offset_m)
        self._keyframes[kf.kf_id] = kf
        self._stamps_s[kf.kf_id] = kf.stamp_s
        self._frames[kf.kf_id] = kf.frame_index

    def add_prior_keyframe(self, kf: Keyframe, T_world_kf: np.ndarray, edge: OdometryEdge | None, *, new_segment: bool = False) -> None:
        """A keyframe of the saved map this session extends (slam/pipeline/prior_map.py), at its
        saved pose with the saved graph's `edge` to an earlier one (None: the first of a
        segment): in the store and the graph, not among this session's keyframes."""
        self.graph.add_keyframe(kf.kf_id, T_world_kf, edge, new_segment=new_segment)
        self._keyframes[kf.kf_id] = kf

    def doubt_depth(self, kf_ids: Iterable[int]) -> None:
        """Keyframes whose depth is doubted after the fact (slam/pipeline/doubt.py): they stay,
        marked so (`Keyframe.depth_trusted`, also in the saved map)."""
        for k in kf_ids:
            kf = self._keyframes.get(int(k))
            if kf is not None and kf.depth_trusted:
                self._keyframes[int(k)] = replace(kf, depth_trusted=False)

    @property
    def keyframes(self) -> Mapping[int, Keyframe]:
        """Every keyframe, a saved map's included, by id (read-only view)."""
        return MappingProxyType(self._keyframes)

    def keyframe(self, kf_id: int) -> Keyframe:
        return self._keyframes[kf_id]

    @property
    def keyframe_stamps_s(self) -> Mapping[int, float]:
        """This session's keyframes' stamps (s) by id, in the order they were made."""
        return MappingProxyType(self._stamps_s)

    @property
    def keyframe_frames(self) -> Mapping[int, int]:
        """This session's keyframes' frame indices by id, in the order they were made."""
        return MappingProxyType(self._frames)

    @property
    def num_session_keyframes(self) -> int:
        return len(self._frames)

    # --- the pose graph ----------------------------------------------------------------------
    def add_edges(self, edges: Iterable[OdometryEdge]) -> int:
        """Extra edges between keyframes already in the graph (covisibility, dense, reuse);
        the number that entered it."""
        return self.graph.add_edges(list(edges))

    def has_keyframe(self, kf_id: int) -> bool:
        return self.graph.has_keyframe(kf_id)

    def has_edge(self, a: int, b: int) -> bool:
        return self.graph.has_edge(a, b)

    def pose(self, kf_id: int) -> np.ndarray:
        """T_world_kf (4x4) of one keyframe, the graph's current estimate."""
        return self.graph.pose(kf_id)

    def poses(self) -> dict[int, np.ndarray]:
        """T_world_kf of every keyframe in the graph, the current estimate."""
        return self.graph.poses()

    # --- semantics ---------------------------------------------------------------------------
    def add_observation(self, kf_id: int, observation: KeyframeObservation) -> None:
        """A keyframe's semantic observation (keyframe-local points with class distributions)."""
        self._observations[int(kf_id)] = observation

    @property
    def observations(self) -> Mapping[int, KeyframeObservation]:
        """The keyframes' semantic observations by keyframe id (read-only view)."""
        return MappingProxyType(self._observations)

    def set_landmarks(self, landmarks: LandmarkMap) -> None:
        """The object landmarks (made by the semantics stage at its first keyframe)."""
        self._landmarks = landmarks

    @property
    def landmarks(self) -> LandmarkMap | None:
        """The object landmarks (None before the semantics stage's first keyframe, or without it)."""
        return self._landmarks
