"""`slam demo`: the default synthetic sequence, the pipeline on it, and one summary table.

Generates the default sequence (or reuses a cached copy keyed by the generator's parameters,
under $SLAM_CACHE_DIR, else $XDG_CACHE_HOME/semantic-slam, else ~/.cache/semantic-slam), puts it
under OUT/sequence/, runs the pipeline into OUT/run/ and evaluates the run against the sequence's
ground truth. Needs no network and no ../shared.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import time
from pathlib import Path

from slam.config import SlamConfig, ToolsConfig, load_config, load_tools_config


def cache_root() -> Path:
    if os.environ.get("SLAM_CACHE_DIR"):
        return Path(os.environ["SLAM_CACHE_DIR"])
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "semantic-slam"


def sequence_key(synth_cfg) -> str:
    """Hash of everything the generated files depend on."""
    from slam.synth.writer import GENERATOR_VERSION

    doc = {"version": GENERATOR_VERSION, "config": synth_cfg.model_dump(mode="json")}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


def _same_sequence(a: Path, b: Path) -> bool:
    try:
        return (a / "synth.json").read_bytes() == (b / "synth.json").read_bytes() and (a / "rgb.txt").exists()
    except OSError:
        return False


def _copy_tree(src: Path, dst: Path) -> None:
    """Hard links where the file system allows them (instant), copies elsewhere."""

    def link_or_copy(s: str, d: str) -> None:
        try:
            os.link(s, d)
        except OSError:
            shutil.copy2(s, d)

    tmp = dst.parent / f".{dst.name}.partial{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    shutil.copytree(src, tmp, copy_function=link_or_copy)
    if dst.exists():
        shutil.rmtree(dst)
    os.replace(tmp, dst)


def prepare_sequence(out_seq: Path, synth_cfg, log=None) -> tuple[str, float]:
    """Make `out_seq` hold the sequence of `synth_cfg`; returns (how, seconds)."""
    from slam.synth import write_sequence

    t0 = time.perf_counter()
    key = sequence_key(synth_cfg)
    cached = cache_root() / f"synth-{key}"
    if not (cached / "synth.json").exists():
        try:
            cached.parent.mkdir(parents=True, exist_ok=True)
            if log:
                log(f"generating the synthetic sequence ({synth_cfg.frames} frames) into {cached}")
                from rich.progress import Progress

                with Progress(transient=True) as bar:
                    task = bar.add_task("rendering", total=synth_cfg.frames)
                    write_sequence(cached, synth_cfg, overwrite=True, progress=lambda k, n: bar.update(task, completed=k))
            else:
                write_sequence(cached, synth_cfg, overwrite=True)
        except OSError:  # no writable cache: generate in place
            if log:
                log(f"cache {cached} not writable; generating into {out_seq}")
            write_sequence(out_seq, synth_cfg, overwrite=True)
            return "generated", time.perf_counter() - t0
        how = "generated (now cached)"
    else:
        how = f"cached ({cached})"
    if not _same_sequence(cached, out_seq):
        out_seq.parent.mkdir(parents=True, exist_ok=True)
        _copy_tree(cached, out_seq)
    return how, time.perf_counter() - t0


def _rows_table(rows: list[tuple[str, str]]) -> str:
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


def run_demo(out: Path, config: SlamConfig | None = None, tools: ToolsConfig | None = None) -> str:
    """Generate/reuse the default sequence (`tools.synth`), run the pipeline (`config`), evaluate
    (`tools.evaluation`); returns the summary table."""
    from slam.pipeline import run_pipeline
    from slam.sources import open_dataset

    cfg = config or load_config()
    tools = tools or load_tools_config()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log = (lambda m: print(m, file=sys.stderr)) if sys.stderr.isatty() else None
    seq = out / "sequence"
    how, gen_s = prepare_sequence(seq, tools.synth, log)
    meta = json.loads((seq / "synth.json").read_text())
    t0 = time.perf_counter()
    run_summary = run_pipeline(open_dataset(seq, cfg), cfg, out / "run", overwrite=True, progress=sys.stderr.isatty())
    run_s = time.perf_counter() - t0
    report = json.loads((out / "run" / "report.json").read_text())
    events = meta.get("revisit_events", [])
    rows = [
        ("sequence", f"{seq} ({meta['frames']} frames, {tools.synth.width_px}x{tools.synth.height_px}, {tools.synth.fps_hz:g} Hz, "
                     f"{tools.synth.rooms} rooms, seed {tools.synth.seed})"),
        ("objects", f"{meta['objects']} of {len(meta['classes_present'])} classes: {', '.join(meta['classes_present'])}"),
        ("ground-truth revisits", f"{len(events)} revisits ({meta['revisit_pairs']} frame pairs, revisits.csv)"),
        ("generation", f"{how}, {gen_s:.1f} s"),
        ("run", f"{out / 'run'}: {report.get('frames')} frames in {run_s:.1f} s ({report.get('frames_per_second')} frames/s)"),
    ]  # fmt: skip
    if "keyframes" in report:
        rows.append(("keyframes", str(report["keyframes"])))
    traj = out / "run" / "trajectory.tum"
    if traj.exists():
        try:
            from slam.evaluation.report import evaluate_trajectory_files

            m = evaluate_trajectory_files(traj, seq / "groundtruth.tum", tools.evaluation)
            rows.append(("ATE RMSE", f"{m.ate_rmse_m:.4f} m (SE(3) aligned, {m.matched} poses; max {m.ate_max_m:.4f} m)"))
            rows.append((f"RPE {m.rpe_delta_s:g} s", f"{m.rpe_time_trans_rmse_m:.4f} m, {m.rpe_time_rot_rmse_deg:.3f} deg RMSE"))
        except Exception as exc:  # evaluation is reported, never fatal for the demo
            rows.append(("ATE", f"not evaluated: {exc}"))
    if (out / "run" / "loops.csv").exists() and (out / "run" / "keyframes.tum").exists():
        try:
            from slam.evaluation.report import evaluate_run_loops

            ev = evaluate_run_loops(out / "run", tools.evaluation, seq / "groundtruth.tum")
            prec = "-" if ev.accepted == 0 else f"{100 * ev.precision:.0f} %"
            rows.append(("loops", f"{ev.accepted} accepted ({ev.true_positives} true, {ev.false_positives} false; precision {prec}), "
                                  f"{ev.loop_queries} keyframes with a true earlier partner"))  # fmt: skip
        except Exception as exc:
            rows.append(("loops", f"not evaluated: {exc}"))
    elif "loops" in report:
        rows.append(("loops", json.dumps(report["loops"])))
    tracking = report.get("tracking") or {}
    if tracking.get("lost_episodes"):
        outcomes = [e.get("outcome", "?") for e in tracking["lost_episodes"]]
        rows.append(("tracking losses", f"{len(outcomes)} ({', '.join(outcomes)}); {len(tracking.get('segments', []))} map segment(s) at the end"))
    if (out / "run" / "landmarks.json").exists():
        try:
            from slam.evaluation.semantics import evaluate_semantics_run

            lm = evaluate_semantics_run(out / "run", seq, tools.evaluation, cfg.semantics.classes).landmarks
            pct = lambda x: "n/a" if x != x else f"{100 * x:.0f} %"  # noqa: E731
            err = "n/a" if lm.median_error_m != lm.median_error_m else f"{100 * lm.median_error_m:.1f} cm"
            rows.append(("landmarks", f"{lm.n_landmarks} (detector {cfg.semantics.detector}): precision {pct(lm.precision)}, "
                                      f"recall {pct(lm.recall)} of {lm.n_objects} objects, median error {err}, "
                                      f"{lm.duplicates} duplicates"))  # fmt: skip
        except Exception as exc:
            rows.append(("landmarks", f"not evaluated: {exc}"))
    rows.append(("pipeline", run_summary))
    return _rows_table(rows)
