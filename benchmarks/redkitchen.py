"""Benchmark: the full SLAM run on 7-Scenes redkitchen (1000 frames), against the issue's targets.

    python benchmarks/redkitchen.py [--out runs/bench-redkitchen] [--set key=value ...]

Runs the same code as `slam run --dataset ../shared/data/7scenes-redkitchen --detector none`
in-process, then evaluates the trajectory against both pseudo ground truths of these frames
(ATE RMSE after SE(3) alignment, as `evo_ape -a`, after Sim(3) with its scale, and RPE): the
KinectFusion poses (the run's groundtruth.tum) and the COLMAP SfM poses `pgt-sfm.tum` of
Brachmann et al. (ICCV 2021, see the data folder's README), and the loops (true when the
KinectFusion poses are within 0.75 m and 45 deg). Targets (issue 19): ATE <= 1.2 cm against
pgt-sfm.tum, <= 5.0 cm against the KinectFusion poses (which cannot see below about 5 cm), the
closing loop (frames ~960-999 back to 0-50) accepted, no false loop accepted, >= 30 frames/s
end to end, peak memory < 2 GB. Prints a table and exits 1 when a target is missed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

DATA = REPO.parent / "shared" / "data" / "7scenes-redkitchen"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "bench-redkitchen")
    ap.add_argument("--data", type=Path, default=DATA)
    ap.add_argument("--set", dest="sets", action="append", default=[], help="config override section.key=value")
    args = ap.parse_args()
    if not args.data.is_dir():
        print(f"skipped: {args.data} is not there")
        return 0

    import numpy as np

    from slam.evaluation.loops import evaluate_loops
    from slam.evaluation.report import read_loops_csv
    from slam.evaluation.references import format_reference_table, score_against
    from slam.pipeline import run_pipeline
    from slam.config import load_tools_config
    from slam.sources import load_source_config, open_dataset
    from slam.trajectory import read_tum

    cfg = load_source_config(args.data, [], args.sets)  # with config/7scenes.yaml, as `slam run`
    ev_cfg = load_tools_config([], args.sets).evaluation
    source = open_dataset(args.data, cfg)
    summary = run_pipeline(source, cfg, args.out, overwrite=True, progress=sys.stderr.isatty())
    print(summary)
    report = json.loads((args.out / "report.json").read_text())
    est = read_tum(args.out / "trajectory.tum")
    gt = read_tum(args.out / "groundtruth.tum")
    scores = [score_against(est, gt, "KinectFusion (groundtruth.tum)", ev_cfg)]
    sfm_path = args.data / "pgt-sfm.tum"
    if sfm_path.is_file():
        scores.append(score_against(est, read_tum(sfm_path), "COLMAP SfM (pgt-sfm.tum)", ev_cfg))
    print(format_reference_table(scores))
    ev = evaluate_loops(read_loops_csv(args.out / "loops.csv"), read_tum(args.out / "keyframes.tum"), gt, ev_cfg)

    closing = [
        d for d in report["loops"]["decisions"] if d["accepted"] and d["query_frame"] >= 940 and d["match_frame"] <= 60
    ]
    fps = report["frames_per_second"]
    mem = report["peak_memory_mb"]
    rows = []
    for score, limit_cm in zip(scores, (5.0, 1.2)):
        se3, sim3 = score.se3, score.sim3
        rows += [
            (f"ATE RMSE vs {score.name}", f"{se3.ate_rmse_m * 100:.2f} cm", se3.ate_rmse_m * 100 <= limit_cm, f"<= {limit_cm} cm"),
            ("  after Sim(3) alignment", f"{sim3.ate_rmse_m * 100:.2f} cm (scale {sim3.scale:.3f})", True, ""),
            ("  ATE max / RPE (1 frame) trans", f"{se3.ate_max_m * 100:.2f} cm / {se3.rpe_trans_rmse_m * 1000:.2f} mm", True, ""),
        ]
    rows += [
        ("closing loop (940+ -> 0..60) accepted", f"{len(closing)}", len(closing) >= 1, ">= 1"),
        ("loops accepted / rejected", f"{report['loops']['accepted']} / {report['loops']['rejected']}", True, ""),
        ("false loops accepted", f"{ev.false_positives}", ev.false_positives == 0, "0"),
        ("accepted loop poses agreeing with GT", f"{int(np.sum(ev.pose_agrees))} / {ev.accepted}", True, ""),
        ("loop precision / recall", f"{ev.precision:.2f} / {ev.recall:.2f}", True, ""),
        ("frames / s (end to end)", f"{fps:.1f}", fps >= 30.0, ">= 30"),
        ("frames / CPU second (load-independent)", f"{report['frames_per_cpu_second']:.1f}", True, ""),
        ("peak memory", f"{mem:.0f} MB", mem < 2048, "< 2048 MB"),
        ("keyframes", f"{report['keyframes']}", True, ""),
        ("odometry by method", json.dumps(report["odometry"]["frames_by_method"]), True, ""),
        ("ms per frame by stage", json.dumps(report["stage_ms_per_frame"]), True, ""),
    ]
    from compare import machine  # benchmarks/compare.py: CPU model, cores, memory

    print(f"machine: {machine()}")
    ok = True
    for name, value, passed, target in rows:
        mark = "" if not target else ("PASS" if passed else "FAIL")
        ok &= passed
        print(f"{name:<40} {value:<40} {target:<10} {mark}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
