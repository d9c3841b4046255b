"""Per-point class distributions from 2D boxes (thesis §4.3), anchored to keyframes, and their fusion.

For a keyframe, valid depth pixels (0 < depth <= max distance; every `stride`-th pixel) are
back-projected into the keyframe's camera frame and voxel-downsampled (one point per voxel, at
the mean of its pixels). Each point carries a distribution over the C classes plus background
(last entry), starting uniform. For every box whose area contains the point's projection, the
distribution is multiplied by the box's likelihood — its score for its class, the remaining
mass (1 - score) spread evenly over the other C labels (background included) — and
normalised. The score is clipped to `max_box_score` first, so that no label reaches
probability 0. Points in no box have their background entry raised by `background_boost` (the
thesis' 10 %; the default is 500 %) and are normalised. With 15 labels and the defaults, a
box (score clipped to 0.7) multiplies its class's odds against any other label by 33, and a
view that sees the point outside every box multiplies the background's by 6. So about two such
views undo one box that caught the point. A box of score 0.99 (factor 1386) takes four, and
with the thesis' 10 % about seventy-five. Depth beyond the maximum distance makes no point
at all.

Because every update is a multiplication, observations of the same voxel from several
keyframes are fused by multiplying their distributions (summing logs) and normalising, which
equals applying all the keyframes' updates in turn. `fuse` builds the world map from scratch
from (keyframe observations, poses); a run keeps it live (semantics/live_map.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from slam.se3 import transform_points
from slam.types import CameraIntrinsics, Detections


@dataclass(frozen=True)
class KeyframeObservation:
    """The labelled points one keyframe made, in that keyframe's camera frame."""

    kf_id: int
    points_cam: np.ndarray  # (M, 3) float64, m, OpenCV optical frame of the keyframe
    pixels_uv: np.ndarray  # (M, 2) float64, where each point projects, px (box coordinates)
    distributions: np.ndarray  # (M, C + 1) float64, rows sum to 1, background last

    def __len__(self) -> int:
        return len(self.points_cam)


def uniform(n_points: int, n_classes: int) -> np.ndarray:
    """(n_points, n_classes + 1) uniform distributions (the classes plus background)."""
    return np.full((n_points, n_classes + 1), 1.0 / (n_classes + 1))


def box_likelihood(class_id: int, score: float, n_labels: int) -> np.ndarray:
    """(n_labels,) the factor a box multiplies into a distribution: `score` for its class,
    (1 - score) / (n_labels - 1) for every other label (background included)."""
    lik = np.full(n_labels, (1.0 - score) / (n_labels - 1))
    lik[class_id] = score
    return lik


