"""A saved map made ready for localisation: its keyframes in a loop detector (vocabulary and
documents restored, nothing added), world poses, and the two ways a frame finds its pose in it:
`relocalise` (global: bag-of-words candidates, each through the loop verification) and `track`
(local: the nearest map keyframes to a predicted pose, each registered by matching by
projection from the prediction, as the odometry tracks a frame against its keyframe). The map
is never changed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from frontend.features import FrameFeatures, match_projected
from frontend.loops import LoopDetector
from frontend.odometry import Keyframe
from frontend.pnp import depth_agreement, refine_pose
from slam.se3 import invert, transform_points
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
        self.detector = LoopDetector(config.loops, saved.colour_camera, saved.depth_registered, depth_noise=config.depth_noise)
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
        self._local: tuple[tuple[int, ...], FrameFeatures] | None = None  # (keyframe ids, local_reference of them)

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
        # the verified pose, refined as tracking refines (with the frame's depth where it may)
        got = self._register(int(lc.match_kf), features, lc.T_match_query)
        T_kf_cam = lc.T_match_query if got is None else got[0]
        return MapPose(self.T_world_kf[lc.match_kf] @ T_kf_cam, int(lc.match_kf), int(v.inliers))

    def _register(self, kf_id: int, features: FrameFeatures, T_kf_pred: np.ndarray,
                  ref: FrameFeatures | None = None) -> tuple[np.ndarray, int] | None:
        """The frame's pose in map keyframe `kf_id` from a predicted one, as the odometry tracks
        a frame against its keyframe: the keyframe's 3D points matched by projection from the
        prediction (`loops.guided_radius_px`, then twice the RANSAC threshold from the refined
        pose), Gauss-Newton on their reprojection (and, with registered depth and the odometry's
        `depth_residual`, on the frame's own depth too: pixels alone trade rotation for
        translation when the points lie far away on one surface); accepted with at least
        `loops.min_inliers` and `min_inlier_fraction` inliers whose 3D points agree with the
        frame's depth (`loops.min_depth_agreement`). `ref`: the points to register to, in map
        keyframe `kf_id`'s frame (default: that keyframe's own). (T_kf_cam, inliers) or None."""
        lc, oc = self.loops, self.config.odometry
        ref = self.detector.keyframe(kf_id).features if ref is None else ref
        idx = np.flatnonzero(ref.has_depth)
        use3 = oc.depth_residual is True
        sigma = self.config.depth_noise
        T_cam_kf = invert(T_kf_pred)
        for radius_px in (lc.guided_radius_px, 2 * lc.ransac_reprojection_px):
            qi, pos, _ = match_projected(T_cam_kf, ref, idx, features, self.K, self.image_size, radius_px, lc.guided_max_hamming_bits)
            if len(qi) < lc.min_inliers:
                return None
            ri = idx[pos]
            T_cam_kf, _, err = refine_pose(T_cam_kf, ref.points_cam_m[ri], features.keypoints_px[qi], self.K, features.level_scale[qi],
                                           oc.refine_iterations, oc.huber_px, features.points_cam_m[qi] if use3 else None, sigma if use3 else None)
        inl = err < lc.ransac_reprojection_px
        n = int(inl.sum())
        if n < lc.min_inliers or n < lc.min_inlier_fraction * len(qi):
            return None
        both = inl & features.has_depth[qi]
        if both.sum() >= lc.min_inliers:
            agree = depth_agreement(T_cam_kf, ref.points_cam_m[ri[both]], features.points_cam_m[qi[both]], lc.depth_agreement_ratio)
            if agree.mean() < lc.min_depth_agreement:
                return None
        return invert(T_cam_kf), n

    def nearest(self, T_world_cam: np.ndarray, first: int | None = None) -> list[int]:
        """The map keyframes to verify a frame predicted at `T_world_cam` against: within
        `localize.map_radius_m` and `map_max_angle_deg`, nearest first (`first` ahead of them when
        it qualifies), at most `localize.map_candidates` or `local_map_keyframes`."""
        c = self.config.localize
        dist_m = np.linalg.norm(self._positions_m - T_world_cam[:3, 3], axis=1)
        cos = np.clip(self._axes @ T_world_cam[:3, 2], -1.0, 1.0)
        ok = (dist_m <= c.map_radius_m) & (cos >= np.cos(np.radians(c.map_max_angle_deg)))
        angle_rad = np.arccos(cos)
        order = [int(self._ids[i]) for i in np.flatnonzero(ok)[np.argsort((dist_m + 0.5 * angle_rad)[ok], kind="stable")]]
        if first is not None and first in order:
            order.remove(first)
            order.insert(0, first)
        return order[: max(c.map_candidates, c.local_map_keyframes)]

    def local_reference(self, kf_ids: list[int]) -> FrameFeatures:
        """The 3D points of map keyframes `kf_ids` as one reference in the first one's frame
        (its descriptors and pyramid scales; keypoint pixels are the owners' and unused). The map
        is fixed, so the last one made is kept: successive frames mostly share their nearest."""
        key = tuple(kf_ids)
        if self._local is None or self._local[0] != key:
            self._local = (key, self._build_local_reference(kf_ids))
        return self._local[1]

    def _build_local_reference(self, kf_ids: list[int]) -> FrameFeatures:
        T_first_world = invert(self.T_world_kf[kf_ids[0]])
        parts = []
        for kf_id in kf_ids:
            f = self.detector.keyframe(kf_id).features
            i = np.flatnonzero(f.has_depth)
            parts.append((f, i, transform_points(T_first_world @ self.T_world_kf[kf_id], f.points_cam_m[i])))
        return FrameFeatures(
            keypoints_px=np.concatenate([f.keypoints_px[i] for f, i, _ in parts]),
            descriptors=np.concatenate([f.descriptors[i] for f, i, _ in parts]),
            points_cam_m=np.concatenate([p for _, _, p in parts]),
            has_depth=np.ones(sum(len(i) for _, i, _ in parts), bool),
            level_scale=np.concatenate([f.level_scale[i] for f, i, _ in parts]),
            response=np.concatenate([f.response[i] for f, i, _ in parts]),
        )

    def track(self, frame_index: int, stamp_s: float, features: FrameFeatures, T_world_pred: np.ndarray,
              first: int | None = None) -> MapPose | None:
        """The frame's pose from the map near its predicted pose `T_world_pred`: registered
        (`_register`) to the local map of the nearest `localize.local_map_keyframes` keyframes
        (`nearest`: their points together, so the frame is held by points of several views), else
        to each of the nearest `map_candidates` keyframes alone in turn: the first that holds."""
        c = self.config.localize
        near = self.nearest(T_world_pred, first)
        if c.local_map_keyframes > 1 and len(near) > 1:
            local = near[: c.local_map_keyframes]
            self.local_verifications += 1
            got = self._register(local[0], features, invert(self.T_world_kf[local[0]]) @ T_world_pred, self.local_reference(local))
            if got is not None:
                return MapPose(self.T_world_kf[local[0]] @ got[0], local[0], got[1])
        for kf_id in near[: c.map_candidates]:
            self.local_verifications += 1
            got = self._register(kf_id, features, invert(self.T_world_kf[kf_id]) @ T_world_pred)
            if got is not None:
                return MapPose(self.T_world_kf[kf_id] @ got[0], kf_id, got[1])
        return None
