"""The thesis' result tables (5.1-5.8) beside ours, written to docs/thesis-tables.md by one run with the shipped weights.

    nice -n 10 python benchmarks/thesis_tables.py --test T201 --test T202 --video VIDEO \
        [--out docs/thesis-tables.md] [--json OUT.json] [--tracking-json TRK.json] [--timing-frames 20]

T201, T202: held-out labelled houses (`slam synth --seed 201/202 --frames 150`, 320x240, the
settings of docs/ssd.md "Training and held-out seeds"); VIDEO: a held-out labelled video at
640x480, 15 Hz (`slam synth --out VIDEO --seed 301 --frames 400`). Nothing is trained.

- Tables 5.1-5.4 (detectors on still frames): every shipped network alone and the fusions of
  §4.1.2 (decision level with the fixed weight and with the learned class weights where
  `semantics/weights/A+B.fusion.json` exists; detection level as `--detector ssd:A,B` does it, one
  NMS over both networks' candidates, and, for comparison, NMS per network first and then over
  the union). VOC 11-point AP at IoU 0.5 over the classes with ground truth (boxes with both sides
  >= 12 px), detections down to score 0.01, as benchmarks/detector_comparison.py.
- Tables 5.5-5.8 (F-R-CNN-D with median-flow tracking on a video): benchmarks/tracking_comparison.py
  with `--detector frcnn:d --nms-before 0.3,0.1,0.05` (or its JSON, --tracking-json).
- Time: median wall and process CPU time of `detect()` per 640x480 keyframe, torch on one thread.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from compare import cpu_model  # noqa: E402
from detector_comparison import detect_times_ms  # noqa: E402
from semantics.detector import make_detector  # noqa: E402
from semantics.frcnn import ARCH_NAMES, ARCHS, FrcnnDetector  # noqa: E402
from semantics.fusion_weights import default_path, fitting_class_weights  # noqa: E402
from semantics.ssd import (  # noqa: E402
    ENCODING_NAMES,
    WEIGHTS_DIR,
    PostProcess,
    SsdNetwork,
    candidates_from_outputs,
    detections_from_outputs,
    fuse_decision,
    fuse_detections,
    resize_frame,
)
from slam.config import load_config, load_tools_config  # noqa: E402
from slam.evaluation.detections import evaluate_detections  # noqa: E402
from slam.labelled_frames import ground_truth_detections, read_labelled_folders  # noqa: E402
from slam.trajectory import write_text_atomic  # noqa: E402
from slam.types import Detections  # noqa: E402

from thesis_numbers import (  # noqa: E402
    T51_COLUMNS, T51_ROWS, T52, T53, T54, T55, T56, T57, T58, T58_MAP, THESIS_DATA,
)

SSDS = ("rgb", "depth_jet", "depth_overlay", "rgbd_input_fusion")
DECISION_PAIRS = (("rgb", "depth_jet"), ("rgb", "depth_overlay"))
DETECTION_PAIRS = (("depth_jet", "depth_overlay"), ("rgb", "depth_overlay"), ("rgb", "depth_jet"), ("rgb", "rgbd_input_fusion"))
EXTRA_LABELS = {"rgb_prime": "SSD-RGB'", "depth_init": "SSD-D (from SSD-RGB's weights)"}


def pct(x: float | None) -> str:
    return "-" if x is None or x != x else f"{100 * x:.2f}"


def num(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


class Still:
    """The held-out still frames, their ground truth and every network's outputs on them."""

    def __init__(self, tests: list[str], cfg, extra: dict[str, str], evaluation) -> None:
        self.cfg, s, self.evaluation = cfg, cfg.semantics, evaluation
        self.nets = {e: SsdNetwork(WEIGHTS_DIR / f"ssd_{e}.pt") for e in SSDS}
        self.nets.update({k: SsdNetwork(p) for k, p in extra.items() if p})
        self.labels = {**ENCODING_NAMES, **EXTRA_LABELS}
        self.classes = self.nets["rgb"].meta.class_names
        _, self.frames = read_labelled_folders(tests, cfg, self.classes)
        self.gt = ground_truth_detections(self.frames, 12.0)
        self.post = PostProcess(0.01, s.detection.nms_iou, s.network.ssd_top_k, s.network.max_detections)
        self.wh = [(f.rgb.shape[1], f.rgb.shape[0]) for f in self.frames]
        torch.set_num_threads(1)
        self.outputs = {e: [n.outputs(f.rgb, f.depth_m) for f in self.frames] for e, n in self.nets.items()}
        self.cands = {e: [candidates_from_outputs(l, p, self.nets[e].defaults, self.post, wh) for (l, p), wh in zip(o, self.wh)]
                      for e, o in self.outputs.items()}  # fmt: skip
        self.singles = {e: [self.nms(c) for c in cs] for e, cs in self.cands.items()}

    def nms(self, cand):
        from semantics.ssd import nms_detections

        return nms_detections(*cand, self.post.nms_iou, self.post.max_detections)

    def evaluate(self, dets):
        ev_cfg = self.evaluation
        preds = [Detections(np.asarray(b, np.float32).reshape(-1, 4), np.asarray(sc, np.float32), np.asarray(c, np.int64), f.stamp_s)
                 for (b, sc, c), f in zip(dets, self.frames)]  # fmt: skip
        return evaluate_detections(preds, self.gt, self.classes, ev_cfg.detection_iou_threshold, ev_cfg.detection_ap_method)

    def decision(self, a: str, b: str, weight):
        out = []
        for (la, pa), (lb, pb), wh in zip(self.outputs[a], self.outputs[b], self.wh):
            loc, p = fuse_decision(la, pa, lb, pb, weight)
            out.append(detections_from_outputs(loc, p, self.nets[a].defaults, self.post, wh))
        return out

    def detection(self, a: str, b: str, single_nms: bool):
        src = self.cands if single_nms else self.singles
        return [fuse_detections(x, y, self.post.nms_iou, self.post.max_detections) for x, y in zip(src[a], src[b])]


