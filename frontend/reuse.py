"""Map reuse on revisits: where an earlier keyframe covers the view, tracking switches to it
instead of making a new keyframe (`keyframes.reuse`).

A robot that keeps touring the same rooms would otherwise add keyframes at the same rate on every
tour: the pose graph, the bag-of-words database and the loop closures of the revisits grow without
bound, and so does the time per frame (iSAM2's updates widen with every tour). With reuse, when
the keyframe selector asks for a new keyframe (motion, overlap, inliers or age), `KeyframeReuse`
offers the earlier keyframes whose graph pose lies within `reuse_max_distance_m` of the frame's
and whose optical axis is within `reuse_max_rotation_deg` of its own, nearest first (distance
plus the angle at 1 m per radian), at most `reuse_candidates`, from the current keyframe's map
segment, never the current keyframe itself. The odometry (frontend/odometry.py) tracks the frame
against each one with PnP from the pose the graph predicts, as it tracks against its own keyframe;
a candidate is taken when it gives `reuse_min_inliers` inliers and at least
`reuse_min_inlier_fraction` of the inliers the current keyframe had with its first tracked frame,
and when the relative pose it implies between the current keyframe and the earlier one fits the
graph (`accept`): its chi-square at the current estimate under the pose graph's loop gate. That
pair then gets one Gaussian between factor, only when the graph has no factor between them yet
(tours that retrace their path reuse the same pairs: the graph stops growing).

Nothing else changes: every frame's pose is kept relative to the keyframe it was tracked against,
so the trajectory follows the graph; loop detection, covisibility and semantics run on the new
keyframes only. The candidate search reads all poses from the graph (`poses()`) after every
`reuse_refresh_keyframes` new keyframes and after every accepted loop (`invalidate`); in between, a
new keyframe's pose is appended as it was added. A stale position is only a search key: the
prediction for PnP is the candidate's current graph pose.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from slam.se3 import invert
from slam.config import KeyframesConfig
from slam.types import OdometryEdge


class _Graph(Protocol):  # what the search needs of backend.graph.PoseGraph
    def pose(self, kf_id: int) -> np.ndarray: ...
    def poses(self) -> dict[int, np.ndarray]: ...
    def has_keyframe(self, kf_id: int) -> bool: ...
    def segment_of(self, kf_id: int) -> int: ...
    def has_edge(self, a: int, b: int) -> bool: ...
    def edge_chi2(self, edge: OdometryEdge) -> float: ...
    @property
    def gate_chi2(self) -> float: ...


class _Keyframes(Protocol):  # what it needs of frontend.loops.LoopDetector
    def keyframe(self, kf_id: int): ...


@dataclass(frozen=True)
class ReuseCandidate:
    """An earlier keyframe and the pose of the current frame in it that the graph predicts."""

    keyframe: object  # frontend.odometry.Keyframe
    T_kf_cam_pred: np.ndarray  # (4, 4)


class KeyframeReuse:
    """The candidate search and the graph check of map reuse (module docstring)."""

    def __init__(self, config: KeyframesConfig, graph: _Graph, keyframes: _Keyframes) -> None:
        self.config = config
        self.graph = graph
        self.keyframes = keyframes
        self._ids: list[int] = []
        self._pos = np.zeros((0, 3))
        self._axis = np.zeros((0, 3))
        self._since_refresh = 0
        self._stale = False
        self.offered = 0  # keyframe decisions that found candidates
        self.rejected_by_graph = 0  # candidates that tracked but did not fit the graph

    def add(self, kf_id: int) -> None:
        """A new keyframe entered the graph (and the keyframe store)."""
        self._since_refresh += 1
        if self._since_refresh >= self.config.reuse_refresh_keyframes:
            self._stale = True
        T = self.graph.pose(kf_id)
        self._ids.append(int(kf_id))
        self._pos = np.vstack([self._pos, T[:3, 3]])
        self._axis = np.vstack([self._axis, T[:3, 2]])

    def invalidate(self) -> None:
        """The graph moved (an accepted loop): re-read every pose before the next search."""
        self._stale = True

    def _refresh(self) -> None:
        poses = self.graph.poses()
        self._ids = [k for k in self._ids if k in poses]
        self._pos = np.array([poses[k][:3, 3] for k in self._ids]).reshape(-1, 3)
        self._axis = np.array([poses[k][:3, 2] for k in self._ids]).reshape(-1, 3)
        self._since_refresh = 0
        self._stale = False

    def candidates(self, kf_id: int, T_kf_cam: np.ndarray) -> list[ReuseCandidate]:
        """Earlier keyframes near the frame whose pose is `T_kf_cam` in keyframe `kf_id`, nearest first."""
        c = self.config
        if not self._ids or not self.graph.has_keyframe(kf_id):
            return []
        if self._stale:
            self._refresh()
        T_world_cam = self.graph.pose(kf_id) @ T_kf_cam
        dist = np.linalg.norm(self._pos - T_world_cam[:3, 3], axis=1)
        angle = np.arccos(np.clip(self._axis @ T_world_cam[:3, 2], -1.0, 1.0))
        near = np.flatnonzero((dist <= c.reuse_max_distance_m) & (angle <= np.radians(c.reuse_max_rotation_deg)))
        segment = self.graph.segment_of(kf_id)
        out = []
        for i in near[np.argsort(dist[near] + angle[near])]:
            k = self._ids[i]
            if k == kf_id or self.graph.segment_of(k) != segment:
                continue
            out.append(ReuseCandidate(self.keyframes.keyframe(k), invert(self.graph.pose(k)) @ T_world_cam))
            if len(out) >= c.reuse_candidates:
                break
        if out:
            self.offered += 1
        return out

    def accept(self, edge: OdometryEdge) -> bool:
        """Whether the relative pose `edge` (current keyframe -> earlier one) fits the graph:
        both in it and the edge's chi-square at the current estimate under the loop gate."""
        a, b = int(edge.from_kf), int(edge.to_kf)
        if not (self.graph.has_keyframe(a) and self.graph.has_keyframe(b)):
            return False
        if not self.graph.edge_chi2(edge) <= self.graph.gate_chi2:
            self.rejected_by_graph += 1
            return False
        return True
