"""Object landmarks in the pose graph: `L(k)` variables, bearing-range factors, merges.

Object landmarks: each keyframe observation of landmark k is a `BearingRangeFactor3D` between
X(kf) and L(k): the bearing (Unit3) and range of the object's centroid in the keyframe's camera
frame. Its noise comes from the observation's camera-frame sigmas (x, y, z; depth noise grows
with range squared): the range sigma is the covariance along the bearing, the (isotropic)
bearing sigma the mean of the two across it divided by the range; the robust kernel
`landmark_robust_kernel` wraps it. A landmark enters iSAM2 with its first observation (from the
guess of `add_landmark`). `merge_landmarks(keep, drop)` ties two landmarks found to be one
object with a zero `BetweenFactorPoint3` (sigma `landmark_merge_sigma_m`); later observations
of `drop` go to `keep`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from backend.factors import robust


@dataclass(frozen=True)
class LandmarkMeasurement:
    """One keyframe's observation of landmark `lm_id`: the object's centroid in the keyframe's
    camera frame (OpenCV optical, m) and its 1-sigma along camera x, y, z (m)."""

    lm_id: int
    p_cam_m: np.ndarray  # (3,)
    sigmas_m: np.ndarray  # (3,)


class Landmarks:
    """The object-landmark part of `backend.graph.PoseGraph` (its state lives there)."""

    def add_landmark(self, lm_id: int, p_world_guess_m: np.ndarray) -> None:
        """Declare landmark `lm_id` with an initial world position (m); it enters the graph with
        its first observation."""
        lm_id = int(lm_id)
        if lm_id in self._lm_pending or lm_id in self._lm_in_graph or lm_id in self._lm_alias:
            raise ValueError(f"landmark {lm_id} is already in the graph")
        p = np.asarray(p_world_guess_m, np.float64).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"a landmark position must be 3 finite numbers (m), got {p_world_guess_m!r}")
        self._lm_pending[lm_id] = p

    def add_landmark_observation(self, kf_id: int, lm_id: int, p_cam_m: np.ndarray, sigmas_m: np.ndarray) -> None:
        """One observation (see `add_landmark_observations`)."""
        self.add_landmark_observations(kf_id, [LandmarkMeasurement(lm_id, p_cam_m, sigmas_m)])

    def add_landmark_observations(self, kf_id: int, measurements: Sequence[LandmarkMeasurement]) -> None:
        """Add keyframe `kf_id`'s observations of landmarks (bearing-range factors, module
        docstring) in one iSAM2 update."""
        kf_id = int(kf_id)
        if kf_id not in self._kf_set:
            raise ValueError(f"keyframe {kf_id} is not in the graph")
        factors = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        kept = []
        for m in measurements:
            lm = self._resolve_landmark(int(m.lm_id))
            if lm not in self._lm_in_graph and lm not in self._lm_pending:
                raise ValueError(f"landmark {m.lm_id} was never added (add_landmark)")
            if self._lm_segment.get(lm, self._segment[kf_id]) != self._segment[kf_id]:
                # segments are joined only by confirmed loops: an object association across
                # unjoined segments (their frames are unrelated) must not link them
                self._lm_cross_segment_skipped += 1
                continue
            kept.append(m)
            factors.add(self._landmark_factor(kf_id, lm, m.p_cam_m, m.sigmas_m))
            if lm in self._lm_pending and not values.exists(L(lm)):
                values.insert(L(lm), self._lm_pending[lm])
        if factors.size() == 0:
            return
        self._graph.push_back(factors)
        self._isam.update(factors, values)
        self._changed()
        measurements = kept
        for m in measurements:
            lm = self._resolve_landmark(int(m.lm_id))
            self._lm_pending.pop(lm, None)
            self._lm_in_graph.add(lm)
            self._lm_segment.setdefault(lm, self._segment[kf_id])
        self._lm_observations += len(measurements)

    def merge_landmarks(self, keep: int, drop: int) -> None:
        """Landmarks `keep` and `drop` are one object: tie them (module docstring); `drop` is no
        longer reported and its later observations go to `keep`."""
        keep, drop = self._resolve_landmark(int(keep)), self._resolve_landmark(int(drop))
        if keep == drop:
            return
        for k in (keep, drop):
            if k not in self._lm_in_graph and k not in self._lm_pending:
                raise ValueError(f"landmark {k} is not in the graph")
        if keep in self._lm_in_graph and drop in self._lm_in_graph and self._lm_segment[keep] != self._lm_segment[drop]:
            self._lm_cross_segment_skipped += 1  # not tied across unjoined segments (see observations)
            return
        self._lm_alias[drop] = keep
        if drop in self._lm_pending:  # never observed: nothing to tie
            del self._lm_pending[drop]
            return
        tie = gtsam.BetweenFactorPoint3(
            L(keep), L(drop), gtsam.Point3(0.0, 0.0, 0.0),
            gtsam.noiseModel.Isotropic.Sigma(3, self.config.landmark_merge_sigma_m),
        )
        factors = gtsam.NonlinearFactorGraph()
        factors.add(tie)
        values = gtsam.Values()
        if keep in self._lm_pending:  # `keep` never observed: it enters tied to `drop`
            values.insert(L(keep), self._estimate.atPoint3(L(drop)))
            del self._lm_pending[keep]
            self._lm_segment[keep] = self._lm_segment[drop]
        self._graph.push_back(factors)
        self._isam.update(factors, values)
        self._changed()
        self._lm_in_graph.discard(drop)
        self._lm_in_graph.add(keep)

    def landmark_positions(self) -> dict[int, np.ndarray]:
        """Current optimised world position (3,) m of every landmark in the graph (merged-away
        landmarks excluded), by landmark id."""
        return {k: np.asarray(self._estimate.atPoint3(L(k)), np.float64).copy() for k in sorted(self._lm_in_graph)}

    def has_landmark(self, lm_id: int) -> bool:
        """Whether `lm_id` was added (observed or not; merged-away ids count: they resolve to
        the landmark they were merged into)."""
        lm = self._resolve_landmark(int(lm_id))
        return lm in self._lm_in_graph or lm in self._lm_pending

    @property
    def num_landmark_observations(self) -> int:
        return self._lm_observations

    @property
    def num_cross_segment_landmark_links_skipped(self) -> int:
        """Landmark observations and merges refused because they would join unjoined segments."""
        return self._lm_cross_segment_skipped

    def _lm_variables(self) -> list[int]:
        """Ids of every landmark variable in the graph, merged-away ones included."""
        return sorted(lm for lm in {*self._lm_in_graph, *self._lm_alias} if self._estimate.exists(L(lm)))

    def _resolve_landmark(self, lm_id: int) -> int:
        while lm_id in self._lm_alias:
            lm_id = self._lm_alias[lm_id]
        return lm_id

    def _landmark_factor(self, kf_id: int, lm: int, p_cam_m: np.ndarray, sigmas_m: np.ndarray):
        p = np.asarray(p_cam_m, np.float64).reshape(-1)
        s = np.asarray(sigmas_m, np.float64).reshape(-1)
        r = float(np.linalg.norm(p)) if p.shape == (3,) else 0.0
        if p.shape != (3,) or not np.all(np.isfinite(p)) or r <= 1e-6:
            raise ValueError(f"a landmark observation needs a finite non-zero camera-frame point (m), got {p_cam_m!r}")
        if s.shape != (3,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise ValueError(f"landmark sigmas must be 3 positive finite numbers (m), got {sigmas_m!r}")
        s = np.maximum(s, self.config.landmark_min_sigma_m)
        b = p / r
        var_range = float(b @ (s**2 * b))
        var_across = max((float(np.sum(s**2)) - var_range) / 2.0, 1e-12)
        bearing_sigma = np.sqrt(var_across) / r
        gaussian = gtsam.noiseModel.Diagonal.Sigmas(np.array([bearing_sigma, bearing_sigma, np.sqrt(var_range)]))
        noise = robust(gaussian, self.config.landmark_robust_kernel, self.config.landmark_robust_width)
        return gtsam.BearingRangeFactor3D(X(kf_id), L(lm), gtsam.Unit3(p), r, noise)
