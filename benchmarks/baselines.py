"""Baselines a user would pick instead of this project, on the same frames in one process:
Open3D's RGB-D odometry chained frame to frame, and KISS-ICP on the depth clouds (indoor range).

Each baseline reads the sequence through the project's own source (same frames, same depth in
metres), estimates T_world_cam with the first frame as world, and is scored with
slam.evaluation.trajectory.evaluate_trajectory (SE(3) Umeyama, as `evo_ape tum GT EST -a`).
Frames per second count only the method's own work (decoding the images is excluded); peak
memory is the largest resident set size of the process sampled after every frame while the
method runs.

    python benchmarks/baselines.py --dataset ../shared/data/7scenes-redkitchen [--frames N]
        [--methods open3d,kiss-icp] [--out DIR] [--json FILE]   # DIR/<method>.tum
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from slam.config import BenchmarksConfig, SlamConfig, ToolsConfig, load_configs  # noqa: E402
from slam.evaluation.trajectory import TrajectoryMetrics, evaluate_trajectory  # noqa: E402
from slam.trajectory import write_tum  # noqa: E402
from slam.types import CameraIntrinsics, RGBDFrame, Trajectory  # noqa: E402

METHODS = ("open3d", "kiss-icp")


@dataclass(frozen=True)
class BaselineResult:
    """One baseline on one sequence: its trajectory, metrics against ground truth and cost."""

    method: str
    trajectory: Trajectory
    metrics: TrajectoryMetrics | None  # None without ground truth
    frames: int
    seconds: float  # the method's own work, decoding excluded
    frames_per_second: float
    peak_memory_mb: float
    failures: int  # frames where the method reported failure (pose kept from the motion so far)


class _Open3DChained:
    """Open3D RGB-D odometry (hybrid Jacobian) between consecutive frames, chained: the previous
    relative motion is the initial guess of the next one; a failed frame keeps that guess."""

    def __init__(self, camera: CameraIntrinsics, cfg: BenchmarksConfig) -> None:
        import open3d as o3d

        self.o3d = o3d
        self.cfg = cfg
        self.intrinsic = o3d.camera.PinholeCameraIntrinsic(camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy)
        self.option = o3d.pipelines.odometry.OdometryOption(
            depth_diff_max=cfg.open3d_depth_diff_max_m, depth_min=cfg.open3d_min_depth_m, depth_max=cfg.open3d_max_depth_m
        )
        self.jacobian = o3d.pipelines.odometry.RGBDOdometryJacobianFromHybridTerm()
        self.prev = None
        self.T_world_cam = np.eye(4)
        self.delta = np.eye(4)  # T_prev_cur of the last frame
        self.failures = 0

    def step(self, frame: RGBDFrame) -> np.ndarray:
        o3d = self.o3d
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(np.ascontiguousarray(frame.rgb)),
            o3d.geometry.Image(np.ascontiguousarray(frame.depth_m, dtype=np.float32)),
            depth_scale=1.0,
            depth_trunc=self.cfg.open3d_max_depth_m,
            convert_rgb_to_intensity=True,
        )
        if self.prev is not None:
            # source = current frame, target = previous: the result maps current-frame points
            # into the previous frame, i.e. T_prev_cur
            ok, T_prev_cur, _ = o3d.pipelines.odometry.compute_rgbd_odometry(
                rgbd, self.prev, self.intrinsic, self.delta, self.jacobian, self.option
            )
            if ok:
                self.delta = np.asarray(T_prev_cur)
            else:
                self.failures += 1
            self.T_world_cam = self.T_world_cam @ self.delta
        self.prev = rgbd
        return self.T_world_cam.copy()


class _KissICPDepth:
    """KISS-ICP (its own local map and constant-velocity model) on the subsampled depth cloud
    of every frame, in the camera frame."""

    def __init__(self, camera: CameraIntrinsics, cfg: BenchmarksConfig) -> None:
        from kiss_icp.config import KISSConfig
        from kiss_icp.kiss_icp import KissICP

        kc = KISSConfig()
        kc.data.max_range = cfg.kiss_max_range_m
        kc.data.min_range = cfg.kiss_min_range_m
        kc.data.deskew = False
        kc.mapping.voxel_size = cfg.kiss_voxel_size_m
        kc.registration.max_num_threads = 1
        self.kiss = KissICP(kc)
        self.camera = camera
        self.cfg = cfg
        self.failures = 0

    def step(self, frame: RGBDFrame) -> np.ndarray:
        c, s = self.camera, self.cfg.kiss_stride_px
        d = frame.depth_m[::s, ::s]
        v, u = np.nonzero((d >= self.cfg.kiss_min_range_m) & (d <= self.cfg.kiss_max_range_m))
        z = d[v, u].astype(np.float64)
        pts = np.stack([(u * s - c.cx) / c.fx * z, (v * s - c.cy) / c.fy * z, z], axis=1)
        if len(pts) < 10:
            self.failures += 1
            return np.asarray(self.kiss.last_pose, dtype=np.float64).copy()
        self.kiss.register_frame(pts, np.zeros(len(pts)))
        return np.asarray(self.kiss.last_pose, dtype=np.float64).copy()


_FACTORIES: dict[str, Callable[[CameraIntrinsics, BenchmarksConfig], object]] = {
    "open3d": _Open3DChained,
    "kiss-icp": _KissICPDepth,
}


def run_baseline(
    method: str, frames: Iterable[RGBDFrame], camera: CameraIntrinsics, tools: ToolsConfig, gt: Trajectory | None
) -> BaselineResult:
    """Run one baseline over `frames` and score it against `gt` (when given)."""
    if method not in _FACTORIES:
        raise ValueError(f"unknown baseline {method!r}; known: {', '.join(METHODS)}")
    proc = psutil.Process()
    peak = proc.memory_info().rss
    est = _FACTORIES[method](camera, tools.benchmarks)
    stamps, poses = [], []
    work_s = 0.0
    for frame in frames:
        t0 = time.perf_counter()
        T = est.step(frame)
        work_s += time.perf_counter() - t0
        stamps.append(frame.stamp_s)
        poses.append(T)
        peak = max(peak, proc.memory_info().rss)
    traj = Trajectory(np.array(stamps, dtype=np.float64), np.array(poses).reshape(-1, 4, 4))
    ev = tools.evaluation
    metrics = None
    if gt is not None and len(traj) >= 3:
        metrics = evaluate_trajectory(
            traj, gt, ev.association_max_dt_s, rpe_delta_frames=ev.rpe_delta_frames, rpe_delta_s=ev.rpe_delta_s
        )
    n = len(traj)
    return BaselineResult(
        method=method,
        trajectory=traj,
        metrics=metrics,
        frames=n,
        seconds=work_s,
        frames_per_second=n / work_s if work_s > 0 else float("nan"),
        peak_memory_mb=peak / 2**20,
        failures=int(est.failures),
    )


def run_baselines(
    dataset: Path, config: SlamConfig, tools: ToolsConfig, methods: Iterable[str] = METHODS, out: Path | None = None
) -> list[BaselineResult]:
    """Every baseline in `methods` on the same frames of `dataset` (one pass of the source each),
    the trajectories written to OUT/<method>.tum when `out` is given."""
    from slam.sources import open_dataset

    results = []
    for method in methods:
        source = open_dataset(dataset, config)
        res = run_baseline(method, iter(source), source.camera, tools, source.ground_truth)
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            write_tum(out / f"{method}.tum", res.trajectory)
        results.append(res)
    return results


def result_row(r: BaselineResult) -> dict:
    """The figures of a result as plain JSON-able values (NaN where there is no ground truth)."""
    m = r.metrics
    nan = float("nan")
    return {
        "method": r.method,
        "frames": r.frames,
        "ate_rmse_m": m.ate_rmse_m if m else nan,
        "rpe_trans_rmse_m": m.rpe_trans_rmse_m if m else nan,
        "rpe_rot_rmse_deg": m.rpe_rot_rmse_deg if m else nan,
        "rpe_time_trans_rmse_m": m.rpe_time_trans_rmse_m if m else nan,
        "seconds": r.seconds,
        "frames_per_second": r.frames_per_second,
        "peak_memory_mb": r.peak_memory_mb,
        "failures": r.failures,
    }


def format_result(r: BaselineResult) -> str:
    m = r.metrics
    ate = f"ATE {100 * m.ate_rmse_m:.2f} cm, RPE {1000 * m.rpe_trans_rmse_m:.2f} mm/frame" if m else "no ground truth"
    return (
        f"{r.method:<9} {r.frames} frames  {ate}  {r.frames_per_second:.2f} frames/s  "
        f"peak {r.peak_memory_mb:.0f} MB  {r.failures} failed frames"
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", type=Path, required=True, help="a TUM / 7-Scenes / synthetic folder")
    ap.add_argument("--frames", type=int, default=None, help="first N frames only (quick checks)")
    ap.add_argument("--methods", default=",".join(METHODS), help="comma-separated: " + ", ".join(METHODS))
    ap.add_argument("--out", type=Path, default=None, help="write <method>.tum here")
    ap.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    ap.add_argument("--set", dest="sets", action="append", default=[], help="config override section.key=value")
    args = ap.parse_args(argv)
    sets = list(args.sets) + ([f"source.max_frames={args.frames}"] if args.frames else [])
    config, tools = load_configs([], sets)
    rows = []
    for r in run_baselines(args.dataset, config, tools, [m.strip() for m in args.methods.split(",") if m.strip()], args.out):
        print(format_result(r), flush=True)
        rows.append(result_row(r))
    if args.json is not None:
        import json

        from slam.atomic_files import write_text_atomic

        write_text_atomic(args.json, json.dumps({"dataset": str(args.dataset), "results": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
