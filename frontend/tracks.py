"""Point tracks across keyframes for the final bundle adjustment (backend/graph.py).

Every keyframe pair joined in the pose graph (odometry, covisibility and loop edges) is matched
again by descriptor, and a match is kept when it agrees with the graph's relative pose of the
two keyframes: the 3D point of whichever keypoint has depth reprojects onto the other keypoint
within `gate_px` (times the keypoint's pyramid scale), both ways where both have depth. The
kept matches join keypoints into tracks (connected components of the (keyframe, keypoint) match graph); a track
that reaches two keypoints of one keyframe is ambiguous and dropped. A track needs depth in at
least one of its observations, which seeds its world point.
"""

from __future__ import annotations

from typing import Iterable, Mapping

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from slam.config import BundleConfig
from slam.types import CameraIntrinsics, PointTracks

from frontend.features import match_descriptors
from frontend.odometry import Keyframe
from frontend.pnp import project
from slam.se3 import invert


def _into_other(f, T_other_this: np.ndarray, camera: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every keypoint's 3D point projected into the other keyframe: (pixels (N,2), depth (N,)
    there, NaN-free), and the indices of the keypoints that may have a partner there: those
    with depth landing in front of it and inside its image, and those without depth."""
    uv, z = project(T_other_this, np.nan_to_num(f.points_cam_m), camera.K)
    inside = (z > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] < camera.width - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] < camera.height - 0.5)
    return uv, z, np.flatnonzero(~f.has_depth | inside)


def _pair_matches(
    a: Keyframe, b: Keyframe, T_a_b: np.ndarray, config: BundleConfig, camera: CameraIntrinsics
) -> tuple[np.ndarray, np.ndarray]:
    """Keypoint indices (in a, in b) of the matches that agree with the relative pose `T_a_b`.
    Only keypoints that can be in the other's view are matched (a smaller, faster search)."""
    fa, fb = a.features, b.features
    uv_ab, z_ab, ca = _into_other(fa, invert(T_a_b), camera)  # a's points in b
    uv_ba, z_ba, cb = _into_other(fb, T_a_b, camera)  # b's points in a
    jb, ja = match_descriptors(fb.descriptors[cb], fa.descriptors[ca], config.match_ratio, config.max_hamming_bits)
    ia, ib = ca[ja], cb[jb]
    if len(ia) == 0:
        return ia, ib
    da, db = fa.has_depth[ia], fb.has_depth[ib]
    err_b = np.linalg.norm(uv_ab[ia] - fb.keypoints_px[ib], axis=1)
    err_a = np.linalg.norm(uv_ba[ib] - fa.keypoints_px[ia], axis=1)
    ok = da | db
    ok &= ~da | ((z_ab[ia] > 0) & (err_b < config.gate_px * fb.level_scale[ib]))
    ok &= ~db | ((z_ba[ib] > 0) & (err_a < config.gate_px * fa.level_scale[ia]))
    return ia[ok], ib[ok]


def _no_tracks() -> PointTracks:
    z = np.zeros(0)
    return PointTracks(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)), z, z, np.zeros((0, 3)))


def build_tracks(
    keyframes: Mapping[int, Keyframe],
    T_world_kf: Mapping[int, np.ndarray],
    pairs: Iterable[tuple[int, int]],
    config: BundleConfig,
    camera: CameraIntrinsics,
) -> PointTracks:
    """Tracks over `keyframes` (by id) from the matches of each keyframe pair in `pairs` that
    agree with the poses `T_world_kf` (4x4 T_world_cam, m), keypoints in `camera`; pairs naming
    an unknown keyframe are skipped."""
    ids = sorted(k for k in keyframes if k in T_world_kf)
    offset, total = {}, 0
    for k in ids:
        offset[k] = total
        total += len(keyframes[k].features)
    done, links = set(), []
    for a, b in pairs:
        a, b = int(a), int(b)
        key = (min(a, b), max(a, b))
        if a == b or key in done or a not in offset or b not in offset:
            continue
        done.add(key)
        a, b = key
        T_a_b = invert(T_world_kf[a]) @ T_world_kf[b]
        ia, ib = _pair_matches(keyframes[a], keyframes[b], T_a_b, config, camera)
        links.append((offset[a] + ia, offset[b] + ib))
    if not links or total == 0:
        return _no_tracks()
    i, j = np.concatenate([l[0] for l in links]), np.concatenate([l[1] for l in links])
    adjacency = coo_matrix((np.ones(len(i), np.int8), (i, j)), shape=(total, total))
    _, roots = connected_components(adjacency, directed=False)
    kf_of = np.concatenate([np.full(len(keyframes[k].features), k, np.int64) for k in ids])
    uv_of = np.concatenate([keyframes[k].features.keypoints_px for k in ids])
    scale_of = np.concatenate([keyframes[k].features.level_scale for k in ids])
    p_cam_of = np.concatenate([keyframes[k].features.points_cam_m for k in ids])
    depth_of = np.where(np.concatenate([keyframes[k].features.has_depth for k in ids]), p_cam_of[:, 2], np.nan)
    # tracks: components of >= min_observations keypoints, all in different keyframes, one with depth
    order = np.lexsort((kf_of, roots))
    r_sorted, kf_sorted = roots[order], kf_of[order]
    starts = np.flatnonzero(np.r_[True, r_sorted[1:] != r_sorted[:-1]])
    sizes = np.diff(np.r_[starts, len(order)])
    twice = (r_sorted[1:] == r_sorted[:-1]) & (kf_sorted[1:] == kf_sorted[:-1])
    z_sorted = np.where(np.isfinite(depth_of[order]), depth_of[order], np.inf)
    nearest_z = np.minimum.reduceat(z_sorted, starts)
    good = (sizes >= config.min_observations) & np.isfinite(nearest_z)
    good &= ~np.isin(r_sorted[starts], r_sorted[1:][twice])
    if not good.any():
        return _no_tracks()
    member_of = np.repeat(np.cumsum(good) - 1, sizes)  # track index of each sorted node (valid where good)
    in_track = np.repeat(good, sizes)
    obs = order[in_track]
    track = member_of[in_track]
    # each track's world point from its nearest observation with depth
    z_obs = z_sorted[in_track]
    first = np.r_[0, np.cumsum(sizes[good])[:-1]]
    hits = np.flatnonzero(z_obs == np.repeat(nearest_z[good], sizes[good]))  # each track's nearest depth
    nearest = hits[np.searchsorted(hits, first)]  # its first such observation
    ref = obs[nearest]
    p_world = np.empty((len(ref), 3))
    for k in np.unique(kf_of[ref]).tolist():
        sel = kf_of[ref] == k
        T = np.asarray(T_world_kf[k], np.float64)
        p_world[sel] = p_cam_of[ref[sel]] @ T[:3, :3].T + T[:3, 3]
    kfs, uv, scale, depth = kf_of[obs], uv_of[obs], scale_of[obs], depth_of[obs]
    return PointTracks(track, kfs, uv, scale, depth, p_world)
