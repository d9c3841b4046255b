"""Benchmark: ONNX YOLOX detector, median-flow box tracking and keyframe labelling, ms per frame.

    python benchmarks/onnx_detector.py [--frames 100] [--threads 1]

Reads ../shared/data/7scenes-redkitchen and ../shared/models/yolox-nano (skips when absent).
Images are decoded before timing; the detector time is letterbox + forward + decode + NMS; the
tracker time is one BoxTracker.update (grey conversion, LK forward + backward over every box,
update rule) with the detector run every `semantics.detection.every_n_frames` frames; labelling
is `label_keyframe` (back-projection, voxels, class update) with the tracked boxes of a frame,
and fusion is `fuse` over every 10th frame as a keyframe at its ground-truth pose, first from
scratch and then after one keyframe's pose moved (what a re-anchoring after an optimisation costs).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from slam.config import load_config  # noqa: E402
from slam.sources.images import read_rgb  # noqa: E402
from semantics.detector import make_detector  # noqa: E402
from semantics.tracking import BoxTracker  # noqa: E402
from semantics.labels import fuse, label_keyframe_with_config  # noqa: E402
from semantics.live_map import LiveSemanticMap  # noqa: E402
from slam.sources.base import depth_mm_to_m  # noqa: E402
from slam.sources.images import read_depth_raw  # noqa: E402
from slam.types import CameraIntrinsics  # noqa: E402

SHARED = ROOT.parent / "shared"
MODEL = SHARED / "models" / "yolox-nano" / "yolox_nano.onnx"
KITCHEN = SHARED / "data" / "7scenes-redkitchen"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100, help="frames to time")
    ap.add_argument("--threads", type=int, default=1, help="OpenCV threads")
    args = ap.parse_args()
    if not MODEL.exists() or not KITCHEN.exists():
        print(f"skipped: needs {MODEL} and {KITCHEN}")
        return 0
    cv2.setNumThreads(args.threads)
    cfg = load_config().semantics
    det = make_detector(f"onnx:{MODEL}", cfg)
    frames = [read_rgb(KITCHEN / f"frame-{i:06d}.color.jpg") for i in range(args.frames)]
    det.detect(frames[0], None, 0.0)  # warm-up

    det_ms, dets = [], []
    for i, rgb in enumerate(frames):
        t0 = time.perf_counter()
        d = det.detect(rgb, None, i / 30.0)
        det_ms.append((time.perf_counter() - t0) * 1e3)
        dets.append(d)

    tracker = BoxTracker(cfg.tracking)
    trk_ms, n_boxes, tracked = [], [], []
    for i, rgb in enumerate(frames):
        d = dets[i] if i % cfg.detection.every_n_frames == 0 else None
        t0 = time.perf_counter()
        out = tracker.update(rgb, d, i / 30.0)
        trk_ms.append((time.perf_counter() - t0) * 1e3)
        n_boxes.append(len(out))
        tracked.append(out.as_detections())

    K = np.loadtxt(KITCHEN / "camera-intrinsics.txt")
    cam = CameraIntrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2], 640, 480)
    lab_ms, obs, poses = [], {}, {}
    for i in range(0, args.frames, 10):
        depth = depth_mm_to_m(read_depth_raw(KITCHEN / f"frame-{i:06d}.depth.png"))
        t0 = time.perf_counter()
        obs[i] = label_keyframe_with_config(i, depth, cam, tracked[i], cfg)
        lab_ms.append((time.perf_counter() - t0) * 1e3)
        poses[i] = np.loadtxt(KITCHEN / f"frame-{i:06d}.pose.txt")
    t0 = time.perf_counter()
    pts, _ = fuse(obs, poses, cfg.labels.voxel_size_m)
    fuse_ms = (time.perf_counter() - t0) * 1e3
    live = LiveSemanticMap(cfg.labels.voxel_size_m, len(cfg.classes) + 1)  # as a run keeps it
    for k, o in obs.items():
        live.add(o, poses[k])
    moved = dict(poses)
    moved[0] = poses[0].copy()
    moved[0][0, 3] += 0.01
    t0 = time.perf_counter()
    live.reanchor(moved, cfg.labels.reanchor_tolerance_m)
    live.map()
    refuse_ms = (time.perf_counter() - t0) * 1e3

    def line(name, ms):
        ms = np.array(ms)
        return f"{name}: mean {ms.mean():.1f} ms, median {np.median(ms):.1f} ms, p95 {np.percentile(ms, 95):.1f} ms"

    print(f"{args.frames} frames of {KITCHEN.name} (640x480), cv2 threads={cv2.getNumThreads()}")
    print(line("onnx yolox-nano detect", det_ms), f"({np.mean([len(d) for d in dets]):.1f} boxes/frame)")
    print(line(f"median-flow tracking (detector every {cfg.detection.every_n_frames})", trk_ms),
          f"({np.mean(n_boxes):.1f} tracked boxes/frame)")
    print(line("label_keyframe (stride %d px, voxel %.2f m)" % (cfg.labels.pixel_stride, cfg.labels.voxel_size_m), lab_ms),
          f"({np.mean([len(o) for o in obs.values()]):.0f} points/keyframe)")
    print(f"fuse {len(obs)} keyframes: {fuse_ms:.1f} ms from scratch, {refuse_ms:.1f} ms to re-anchor the live map after one pose moved "
          f"({len(pts)} map points)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
