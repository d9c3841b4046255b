"""A saved map made ready for localisation: its keyframes in a loop detector (vocabulary and
documents restored, nothing added), world poses, and the two ways a frame finds its pose in it:
`relocalise` (global: bag-of-words candidates, each through the loop verification) and `track`
(local: the nearest map keyframes to a predicted pose, matched by projection from it and
through the same verification). The map is never changed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from frontend.bow import Candidate
from frontend.features import FrameFeatures, match_projected
from frontend.loops import LoopDetector, verify_loop
from frontend.odometry import Keyframe
from frontend.pnp import depth_agrees, invert, refine_pose
from slam.config import SlamConfig
from slam.maps.saved_map import SavedMap


@dataclass(frozen=True)
class MapPose:
    """A frame's pose found in the map: `T_world_cam`, the map keyframe it was verified against
    and the verification's PnP inliers."""

    T_world_cam: np.ndarray  # (4, 4), map world frame, m
    map_kf: int
    inliers: int


class MapTracker:
    """Localisation queries against one saved map (module docstring)."""

    def __init__(self, saved: SavedMap, config: SlamConfig) -> None:
        self.config = config
        self.loops = config.loops
        self.detector = LoopDetector(config.loops, saved.colour_camera, saved.depth_registered)
        self.detector.vocabulary.load_words(saved.vocabulary_words)
        self.T_world_kf: dict[int, np.ndarray] = {}
        for k in saved.keyframes:
            self.detector.add_saved(Keyframe(k.kf_id, k.frame_index, k.stamp_s, k.features, k.depth_trusted), k.words, k.word_tf)
            self.T_world_kf[k.kf_id] = k.T_world_kf
        self._ids = np.array(sorted(self.T_world_kf), np.int64)
        self._positions_m = np.array([self.T_world_kf[k][:3, 3] for k in self._ids]).reshape(-1, 3)
        self._axes = np.array([self.T_world_kf[k][:3, 2] for k in self._ids]).reshape(-1, 3)
        self.K = saved.colour_camera.K
        self.image_size = (saved.colour_camera.width, saved.colour_camera.height)
        self.global_queries = 0
        self.local_verifications = 0

    def __len__(self) -> int:
        return len(self._ids)

    def relocalise(self, frame_index: int, stamp_s: float, features: FrameFeatures) -> MapPose | None:
        """Global relocalisation from no prior: the loop detector's bag-of-words candidates
        (`relocalisation.max_candidates`), the first that passes the loop verification."""
        self.global_queries += 1
        v = self.detector.relocalise(frame_index, stamp_s, features, self.config.relocalisation)
        if v is None:
            return None
        lc = v.constraint
        T_kf_cam = self.refine(int(lc.match_kf), features, lc.T_match_query)
        return MapPose(self.T_world_kf[lc.match_kf] @ T_kf_cam, int(lc.match_kf), int(v.inliers))

    def refine(self, kf_id: int, features: FrameFeatures, T_kf_cam: np.ndarray) -> np.ndarray:
        """A verified pose refined with the frame's own depth too (when depth is registered and
        the odometry's `depth_residual` is on): the map keyframe's points matched by projection
        from the pose, then reprojection and 3D residuals together (frontend.pnp.refine_pose).
        Pixels alone tie translation along the view to rotation: at 2-3 m from a single keyframe a
        verified PnP pose can be several cm off, which the frame's depth fixes."""
        c = self.config.odometry
        if c.depth_residual is not True:
            return T_kf_cam
        ref = self.detector.keyframe(kf_id).features
        idx = np.flatnonzero(ref.has_depth)
        T_cam_kf = invert(T_kf_cam)
        qi, pos, _ = match_projected(T_cam_kf, ref, idx, features, self.K, self.image_size,
                                     2 * self.loops.ransac_reprojection_px, self.loops.guided_max_hamming_bits)
        ri = idx[pos]
        ok = features.has_depth[qi]
        sigma = (c.depth_sigma_base_m, c.depth_sigma_quadratic_per_m)
        if ok.sum() < self.loops.min_inliers or not depth_agrees(
                T_cam_kf, ref.points_cam_m[ri[ok]], features.points_cam_m[qi[ok]], sigma, c.depth_max_median_sigma):
            return T_kf_cam
        T, _, err = refine_pose(T_cam_kf, ref.points_cam_m[ri], features.keypoints_px[qi], self.K, features.level_scale[qi],
                                c.refine_iterations, c.huber_px, features.points_cam_m[qi], sigma)
        if np.median(err) > self.loops.ransac_reprojection_px:
            return T_kf_cam
        return invert(T)

    def nearest(self, T_world_cam: np.ndarray, first: int | None = None) -> list[int]:
        """The map keyframes to verify a frame predicted at `T_world_cam` against: within
        `localize.map_radius_m` and `map_max_angle_deg`, nearest first (`first` ahead of them when
        it qualifies), at most `localize.map_candidates`."""
        c = self.config.localize
        dist_m = np.linalg.norm(self._positions_m - T_world_cam[:3, 3], axis=1)
        cos = np.clip(self._axes @ T_world_cam[:3, 2], -1.0, 1.0)
        ok = (dist_m <= c.map_radius_m) & (cos >= np.cos(np.radians(c.map_max_angle_deg)))
        angle_rad = np.arccos(cos)
        order = [int(self._ids[i]) for i in np.flatnonzero(ok)[np.argsort((dist_m + 0.5 * angle_rad)[ok], kind="stable")]]
        if first is not None and first in order:
            order.remove(first)
            order.insert(0, first)
        return order[: c.map_candidates]

    def track(self, frame_index: int, stamp_s: float, features: FrameFeatures, T_world_pred: np.ndarray,
              first: int | None = None) -> MapPose | None:
        """The frame's pose from the map keyframes near its predicted pose `T_world_pred`: each
        matched by projection from the prediction and verified as a loop is; the first that passes."""
        query = Keyframe(-1, frame_index, stamp_s, features)
        for kf_id in self.nearest(T_world_pred, first):
            self.local_verifications += 1
            T_kf_pred = invert(self.T_world_kf[kf_id]) @ T_world_pred
            cand = Candidate(-1, kf_id, 0.0, 0.0, (kf_id, kf_id))
            v = verify_loop(query, self.detector.keyframe(kf_id), cand, self.loops, self.K,
                            self.detector.depth_registered, guided=(T_kf_pred, self.image_size))
            if v.constraint is not None:
                T_kf_cam = self.refine(kf_id, features, v.constraint.T_match_query)
                return MapPose(self.T_world_kf[kf_id] @ T_kf_cam, kf_id, int(v.inliers))
        return None
