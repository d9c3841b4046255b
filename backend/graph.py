"""The keyframe pose graph: GTSAM iSAM2 over `X(i)` poses with odometry and gated robust loop factors.

Keys are `gtsam.symbol_shorthand.X(kf_id)` for keyframe poses, `L(lm_id)` (Point3, world
frame, m) for object landmarks and, after the final bundle adjustment (`bundle_adjust`), `P(t)`
(Point3, world frame, m) for the points of ORB tracks across keyframes. The first keyframe gets a tight prior, each later one a `BetweenFactorPose3` from the
previous keyframe (Gaussian, sigmas rotation rad first, then translation m, as GTSAM orders Pose3's
tangent). iSAM2 is updated once per keyframe.

The graph's concerns each have their module, mixed into `PoseGraph` (whose state they share):
the loop gate (backend/loop_gate.py), map segments and their merges (backend/segments.py),
object landmarks (backend/graph_landmarks.py), the final bundle adjustment (backend/bundle.py)
and g2o output (backend/g2o.py); factor helpers in backend/factors.py. After every batch
optimisation (an accepted loop that needed one, a segment merge, the final optimisation, the
bundle adjustment) iSAM2 is re-seeded from the result in one place (`_reseed`).
"""

from __future__ import annotations

from typing import Sequence

import gtsam
import numpy as np
from gtsam.symbol_shorthand import X
from scipy.stats import chi2

from backend.bundle import BundleAdjustment
from backend.factors import checked_sigmas, pose3
from backend.g2o import G2oWriter
from backend.graph_landmarks import LandmarkMeasurement, Landmarks
from backend.loop_gate import LoopDecision, LoopGate, LoopVerdict
from backend.segments import Segments
from slam.config import BackendConfig
from slam.types import LoopConstraint, OdometryEdge

__all__ = ["LandmarkMeasurement", "LoopDecision", "LoopVerdict", "PoseGraph"]


