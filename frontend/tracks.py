"""Point tracks across keyframes for the final bundle adjustment (backend/graph.py).

Every keyframe pair joined in the pose graph (odometry, covisibility and loop edges) is matched
again by descriptor, and a match is kept when it agrees with the graph's relative pose of the
two keyframes: the 3D point of whichever keypoint has depth reprojects onto the other keypoint
within `gate_px` (times the keypoint's pyramid scale), both ways where both have depth. The
kept matches join keypoints into tracks (union-find over (keyframe, keypoint) pairs); a track
that reaches two keypoints of one keyframe is ambiguous and dropped. A track needs depth in at
least one of its observations, which seeds its world point.
"""

from __future__ import annotations

from typing import Iterable, Mapping

import numpy as np

from slam.config import BundleConfig
from slam.types import PointTracks

from frontend.features import match_descriptors
from frontend.odometry import Keyframe
from frontend.pnp import invert, project


def _pair_matches(
    a: Keyframe, b: Keyframe, T_a_b: np.ndarray, config: BundleConfig, K: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Keypoint indices (in a, in b) of the matches that agree with the relative pose `T_a_b`."""
    fa, fb = a.features, b.features
    ib, ia = match_descriptors(fb.descriptors, fa.descriptors, config.match_ratio, config.max_hamming_bits)
    if len(ia) == 0:
        return ia, ib
    da, db = fa.has_depth[ia], fb.has_depth[ib]
    ok = da | db
    gate_b = config.gate_px * fb.level_scale[ib]
    gate_a = config.gate_px * fa.level_scale[ia]
    if da.any():  # a's points into b
        uv, z = project(invert(T_a_b), np.nan_to_num(fa.points_cam_m[ia]), K)
        err = np.linalg.norm(uv - fb.keypoints_px[ib], axis=1)
        ok &= ~da | ((z > 0) & (err < gate_b))
    if db.any():  # b's points into a
        uv, z = project(T_a_b, np.nan_to_num(fb.points_cam_m[ib]), K)
        err = np.linalg.norm(uv - fa.keypoints_px[ia], axis=1)
        ok &= ~db | ((z > 0) & (err < gate_a))
    return ia[ok], ib[ok]


def _no_tracks() -> PointTracks:
    z = np.zeros(0)
    return PointTracks(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)), z, z, np.zeros((0, 3)))


def build_tracks(
    keyframes: Mapping[int, Keyframe],
    T_world_kf: Mapping[int, np.ndarray],
    pairs: Iterable[tuple[int, int]],
    config: BundleConfig,
    K: np.ndarray,
) -> PointTracks:
    """Tracks over `keyframes` (by id) from the matches of each keyframe pair in `pairs` that
    agree with the poses `T_world_kf` (4x4 T_world_cam, m); pairs naming an unknown keyframe
    are skipped."""
    ids = sorted(k for k in keyframes if k in T_world_kf)
    offset, total = {}, 0
    for k in ids:
        offset[k] = total
        total += len(keyframes[k].features)
    parent = np.arange(total)

    def find(i: int) -> int:
        root = i
        while parent[root] != root:
            root = parent[root]
        while parent[i] != root:
            parent[i], i = root, parent[i]
        return root

    done = set()
    for a, b in pairs:
        a, b = int(a), int(b)
        key = (min(a, b), max(a, b))
        if a == b or key in done or a not in offset or b not in offset:
            continue
        done.add(key)
        a, b = key
        T_a_b = invert(T_world_kf[a]) @ T_world_kf[b]
        ia, ib = _pair_matches(keyframes[a], keyframes[b], T_a_b, config, K)
        for i, j in zip((offset[a] + ia).tolist(), (offset[b] + ib).tolist()):
            ri, rj = find(i), find(j)
            if ri != rj:
                parent[max(ri, rj)] = min(ri, rj)
    if not done or total == 0:
        return _no_tracks()
    roots = np.array([find(i) for i in range(total)], dtype=np.int64)
    kf_of = np.concatenate([np.full(len(keyframes[k].features), k, np.int64) for k in ids])
    kp_of = np.concatenate([np.arange(len(keyframes[k].features)) for k in ids])
    # tracks: roots with >= 2 members, all in different keyframes, at least one with depth
    order = np.lexsort((kf_of, roots))
    r_sorted, kf_sorted = roots[order], kf_of[order]
    starts = np.flatnonzero(np.r_[True, r_sorted[1:] != r_sorted[:-1]])
    sizes = np.diff(np.r_[starts, len(order)])
    dup_kf = np.r_[False, (r_sorted[1:] == r_sorted[:-1]) & (kf_sorted[1:] == kf_sorted[:-1])]
    bad_root = set(r_sorted[dup_kf].tolist())
    rows_track, rows_obs, p_world = [], [], []
    for s, n in zip(starts.tolist(), sizes.tolist()):
        if n < config.min_observations or r_sorted[s] in bad_root:
            continue
        members = order[s:s + n]
        best, best_z = -1, np.inf
        for m in members.tolist():
            f = keyframes[int(kf_of[m])].features
            if f.has_depth[kp_of[m]] and f.points_cam_m[kp_of[m], 2] < best_z:
                best, best_z = m, f.points_cam_m[kp_of[m], 2]
        if best < 0:
            continue
        f = keyframes[int(kf_of[best])].features
        T = T_world_kf[int(kf_of[best])]
        p_world.append(T[:3, :3] @ f.points_cam_m[kp_of[best]] + T[:3, 3])
        rows_track.append(np.full(n, len(p_world) - 1))
        rows_obs.append(members)
    if not p_world:
        return _no_tracks()
    track = np.concatenate(rows_track)
    obs = np.concatenate(rows_obs)
    kfs, kps = kf_of[obs], kp_of[obs]
    uv = np.empty((len(obs), 2))
    scale = np.empty(len(obs))
    depth = np.full(len(obs), np.nan)
    for k in np.unique(kfs).tolist():
        sel = kfs == k
        f = keyframes[k].features
        uv[sel] = f.keypoints_px[kps[sel]]
        scale[sel] = f.level_scale[kps[sel]]
        d = f.points_cam_m[kps[sel], 2]
        depth[sel] = np.where(f.has_depth[kps[sel]], d, np.nan)
    return PointTracks(track, kfs, uv, scale, depth, np.array(p_world))
