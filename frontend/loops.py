"""Loop detection: bag-of-words candidates for each new keyframe, each verified geometrically by
3D-2D PnP RANSAC between the two keyframes (the match's 3D points, the query's keypoints; seeded
by a 3D-3D RANSAC where both have depth), checked on depth (the inliers' 3D points of both
keyframes must agree) and in reverse (the pose must explain the matches the other way: the
query's 3D points, the match's keypoints), giving a `LoopConstraint`."""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Callable, Mapping

import numpy as np

from slam.config import DepthNoiseConfig, LoopsConfig, RelocalisationConfig
from slam.types import CameraIntrinsics, LoopConstraint, StrEnum

from frontend.bow import BowDatabase, Candidate, TemporalConsistency
from frontend.features import FrameFeatures, match_descriptors, match_projected
from frontend.odometry import Keyframe
from frontend.pnp import PnPResult, depth_agreement, project, refine_inliers, rigid_ransac, sigmas_from_covariance, solve_pnp
from slam.se3 import invert, rotation_angle_rad
from frontend.vocabulary import OnlineVocabulary



class VerificationReason(StrEnum):
    """Why a geometric verification ended as it did (report.json loops.candidates[].result)."""

    OK = "ok"  # passed: a loop constraint
    MATCHES = "matches"  # fewer descriptor matches than `min_inliers`
    PNP = "pnp"  # PnP RANSAC found no pose
    INLIERS = "inliers"  # fewer PnP inliers than `min_inliers`
    FRACTION = "fraction"  # inliers under `min_inlier_fraction` of the matches
    DEPTH = "depth"  # the inliers' 3D points disagree
    TRANSLATION = "translation"  # the relative pose moves more than `max_translation_m`
    ROTATION = "rotation"  # it turns more than `max_rotation_deg`
    WIDE = "wide"  # a wide turn without registered depth agreeing within the tighter bound
    REVERSE = "reverse"  # the pose does not explain the matches the other way


@dataclass(frozen=True)
class Verification:
    """The outcome of verifying one candidate: a constraint when it passed, else the reason."""

    candidate: Candidate
    inliers: int
    constraint: LoopConstraint | None
    reason: VerificationReason


def _pnp_between(
    ref: FrameFeatures, cam: FrameFeatures, config: LoopsConfig, K: np.ndarray, depth_noise: DepthNoiseConfig | None = None
) -> tuple[PnPResult | None, np.ndarray, np.ndarray]:
    """PnP of `cam`'s keypoints against `ref`'s 3D points: (result T_cam_ref, the matches as
    cam keypoint indices and ref keypoint indices, which `result.inliers` index). RANSAC is
    also offered the pose of a 3D-3D RANSAC over the matches with depth on both sides (the better
    by reprojection inliers seeds the refinement): on a distant wall PnP alone can settle on the
    wrong one of two poses that explain the pixels equally well."""
    idx = np.flatnonzero(ref.has_depth)
    qi, ti = match_descriptors(cam.descriptors, ref.descriptors[idx], config.match_ratio, config.max_hamming_bits)
    if len(qi) < config.min_inliers:
        return None, qi, idx[ti]
    both = cam.has_depth[qi]
    T_seed = rigid_ransac(
        ref.points_cam_m[idx[ti[both]]], cam.points_cam_m[qi[both]],
        config.depth_agreement_ratio, config.rigid_ransac_iterations, config.min_inliers,
    )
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
        T_guess=T_seed,
        points_cam_m=None if depth_noise is None else cam.points_cam_m[qi],
        depth_noise=depth_noise,
    )
    return res, qi, idx[ti]


