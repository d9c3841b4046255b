"""The thesis' SSD comparison (Tables 5.2-5.4) redone on a held-out synthetic set: mAP of each network and of the fusions, and CPU time per keyframe.

    python benchmarks/detector_comparison.py --test DIR [--test DIR2 ...] [--weights-dir semantics/weights]
                                             [--json OUT.json] [--timing-frames 50]

DIR are labelled folders (slam synth output, see slam/labelled_frames.py) the weights never saw.
Every network in the weights folder (ssd_<encoding>.pt, and the Faster R-CNNs frcnn.pt,
frcnn_d.pt, frcnn_rgbd_input.pt of docs/frcnn.md) is evaluated alone; then the fusions of
§4.1.2 of the pairs present: decision level (weighted average per default box,
semantics.fusion.decision_weight) of SSD-RGB with SSD-D and with SSD-D+, detection level (NMS over
the union) of SSD-RGB with SSD-D, with SSD-D+, with R[GB]-D, and of SSD-D with SSD-D+.

mAP: VOC AP at IoU 0.5 (evaluation.detection_iou_threshold, evaluation.detection_ap_method: 11-point as the thesis)
over the classes with ground truth, from detections down to score 0.01 (so the whole
precision-recall curve counts), top 200 per class, at most 100 per frame, on the frames at
their own resolution (the detectors resize them). Ground truth: every box of the weights'
classes whose sides are at least --min-gt-px (12) pixels of the test image. Time: median wall time of `detect()` per keyframe resized to --timing-size (640x480: resize,
encoding, network, NMS at the pipeline's score threshold) with torch.set_num_threads(1), one core; beside it
the median CPU time of the process per keyframe (the same work, less sensitive to other load on the machine).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from semantics.detector import make_detector  # noqa: E402
from semantics.frcnn import ARCH_NAMES, ARCHS, FrcnnDetector  # noqa: E402
from semantics.ssd import (  # noqa: E402
    ENCODING_NAMES,
    WEIGHTS_DIR,
    PostProcess,
    SsdNetwork,
    detections_from_outputs,
    fuse_decision,
    fuse_detections,
    resize_frame,
)
from slam.config import load_config, load_tools_config  # noqa: E402
from slam.evaluation.detections import evaluate_detections  # noqa: E402
from slam.labelled_frames import ground_truth_detections, read_labelled_folders  # noqa: E402
from slam.types import Detections  # noqa: E402

SINGLE_ORDER = ("rgb", "depth_jet", "depth_overlay", "rgbd_input_fusion")
FUSIONS = [  # (level, network a, network b), as in Table 5.3
    ("decision", "rgb", "depth_jet"),
    ("decision", "rgb", "depth_overlay"),
    ("detection", "depth_jet", "depth_overlay"),
    ("detection", "rgb", "rgbd_input_fusion"),
    ("detection", "rgb", "depth_overlay"),
    ("detection", "rgb", "depth_jet"),
]


def wh_text(frames) -> str:
    return ", ".join(sorted({f"{f.rgb.shape[1]}x{f.rgb.shape[0]}" for f in frames}))


def detect_times_ms(det, frames: list, warmup: int = 3) -> tuple[float, float]:
    """(median wall ms, median CPU ms of this process) of `det.detect` per (rgb, depth) frame, on
    one torch thread, after `warmup` untimed frames."""
    torch.set_num_threads(1)
    for rgb, depth in frames[:warmup]:
        det.detect(rgb, depth, 0.0)
    wall, cpu = [], []
    for rgb, depth in frames:
        t0, c0 = time.perf_counter(), time.process_time()
        det.detect(rgb, depth, 0.0)
        wall.append((time.perf_counter() - t0) * 1000.0)
        cpu.append((time.process_time() - c0) * 1000.0)
    return float(np.median(wall)), float(np.median(cpu))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--test", action="append", required=True, help="held-out labelled folder (repeatable)")
    ap.add_argument("--weights-dir", default=str(WEIGHTS_DIR))
    ap.add_argument("--json", default=None, help="also write the results here")
    ap.add_argument("--timing-frames", type=int, default=50)
    ap.add_argument("--timing-size", default="640x480", help="frames are resized to WxH for the timing (a Kinect keyframe)")
    ap.add_argument("--min-gt-px", type=float, default=12.0, help="ground-truth boxes narrower or lower than this (test image px) are left out")
    ap.add_argument("--set", action="append", default=[], help="config override section.key=value")
    args = ap.parse_args()

    cfg = load_config([], args.set)
    s, ev_cfg = cfg.semantics, load_tools_config([], args.set).evaluation
    wdir = Path(args.weights_dir)
    nets = {e: SsdNetwork(wdir / f"ssd_{e}.pt") for e in SINGLE_ORDER if (wdir / f"ssd_{e}.pt").exists()}
    frcnns = {k: FrcnnDetector(wdir / f"{k}.pt", s) for k in ARCHS if (wdir / f"{k}.pt").exists()}
    if not nets and not frcnns:
        sys.exit(f"no ssd_<encoding>.pt or frcnn*.pt in {wdir}")
    metas = [n.meta for n in nets.values()] + [d.meta for d in frcnns.values()]
    classes = metas[0].class_names
    assert all(m.class_names == classes for m in metas), "all networks need the same classes"
    a = metas[0].arch
    names, frames = read_labelled_folders(args.test, cfg, classes)  # at their own resolution
    gt = ground_truth_detections(frames, args.min_gt_px)
    n_gt = sum(len(g) for g in gt)
    print(f"{len(frames)} held-out frames ({wh_text(frames)}) from {', '.join(args.test)}; {n_gt} ground-truth boxes "
          f"(sides >= {args.min_gt_px:g} px) of {len(classes)} classes; networks' input {a.input_width_px}x{a.input_height_px}")

    post = PostProcess(0.01, s.detection.nms_iou, s.network.ssd_top_k, s.network.max_detections)
    wh = [(f.rgb.shape[1], f.rgb.shape[0]) for f in frames]
    torch.set_num_threads(1)
    outputs = {e: [n.outputs(f.rgb, f.depth_m) for f in frames] for e, n in nets.items()}
    singles = {e: [detections_from_outputs(l, p, nets[e].defaults, post, sz) for (l, p), sz in zip(outs, wh)]
               for e, outs in outputs.items()}  # fmt: skip

    def evaluate(dets: list[tuple[np.ndarray, np.ndarray, np.ndarray]]):
        preds = [Detections(np.asarray(b, np.float32).reshape(-1, 4), np.asarray(sc, np.float32), np.asarray(c, np.int64), f.stamp_s)
                 for (b, sc, c), f in zip(dets, frames)]  # fmt: skip
        return evaluate_detections(preds, gt, classes, ev_cfg.detection_iou_threshold, ev_cfg.detection_ap_method)

    rows = []  # (level, networks, spec, evaluation)
    for e in nets:
        rows.append(("single", ENCODING_NAMES[e], e, evaluate(singles[e])))
    for k, det in frcnns.items():  # the Faster R-CNNs, down to score 0.01 as the SSDs
        ds = [det.detect(f.rgb, f.depth_m, f.stamp_s, score_threshold=0.01) for f in frames]
        rows.append(("single", ARCH_NAMES[k], f"frcnn:{wdir / f'{k}.pt'}", evaluate([(d.boxes_xyxy, d.scores, d.class_ids) for d in ds])))
    for level, ea, eb in FUSIONS:
        if ea not in nets or eb not in nets:
            continue
        if level == "decision":
            dets = []
            for (la, pa), (lb, pb), sz in zip(outputs[ea], outputs[eb], wh):
                l, p = fuse_decision(la, pa, lb, pb, s.fusion.decision_weight)
                dets.append(detections_from_outputs(l, p, nets[ea].defaults, post, sz))
        else:
            dets = [fuse_detections(da, db, s.detection.nms_iou, s.network.max_detections) for da, db in zip(singles[ea], singles[eb])]
        rows.append((level, f"{ENCODING_NAMES[ea]} and {ENCODING_NAMES[eb]}", f"{ea},{eb}", evaluate(dets)))

    # time per keyframe on one core, through the detector interface (pipeline thresholds)
    n_t = min(args.timing_frames, len(frames))
    tw, th = (int(v) for v in args.timing_size.split("x"))
    timing = [resize_frame(f.rgb, f.depth_m, tw, th) for f in frames[:n_t]]
    times_ms, cpu_ms = {}, {}
    for level, label, spec, _ in rows:
        over = [f"semantics.fusion.level={level}"] if level != "single" else []
        full = spec if spec.startswith("frcnn:") else f"ssd:{','.join(str(wdir / f'ssd_{e}.pt') for e in spec.split(','))}"
        det = make_detector(full, load_config([], args.set + over).semantics)
        # CPU time is this process's: robust to other load on the machine
        times_ms[label + level], cpu_ms[label + level] = detect_times_ms(det, timing)

    present = [c for c in classes if any(r[3].per_class[c].n_ground_truth for r in rows[:1])]
    print(f"\nmAP (VOC {ev_cfg.detection_ap_method}, IoU {ev_cfg.detection_iou_threshold}) on {len(frames)} frames; ms per {args.timing_size} keyframe on 1 core\n")
    print(f"| fusion | networks | mAP % | ms/frame | CPU ms/frame |")
    print("| --- | --- | ---: | ---: | ---: |")
    for level, label, _, ev in rows:
        print(f"| {'-' if level == 'single' else level} | {label} | {100 * ev.mAP:.2f} | {times_ms[label + level]:.1f} | {cpu_ms[label + level]:.1f} |")
    print("\nAP % per class\n")
    print("| class | GT boxes | " + " | ".join(f"{lv[:3] + ' ' if lv != 'single' else ''}{lb}" for lv, lb, _, _ in rows) + " |")
    print("| --- | ---: |" + " ---: |" * len(rows))
    for c in present:
        n = rows[0][3].per_class[c].n_ground_truth
        print(f"| {c} | {n} | " + " | ".join(f"{100 * r[3].per_class[c].ap:.1f}" for r in rows) + " |")
    if args.json:
        doc = {
            "test": args.test, "frames": len(frames), "ground_truth_boxes": n_gt, "classes": list(classes),
            "input_px": [a.input_width_px, a.input_height_px], "min_gt_px": args.min_gt_px, "ap_method": ev_cfg.detection_ap_method, "iou": ev_cfg.detection_iou_threshold,
            "results": [{"level": lv, "networks": lb, "spec": sp, "mAP": ev.mAP, "ms_per_keyframe_1_core": times_ms[lb + lv], "cpu_ms_per_keyframe": cpu_ms[lb + lv], "timing_size": args.timing_size,
                         "ap": {c: ev.per_class[c].ap for c in present}} for lv, lb, sp, ev in rows],
            "weights": {**{e: n.meta.training for e, n in nets.items()}, **{k: d.meta.training for k, d in frcnns.items()}},
        }  # fmt: skip
        Path(args.json).write_text(json.dumps(doc, indent=1) + "\n")
        print(f"\nwritten to {args.json}")


if __name__ == "__main__":
    main()
