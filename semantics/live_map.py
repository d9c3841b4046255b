"""The live semantic map: keyframe observations fused as keyframes are labelled, and re-anchored after every optimisation.

Every keyframe's labelled points (semantics/labels.py `KeyframeObservation`) stay in its camera
frame. Its *contribution* at a pose T_world_cam: its points moved into the world by T, grouped by
world voxel (`labels.voxel_keys`): per voxel the number of its points, the sum of their
positions and the sum of their log-distributions. The map keeps, per voxel, those sums over all
keyframes; a voxel's point is its position sum over its count (the mean of the keyframe points
in it) and its distribution exp(log sum) normalised: `labels.fuse`'s map, kept up to date.

`reanchor(poses, tolerance_m)` after an optimisation: each keyframe whose pose moved by more than
`tolerance_m` (its origin, or the point 1 m in front of it) since its contribution was made has
that contribution subtracted and added again at its new pose; the others are reused as they are.
With tolerance 0 every keyframe whose pose changed at all is re-fused, and the map is then
`fuse` at those poses (up to rounding: the same sums added in another order). A voxel that no
point is left in is emptied exactly (its sums set to 0) and leaves the map.

Storage: voxel slots (count, position sum, log sum) in growing arrays, found through a sorted
array of voxel keys (binary search); per keyframe the slots it adds to and its own sums, so
subtracting it is one indexed subtraction. Empty slots keep their key until `compact` (done when
they outnumber the live ones) rebuilds the arrays.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from semantics.labels import KeyframeObservation, voxel_keys
from slam.se3 import transform_points


@dataclass(frozen=True)
class ReanchorResult:
    """What one `reanchor` did: the keyframes re-fused, their points, and the largest distance
    a re-fused point moved (m; 0 when none)."""

    keyframes_moved: tuple[int, ...]
    points_refused: int
    max_point_shift_m: float


@dataclass(frozen=True)
class _Contribution:
    obs: KeyframeObservation
    T_world_cam: np.ndarray  # (4, 4) the pose the contribution was made with
    slots: np.ndarray  # (U,) int64, distinct map slots it adds to
    counts: np.ndarray  # (U,) int64, its points per slot
    point_sums_m: np.ndarray  # (U, 3) sums of its world points per slot, m
    log_sums: np.ndarray  # (U, L) sums of its points' log-distributions per slot
    log_p: np.ndarray  # (M, L) its points' log-distributions (computed once)


def pose_shift_m(T_old: np.ndarray, T_new: np.ndarray) -> np.ndarray:
    """(N,) how far each pose moved (N, 4, 4 stacks): the larger of the distances its origin and
    the point 1 m in front of it (camera +z) moved, m."""
    d0 = T_new[:, :3, 3] - T_old[:, :3, 3]
    d1 = d0 + T_new[:, :3, 2] - T_old[:, :3, 2]
    return np.maximum(np.linalg.norm(d0, axis=1), np.linalg.norm(d1, axis=1))


class LiveSemanticMap:
    """Per-voxel fused class distributions over keyframe contributions (module docstring)."""

    def __init__(self, voxel_size_m: float, n_labels: int) -> None:
        self.voxel_size_m = float(voxel_size_m)
        self.n_labels = int(n_labels)
        self._contrib: dict[int, _Contribution] = {}
        self._index_keys = np.zeros(0, np.int64)  # sorted voxel keys
        self._index_slots = np.zeros(0, np.int64)  # the slot of each
        self._keys = np.zeros(0, np.int64)  # slot -> key
        self._count = np.zeros(0, np.int64)
        self._point_sum = np.zeros((0, 3))
        self._log_sum = np.zeros((0, self.n_labels))
        self._used = 0  # slots in use (live or empty)
        self._cached: tuple[np.ndarray, np.ndarray] | None = None

    # --- reading -----------------------------------------------------------------------------

    def __len__(self) -> int:
        """Occupied voxels."""
        return int(np.count_nonzero(self._count[: self._used]))

    @property
    def keyframe_ids(self) -> list[int]:
        return sorted(self._contrib)

    def pose_used(self, kf_id: int) -> np.ndarray:
        """The T_world_cam keyframe `kf_id`'s contribution was made with (a copy)."""
        return self._contrib[int(kf_id)].T_world_cam.copy()

    def keyframe_points_m(self, kf_id: int) -> np.ndarray:
        """Keyframe `kf_id`'s points where the map holds them: its pose used applied to its
        keyframe-local points (M, 3), m."""
        c = self._contrib[int(kf_id)]
        return transform_points(c.T_world_cam, c.obs.points_cam)

    def map(self) -> tuple[np.ndarray, np.ndarray]:
        """Points (V, 3) m (world) and distributions (V, L), one per occupied voxel, ordered by
        voxel key as `labels.fuse` orders them. Cached until the map changes; do not modify."""
        if self._cached is None:
            slots = self._index_slots[self._count[self._index_slots] > 0]
            if len(slots) == 0:
                self._cached = (np.zeros((0, 3)), np.zeros((0, 0)))
            else:
                pts = self._point_sum[slots] / self._count[slots, None]
                logs = self._log_sum[slots]
                dist = np.exp(logs - logs.max(axis=1, keepdims=True))
                dist /= dist.sum(axis=1, keepdims=True)
                self._cached = (pts, dist)
        return self._cached

    # --- changing ----------------------------------------------------------------------------

    def add(self, obs: KeyframeObservation, T_world_cam: np.ndarray) -> None:
        """Fuse keyframe `obs.kf_id`'s observation at pose `T_world_cam` (replacing an earlier
        contribution of that keyframe)."""
        if obs.distributions.shape[1:] != (self.n_labels,) and len(obs):
            raise ValueError(f"keyframe {obs.kf_id}: distributions over {obs.distributions.shape[1]} labels, map has {self.n_labels}")
        old = self._contrib.get(int(obs.kf_id))
        log_p = old.log_p if old is not None and old.obs is obs else None
        self.remove(obs.kf_id)
        self._contrib[int(obs.kf_id)] = self._contribute(obs, np.array(T_world_cam, np.float64), log_p)

    def remove(self, kf_id: int) -> None:
        """Take keyframe `kf_id`'s contribution out of the map (nothing when it has none)."""
        c = self._contrib.pop(int(kf_id), None)
        if c is None or len(c.slots) == 0:
            return
        self._count[c.slots] -= c.counts
        self._point_sum[c.slots] -= c.point_sums_m
        self._log_sum[c.slots] -= c.log_sums
        empty = c.slots[self._count[c.slots] == 0]
        self._point_sum[empty] = 0.0  # exactly: no rounding left behind
        self._log_sum[empty] = 0.0
        self._cached = None
        if self._used > 1024 and np.count_nonzero(self._count[: self._used]) * 2 < self._used:
            self.compact()

    def reanchor(self, poses: Mapping[int, np.ndarray], tolerance_m: float) -> ReanchorResult:
        """Re-fuse the keyframes whose pose in `poses` (T_world_cam by keyframe id) moved more than
        `tolerance_m` from the one their contribution was made with (module docstring); keyframes
        missing from `poses` are left as they are."""
        ids = [k for k in self._contrib if k in poses]
        if not ids:
            return ReanchorResult((), 0, 0.0)
        old = np.stack([self._contrib[k].T_world_cam for k in ids])
        new = np.stack([np.asarray(poses[k], np.float64) for k in ids])
        moved = pose_shift_m(old, new) > tolerance_m
        moved_ids = tuple(k for k, m in zip(ids, moved) if m)
        points, shift = 0, 0.0
        for k, T_new in zip(ids, new):
            if k not in moved_ids:
                continue
            c = self._contrib[k]
            if len(c.obs):
                delta = transform_points(T_new - c.T_world_cam, c.obs.points_cam)  # new point - old point
                shift = max(shift, float(np.sqrt(np.max(np.einsum("ij,ij->i", delta, delta)))))
            points += len(c.obs)
            self.add(c.obs, T_new)
        return ReanchorResult(moved_ids, points, shift)

    def compact(self) -> None:
        """Drop the empty slots (renumbering the live ones)."""
        live = self._index_slots[self._count[self._index_slots] > 0]  # in key order
        renumber = np.full(max(self._used, 1), -1, np.int64)
        renumber[live] = np.arange(len(live))
        self._keys = self._keys[live]
        self._count = self._count[live]
        self._point_sum = self._point_sum[live]
        self._log_sum = self._log_sum[live]
        self._index_keys = self._keys.copy()
        self._index_slots = np.arange(len(live), dtype=np.int64)
        self._used = len(live)
        for k, c in list(self._contrib.items()):
            self._contrib[k] = _Contribution(c.obs, c.T_world_cam, renumber[c.slots], c.counts, c.point_sums_m, c.log_sums, c.log_p)

    # --- internals ---------------------------------------------------------------------------

    def _contribute(self, obs: KeyframeObservation, T: np.ndarray, log_p: np.ndarray | None) -> _Contribution:
        if len(obs) == 0:
            empty = np.zeros((0, self.n_labels))
            return _Contribution(obs, T, np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3)), empty, empty)
        log_p = np.log(obs.distributions) if log_p is None else log_p
        pts = transform_points(T, obs.points_cam)
        raw = voxel_keys(pts, self.voxel_size_m)
        order = np.argsort(raw, kind="stable")  # one sort gives the distinct keys and the groups
        ordered = raw[order]
        starts = np.flatnonzero(np.concatenate([[True], ordered[1:] != ordered[:-1]]))
        keys = ordered[starts]
        counts = np.diff(np.append(starts, len(ordered)))
        point_sums = np.add.reduceat(pts[order], starts, axis=0)
        log_sums = np.add.reduceat(log_p[order], starts, axis=0)
        slots = self._slots(keys)
        self._count[slots] += counts
        self._point_sum[slots] += point_sums
        self._log_sum[slots] += log_sums
        self._cached = None
        return _Contribution(obs, T, slots, counts.astype(np.int64), point_sums, log_sums, log_p)

    def _slots(self, keys: np.ndarray) -> np.ndarray:
        """The slots of sorted distinct voxel `keys`, new ones created (empty)."""
        pos = np.searchsorted(self._index_keys, keys)
        found = pos < len(self._index_keys)
        found[found] = self._index_keys[pos[found]] == keys[found]
        slots = np.empty(len(keys), np.int64)
        slots[found] = self._index_slots[pos[found]]
        fresh = keys[~found]
        if len(fresh):
            first = self._used
            self._grow(first + len(fresh))
            new_slots = np.arange(first, first + len(fresh), dtype=np.int64)
            self._keys[new_slots] = fresh
            slots[~found] = new_slots
            self._index_keys = np.insert(self._index_keys, pos[~found], fresh)
            self._index_slots = np.insert(self._index_slots, pos[~found], new_slots)
            self._used = first + len(fresh)
        return slots

    def _grow(self, needed: int) -> None:
        cap = len(self._count)
        if needed <= cap:
            return
        cap = max(needed, 2 * cap, 4096)
        extra = cap - len(self._count)
        self._keys = np.concatenate([self._keys, np.zeros(extra, np.int64)])
        self._count = np.concatenate([self._count, np.zeros(extra, np.int64)])
        self._point_sum = np.concatenate([self._point_sum, np.zeros((extra, 3))])
        self._log_sum = np.concatenate([self._log_sum, np.zeros((extra, self.n_labels))])