def measure_still(still: Still) -> dict:
    """label -> evaluation for every row of Tables 5.1-5.4 we can measure."""
    ev = {}
    L = still.labels
    for e in still.nets:
        ev[L[e]] = still.evaluate(still.singles[e])
    for k in ARCHS:
        det = FrcnnDetector(WEIGHTS_DIR / f"{k}.pt", still.cfg.semantics)
        ds = [det.detect(f.rgb, f.depth_m, f.stamp_s, score_threshold=0.01) for f in still.frames]
        ev[ARCH_NAMES[k]] = still.evaluate([(d.boxes_xyxy, d.scores, d.class_ids) for d in ds])
    extra = [("rgb", k) for k in EXTRA_LABELS if k in still.nets]
    for a, b in DECISION_PAIRS + tuple(p for p in extra if p[1] == "depth_init"):
        pair = f"{L[a]} and {L[b]}"
        ev[f"decision 0.5|{pair}"] = still.evaluate(still.decision(a, b, 0.5))
        wpath = default_path(still.nets[a].path, still.nets[b].path)
        if wpath.exists():
            w = fitting_class_weights(wpath, still.nets[a].path, still.nets[b].path, still.classes)
            ev[f"decision learned|{pair}"] = still.evaluate(still.decision(a, b, w))
    for a, b in DETECTION_PAIRS + tuple(extra):
        pair = f"{L[a]} and {L[b]}"
        ev[f"detection|{pair}"] = still.evaluate(still.detection(a, b, True))
        ev[f"detection per-network NMS first|{pair}"] = still.evaluate(still.detection(a, b, False))
    return ev


def timings(still: Still, n_frames: int, overrides: list[str]) -> list[tuple[str, float, float]]:
    """(detector, median wall ms, median CPU ms) of detect() per 640x480 keyframe, one thread."""
    frames = [resize_frame(f.rgb, f.depth_m, 640, 480) for f in still.frames[:n_frames]]
    specs = [(ENCODING_NAMES[e], f"ssd:{e}", []) for e in SSDS] + [(ARCH_NAMES[k], f"frcnn:{WEIGHTS_DIR / f'{k}.pt'}", []) for k in ARCHS]
    specs += [(f"decision {ENCODING_NAMES[a]} + {ENCODING_NAMES[b]}", f"ssd:{a},{b}", ["semantics.fusion.level=decision"]) for a, b in DECISION_PAIRS]
    specs += [(f"detection {ENCODING_NAMES[a]} + {ENCODING_NAMES[b]}", f"ssd:{a},{b}", ["semantics.fusion.level=detection"]) for a, b in DETECTION_PAIRS]
    out = []
    for label, spec, over in specs:
        det = make_detector(spec, load_config([], overrides + over).semantics)
        out.append((label, *detect_times_ms(det, frames)))
    return out


