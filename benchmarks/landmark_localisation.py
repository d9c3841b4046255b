"""Benchmark: `slam localize --landmarks` (localisation from object landmarks alone) on synthetic
houses, scored against ground truth in the map's own frame.

    python benchmarks/landmark_localisation.py --map-run RUN --positive SEQ [--negative SEQ ...]
        [--starts 20] [--frames 45] [--detector ssd:rgb] [--work DIR] [--set key=value ...]

RUN is a `slam run` results folder of a synthetic house (landmarks.json, trajectory.tum,
groundtruth.tum): its landmarks are the map, and its trajectory's SE(3) alignment to its ground
truth (slam.evaluation.localisation.map_alignment) carries localised poses into the ground
truth's frame, with no alignment of their own. POSITIVE is a sequence of the same house (the
map's own walk or another session of it): `--starts` starts spread evenly over it, `--frames`
frames each (3 s at 15 Hz), are localised, and a start counts as right when it is localised and
every keyframe in its poses.tum lies within `--max-error-m` and `--max-error-deg` of the ground
truth. NEGATIVE sequences are other houses (another seed): every start there should say "not
localised". Prints one row per start and the totals with the CPU model.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from compare import cpu_model  # noqa: E402


def start_frames(n_frames: int, starts: int, length: int) -> list[int]:
    """`starts` first frames spread evenly over a sequence of `n_frames`, each `length` long."""
    last = max(n_frames - length, 0)
    return sorted({int(round(x)) for x in np.linspace(0, last, starts)})


def pose_errors(out: Path, T_gt_map: np.ndarray) -> tuple[float, float]:
    """Largest position (m) and rotation (deg) error of a localisation's poses.tum against its
    groundtruth.tum, in the ground truth's frame through the map's alignment."""
    from slam.evaluation.trajectory import associate
    from slam.se3 import rotation_angle_deg
    from slam.trajectory import read_tum

    est, gt = read_tum(out / "poses.tum"), read_tum(out / "groundtruth.tum")
    ia, ib = associate(est.stamps_s, gt.stamps_s, 0.02)
    T = np.einsum("ij,njk->nik", T_gt_map, est.T_world_cam[ia])
    G = gt.T_world_cam[ib]
    pos = np.linalg.norm(T[:, :3, 3] - G[:, :3, 3], axis=1)
    rot = rotation_angle_deg(np.einsum("nji,njk->nik", T[:, :3, :3], G[:, :3, :3]))
    return float(pos.max()), float(rot.max())


def localise(seq: Path, start: int, args, landmarks: Path, out: Path) -> dict:
    """One start: `slam localize --landmarks` in-process; its report with the time taken."""
    from slam.config import load_config
    from slam.localize.landmarks import localize_from_landmarks
    from slam.sources import open_dataset

    cfg = load_config(overrides=[*args.sets, f"source.frames={start}:{start + args.frames}",
                                 f"semantics.detector={args.detector}"])
    t0 = time.perf_counter()
    localize_from_landmarks(open_dataset(seq, cfg), cfg, landmarks, out, overwrite=True)
    report = json.loads((out / "report.json").read_text())
    report["wall_s"] = time.perf_counter() - t0
    return report


def run_set(label: str, seq: Path, positive: bool, args, T_gt_map: np.ndarray) -> list[dict]:
    from slam.config import load_config
    from slam.sources import open_dataset

    n = len(open_dataset(seq, load_config()))
    rows = []
    for s in start_frames(n, args.starts, args.frames):
        out = args.work / f"{label}-{s:04d}"
        rep = localise(seq, s, args, args.map_run / "landmarks.json", out)
        row = {"set": label, "start": s, "positive": positive, "localised": rep["localised"],
               "local": rep["local_landmarks"], "matched": rep["matched"], "missing": len(rep["missing"]), "second": rep["second_best_support"],
               "rms_m": rep["residual_rms_m"], "hypotheses": rep["hypotheses"], "reason": rep["reason"],
               "cpu_s": rep["cpu_seconds"], "wall_s": rep["wall_s"], "err_m": None, "err_deg": None}
        if rep["localised"] and (out / "groundtruth.tum").is_file():
            row["err_m"], row["err_deg"] = pose_errors(out, T_gt_map)
        row["right"] = (row["localised"] and row["err_m"] is not None and row["err_m"] <= args.max_error_m
                        and row["err_deg"] <= args.max_error_deg) if positive else not row["localised"]
        rows.append(row)
        e = "" if row["err_m"] is None else f"{row['err_m'] * 100:6.1f} cm {row['err_deg']:5.1f} deg"
        print(f"{label:>10} {s:5d}  local {row['local']:2d}  matched {row['matched']:2d} missing {row['missing']} (2nd {row['second']:2d})  "
              f"{'localised' if row['localised'] else 'not localised':13s} {e:22s} {'ok' if row['right'] else 'WRONG':5s} "
              f"{row['cpu_s']:5.1f} s CPU  {row['reason'] or ''}", flush=True)
    return rows


def summary(label: str, seq, rows: list[dict], positive: bool, args) -> str:
    """One line of totals for a set of starts."""
    cpu = f"{np.mean([r['cpu_s'] for r in rows]):.1f} s CPU per start"
    if not positive:
        return f"{label} {seq} (other house): {sum(r['right'] for r in rows)}/{len(rows)} not localised, {cpu}"
    errs = np.array([r["err_m"] for r in rows if r["err_m"] is not None])
    degs = np.array([r["err_deg"] for r in rows if r["err_deg"] is not None])
    figs = (f"; median error {np.median(errs) * 100:.1f} cm {np.median(degs):.1f} deg, worst {errs.max() * 100:.1f} cm "
            f"{degs.max():.1f} deg" if len(errs) else "")
    return (f"{label} {seq} (same house): {sum(r['right'] for r in rows)}/{len(rows)} localised within "
            f"{args.max_error_m * 100:.0f} cm and {args.max_error_deg:.0f} deg ({sum(r['localised'] for r in rows)} localised{figs}), {cpu}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--map-run", type=Path, required=True, help="slam run results folder: landmarks.json, trajectory.tum, groundtruth.tum")
    ap.add_argument("--positive", type=Path, action="append", default=[], help="sequence of the map's house")
    ap.add_argument("--negative", type=Path, action="append", default=[], help="sequence of another house")
    ap.add_argument("--starts", type=int, default=20, help="starts per sequence, spread evenly")
    ap.add_argument("--frames", type=int, default=45, help="frames per start (3 s at 15 Hz)")
    ap.add_argument("--detector", default="ssd:rgb")
    ap.add_argument("--max-error-m", type=float, default=0.25)
    ap.add_argument("--max-error-deg", type=float, default=10.0)
    ap.add_argument("--work", type=Path, default=REPO / "runs" / "bench-landmark-localisation")
    ap.add_argument("--json", type=Path, default=None, help="also write every row to this JSON file")
    ap.add_argument("--set", dest="sets", action="append", default=[])
    args = ap.parse_args()

    from slam.evaluation.localisation import map_alignment
    from slam.trajectory import read_tum

    T_gt_map = map_alignment(read_tum(args.map_run / "trajectory.tum"), read_tum(args.map_run / "groundtruth.tum"))
    t0 = time.time()
    rows = []
    for i, seq in enumerate(args.positive):
        rows += run_set(f"pos{i}", seq, True, args, T_gt_map)
    for i, seq in enumerate(args.negative):
        rows += run_set(f"neg{i}", seq, False, args, T_gt_map)
    print(f"\n{cpu_model()}, {len(os.sched_getaffinity(0))} CPUs, {(time.time() - t0) / 60:.1f} min in all; "
          f"{args.frames} frames per start, detector {args.detector}; map {args.map_run}")
    sets = [(f"pos{i}", seq, True) for i, seq in enumerate(args.positive)] + [(f"neg{i}", seq, False) for i, seq in enumerate(args.negative)]
    for label, seq, positive in sets:
        print(summary(label, seq, [r for r in rows if r["set"] == label], positive, args))
    if len(args.positive) > 1:
        print(summary("all", "same house", [r for r in rows if r["positive"]], True, args))
    if len(args.negative) > 1:
        print(summary("all", "other houses", [r for r in rows if not r["positive"]], False, args))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
