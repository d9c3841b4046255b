"""Benchmark: faults at many places and strengths, through the real CLI, pass or fail per case.

    nice -n 10 python benchmarks/fault_sweep.py [--out runs/bench-fault-sweep] [--seeds 0,1]
        [--kinds kidnap,black,zero_depth,blur,drop,desync] [--every 20] [--limit N]
        [--cases SPEC,...] [--no-detector] [--section BENCHMARKS.md] [--set section.key=value ...]

benchmarks/faults.py runs each fault kind once; this sweeps them: kidnaps of 15, 30, 60 and 90
frames at every `--every`-th frame, blackouts (colour black and depth gone) of 1-4 s, depth
dropouts (zero depth) of 0.5-2 s, blur of 9-21 px over 2 s, frame drops of 10-30 % over 4 s and
colour-depth desync of 1-3 frames over 4 s, each at several start frames, on the default
synthetic house (`--seeds 0`: `slam demo`'s walk, 360 frames) and the seed-1 house. Each case is
`slam perturb SEQ DAMAGED --fault SPEC... --seed 0` (a TUM folder; `A+B` in a case is two faults) and `slam run` with the
generator's boxes as a file detector (as in faults.py).

A case passes when: the run exits 0; no false loop is accepted; no more duplicate landmarks than
the clean run; the ATE of the estimated frames is within 3x the clean run's and under 5 cm; and
every frame without a pose is reported (in report.json `tracking.lost_frames`).
--section FILE writes the per-case table between the `fault_sweep.py` markers of FILE.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import shutil
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from compare import cpu_model  # noqa: E402
from faults import evaluate_run, oracle_detections, run_cli  # noqa: E402

ATE_FACTOR, ATE_MAX_M = 3.0, 0.05
FPS = 15  # the synthetic walk's frame rate


def cases(kinds: list[str], n_frames: int, every: int) -> list[str]:
    """The fault specs of the sweep on an `n_frames` sequence."""
    starts = list(range(every, n_frames - 40, every))
    mid = [s for s in starts if 60 <= s <= n_frames - 100][::3] or starts[:1]
    out: list[str] = []
    for kind in kinds:
        if kind == "kidnap":
            out += [f"kidnap:{n}@{s}" for n in (15, 30, 60, 90) for s in starts if s + n < n_frames - 20]
        elif kind == "black":
            out += [f"black@{s}-{s + sec * FPS}+zero_depth@{s}-{s + sec * FPS}" for sec in (1, 2, 3, 4) for s in mid]
        elif kind == "zero_depth":
            out += [f"zero_depth@{s}-{s + int(sec * FPS)}" for sec in (0.5, 1, 2) for s in mid]
        elif kind == "blur":
            out += [f"blur:{k}@{s}-{s + 2 * FPS}" for k in (9, 15, 21) for s in mid]
        elif kind == "drop":
            out += [f"drop:{p}@{s}-{s + 4 * FPS}" for p in (0.1, 0.2, 0.3) for s in mid]
        elif kind == "desync":
            out += [f"desync:{k}@{s}-{s + 4 * FPS}" for k in (1, 2, 3) for s in mid]
        else:
            raise SystemExit(f"error: unknown kind {kind!r}")
    return out


def lost_reported(run: Path, source_frames: int) -> bool:
    """Every frame the run processed without a pose lies in report.json tracking.lost_frames."""
    from slam.trajectory import read_tum

    report = json.loads((run / "report.json").read_text())
    posed = len(read_tum(run / "trajectory.tum")) if (run / "trajectory.tum").exists() else 0
    lost = sum(b - a + 1 for a, b in report["tracking"]["lost_frames"])
    return posed + lost == report["frames"]


def run_case(name: str, spec: str | None, seq: Path, out: Path, cfg, tools, with_det: bool, sets: list[str]) -> dict:
    from slam.perturb import parse_fault, plan_frames
    from slam.sources import open_source

    base = open_source(seq, cfg)
    src = seq
    faults = []
    if spec is not None:
        src = out / "damaged" / name
        src.parent.mkdir(parents=True, exist_ok=True)
        parts = spec.split("+")  # several faults at once: a blackout is black colour and no depth
        fault_args = [x for p in parts for x in ("--fault", p)]
        rc, _ = run_cli(["perturb", seq, src, *fault_args, "--seed", "0", "--overwrite", *sets], out / f"perturb-{name}.log")
        if rc != 0:
            return {"spec": spec, "rc": None, "perturb_rc": rc}
        faults = [parse_fault(p) for p in parts]
    run = out / "runs" / name
    r_args = ["run", "--dataset", src, "--out", run, "--overwrite", *sets]
    if with_det:
        plan = plan_frames(base.stamps_s, faults, np.random.default_rng([0, 3]))
        black = {i for f in faults if f.kind == "black" for i in range(len(base)) if f.covers(i)}
        det = out / "detections" / f"{name}.json"
        det.parent.mkdir(parents=True, exist_ok=True)
        det.write_text(json.dumps(oracle_detections(seq, plan, cfg, black, tools.evaluation)))
        r_args += ["--detector", f"file:{det}"]
    rc, secs = run_cli(r_args, out / f"run-{name}.log")
    res = {"spec": spec, "rc": rc, "run_s": round(secs, 1)}
    if (run / "report.json").exists():
        res.update(evaluate_run(run, seq, cfg, with_det, tools.evaluation))
        res["lost_reported"] = lost_reported(run, len(base))
    if spec is not None:
        shutil.rmtree(src, ignore_errors=True)
    return res


def verdict(r: dict, clean: dict, with_det: bool) -> list[str]:
    """The checks a case failed (empty: passed)."""
    bad = []
    if r.get("rc") != 0:
        bad.append(f"exit {r.get('rc')}")
    if r.get("loops_false") != 0:
        bad.append(f"{r.get('loops_false')} false loops")
    if with_det and (r.get("duplicates") is None or r["duplicates"] > (clean.get("duplicates") or 0)):
        bad.append(f"{r.get('duplicates')} duplicates")
    ate = r.get("ate_m", math.nan)
    if not (ate <= ATE_FACTOR * clean["ate_m"] and ate < ATE_MAX_M):
        bad.append(f"ATE {100 * ate:.2f} cm")
    if not r.get("lost_reported"):
        bad.append("unreported lost frames")
    return bad


def table(rows: list[list[str]]) -> str:
    header = ["house", "fault", "posed/frames", "ATE cm (clean)", "lost episodes", "loops (false)", "duplicates", "result"]
    md = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(md + ["| " + " | ".join(r) + " |" for r in rows])


def _write(args, rows: list[list[str]], failed: list[str], results: dict, t_start: float) -> str:
    """results.json and (with --section) the markdown section, for the cases run so far."""
    text = table(rows) + f"\n\n{len(rows) - len(failed)} of {len(rows)} cases pass.\n"
    (args.out / "results.json").write_text(json.dumps(results, indent=2, default=str) + "\n")
    if args.section:
        from markdown_section import write_section

        cmd = "nice -n 10 python " + " ".join(shlex.quote(a) for a in sys.argv)
        head = (f"## Fault sweep: `benchmarks/fault_sweep.py`\n\n- Measured: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on "
                f"{cpu_model()}, {len(os.sched_getaffinity(0))} CPUs, {(time.time() - t_start) / 60:.0f} min "
                f"(load average {os.getloadavg()[0]:.1f} at the end)\n- Command: `{cmd}`\n- Pass: exit 0, no false loop, "
                f"no more duplicate landmarks than the clean run, ATE of the estimated frames <= {ATE_FACTOR:g} x clean and "
                f"< {100 * ATE_MAX_M:g} cm, every frame without a pose in `tracking.lost_frames`.\n\n")  # fmt: skip
        write_section(args.section, "fault_sweep.py", head + text)
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "bench-fault-sweep")
    ap.add_argument("--seeds", default="0,1", help="synthetic houses (synth.seed), comma-separated")
    ap.add_argument("--kinds", default="kidnap,black,zero_depth,blur,drop,desync")
    ap.add_argument("--every", type=int, default=20, help="kidnap start frames: every this many frames")
    ap.add_argument("--limit", type=int, default=0, help="at most this many cases per house (0: all), spread evenly")
    ap.add_argument("--cases", default="", help="only these fault specs (comma-separated, e.g. kidnap:60@160), instead of the sweep's")
    ap.add_argument("--no-detector", action="store_true")
    ap.add_argument("--section", type=Path)
    ap.add_argument("--set", dest="sets", action="append", default=[])
    args = ap.parse_args()

    from slam.config import load_configs
    from slam.demo import prepare_sequence

    t_start = time.time()
    rows, failed, results = [], [], {}
    with_det = not args.no_detector
    for seed in [int(s) for s in args.seeds.split(",")]:
        sets = list(args.sets) + ([f"synth.seed={seed}"] if seed else [])
        cfg, tools = load_configs(overrides=sets)
        out = args.out / f"seed{seed}"
        out.mkdir(parents=True, exist_ok=True)
        seq = out / "sequence"
        prepare_sequence(seq, tools.synth)
        set_args = [x for s in args.sets for x in ("--set", s)]
        specs = args.cases.split(",") if args.cases else cases(args.kinds.split(","), tools.synth.frames, args.every)
        if args.limit and len(specs) > args.limit:
            specs = [specs[i] for i in np.linspace(0, len(specs) - 1, args.limit).round().astype(int)]
        clean = run_case("clean", None, seq, out, cfg, tools, with_det, set_args)
        print(f"seed {seed} clean: ATE {100 * clean.get('ate_m', math.nan):.2f} cm, {len(specs)} cases", flush=True)
        results[f"seed{seed}/clean"] = clean
        for spec in specs:
            name = spec.replace(":", "_").replace("@", "_").replace("+", "_and_")
            r = run_case(name, spec, seq, out, cfg, tools, with_det, set_args)
            bad = verdict(r, clean, with_det)
            results[f"seed{seed}/{name}"] = dict(r, failed=bad)
            eps = ", ".join(f"{e['first_frame']}-{e['last_frame']} {e['outcome']}" for e in (r.get("tracking") or {}).get("lost_episodes", [])) or "-"
            rows.append([str(seed), f"`{spec}`", f"{r.get('estimated', '-')}/{r.get('frames', '-')}",
                         f"{100 * r.get('ate_m', math.nan):.2f} ({100 * clean['ate_m']:.2f})", eps,
                         f"{r.get('loops_accepted', '-')} ({r.get('loops_false', '-')})", str(r.get("duplicates", "-")),
                         "pass" if not bad else "FAIL: " + ", ".join(bad)])  # fmt: skip
            if bad:
                failed.append(f"seed {seed} {spec}: {', '.join(bad)}")
            print(" | ".join(rows[-1]), flush=True)
            _write(args, rows, failed, results, t_start)  # after each case: a stopped sweep keeps its table
    text = _write(args, rows, failed, results, t_start)
    print(text)
    if failed:
        print("FAILED: " + "; ".join(failed))
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