def _reverse_supports(
    query: FrameFeatures, match: FrameFeatures, T_match_query: np.ndarray, config: LoopsConfig, K: np.ndarray
) -> bool:
    """Reverse check: matched the other way (the match's keypoints against the query's 3D
    points), the pose must reproject at least `min_inliers` and `min_inlier_fraction` of those
    matches within the RANSAC threshold. (An independent reverse PnP is a weaker test: from the
    sparser side it is often a few cm off a correct forward pose.)"""
    idx = np.flatnonzero(query.has_depth)
    mi, ti = match_descriptors(match.descriptors, query.descriptors[idx], config.match_ratio, config.max_hamming_bits)
    if len(mi) < config.min_inliers:
        return False
    uv, z = project(T_match_query, query.points_cam_m[idx[ti]], K)
    return _supported(uv[z > 0], match.keypoints_px[mi[z > 0]], match.level_scale[mi[z > 0]], len(mi), config)


def _supported(uv: np.ndarray, pixels_px: np.ndarray, scale: np.ndarray, n_matches: int, config: LoopsConfig) -> bool:
    """The reverse checks' verdict: at least `min_inliers` and `min_inlier_fraction` of the
    `n_matches` reproject (`uv`, in front of the camera) within the RANSAC threshold of their keypoint."""
    k = int(np.sum(np.linalg.norm(uv - pixels_px, axis=1) / scale < config.ransac_reprojection_px))
    return k >= config.min_inliers and k >= config.min_inlier_fraction * n_matches


def _guided_between(
    ref: FrameFeatures, cam: FrameFeatures, T_cam_ref_pred: np.ndarray, config: LoopsConfig, K: np.ndarray, size: tuple[int, int],
    depth_noise: DepthNoiseConfig | None = None,
) -> tuple[PnPResult | None, np.ndarray, np.ndarray]:
    """As `_pnp_between`, but the matches found by projection from a predicted pose (no ratio
    test, which a wide change of view defeats) and the pose refined from that prediction."""
    idx = np.flatnonzero(ref.has_depth)
    res, T = None, T_cam_ref_pred
    for radius_px in (config.guided_radius_px, 2 * config.ransac_reprojection_px):  # wide from the prediction, then narrow from the refined pose
        # the position does most of the matching, so descriptors may differ more than a ratio-tested match's
        qi, pos, _ = match_projected(T, ref, idx, cam, K, size, radius_px, config.guided_max_hamming_bits)
        ri = idx[pos]
        if len(qi) < config.min_inliers:
            return None, qi, ri
        res = refine_inliers(
            T, ref.points_cam_m[ri], cam.keypoints_px[qi], K, cam.level_scale[qi], np.ones(len(qi), bool),
            reprojection_px=config.ransac_reprojection_px, refine_iterations=10, huber_px=config.ransac_reprojection_px / 2,
            min_inliers=config.min_inliers, points_cam_m=None if depth_noise is None else cam.points_cam_m[qi], depth_noise=depth_noise,
        )
        if res is None:
            return None, qi, ri
        T = res.T_cam_ref
    return res, qi, ri


def _reverse_by_projection(
    query: FrameFeatures, match: FrameFeatures, T_match_query: np.ndarray, config: LoopsConfig, K: np.ndarray, size: tuple[int, int]
) -> bool:
    """The reverse check of a guided verification: the query's 3D points matched by projection
    into the match, at least `min_inliers` and `min_inlier_fraction` of them within the RANSAC
    threshold of their keypoint."""
    idx = np.flatnonzero(query.has_depth)
    mi, _, uv = match_projected(T_match_query, query, idx, match, K, size, 2 * config.ransac_reprojection_px, config.guided_max_hamming_bits)
    return _supported(uv, match.keypoints_px[mi], match.level_scale[mi], len(mi), config)