def tracking_results(args) -> dict:
    """tracking_comparison.py's JSON (its own --json path left out of the command it records)."""
    if args.tracking_json:
        doc = json.loads(Path(args.tracking_json).read_text())
        doc["command"] = doc["command"].split(" --json")[0]
        return doc
    import tracking_comparison

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "trk.json"
        tracking_comparison.main(["--video", args.video, "--detector", "frcnn:d", "--nms-before", "0.3,0.1,0.05", "--json", str(out)]
                                 + sum((["--set", s] for s in args.set), []))  # fmt: skip
        doc = json.loads(out.read_text())
        doc["command"] = doc["command"].split(" --json")[0]
        return doc


def table_51(ev, classes) -> list[str]:
    ours = {"F-R-CNN R[GB]-D": "F-R-CNN-R[GB]-D", "F-R-CNN lr=0.001": "F-R-CNN", "F-R-CNN-D lr=0.001": "F-R-CNN-D"}
    cols = " | ".join(T51_COLUMNS)
    out = ["## Table 5.1: Faster R-CNN family, AP % per class", "",
           f"| class | thesis: {cols.replace(' | ', ' | thesis: ')} | ours: {cols.replace(' | ', ' | ours: ')} | no counterpart because |",
           "| --- |" + " ---: |" * (2 * len(T51_COLUMNS)) + " --- |"]  # fmt: skip
    names = [c for c in T51_ROWS if c != "mAP"] + [c for c in classes if c not in T51_ROWS]
    for c in names + ["mAP"]:
        th = T51_ROWS.get(c)
        cells = [num(v) for v in th] if th else ["-"] * len(T51_COLUMNS)
        mine = []
        for col in T51_COLUMNS:
            e = ev.get(ours.get(col, ""))
            if e is None:
                mine.append("-")
            elif c == "mAP":
                mine.append(pct(e.mAP))
            else:
                mine.append(pct(e.per_class[c].ap) if c in e.per_class and e.per_class[c].n_ground_truth else "-")
        why = ("" if th and c in classes or c == "mAP" else
               "the synthetic houses have no such object (not in slam synth's class set)" if th else "not one of the thesis' 19 classes")
        out.append(f"| {c} | " + " | ".join(cells + mine) + f" | {why} |")
    out += ["", "Columns without a counterpart: R-CNN-D [46] is the dataset's published baseline (an R-CNN, not rebuilt here); "
            "lr=0.002: ours were trained at one learning rate (AdamW 0.01, docs/frcnn.md), so the lr=0.001 columns carry our only "
            "F-R-CNN and F-R-CNN-D. The thesis' mAP is over 19 classes, ours over our 16.", ""]  # fmt: skip
    return out


