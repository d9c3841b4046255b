"""What `slam batch` costs over plain `slam run`s: 4 synthetic sequences run (1) as 4 `slam run`
commands one after another, (2) as one `slam batch` on a local Ray instance with one run at a
time (`--cpus-per-run` = the machine's CPUs; Ray's start-up included; workers reused, then again
with a fresh worker per run, `batch.reuse_workers=false`), (3) the same with two
runs at a time (`--cpus-per-run` = half of them). Prints the wall times, the overhead of (2) over
(1), the per-run peak memory of (3) (summary.csv), checks that every trajectory of (2) is
byte-identical to (1)'s, and names the CPU (/proc/cpuinfo) beside the figures.

The one-at-a-time pair (1)/(2) is repeated `--repeats` times alternately (the machine's speed
drifts by 10-20 % over minutes here), and the median repeat's ratio is the overhead.

Usage: python benchmarks/batch_overhead.py [--frames 200] [--width 640 --height 480] [--repeats 3] [--out DIR]
The sequences are rendered once into DIR/seqN (reused when present)."""
from __future__ import annotations

import argparse
import csv
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from slam.config import load_tools_config  # noqa: E402
from slam.synth import write_sequence  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from compare import cpu_model  # noqa: E402  (benchmarks/compare.py)


def slam_cmd(*args: object) -> list[str]:
    exe = Path(sys.executable).parent / "slam"
    base = [str(exe)] if exe.exists() else [sys.executable, "-m", "slam.cli"]
    return base + [str(a) for a in args]


def timed(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True)
    elapsed = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({res.returncode}): {res.stderr.strip()[-500:]}")
    return elapsed


def make_sequences(out: Path, frames: int, width: int, height: int) -> list[Path]:
    base = load_tools_config().synth
    scale = width / base.width_px
    seqs = []
    for seed in range(1, 5):
        seq = out / f"seq{seed}"
        if not (seq / "rgb.txt").exists():
            cfg = base.model_copy(update=dict(frames=frames, seed=seed, width_px=width, height_px=height,
                                              fx_px=base.fx_px * scale, fy_px=base.fy_px * scale))
            write_sequence(seq, cfg, overwrite=True)
        seqs.append(seq)
    return seqs


def sequential_and_batch(seqs: list[Path], out: Path, cpus: int) -> tuple[float, float]:
    """One repeat: the 4 `slam run`s one after another, then the batch of one run at a time."""
    for d in ("single", "batch1"):
        shutil.rmtree(out / d, ignore_errors=True)
    sequential = sum(timed(slam_cmd("run", "--dataset", s, "--out", out / "single" / s.name)) for s in seqs)
    one = timed(slam_cmd("batch", *seqs, "--out", out / "batch1", "--cpus-per-run", cpus))
    return sequential, one


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--repeats", type=int, default=3, help="sequential / batch pairs, run alternately (the median ratio is the figure)")
    ap.add_argument("--out", type=Path, default=Path("runs/batch_overhead"))
    args = ap.parse_args()
    cpus = os.cpu_count() or 1
    seqs = make_sequences(args.out, args.frames, args.width, args.height)
    pairs = [sequential_and_batch(seqs, args.out, cpus) for _ in range(args.repeats)]
    same = all((args.out / "single" / s.name / "trajectory.tum").read_bytes()
               == (args.out / "batch1" / "runs" / s.name / "trajectory.tum").read_bytes() for s in seqs)
    for d in ("batch1_fresh", "batch2"):
        shutil.rmtree(args.out / d, ignore_errors=True)
    fresh = timed(slam_cmd("batch", *seqs, "--out", args.out / "batch1_fresh", "--cpus-per-run", cpus, "--set", "batch.reuse_workers=false"))
    two = timed(slam_cmd("batch", *seqs, "--out", args.out / "batch2", "--cpus-per-run", max(cpus / 2, 0.5)))
    with open(args.out / "batch2" / "summary.csv", newline="") as f:
        peaks = [float(r["peak_memory_mb"]) for r in csv.DictReader(f)]

    ratios = sorted(one / seq for seq, one in pairs)
    sequential, one = sorted(pairs, key=lambda p: p[1] / p[0])[len(pairs) // 2]
    print(f"CPU: {cpu_model()} ({cpus} logical CPUs)")
    print(f"4 synthetic sequences, {args.frames} frames at {args.width}x{args.height}; {args.repeats} alternate repeats")
    print("overhead of each repeat: " + ", ".join(f"{100 * (r - 1):+.1f} %" for r in ratios))
    print(f"4 x slam run, one after another:        {sequential:7.1f} s  (the median repeat)")
    print(f"slam batch, one run at a time:          {one:7.1f} s  ({100 * (one / sequential - 1):+.1f} %, Ray start-up included)")
    print(f"  the same, a fresh worker per run:     {fresh:7.1f} s  ({100 * (fresh / sequential - 1):+.1f} %, batch.reuse_workers=false)")
    print(f"slam batch, two runs at a time:         {two:7.1f} s  (per-run peak memory {min(peaks):.0f}-{max(peaks):.0f} MB)")
    print(f"trajectories of the batch byte-identical to slam run's: {'yes' if same else 'NO'}")


if __name__ == "__main__":
    main()
