"""Benchmark: the thesis' mapping setting (§5.2.3, `--config thesis-mapping`) on the demo house, beside the default detector.

    nice -n 5 python benchmarks/thesis_mapping.py [--out runs/bench-thesis-mapping] [--set section.key=value ...]

`slam demo`'s sequence (generated once, reused; 360 frames, 640x480) run four times:

- default: `slam demo`'s setting, `--detector ssd:rgb`, the detector every
  `semantics.detection.every_n_frames` (5) frames and on keyframes, median flow in between;
- SSD-RGB on keyframes only: the preset's cadence with the default detector (separates the two
  changes);
- thesis-mapping: `--config thesis-mapping` (config/thesis-mapping.yaml): SSD-RGB + SSD-D fused at
  the detection level, on keyframes only;
- the same at the decision level with the shipped class weights (`--set semantics.fusion.level=decision`).

Each is scored as `slam eval semantics` scores it: landmarks (precision, recall, median box-centre
error, duplicates) and the semantic map's point class accuracy and mean IoU (with chair IoU, the
weak class), plus ATE, the frames the detector ran on and the wall time. The CPU model is printed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from compare import cpu_model  # noqa: E402

ROWS = (
    ("default (ssd:rgb, every 5 frames + keyframes)", [], ["semantics.detector=ssd:rgb"]),
    ("ssd:rgb, keyframes only", ["thesis-mapping"], ["semantics.detector=ssd:rgb"]),
    ("thesis-mapping (ssd:rgb,depth_jet detection fusion, keyframes only)", ["thesis-mapping"], []),
    ("thesis-mapping with decision fusion (learned class weights)", ["thesis-mapping"], ["semantics.fusion.level=decision"]),
)


def run_one(seq: Path, out: Path, files: list[str], overrides: list[str]) -> dict:
    from slam.config import load_configs
    from slam.evaluation.semantics import evaluate_semantics_run
    from slam.pipeline import run_pipeline
    from slam.sources import open_dataset

    cfg, tools = load_configs(files, overrides)
    t0 = time.perf_counter()
    run_pipeline(open_dataset(seq, cfg), cfg, out, overwrite=True)
    wall_s = time.perf_counter() - t0
    ev = evaluate_semantics_run(out, seq, tools.evaluation, cfg.semantics.classes)
    sem = json.loads((out / "report.json").read_text()).get("semantics", {})
    lm, pts = ev.landmarks, ev.points
    return {"detector": cfg.semantics.detector, "landmarks": lm.n_landmarks, "precision": lm.precision, "recall": lm.recall,
            "median_m": lm.median_error_m, "duplicates": lm.duplicates, "accuracy": pts.accuracy if pts else float("nan"),
            "mean_iou": pts.mean_iou if pts else float("nan"), "chair_iou": (pts.iou.get("chair", float("nan")) if pts else float("nan")),
            "ate_m": ev.ate_rmse_m, "frames_detected": sem.get("frames_detected"), "wall_s": wall_s}  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "bench-thesis-mapping")
    ap.add_argument("--set", dest="sets", action="append", default=[])
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()

    from slam.config import load_tools_config
    from slam.demo import prepare_sequence

    seq = args.out / "sequence"
    prepare_sequence(seq, load_tools_config(overrides=args.sets).synth)
    print(f"CPU: {cpu_model()}; demo house {seq}")
    print("| setting | landmarks | precision | recall | median error, cm | duplicates | point class accuracy | mean IoU | chair IoU | ATE, cm | frames detected | run, s |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    rows = []
    for k, (label, files, sets) in enumerate(ROWS):
        r = run_one(seq, args.out / f"run{k}", files, [*args.sets, *sets])
        rows.append({"setting": label, **r})
        print(f"| {label} | {r['landmarks']} | {100 * r['precision']:.1f} % | {100 * r['recall']:.1f} % | {100 * r['median_m']:.2f} | "
              f"{r['duplicates']} | {100 * r['accuracy']:.1f} % | {100 * r['mean_iou']:.1f} % | {100 * r['chair_iou']:.1f} % | "
              f"{100 * r['ate_m']:.2f} | {r['frames_detected']} | {r['wall_s']:.0f} |", flush=True)  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps({"cpu": cpu_model(), "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
