"""Benchmark: every `slam perturb` fault on the default synthetic sequence, through the real CLI, checked against the clean run.

    nice -n 10 python benchmarks/faults.py [--out runs/bench-faults] [--kinds drop,black,...]
        [--no-detector] [--keep-damaged] [--markdown FILE.md] [--section BENCHMARKS.md]
        [--json FILE.json] [--set section.key=value ...]

--section FILE replaces this script's marked section of FILE (benchmarks/markdown_section.py,
`<!-- faults.py: begin -->` ... `end -->`) with the table, the machine and the command.

The default sequence (slam.demo.prepare_sequence: 360 frames, 640x480, 15 Hz, cached) is run
clean, then once per fault: `slam perturb SEQ DAMAGED --fault SPEC --seed 0` (a TUM folder; a
ROS1 bag for duplicate and reorder — a TUM folder's file lists are read sorted by stamp, which
undoes a reorder — and for corrupt/truncate, which damage bag messages) and `slam run
--dataset|--bag DAMAGED --out RUN`; the damaged copy (a bag is about 0.8 GB at 640x480) is
deleted after its run unless --keep-damaged. The bag faults are compared with a clean bag (`--fault drop:0`, "clean
bag"), since the bag's 16-bit millimetre depth alone changes a run slightly. Pixel faults
cover a 4 s window in the middle (frames 120-180 of 360) so that the run meets them with healthy
frames before and after; stamp faults cover the whole sequence. With a detector (default) every
run gets `--detector file:DETECTIONS.json`: the generator's own boxes (boxes.json) at the
stamps the damaged copy has (slam.perturb.plan_frames tells which source frame each written
frame shows; black frames get none), score 0.9 — an oracle detector, so duplicate landmarks
come from the faults, not from a detector's misses.

Per run it records: the exit status; what the run reported (report.json "input_checks" — the
pipeline's slam.input_checks.InputMonitor — "tracking" lost episodes, "problems" of the source);
the same InputMonitor run offline over the damaged copy (what the pipeline should report); loops
accepted and how many are false (slam.evaluation.report.evaluate_run_loops against the run's
groundtruth.tum); duplicate landmarks (slam.evaluation.semantics.evaluate_semantics_run against
objects.json); the ATE RMSE of the frames it estimated (trajectory.tum vs groundtruth.tum,
SE(3)-aligned) and how many frames have a pose.

Checks (each run must pass every one; the script exits 1 otherwise):
- exit status 0;
- the fault is reported: the offline monitor's issue for the kind (drop: stamp_gap, duplicate:
  duplicate_stamp, reorder: out_of_order_stamp, black: black, depth_holes, zero_depth: no_depth,
  noise, blur, desync) is in the run's report.json "input_checks" (desync: with its estimated
  lag_frames shown); corrupt/truncate: the source's "problems" name the skipped frames; kidnap:
  report.json "tracking" has a lost episode (or the odometry lost frames) from the kidnap on;
- no false loop accepted;
- no more duplicate landmarks than the clean run;
- ATE of the estimated frames <= max(ATE_BOUND_FACTOR x clean, clean + ATE_BOUND_MARGIN_M).
A check the current pipeline cannot yet make (no "input_checks" section in report.json) is
shown as "n/a", not passed.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ATE_BOUND_FACTOR = 1.5  # faulted ATE may be up to this x the clean run's ...
ATE_BOUND_MARGIN_M = 0.02  # ... or the clean run's + this, whichever is larger, m

# fault spec per kind on the 360-frame default sequence (frames 120-180: 4 s mid-walk)
FAULTS = {
    "drop": "drop:0.1",
    "duplicate": "duplicate:0.05",
    "reorder": "reorder:0.05",
    "desync": "desync:3@120-180",
    "black": "black@120-150",
    "depth_holes": "depth_holes:0.3@120-180",
    "zero_depth": "zero_depth@120-135",
    "noise": "noise:0.05@120-180",
    "blur": "blur:15@120-180",
    "kidnap": "kidnap:60@150",
    "corrupt": "corrupt:0.02",
    "truncate": "truncate:0.02",
}
BAG_KINDS = ("duplicate", "reorder", "corrupt", "truncate")  # written as ROS1 bags
CLEAN_BAG_SPEC = "drop:0"  # a fault that changes nothing: the clean bag the bag faults are compared with
EXPECTED_ISSUE = {
    "drop": "stamp_gap", "duplicate": "duplicate_stamp", "reorder": "out_of_order_stamp", "black": "black",
    "depth_holes": "depth_holes", "zero_depth": "no_depth", "noise": "noise", "blur": "blur", "desync": "desync",
}  # fmt: skip


def slam_cmd() -> list[str]:
    exe = Path(sys.executable).parent / "slam"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "slam.cli"]


def run_cli(args: list[str], log: Path) -> tuple[int, float]:
    t0 = time.perf_counter()
    with open(log, "w") as fh:
        rc = subprocess.run(slam_cmd() + [str(a) for a in args], stdout=fh, stderr=subprocess.STDOUT,
                            env=dict(os.environ, COLUMNS="200")).returncode  # fmt: skip
    return rc, time.perf_counter() - t0


def oracle_detections(seq: Path, plan, cfg, black_frames: set[int], evaluation) -> dict:
    """The detections file of a (damaged) copy: for each written frame (stamp), the boxes of the
    source frame it shows, in the project's classes (evaluation.semantic_class_aliases)."""
    boxes = json.loads((seq / "boxes.json").read_text())["frames"]
    alias, classes = evaluation.semantic_class_aliases, cfg.semantics.classes
    frames = []
    for o in plan:
        out = []
        if o.rgb_index not in black_frames:
            for b in boxes[o.rgb_index]["boxes"]:
                name = alias.get(b["class"], b["class"])
                if name in classes:
                    x1, y1, x2, y2 = b["box_xyxy"]
                    out.append({"xyxy": [x1, y1, x2 + 1, y2 + 1], "score": 0.9, "class": name})
        frames.append({"stamp_s": round(o.stamp_s, 6), "boxes": out})
    frames.sort(key=lambda f: f["stamp_s"])
    return {"classes": list(classes), "frames": frames}


