"""This project side by side with the tools a user would pick instead, on the same frames: `slam run`
(a subprocess, so its peak memory is its own), then in this one process Open3D's RGB-D odometry
chained frame to frame and KISS-ICP on the depth clouds (benchmarks/baselines.py), and a
ground-truth-only reference (the camera never moves: the ATE of standing still).

Sequences: ../shared/data/7scenes-redkitchen and the default synthetic sequence (`slam synth`,
skipped with a note when it cannot be generated). Prints a markdown table per sequence (ATE RMSE,
RPE, frames/s, peak memory, loops accepted/true) and the stage breakdown of `slam run`, and
writes them with the machine and the exact command into BENCHMARKS.md.

    python benchmarks/compare.py [--frames N] [--synth-frames N] [--no-synth] [--out runs/compare]
        [--write BENCHMARKS.md] [--repeats N] [--reuse-baselines NAME=FILE.json]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from baselines import METHODS, result_row, run_baselines  # noqa: E402

from slam.config import load_configs  # noqa: E402
from slam.evaluation.loops import evaluate_loops  # noqa: E402
from slam.evaluation.report import read_loops_csv  # noqa: E402
from slam.evaluation.trajectory import evaluate_trajectory  # noqa: E402
from slam.trajectory import read_tum  # noqa: E402
from slam.atomic_files import write_text_atomic  # noqa: E402
import slam.sources.sevenscenes  # noqa: E402,F401  (imported now: the sources' lazy imports)
import slam.sources.tum  # noqa: E402,F401

REDKITCHEN = ROOT.parent / "shared" / "data" / "7scenes-redkitchen"
NAN = float("nan")


def _slam_exe() -> list[str]:
    exe = Path(sys.executable).parent / "slam"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "slam.cli"]


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo), which every benchmark figure names beside it, with its
    family and model numbers and widest vector unit: "AMD EPYC" alone names CPUs of several
    generations (7-Scenes ran at 45 frames/s on one of these machines, 69 on a family-26 one)."""
    try:
        fields: dict[str, str] = {}
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if not key.strip() and fields:
                break  # the first processor's block is enough
            fields.setdefault(key.strip(), value.strip())
        flags = set(fields.get("flags", "").split())
        vector = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "no AVX2"
        if "model name" in fields:
            return f"{fields['model name']} (family {fields.get('cpu family', '?')} model {fields.get('model', '?')}, {vector})"
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> str:
    cpu = cpu_model()
    mem_gb = psutil.virtual_memory().total / 2**30
    return (f"{cpu}, {psutil.cpu_count(logical=True)} logical CPUs (os.sched_getaffinity: "
            f"{len(os.sched_getaffinity(0))}), {mem_gb:.0f} GiB RAM, {platform.system()} {platform.release()}, "
            f"Python {platform.python_version()}")


def run_project(dataset: Path, out: Path, frames: int | None, cfg, evaluation) -> dict:
    """`slam run` on the dataset in a subprocess; its figures from the run folder."""
    extra = ["--overwrite"] + (["--set", f"source.max_frames={frames}"] if frames else [])
    cmd = _slam_exe() + ["run", "--dataset", str(dataset), "--out", str(out), *extra]
    shown = ["run", "--dataset", _shown(dataset), "--out", _shown(out), *extra]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise RuntimeError(f"slam run failed ({res.returncode}): {res.stderr[-2000:]}")
    ev = evaluation
    report = json.loads((out / "report.json").read_text())
    est, gt = read_tum(out / "trajectory.tum"), read_tum(out / "groundtruth.tum")
    m = evaluate_trajectory(est, gt, ev.association_max_dt_s, rpe_delta_frames=ev.rpe_delta_frames, rpe_delta_s=ev.rpe_delta_s)
    loops = evaluate_loops(read_loops_csv(out / "loops.csv"), read_tum(out / "keyframes.tum"), gt, ev)
    return {
        "method": "this project (slam run)",
        "frames": report["frames"],
        "ate_rmse_m": m.ate_rmse_m,
        "rpe_trans_rmse_m": m.rpe_trans_rmse_m,
        "rpe_rot_rmse_deg": m.rpe_rot_rmse_deg,
        "rpe_time_trans_rmse_m": m.rpe_time_trans_rmse_m,
        "frames_per_second": float(report["frames_per_second"]),
        "peak_memory_mb": float(report["peak_memory_mb"]),
        "loops": f"{loops.accepted} / {loops.true_positives}",
        "stage_ms_per_frame": report.get("stage_ms_per_frame", {}),
        "odometry": report.get("odometry", {}).get("frames_by_method", {}),
        "keyframes": report.get("keyframes"),
        "wall_s": wall,
        "command": " ".join(shlex.quote(c) for c in shown),
    }