def table_52_54(ev) -> list[str]:
    out = ["## Table 5.2: SSDs, single networks, mAP %", "", "| network | thesis | ours | no counterpart because |", "| --- | ---: | ---: | --- |"]
    for name, th in T52.items():
        e = ev.get(name)
        why = "" if e else "no second SSD-RGB training seed here (issue 22's optional item, not done)"
        out.append(f"| {name} | {th:.2f} | {pct(e.mAP) if e else '-'} | {why} |")
    out.append(f"| SSD-R[GB]-D | - | {pct(ev['SSD-R[GB]-D'].mAP)} | no thesis row: the input fusion was tried on F-R-CNN only there |")
    if EXTRA_LABELS["depth_init"] in ev:
        out.append(f"| {EXTRA_LABELS['depth_init']} | - | {pct(ev[EXTRA_LABELS['depth_init']].mAP)} | the thesis' SSD-D is this one (fine-tuned from SSD-RGB); the row SSD-D above is ours from scratch (shipped) |")
    out += ["", "## Table 5.3: SSD fusions, mAP %", "",
            "| fusion level | networks | thesis | ours | no counterpart because |", "| --- | --- | ---: | ---: | --- |"]  # fmt: skip
    for (level, nets), th in T53.items():
        e = ev.get(f"{level}{' 0.5' if level == 'decision' else ''}|{nets}")
        why = "" if e else "no SSD-RGB' here (second seed not trained)"
        if level == "decision":
            why = "fixed weight, not learned (the thesis learned a class-specific relation and fine-tuned)"
        out.append(f"| {level}{' (weight 0.5)' if level == 'decision' else ' (one NMS)'} | {nets} | {th:.2f} | {pct(e.mAP) if e else '-'} | {why} |")
        if level == "decision" and f"decision learned|{nets}" in ev:
            out.append(f"| decision (class weights learned on seeds 203, 204) | {nets} | {th:.2f} | {pct(ev[f'decision learned|{nets}'].mAP)} | |")
    shown = {f"{lv}{' 0.5' if lv == 'decision' else ''}|{n}" for lv, n in T53} | {f"decision learned|{n}" for lv, n in T53 if lv == "decision"}
    extra = [k for k in ev if "|" in k and k not in shown]
    for k in extra:
        level, nets = k.split("|")
        label = {"decision 0.5": "decision (weight 0.5)", "decision learned": "decision (class weights learned on seeds 203, 204)",
                 "detection": "detection (one NMS)", "detection per-network NMS first": "detection (NMS per network, then over the union)"}[level]  # fmt: skip
        out.append(f"| {label} | {nets} | - | {pct(ev[k].mAP)} | no thesis row (ours in addition) |")
    out += ["", "## Table 5.4: all detectors, mAP %", "", "| networks | thesis | ours | no counterpart because |", "| --- | ---: | ---: | --- |"]
    for name, th in T54.items():
        e = ev.get("detection|SSD-RGB and SSD-D" if name == "SSD-RGB and SSD-D" else name)
        why = "" if e else "the dataset's published R-CNN baseline, not rebuilt"
        out.append(f"| {name} | {th:.2f} | {pct(e.mAP) if e else '-'} | {why} |")
    for name in ("SSD-D", "F-R-CNN-R[GB]-D", "SSD-R[GB]-D"):
        out.append(f"| {name} | - | {pct(ev[name].mAP)} | no thesis row in Table 5.4 (ours in addition) |")
    return out + [""]


