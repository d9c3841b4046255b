"""Where a run's trajectory error comes from: its keyframe poses or each frame's pose in its keyframe.

    python benchmarks/error_split.py RUN_DIR

trajectory.tum is `T_world_kf @ T_kf_cam`. This prints the ATE (SE(3)-aligned RMSE, cm) of all
frames and of the keyframes, the ATE with either part replaced by ground truth, and the
relative errors (cm) of consecutive keyframes and of the frames in their keyframes. Each frame
is assigned to the latest keyframe at or before its stamp (right without map reuse or
relocalisation). Needs RUN_DIR's trajectory.tum, keyframes.tum and groundtruth.tum (docs/dense.md).
"""

from __future__ import annotations

import argparse

import numpy as np

from slam.evaluation.trajectory import evaluate_trajectory
from slam.se3 import invert, rotation_angle_rad
from slam.trajectory import read_tum
from slam.types import Trajectory


def ate_cm(est: list[np.ndarray], ref: list[np.ndarray]) -> float:
    """SE(3)-aligned position RMSE of two pose lists of the same frames (slam.evaluation's ATE), cm."""
    index = np.arange(len(est), dtype=np.float64)  # pose i against pose i
    m = evaluate_trajectory(Trajectory(index, np.array(est)), Trajectory(index, np.array(ref)))
    return 100 * m.ate_rmse_m


def stats(errors_cm: list[float]) -> str:
    e = np.asarray(errors_cm)
    return f"median {np.median(e):.3f} rms {np.sqrt(np.mean(e * e)):.3f} max {e.max():.3f}"


def main(run: str) -> None:
    tr, kf, gt = (read_tum(f"{run}/{n}.tum") for n in ("trajectory", "keyframes", "groundtruth"))
    key = lambda s: round(float(s), 4)  # noqa: E731
    G = {key(s): T for s, T in zip(gt.stamps_s, gt.T_world_cam)}
    K = {key(s): T for s, T in zip(kf.stamps_s, kf.T_world_cam)}
    kf_stamps = np.array(kf.stamps_s)
    kf_only, frame_only, est, ref, in_kf_cm = [], [], [], [], []
    for s, T in zip(tr.stamps_s, tr.T_world_cam):
        k = key(kf_stamps[kf_stamps <= s + 1e-6].max())
        T_kf_cam, T_kf_cam_gt = invert(K[k]) @ T, invert(G[k]) @ G[key(s)]
        kf_only.append(K[k] @ T_kf_cam_gt)
        frame_only.append(G[k] @ T_kf_cam)
        est.append(T)
        ref.append(G[key(s)])
        in_kf_cm.append(100 * float(np.linalg.norm((invert(T_kf_cam_gt) @ T_kf_cam)[:3, 3])))
    print(f"ATE all frames, cm                      {ate_cm(est, ref):.3f}")
    print(f"ATE keyframes, cm                       {ate_cm(list(kf.T_world_cam), [G[key(s)] for s in kf.stamps_s]):.3f}")
    print(f"ATE, keyframe error only (GT T_kf_cam)  {ate_cm(kf_only, ref):.3f}")
    print(f"ATE, T_kf_cam error only (GT keyframes) {ate_cm(frame_only, ref):.3f}")
    rel_cm, rel_deg = [], []
    for a, b in zip(kf.stamps_s[:-1], kf.stamps_s[1:]):
        E = invert(invert(G[key(a)]) @ G[key(b)]) @ (invert(K[key(a)]) @ K[key(b)])
        rel_cm.append(100 * float(np.linalg.norm(E[:3, 3])))
        rel_deg.append(float(np.degrees(rotation_angle_rad(E))))
    print(f"consecutive keyframes, cm: {stats(rel_cm)}; deg median {np.median(rel_deg):.4f}")
    print(f"frames in their keyframe, cm: {stats(in_kf_cm)}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="a run folder with trajectory.tum, keyframes.tum and groundtruth.tum")
    main(ap.parse_args().run)