def standing_still(dataset: Path, frames: int | None, cfg, evaluation) -> dict:
    """The ground-truth-only reference: the camera never moves. Its best rigid alignment puts the
    one position at the ground truth's centroid, so the ATE is the RMS distance of the ground-truth
    positions from their centroid; the RPE is the ground truth's own motion between frames."""
    from slam.evaluation.trajectory import pairs_by_frames, relative_pose_errors
    from slam.sources import open_dataset

    gt = open_dataset(dataset, cfg).ground_truth
    Q = gt.T_world_cam[:frames] if frames else gt.T_world_cam
    pos = Q[:, :3, 3]
    ate = float(np.sqrt(np.mean(np.sum((pos - pos.mean(axis=0)) ** 2, axis=1))))
    pairs = pairs_by_frames(len(Q), evaluation.rpe_delta_frames)
    tr, rot = relative_pose_errors(Q, np.repeat(np.eye(4)[None], len(Q), axis=0), pairs)
    return {"method": "standing still (GT-only reference)", "frames": len(Q), "ate_rmse_m": ate,
            "rpe_trans_rmse_m": float(np.sqrt(np.mean(tr**2))), "rpe_rot_rmse_deg": float(np.sqrt(np.mean(rot**2))),
            "frames_per_second": NAN, "peak_memory_mb": NAN}


def _cm(x: float) -> str:
    return "-" if not np.isfinite(x) else f"{100 * x:.2f}"


def _num(x: float, d: int = 1) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.{d}f}"


