"""Benchmark: object landmarks on 7-Scenes redkitchen with the ONNX detector and ground-truth poses.

    python benchmarks/landmarks_kitchen.py [--every 10] [--set key=value ...]

ONNX YOLOX-nano every `semantics.detection.every_n_frames` frames, median flow between, a keyframe
every `--every` frames (labelled points, object segmentation, landmark association with the
frame's ground-truth pose), over frames 0-150 and 900-999 (the start and the end of the loop).
Prints the confirmed landmarks and the time per keyframe of labelling, segmentation and
association (the detector and the tracker are timed apart).

Counted by looking at the frames: 0-150 show the dining table, a mug on it, the chair beside
it on the left and the chair behind it (the front chair's back only at the bottom edge of
frames 0-20); 900-999 show the table, the mug and a second small cup on it, the two chairs
behind it, the left chair at the edge from frame 970 and two screens on the wall. Expected:
1 table, 2 cups, 3 chairs, 2 screens (monitor), the start's table, mug and chairs re-observed
at the end by the same landmarks.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

DATA = REPO.parent / "shared" / "data" / "7scenes-redkitchen"
MODEL = REPO.parent / "shared" / "models" / "yolox-nano" / "yolox_nano.onnx"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--every", type=int, default=10, help="keyframe every N frames")
    ap.add_argument("--set", dest="sets", action="append", default=["landmarks.up_axis=none"])
    args = ap.parse_args()

    from slam.config import load_config
    from slam.sources.base import depth_mm_to_m
    from slam.sources.images import read_depth_raw, read_rgb
    from slam.types import CameraIntrinsics
    from semantics.detector import make_detector
    from semantics.labels import label_keyframe_with_config
    from semantics.landmarks import LandmarkMap, segment_objects
    from semantics.tracking import BoxTracker

    cfg = load_config(overrides=args.sets)
    sc = cfg.semantics
    cam = CameraIntrinsics(585.0, 585.0, 320.0, 240.0, 640, 480)
    det = make_detector(f"onnx:{MODEL}", sc)
    lmap = LandmarkMap(cfg.landmarks, sc.classes)
    poses: dict[int, np.ndarray] = {}
    t = {"detect": 0.0, "track": 0.0, "label": 0.0, "segment": 0.0, "associate": 0.0}
    n_kf = 0
    for frames in (range(151), range(900, 1000)):
        tracker = BoxTracker(sc.tracking)
        for i in frames:
            rgb = read_rgb(DATA / f"frame-{i:06d}.color.jpg")
            t0 = time.perf_counter()
            d = det.detect(rgb, None, i / 30) if i % sc.detection.every_n_frames == 0 else None
            t1 = time.perf_counter()
            boxes = tracker.update(rgb, d, i / 30)
            t2 = time.perf_counter()
            t["detect"] += t1 - t0
            t["track"] += t2 - t1
            if i % args.every:
                continue
            depth = depth_mm_to_m(read_depth_raw(DATA / f"frame-{i:06d}.depth.png"))
            poses[i] = np.loadtxt(DATA / f"frame-{i:06d}.pose.txt")
            t3 = time.perf_counter()
            kobs = label_keyframe_with_config(i, depth, cam, boxes.as_detections(), sc)
            t4 = time.perf_counter()
            objs = segment_objects(kobs, boxes, cam, cfg.landmarks, cfg.depth_noise, cfg.landmarks.free_standing == "all")
            t5 = time.perf_counter()
            lmap.update(i, objs, poses)
            t6 = time.perf_counter()
            t["label"] += t4 - t3
            t["segment"] += t5 - t4
            t["associate"] += t6 - t5
            n_kf += 1
    print(f"{'id':>3} {'class':<10} {'conf':>5} {'obs':>4}  centroid (world, m)      keyframes")
    for lm in lmap.landmarks():
        kf = lm.keyframes
        print(f"{lm.id:>3} {lm.class_name:<10} {lm.confidence:5.2f} {lm.n_observations:>4}  "
              f"{np.array2string(lm.centroid_m, precision=2):<24} {kf[0]}..{kf[-1]} ({len(kf)})")
    counts = {}
    for lm in lmap.landmarks():
        counts[lm.class_name] = counts.get(lm.class_name, 0) + 1
    print("confirmed landmarks per class:", dict(sorted(counts.items())))
    expected = {"table": 1, "cup": 2, "chair": 3, "monitor": 2}
    missed = {c: counts.get(c, 0) for c, n in expected.items() if counts.get(c, 0) != n}
    print("expected", expected, "->", "met" if not missed else f"MISSED {missed}")
    print(f"{n_kf} keyframes; per keyframe: label {1e3 * t['label'] / n_kf:.1f} ms, segment "
          f"{1e3 * t['segment'] / n_kf:.1f} ms, associate {1e3 * t['associate'] / n_kf:.1f} ms; "
          f"detector {1e3 * t['detect']:.0f} ms and tracker {1e3 * t['track']:.0f} ms in all")
    return 1 if missed else 0


if __name__ == "__main__":
    raise SystemExit(main())
