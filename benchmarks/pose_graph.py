"""Pose-graph backend cost: milliseconds per keyframe and per loop of backend.graph.PoseGraph.

A circle of radius 2 m walked twice (`--keyframes` keyframes, noisy odometry), every third
keyframe of the second lap closed against the first lap with its true relative pose, then one
loop 1 m off. Prints ms per keyframe, ms per loop (gate + trial optimisation + commit), how many
loops were accepted, whether the false one was rejected, and the max position error before and
after the loops.

    python benchmarks/pose_graph.py [--keyframes 300]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.spatial.transform import Rotation

from backend.graph import PoseGraph
from slam.config import load_config
from slam.types import LoopConstraint, OdometryEdge


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keyframes", type=int, default=300)
    n = ap.parse_args().keyframes
    rng = np.random.default_rng(0)
    gt = []
    for i in range(n):
        a = 2 * np.pi * 2 * i / n
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("y", -a).as_matrix()
        T[:3, 3] = [2 * np.sin(a), 0.0, 2 * np.cos(a)]
        gt.append(T)
    odom_sigmas = np.array([0.01] * 3 + [0.01] * 3)
    loop_sigmas = np.array([0.005] * 3 + [0.01] * 3)
    graph = PoseGraph(load_config().backend)
    t0 = time.perf_counter()
    graph.add_keyframe(0, gt[0], None)
    for i in range(1, n):
        noise = np.eye(4)
        noise[:3, :3] = Rotation.from_rotvec(rng.normal(0, 0.005, 3)).as_matrix()
        noise[:3, 3] = rng.normal(0, 0.005, 3)
        rel = np.linalg.inv(gt[i - 1]) @ gt[i] @ noise
        graph.add_keyframe(i, gt[i], OdometryEdge(i - 1, i, rel, odom_sigmas))
    ms_kf = 1000 * (time.perf_counter() - t0) / n

    def max_err() -> float:
        return max(np.linalg.norm(graph.pose(i)[:3, 3] - gt[i][:3, 3]) for i in range(n))

    before = max_err()
    queries = range(n // 2 + 5, n, 3)
    t0 = time.perf_counter()
    accepted = 0
    for q in queries:
        m = q - n // 2
        rel = np.linalg.inv(gt[m]) @ gt[q]
        accepted += graph.add_loop(LoopConstraint(q, m, rel, loop_sigmas, 1.0, 100)).accepted
    ms_loop = 1000 * (time.perf_counter() - t0) / len(queries)
    bad = np.linalg.inv(gt[10]) @ gt[n * 2 // 3]
    bad[:3, 3] += [1.0, 0.0, 0.0]
    false_rejected = not graph.add_loop(LoopConstraint(n * 2 // 3, 10, bad, loop_sigmas, 1.0, 100)).accepted
    print(
        f"{n} keyframes: {ms_kf:.2f} ms/keyframe; loops: {accepted}/{len(queries)} true accepted, "
        f"{ms_loop:.1f} ms/loop; 1 m false loop rejected: {false_rejected}; "
        f"max position error {before:.3f} m -> {max_err():.3f} m"
    )


if __name__ == "__main__":
    main()
