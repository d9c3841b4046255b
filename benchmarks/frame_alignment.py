"""Benchmark: a frame's pose in its keyframe refined by `dense.frame_method` direct and open3d,
side by side on the same frames and guesses (docs/dense.md).

    python benchmarks/frame_alignment.py --dataset DIR [--frames 10] [--repeats 3] [--seed 1]
        [--set section.key=value ...]

DIR is a sequence with ground truth registered depth (e.g. `slam synth --out DIR`, the default
walk). Frame 0 is the keyframe; frames 1..N are each started from its ground-truth pose in the
keyframe perturbed by 0.002 rad and 3 mm per axis (seeded) and refined by `DenseAligner.refine_frame`.
Prints per method the process CPU time per frame (median) and the error after (mean, max) with
the CPU model.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from compare import cpu_model  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", type=Path, required=True)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--set", dest="sets", action="append", default=[])
    a = ap.parse_args()

    from frontend.dense import DenseAligner
    from slam.config import load_config
    from slam.se3 import exp, invert
    from slam.sources import open_dataset
    from slam.trajectory import read_tum

    cfg = load_config(overrides=a.sets)
    frames = []
    for f in open_dataset(a.dataset, cfg):
        frames.append(f)
        if len(frames) > a.frames:
            break
    gt = read_tum(a.dataset / "groundtruth.txt").T_world_cam
    truth = {i: invert(gt[0]) @ gt[i] for i in range(1, len(frames))}
    rng = np.random.default_rng(a.seed)
    guess = {i: T @ exp(np.r_[rng.normal(0, 0.002, 3), rng.normal(0, 0.003, 3)]) for i, T in truth.items()}
    error_cm = lambda T, i: 100 * float(np.linalg.norm((invert(truth[i]) @ T)[:3, 3]))  # noqa: E731
    print(f"CPU: {cpu_model()}; {a.dataset}, {len(truth)} frames against frame 0, guesses "
          f"{np.mean([error_cm(guess[i], i) for i in truth]):.3f} cm off on average")
    for method in ("direct", "open3d"):
        dense = DenseAligner(cfg.dense.model_copy(update={"refine_frames": True, "frame_method": method}), frames[0].camera,
                             depth_noise=cfg.depth_noise)
        dense.remember_frame(0, frames[0].rgb, frames[0].depth_m)
        dense.keyframe_edges(0, 0, {})
        cpu_s, errors = [], []
        for _ in range(a.repeats):
            for i in truth:
                dense.remember_frame(i, frames[i].rgb, frames[i].depth_m)
                t = time.process_time()
                r = dense.refine_frame(0, i, guess[i])
                cpu_s.append(time.process_time() - t)
                errors.append(error_cm(r.T_target_source, i))
        print(f"{method}: CPU per frame {1000 * np.median(cpu_s):.1f} ms (median of {len(cpu_s)}), "
              f"error after {np.mean(errors):.3f} cm mean, {np.max(errors):.3f} cm max, refused {dense.stats['refused']}")


if __name__ == "__main__":
    main()