def table(rows: list[dict]) -> str:
    lines = [
        "| method | frames | ATE RMSE, cm | RPE 1 frame, mm / deg | frames/s | peak memory, MB | loops accepted / true |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        rpe = "-" if not np.isfinite(r["rpe_trans_rmse_m"]) else f"{1000 * r['rpe_trans_rmse_m']:.2f} / {r['rpe_rot_rmse_deg']:.3f}"
        lines.append(
            f"| {r['method']} | {r['frames']} | {_cm(r['ate_rmse_m'])} | {rpe} | {_num(r['frames_per_second'], 2)} | "
            f"{_num(r['peak_memory_mb'], 0)} | {r.get('loops', '-')} |"
        )
    return "\n".join(lines)


def stage_table(project: dict) -> str:
    st = project["stage_ms_per_frame"]
    if not st:
        return "(report.json has no stage breakdown)"
    lines = ["| stage | ms per frame |", "|---|---:|"]
    lines += [f"| {k} | {float(v):.2f} |" for k, v in st.items()]
    lines.append(f"| **total** | **{sum(float(v) for v in st.values()):.2f}** |")
    return "\n".join(lines)


def _shown(path: Path) -> str:
    """A path as seen from the repository root."""
    path = path.resolve()
    if path.is_relative_to(ROOT):
        return str(path.relative_to(ROOT))
    if path.is_relative_to(ROOT.parent):
        return "../" + str(path.relative_to(ROOT.parent))
    return str(path)


def make_synth(out: Path, frames: int | None) -> Path | None:
    cmd = _slam_exe() + ["synth", "--out", str(out), "--overwrite"] + (["--frames", str(frames)] if frames else [])
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        print(f"synthetic sequence skipped: slam synth failed: {res.stderr.strip()[-500:]}", flush=True)
        return None
    return out


def run_project_repeated(dataset: Path, out: Path, frames: int | None, cfg, evaluation, repeats: int) -> dict:
    """`run_project` `repeats` times, one after another: the figures of the run with the median
    frames/s (its ATE and memory are every run's: a run is deterministic), with every run's
    frames/s in "frames_per_second_runs"."""
    runs = []
    for i in range(repeats):
        runs.append(run_project(dataset, out, frames, cfg, evaluation))
        r = runs[-1]
        print(f"slam run {i + 1}/{repeats}: ATE {100 * r['ate_rmse_m']:.2f} cm, {r['frames_per_second']:.1f} frames/s", flush=True)
    by_speed = sorted(runs, key=lambda r: r["frames_per_second"])
    return dict(by_speed[(len(runs) - 1) // 2], frames_per_second_runs=[r["frames_per_second"] for r in runs])


def compare(
    name: str, dataset: Path, out: Path, frames: int | None, reuse: Path | None, repeats: int = 1
) -> tuple[list[dict], dict]:
    print(f"== {name}: {dataset}", flush=True)
    # loaded once: other edits of slam/config.py during a long comparison do not reach it
    cfg, tools = load_configs([], [f"source.max_frames={frames}"] if frames else [])
    project = run_project_repeated(dataset, out / f"{name}-slam", frames, cfg, tools.evaluation, repeats)
    rows = [project]
    if reuse is not None:
        data = json.loads(reuse.read_text())
        base = data["results"]
        if base and base[0]["frames"] != project["frames"]:
            raise SystemExit(f"{reuse} holds {base[0]['frames']} frames, this comparison {project['frames']}")
        print(f"baselines reused from {reuse}", flush=True)
        project["baselines_from"] = str(reuse)
    else:
        base = [result_row(r) for r in run_baselines(dataset, cfg, tools, METHODS, out / f"{name}-baselines")]
        saved = out / f"{name}-baselines.json"  # for --reuse-baselines NAME=FILE
        write_text_atomic(saved, json.dumps({"dataset": str(dataset), "results": base}, indent=2) + "\n")
        print(f"baseline figures saved to {saved}", flush=True)
    names = {"open3d": "Open3D RGB-D odometry, chained", "kiss-icp": "KISS-ICP on depth clouds"}
    for b in base:
        rows.append(dict(b, method=names.get(b["method"], b["method"])))
    rows.append(standing_still(dataset, frames, cfg, tools.evaluation))
    return rows, project


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=None, help="first N frames of 7-Scenes (default: all)")
    ap.add_argument("--synth-frames", type=int, default=None, help="frames of the synthetic sequence (default synth.frames)")
    ap.add_argument("--no-synth", action="store_true", help="skip the synthetic sequence")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "compare")
    ap.add_argument("--write", type=Path, default=None, help="write the tables into this markdown file (e.g. BENCHMARKS.md)")
    ap.add_argument("--repeats", type=int, default=1, help="`slam run` this many times per sequence; its frames/s is their median")
    ap.add_argument("--reuse-baselines", action="append", default=[], metavar="NAME=FILE",
                    help="baseline figures of sequence NAME (7scenes, synthetic) from `baselines.py --json FILE` instead of rerunning them")
    args = ap.parse_args(argv)
    reuse = dict(item.split("=", 1) for item in args.reuse_baselines)
    args.out.mkdir(parents=True, exist_ok=True)
    started = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")

    sections = []
    sequences = []
    if REDKITCHEN.is_dir():
        sequences.append(("7scenes", REDKITCHEN, args.frames))
    else:
        print(f"7-Scenes skipped: {REDKITCHEN} is absent", flush=True)
    if not args.no_synth:
        synth = make_synth(args.out / "synthetic-sequence", args.synth_frames)
        if synth is not None:
            sequences.append(("synthetic", synth, None))
    for name, dataset, frames in sequences:
        rows, project = compare(name, dataset, args.out, frames, Path(reuse[name]) if name in reuse else None, args.repeats)
        runs = project["frames_per_second_runs"]
        speed = "" if len(runs) == 1 else (
            f"`slam run`'s frames/s is the median of {len(runs)} runs one after another "
            f"({', '.join(f'{x:.2f}' for x in runs)}); the other figures are the same in every run.\n\n")
        text = (
            f"### {name}: `{_shown(dataset)}`, "
            f"{project['frames']} frames\n\n{table(rows)}\n\n{speed}"
            f"Stage breakdown of `slam {project['command']}` ({project['keyframes']} keyframes; odometry by method "
            f"{json.dumps(project['odometry'])}):\n\n{stage_table(project)}\n"
        )
        if "baselines_from" in project:
            text += (f"\nThe baseline rows of {name} were read from `{project['baselines_from']}`, written by an "
                     "earlier run of this script with the same code and configuration (`--reuse-baselines`).\n")
        print(text, flush=True)
        sections.append(text)

    if args.write is not None:
        cmd = "python benchmarks/compare.py " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
        body = [
            "# Benchmarks",
            "",
            "This project against the tools a user would pick instead, on the same frames (written by "
            "`benchmarks/compare.py`; rerun it to refresh this file).",
            "",
            f"- Measured: {started}",
            f"- Machine: {machine()}",
            f"- Command: `{cmd.strip()}`",
            "- ATE: RMSE of the position error after SE(3) Umeyama alignment (as `evo_ape tum GT EST -a`); RPE over "
            "consecutive frames (translation mm / rotation deg RMSE).",
            "- frames/s: `slam run` end to end (decoding included, from its report.json); the baselines count only "
            "their own work (decoding excluded). Peak memory: `slam run` its process's peak RSS; the baselines the "
            "largest RSS of the comparing process while they ran.",
            "- loops accepted / true: loop closures the backend accepted / of those, true by ground truth "
            "(poses within 0.75 m and 45 deg). The baselines close no loops.",
            "- Baselines (config section `benchmarks`): Open3D `compute_rgbd_odometry` with the hybrid Jacobian "
            "between consecutive frames, chained, depth 0.3-4.0 m, depth difference 0.03 m; KISS-ICP 1.3 on every 4th depth pixel, "
            "range 0.3-4.5 m, voxel 0.04 m.",
            "",
            *sections,
        ]
        from markdown_section import write_section  # benchmarks/ is on sys.path when run as a script

        write_section(args.write, "compare.py", "\n".join(body))  # the other scripts' sections stay
        print(f"written to {args.write}", flush=True)


if __name__ == "__main__":
    main()