def backproject_voxels(
    depth_m: np.ndarray,
    camera: CameraIntrinsics,
    voxel_size_m: float,
    max_distance_m: float,
    stride_px: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Points (M, 3) m in the camera frame, one per occupied voxel (mean of its pixels' points),
    and their projections (M, 2) in box coordinates (pixel (u, v) covers [u, u+1) x [v, v+1);
    the camera model's integer coordinates are pixel centres). Only 0 < depth <= max_distance_m."""
    d = np.asarray(depth_m, dtype=np.float64)[::stride_px, ::stride_px]
    vv, uu = np.nonzero((d > 0) & (d <= max_distance_m) & np.isfinite(d))
    if uu.size == 0:
        return np.zeros((0, 3)), np.zeros((0, 2))
    z = d[vv, uu]
    u = uu * stride_px
    v = vv * stride_px
    pts = np.stack([(u - camera.cx) * z / camera.fx, (v - camera.cy) * z / camera.fy, z], axis=1)
    pts = voxel_means(pts, voxel_size_m)[0]
    uv = np.stack(
        [camera.fx * pts[:, 0] / pts[:, 2] + camera.cx + 0.5, camera.fy * pts[:, 1] / pts[:, 2] + camera.cy + 0.5],
        axis=1,
    )
    return pts, uv


def voxel_keys(points: np.ndarray, voxel_size_m: float) -> np.ndarray:
    """(N,) int64 key of the voxel of each point (21 bits per axis, +-2^20 voxels)."""
    k = np.floor(points / voxel_size_m).astype(np.int64) + (1 << 20)
    if k.size and (k.min() < 0 or k.max() >= (1 << 21)):
        raise ValueError("points too far from the origin for this voxel size")
    return (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]


def voxel_means(points: np.ndarray, voxel_size_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean point of each occupied voxel (V, 3), ordered by voxel key, and for every input
    point the index of its voxel (N,)."""
    _, inverse, counts = np.unique(voxel_keys(points, voxel_size_m), return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    return group_sum(inverse, points, len(counts)) / counts[:, None], inverse


def group_sum(inverse: np.ndarray, values: np.ndarray, n_groups: int) -> np.ndarray:
    """(n_groups, D) sums of the rows of `values` (N, D) by group index `inverse` (N,)."""
    return np.stack(
        [np.bincount(inverse, weights=values[:, j], minlength=n_groups) for j in range(values.shape[1])], axis=1
    )


def update_distributions(
    distributions: np.ndarray,
    pixels_uv: np.ndarray,
    detections: Detections,
    background_boost: float,
    max_box_score: float = 0.99,
) -> np.ndarray:
    """One frame's update of (M, C + 1) distributions at projections (M, 2) (box coordinates):
    each box multiplies its likelihood into the points it contains, the points no box contains
    get background * (1 + background_boost); rows are normalised. Returns a new array."""
    n_labels = distributions.shape[1]
    u, v = pixels_uv[:, 0], pixels_uv[:, 1]
    updates = []
    for box, score, cls in zip(detections.boxes_xyxy, detections.scores, detections.class_ids):
        if not 0 <= int(cls) < n_labels - 1:
            raise ValueError(f"class id {int(cls)} outside the {n_labels - 1} classes")
        updates.append(((u >= box[0]) & (u < box[2]) & (v >= box[1]) & (v < box[3]), int(cls), float(score)))
    return _apply_likelihoods(distributions, updates, background_boost, max_box_score)


def _apply_likelihoods(
    distributions: np.ndarray, updates: Sequence[tuple[np.ndarray, int, float]], background_boost: float, max_box_score: float
) -> np.ndarray:
    """(M, C + 1) distributions with each update (points: a boolean mask or indices, class id,
    score) multiplying its class likelihood into its points in turn, the points no update
    touched getting background * (1 + background_boost); rows normalised. A new array."""
    p = np.array(distributions, dtype=np.float64, copy=True)
    n_labels = p.shape[1]
    in_any = np.zeros(len(p), dtype=bool)
    for points, cls, score in updates:
        touched = np.zeros(len(p), dtype=bool)
        touched[points] = True
        if not touched.any():
            continue
        s = min(max(score, 0.0), float(max_box_score))
        p[touched] *= box_likelihood(cls, s, n_labels)
        p[touched] /= p[touched].sum(axis=1, keepdims=True)
        in_any |= touched
    p[~in_any, -1] *= 1.0 + background_boost
    p[~in_any] /= p[~in_any].sum(axis=1, keepdims=True)
    return p


def label_keyframe(
    kf_id: int,
    depth_m: np.ndarray,
    camera: CameraIntrinsics,
    detections: Detections,
    n_classes: int,
    *,
    voxel_size_m: float,
    max_distance_m: float,
    background_boost: float,
    stride_px: int = 1,
    max_box_score: float = 0.99,
) -> KeyframeObservation:
    """A keyframe's labelled points: back-projected, voxelised, uniform, updated by `detections`."""
    pts, uv = backproject_voxels(depth_m, camera, voxel_size_m, max_distance_m, stride_px)
    dist = update_distributions(uniform(len(pts), n_classes), uv, detections, background_boost, max_box_score)
    return KeyframeObservation(int(kf_id), pts, uv, dist)


def relabel_by_objects(
    observation: KeyframeObservation,
    objects: Sequence,
    background_boost: float,
    max_box_score: float = 0.99,
) -> KeyframeObservation:
    """The keyframe's distributions made again with each box's likelihood on its object's points
    only (`semantics.labels.mode: objects`): `objects` are the keyframe's object observations
    (semantics.landmarks.segment_objects of this observation: the depth-consistent cluster of
    each box's points, `point_index` into its points), each multiplying its class likelihood (its
    box's score) into its own points; every other point, in a box or not, gets the background
    boost. A box's wall and floor pixels so count as background instead of as its class (the
    box-level rule of §4.3 labels them all)."""
    n_labels = observation.distributions.shape[1]
    updates = [(obj.point_index, int(obj.class_id), float(obj.score)) for obj in objects]
    p = _apply_likelihoods(uniform(len(observation), n_labels - 1), updates, background_boost, max_box_score)
    return KeyframeObservation(observation.kf_id, observation.points_cam, observation.pixels_uv, p)


def label_keyframe_with_config(kf_id, depth_m, camera, detections, config) -> KeyframeObservation:
    """`label_keyframe` with the numbers of a SemanticsConfig."""
    return label_keyframe(
        kf_id, depth_m, camera, detections, len(config.classes),
        voxel_size_m=config.labels.voxel_size_m, max_distance_m=config.labels.max_distance_m,
        background_boost=config.labels.background_boost, stride_px=config.labels.pixel_stride,
        max_box_score=config.labels.max_box_score,
    )


def fuse(
    keyframe_observations: Mapping[int, KeyframeObservation] | list[KeyframeObservation],
    poses: Mapping[int, np.ndarray],
    voxel_size_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The semantic map in the world frame, fused from scratch: points (V, 3) m, one per voxel of
    `voxel_size_m` (mean of the keyframe points in it), ordered by voxel key, and distributions
    (V, C + 1), the normalised product of the keyframes' distributions in that voxel.
    `poses[kf_id]` is T_world_cam of each keyframe. A run keeps this map live instead
    (semantics/live_map.py), re-fusing only the keyframes an optimisation moved."""
    obs_list = list(keyframe_observations.values()) if isinstance(keyframe_observations, Mapping) else list(keyframe_observations)
    obs_list = [o for o in obs_list if len(o)]
    if not obs_list:
        return np.zeros((0, 3)), np.zeros((0, 0))
    missing = [o.kf_id for o in obs_list if o.kf_id not in poses]
    if missing:
        raise ValueError(f"no pose for keyframe(s) {missing[:5]}")
    pts = np.concatenate([transform_points(np.asarray(poses[o.kf_id], np.float64), o.points_cam) for o in obs_list])
    logp = np.concatenate([np.log(o.distributions) for o in obs_list])
    centres, inverse = voxel_means(pts, voxel_size_m)
    sums = group_sum(inverse, logp, len(centres))
    sums -= sums.max(axis=1, keepdims=True)
    dist = np.exp(sums)
    dist /= dist.sum(axis=1, keepdims=True)
    return centres, dist
