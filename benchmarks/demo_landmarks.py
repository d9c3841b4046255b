"""Benchmark: the demo house's landmark figures under small numeric changes (issue 18's bounds).

    nice -n 5 python benchmarks/demo_landmarks.py [--out runs/bench-demo-landmarks]
        [--scales 0.95,1.0,1.05] [--detector ssd:rgb] [--set section.key=value ...]

`slam demo`'s sequence (generated once, reused) run with `features.max_features` at each scale
of its default, the landmarks scored as the demo scores them (`slam eval semantics`: precision,
recall, median box-centre error, duplicates) and the trajectory's ATE. The bounds: median error
<= 4.5 cm, no duplicate, precision and recall >= 90 %. Run it once more with
`OPENCV_CPU_DISABLE=AVX2,FMA3,AVX OPENBLAS_CORETYPE=SANDYBRIDGE` in the environment for another
CPU's numerics (OpenCV's SSE paths, another BLAS kernel); the table names the CPU and that
environment. Exit status 1 when a row misses a bound.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from compare import cpu_model  # noqa: E402

MAX_MEDIAN_M, MIN_PR = 0.045, 0.90


def run_one(seq: Path, out: Path, overrides: list[str]) -> dict:
    from slam.config import load_configs
    from slam.evaluation.report import evaluate_trajectory_files
    from slam.evaluation.semantics import evaluate_semantics_run
    from slam.pipeline import run_pipeline
    from slam.sources import open_dataset

    cfg, tools = load_configs(overrides=overrides)
    t0 = time.perf_counter()
    run_pipeline(open_dataset(seq, cfg), cfg, out, overwrite=True)
    wall_s = time.perf_counter() - t0
    lm = evaluate_semantics_run(out, seq, tools.evaluation, cfg.semantics.classes).landmarks
    ate = evaluate_trajectory_files(out / "trajectory.tum", seq / "groundtruth.tum", tools.evaluation).ate_rmse_m
    ok = lm.median_error_m <= MAX_MEDIAN_M and lm.duplicates == 0 and lm.precision >= MIN_PR and lm.recall >= MIN_PR
    return {"max_features": cfg.features.max_features, "landmarks": lm.n_landmarks, "precision": lm.precision,
            "recall": lm.recall, "median_m": lm.median_error_m, "duplicates": lm.duplicates, "ate_m": ate,
            "wall_s": wall_s, "ok": ok}  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "bench-demo-landmarks")
    ap.add_argument("--scales", default="0.95,1.0,1.05", help="features.max_features as these fractions of its default")
    ap.add_argument("--detector", default="ssd:rgb")
    ap.add_argument("--set", dest="sets", action="append", default=[])
    args = ap.parse_args()

    from slam.config import load_configs
    from slam.demo import prepare_sequence

    base, tools = load_configs(overrides=args.sets)
    seq = args.out / "sequence"
    prepare_sequence(seq, tools.synth)
    env = " ".join(f"{k}={os.environ[k]}" for k in ("OPENCV_CPU_DISABLE", "OPENBLAS_CORETYPE") if os.environ.get(k)) or "none"
    print(f"CPU: {cpu_model()}; numeric environment: {env}; detector {args.detector}")
    print("| max_features | landmarks | precision | recall | median error, cm | duplicates | ATE, cm | run, s | within bounds |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    missed = 0
    for scale in [float(s) for s in args.scales.split(",")]:
        n = int(round(base.features.max_features * scale))
        sets = [*args.sets, f"features.max_features={n}", f"semantics.detector={args.detector}"]
        r = run_one(seq, args.out / f"max_features_{n}", sets)
        missed += not r["ok"]
        print(f"| {n} ({100 * scale:.0f} %) | {r['landmarks']} | {100 * r['precision']:.1f} % | {100 * r['recall']:.1f} % | "
              f"{100 * r['median_m']:.2f} | {r['duplicates']} | {100 * r['ate_m']:.2f} | {r['wall_s']:.0f} | {'yes' if r['ok'] else 'NO'} |",
              flush=True)  # fmt: skip
    return 1 if missed else 0


if __name__ == "__main__":
    raise SystemExit(main())