def verify_loop(
    query: Keyframe, match: Keyframe, candidate: Candidate, config: LoopsConfig, K: np.ndarray, depth_registered: bool = True,
    guided: tuple[np.ndarray, tuple[int, int]] | None = None, depth_noise: DepthNoiseConfig | None = None,
) -> Verification:
    """Geometric verification; `T_match_query` is the query keyframe's pose in the match's frame.
    A loop turning more than `wide_rotation_deg` needs depth registered to colour (else the
    misalignment hides in the 3D agreement: on 7-Scenes such loops err by 5 deg) and its inliers'
    3D points agreeing within `wide_depth_agreement_ratio`. `guided` (a predicted
    `T_match_query` and the image size, width and height in px) matches by projection from that
    prediction instead of by descriptor ratio, both ways (the reverse check too); every other
    test is the same. `depth_noise` (registered depth, `loops.depth_residual`): the pose's last
    refinement also uses the query's own depth where both keyframes' depth is trusted
    (frontend.pnp.refine_pose's 3D residuals): pixels alone trade rotation for translation on
    far surfaces, several cm at a loop's baseline."""
    if depth_noise is not None and not (query.depth_trusted and match.depth_trusted):
        depth_noise = None
    if guided is None:
        res, q_match, m_match = _pnp_between(match.features, query.features, config, K, depth_noise)
    else:
        res, q_match, m_match = _guided_between(match.features, query.features, invert(guided[0]), config, K, guided[1], depth_noise)
    n_matches = len(q_match)
    if res is None:
        return Verification(candidate, 0, None, VerificationReason.MATCHES if n_matches < config.min_inliers else VerificationReason.PNP)
    n = res.num_inliers
    if n < config.min_inliers:
        return Verification(candidate, n, None, VerificationReason.INLIERS)
    if n < config.min_inlier_fraction * n_matches:
        return Verification(candidate, n, None, VerificationReason.FRACTION)
    # depth check: the inliers with depth in the query must land on the query's own 3D points
    q_in, m_in = q_match[res.inliers], m_match[res.inliers]
    with_depth = query.features.has_depth[q_in]
    P_match, P_query = match.features.points_cam_m[m_in[with_depth]], query.features.points_cam_m[q_in[with_depth]]
    if with_depth.sum() >= config.min_inliers:
        agree = depth_agreement(res.T_cam_ref, P_match, P_query, config.depth_agreement_ratio)
        if agree.mean() < config.min_depth_agreement:
            return Verification(candidate, n, None, VerificationReason.DEPTH)
    T_match_query = invert(res.T_cam_ref)
    if np.linalg.norm(T_match_query[:3, 3]) > config.max_translation_m:
        return Verification(candidate, n, None, VerificationReason.TRANSLATION)
    angle_deg = float(np.degrees(rotation_angle_rad(T_match_query)))
    if angle_deg > config.max_rotation_deg:
        return Verification(candidate, n, None, VerificationReason.ROTATION)
    if angle_deg > config.wide_rotation_deg and not (
        depth_registered
        and with_depth.sum() >= config.min_inliers
        and depth_agreement(res.T_cam_ref, P_match, P_query, config.wide_depth_agreement_ratio).mean() >= config.min_depth_agreement
    ):
        return Verification(candidate, n, None, VerificationReason.WIDE)
    if guided is None:
        reverse_ok = _reverse_supports(query.features, match.features, T_match_query, config, K)
    else:
        reverse_ok = _reverse_by_projection(query.features, match.features, T_match_query, config, K, guided[1])
    if not reverse_ok:
        return Verification(candidate, n, None, VerificationReason.REVERSE)
    covariance = None
    if config.full_covariance:  # scaled, and the floors added on the diagonal
        floors = np.array([config.min_sigma_rot_rad] * 3 + [config.min_sigma_trans_m] * 3)
        covariance = config.sigma_scale**2 * 0.5 * (res.covariance + res.covariance.T) + np.diag(floors**2)
        sigmas = np.sqrt(np.diag(covariance))
    else:
        sigmas = sigmas_from_covariance(res.covariance, config.sigma_scale, config.min_sigma_rot_rad, config.min_sigma_trans_m)
    constraint = LoopConstraint(query.kf_id, match.kf_id, T_match_query, sigmas, candidate.score, n, covariance)
    return Verification(candidate, n, constraint, VerificationReason.OK)


