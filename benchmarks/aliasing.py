"""Benchmark: perceptual aliasing on a full-size house of identically furnished rooms; counts the loop candidates between the rooms, how each was rejected, and the loops accepted inside each room.

    python benchmarks/aliasing.py [--out runs/bench-aliasing] [--frames 1250] [--rooms 2] [--seed 0] [--reuse]
                                  [--fault KIND[:PARAM][@START-END] ...] [--set key=value ...]

Generates `slam synth --set synth.identical_rooms=true` (640x480, 15 Hz; 1250 frames walk both
loops of the first room, the corridor and both loops of the second) into OUT/sequence (kept with
--reuse when its synth.json matches), runs `slam run --detector none` into OUT/run and reads
report.json's loop candidates. `--fault` damages the frames on the fly as `slam perturb` does
(only kinds that keep every frame in place: black, zero_depth, depth_holes, noise, blur), e.g.
`--fault black@750-795 --fault zero_depth@750-795`, a 3 s blackout in the second room, which
sends the lost camera to relocalise (report.json "tracking"). A frame's room is the room whose x extent (objects.json) holds its
ground-truth camera centre (-1: a corridor). A candidate is true when the ground-truth poses of its
frames are within evaluation.loop_true_max_distance_m and loop_true_max_angle_deg. Prints the
table and exits 1 if any accepted loop is false or any loop between two rooms was accepted.
Takes about 8 minutes on 2 cores (rendering 6, the run 1).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "bench-aliasing")
    ap.add_argument("--frames", type=int, default=1250)
    ap.add_argument("--rooms", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reuse", action="store_true", help="keep OUT/sequence when it was made with the same synth configuration")
    ap.add_argument("--fault", dest="faults", action="append", default=[], help="frame fault KIND[:PARAM][@START-END] (see slam/perturb.py)")
    ap.add_argument("--set", dest="sets", action="append", default=[], help="configuration override section.key=value (synth.* too)")
    args = ap.parse_args()

    from slam.config import load_configs
    from slam.evaluation.report import evaluate_run_loops
    from slam.se3 import rotation_angle_deg
    from slam.errors import InputError
    from slam.perturb import PerturbedSource, parse_fault
    from slam.pipeline import run_pipeline
    from slam.sources import open_dataset
    from slam.synth import write_sequence
    from slam.trajectory import read_tum

    sets = ["synth.identical_rooms=true", f"synth.frames={args.frames}", f"synth.rooms={args.rooms}", f"synth.seed={args.seed}",
            "semantics.detector=none", *args.sets]  # fmt: skip
    cfg, tools = load_configs([], sets)
    seq, run = args.out / "sequence", args.out / "run"
    t0 = time.perf_counter()
    meta = seq / "synth.json"
    if not (args.reuse and meta.exists() and json.loads(meta.read_text())["config"] == tools.synth.model_dump(mode="json")):
        print(write_sequence(seq, tools.synth, overwrite=True).text())
    t1 = time.perf_counter()
    faults = [parse_fault(f) for f in args.faults]
    for f in faults:
        if f.kind not in ("black", "zero_depth", "depth_holes", "noise", "blur"):
            raise InputError(f.kind, "this benchmark takes only faults that keep every frame in place")
    source = open_dataset(seq, cfg)
    print(run_pipeline(PerturbedSource(source, faults) if faults else source, cfg, run, overwrite=True))
    t2 = time.perf_counter()

    rooms = json.loads((seq / "objects.json").read_text())["rooms"]
    T = read_tum(seq / "groundtruth.tum").T_world_cam
    ev = tools.evaluation
    report = json.loads((run / "report.json").read_text())

    def room(frame: int) -> int:
        x = T[frame, 0, 3]
        return next((r["index"] for r in rooms if r["x_min_m"] <= x <= r["x_max_m"]), -1)

    def is_true(q: int, m: int) -> bool:
        d = np.linalg.norm(T[q, :3, 3] - T[m, :3, 3])
        return bool(d <= ev.loop_true_max_distance_m and rotation_angle_deg(T[m, :3, :3].T @ T[q, :3, :3]) <= ev.loop_true_max_angle_deg)

    loops = report["loops"]
    decisions = {(d["query_frame"], d["match_frame"]): d for d in loops["decisions"]}
    cands = loops["candidates"]
    between = [c for c in cands if room(c["query_frame"]) >= 0 and room(c["match_frame"]) >= 0 and room(c["query_frame"]) != room(c["match_frame"])]
    corridor = [c for c in cands if -1 in (room(c["query_frame"]), room(c["match_frame"]))]
    within = [c for c in cands if room(c["query_frame"]) == room(c["match_frame"]) >= 0]
    verified_between = [decisions[(c["query_frame"], c["match_frame"])] for c in between if c["result"] == "ok"]
    graph_reasons = Counter(re.split(r"\s[-\d]", d["reason"])[0] for d in verified_between if not d["accepted"])
    ratios = [float(m.group(1)) / float(m.group(2)) for d in verified_between if (m := re.match(r"innovation chi2 ([\d.]+) over gate ([\d.]+)", d["reason"]))]
    accepted = [d for d in loops["decisions"] if d["accepted"]]
    false_accepted = [d for d in accepted if not is_true(d["query_frame"], d["match_frame"])]
    between_accepted = [d for d in verified_between if d["accepted"]]
    per_room = Counter(room(d["query_frame"]) for d in accepted if room(d["query_frame"]) == room(d["match_frame"]))
    le = evaluate_run_loops(run, ev)

    def fmt(counter: Counter) -> str:
        return ", ".join(f"{k} {v}" for k, v in counter.most_common()) or "-"

    rows = [
        ("sequence", f"{args.frames} frames, {len(rooms)} identical rooms, {tools.synth.width_px}x{tools.synth.height_px} at {tools.synth.fps_hz:g} Hz"
                     + (f"; faults {' '.join(args.faults)}" if args.faults else "")),
        ("loop candidates verified", f"{len(cands)}: {len(between)} between rooms, {len(within)} within a room, {len(corridor)} with a corridor frame"),
        ("between rooms: verification", fmt(Counter(c["result"] for c in between))),
        ("between rooms: graph", f"{len(verified_between)} offered, {len(between_accepted)} accepted; rejected: {fmt(graph_reasons)}"),
        ("smallest innovation / gate", f"{min(ratios):.1f}" if ratios else "-"),
        ("accepted loops", f"{len(accepted)}: {len(accepted) - len(false_accepted)} true, {len(false_accepted)} false; within room " + fmt(Counter({f"{k}": v for k, v in sorted(per_room.items())}))),
        ("tracking losses", ", ".join(
            f"frames {e['first_frame']}-{e.get('last_frame', '?')} in room {room(e['first_frame'])}: {e.get('outcome', 'open')}"
            + (f" against frame {e['match_frame']} in room {room(e['match_frame'])}" if "match_frame" in e else "")
            for e in report.get("tracking", {}).get("lost_episodes", [])) or "none"),
        ("precision (slam eval loops)", f"{100 * le.precision:.1f} %"),
        ("recall (slam eval loops)", f"{100 * le.recall:.1f} % of {le.loop_queries} loop queries"),
        ("time", f"render {t1 - t0:.0f} s, run {t2 - t1:.0f} s"),
    ]
    w = max(len(k) for k, _ in rows)
    print("\n".join(f"{k:<{w}}  {v}" for k, v in rows))
    return 1 if false_accepted or between_accepted else 0


if __name__ == "__main__":
    raise SystemExit(main())
