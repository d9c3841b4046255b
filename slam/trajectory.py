"""Trajectory files and helpers: TUM format (`timestamp tx ty tz qx qy qz qw`, 8 columns),
pose <-> quaternion conversion, and picking ground truth at given stamps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from slam.atomic_files import write_text_atomic
from slam.errors import InputError
from slam.types import Trajectory


def pose_to_tum_row(T: np.ndarray) -> np.ndarray:
    """4x4 pose -> (tx, ty, tz, qx, qy, qz, qw)."""
    q = Rotation.from_matrix(T[:3, :3]).as_quat()  # x, y, z, w
    if q[3] < 0:
        q = -q
    return np.concatenate([T[:3, 3], q])


def tum_row_to_pose(row: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(row[3:7]).as_matrix()
    T[:3, 3] = row[:3]
    return T


def format_tum(traj: Trajectory) -> str:
    lines = []
    for stamp, T in zip(traj.stamps_s, traj.T_world_cam):
        r = pose_to_tum_row(T)
        lines.append(f"{stamp:.6f} " + " ".join(f"{v:.9f}" for v in r))
    return "\n".join(lines) + ("\n" if lines else "")


def write_tum(path: str | Path, traj: Trajectory) -> None:
    write_text_atomic(path, format_tum(traj))


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM trajectory file (comments with #, 8 numeric columns)."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "trajectory file does not exist")
    if path.is_dir():
        raise InputError(path, "is a folder, not a TUM trajectory file")
    stamps, poses = [], []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 8:
            raise InputError(path, f"line {lineno} has {len(parts)} columns, TUM needs 8")
        try:
            values = np.array([float(p) for p in parts])
        except ValueError:
            raise InputError(path, f"line {lineno} is not numeric") from None
        if not np.all(np.isfinite(values)) or np.linalg.norm(values[4:8]) < 1e-9:
            raise InputError(path, f"line {lineno} has a non-finite value or a zero quaternion")
        stamps.append(values[0])
        poses.append(tum_row_to_pose(values[1:]))
    if not stamps:
        raise InputError(path, "trajectory file holds no poses")
    stamps_a = np.array(stamps)
    order = np.argsort(stamps_a, kind="stable")
    return Trajectory(stamps_a[order], np.array(poses)[order])


def poses_at(traj: Trajectory, stamps_s: np.ndarray, tolerance_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Poses of `traj` at `stamps_s`: linear/slerp interpolation between the two neighbouring
    poses when both lie within `tolerance_s`, else the nearest within tolerance.
    Returns (mask of stamps that got a pose, (M,4,4) poses for those)."""
    stamps_s = np.asarray(stamps_s, dtype=np.float64)
    t = traj.stamps_s
    mask = np.zeros(len(stamps_s), dtype=bool)
    out = []
    idx = np.searchsorted(t, stamps_s)
    for k, (s, i) in enumerate(zip(stamps_s, idx)):
        lo, hi = i - 1, i
        have_lo = lo >= 0 and s - t[lo] <= tolerance_s
        have_hi = hi < len(t) and t[hi] - s <= tolerance_s
        if have_lo and have_hi and t[hi] > t[lo]:
            a = (s - t[lo]) / (t[hi] - t[lo])
            T = np.eye(4)
            T[:3, 3] = (1 - a) * traj.T_world_cam[lo, :3, 3] + a * traj.T_world_cam[hi, :3, 3]
            rots = Rotation.from_matrix(traj.T_world_cam[[lo, hi], :3, :3])
            rel = rots[0].inv() * rots[1]
            T[:3, :3] = (rots[0] * Rotation.from_rotvec(a * rel.as_rotvec())).as_matrix()
        elif have_hi and (not have_lo or t[hi] - s <= s - t[lo]):
            T = traj.T_world_cam[hi]
        elif have_lo:
            T = traj.T_world_cam[lo]
        else:
            continue
        mask[k] = True
        out.append(T)
    return mask, np.array(out).reshape(-1, 4, 4)


def associate_stamps(stamps_a_s: np.ndarray, stamps_b_s: np.ndarray, max_dt_s: float) -> list[tuple[int, int]]:
    """One-to-one stamp association as in the TUM tools' `associate.py`: every pair closer than
    `max_dt_s` is a candidate, candidates are taken greedily by increasing time difference, each
    stamp used once. Returns (i, j) index pairs sorted by i."""
    a = np.asarray(stamps_a_s, dtype=np.float64)
    b = np.asarray(stamps_b_s, dtype=np.float64)
    order_b = np.argsort(b, kind="stable")
    b_sorted = b[order_b]
    lo = np.searchsorted(b_sorted, a - max_dt_s, side="left")
    hi = np.searchsorted(b_sorted, a + max_dt_s, side="right")
    candidates = []
    for i, (l, h) in enumerate(zip(lo, hi)):
        for k in range(l, h):
            d = abs(a[i] - b_sorted[k])
            if d <= max_dt_s:
                candidates.append((d, i, int(order_b[k])))
    candidates.sort()
    used_a: set[int] = set()
    used_b: set[int] = set()
    pairs: list[tuple[int, int]] = []
    for _, i, j in candidates:
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            pairs.append((i, j))
    pairs.sort()
    return pairs