def offline_monitor(path: Path, cfg) -> dict:
    """slam.input_checks.InputMonitor over every frame of a source, as the pipeline sees them."""
    from slam.input_checks import InputMonitor
    from slam.sources import open_source

    mon = InputMonitor(cfg.input_checks)
    src = open_source(path, cfg)
    for f in src:
        mon.check(f)
    return mon.report()


def evaluate_run(run: Path, seq: Path, cfg, with_detector: bool, evaluation) -> dict:
    from slam.evaluation.report import evaluate_run_loops
    from slam.evaluation.trajectory import evaluate_trajectory
    from slam.trajectory import read_tum

    res: dict = {}
    rep_path = run / "report.json"
    report = json.loads(rep_path.read_text()) if rep_path.exists() else {}
    res["frames"] = report.get("frames")
    res["input_checks"] = report.get("input_checks")
    res["problems"] = report.get("problems", [])
    res["tracking"] = report.get("tracking")
    res["odometry_lost"] = report.get("odometry", {}).get("lost_frames")
    res["loops_accepted"] = report.get("loops", {}).get("accepted")
    try:
        est, gt = read_tum(run / "trajectory.tum"), read_tum(run / "groundtruth.tum")
        m = evaluate_trajectory(est, gt, evaluation.association_max_dt_s)
        res.update(ate_m=m.ate_rmse_m, matched=m.matched, estimated=len(est), gt_frames=len(gt))
    except Exception as exc:  # reported in the table, a failed check
        res.update(ate_m=math.nan, ate_error=f"{type(exc).__name__}: {exc}")
    try:
        ev = evaluate_run_loops(run, evaluation)
        res.update(loops_true=ev.true_positives, loops_false=ev.false_positives)
    except Exception as exc:
        res.update(loops_false=None, loops_error=f"{type(exc).__name__}: {exc}")
    if with_detector:
        from slam.evaluation.semantics import evaluate_semantics_run

        gt_dir = run / "eval-gt"  # the run's ground truth (the damaged copy's stamps) + the world's objects
        gt_dir.mkdir(exist_ok=True)
        shutil.copy2(run / "groundtruth.tum", gt_dir / "groundtruth.tum")
        shutil.copy2(seq / "objects.json", gt_dir / "objects.json")
        try:
            sem = evaluate_semantics_run(run, gt_dir, evaluation, cfg.semantics.classes)
            lm = sem.landmarks
            res.update(landmarks=lm.n_landmarks, landmarks_matched=lm.true_positives, duplicates=lm.duplicates)
        except Exception as exc:
            res.update(duplicates=None, semantics_error=f"{type(exc).__name__}: {exc}")
    return res


