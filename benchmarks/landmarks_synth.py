"""Benchmark: object landmarks on a synthetic sequence with ground-truth boxes and poses, scored by `slam eval semantics`.

    python benchmarks/landmarks_synth.py SYNTH_DIR [--out runs/bench-landmarks-synth] [--every 5] [--set key=value ...]

SYNTH_DIR is a folder written by `slam synth` (e.g. `slam synth --out runs/synth200 --frames 200`).
Every `--every`-th frame is a keyframe with its ground-truth pose; its detections are the
generator's boxes (boxes.json, classes mapped by evaluation.semantic_class_aliases, score 0.9):
an oracle detector, so this measures segmentation, association and fusion alone. The
landmarks and the fused map are exported (landmarks.json, semantic_map.ply, with the
ground-truth trajectory as trajectory.tum) and evaluated against objects.json: landmark
precision, recall, median box-centre error, duplicates; per-point class accuracy and IoU.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("synth", type=Path)
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "bench-landmarks-synth")
    ap.add_argument("--every", type=int, default=5, help="keyframe every N frames")
    ap.add_argument("--set", dest="sets", action="append", default=[])
    args = ap.parse_args()

    from slam.config import load_configs
    from slam.evaluation.semantics import evaluate_semantics_run, format_semantics_evaluation
    from slam.export import export_semantics
    from slam.sources import open_dataset
    from slam.trajectory import write_tum
    from slam.types import Detections
    from semantics.labels import fuse, label_keyframe_with_config
    from semantics.landmarks import LandmarkMap, segment_objects

    cfg, tools = load_configs(overrides=args.sets)
    sc, alias = cfg.semantics, tools.evaluation.semantic_class_aliases
    src = open_dataset(args.synth, cfg)
    gt = src.ground_truth
    frames_boxes = json.loads((args.synth / "boxes.json").read_text())["frames"]
    lmap = LandmarkMap(cfg.landmarks, sc.classes)
    poses, observations = {}, {}
    t_label = t_land = 0.0
    for k, frame in enumerate(src):
        if k % args.every:
            continue
        boxes = [b for b in frames_boxes[k]["boxes"] if alias.get(b["class"], b["class"]) in sc.classes]
        xyxy = np.array([b["box_xyxy"] for b in boxes], np.float32).reshape(-1, 4)
        xyxy[:, 2:] += 1.0  # boxes.json is inclusive pixels; Detections are continuous
        det = Detections(xyxy, np.full(len(boxes), 0.9, np.float32),
                         np.array([sc.classes.index(alias.get(b["class"], b["class"])) for b in boxes], np.int64),
                         frame.stamp_s)
        poses[k] = gt.T_world_cam[k]
        t0 = time.perf_counter()
        observations[k] = label_keyframe_with_config(k, frame.depth_m, frame.camera, det, sc)
        t1 = time.perf_counter()
        lmap.update(k, segment_objects(observations[k], det, frame.camera, cfg.landmarks, cfg.depth_noise, cfg.landmarks.free_standing == "all"), poses)
        t_label += t1 - t0
        t_land += time.perf_counter() - t1
    points, dist = fuse(observations, poses, sc.labels.voxel_size_m)
    args.out.mkdir(parents=True, exist_ok=True)
    write_tum(args.out / "trajectory.tum", gt)
    export_semantics(args.out, lmap.landmarks(), points, dist, sc.classes, up_axis=cfg.landmarks.up_axis)
    print(format_semantics_evaluation(evaluate_semantics_run(args.out, args.synth, tools.evaluation, sc.classes)))
    n = len(poses)
    print(f"{n} keyframes; per keyframe: label {1e3 * t_label / n:.1f} ms, segment + associate {1e3 * t_land / n:.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