class LoopDetector:
    """Keeps the keyframes' words; `process(kf)` returns the verifications run for `kf`."""

    def __init__(
        self, config: LoopsConfig, camera: CameraIntrinsics, depth_registered: bool = True,
        keyframes: Mapping[int, Keyframe] | None = None, depth_noise: DepthNoiseConfig | None = None,
    ) -> None:
        """`depth_registered`: the source's depth is registered to colour (`verify_loop`).
        `keyframes`: the store the candidates' keyframes are read from, kept by its owner (a
        run's slam.pipeline.map.Map adds every keyframe before the detector sees it); None: the
        detector keeps its own, every keyframe processed or added. `depth_noise`: the depth
        camera's noise, for the verified poses' 3D residuals (`loops.depth_residual`, registered
        depth only); None: pixels only."""
        self.config = config
        self.K = camera.K
        self.image_size = (camera.width, camera.height)  # px, for matching by projection
        self.depth_registered = depth_registered
        # the depth camera's noise for the verified poses' 3D residuals; None: pixels only
        self.depth_noise = depth_noise if config.depth_residual and depth_registered else None
        self.vocabulary = OnlineVocabulary(
            config.word_radius_bits,
            index_min_words=config.vocabulary_index_min_words,
            hnsw_neighbours=config.vocabulary_hnsw_neighbours,
            hnsw_ef_search=config.vocabulary_hnsw_ef_search,
            hnsw_ef_construction=config.vocabulary_hnsw_ef_construction,
        )
        self.database = BowDatabase(config)
        self.consistency = TemporalConsistency(config.temporal_consistency, config.island_keyframes)
        self._own_keyframes = keyframes is None
        self._keyframes: Mapping[int, Keyframe] = {} if keyframes is None else keyframes
        self.queries = 0
        self.candidates = 0
        self.relocalisation_queries = 0
        self.relocalisation_candidates = 0
        self.relocalisation_implausible = 0
        self._previous: tuple[Keyframe, list, set] | None = None  # last query: keyframe, islands, spans verified

    def process(self, kf: Keyframe, exempt_kfs: frozenset[int] = frozenset()) -> list[Verification]:
        """Query the database with a new keyframe, verify the temporally consistent candidates,
        then add the keyframe. `exempt_kfs`: keyframes that may be candidates although recent
        (another map segment's, see `BowDatabase.query`)."""
        self._check_store(kf)
        strongest = kf.features.strongest(self.config.bow_features)
        words = self.vocabulary.quantize(kf.features.descriptors[strongest], grow=True)
        out: list[Verification] = []
        if self.config.enabled:
            self.queries += 1
            islands = self.database.query(kf.kf_id, kf.stamp_s, words, exempt_kfs)[: self.config.max_islands]
            consistent = self.consistency.update(islands)
            for island in consistent:
                if self.config.verify_previous_query:
                    out += self._verify_previous(island)
                out += self._verify_island(kf, island)
            self._previous = (kf, islands, {isl.span for isl in consistent})
        self.database.add(kf.kf_id, kf.stamp_s, words)
        self._keep(kf)
        return out

    def _check_store(self, kf: Keyframe) -> None:
        """A keyframe must be in the owner's store before the detector indexes it."""
        if not self._own_keyframes and kf.kf_id not in self._keyframes:
            raise KeyError(f"keyframe {kf.kf_id} is not in the store the detector reads (its owner adds it first)")

    def _keep(self, kf: Keyframe) -> None:
        if self._own_keyframes:
            self._keyframes[kf.kf_id] = kf  # type: ignore[index]

    def add_saved(self, kf: Keyframe, words: np.ndarray, tf: np.ndarray) -> None:
        """A keyframe of a saved map with its document (after `vocabulary.load_words`): it may
        match later queries as any keyframe does, and is no query itself."""
        self._check_store(kf)
        # another session's stamps say nothing about recency here: the keyframe is never "recent"
        self.database.add_document(kf.kf_id, -np.inf, words, tf)
        self._keep(kf)

    def _verify_island(self, kf: Keyframe, island) -> list[Verification]:
        """The island's best candidates for `kf`, until one passes."""
        out = []
        for cand in island.candidates[: self.config.max_verifications]:
            self.candidates += 1
            v = verify_loop(kf, self._keyframes[cand.match_kf], cand, self.config, self.K, self.depth_registered, depth_noise=self.depth_noise)
            out.append(v)
            if v.constraint is not None:
                break
        return out

    def _verify_previous(self, island) -> list[Verification]:
        """Temporal consistency makes the first keyframe of a revisit wait for the next: when
        `island` has just become consistent, the previous query's overlapping island (the one
        that made it so, never verified) is verified for the previous keyframe too, once."""
        if self._previous is None:
            return []
        prev_kf, prev_islands, verified = self._previous
        a, b = island.span
        m = self.config.island_keyframes
        out = []
        for p in prev_islands:
            pa, pb = p.span
            if p.span in verified or not (a <= pb + m and b >= pa - m):
                continue
            verified.add(p.span)
            out += self._verify_island(prev_kf, p)
        return out

    def relocalise(
        self, frame_index: int, stamp_s: float, features: FrameFeatures, config: RelocalisationConfig,
        plausible: Callable[[Verification], bool] | None = None,
    ) -> Verification | None:
        """Try a lost frame against every keyframe in the database (recent ones included, no
        temporal consistency: the frame is on its own): the best `config.max_candidates` by
        bag-of-words score, each through the loop's geometric verification. Returns the first
        that passes (its constraint's `query_kf` is -1 and `T_match_query` the frame's pose in
        the matched keyframe) and is `plausible` (the caller's test of the pose it implies, e.g.
        how far the camera can have moved while lost), else None. The frame does not enter the
        database."""
        if features.num_with_depth < config.min_features:
            return None
        self.relocalisation_queries += 1
        strongest = features.strongest(self.config.bow_features)
        words = self.vocabulary.quantize(features.descriptors[strongest], grow=False)
        query = Keyframe(-1, frame_index, stamp_s, features)
        for cand in self.database.rank(words, config.min_common_words, config.max_candidates):
            self.relocalisation_candidates += 1
            v = verify_loop(query, self._keyframes[cand.match_kf], cand, self.config, self.K, self.depth_registered, depth_noise=self.depth_noise)
            if v.constraint is not None:
                if plausible is None or plausible(v):
                    return v
                self.relocalisation_implausible += 1
        return None

    def verify_frame(self, frame_index: int, stamp_s: float, features: FrameFeatures, match_kf: int, T_match_query_pred: np.ndarray) -> Verification:
        """Geometric verification of a frame that is not a keyframe (a lost one) against keyframe
        `match_kf`, matched by projection from its predicted pose there (`verify_loop`'s `guided`)."""
        cand = Candidate(-1, match_kf, 0.0, 0.0, (match_kf, match_kf))
        query = Keyframe(-1, frame_index, stamp_s, features)
        return verify_loop(query, self._keyframes[match_kf], cand, self.config, self.K, self.depth_registered, (T_match_query_pred, self.image_size), self.depth_noise)

    def verify_pair(self, query_kf: int, match_kf: int, T_match_query_pred: np.ndarray | None = None) -> Verification:
        """Geometric verification of two keyframes in the database, with no bag-of-words
        candidate behind it (score 0): the neighbours of a loop between two map segments are
        checked this way for a second loop that confirms the merge. With `T_match_query_pred` (a
        predicted pose of the query in the match: a keyframe next to an accepted loop, whose pose
        the loop already tells) it matches by projection from it (`verify_loop`'s `guided`)."""
        self.candidates += 1
        cand = Candidate(query_kf, match_kf, 0.0, 0.0, (match_kf, match_kf))
        guided = None if T_match_query_pred is None else (T_match_query_pred, self.image_size)
        return verify_loop(self._keyframes[query_kf], self._keyframes[match_kf], cand, self.config, self.K, self.depth_registered, guided, self.depth_noise)

    def keyframe(self, kf_id: int) -> Keyframe:
        return self._keyframes[kf_id]

    @property
    def keyframes(self) -> Mapping[int, Keyframe]:
        """Every keyframe added so far, by id (read-only view)."""
        return MappingProxyType(self._keyframes)
