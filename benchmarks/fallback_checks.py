"""Benchmark: the fallback checks (frontend/fallback_check.py) on right poses and on the wrong
poses ICP settles on after a kidnap, per sequence, at the configured thresholds and at others.

    python benchmarks/fallback_checks.py --dataset DIR [--dataset DIR2 ...] [--every 5]
        [--gaps 1,2,4,8,12,16,24] [--kidnaps 15,30,60,90] [--depth 0.4,0.5,0.6,0.7,0.8]
        [--json OUT.json] [--set section.key=value ...]

DIR is any sequence with ground truth (a `slam synth` folder, 7-Scenes). Every `--every`-th
frame a is a keyframe. Right: the frame a + k (k in `--gaps`) at its true pose in the keyframe,
the frame a + k - 1 at its true pose as the previous frame. Wrong: a kidnap of N frames
(`--kidnaps`) right after frame a (keyframe and previous frame), i.e. the frame a + 1 + N, at the
pose depth ICP (frontend/icp.py, as the odometry's fallback runs it) reaches from the
constant-velocity prior; ICP poses within 10 cm and 5 deg of the truth (short kidnaps ICP
recovers from) and those ICP itself refuses are counted apart. Prints, per sequence, the range
of each figure (`fitness`, `ncc` against the keyframe, `depth_previous` against the previous
frame) of each kind, and per threshold of `fallback_min_depth_previous` (`--depth`) the right
poses the checks refuse and the wrong ones they believe (the other thresholds as configured),
with the CPU model. It holds the sequence in memory (about 2 GB for 1000 frames at 640x480);
the four sequences of BENCHMARKS.md (2026-12-25) take about 6 min here.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from compare import cpu_model  # noqa: E402


def measure(dataset: Path, cfg, every: int, gaps: list[int], kidnaps: list[int]) -> list[dict]:
    """One row per checked pose: kind (right / wrong / recovered / icp_refused), keyframe frame,
    gap or kidnap length, fitness, overlap, ncc, depth_previous."""
    from frontend.fallback_check import FallbackChecker
    from frontend.icp import DepthICP
    from slam.se3 import invert, rotation_angle_rad
    from slam.sources import open_dataset

    src = open_dataset(dataset, cfg)
    frames = list(iter(src))
    gt = src.ground_truth.T_world_cam
    rel = lambda a, b: invert(gt[a]) @ gt[b]  # noqa: E731  T_kfa_camb
    rows = []
    for a in range(max(every, 1), len(frames) - max(gaps), every):
        checker = FallbackChecker(cfg.odometry, src.camera)
        kf = frames[a]

        def row(kind: str, n: int, frame, T, previous) -> dict:
            r = checker.check(a, kf.rgb, kf.depth_m, frame.rgb, frame.depth_m, T, previous)
            return {"kind": kind, "frame": a, "n": n, "fitness": r.fitness, "overlap": r.overlap, "ncc": r.ncc,
                    "depth_previous": r.depth_previous}

        for k in gaps:
            p = frames[a + k - 1]
            rows.append(row("right", k, frames[a + k], rel(a, a + k), (p.depth_m, rel(a, a + k - 1))))
        for n in kidnaps:
            b = a + 1 + n
            if b >= len(frames):
                continue
            T = DepthICP(cfg.odometry, src.camera).register(a, kf.depth_m, frames[b].depth_m, np.eye(4), rel(a - 1, a))
            if T is None:
                rows.append({"kind": "icp_refused", "frame": a, "n": n})
                continue
            err = invert(rel(a, b)) @ T
            near = np.linalg.norm(err[:3, 3]) < 0.10 and np.degrees(rotation_angle_rad(err)) < 5.0
            rows.append(row("recovered" if near else "wrong", n, frames[b], T, (kf.depth_m, np.eye(4))))
    return rows


def believed(r: dict, c, min_depth_previous: float) -> bool:
    """The checks' verdict (frontend.fallback_check.passes) with `min_depth_previous` for the
    previous frame (0: the keyframe checks alone)."""
    from frontend.fallback_check import passes

    c = c.model_copy(update={"fallback_min_depth_previous": min_depth_previous})
    return passes(c, r["fitness"], r["overlap"], r["ncc"], r["depth_previous"])


def report(name: str, rows: list[dict], c, thresholds: list[float]) -> None:
    right = [r for r in rows if r["kind"] == "right"]
    wrong = [r for r in rows if r["kind"] == "wrong"]
    counts = {k: sum(1 for r in rows if r["kind"] == k) for k in ("right", "wrong", "recovered", "icp_refused")}
    geo = [r for r in right if r["fitness"] >= c.fallback_min_fitness and r["overlap"] >= c.fallback_min_overlap]
    print(f"\n{name}: {counts}")
    for label, rs in (("right poses passing the geometry", geo), ("wrong ICP poses", wrong)):
        for key in ("fitness", "ncc", "depth_previous"):
            v = [r[key] for r in rs if not np.isnan(r[key])]
            if v:
                print(f"  {label}: {key} {min(v):.3f} .. {max(v):.3f} (5th / 95th percentile {np.percentile(v, 5):.3f} / {np.percentile(v, 95):.3f})")
    if wrong:
        print(f"  wrong ICP poses: fitness up to {max(r['fitness'] for r in wrong):.3f}; believed by the keyframe checks alone: "
              f"{sum(1 for r in wrong if believed(r, c, 0.0))} / {len(wrong)}")
    right_kf = [r for r in right if believed(r, c, 0.0)]  # what the keyframe checks believe
    wrong_kf = [r for r in wrong if believed(r, c, 0.0)]
    print("  | min depth_previous | right poses refused (of those the keyframe checks believe) | wrong poses believed (of those the keyframe checks believe) |")
    print("  |---:|---:|---:|")
    for t in thresholds:
        mark = " (configured)" if abs(t - c.fallback_min_depth_previous) < 1e-9 else ""
        rr = sum(1 for r in right_kf if not believed(r, c, t))
        wb = sum(1 for r in wrong_kf if believed(r, c, t))
        print(f"  | {t:g}{mark} | {rr} / {len(right_kf)} | {wb} / {len(wrong_kf)} |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", type=Path, action="append", required=True)
    ap.add_argument("--every", type=int, default=5)
    ap.add_argument("--gaps", default="1,2,4,8,12,16,24")
    ap.add_argument("--kidnaps", default="15,30,60,90")
    ap.add_argument("--depth", default="0.4,0.5,0.6,0.7,0.8")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--set", dest="sets", action="append", default=[])
    a = ap.parse_args()

    from slam.config import load_configs

    cfg, _ = load_configs(overrides=a.sets)
    gaps = [int(x) for x in a.gaps.split(",")]
    kidnaps = [int(x) for x in a.kidnaps.split(",") if x]
    thresholds = [float(x) for x in a.depth.split(",")]
    print(f"CPU: {cpu_model()}; fitness >= {cfg.odometry.fallback_min_fitness:g}, overlap >= {cfg.odometry.fallback_min_overlap:g}")
    out = {}
    for d in a.dataset:
        rows = measure(d, cfg, a.every, gaps, kidnaps)
        out[str(d)] = rows
        report(str(d), rows, cfg.odometry, thresholds)
    if a.json:
        a.json.write_text(json.dumps(out, default=float) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