class PoseGraph(LoopGate, Segments, Landmarks, BundleAdjustment, G2oWriter):
    """Keyframe poses `T_world_cam` optimised incrementally by iSAM2 (see the module docstring)."""

    def __init__(self, config: BackendConfig) -> None:
        self.config = config
        self._isam = gtsam.ISAM2(self._isam_params())
        self._graph = gtsam.NonlinearFactorGraph()  # every committed factor (trial checks, error)
        self._values: gtsam.Values | None = gtsam.Values()  # the estimate, computed when asked for (None: stale)
        self._poses_cache: dict[int, np.ndarray] | None = None
        self._kf_ids: list[int] = []
        self._kf_set: set[int] = set()
        # (from_kf, to_kf, measurement, Gaussian sigmas) of every committed between factor, for g2o
        self._edges: list[tuple[int, int, gtsam.Pose3, np.ndarray]] = []
        self._pairs: set[tuple[int, int]] = set()  # keyframe pairs of self._edges[:self._pairs_seen]
        self._pairs_seen = 0
        self._gate_chi2 = float(chi2.ppf(config.loop_gate_probability, 6))
        self._loops_accepted = 0
        self._loops_rejected = 0
        self._lm_pending: dict[int, np.ndarray] = {}  # landmarks added but not yet observed
        self._lm_in_graph: set[int] = set()
        self._lm_alias: dict[int, int] = {}  # merged (dropped) landmark -> the one kept
        self._lm_observations = 0
        self._extra_edges = 0
        # map segments: root keyframe id of each keyframe's segment; the prior factor of each
        # segment (its index in self._graph); held merge proposals by segment pair
        self._segment: dict[int, int] = {}
        self._origin_segment: dict[int, int] = {}  # the segment each keyframe was added to (merges leave it)
        self._segment_prior: dict[int, int] = {}
        self._merge_pending: dict[frozenset, tuple[LoopConstraint, np.ndarray]] = {}
        self._merges: list[dict] = []
        self._segment_anchor: dict[int, tuple[int, np.ndarray, float]] = {}  # segment -> lost_from kf, T_kf_cam, bound
        self._lm_segment: dict[int, int] = {}  # landmark -> segment of its first observation
        self._lm_cross_segment_skipped = 0

    # --- building the graph ------------------------------------------------------------------

    def add_keyframe(
        self, kf_id: int, T_world_cam_guess: np.ndarray, edge: OdometryEdge | None, *, new_segment: bool = False,
        lost_from: tuple[int, np.ndarray] | None = None, max_offset_m: float | None = None,
    ) -> None:
        """Add keyframe `kf_id`. The first one, and the first of a new map segment
        (`new_segment`), take no edge: each is anchored at `T_world_cam_guess` by a prior. Every
        other one needs the `OdometryEdge` from a keyframe already in the graph (the previous one,
        or the one it was relocalised against); its initial value is that keyframe's current
        (possibly loop-corrected) estimate composed with the edge, so `T_world_cam_guess` (an
        odometry-frame pose) only anchors priors.

        A new segment may say where tracking was lost: `lost_from` (keyframe id, T_kf_cam of
        the last frame with a pose) and `max_offset_m`, how far from there the segment's first
        keyframe can be (the distance the camera can have moved while lost). A merge that would
        put it farther is refused: in a house with look-alike rooms, that is a loop into the
        wrong room."""
        kf_id = int(kf_id)
        if kf_id in self._kf_set:
            raise ValueError(f"keyframe {kf_id} is already in the graph")
        factors = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        if not self._kf_ids or new_segment:
            if edge is not None:
                raise ValueError("the first keyframe of a segment takes no odometry edge")
            c = self.config
            prior_sigmas = np.array([c.prior_rotation_sigma_rad] * 3 + [c.prior_translation_sigma_m] * 3)
            pose = pose3(T_world_cam_guess)
            factors.add(
                gtsam.PriorFactorPose3(X(kf_id), pose, gtsam.noiseModel.Diagonal.Sigmas(prior_sigmas))
            )
            self._segment_prior[kf_id] = self._graph.size()
            self._segment[kf_id] = kf_id
            if lost_from is not None and max_offset_m is not None and int(lost_from[0]) in self._kf_set:
                self._segment_anchor[kf_id] = (int(lost_from[0]), np.asarray(lost_from[1], np.float64).copy(), float(max_offset_m))
        else:
            if edge is None:
                raise ValueError(f"keyframe {kf_id} needs an odometry edge from a keyframe in the graph")
            prev = int(edge.from_kf)
            if prev not in self._kf_set or edge.to_kf != kf_id:
                raise ValueError(
                    f"odometry edge {edge.from_kf}->{edge.to_kf} does not join a keyframe in the graph to {kf_id}"
                )
            sigmas = checked_sigmas(edge.sigmas, "odometry")
            measured = pose3(edge.T_from_to)
            factors.add(
                gtsam.BetweenFactorPose3(
                    X(prev), X(kf_id), measured, gtsam.noiseModel.Diagonal.Sigmas(sigmas)
                )
            )
            pose = self._pose_of(prev).compose(measured)
            self._edges.append((prev, kf_id, measured, sigmas))
            self._segment[kf_id] = self._segment[prev]
        self._origin_segment[kf_id] = kf_id if edge is None else self._origin_segment[int(edge.from_kf)]
        values.insert(X(kf_id), pose)
        self._graph.push_back(factors)
        self._isam.update(factors, values)
        self._changed()
        self._kf_ids.append(kf_id)
        self._kf_set.add(kf_id)

    def add_edges(self, edges: Sequence[OdometryEdge]) -> int:
        """Add extra (Gaussian) between factors joining keyframes already in the graph, e.g. the
        frontend's covisibility edges, in one iSAM2 update; returns how many were added. Unlike a
        loop they are not gated: the frontend checks them against the current estimate."""
        factors = gtsam.NonlinearFactorGraph()
        added = []
        for e in edges:
            a, b = int(e.from_kf), int(e.to_kf)
            missing = [k for k in (a, b) if k not in self._kf_set]
            if missing:
                raise ValueError(f"keyframe {missing[0]} is not in the graph")
            if a == b:
                raise ValueError("an edge needs two different keyframes")
            if self._segment[a] != self._segment[b]:
                continue  # segments are joined only by confirmed loops (add_loop), never by an edge
            sigmas = checked_sigmas(e.sigmas, "edge")
            measured = pose3(e.T_from_to)
            factors.add(gtsam.BetweenFactorPose3(X(a), X(b), measured, gtsam.noiseModel.Diagonal.Sigmas(sigmas)))
            added.append((a, b, measured, sigmas))
        if not added:
            return 0
        self._graph.push_back(factors)
        self._isam.update(factors, gtsam.Values())
        self._changed()
        self._edges.extend(added)
        self._extra_edges += len(added)
        return len(added)

    def replace_edges(self, old: Sequence[OdometryEdge], new: Sequence[OdometryEdge] = ()) -> list[OdometryEdge]:
        """Take the committed between factors of the `old` edges (the same keyframes and
        measurement) out of the graph and add the `new` ones between keyframes already in it
        (a keyframe's sparse odometry edge in place of the dense one that had replaced it: each
        new edge stands for an odometry edge among `old`), then optimise in batch from the
        current estimate and re-seed iSAM2. Returns the old edges found and taken out."""
        wanted = {j: (int(e.from_kf), int(e.to_kf), pose3(e.T_from_to)) for j, e in enumerate(old)}
        found: list[int] = []
        for i in range(self._graph.size()):
            f = self._graph.at(i)
            if not isinstance(f, gtsam.BetweenFactorPose3):
                continue
            keys = list(f.keys())
            hit = next((j for j, (a, b, T) in wanted.items() if keys == [X(a), X(b)] and f.measured().equals(T, 1e-9)), None)
            if hit is None:
                continue
            a, b, T = wanted.pop(hit)
            found.append(hit)
            self._graph.remove(i)  # an empty slot: the factor indices kept (segment priors) stay valid
            at = next((k for k, e in enumerate(self._edges) if e[0] == a and e[1] == b and e[2].equals(T, 1e-9)), None)
            if at is not None:
                del self._edges[at]  # its g2o / edge-pair record
        self._pairs, self._pairs_seen = set(), 0
        added = self.add_edges(list(new)) if new else 0
        self._extra_edges -= len(found)  # the old extra edges, and one per new edge: it is an odometry edge
        if found or added:
            self._optimise_from(self._estimate, self.config.loop_check_max_iterations)
        return [old[j] for j in sorted(found)]

    @property
    def num_extra_edges(self) -> int:
        return self._extra_edges

    def has_edge(self, a: int, b: int) -> bool:
        """Whether a between factor (odometry, extra edge or loop) joins keyframes `a` and `b`."""
        for f, t, _, _ in self._edges[self._pairs_seen:]:
            self._pairs.add((min(f, t), max(f, t)))
        self._pairs_seen = len(self._edges)
        a, b = int(a), int(b)
        return (min(a, b), max(a, b)) in self._pairs

    def optimise(self) -> float:
        """A batch Levenberg-Marquardt optimisation of the whole graph from the current estimate,
        iSAM2 re-seeded from its result (the run's end: the incremental updates leave the
        estimate within the relinearisation threshold of the optimum). Returns the graph error."""
        if not self._kf_ids:
            return 0.0
        return self._optimise_from(self._estimate, self.config.loop_check_max_iterations)

    def _optimise_from(self, initial: gtsam.Values, max_iterations: int, graph: gtsam.NonlinearFactorGraph | None = None) -> float:
        """Batch Levenberg-Marquardt of every committed factor (or of `graph`, which then
        replaces them) from `initial` (all variables), iSAM2 re-seeded from the result; returns
        the graph error. Nothing changes when the optimisation fails."""
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(max_iterations)
        graph = self._graph if graph is None else graph
        result = gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()
        self._reseed(graph, result)
        return float(self._graph.error(self._estimate))

    def edge_pairs(self) -> list[tuple[int, int]]:
        """Keyframe pairs (from, to) of every committed between factor: odometry, extra edges, loops."""
        return [(a, b) for a, b, _, _ in self._edges]

    # --- reading the graph -------------------------------------------------------------------

    def has_keyframe(self, kf_id: int) -> bool:
        return int(kf_id) in self._kf_set

    def poses(self) -> dict[int, np.ndarray]:
        """Current optimised `T_world_cam` (4x4, m) of every keyframe, by keyframe id (a new dict;
        the matrices are shared until the next update and must not be changed)."""
        if self._poses_cache is None:
            self._poses_cache = {k: self._estimate.atPose3(X(k)).matrix() for k in self._kf_ids}
        return dict(self._poses_cache)

    def pose(self, kf_id: int) -> np.ndarray:
        """Current optimised `T_world_cam` (4x4, m) of keyframe `kf_id`."""
        if int(kf_id) not in self._kf_set:
            raise KeyError(f"keyframe {kf_id} is not in the graph")
        return self._pose_of(int(kf_id)).matrix()

    @property
    def keyframe_ids(self) -> list[int]:
        return list(self._kf_ids)

    def total_error(self) -> float:
        """GTSAM error of the whole graph at the current estimate (half the weighted chi-square,
        robust kernels applied to loop factors)."""
        return float(self._graph.error(self._estimate))

    # --- helpers -----------------------------------------------------------------------------

    @property
    def _estimate(self) -> gtsam.Values:
        """iSAM2's current estimate of every variable, computed on first use after an update (the
        full estimate costs O(variables); a run mostly needs single poses: `_pose_of`)."""
        if self._values is None:
            self._values = self._isam.calculateEstimate()
        return self._values

    def _pose_of(self, kf_id: int) -> gtsam.Pose3:
        """One keyframe's current estimate, without computing the others."""
        if self._values is not None:
            return self._values.atPose3(X(kf_id))
        return self._isam.calculateEstimatePose3(X(kf_id))

    def _changed(self) -> None:
        """After every iSAM2 update (or re-seeding): the estimate and the poses are stale."""
        self._values = None
        self._poses_cache = None

    def _reseed(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, extra_updates: int = 0) -> None:
        """Make `graph` the committed factors and re-seed iSAM2 from `values` (a batch
        optimum: iSAM2 cannot move existing linearisation points otherwise), then iterate it
        `extra_updates` more times."""
        isam = gtsam.ISAM2(self._isam_params())
        isam.update(graph, values)
        for _ in range(extra_updates):
            isam.update()
        self._graph, self._isam = graph, isam
        self._changed()

    def _isam_params(self) -> gtsam.ISAM2Params:
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self.config.relinearize_threshold)
        params.relinearizeSkip = self.config.relinearize_skip
        return params