def tracking_tables(trk: dict) -> list[str]:
    rs = {r["nms_before"]: r for r in trk["results"] if r["spec"] == "frcnn:d"}
    out = [f"## Tables 5.5-5.8: F-R-CNN-D with median-flow tracking, mAP %", "",
           f"Ours: `{trk['video']}`, {trk['frames']} frames {trk['size_px'][0]}x{trk['size_px'][1]}, {trk['ground_truth_boxes']} ground-truth boxes "
           f"(sides >= {trk['min_gt_px']:g} px), detector on every frame, detections down to score {trk['score_floor']:g}; "
           f"`{trk['command']}`.", "",
           "**Table 5.5** (no tracking, detector NMS threshold)", "", "| NMS threshold | thesis | ours |", "| ---: | ---: | ---: |"]  # fmt: skip
    for nms, th in T55.items():
        out.append(f"| {nms:g} | {th:.2f} | {pct(rs[nms]['mAP']['no tracking']) if nms in rs else '-'} |")
    out += ["", "**Table 5.6** (MF tracking, NMS after / before tracking)", "", "| NMS after | NMS before | thesis | ours |", "| --- | ---: | ---: | ---: |"]
    for (after, before), th in T56.items():
        key = "MF" if after is None else "MF + NMS after"
        v = rs[before]["mAP"].get(key) if before in rs else None
        out.append(f"| {'-' if after is None else f'{after:g}'} | {before:g} | {th:.2f} | {pct(v)} |")
    ws = list(T57[0.3])
    out += ["", "**Table 5.7** (MF + moving average over W frames, no NMS after)", "",
            "| | NMS before | " + " | ".join(f"W = {w}" for w in ws) + " |", "| --- | ---: |" + " ---: |" * len(ws)]  # fmt: skip
    for nms, row in T57.items():
        out.append(f"| thesis | {nms:g} | " + " | ".join(f"{row[w]:.2f}" for w in ws) + " |")
        if nms in rs:
            out.append(f"| ours | {nms:g} | " + " | ".join(pct(rs[nms]["mAP"].get(f"W={w}")) for w in ws) + " |")
    r = rs.get(0.3)
    out += ["", "**Table 5.8** (AP % per class, NMS 0.3 before tracking, W = 15)", "",
            "| class | thesis: no tracking | thesis: MF | thesis: MF + MA | ours: no tracking | ours: MF | ours: MF + MA | no counterpart because |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]  # fmt: skip
    ours_classes = list(r["ap"]["no tracking"]) if r else []
    for c in list(T58) + [c for c in ours_classes if c not in T58]:
        th = T58.get(c)
        mine = [pct(r["ap"][k].get(c)) for k in ("no tracking", "MF", "W=15")] if r and c in ours_classes else ["-"] * 3
        why = "" if th and c in ours_classes else ("not in this video's ground truth" if th else "not one of the thesis' 11 classes")
        out.append(f"| {c} | " + " | ".join([num(v) for v in th] if th else ["-"] * 3) + " | " + " | ".join(mine) + f" | {why} |")
    mine = [pct(r["mAP"][k]) for k in ("no tracking", "MF", "W=15")] if r else ["-"] * 3
    out.append("| **mAP** | " + " | ".join(f"{v:.2f}" for v in T58_MAP) + " | " + " | ".join(mine) + " | |")
    return out + [""]


def mapping_section(doc: dict) -> list[str]:
    """§5.2.3 (the thesis shows maps, no table): benchmarks/thesis_mapping.py's rows on the demo house."""
    out = ["## §5.2.3: 3D semantic mapping on the demo house (no thesis table: the thesis shows two rooms' maps)", "",
           f"`python benchmarks/thesis_mapping.py` on `{doc['cpu']}`: `slam demo`'s house (360 frames, 640x480), scored as "
           "`slam eval semantics` scores it.", "",
           "| setting | landmarks | precision | recall | median error, cm | duplicates | point class accuracy | mean IoU | chair IoU | ATE, cm | frames detected | run, s |",
           "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in doc["rows"]:
        out.append(f"| {r['setting']} | {r['landmarks']} | {100 * r['precision']:.1f} % | {100 * r['recall']:.1f} % | {100 * r['median_m']:.2f} | "
                   f"{r['duplicates']} | {100 * r['accuracy']:.1f} % | {100 * r['mean_iou']:.1f} % | {100 * r['chair_iou']:.1f} % | "
                   f"{100 * r['ate_m']:.2f} | {r['frames_detected']} | {r['wall_s']:.0f} |")  # fmt: skip
    return out + [""]


def orderings(ev, trk) -> list[str]:
    def m(k):
        return 100 * ev[k].mAP

    rows = [("F-R-CNN-D > F-R-CNN", m("F-R-CNN-D"), m("F-R-CNN")), ("SSD-D+ > SSD-D", m("SSD-D+"), m("SSD-D"))]
    for k in [k for k in ev if "|" in k and "SSD-RGB and" in k]:
        rows.append((f"{k.replace('|', ' ')} > SSD-RGB", m(k), m("SSD-RGB")))
    if "detection|SSD-RGB and SSD-RGB'" in ev:
        rows.append(("detection SSD-RGB + SSD-D > detection SSD-RGB + SSD-RGB' (depth beyond more boxes)", m("detection|SSD-RGB and SSD-D"), m("detection|SSD-RGB and SSD-RGB'")))
    if EXTRA_LABELS["depth_init"] in ev:
        rows.append(("SSD-D+ > SSD-D from SSD-RGB's weights", m("SSD-D+"), m(EXTRA_LABELS["depth_init"])))
    r = next((x for x in trk["results"] if x["spec"] == "frcnn:d" and x["nms_before"] == 0.3), None) if trk else None
    if r:
        rows.append(("F-R-CNN-D: MF tracking > no tracking (video, NMS 0.3)", 100 * r["mAP"]["MF"], 100 * r["mAP"]["no tracking"]))
        rows.append(("F-R-CNN-D: MF + moving average W = 15 > MF (video, NMS 0.3)", 100 * r["mAP"]["W=15"], 100 * r["mAP"]["MF"]))
    out = ["## The thesis' orderings", "", "| ordering | left % | right % | holds |", "| --- | ---: | ---: | --- |"]
    out += [f"| {name} | {a:.2f} | {b:.2f} | {'yes' if a > b else 'no'} ({a - b:+.2f}) |" for name, a, b in rows]
    return out + [""]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--test", action="append", required=True, help="held-out labelled still frames (repeatable)")
    ap.add_argument("--video", default=None, help="held-out labelled video for Tables 5.5-5.8")
    ap.add_argument("--tracking-json", default=None, help="tracking_comparison.py --detector frcnn:d JSON instead of running it")
    ap.add_argument("--rgb-prime", default=None, help="SSD-RGB' weights (a second training seed of SSD-RGB), for Tables 5.2, 5.3")
    ap.add_argument("--depth-init", default=None, help="SSD-D weights trained from SSD-RGB's (--init), beside the shipped SSD-D")
    ap.add_argument("--mapping-json", default=None, help="benchmarks/thesis_mapping.py --json output, for the §5.2.3 section")
    ap.add_argument("--out", default=str(ROOT / "docs" / "thesis-tables.md"))
    ap.add_argument("--json", default=None)
    ap.add_argument("--timing-frames", type=int, default=20)
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args(argv)
    cmd = "python benchmarks/thesis_tables.py " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    cfg = load_config([], args.set)
    t0 = time.time()
    still = Still(args.test, cfg, {"rgb_prime": args.rgb_prime, "depth_init": args.depth_init}, load_tools_config([], args.set).evaluation)
    ev = measure_still(still)
    times = timings(still, args.timing_frames, args.set)
    trk = tracking_results(args) if (args.video or args.tracking_json) else None
    n_gt = sum(len(g) for g in still.gt)
    sizes = sorted({f"{w}x{h}" for w, h in still.wh})
    a = still.nets["rgb"].meta.arch
    lines = ["# The thesis' result tables beside ours", "",
             f"Written by `{cmd}` ({time.time() - t0:.0f} s) on `{cpu_model()}`, load average {os.getloadavg()[0]:.1f} at the end.", "",
             f"- Thesis: Tables 5.1-5.4 on {THESIS_DATA['still']}; Tables 5.5-5.8 on {THESIS_DATA['video']}.",
             f"- Ours, Tables 5.1-5.4: synthetic houses (`slam synth`) {', '.join(args.test)}: {len(still.frames)} frames at {', '.join(sizes)}, "
             f"{n_gt} ground-truth boxes (sides >= 12 px) of {len(still.classes)} classes ({', '.join(still.classes)}); networks' input "
             f"{a.input_width_px}x{a.input_height_px}, trained from scratch on seeds 101-108 (docs/ssd.md, docs/frcnn.md); "
             "VOC 11-point AP at IoU 0.5, detections down to score 0.01.",
             "- Ours, detection-level fusion as `--detector ssd:A,B` runs it: both networks' candidates in one per-class NMS (§4.1.2.2); "
             "the rows 'NMS per network, then over the union' are the previous implementation, for comparison. Decision level: "
             "the fixed weight 0.5, and the per-class weights of `semantics/weights/A+B.fusion.json` (`slam learn-fusion` on seeds 203, 204; "
             "the combined network is not fine-tuned).", ""]  # fmt: skip
    lines += table_51(ev, still.classes) + table_52_54(ev)
    if trk:
        lines += tracking_tables(trk)
    else:
        lines += ["## Tables 5.5-5.8", "", "Not measured in this run (no --video).", ""]
    lines += ["## Detector time per keyframe", "", f"`detect()` on {len(still.frames[:args.timing_frames])} frames resized to 640x480 (a Kinect "
              f"keyframe), torch on one thread, pipeline thresholds; `{cpu_model()}`. Thesis: SSD testing at 42 frames/s on 2 GTX 1080Ti.", "",
              "| detector | ms / keyframe (median wall) | CPU ms / keyframe |", "| --- | ---: | ---: |"]  # fmt: skip
    lines += [f"| {name} | {w:.1f} | {c:.1f} |" for name, w, c in times] + [""]
    if args.mapping_json:
        lines += mapping_section(json.loads(Path(args.mapping_json).read_text()))
    lines += orderings(ev, trk)
    text = "\n".join(lines)
    write_text_atomic(args.out, text)
    print(text)
    if args.json:
        doc = {"command": cmd, "cpu": cpu_model(), "mAP": {k: e.mAP for k, e in ev.items()},
               "ap": {k: {c: e.per_class[c].ap for c in still.classes if e.per_class[c].n_ground_truth} for k, e in ev.items()},
               "timings_ms": {n: [w, c] for n, w, c in times}, "tracking": trk}  # fmt: skip
        write_text_atomic(args.json, json.dumps(doc, indent=1) + "\n")


if __name__ == "__main__":
    main()
