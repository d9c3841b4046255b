"""Covisibility edges: PnP of each new keyframe against a few earlier, non-consecutive keyframes it
still overlaps, giving extra relative-pose constraints for the pose graph (a local loop closure).

The odometry chains keyframe n-1 -> n; an edge n-k -> n (k >= 2) measured directly from keyframe
n-k's 3D points and keyframe n's keypoints stops the chain's errors from adding up over short
spans. Each candidate is seeded and gated by the graph's current relative pose, so it is a local
refinement, not a place-recognition guess: a PnP that lands far from that pose is dropped.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from slam.config import CovisibilityConfig
from slam.types import CameraIntrinsics, OdometryEdge

from frontend.features import match_descriptors
from frontend.odometry import Keyframe
from frontend.pnp import project, refine_pose, sigmas_from_covariance, solve_pnp
from slam import se3
from slam.se3 import invert, rotation_angle_rad


def keyframe_edge(
    ref: Keyframe, cam: Keyframe, T_ref_cam_guess: np.ndarray, config: CovisibilityConfig, K: np.ndarray
) -> tuple[OdometryEdge | None, str]:
    """The edge ref -> cam (`T_from_to` = cam's pose in ref's frame) from PnP of `cam`'s keypoints
    against `ref`'s 3D points, averaged with the reverse refinement (cam's 3D points, ref's
    keypoints); (None, reason) when too few inliers or the pose disagrees with the guess."""
    c = config
    rf, cf = ref.features, cam.features
    idx = np.flatnonzero(rf.has_depth)
    if len(idx) < c.min_inliers or len(cf) < c.min_inliers:
        return None, "points"
    qi, ti = match_descriptors(cf.descriptors, rf.descriptors[idx], c.match_ratio, c.max_hamming_bits)
    if len(qi) < c.min_inliers:
        return None, "matches"
    pts = rf.points_cam_m[idx[ti]]
    pix = cf.keypoints_px[qi]
    T_cam_ref_guess = invert(T_ref_cam_guess)
    uv, z = project(T_cam_ref_guess, pts, K)
    gate = (np.linalg.norm(uv - pix, axis=1) < c.prior_gate_px) & (z > 0)
    if gate.sum() < c.min_inliers:
        return None, "matches"
    qi, ti, pts, pix = qi[gate], ti[gate], pts[gate], pix[gate]
    res = solve_pnp(
        pts, pix, K,
        level_scale=cf.level_scale[qi],
        reprojection_px=c.ransac_reprojection_px,
        iterations=c.ransac_iterations,
        confidence=0.99,
        refine_iterations=c.refine_iterations,
        huber_px=c.huber_px,
        min_inliers=c.min_inliers,
        T_guess=T_cam_ref_guess,
    )
    if res is None or res.num_inliers < c.min_inliers:
        return None, "inliers"
    T_ref_cam = invert(res.T_cam_ref)
    # reverse refinement on the same inliers: cam's 3D points into ref's keypoints
    q_in, k_in = qi[res.inliers], idx[ti[res.inliers]]
    ok = cf.has_depth[q_in]
    if ok.sum() >= c.min_inliers:
        T_ref_cam_r, _, err = refine_pose(
            T_ref_cam, cf.points_cam_m[q_in[ok]], rf.keypoints_px[k_in[ok]], K,
            rf.level_scale[k_in[ok]], c.refine_iterations, c.huber_px,
        )
        if np.median(err) <= c.ransac_reprojection_px:
            T_ref_cam = T_ref_cam @ se3.exp(0.5 * se3.log(invert(T_ref_cam) @ T_ref_cam_r))
    corr = invert(T_ref_cam_guess) @ T_ref_cam
    if np.linalg.norm(corr[:3, 3]) > c.max_correction_m or np.degrees(rotation_angle_rad(corr)) > c.max_correction_deg:
        return None, "correction"
    sigmas = sigmas_from_covariance(0.5 * res.covariance, c.sigma_scale, c.min_sigma_rot_rad, c.min_sigma_trans_m)
    return OdometryEdge(ref.kf_id, cam.kf_id, T_ref_cam, sigmas), "ok"


class CovisibilityEdges:
    """Keeps the last `window_keyframes` + 1 keyframes; `process(kf, poses)` returns the edges
    from those of them (except the immediate predecessor, which the odometry already joins) that
    overlap `kf`, newest first, stopping at the first one that does not. `poses` maps keyframe id -> current T_world_cam (4x4, m), at least for the
    keyframes kept and `kf`."""

    def __init__(self, config: CovisibilityConfig, camera: CameraIntrinsics) -> None:
        self.config = config
        self.K = camera.K
        self._recent: list[Keyframe] = []
        self.attempts = 0
        self.failures: dict[str, int] = {}

    @property
    def recent_kf_ids(self) -> list[int]:
        """Ids of the earlier keyframes the next `process` call tries (its `poses` need these and the new one's)."""
        return [k.kf_id for k in self._recent]

    def process(self, kf: Keyframe, poses: Mapping[int, np.ndarray]) -> list[OdometryEdge]:
        c = self.config
        out: list[OdometryEdge] = []
        if c.enabled:
            # newest first (the newest kept one is kf's odometry predecessor, already joined);
            # older keyframes overlap less, so the search stops at the first without enough matches
            for ref in reversed(self._recent[:-1]):
                if ref.kf_id not in poses or kf.kf_id not in poses:
                    continue
                self.attempts += 1
                T_guess = invert(poses[ref.kf_id]) @ poses[kf.kf_id]
                edge, reason = keyframe_edge(ref, kf, T_guess, c, self.K)
                if edge is None:
                    self.failures[reason] = self.failures.get(reason, 0) + 1
                    if reason in ("points", "matches"):
                        break
                else:
                    out.append(edge)
        self._recent.append(kf)
        if len(self._recent) > c.window_keyframes + 1:
            self._recent.pop(0)
        return out
