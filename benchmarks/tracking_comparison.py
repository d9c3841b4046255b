"""The thesis' tracking comparison (Tables 5.6-5.8) redone on a held-out synthetic video: mAP of the detections of every frame without tracking, with median-flow tracking and the update rule, and with a moving average over W frames; CPU time of tracking per frame.

    python benchmarks/tracking_comparison.py --video DIR [--detector SPEC ...] [--nms-before 0.3,0.45,0.1,0.05]
        [--nms-after 0.3] [--windows 5,10,15,20,25,50,100] [--score-floor 0.05] [--min-gt-px 24]
        [--frames N] [--json OUT.json] [--markdown OUT.md] [--set section.key=value ...]

DIR is a labelled video (`slam synth --out DIR --seed S` with a seed the shipped weights never
saw: they were trained on seeds 101-108, docs/ssd.md). As in the thesis (§4.2, §5.2.2) the
detector runs on every frame and the tracker fuses its boxes with the boxes tracked from the
previous frame (semantics.tracking.BoxTracker: median flow, then the update rule: a same-class
detection with IoU > 0.7 gains half the tracked score and replaces the tracked box, tracked boxes
no detection confirmed are halved). Conditions, per detector and NMS threshold of the detector
("before tracking"):

- no tracking: the detector's boxes of each frame;
- MF: the tracker's boxes scored by their update-rule score (W = 1);
- MF + NMS after tracking: the same with per-class NMS at --nms-after over the tracker's boxes of
  every frame, applied to the tracker's state (suppressed tracks end), Table 5.6;
- MF + moving average over W frames: the tracked boxes scored by the mean of their last W scores,
  Table 5.7 (slam.evaluation.tracking.moving_average_detections: one tracker run gives every W,
  since W does not change what is tracked; checked against a BoxTracker run with the default
  W = semantics.tracking.window_frames).

SPEC: a shipped network (`rgb`, `depth_jet`, `depth_overlay`, `rgbd_input_fusion`), a fusion
`decision:A,B` / `detection:A,B` (semantics.fusion.level), or a Faster R-CNN `frcnn:WEIGHTS`
(`frcnn:d`: the thesis' F-R-CNN-D, as in its Tables 5.5-5.8), built by semantics.detector.make_detector
like `--detector ssd:...`. The first detector gets every --nms-before value, Table 5.6 and the
per-class table (5.8); the others only the first value. Detections down to --score-floor (0.05 =
semantics.tracking.min_score, the threshold py-faster-rcnn evaluates F-R-CNN at; lower boxes would
not survive a tracker step) feed both the no-tracking rows and the trackers.

mAP: VOC AP at IoU 0.5 (evaluation.detection_iou_threshold, evaluation.detection_ap_method: 11-point as the thesis)
over the classes with ground truth, on every frame, against the generator's boxes.json (boxes of
the detector's classes with both sides >= --min-gt-px: 24 px of a 640x480 frame, the same
fraction of the image as detector_comparison.py's 12 px of 320x240). Time: wall time per frame of
`BoxTracker.update` (median flow of every track + update rule) and of `detect()`, one thread.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from semantics.boxes import batched_nms  # noqa: E402
from semantics.detector import make_detector  # noqa: E402
from semantics.ssd import ENCODING_NAMES  # noqa: E402
from semantics.tracking import BoxTracker, to_grey  # noqa: E402
from slam.config import load_config, load_tools_config  # noqa: E402
from slam.evaluation.detections import DetectionEvaluation, evaluate_detections  # noqa: E402
from slam.evaluation.tracking import ground_truth_detections, moving_average_detections  # noqa: E402
from slam.sources import open_dataset  # noqa: E402
from slam.atomic_files import write_text_atomic  # noqa: E402
from slam.types import Detections, TrackedBoxes  # noqa: E402


def detector_label(spec: str) -> str:
    """SSD-RGB, decision(SSD-RGB, SSD-D), ... for a SPEC."""
    level, sep, pair = spec.partition(":")
    if level == "frcnn":
        from semantics.frcnn import ARCH_NAMES, resolve_weights

        return ARCH_NAMES.get(resolve_weights(pair).stem, pair)
    if sep:
        a, b = pair.split(",")
        return f"{level} {ENCODING_NAMES[a]} + {ENCODING_NAMES[b]}"
    return ENCODING_NAMES[spec]


def detector_for(spec: str, cfg, score_floor: float, nms_iou: float):
    level, sep, pair = spec.partition(":")
    sc = cfg.semantics
    over = {"detection": sc.detection.model_copy(update={"score_threshold": score_floor, "nms_iou": nms_iou})}
    if level == "frcnn":  # a Faster R-CNN (docs/frcnn.md), e.g. frcnn:d, the thesis' F-R-CNN-D
        return make_detector(spec, sc.model_copy(update=over))
    if sep:
        over["fusion"] = sc.fusion.model_copy(update={"level": level})
    return make_detector(f"ssd:{pair if sep else spec}", sc.model_copy(update=over))


class NmsAfterTracking:
    """A BoxTracker whose boxes go through per-class NMS (by update-rule score) after every
    update; suppressed boxes leave the tracker (thesis Table 5.6, "NMS after tracking")."""

    def __init__(self, tracker: BoxTracker, iou: float) -> None:
        self.tracker, self.iou = tracker, iou

    def update(self, grey: np.ndarray, dets: Detections, stamp_s: float) -> TrackedBoxes:
        out = self.tracker.update(grey, dets, stamp_s)
        if not out.boxes:
            return out
        raw = out.as_detections(use_average=False)
        keep = sorted(int(i) for i in batched_nms(raw.boxes_xyxy, raw.scores, raw.class_ids, self.iou))
        ids = {out.boxes[i].track_id for i in keep}
        self.tracker.tracks = [t for t in self.tracker.tracks if t.track_id in ids]
        return TrackedBoxes(out.stamp_s, tuple(out.boxes[i] for i in keep))


@dataclass
class Condition:
    """One detector at one NMS threshold, with its trackers and what they produced."""

    spec: str
    nms_before: float
    detector: object
    trackers: dict  # name -> tracker (update(grey, dets, stamp) -> TrackedBoxes)
    raw: list = field(default_factory=list)  # Detections per frame
    tracked: dict = field(default_factory=dict)  # name -> [TrackedBoxes per frame]
    ms_track: dict = field(default_factory=dict)  # name -> [ms per frame]
    ms_detect: list = field(default_factory=list)


def pct(x: float) -> str:
    return "-" if x != x else f"{100 * x:.2f}"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--video", required=True, help="held-out labelled video folder (slam synth output)")
    ap.add_argument("--detector", action="append", default=None, help="rgb | depth_jet | ... | decision:A,B | detection:A,B (repeatable; default rgb)")
    ap.add_argument("--nms-before", default="0.3,0.45,0.1,0.05", help="detector NMS IoU thresholds (all for the first detector; the others, the BoxTracker check and Table 5.8 use the first)")
    ap.add_argument("--nms-after", type=float, default=0.3, help="NMS IoU over the tracked boxes (Table 5.6)")
    ap.add_argument("--windows", default="5,10,15,20,25,50,100", help="moving-average windows W, frames")
    ap.add_argument("--score-floor", type=float, default=0.05, help="detections below this score are dropped")
    ap.add_argument("--min-gt-px", type=float, default=24.0, help="ground-truth boxes narrower or lower than this (px) are left out")
    ap.add_argument("--frames", type=int, default=0, help="only the first N frames (0 = all)")
    ap.add_argument("--json", default=None, help="also write the results here")
    ap.add_argument("--markdown", default=None, help="also write the tables here")
    ap.add_argument("--set", action="append", default=[], help="config override section.key=value")
    args = ap.parse_args(argv)

    cfg = load_config([], args.set)
    s, ev_cfg = cfg.semantics, load_tools_config([], args.set).evaluation
    specs = args.detector or ["rgb"]
    nms_list = [float(v) for v in args.nms_before.split(",")]
    windows = [int(v) for v in args.windows.split(",")]
    default_w = s.tracking.window_frames
    torch.set_num_threads(1)

    def tracker(w: int) -> BoxTracker:
        return BoxTracker(s.tracking.model_copy(update={"window_frames": w}))

    conds: list[Condition] = []
    for k, spec in enumerate(specs):
        for nms in nms_list if k == 0 else nms_list[:1]:
            trk = {"MF": tracker(1)}
            if k == 0:
                trk["MF + NMS after"] = NmsAfterTracking(tracker(1), args.nms_after)
            if k == 0 and nms == nms_list[0]:
                trk[f"MF + MA (BoxTracker, W = {default_w})"] = tracker(default_w)
            conds.append(Condition(spec, nms, detector_for(spec, cfg, args.score_floor, nms), trk))
    classes = conds[0].detector.class_names
    assert all(c.detector.class_names == classes for c in conds), "all detectors need the same classes"

    video = Path(args.video)
    source = open_dataset(video, cfg)
    t_start = time.time()
    stamps, wh = [], None
    for n, frame in enumerate(source):
        if args.frames and n >= args.frames:
            break
        wh = (frame.rgb.shape[1], frame.rgb.shape[0])
        grey = to_grey(frame.rgb)
        for c in conds:
            t0 = time.perf_counter()
            dets = c.detector.detect(frame.rgb, frame.depth_m, frame.stamp_s)
            c.ms_detect.append(1000.0 * (time.perf_counter() - t0))
            c.raw.append(dets)
            for name, t in c.trackers.items():
                t0 = time.perf_counter()
                out = t.update(grey, dets, frame.stamp_s)
                c.ms_track.setdefault(name, []).append(1000.0 * (time.perf_counter() - t0))
                c.tracked.setdefault(name, []).append(out)
        stamps.append(frame.stamp_s)
        if (n + 1) % 200 == 0:
            print(f"  {n + 1} frames, {time.time() - t_start:.0f} s", flush=True)
    tol = load_tools_config([], args.set).training.labels_stamp_tolerance_s
    gt = [g for g in ground_truth_detections(video / "boxes.json", classes, args.min_gt_px)
          if stamps and stamps[0] - tol <= g.stamp_s <= stamps[-1] + tol]  # fmt: skip
    n_gt = sum(len(g) for g in gt)

    def ev(preds) -> DetectionEvaluation:
        return evaluate_detections(preds, gt, classes, ev_cfg.detection_iou_threshold, ev_cfg.detection_ap_method, tol)

    # every condition's evaluations: name -> DetectionEvaluation
    results = []
    for c in conds:
        r = {"spec": c.spec, "detector": detector_label(c.spec), "nms_before": c.nms_before, "eval": {}}
        r["eval"]["no tracking"] = ev(c.raw)
        r["eval"]["MF"] = ev(moving_average_detections(c.tracked["MF"], 1))
        if "MF + NMS after" in c.trackers:
            r["eval"]["MF + NMS after"] = ev([t.as_detections(use_average=False) for t in c.tracked["MF + NMS after"]])
        for w in windows:
            r["eval"][f"W={w}"] = ev(moving_average_detections(c.tracked["MF"], w))
        check = f"MF + MA (BoxTracker, W = {default_w})"
        if check in c.trackers:  # the offline moving average is the tracker's own
            direct = [t.as_detections(use_average=True) for t in c.tracked[check]]
            offline = moving_average_detections(c.tracked["MF"], default_w)
            same = all(len(a) == len(b) and np.allclose(a.scores, b.scores, atol=1e-6) and np.array_equal(a.boxes_xyxy, b.boxes_xyxy)
                       for a, b in zip(direct, offline))  # fmt: skip
            if not same:
                sys.exit(f"moving average over {default_w} frames differs from BoxTracker's own avg_score")
            r["checked_window"] = default_w
        r["ms_detect_median"] = float(np.median(c.ms_detect))
        r["ms_track"] = {k: {"median": float(np.median(v)), "mean": float(np.mean(v)), "p95": float(np.percentile(v, 95))}
                         for k, v in c.ms_track.items()}  # fmt: skip
        r["detections_per_frame"] = float(np.mean([len(d) for d in c.raw]))
        r["tracked_per_frame"] = {k: float(np.mean([len(t) for t in v])) for k, v in c.tracked.items()}
        results.append(r)

    lines = []
    say = lines.append
    load = os.getloadavg()
    say(f"{len(stamps)} frames ({wh[0]}x{wh[1]}) of `{video}`; {n_gt} ground-truth boxes (sides >= {args.min_gt_px:g} px) "
        f"of {sum(1 for c in classes if any((g.class_ids == classes.index(c)).any() for g in gt))} classes; detections "
        f"down to score {args.score_floor:g}, detector on every frame; mAP: VOC {ev_cfg.detection_ap_method} AP at IoU "
        f"{ev_cfg.detection_iou_threshold:g}, %. Load average at the end {load[0]:.1f} on {os.cpu_count()} CPUs, {platform.processor() or platform.machine()}.")  # fmt: skip
    prim = [r for r in results if r["spec"] == specs[0]]
    say("")
    say(f"**Table 5.6 (NMS before and after tracking), {prim[0]['detector']}**: mAP %")
    say("")
    say(f"| NMS before tracking | no tracking | MF, no NMS after | MF, NMS {args.nms_after:g} after |")
    say("| ---: | ---: | ---: | ---: |")
    for r in prim:
        e = r["eval"]
        say(f"| {r['nms_before']:g} | {pct(e['no tracking'].mAP)} | {pct(e['MF'].mAP)} | {pct(e['MF + NMS after'].mAP)} |")
    say("")
    say(f"**Table 5.7 (moving average over W frames, no NMS after tracking)**: mAP %; W = 1 is MF alone; bold: the best of the row")
    say("")
    say("| detector | NMS before | no tracking | W = 1 | " + " | ".join(f"W = {w}" for w in windows) + " |")
    say("| --- | ---: | ---: | ---: |" + " ---: |" * len(windows))
    for r in results:
        e = r["eval"]
        keys = ["no tracking", "MF"] + [f"W={w}" for w in windows]
        best = max(keys, key=lambda k: e[k].mAP)  # bold: the best of the row
        cells = [f"**{pct(e[k].mAP)}**" if k == best else pct(e[k].mAP) for k in keys]
        say(f"| {r['detector']} | {r['nms_before']:g} | " + " | ".join(cells) + " |")
    w8 = 15 if 15 in windows else windows[0]
    r8 = next((r for r in prim if r["nms_before"] == 0.3), prim[0])
    say("")
    say(f"**Table 5.8 (AP % per class), {r8['detector']}, NMS {r8['nms_before']:g} before tracking, W = {w8}**")
    say("")
    say(f"| class | GT boxes | no tracking | MF | MF + MA (W = {w8}) |")
    say("| --- | ---: | ---: | ---: | ---: |")
    e = r8["eval"]
    for c in classes:
        n = e["no tracking"].per_class[c].n_ground_truth
        if n:
            say(f"| {c} | {n} | {pct(e['no tracking'].per_class[c].ap)} | {pct(e['MF'].per_class[c].ap)} | {pct(e[f'W={w8}'].per_class[c].ap)} |")
    say(f"| **mAP** | {n_gt} | {pct(e['no tracking'].mAP)} | {pct(e['MF'].mAP)} | {pct(e[f'W={w8}'].mAP)} |")
    say("")
    say("**Time per frame** (ms, one thread; tracking = `BoxTracker.update` on the grey frame: median flow of every track + update rule)")
    say("")
    say("| detector | NMS before | detections / frame | detect() median | tracker | tracked boxes / frame | tracking median | mean | p95 |")
    say("| --- | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: |")
    for r in results:
        for k, t in r["ms_track"].items():
            say(f"| {r['detector']} | {r['nms_before']:g} | {r['detections_per_frame']:.1f} | {r['ms_detect_median']:.1f} | {k} | "
                f"{r['tracked_per_frame'][k]:.1f} | {t['median']:.1f} | {t['mean']:.1f} | {t['p95']:.1f} |")
    checked = [r for r in results if "checked_window" in r]
    if checked:
        say("")
        say(f"The moving average computed from the W = 1 run equals BoxTracker's own `avg_score` with W = {checked[0]['checked_window']} "
            f"on every frame ({checked[0]['detector']}, NMS {checked[0]['nms_before']:g}).")
    text = "\n".join(lines)
    print("\n" + text)
    cmd = "python benchmarks/tracking_comparison.py " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    if args.markdown:
        write_text_atomic(args.markdown, f"Command: `{cmd}`\n\n{text}\n")
        print(f"\nwritten to {args.markdown}")
    if args.json:
        doc = {
            "command": cmd, "video": str(video), "frames": len(stamps), "size_px": list(wh), "ground_truth_boxes": n_gt,
            "classes": list(classes), "min_gt_px": args.min_gt_px, "score_floor": args.score_floor, "nms_after": args.nms_after,
            "ap_method": ev_cfg.detection_ap_method, "iou": ev_cfg.detection_iou_threshold, "windows": windows,
            "results": [{**{k: v for k, v in r.items() if k != "eval"},
                         "mAP": {k: e.mAP for k, e in r["eval"].items()},
                         "ap": {k: {c: e.per_class[c].ap for c in classes if e.per_class[c].n_ground_truth} for k, e in r["eval"].items()}}
                        for r in results],
        }  # fmt: skip
        write_text_atomic(args.json, json.dumps(doc, indent=1) + "\n")
        print(f"written to {args.json}")


if __name__ == "__main__":
    main()
