"""Dense refinement of relative poses: every pixel with depth, not only ORB keypoints.

Open3D's RGB-D odometry (`open3d.pipelines.odometry.compute_rgbd_odometry`, the hybrid
photometric + depth term, coarse-to-fine on an image pyramid) aligns a new keyframe with each of
its recent predecessors, started from the sparse (PnP) estimate; with `refine_frames` every
tracked frame is aligned with its keyframe too, by the direct alignment of frontend/direct.py
(`frame_method: direct`, the default) or by Open3D's (`open3d`). A result is believed only when it agrees with the sparse estimate (its
correction stays within the estimate's own sigmas where it has them, else under
`max_correction_m` / `max_correction_deg`: frontend/alignment_gate.py) and enough pixels found a
correspondence (`min_correspondence_fraction`); the pipeline then uses it instead of the sparse
relative pose (slam/pipeline/steps.py). Depth not registered to the colour camera (7-Scenes) is
first resampled onto the colour camera's pixel grid (zero baseline, as `frontend.features.lift_to_3d`).
With `refine_loops` a verified loop's two keyframes are aligned too, from the loop's PnP pose
(`refine_loop`, `refined_loop`; the loop closer calls it before the graph's gate).

Images are kept at `scale` of the source resolution: as Open3D images for a window of the last
`neighbours` keyframes only; for the loops (`refine_loops`) every keyframe's grey and depth as
PNG (about 0.09 MB each at 320x240), the one part that grows with the map.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, replace
from typing import Callable

import cv2
import numpy as np

from frontend.alignment_gate import correction_believed
from frontend.depth_images import depth_on_colour_grid, downsample_depth
from frontend.direct import DirectAligner, DirectReference
from slam.config import DenseConfig, DepthNoiseConfig
from slam.se3 import invert, rotation_angle_rad
from slam.types import CameraIntrinsics, LoopConstraint, OdometryEdge


@dataclass
class _Remembered:
    """A frame kept for alignment, and what the alignments made of it (each once, when needed)."""

    rgb: np.ndarray
    depth_m: np.ndarray
    scaled: tuple[np.ndarray, np.ndarray] | None = None  # colour and depth at `scale`
    image: object = None  # Open3D RGB-D image
    pyramid: list | None = None  # the direct aligner's levels


@dataclass(frozen=True)
class DenseResult:
    """One dense alignment: `T_target_source` (4x4, m) when `ok`, the correction it makes to the
    guess (m, deg), the fraction of the source's pixels with a correspondence, the 6 sigmas
    (rad x3, m x3) for the pose graph and why it was refused when not `ok`."""

    ok: bool
    T_target_source: np.ndarray
    correction_m: float
    correction_deg: float
    correspondence_fraction: float
    sigmas: np.ndarray
    reason: str = ""


class DenseAligner:
    """Dense relative poses of keyframes and frames (see the module docstring)."""

    def __init__(
        self, config: DenseConfig, colour: CameraIntrinsics, depth_camera: CameraIntrinsics | None = None,
        depth_noise: DepthNoiseConfig | None = None,
    ) -> None:
        import open3d as o3d

        self.o3d = o3d
        self.config = config
        self.colour = colour
        self.depth_camera = depth_camera or colour
        self.camera = colour.scaled(config.scale)
        c = self.camera
        self._intrinsic = o3d.camera.PinholeCameraIntrinsic(c.width, c.height, c.fx, c.fy, c.cx, c.cy)
        options = lambda iterations: o3d.pipelines.odometry.OdometryOption(  # noqa: E731
            iteration_number_per_pyramid_level=o3d.utility.IntVector(iterations),
            depth_diff_max=config.depth_diff_max_m, depth_min=config.min_depth_m, depth_max=config.max_depth_m,
        )
        self._option = options(config.iterations_per_level)
        self._frame_option = options(config.frame_iterations_per_level)
        self._jacobian = o3d.pipelines.odometry.RGBDOdometryJacobianFromHybridTerm()
        self._colour_jacobian = o3d.pipelines.odometry.RGBDOdometryJacobianFromColorTerm()
        self._keyframes: OrderedDict[int, object] = OrderedDict()  # kf_id -> RGBD image, the last `neighbours`
        self._references: OrderedDict[int, DirectReference] = OrderedDict()  # kf_id -> its direct points (frame_method direct)
        self._recent: OrderedDict[int, _Remembered] = OrderedDict()  # frame index -> the frame, the last two
        direct = config.refine_frames and config.frame_method == "direct"
        self._direct = DirectAligner(config, self.camera, depth_noise or DepthNoiseConfig()) if direct else None
        # kf_id -> PNG bytes of grey and depth (mm) at `scale` of every keyframe aligned, for its loops (refine_loops)
        self._loop_images: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.stats = {"keyframe_pairs": 0, "keyframe_pairs_used": 0, "frames": 0, "frames_used": 0, "loops": 0, "loops_used": 0, "refused": {}}

    def _scaled(self, rgb: np.ndarray, depth_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Colour and depth (m, on the colour grid) at `scale`."""
        c = self.camera
        if self.config.scale != 1.0:
            rgb = cv2.resize(rgb, (c.width, c.height), interpolation=cv2.INTER_AREA)
        return rgb, self.scaled_depth(depth_m)

    def image(self, rgb: np.ndarray, depth_m: np.ndarray):
        """The Open3D RGB-D image of a frame at `scale` (grey intensity, depth in m on the colour grid)."""
        return self._image(*self._scaled(rgb, depth_m))

    def _image(self, rgb: np.ndarray, depth: np.ndarray):
        """The Open3D RGB-D image of colour (or grey) and depth already at `scale`."""
        o3d = self.o3d
        return o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(np.ascontiguousarray(rgb)), o3d.geometry.Image(np.ascontiguousarray(depth, np.float32)),
            depth_scale=1.0, depth_trunc=self.config.max_depth_m, convert_rgb_to_intensity=True,
        )

    def align(
        self, source, target, T_target_source_guess: np.ndarray, frame: bool = False, loop: bool = False,
        guess_sigmas: np.ndarray | None = None, colour_only: bool = False,
    ) -> DenseResult:
        """Dense alignment of RGB-D image `source` to `target` from the guess, with the keyframe
        (or, `frame`, the frame) iterations; gated (module docstring; `guess_sigmas`: the
        guess's own, frontend/alignment_gate.py). `loop`: a loop's two keyframes, gated by
        `loop_max_correction_m` / `_deg` and always checked for convergence."""
        c = self.config
        max_m, max_deg = (c.loop_max_correction_m, c.loop_max_correction_deg) if loop else (c.max_correction_m, c.max_correction_deg)
        guess = np.asarray(T_target_source_guess, np.float64)
        ok, T, info = self._odometry(source, target, guess, self._frame_option if frame else self._option, colour_only)
        T, info = np.asarray(T), np.asarray(info)
        correction = invert(guess) @ T
        corr_m, corr_deg = float(np.linalg.norm(correction[:3, 3])), float(np.degrees(rotation_angle_rad(correction)))
        fraction = float(info[5, 5]) / float(self.camera.width * self.camera.height) if ok else 0.0
        reason = ""
        if not ok:
            reason = "open3d"
        elif fraction < c.min_correspondence_fraction:
            reason = "correspondences"
        elif not correction_believed(correction, max_m, max_deg, c, None if loop else guess_sigmas):
            reason = "correction"
        elif not frame and (c.convergence_check or loop) and not self._converged(source, target, T, colour_only):
            reason = "not converged"
        sigmas = self._sigmas(info) if not reason else np.zeros(6)
        if reason:
            self.stats["refused"][reason] = self.stats["refused"].get(reason, 0) + 1
        return DenseResult(not reason, T if not reason else guess, corr_m, corr_deg, fraction, sigmas, reason)

    def _odometry(self, source, target, guess: np.ndarray, option, colour_only: bool = False):
        """Open3D's RGB-D odometry on one thread: its sums over pixels are OpenMP reductions whose
        rounding depends on the thread count, so with the machine's threads a run on 2 cores and
        one in a 1-CPU Ray task (OMP_NUM_THREADS=1) gave other trajectories. (success, T, info)."""
        threads = self.o3d.utility.get_max_threads()
        self.o3d.utility.set_max_threads(1)
        try:
            jacobian = self._colour_jacobian if colour_only else self._jacobian
            return self.o3d.pipelines.odometry.compute_rgbd_odometry(source, target, self._intrinsic, guess, jacobian, option)
        finally:
            self.o3d.utility.set_max_threads(threads)

    def _converged(self, source, target, T_target_source: np.ndarray, colour_only: bool = False) -> bool:
        """Whether a keyframe alignment had converged: one more pass from its result (the frame
        iterations: `frame_iterations_per_level`) moves it by at most `max_final_step_m` and
        `max_final_step_deg` (an alignment stopped short of a far optimum still moves)."""
        c = self.config
        ok, T, _ = self._odometry(source, target, T_target_source, self._frame_option, colour_only)
        if not ok:
            return False
        step = invert(T_target_source) @ np.asarray(T)
        return bool(np.linalg.norm(step[:3, 3]) <= c.max_final_step_m and np.degrees(rotation_angle_rad(step)) <= c.max_final_step_deg)

    def _sigmas(self, info: np.ndarray) -> np.ndarray:
        """Pose-graph sigmas (rad x3, m x3) from Open3D's information matrix (point-to-point,
        unit weights, rotation first as GTSAM's Pose3): sqrt(diag(info^-1)) x `point_sigma_m`,
        floored at `min_sigma_rot_rad` / `min_sigma_trans_m`."""
        c = self.config
        try:
            s = np.sqrt(np.clip(np.diag(np.linalg.inv(info)), 0.0, None)) * c.point_sigma_m
        except np.linalg.LinAlgError:
            s = np.zeros(6)
        return np.maximum(s, np.array([c.min_sigma_rot_rad] * 3 + [c.min_sigma_trans_m] * 3))

    # --- the pipeline's use --------------------------------------------------------------------

    def remember_frame(self, frame_index: int, rgb: np.ndarray, depth_m: np.ndarray) -> None:
        """Keep the frame just tracked (a keyframe is this frame or the one before); its scaled
        images, RGB-D image and pyramid are made only when an alignment needs them, once
        (`frame_image`, `_frame_pyramid`)."""
        self._recent[int(frame_index)] = _Remembered(rgb, depth_m)
        while len(self._recent) > 2:
            self._recent.popitem(last=False)

    def _frame_scaled(self, entry: _Remembered) -> tuple[np.ndarray, np.ndarray]:
        if entry.scaled is None:
            entry.scaled = self._scaled(entry.rgb, entry.depth_m)
        return entry.scaled

    def frame_image(self, frame_index: int):
        """The RGB-D image of a remembered frame (None: not among the last two)."""
        entry = self._recent.get(int(frame_index))
        if entry is None:
            return None
        if entry.image is None:
            entry.image = self._image(*self._frame_scaled(entry))
        return entry.image

    def _frame_pyramid(self, entry: _Remembered) -> list:
        """The direct aligner's pyramid of a remembered frame (grey as Open3D's intensity)."""
        if entry.pyramid is None:
            entry.pyramid = self._pyramid(*self._frame_scaled(entry))
        return entry.pyramid

    def _pyramid(self, rgb: np.ndarray, depth: np.ndarray) -> list:
        """The direct aligner's pyramid of colour and depth at `scale` (grey as Open3D's intensity)."""
        grey = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY) if rgb.ndim == 3 else rgb
        return self._direct.pyramid(grey, depth)

    def keyframe_edges(
        self, kf_id: int, frame_index: int, guesses: dict[int, np.ndarray], sigmas: np.ndarray | None = None
    ) -> dict[int, DenseResult]:
        """Align keyframe `kf_id` (made from frame `frame_index`, remembered) with every kept
        earlier keyframe that `guesses` gives a `T_earlier_new` guess for; then keep it. Returns
        the results by earlier keyframe id (refused ones included). `sigmas`: of the keyframe's
        odometry edge (the guesses' uncertainty, at least)."""
        img = self.frame_image(frame_index)
        if img is None:
            return {}
        out = {}
        for k, guess in guesses.items():
            target = self._keyframes.get(int(k))
            if target is None:
                continue
            r = self.align(img, target, guess, guess_sigmas=sigmas)
            self.stats["keyframe_pairs"] += 1
            self.stats["keyframe_pairs_used"] += int(r.ok)
            out[int(k)] = r
        entry = self._recent[int(frame_index)]
        self._keep(kf_id, img, self._frame_scaled(entry), lambda: self._frame_pyramid(entry))
        return out

    def _keep(self, kf_id: int, img, scaled: tuple[np.ndarray, np.ndarray], pyramid: Callable[[], list]) -> None:
        """Keep keyframe `kf_id` (RGB-D image `img`; `scaled`: its colour and depth at `scale`;
        `pyramid`: makes its direct pyramid) as a neighbour while among the newest `neighbours`
        by id, with its direct reference, and for loop refinement."""
        k = int(kf_id)
        self._keyframes[k] = img
        for key in sorted(self._keyframes):  # oldest first, as they were made (a restored one may be older)
            self._keyframes.move_to_end(key)
        while len(self._keyframes) > max(1, self.config.neighbours):
            self._keyframes.popitem(last=False)
        if self._direct is not None and k in self._keyframes:
            self._references[k] = self._direct.reference(pyramid())
            for key in [key for key in self._references if key not in self._keyframes]:
                del self._references[key]
        if self.config.refine_loops:
            self._loop_images[k] = _png_pair(*scaled)

    def refine_loop(self, query_kf: int, match_kf: int, T_match_query: np.ndarray) -> DenseResult | None:
        """A verified loop's pose of keyframe `query_kf` in `match_kf`'s frame, aligned densely
        from its PnP estimate (`refine_loops`; gated as `align`'s `loop`). None: a keyframe's
        images are not kept (its depth was doubted, or it comes from a saved map)."""
        query, match = self._loop_images.get(int(query_kf)), self._loop_images.get(int(match_kf))
        if query is None or match is None:
            return None
        r = self.align(self._image(*_unpng_pair(*query)), self._image(*_unpng_pair(*match)), T_match_query, loop=True)
        self.stats["loops"] += 1
        self.stats["loops_used"] += int(r.ok)
        return r

    def forget(self, kf_ids) -> None:
        """Keyframes whose depth is no longer believed (slam/pipeline/doubt.py): never aligned
        again, neither with new keyframes and frames nor in loops."""
        for k in kf_ids:
            for kept in (self._keyframes, self._references, self._loop_images):
                kept.pop(int(k), None)

    def scaled_depth(self, depth_m: np.ndarray) -> np.ndarray:
        """A depth image (m) on the colour grid at `scale`, as the alignments use it."""
        c = self.camera
        depth = depth_on_colour_grid(np.asarray(depth_m, np.float32), self.depth_camera, self.colour)
        return downsample_depth(depth, c.width, c.height, self.config.max_depth_spread_m) if self.config.scale != 1.0 else depth

    def scaled_frame(self, frame_index: int) -> tuple[np.ndarray, np.ndarray] | None:
        """A remembered frame's colour and depth at `scale` (None: not among the last two)."""
        entry = self._recent.get(int(frame_index))
        return None if entry is None else self._frame_scaled(entry)

    def kept_image(self, kf_id: int):
        """The RGB-D image of a keyframe still aligned with (a neighbour, or its loop images);
        None when forgotten or never kept."""
        img = self._keyframes.get(int(kf_id))
        if img is None and int(kf_id) in self._loop_images:
            img = self._image(*_unpng_pair(*self._loop_images[int(kf_id)]))
        return img

    def scaled_image(self, rgb: np.ndarray, depth: np.ndarray) -> object:
        """The RGB-D image of colour and depth already at `scale` (kept nowhere)."""
        return self._image(rgb, depth)

    def restore(self, kf_id: int, rgb: np.ndarray, depth: np.ndarray) -> object:
        """A forgotten keyframe back with colour and depth at `scale` (its depth re-paired,
        slam/pipeline/doubt.py): a neighbour again when among the newest, aligned in loops.
        Returns its RGB-D image."""
        img = self._image(rgb, depth)
        self._keep(kf_id, img, (rgb, depth), lambda: self._pyramid(rgb, depth))
        return img

    def neighbour_ids(self) -> list[int]:
        """The keyframes kept for alignment, oldest first."""
        return list(self._keyframes)

    def refine_frame(
        self, kf_id: int, frame_index: int, T_kf_cam: np.ndarray, sigmas: np.ndarray | None = None
    ) -> DenseResult | None:
        """A remembered frame's pose in its keyframe, refined densely by `frame_method` (None:
        the keyframe or the frame not kept); `sigmas`: the tracked pose's."""
        entry = self._recent.get(int(frame_index))
        if entry is None or int(kf_id) not in self._keyframes:
            return None
        if self._direct is not None:
            r = self._refine_direct(self._references[int(kf_id)], entry, T_kf_cam, sigmas)
        else:
            r = self.align(self.frame_image(frame_index), self._keyframes[int(kf_id)], T_kf_cam, frame=True, guess_sigmas=sigmas)
        self.stats["frames"] += 1
        self.stats["frames_used"] += int(r.ok)
        return r

    def _refine_direct(
        self, reference: DirectReference, entry: _Remembered, T_kf_cam: np.ndarray, sigmas: np.ndarray | None
    ) -> DenseResult:
        d = self._direct.align(reference, self._frame_pyramid(entry), T_kf_cam, sigmas)
        if d.reason:
            self.stats["refused"][d.reason] = self.stats["refused"].get(d.reason, 0) + 1
        return DenseResult(d.ok, d.T_kf_cam, d.correction_m, d.correction_deg, d.used_fraction, np.zeros(6), d.reason)


