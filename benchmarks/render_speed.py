"""Rendering speed of the synthetic world generator: frames/s at 640x480 and peak memory.

Usage: python benchmarks/render_speed.py [--frames N] [--write]
Prints frames/s of rendering (ray cast, shading, Kinect depth model, masks, 2D boxes with visible
fraction), and with --write also of the whole `write_sequence` (PNG encoding, revisits, files);
peak resident memory (psutil / getrusage) and the peak of Python allocations (tracemalloc).
The machine's load is printed too: other processes on the same cores slow every figure down.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import psutil  # noqa: E402

from slam.config import load_tools_config  # noqa: E402
from slam.synth.render import Renderer  # noqa: E402
from slam.synth.writer import frame_rng, make_world, synth_camera, write_sequence  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--write", action="store_true", help="also time write_sequence (PNGs, ground truth)")
    ap.add_argument("--threads", type=int, default=0, help="ray-casting threads (0 = all cores)")
    args = ap.parse_args()
    cfg = load_tools_config().synth.model_copy(update={"frames": max(args.frames, 2)})
    t0 = time.perf_counter()
    house, stamps, T = make_world(cfg)
    renderer = Renderer(house, synth_camera(cfg), cfg, threads=args.threads)
    t_setup = time.perf_counter() - t0
    renderer.render(T[0], 0.0, frame_rng(cfg.seed, 0))  # warm-up
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(cfg.frames):
        out = renderer.render(T[k], float(stamps[k] - stamps[0]), frame_rng(cfg.seed, k))
        renderer.boxes(T[k], out.instance)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    tracemalloc.start()  # separately: tracing allocations slows numpy down
    for k in range(min(cfg.frames, 5)):
        out = renderer.render(T[k], float(stamps[k] - stamps[0]), frame_rng(cfg.seed, k))
        renderer.boxes(T[k], out.instance)
    _, py_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(f"image {cfg.width_px}x{cfg.height_px}, {len(house.mesh.triangles)} triangles, {len(house.objects)} objects, "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")  # fmt: skip
    print(f"setup (house, textures, path, BVH): {t_setup:.2f} s")
    print(f"render ({args.threads or 'all'} ray-casting threads): {cfg.frames / wall:.1f} frames/s wall ({wall / cfg.frames * 1000:.1f} ms/frame, "
          f"{cpu / cfg.frames * 1000:.1f} ms CPU/frame over all threads)")  # fmt: skip
    if args.write:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            s = write_sequence(Path(tmp) / "seq", cfg)
            wall = time.perf_counter() - t0
        print(f"write_sequence: {cfg.frames / wall:.1f} frames/s including PNG encoding and ground truth ({s.text()})")
    rss_peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak memory: {rss_peak_mb:.0f} MB resident (now {psutil.Process().memory_info().rss / 2**20:.0f} MB), "
          f"Python allocations peak {py_peak / 2**20:.0f} MB per rendered frame (tracemalloc)")  # fmt: skip


if __name__ == "__main__":
    main()
