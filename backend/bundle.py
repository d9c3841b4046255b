"""The final bundle adjustment over the pose graph (`PoseGraph.bundle_adjust`): ORB point tracks
as `P(t)` variables (Point3, world frame, m) with stereo and projection factors."""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import P, X
from scipy.stats import chi2

from slam.config import BundleConfig, DepthNoiseConfig
from slam.types import CameraIntrinsics, PointTracks

# baseline of the virtual stereo pair of the bundle adjustment's depth factors: any positive value
# gives the same information (its sigma scales with it); this keeps disparities in pixels, m
_VIRTUAL_BASELINE_M = 0.1


class BundleAdjustment:
    """The bundle-adjustment part of `backend.graph.PoseGraph` (its state lives there)."""

    def bundle_adjust(
        self, tracks: PointTracks, camera: CameraIntrinsics, config: BundleConfig, depth_registered: bool = True,
        depth_noise: DepthNoiseConfig = DepthNoiseConfig(),
    ) -> dict:
        """Add the world points of `tracks` (`P(t)`) with one factor per observation, then
        optimise the whole graph. An observation with depth is a `GenericStereoFactor3D` on a
        virtual stereo pair (right u = u - fx b / z, as ORB-SLAM2 treats RGB-D keypoints): its
        right-u sigma adds the disparity of the depth sigma (`depth_noise`) to the pixel sigma; depth not
        `depth_registered` to colour gets `unregistered_depth_sigma_scale` times the depth sigma.
        One without depth is a `GenericProjectionFactorCal3_S2`. Pixel sigmas grow with
        the keypoint's pyramid scale; every factor is Huber-robust. After each Levenberg-Marquardt
        pass, observations whose chi-square exceeds the `outlier_probability` quantile are
        dropped (and points left with fewer than two), `outlier_passes` times; then a last pass.
        The points stay in the graph, so a later update (a landmark merge) keeps the adjusted
        structure. Returns counts and the graph error before and after."""
        c = config
        known = np.isin(tracks.kf_id, np.array(sorted(self._kf_set), np.int64))
        baseline_m = _VIRTUAL_BASELINE_M
        K_mono = gtsam.Cal3_S2(camera.fx, camera.fy, 0.0, camera.cx, camera.cy)
        K_stereo = gtsam.Cal3_S2Stereo(camera.fx, camera.fy, 0.0, camera.cx, camera.cy, baseline_m)
        huber = gtsam.noiseModel.mEstimator.Huber.Create(c.huber_px)
        depth_scale = 1.0 if depth_registered else c.unregistered_depth_sigma_scale
        track_of, factors, sigmas, dofs = [], [], [], []
        for t, k, (u, v), scale, z in zip(
            tracks.track[known].tolist(), tracks.kf_id[known].tolist(), tracks.uv_px[known],
            tracks.level_scale[known].tolist(), tracks.depth_m[known].tolist(),
        ):
            sigma_px = c.pixel_sigma_px * scale
            if np.isfinite(z) and z > 0:
                sigma_z = depth_scale * depth_noise.sigma_m(z)
                sig = np.array([sigma_px, float(np.hypot(sigma_px, camera.fx * baseline_m * sigma_z / (z * z))), sigma_px])
                noise = gtsam.noiseModel.Robust.Create(huber, gtsam.noiseModel.Diagonal.Sigmas(sig))
                measured = gtsam.StereoPoint2(float(u), float(u - camera.fx * baseline_m / z), float(v))
                factors.append(gtsam.GenericStereoFactor3D(measured, noise, X(k), P(t), K_stereo))
            else:
                sig = np.array([sigma_px, sigma_px])
                noise = gtsam.noiseModel.Robust.Create(huber, gtsam.noiseModel.Isotropic.Sigma(2, sigma_px))
                factors.append(gtsam.GenericProjectionFactorCal3_S2(gtsam.Point2(float(u), float(v)), noise, X(k), P(t), K_mono))
            track_of.append(t)
            sigmas.append(sig)
            dofs.append(len(sig))
        if not factors:
            return {"points": 0, "stereo_factors": 0, "projection_factors": 0, "outliers": 0,
                    "graph_error_before": self.total_error(), "graph_error_after": self.total_error()}
        track_of = np.array(track_of, np.int64)
        dofs = np.array(dofs)
        gate = np.where(dofs == 3, chi2.ppf(c.outlier_probability, 3), chi2.ppf(c.outlier_probability, 2))
        keep = np.ones(len(factors), dtype=bool)
        error_before = self.total_error()
        estimate = gtsam.Values(self._estimate)
        for t in np.unique(track_of).tolist():
            estimate.insert(P(t), gtsam.Point3(*tracks.p_world_m[t]))
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(c.max_iterations)
        outliers = 0
        for _ in range(c.outlier_passes):
            trial = gtsam.NonlinearFactorGraph(self._graph)
            for i in np.flatnonzero(keep).tolist():
                trial.add(factors[i])
            estimate = gtsam.LevenbergMarquardtOptimizer(trial, estimate, params).optimize()
            for i in np.flatnonzero(keep).tolist():
                e = np.asarray(factors[i].unwhitenedError(estimate)) / sigmas[i]
                if float(e @ e) > gate[i]:
                    keep[i] = False
                    outliers += 1
            counts = np.bincount(track_of[keep], minlength=tracks.num_tracks)
            keep &= counts[track_of] >= 2
        graph = gtsam.NonlinearFactorGraph(self._graph)
        for i in np.flatnonzero(keep).tolist():
            graph.add(factors[i])
        points = np.unique(track_of[keep])
        for t in np.setdiff1d(np.unique(track_of), points).tolist():
            estimate.erase(P(t))  # a point left with no factor would make the system singular
        error_after = self._optimise_from(estimate, c.max_iterations, graph)  # commits only when it succeeds
        stereo = int(np.sum(keep & (dofs == 3)))
        return {"points": int(len(points)), "stereo_factors": stereo, "projection_factors": int(keep.sum()) - stereo,
                "outliers": outliers, "graph_error_before": error_before, "graph_error_after": error_after}