def _png_pair(rgb: np.ndarray, depth_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A keyframe's images kept for its loops: grey (uint8) and depth (uint16 mm, 0 = none), each
    as PNG bytes (fastest level: about 40 % of the raw size, 5 ms to write, 2 ms to read)."""
    grey = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
    depth_mm = np.round(np.clip(np.nan_to_num(depth_m) * 1000.0, 0, 65535)).astype(np.uint16)
    level = [cv2.IMWRITE_PNG_COMPRESSION, 1]
    return cv2.imencode(".png", grey, level)[1], cv2.imencode(".png", depth_mm, level)[1]


def _unpng_pair(grey_png: np.ndarray, depth_png: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Grey (uint8) and depth (m, float32) from `_png_pair`'s bytes."""
    depth_mm = cv2.imdecode(depth_png, cv2.IMREAD_UNCHANGED)
    return cv2.imdecode(grey_png, cv2.IMREAD_UNCHANGED), depth_mm.astype(np.float32) / 1000.0


def dense_edge(from_kf: int, to_kf: int, result: DenseResult, sigma_scale: float = 1.0) -> OdometryEdge:
    """The pose-graph edge of a believed alignment (source `to_kf`, target `from_kf`), its sigmas
    times `sigma_scale`."""
    return OdometryEdge(int(from_kf), int(to_kf), result.T_target_source.copy(), sigma_scale * result.sigmas)


def refined_loop(aligner: DenseAligner, constraint: LoopConstraint) -> tuple[LoopConstraint, OdometryEdge | None]:
    """A verified loop, aligned densely (`DenseAligner.refine_loop`): the constraint the graph's
    gate decides on (the aligned pose where the alignment is believed, the PnP covariance kept)
    and the dense edge to add once the loop is accepted (match -> query, the alignment's sigmas x
    `loop_sigma_scale`; None when not believed)."""
    r = aligner.refine_loop(constraint.query_kf, constraint.match_kf, constraint.T_match_query)
    if r is None or not r.ok:
        return constraint, None
    edge = dense_edge(constraint.match_kf, constraint.query_kf, r, aligner.config.loop_sigma_scale)
    return replace(constraint, T_match_query=r.T_target_source.copy()), edge
