"""Loop detection: bag-of-words candidates for each new keyframe, each verified geometrically by
3D-2D PnP RANSAC between the two keyframes (the match's 3D points, the query's keypoints), checked
by the reverse PnP (the query's 3D points, the match's keypoints), giving a `LoopConstraint`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam.config import LoopsConfig
from slam.types import CameraIntrinsics, LoopConstraint

from frontend.bow import BowDatabase, Candidate, TemporalConsistency
from frontend.features import FrameFeatures, match_descriptors
from frontend.odometry import Keyframe
from frontend.pnp import PnPResult, invert, rotation_angle_rad, sigmas_from_covariance, solve_pnp
from frontend.vocabulary import OnlineVocabulary

# the forward and reverse PnP must agree this well (not tunable: a consistency check of the
# solver itself, loose enough for 4 px RANSAC noise at room scale)
_DIRECTION_AGREEMENT_M = 0.05
_DIRECTION_AGREEMENT_DEG = 3.0


@dataclass(frozen=True)
class Verification:
    """The outcome of verifying one candidate: a constraint when it passed, else the reason."""

    candidate: Candidate
    inliers: int
    constraint: LoopConstraint | None
    reason: str  # "ok", "matches", "pnp", "inliers", "fraction", "translation", "rotation", "reverse"


def _pnp_between(
    ref: FrameFeatures, cam: FrameFeatures, config: LoopsConfig, K: np.ndarray
) -> tuple[PnPResult | None, int]:
    """PnP of `cam`'s keypoints against `ref`'s 3D points: (result T_cam_ref, matches)."""
    idx = np.flatnonzero(ref.has_depth)
    qi, ti = match_descriptors(cam.descriptors, ref.descriptors[idx], config.match_ratio, config.max_hamming_bits)
    if len(qi) < config.min_inliers:
        return None, len(qi)
    res = solve_pnp(
        ref.points_cam_m[idx[ti]],
        cam.keypoints_px[qi],
        K,
        level_scale=cam.level_scale[qi],
        reprojection_px=config.ransac_reprojection_px,
        iterations=config.ransac_iterations,
        confidence=0.999,
        refine_iterations=10,
        huber_px=config.ransac_reprojection_px / 2,
        min_inliers=config.min_inliers,
    )
    return res, len(qi)


def verify_loop(query: Keyframe, match: Keyframe, candidate: Candidate, config: LoopsConfig, K: np.ndarray) -> Verification:
    """Geometric verification; `T_match_query` is the query keyframe's pose in the match's frame."""
    res, n_matches = _pnp_between(match.features, query.features, config, K)
    if res is None:
        return Verification(candidate, 0, None, "matches" if n_matches < config.min_inliers else "pnp")
    n = res.num_inliers
    if n < config.min_inliers:
        return Verification(candidate, n, None, "inliers")
    if n < config.min_inlier_fraction * n_matches:
        return Verification(candidate, n, None, "fraction")
    T_match_query = invert(res.T_cam_ref)
    if np.linalg.norm(T_match_query[:3, 3]) > config.max_translation_m:
        return Verification(candidate, n, None, "translation")
    if np.degrees(rotation_angle_rad(T_match_query)) > config.max_rotation_deg:
        return Verification(candidate, n, None, "rotation")
    rev, _ = _pnp_between(query.features, match.features, config, K)
    if rev is None:
        return Verification(candidate, n, None, "reverse")
    diff = invert(rev.T_cam_ref) @ T_match_query  # reverse PnP gives T_match_query directly
    if np.linalg.norm(diff[:3, 3]) > _DIRECTION_AGREEMENT_M or np.degrees(rotation_angle_rad(diff)) > _DIRECTION_AGREEMENT_DEG:
        return Verification(candidate, n, None, "reverse")
    sigmas = sigmas_from_covariance(res.covariance, config.sigma_scale, config.min_sigma_rot_rad, config.min_sigma_trans_m)
    constraint = LoopConstraint(query.kf_id, match.kf_id, T_match_query, sigmas, candidate.score, n)
    return Verification(candidate, n, constraint, "ok")


class LoopDetector:
    """Keeps the keyframes' words; `process(kf)` returns the verifications run for `kf`."""

    def __init__(self, config: LoopsConfig, camera: CameraIntrinsics) -> None:
        self.config = config
        self.K = camera.K
        self.vocabulary = OnlineVocabulary(config.word_radius_bits)
        self.database = BowDatabase(config)
        self.consistency = TemporalConsistency(config.temporal_consistency, config.island_keyframes)
        self._keyframes: dict[int, Keyframe] = {}
        self.queries = 0
        self.candidates = 0

    def process(self, kf: Keyframe) -> list[Verification]:
        strongest = kf.features.strongest(self.config.bow_features)
        words = self.vocabulary.quantize(kf.features.descriptors[strongest], grow=True)
        out: list[Verification] = []
        if self.config.enabled:
            self.queries += 1
            islands = self.database.query(kf.kf_id, kf.stamp_s, words)[: self.config.max_islands]
            for island in self.consistency.update(islands):
                for cand in island.candidates[: self.config.max_verifications]:
                    self.candidates += 1
                    v = verify_loop(kf, self._keyframes[cand.match_kf], cand, self.config, self.K)
                    out.append(v)
                    if v.constraint is not None:
                        break
        self.database.add(kf.kf_id, kf.stamp_s, words)
        self._keyframes[kf.kf_id] = kf
        return out

    def keyframe(self, kf_id: int) -> Keyframe:
        return self._keyframes[kf_id]
