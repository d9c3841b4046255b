"""Benchmark: do 7-Scenes' colour images, its depth maps and its ground-truth poses agree?

    python benchmarks/redkitchen.py                      # writes runs/bench-redkitchen
    python benchmarks/sevenscenes_consistency.py [--run runs/bench-redkitchen] [--data PATH]

Why the 7-Scenes ATE stays above 3 cm (issue 4). The frames come from two uncalibrated Kinect v1
cameras, and the ground truth is KinectFusion's track on the depth maps. This script measures,
from the data and a `slam run` directory:

1. Colour against depth, no poses used: Canny edges of the colour image against the depth map's
   discontinuities. The best map from depth pixels to colour pixels, (u - cx) * s + cx + du,
   gives s = colour focal length / depth focal length.
2. Frame pairs (i, i + --gap) every --step frames, three relative poses each: the ground
   truth's, the run's, and depth-only point-to-plane ICP (Open3D, started from the run's pose).
   - rotation and translation of each against the ground truth's (sums of angles and lengths);
   - the run's rotation about the camera's x, y (pan and tilt, which scale with the focal length)
     and z axes (roll, which does not) against the ground truth's;
   - how well each pose explains the depth (median point-to-plane distance of frame b's depth
     points to frame a's) and the colour (median reprojection error of ORB matches lifted with
     frame a's depth, at the source's focal length and at s x it).
3. What the run's Sim(3) scale alone costs: the ATE of the ground truth shrunk by it about its
   centroid, SE(3)-aligned to itself.

Prints the figures; exits 0 (a measurement, no targets).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

DATA = REPO.parent / "shared" / "data" / "7scenes-redkitchen"


def edge_alignment(frames, cx: float, cy: float):
    """(s, du, dv, mean distance px): the depth-to-colour pixel map that puts the depth map's
    discontinuities nearest the colour image's Canny edges, over `frames` (rgb, depth_m)."""
    import cv2
    import numpy as np

    edges = []
    for rgb, depth_m in frames:
        grey = cv2.GaussianBlur(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), (5, 5), 1.5)
        canny = cv2.Canny(grey, 40, 100)
        dist_px = cv2.distanceTransform((canny == 0).astype(np.uint8), cv2.DIST_L2, 5)
        d = depth_m.astype(np.float32)
        inner = cv2.erode((d > 0).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        grad = np.maximum(np.abs(cv2.Sobel(d, cv2.CV_32F, 1, 0, ksize=3)), np.abs(cv2.Sobel(d, cv2.CV_32F, 0, 1, ksize=3)))
        v, u = np.nonzero(inner & (grad > 0.32 * d))  # a step of about 4 % of the depth across the kernel
        edges.append((u.astype(np.float64), v.astype(np.float64), dist_px))
    h, w = edges[0][2].shape

    def mean_distance(s: float, du: float, dv: float) -> float:
        out = []
        for u, v, dist_px in edges:
            uc = (u - cx) * s + cx + du
            vc = (v - cy) * s + cy + dv
            ok = (uc >= 0) & (uc < w - 1) & (vc >= 0) & (vc < h - 1)
            out.append(np.minimum(dist_px[vc[ok].astype(int), uc[ok].astype(int)], 10.0))
        return float(np.mean(np.concatenate(out)))

    best = min(
        (mean_distance(s, du, dv), s, du, dv)
        for s in np.arange(0.80, 1.201, 0.02)
        for du in range(-16, 17, 2)
        for dv in range(-10, 11, 2)
    )
    _, s0, du0, dv0 = best
    best = min(
        (mean_distance(s, du, dv), s, du, dv)
        for s in np.arange(s0 - 0.02, s0 + 0.021, 0.005)
        for du in range(du0 - 2, du0 + 3)
        for dv in range(dv0 - 2, dv0 + 3)
    )
    return best[1], best[2], best[3], best[0]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", type=Path, default=REPO / "runs" / "bench-redkitchen", help="a slam run directory on --data")
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--gap", type=int, default=15, help="frames between the two of a pair")
    ap.add_argument("--step", type=int, default=20, help="frames between pairs")
    args = ap.parse_args()
    if not args.data.is_dir():
        print(f"skipped: {args.data} is not there")
        return 0
    if not (args.run / "trajectory.tum").is_file():
        print(f"{args.run}: no trajectory.tum; run python benchmarks/redkitchen.py --out {args.run} first", file=sys.stderr)
        return 2

    import numpy as np
    import open3d as o3d
    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    from frontend.features import FeatureExtractor, lift_to_3d, match_descriptors
    from frontend.icp import depth_to_cloud
    from frontend.pnp import project
    from slam.se3 import invert, rotation_angle_rad
    from slam.config import load_configs
    from slam.evaluation.trajectory import evaluate_trajectory
    from slam.sources import open_dataset
    from slam.trajectory import poses_at, read_tum
    from slam.types import CameraIntrinsics, Trajectory

    cfg, tools = load_configs([], [])
    source = open_dataset(args.data, cfg)
    cam = source.camera
    gt = source.ground_truth
    run = read_tum(args.run / "trajectory.tum")
    found, T_run = poses_at(run, gt.stamps_s, tools.evaluation.association_max_dt_s)
    if not np.all(found):
        print(f"{args.run / 'trajectory.tum'}: {int((~found).sum())} ground-truth frames have no pose", file=sys.stderr)
        return 2
    T_gt = gt.T_world_cam
    n = len(gt.stamps_s)
    firsts = list(range(0, n - args.gap, args.step))
    wanted = set(firsts) | {i + args.gap for i in firsts}
    frames = {}
    for f in source:
        if f.index in wanted:
            frames[f.index] = (f.rgb, f.depth_m)

    # 1. colour against depth
    s, du, dv, dist_px = edge_alignment([frames[i] for i in firsts[::3]], cam.cx, cam.cy)
    colour_f = CameraIntrinsics(cam.fx * s, cam.fy * s, cam.cx, cam.cy, cam.width, cam.height)

    # 2. frame pairs
    extractor = FeatureExtractor(cfg.features, cam)
    fc = cfg.features

    def cloud(depth_m):
        pts = depth_to_cloud(depth_m, cam, 2, 0.3, 3.5)
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)).voxel_down_sample(0.01)
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.05, max_nn=30))
        return pc

    icp_kind = o3d.pipelines.registration.TransformationEstimationPointToPlane()
    rows = {k: {"rot": [], "trans": [], "rotvec": [], "depth_mm": [], "px": [], "px_s": []} for k in ("gt", "run", "icp")}
    for i in firsts:
        j = i + args.gap
        (rgb_a, depth_a), (rgb_b, depth_b) = frames[i], frames[j]
        pa, pb = cloud(depth_a), cloud(depth_b)
        T = {"gt": invert(T_gt[i]) @ T_gt[j], "run": invert(T_run[i]) @ T_run[j]}
        T_icp = T["run"]
        for max_m in (0.05, 0.02, 0.01):
            T_icp = o3d.pipelines.registration.registration_icp(
                pb, pa, max_m, T_icp, icp_kind, o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=40)
            ).transformation
        T["icp"] = T_icp
        a_pts, a_normals = np.asarray(pa.points), np.asarray(pa.normals)
        tree = cKDTree(a_pts)
        b_pts = np.asarray(pb.points)
        fa, fb = extractor.extract(rgb_a, depth_a), extractor.extract(rgb_b, depth_b)
        qa, qb = match_descriptors(fa.descriptors, fb.descriptors, cfg.odometry.match_ratio, cfg.odometry.max_hamming_bits)
        for key, T_a_b in T.items():
            r = rows[key]
            r["rot"].append(rotation_angle_rad(T_a_b))
            r["trans"].append(np.linalg.norm(T_a_b[:3, 3]))
            r["rotvec"].append(Rotation.from_matrix(T_a_b[:3, :3]).as_rotvec())
            p = b_pts @ T_a_b[:3, :3].T + T_a_b[:3, 3]
            d, k = tree.query(p, distance_upper_bound=0.05)
            near = np.isfinite(d)
            r["depth_mm"].append(1000 * np.median(np.abs(np.sum((p[near] - a_pts[k[near]]) * a_normals[k[near]], axis=1))))
            for name, colour in (("px", cam), ("px_s", colour_f)):
                pts_a, ok = lift_to_3d(fa.keypoints_px[qa], depth_a, cam, fc, None if colour is cam else colour)
                uv, z = project(invert(T_a_b), pts_a[ok], colour.K)
                err = np.linalg.norm(uv - fb.keypoints_px[qb][ok], axis=1)
                r[name].append(err[(z > 0) & (err < 8.0)])

    def ratio(key, what):
        return np.sum(rows[key][what]) / np.sum(rows["gt"][what])

    def axis_slope(k):
        g = np.array(rows["gt"]["rotvec"])[:, k]
        e = np.array(rows["run"]["rotvec"])[:, k]
        return float(g @ e / (g @ g))

    # 3. what the scale alone costs
    sim3 = evaluate_trajectory(Trajectory(gt.stamps_s, T_run), gt, tools.evaluation.association_max_dt_s, with_scale=True)
    p = gt.positions_m

    def scale_cost_m(factor: float) -> float:
        shrunk = T_gt.copy()
        shrunk[:, :3, 3] = (p - p.mean(axis=0)) * factor + p.mean(axis=0)
        return evaluate_trajectory(Trajectory(gt.stamps_s, shrunk), gt, tools.evaluation.association_max_dt_s).ate_rmse_m

    print(f"7-Scenes consistency: {args.data}, run {args.run}, {len(firsts)} pairs of frames {args.gap} apart")
    print(f"colour edges vs depth edges: colour px = (depth px - c) x {s:.3f} + c + ({du}, {dv}) px, "
          f"mean distance {dist_px:.2f} px -> colour focal about {cam.fx * s:.0f} px (depth {cam.fx:.0f})")
    print(f"{'':44} {'ground truth':>14} {'this run':>10} {'depth ICP':>10}")
    print(f"{'rotation angle, against the ground truth':44} {1:>14.3f} {ratio('run', 'rot'):>10.3f} {ratio('icp', 'rot'):>10.3f}")
    print(f"{'translation length, against the ground truth':44} {1:>14.3f} {ratio('run', 'trans'):>10.3f} {ratio('icp', 'trans'):>10.3f}")
    print(f"{'  the run: rotation about x (tilt) / y (pan) / z (roll)':44}   {axis_slope(0):.3f} / {axis_slope(1):.3f} / {axis_slope(2):.3f}")
    for label, what in (("depth: median point-to-plane, mm", "depth_mm"),):
        print(f"{label:44} " + " ".join(f"{np.median(rows[k][what]):>{w}.2f}" for k, w in (("gt", 14), ("run", 10), ("icp", 10))))
    for label, what in ((f"colour: median reprojection at {cam.fx:.0f} px, px", "px"), (f"colour: median reprojection at {cam.fx * s:.0f} px, px", "px_s")):
        print(f"{label:44} " + " ".join(f"{np.median(np.concatenate(rows[k][what])):>{w}.2f}" for k, w in (("gt", 14), ("run", 10), ("icp", 10))))
    print(f"the run's Sim(3) scale {sim3.scale:.3f}: that scale alone costs ATE {scale_cost_m(1 / sim3.scale) * 100:.2f} cm "
          f"(Sim(3)-aligned ATE of the run {sim3.ate_rmse_m * 100:.2f} cm)")
    icp_scale = ratio("icp", "trans")
    print(f"the depth's own scale (ICP translation {icp_scale:.3f} of the ground truth's) alone costs ATE "
          f"{scale_cost_m(icp_scale) * 100:.2f} cm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
