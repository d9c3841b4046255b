"""Revisit pairs of a synthetic sequence: frame pairs, apart in time, whose views overlap strongly.

Criterion (documented in docs/synthetic.md): frames a < b with stamp_b - stamp_a >= revisit_min_gap_s,
camera centres within revisit_max_distance_m and optical axes within revisit_max_angle_deg are
candidates. For a candidate, every `revisit_stride_px`-th pixel of a with exact (noise-free) depth
is back-projected with a's true pose and projected into b; it is shared when it lands inside b's
image on a sampled pixel whose exact depth agrees within revisit_depth_tolerance_m. overlap_ab =
shared / sampled points of a; the pair is a revisit when min(overlap_ab, overlap_ba) >=
revisit_min_overlap. A revisit event is a run of revisit pairs whose later frames are at most
one second apart.
"""

from __future__ import annotations

import numpy as np

from slam.se3 import transform_points
from slam.types import CameraIntrinsics


def _points_world(depth_grid: np.ndarray, T: np.ndarray, cam: CameraIntrinsics, stride: int) -> np.ndarray:
    v, u = np.nonzero(depth_grid > 0)
    z = depth_grid[v, u].astype(np.float64)
    x = (u * stride - cam.cx) / cam.fx * z
    y = (v * stride - cam.cy) / cam.fy * z
    P = np.stack([x, y, z], 1)
    return transform_points(T, P)


def shared_fraction(P_world: np.ndarray, depth_grid_b: np.ndarray, T_b: np.ndarray, cam: CameraIntrinsics, stride: int, tol_m: float) -> float:
    """Fraction of world points P that view b sees at the same depth (sampled every stride px)."""
    if len(P_world) == 0:
        return 0.0
    Pc = (P_world - T_b[:3, 3]) @ T_b[:3, :3]
    z = Pc[:, 2]
    ok = z > 1e-6
    zs = np.where(ok, z, 1.0)
    u = cam.fx * Pc[:, 0] / zs + cam.cx
    v = cam.fy * Pc[:, 1] / zs + cam.cy
    gu = np.rint(u / stride).astype(np.int64)
    gv = np.rint(v / stride).astype(np.int64)
    h, w = depth_grid_b.shape
    ok &= (u >= 0) & (u <= cam.width - 1) & (v >= 0) & (v <= cam.height - 1)
    ok &= (gu >= 0) & (gu < w) & (gv >= 0) & (gv < h)
    zb = np.zeros_like(z)
    zb[ok] = depth_grid_b[gv[ok], gu[ok]]
    ok &= (zb > 0) & (np.abs(zb - z) <= tol_m)
    return float(ok.sum() / len(P_world))


def find_revisits(
    T_world_cam: np.ndarray, stamps_s: np.ndarray, depth_grids: list[np.ndarray], cam: CameraIntrinsics, cfg
) -> list[tuple[int, int, float, float]]:
    """All revisit pairs (a, b, overlap_ab, overlap_ba) with a < b, sorted by (b, a)."""
    s = cfg.revisit_stride_px
    c = T_world_cam[:, :3, 3]
    axis = T_world_cam[:, :3, 2]
    dt = stamps_s[None, :] - stamps_s[:, None]
    dist = np.linalg.norm(c[None, :, :] - c[:, None, :], axis=2)
    cosang = np.clip(axis @ axis.T, -1, 1)
    cand = (dt >= cfg.revisit_min_gap_s) & (dist <= cfg.revisit_max_distance_m)
    cand &= cosang >= np.cos(np.deg2rad(cfg.revisit_max_angle_deg))
    a_idx, b_idx = np.nonzero(cand)
    pts = {}
    out = []
    order = np.lexsort((a_idx, b_idx))
    for a, b in zip(a_idx[order], b_idx[order]):
        for k in (a, b):
            if k not in pts:
                pts[k] = _points_world(depth_grids[k], T_world_cam[k], cam, s)
        o_ab = shared_fraction(pts[a], depth_grids[b], T_world_cam[b], cam, s, cfg.revisit_depth_tolerance_m)
        if o_ab < cfg.revisit_min_overlap:
            continue
        o_ba = shared_fraction(pts[b], depth_grids[a], T_world_cam[a], cam, s, cfg.revisit_depth_tolerance_m)
        if o_ba < cfg.revisit_min_overlap:
            continue
        out.append((int(a), int(b), round(o_ab, 4), round(o_ba, 4)))
    return out


def revisit_events(pairs: list[tuple[int, int, float, float]], stamps_s: np.ndarray, join_s: float = 1.0) -> list[dict]:
    """Group revisit pairs into events: runs of later frames at most `join_s` apart."""
    if not pairs:
        return []
    later = sorted({b for _, b, _, _ in pairs})
    events: list[list[int]] = [[later[0]]]
    for b in later[1:]:
        if stamps_s[b] - stamps_s[events[-1][-1]] <= join_s:
            events[-1].append(b)
        else:
            events.append([b])
    out = []
    for ev in events:
        lo, hi = ev[0], ev[-1]
        earlier = [a for a, b, _, _ in pairs if lo <= b <= hi]
        out.append({"first_frame": lo, "last_frame": hi, "earlier_frames": [min(earlier), max(earlier)], "pairs": len(earlier)})
    return out