def reported(kind: str, res: dict, offline: dict) -> tuple[str | None, str]:
    """(True/False/None = cannot tell yet, what was reported) for the fault of `kind`."""
    ic = res.get("input_checks")
    if kind in ("corrupt", "truncate"):
        hit = [p for p in res["problems"] if "skipped" in p]
        return bool(hit), f"{len(hit)} problems" if hit else "no problem"
    if kind == "kidnap":
        tr = res.get("tracking") or {}
        eps = [e for e in tr.get("lost_episodes", []) if e.get("last_frame", -1) >= 150 - 5]
        if eps:
            return True, "lost: " + ", ".join(f"{e.get('first_frame')}-{e.get('last_frame')} {e.get('outcome')}" for e in eps)
        lost = [r for r in (res.get("odometry_lost") or []) if r[-1] >= 145]
        if lost:
            return True, f"odometry lost {lost}"
        return False, "no lost frames"
    issue = EXPECTED_ISSUE[kind]
    off = f"offline {issue}: {offline.get(issue, {}).get('frames', 0)} fr"
    if ic is None:
        return None, f"run: no input_checks; {off}"
    got = ic.get(issue, {}).get("frames", 0)
    lag = f", lag {ic[issue]['lag_frames']:+d} fr" if got and ic[issue].get("lag_frames") is not None else ""
    return got > 0, f"{issue}: {got} fr{lag} ({', '.join(sorted(ic))})"


def section_text(text: str, camera) -> str:
    """The faults section of BENCHMARKS.md: when, where, the command, the table."""
    import platform

    from compare import cpu_model  # benchmarks/ is on sys.path when run as a script

    cpu = cpu_model()
    cmd = "nice -n 10 python " + " ".join(shlex.quote(a) for a in sys.argv)
    return "\n".join([
        "## Injected faults: `benchmarks/faults.py`",
        "",
        f"- Measured: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on {cpu}, "
        f"{len(os.sched_getaffinity(0))} CPUs (load average {os.getloadavg()[0]:.1f} at the end: other jobs shared them), Python {platform.python_version()}",
        f"- Command: `{cmd}`",
        f"- Sequence: the default synthetic walk (`slam demo`'s, 360 frames, {camera.width}x{camera.height}, 15 Hz); each fault alone, "
        "pixel faults on frames 120-180; `slam perturb ... --seed 0`, then `slam run` with the generator's boxes as a file detector. "
        "duplicate, reorder, corrupt and truncate are ROS1 bags, compared with a clean bag (`drop:0`).",
        f"- Checks per run: exit 0; the fault reported (report.json `input_checks`; `problems` for bag damage; `tracking` for a kidnap); "
        f"no false loop accepted; no more duplicate landmarks (`slam eval semantics`) than the clean run; ATE of the estimated frames "
        f"<= max({ATE_BOUND_FACTOR:g} x clean, clean + {100 * ATE_BOUND_MARGIN_M:g} cm).",
        "",
        text.rstrip(),
    ])  # fmt: skip


