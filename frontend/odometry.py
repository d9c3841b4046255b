"""RGB-D visual odometry: every frame is tracked against the current keyframe (not the previous
frame), seeded by a constant-velocity motion prior, by PnP RANSAC + Gauss-Newton between the
keyframe's 3D points and the frame's keypoints. When that fails the previous (well tracked) frame
becomes the keyframe and tracking is retried; then KISS-ICP on the depth clouds. A pose that
lands farther from the motion prior than `max_jump_m` / `max_jump_deg` is not believed, nor is a
fallback pose (the retry's, ICP's) that fails the checks of frontend/fallback_check.py (depth
fitness and grey-value agreement with the keyframe).
When all of that fails the frame is "lost": it gets no pose (`T_kf_cam` is None), and so does
every following frame until the pipeline restarts tracking with `restart` (relocalised against a
keyframe of the database, or the first keyframe of a new map segment). Edges between consecutive
keyframes carry sigmas from the PnP covariance (floored) or fixed ICP sigmas. With map reuse
(`keyframes.reuse`, frontend/reuse.py) a keyframe decision may switch tracking to an earlier
keyframe that covers the view instead of making a new one; the result then carries the edge from
the keyframe left to it (`TrackResult.reuse_edge`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from slam.config import DepthNoiseConfig, KeyframesConfig, OdometryConfig
from slam.types import CameraIntrinsics, OdometryEdge, RGBDFrame, TrackMethod

from frontend.fallback_check import FallbackChecker
from frontend.features import FrameFeatures, match_descriptors, match_projected
from frontend.icp import DepthICP
from frontend.keyframes import KeyframeSelector
from frontend.pnp import PnPResult, depth_agrees, pose_chi2, project, refine_inliers, refine_pose, sigmas_from_covariance, solve_pnp
from slam import se3
from slam.se3 import invert, rotation_angle_rad


@dataclass(frozen=True)
class Keyframe:
    """A keyframe as the loop detector sees it: its features, in its own camera frame."""

    kf_id: int
    frame_index: int
    stamp_s: float
    features: FrameFeatures
    depth_trusted: bool = True  # its depth may enter the odometry's 3D residuals (VisualOdometry.track)


@dataclass(frozen=True)
class TrackResult:
    """How one frame was tracked. Its pose is `T_kf_cam` relative to keyframe `kf_id`.
    `new_keyframes` (with `edges`, from each one's predecessor) were created by this step: the
    previous frame promoted, and/or this frame itself."""

    frame_index: int
    stamp_s: float
    kf_id: int  # -1 while no keyframe exists yet
    T_kf_cam: np.ndarray | None  # None when lost
    method: TrackMethod  # init, pnp, icp, lost, reloc (restarted against an old keyframe), segment
    inliers: int
    new_keyframes: tuple[Keyframe, ...] = ()
    edges: tuple[OdometryEdge, ...] = ()
    keyframe_reason: str = ""
    reuse_edge: OdometryEdge | None = None  # the frame switched to an earlier keyframe (`kf_id`): relative pose from the keyframe it left
    sigmas: np.ndarray | None = None  # of `T_kf_cam` (rotation rad x3, translation m x3; the odometry edge's when the frame became a keyframe)


@dataclass
class _Frame:
    index: int
    stamp_s: float
    features: FrameFeatures
    depth_m: np.ndarray
    rgb: np.ndarray
    T_kf_cam: np.ndarray
    sigmas: np.ndarray
    method: TrackMethod
    depth_trusted: bool = True  # its depth may enter 3D residuals (VisualOdometry.track)


@dataclass
class _Stats:
    pnp_attempts: int = 0
    promotions: int = 0
    icp_attempts: int = 0
    icp_failures: int = 0  # ICP gave no pose, or one its own gates refused
    icp_degenerate: int = 0  # ICP poses that kept the motion prior's translation along a direction the view left free
    reuse_attempts: int = 0  # PnP tries against earlier keyframes
    depth_refused: int = 0  # tracked frames whose depth the pose check refused (`depth_max_pose_chi2`)
    reasons: dict = field(default_factory=dict)


# keyframe reasons for which map reuse may offer an earlier keyframe instead (not "tracking":
# features failed; not "first", "promoted", "reloc", "segment": those need the frame itself)
REUSE_REASONS = frozenset({"translation", "rotation", "inliers", "overlap", "age"})


class VisualOdometry:
    """Stateful tracker; call `track` once per frame in order."""

    def __init__(
        self,
        config: OdometryConfig,
        keyframes: KeyframesConfig,
        camera: CameraIntrinsics,
        depth_camera: CameraIntrinsics | None = None,
        depth_noise: DepthNoiseConfig = DepthNoiseConfig(),
    ) -> None:
        """`camera`: the colour camera of the keypoints; `depth_camera`: the depth image's, for
        the ICP fallback (default: the same); `depth_noise`: the depth camera's noise model (the
        3D residuals and depth checks)."""
        self.config = config
        self.depth_noise = depth_noise
        # "auto" is the pipeline's to resolve from the source (slam.pipeline.resolve_auto); unresolved it is off
        self.depth_residual = config.depth_residual is True
        self._depth_trusted = True  # this frame's depth (see `track`)
        self.camera = camera
        self.K = camera.K
        self.selector = KeyframeSelector(keyframes)
        self.icp = DepthICP(config, depth_camera or camera) if config.icp_fallback else None
        self.fallback_check = FallbackChecker(config, depth_camera or camera)
        self.fallback_checks: list = []  # (frame index, kind, FallbackCheck) of every fallback pose checked (`_plausible`)
        self.stats = _Stats()
        self._kf: Keyframe | None = None
        self._kf_depth: np.ndarray | None = None
        self._kf_rgb: np.ndarray | None = None
        self._kf_points_idx: np.ndarray | None = None
        self._next_kf_id = 0
        self._last: _Frame | None = None
        self._T_kf_before_last: np.ndarray | None = None
        self._frames_since_kf = 0
        self._kf_reference_inliers = 0
        self._lost = False
        self.reuse = None  # frontend.reuse.KeyframeReuse when keyframes.reuse is on (set by the pipeline)

    def start_ids_at(self, first_kf_id: int) -> None:
        """Number this run's keyframes from `first_kf_id` (after a saved map's, which keep theirs)."""
        if self._kf is not None:
            raise ValueError("keyframe ids are set before the first keyframe")
        self._next_kf_id = int(first_kf_id)

    @property
    def lost(self) -> bool:
        """Whether tracking is lost (the last frame got no pose)."""
        return self._lost

    def restart(self, frame: RGBDFrame, feats: FrameFeatures, edge_from: OdometryEdge | None = None) -> TrackResult:
        """Restart tracking at a lost frame, which becomes a new keyframe. `edge_from` is its pose
        in an older keyframe found by relocalisation (`from_kf` that keyframe; `to_kf` is
        ignored and set to the new keyframe's id): the result's method is "reloc" and carries
        that edge. Without it the keyframe starts a new map segment ("segment", no edge)."""
        cur = _Frame(frame.index, frame.stamp_s, feats, frame.depth_m, frame.rgb, np.eye(4), np.zeros(6), TrackMethod.INIT, self._depth_trusted)
        kf = self._make_keyframe(cur)
        self._last = cur
        self._T_kf_before_last = None
        self._lost = False
        method = TrackMethod.SEGMENT if edge_from is None else TrackMethod.RELOC
        self.stats.reasons[method] = self.stats.reasons.get(method, 0) + 1
        edges: tuple[OdometryEdge, ...] = ()
        if edge_from is not None:
            edges = (OdometryEdge(edge_from.from_kf, kf.kf_id, edge_from.T_from_to, edge_from.sigmas),)
        return TrackResult(frame.index, frame.stamp_s, kf.kf_id, np.eye(4), method, 0, (kf,), edges, method)

    def _lost_result(self, frame: RGBDFrame) -> TrackResult:
        self._lost = True
        kf_id = self._kf.kf_id if self._kf is not None else -1
        return TrackResult(frame.index, frame.stamp_s, kf_id, None, TrackMethod.LOST, 0)

    def _jumped(self, T_kf_cam: np.ndarray, T_kf_pred: np.ndarray) -> bool:
        d = invert(T_kf_pred) @ T_kf_cam
        return (
            float(np.linalg.norm(d[:3, 3])) > self.config.max_jump_m
            or float(np.degrees(rotation_angle_rad(d))) > self.config.max_jump_deg
        )

    # --- keyframes -------------------------------------------------------------------------

    def _make_keyframe(self, f: _Frame) -> Keyframe:
        kf = Keyframe(self._next_kf_id, f.index, f.stamp_s, f.features, f.depth_trusted)
        self._next_kf_id += 1
        self._kf = kf
        self._kf_depth = f.depth_m
        self._kf_rgb = f.rgb
        self._kf_points_idx = np.flatnonzero(f.features.has_depth)
        self._kf_reference_inliers = 0
        self._frames_since_kf = 0
        return kf

    def _switch_keyframe(self, f: _Frame, reason: str) -> tuple[Keyframe, OdometryEdge]:
        """Frame `f` (pose `f.T_kf_cam` in the current keyframe) becomes the keyframe."""
        old = self._kf
        assert old is not None
        T_old_new = f.T_kf_cam.copy()
        kf = self._make_keyframe(f)
        edge = OdometryEdge(old.kf_id, kf.kf_id, T_old_new, f.sigmas.copy())
        T_new_old = invert(T_old_new)
        if self._last is not None:
            self._last.T_kf_cam = T_new_old @ self._last.T_kf_cam
        if self._T_kf_before_last is not None:
            self._T_kf_before_last = T_new_old @ self._T_kf_before_last
        self.stats.reasons[reason] = self.stats.reasons.get(reason, 0) + 1
        return kf, edge

    # --- tracking --------------------------------------------------------------------------

    def _prior(self) -> np.ndarray:
        assert self._last is not None
        T_last = self._last.T_kf_cam
        if self._T_kf_before_last is None:
            return T_last.copy()
        return T_last @ invert(self._T_kf_before_last) @ T_last

    def prior_depth_agreement(self, depth_m: np.ndarray, last_depth_m: np.ndarray | None = None) -> float:
        """The fraction of the last tracked frame's depth pixels (or those of `last_depth_m`,
        another depth image of that frame) that `depth_m` repeats at the pose the motion prior
        predicts for the next frame (FallbackChecker.depth_agreement); NaN while lost, before a
        frame is tracked, or when the last frame's depth was doubted and no other is given (it
        may be of another instant itself). Which of two depth images belongs to the next frame's
        colour (slam/pipeline/resync.py); where the depth stream jumped (slam/pipeline/doubt.py)."""
        if self._lost or self._last is None or self._kf is None or (last_depth_m is None and not self._last.depth_trusted):
            return float("nan")
        T_cam_last = invert(self._prior()) @ self._last.T_kf_cam
        return self.fallback_check.depth_agreement(self._last.depth_m if last_depth_m is None else last_depth_m, depth_m, T_cam_last)

    def prior_depth_change(self) -> float:
        """`prior_depth_agreement` of the last tracked frame's own depth: how much of it the
        predicted motion leaves where it was (near 1: the depth changes least; slam/pipeline/doubt.py)."""
        return float("nan") if self._last is None else self.prior_depth_agreement(self._last.depth_m)

    def _use_depth(self, kf: Keyframe) -> bool:
        """3D residuals for the frame being tracked against `kf`: both depths trusted."""
        return self.depth_residual and self._depth_trusted and kf.depth_trusted

    def _track_pnp(
        self, feats: FrameFeatures, T_kf_pred: np.ndarray, kf: Keyframe | None = None, idx: np.ndarray | None = None
    ) -> PnPResult | None:
        """PnP of the frame against keyframe `kf` (default: the current one; `idx` its keypoints
        with depth) from the predicted pose `T_kf_pred` of the frame in it."""
        c = self.config
        if kf is None:
            kf, idx = self._kf, self._kf_points_idx
        assert kf is not None and idx is not None
        if len(idx) < c.min_inliers or len(feats) < c.min_inliers:
            return None
        self.stats.pnp_attempts += 1
        qi, ti = match_descriptors(feats.descriptors, kf.features.descriptors[idx], c.match_ratio, c.max_hamming_bits)
        if len(qi) < c.min_inliers:
            return None
        pts = kf.features.points_cam_m[idx[ti]]
        pix = feats.keypoints_px[qi]
        scale = feats.level_scale[qi]
        T_cam_kf_pred = invert(T_kf_pred)
        uv, z = project(T_cam_kf_pred, pts, self.K)
        gate = (np.linalg.norm(uv - pix, axis=1) < c.prior_gate_px) & (z > 0)
        if gate.sum() >= max(c.min_inliers, 0.3 * len(qi)):
            qi, ti, pts, pix, scale = qi[gate], ti[gate], pts[gate], pix[gate], scale[gate]
        use3 = self._use_depth(kf)
        res = solve_pnp(
            pts,
            pix,
            self.K,
            level_scale=scale,
            reprojection_px=c.ransac_reprojection_px,
            iterations=c.ransac_iterations,
            confidence=c.ransac_confidence,
            refine_iterations=c.refine_iterations,
            huber_px=c.huber_px,
            min_inliers=c.min_inliers,
            T_guess=T_cam_kf_pred,
            points_cam_m=feats.points_cam_m[qi] if use3 else None,
            depth_noise=self.depth_noise if use3 else None,
            depth_max_median_sigma=c.depth_max_median_sigma, depth_max_pose_chi2=c.depth_max_pose_chi2,
        )
        if res is not None and c.guided_radius_px > 0:
            res, qi, ti = self._guided(res, feats, kf, idx, qi, ti)
        if res is None or not c.symmetric_refinement:
            return res
        return self._symmetric(res, feats, qi[res.inliers], idx[ti[res.inliers]], kf)

    def _guided(
        self, res: PnPResult, feats: FrameFeatures, kf: Keyframe, idx: np.ndarray, qi: np.ndarray, ti: np.ndarray
    ) -> tuple[PnPResult, np.ndarray, np.ndarray]:
        """More matches for a tracked pose: the keyframe's 3D points projected with it, each matched
        by descriptor within `guided_radius_px` (x pyramid scale) of its projection, the pose
        refined on those (frontend.pnp.refine_inliers). Returns (result, frame indices, indices
        into `idx`), the guided ones when they give more inliers."""
        c = self.config
        size = (self.camera.width, self.camera.height)
        gq, gt, uv = match_projected(res.T_cam_ref, kf.features, idx, feats, self.K, size, c.guided_radius_px, c.max_hamming_bits)
        if len(gq) <= res.num_inliers:
            return res, qi, ti
        P, pix, scale = kf.features.points_cam_m[idx[gt]], feats.keypoints_px[gq], feats.level_scale[gq]
        use3 = self._use_depth(kf)
        res2 = refine_inliers(
            res.T_cam_ref, P, pix, self.K, scale, np.linalg.norm(uv - pix, axis=1) / scale < c.ransac_reprojection_px,
            reprojection_px=c.ransac_reprojection_px, refine_iterations=c.refine_iterations, huber_px=c.huber_px,
            min_inliers=c.min_inliers, points_cam_m=feats.points_cam_m[gq] if use3 else None,
            depth_noise=self.depth_noise if use3 else None,
            depth_max_median_sigma=c.depth_max_median_sigma, depth_max_pose_chi2=c.depth_max_pose_chi2,
        )
        if res2 is None or res2.num_inliers <= res.num_inliers:
            return res, qi, ti
        return res2, gq, gt

    def _symmetric(self, res: PnPResult, feats: FrameFeatures, q_in: np.ndarray, k_in: np.ndarray, kf: Keyframe) -> PnPResult:
        """Average the forward pose (keyframe 3D -> frame pixels) with the reverse refinement
        (frame 3D -> keyframe pixels) on the same inliers: both depth maps then contribute."""
        c = self.config
        ok = feats.has_depth[q_in]
        if ok.sum() < c.min_inliers:
            return res
        T_kf_cam_f = invert(res.T_cam_ref)
        use3 = self._use_depth(kf) and depth_agrees(
            T_kf_cam_f, feats.points_cam_m[q_in[ok]], kf.features.points_cam_m[k_in[ok]], self.depth_noise, c.depth_max_median_sigma
        )
        T_kf_cam_r, cov_r, err = refine_pose(
            T_kf_cam_f, feats.points_cam_m[q_in[ok]], kf.features.keypoints_px[k_in[ok]], self.K,
            kf.features.level_scale[k_in[ok]], c.refine_iterations, c.huber_px,
            kf.features.points_cam_m[k_in[ok]] if use3 else None, self.depth_noise if use3 else None,
        )
        if np.median(err) > c.ransac_reprojection_px:
            return res
        if pose_chi2(T_kf_cam_f, T_kf_cam_r, cov_r) > c.depth_max_pose_chi2:
            return replace(res, depth_refused=True)  # the frame's depth pulls the reverse pose away: depth of another instant
        d = invert(T_kf_cam_f) @ T_kf_cam_r
        half = se3.exp(0.5 * se3.log(d))
        T_cam_kf = invert(T_kf_cam_f @ half)
        return PnPResult(T_cam_kf, res.inliers, 0.5 * res.covariance, res.rms_px, res.depth_refused)

    def track(self, frame: RGBDFrame, feats: FrameFeatures, depth_trusted: bool = True) -> TrackResult:
        """Pose of `frame` in its keyframe. `depth_trusted` False (the input checks doubt this
        frame's depth: slam.input_checks.FrameCheck.depth_trusted) keeps its depth out of the 3D
        residuals (`depth_residual`), also as a keyframe: frames tracked against a keyframe made
        from it use pixels only (its keypoints are still lifted with that depth for PnP)."""
        c = self.config
        self._depth_trusted = depth_trusted
        cur = _Frame(frame.index, frame.stamp_s, feats, frame.depth_m, frame.rgb, np.eye(4), np.zeros(6), TrackMethod.INIT, self._depth_trusted)
        if self._kf is None:
            if feats.num_with_depth < c.min_inliers:
                return self._lost_result(frame)  # nothing to start a map from
            kf = self._make_keyframe(cur)
            self._last = cur
            self._lost = False
            return TrackResult(frame.index, frame.stamp_s, kf.kf_id, np.eye(4), TrackMethod.INIT, 0, (kf,), (), "first")
        last = self._last
        assert last is not None
        if self._lost:
            # lost frames stay lost until `restart`: the pipeline relocalises them with the loop
            # verification (the current keyframe is in its database too), which is much stricter
            # than frame-to-keyframe tracking from a stale pose (that settles on wrong poses)
            return self._lost_result(frame)
        new_kfs: list[Keyframe] = []
        edges: list[OdometryEdge] = []
        self._frames_since_kf += 1
        T_pred = self._prior()

        def tracked(r: PnPResult | None, T_prior: np.ndarray) -> bool:
            return r is not None and r.num_inliers >= c.min_inliers and not self._jumped(invert(r.T_cam_ref), T_prior)

        res = self._track_pnp(feats, T_pred)
        if tracked(res, T_pred) and res.num_inliers < c.check_inlier_fraction * self._kf_reference_inliers \
                and not self._plausible(frame, invert(res.T_cam_ref), "weak"):
            res = None  # a tenth of the keyframe's matches near the prediction: checked like a fallback (a kidnap)
        if not tracked(res, T_pred) and last.index != self._kf.frame_index and last.method == TrackMethod.PNP:
            # the previous frame tracked well: make it the keyframe and retry against it
            self.stats.promotions += 1
            T_kf_last = last.T_kf_cam.copy()
            kf, edge = self._switch_keyframe(last, "promoted")
            new_kfs.append(kf)
            edges.append(edge)
            T_pred = invert(T_kf_last) @ T_pred
            self._frames_since_kf = 1
            res = self._track_pnp(feats, T_pred)
            if tracked(res, T_pred) and not self._plausible(frame, invert(res.T_cam_ref), "promoted"):
                res = None  # a few matches near the prediction can fit a wrong pose (after a kidnap)
        if tracked(res, T_pred):
            return self._accept(cur, res, frame, new_kfs, edges)
        T = self._icp_fallback(frame, last.T_kf_cam, T_pred)
        if T is None:
            # lost; a keyframe promoted above stays (its pose and edge are sound)
            lost = self._lost_result(frame)
            return TrackResult(frame.index, frame.stamp_s, lost.kf_id, None, TrackMethod.LOST, 0, tuple(new_kfs), tuple(edges), "")
        cur.T_kf_cam = T
        cur.sigmas = np.array([c.icp_sigma_rot_rad] * 3 + [c.icp_sigma_trans_m] * 3)
        cur.method = TrackMethod.ICP
        return self._finish(cur, frame, 0, new_kfs, edges)

    def _icp_fallback(self, frame: RGBDFrame, T_kf_last: np.ndarray, T_kf_pred: np.ndarray) -> np.ndarray | None:
        """Depth ICP of the frame against the current keyframe, its pose kept only when it passes
        the plausibility checks (frontend/fallback_check.py); None: no believable pose."""
        if self.icp is None or self._kf_depth is None:  # (an earlier keyframe switched to by reuse keeps no depth)
            return None
        kf = self._kf
        assert kf is not None and self._kf_rgb is not None
        self.stats.icp_attempts += 1
        T = self.icp.register(kf.kf_id, self._kf_depth, frame.depth_m, T_kf_last, T_kf_pred)
        if T is None:
            self.stats.icp_failures += 1
            return None
        self.stats.icp_degenerate += int(self.icp.degenerate_directions > 0)
        if not self._plausible(frame, T, "icp"):
            self.icp.forget()  # its local map now holds the refused frame
            return None
        return T

    def _plausible(self, frame: RGBDFrame, T_kf_cam: np.ndarray, kind: str) -> bool:
        """The fallback checks (frontend/fallback_check.py) of a pose that a fallback gave the
        frame in the current keyframe: `kind` "icp" (depth ICP), "promoted" (PnP against the
        previous frame made keyframe) or "weak" (PnP against the keyframe with fewer inliers than
        `check_inlier_fraction` of its reference), also against the previous frame's depth (that
        frame may be the keyframe itself). Recorded in `fallback_checks`."""
        kf = self._kf
        assert kf is not None
        if self._kf_rgb is None or self._kf_depth is None:  # an earlier keyframe switched to by reuse: nothing to check against
            return True
        last = self._last
        previous = None if last is None else (last.depth_m, last.T_kf_cam)
        check = self.fallback_check.check(kf.kf_id, self._kf_rgb, self._kf_depth, frame.rgb, frame.depth_m, T_kf_cam, previous)
        self.fallback_checks.append((frame.index, kind, check))
        return check.passed

    def _accept(self, cur: _Frame, res: PnPResult, frame: RGBDFrame, new_kfs: list, edges: list) -> TrackResult:
        c = self.config
        cur.T_kf_cam = invert(res.T_cam_ref)
        cur.sigmas = sigmas_from_covariance(res.covariance, c.sigma_scale, c.min_sigma_rot_rad, c.min_sigma_trans_m)
        cur.method = TrackMethod.PNP
        self.stats.depth_refused += int(res.depth_refused)
        if self._kf_reference_inliers == 0:
            self._kf_reference_inliers = res.num_inliers
        return self._finish(cur, frame, res.num_inliers, new_kfs, edges)

    def _finish(self, cur: _Frame, frame: RGBDFrame, inliers: int, new_kfs: list, edges: list) -> TrackResult:
        """Keyframe decision for a tracked frame; it becomes the last frame."""
        last = self._last
        assert last is not None and self._kf is not None
        decision = self.selector.decide(
            cur.T_kf_cam, cur.method, inliers, self._kf_reference_inliers, self._frames_since_kf
        )
        make = decision.new_keyframe
        reason = decision.reason if make else ""
        self._T_kf_before_last = last.T_kf_cam  # the motion prior: velocity of the last two frames
        self._last = cur
        reuse_edge = None
        if make and self.reuse is not None and cur.method == TrackMethod.PNP and decision.reason in REUSE_REASONS:
            reuse_edge = self._reuse(cur)
            if reuse_edge is not None:
                make, reason = False, "reused"
        if make:
            kf, edge = self._switch_keyframe(cur, decision.reason)
            new_kfs.append(kf)
            edges.append(edge)
        return TrackResult(
            frame.index, frame.stamp_s, self._kf.kf_id, cur.T_kf_cam.copy(), cur.method, inliers,
            tuple(new_kfs), tuple(edges), reason, reuse_edge, cur.sigmas.copy(),
        )

    def _reuse(self, cur: _Frame) -> OdometryEdge | None:
        """Map reuse (frontend/reuse.py): switch to the first earlier keyframe that tracks the
        frame well and fits the graph; returns the edge from the keyframe left to it, or None."""
        c = self.config
        kc = self.selector.config
        left = self._kf
        assert left is not None
        need = max(kc.reuse_min_inliers, kc.reuse_min_inlier_fraction * self._kf_reference_inliers)
        for cand in self.reuse.candidates(left.kf_id, cur.T_kf_cam):
            kf = cand.keyframe
            idx = np.flatnonzero(kf.features.has_depth)
            self.stats.reuse_attempts += 1
            res = self._track_pnp(cur.features, cand.T_kf_cam_pred, kf, idx)
            if res is None or res.num_inliers < need:
                continue
            T_kf_cam = invert(res.T_cam_ref)
            if self._jumped(T_kf_cam, cand.T_kf_cam_pred):
                continue
            sigmas = sigmas_from_covariance(res.covariance, c.sigma_scale, c.min_sigma_rot_rad, c.min_sigma_trans_m)
            # the keyframe left -> the earlier one, through the frame: both legs' uncertainty
            edge = OdometryEdge(left.kf_id, kf.kf_id, cur.T_kf_cam @ invert(T_kf_cam), np.sqrt(cur.sigmas**2 + sigmas**2))
            if not self.reuse.accept(edge):
                continue
            T_new_old = T_kf_cam @ invert(cur.T_kf_cam)  # the keyframe left's frame -> the earlier one's
            self._kf = kf
            self._kf_depth = self._kf_rgb = None  # (the images of earlier keyframes are not kept)
            self._kf_points_idx = idx
            self._kf_reference_inliers = res.num_inliers
            self._frames_since_kf = 0
            cur.T_kf_cam = T_kf_cam
            cur.sigmas = sigmas
            if self._T_kf_before_last is not None:
                self._T_kf_before_last = T_new_old @ self._T_kf_before_last
            self.stats.reasons["reused"] = self.stats.reasons.get("reused", 0) + 1
            return edge
        return None