def fmt(x, spec=".4f") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return format(x, spec)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "bench-faults")
    ap.add_argument("--kinds", default=",".join(FAULTS), help="comma-separated fault kinds")
    ap.add_argument("--no-detector", action="store_true", help="runs without the oracle file detector (no landmark check)")
    ap.add_argument("--keep-damaged", action="store_true", help="keep the damaged copies (deleted after their run otherwise)")
    ap.add_argument("--markdown", type=Path, help="also write the table as markdown here")
    ap.add_argument("--section", type=Path, help="write the table between the faults markers of this markdown file")
    ap.add_argument("--json", type=Path, help="all results as JSON (default OUT/results.json)")
    ap.add_argument("--set", dest="sets", action="append", default=[], help="section.key=value for every run (and the sequence)")
    args = ap.parse_args()

    from slam.config import load_configs
    from slam.demo import prepare_sequence
    from slam.perturb import BAG_ONLY, parse_fault, plan_frames
    from slam.sources import open_source

    cfg, tools = load_configs(overrides=args.sets)
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    for k in kinds:
        if k not in FAULTS:
            ap.error(f"unknown kind {k!r} (kinds: {', '.join(FAULTS)})")
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    seq = out / "sequence"
    how, gen_s = prepare_sequence(seq, tools.synth)
    print(f"sequence {seq}: {how}, {gen_s:.1f} s", flush=True)
    with_det = not args.no_detector
    sets = [x for s in args.sets for x in ("--set", s)]
    base = open_source(seq, cfg)
    n_source = len(base)

    # the input checks' own cost on clean 640x480 frames
    from slam.input_checks import InputMonitor

    mon = InputMonitor(cfg.input_checks)
    ts = []
    for k, f in enumerate(base):
        if k >= 100:
            break
        t0 = time.perf_counter()
        mon.check(f)
        ts.append(time.perf_counter() - t0)
    check_ms = 1e3 * float(np.median(ts))
    print(f"InputMonitor.check: median {check_ms:.3f} ms per {base.camera.width}x{base.camera.height} frame", flush=True)

    results: dict[str, dict] = {}
    commands: dict[str, list[str]] = {}
    bag_kinds = [k for k in kinds if k in BAG_KINDS]
    for name in ["clean", *(["clean_bag"] if bag_kinds else []), *kinds]:
        spec = FAULTS.get(name, CLEAN_BAG_SPEC if name == "clean_bag" else None)
        run = out / "runs" / name
        run_args: list[str] = []
        if name == "clean":
            src_path = seq
            plan = plan_frames(base.stamps_s, [], np.random.default_rng([0, 3]))
            black: set[int] = set()
        else:
            fault = parse_fault(spec)
            bag = fault.kind in BAG_KINDS or name == "clean_bag"
            src_path = out / "damaged" / (f"{name}.bag" if bag else name)
            src_path.parent.mkdir(parents=True, exist_ok=True)
            p_args = ["perturb", seq, src_path, "--fault", spec, "--seed", "0", "--overwrite", *sets]
            if bag:
                p_args += ["--format", "ros1"]
            commands[f"{name} perturb"] = p_args
            rc, secs = run_cli(p_args, out / f"perturb-{name}.log")
            if rc != 0:
                results[name] = {"spec": spec, "perturb_rc": rc, "rc": None}
                print(f"{name}: slam perturb failed ({rc}), see {out / f'perturb-{name}.log'}", flush=True)
                continue
            frame_faults = [] if fault.kind in BAG_ONLY else [fault]
            plan = plan_frames(base.stamps_s, frame_faults, np.random.default_rng([0, 3]))
            black = {i for i in range(n_source) if fault.kind == "black" and fault.covers(i)}
        if with_det:
            det = out / "detections" / f"{name}.json"
            det.parent.mkdir(parents=True, exist_ok=True)
            det.write_text(json.dumps(oracle_detections(seq, plan, cfg, black, tools.evaluation)))
            run_args += ["--detector", f"file:{det}"]
        src_flag = "--bag" if str(src_path).endswith(".bag") else "--dataset"
        r_args = ["run", src_flag, src_path, "--out", run, "--overwrite", *run_args, *sets]
        commands[f"{name} run"] = r_args
        rc, secs = run_cli(r_args, out / f"run-{name}.log")
        res = {"spec": spec, "rc": rc, "run_s": round(secs, 1)}
        if (run / "report.json").exists():
            res.update(evaluate_run(run, seq, cfg, with_det, tools.evaluation))
        if name != "clean":
            res["offline_input_checks"] = offline_monitor(src_path, cfg)
            if not args.keep_damaged:  # 0.8 GB a bag, 0.2 GB a folder at 640x480
                shutil.rmtree(src_path) if src_path.is_dir() else src_path.unlink()
        results[name] = res
        print(f"{name}: exit {rc}, {secs:.0f} s, ATE {fmt(res.get('ate_m'))} m", flush=True)

    def bound_of(ref: dict) -> float:
        a = ref.get("ate_m", math.nan)
        return max(ATE_BOUND_FACTOR * a, a + ATE_BOUND_MARGIN_M)

    clean = results["clean"]
    ate_c, dup_c = clean.get("ate_m", math.nan), clean.get("duplicates")
    bound = bound_of(clean)
    rows = []
    failed = []
    for name in kinds:
        r = results.get(name, {})
        ref_name = "clean_bag" if name in BAG_KINDS else "clean"
        ref = results.get(ref_name, {})
        r["reference"] = ref_name
        checks: dict[str, bool | None] = {}
        checks["exit 0"] = r.get("rc") == 0
        rep_ok, rep_text = (False, "perturb failed") if r.get("rc") is None else reported(name, r, r.get("offline_input_checks", {}))
        checks["reported"] = rep_ok
        checks["no false loop"] = r.get("loops_false") == 0
        if with_det:
            checks["no new duplicate"] = r.get("duplicates") is not None and ref.get("duplicates") is not None and r["duplicates"] <= ref["duplicates"]
        ate = r.get("ate_m", math.nan)
        checks["ATE bound"] = bool(ate <= bound_of(ref))
        r["checks"] = checks
        bad = [k for k, v in checks.items() if v is False]
        if bad:
            failed.append(f"{name}: {', '.join(bad)}")
        verdict = "FAIL: " + ", ".join(bad) if bad else ("pass" if all(v for v in checks.values()) else "pass (n/a: " + ", ".join(k for k, v in checks.items() if v is None) + ")")
        rows.append([name, r.get("spec", ""), str(r.get("rc")), f"{r.get('estimated', '-')}/{r.get('frames', '-')}",
                     f"{fmt(ref.get('ate_m'))}{' (bag)' if ref_name == 'clean_bag' else ''}", fmt(ate), rep_text, f"{r.get('loops_accepted', '-')} ({r.get('loops_false', '-')} false)",
                     f"{r.get('landmarks', '-')} ({r.get('landmarks_matched', '-')}) / {r.get('duplicates', '-')}" if with_det else "-",
                     verdict])  # fmt: skip
    header = ["fault", "spec", "exit", "posed/frames", "clean ATE m", "ATE m", "reported", "loops (false)",
              "landmarks (matched) / duplicates", "checks"]  # fmt: skip
    md = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    md += ["| " + " | ".join(x.replace("|", "/") for x in row) + " |" for row in rows]
    summary = (
        f"clean run: ATE {fmt(ate_c)} m over {clean.get('estimated', '-')} frames, loops {clean.get('loops_accepted', '-')} "
        f"({clean.get('loops_false', '-')} false), landmarks {clean.get('landmarks', '-')} "
        f"({clean.get('landmarks_matched', '-')} matched, {dup_c} duplicates), input checks met: "
        f"{', '.join(clean.get('input_checks') or {}) or 'none'}; "
        f"ATE bound max({ATE_BOUND_FACTOR:g} x clean, clean + {ATE_BOUND_MARGIN_M:g} m) = {fmt(bound)} m; "
        + (f"clean bag (`{CLEAN_BAG_SPEC}`, the reference of the bag faults): ATE {fmt(results['clean_bag'].get('ate_m'))} m, "
           f"loops {results['clean_bag'].get('loops_accepted', '-')} ({results['clean_bag'].get('loops_false', '-')} false), "
           f"landmarks {results['clean_bag'].get('landmarks', '-')} ({results['clean_bag'].get('landmarks_matched', '-')} matched, "
           f"{results['clean_bag'].get('duplicates', '-')} duplicates); " if "clean_bag" in results else "")
        + f"InputMonitor.check median {check_ms:.3f} ms per frame"
    )
    text = "\n".join(md) + "\n\n" + summary + "\n"
    print()
    print(text)
    json_path = args.json or out / "results.json"
    doc = {"results": results, "bound_m": bound, "check_ms": check_ms, "failed": failed,
           "commands": {k: shlex.join(["slam", *map(str, v)]) for k, v in commands.items()}}  # fmt: skip
    json_path.write_text(json.dumps(doc, indent=2, default=str) + "\n")
    if args.markdown:
        args.markdown.write_text(text)
    if args.section:
        from markdown_section import write_section  # benchmarks/ is on sys.path when run as a script

        write_section(args.section, "faults.py", section_text(text, base.camera))
    if failed:
        print("FAILED: " + "; ".join(failed))
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
