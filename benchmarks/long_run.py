"""Long runs: the pipeline over a long on-the-fly synthetic sequence, time per frame and memory per block.

Usage: python benchmarks/long_run.py [--frames 20000] [--every 2000] [--width 640 --height 480]
       [--seed 0] [--rooms 2] [--out DIR] [--profile] [--max-minutes M] [--set section.key=value ...]
       [--write BENCHMARKS.md [--section NAME]]   (or, without running: --from-log LOG / --from-json JSON)
The sequence is `SynthStream` (slam/synth/stream.py): rendered frame by frame while the pipeline
runs, never written. The source's iterator is wrapped so that at every `--every` frames (and at
the end) it records: wall time per frame over the last block, split into rendering (inside the
stream) and pipeline (everything else: features, odometry, graph, loops), the same split in CPU
time (steadier on a shared machine); the process's resident memory (psutil) and peak resident
memory (getrusage). Keyframes up to each checkpoint are counted afterwards from the run's
keyframes.tum (keyframe stamps are frame stamps, so the count is exact). Then: the least-squares
slope of memory against keyframes (MB per 1,000 keyframes, also for the first and second half of
the checkpoints, to see whether growth is linear), the ratio of the last block's pipeline time per
frame to the first block's, and the ATE of the whole run. `--profile` adds, per block, the CPU
time of each stage (the stage objects' methods, wrapped) and the sizes of the loop detector's
growing structures (online vocabulary, inverted index, stored keyframe features).
A run that stops (a stage raises, SIGTERM) is still reported up to where it stopped. Focal
lengths scale with the resolution (525 px at 640x480). Writes DIR/long_run.json and
DIR/long_run.md; the run's results folder is DIR/run. With --write BENCHMARKS.md the table
replaces this script's marked section there (`--section` names it; appended when absent), leaving
the rest of the file as it is.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path
from typing import Iterator

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import psutil  # noqa: E402

from slam.config import load_configs  # noqa: E402
from slam.evaluation.report import evaluate_trajectory_files  # noqa: E402
from slam.pipeline import RunStopped, run_pipeline  # noqa: E402
from slam.sources.base import Source  # noqa: E402
from slam.synth.stream import SynthStream  # noqa: E402
from slam.trajectory import poses_at, read_tum  # noqa: E402
from slam.atomic_files import write_text_atomic  # noqa: E402
from slam.types import RGBDFrame  # noqa: E402


def rss_mb() -> float:
    return psutil.Process().memory_info().rss / 2**20


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kilobytes on Linux


class MeteredStream(Source):
    """`stream`, with a checkpoint (time, memory) every `every` frames and at the end."""

    def __init__(self, stream: SynthStream, every: int, echo: bool = True, max_s: float | None = None, profiler=None) -> None:
        self.stream, self.every, self.echo, self.max_s, self.profiler = stream, every, echo, max_s, profiler
        self.path, self.format, self._camera, self._gt = stream.path, stream.format, stream.camera, stream.ground_truth
        self.checkpoints: list[dict] = []
        self.stopped_early_at: int | None = None  # frames yielded when the time budget ended the stream

    def __len__(self) -> int:
        return len(self.stream)

    @property
    def stamps_s(self) -> np.ndarray:
        return self.stream.stamps_s

    def info(self):
        return self.stream.info()

    def _checkpoint(self, frames: int, t_block: float, render_s: float, cpu_block: float, render_cpu_s: float, start: int) -> None:
        n = frames - start
        wall_s = time.perf_counter() - t_block
        cpu_s = time.process_time() - cpu_block
        row = {
            "frames": frames,
            "last_stamp_s": float(self.stream.stamps_s[frames - 1]),
            "wall_ms_per_frame": round(wall_s * 1e3 / n, 2),
            "render_ms_per_frame": round(render_s * 1e3 / n, 2),
            "pipeline_ms_per_frame": round((wall_s - render_s) * 1e3 / n, 2),
            # CPU time of the process (all threads) over the same stretches: steadier on a shared machine
            "render_cpu_ms_per_frame": round(render_cpu_s * 1e3 / n, 2),
            "pipeline_cpu_ms_per_frame": round((cpu_s - render_cpu_s) * 1e3 / n, 2),
            "rss_mb": round(rss_mb(), 1),
            "peak_mb": round(peak_mb(), 1),
            "load_average": round(os.getloadavg()[0], 2),
            "clock_utc": time.strftime("%H:%M:%S", time.gmtime()),
        }
        if self.profiler is not None:
            row.update(self.profiler.block(n))
        self.checkpoints.append(row)
        if self.echo:
            print(json.dumps(row), flush=True)

    def __iter__(self) -> Iterator[RGBDFrame]:
        n = len(self.stream)
        t_block, cpu_block, render_block, render_cpu, start = time.perf_counter(), time.process_time(), 0.0, 0.0, 0
        t_start = t_block
        for k in range(n):
            if k > 0 and k % self.every == 0:  # frames 0..k-1 are through the pipeline now
                self._checkpoint(k, t_block, render_block, cpu_block, render_cpu, start)
                t_block, cpu_block, render_block, render_cpu, start = time.perf_counter(), time.process_time(), 0.0, 0.0, k
                if self.max_s is not None and t_block - t_start > self.max_s:  # out of time: end the sequence here
                    self.stopped_early_at = k
                    return
            r0, c0 = self.stream.render_seconds, time.process_time()
            frame = self.stream.render(k)
            render_cpu += time.process_time() - c0
            render_block += self.stream.render_seconds - r0
            self._open_block = (t_block, render_block, cpu_block, render_cpu, start)
            yield frame
        self._open_block = None
        self._checkpoint(n, t_block, render_block, cpu_block, render_cpu, start)

    def close_block(self, frames_done: int) -> None:
        """After a stopped run: a last checkpoint for the block in progress (frames_done frames)."""
        ob = getattr(self, "_open_block", None)
        if ob is not None and frames_done > ob[4]:
            self._checkpoint(frames_done, *ob)
            self.checkpoints[-1]["partial_block"] = True
            self._open_block = None


class StageProfiler:
    """CPU time per stage and the size of the growing structures, per block: wraps the methods
    the pipeline calls on its stage objects (subclasses installed in their modules before the
    pipeline imports them) and keeps the objects to measure them. Instrumentation only: every
    call goes to the real method."""

    METHODS = {
        ("frontend.features", "FeatureExtractor"): ("features", ["extract"]),
        ("frontend.odometry", "VisualOdometry"): ("odometry", ["track"]),
        ("frontend.covisibility", "CovisibilityEdges"): ("covisibility", ["process"]),
        ("frontend.loops", "LoopDetector"): ("loops", ["process", "relocalise"]),
        ("backend.graph", "PoseGraph"): ("graph", ["add_keyframe", "add_edges", "add_loop"]),
    }

    def __init__(self) -> None:
        import importlib

        self.cpu_s: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self.objects: dict[str, object] = {}
        self._prev: dict[str, tuple[float, int]] = {}
        for (mod_name, cls_name), (tag, methods) in self.METHODS.items():
            mod = importlib.import_module(mod_name)
            setattr(mod, cls_name, self._wrap(getattr(mod, cls_name), tag, methods))

    def _wrap(self, cls, tag: str, methods: list[str]):
        prof = self

        class Profiled(cls):
            def __init__(self, *a, **k):
                super().__init__(*a, **k)
                prof.objects[tag] = self

        for name in methods:
            if not hasattr(cls, name):
                continue
            key = f"{tag}.{name}"

            def wrapper(self, *a, _orig=getattr(cls, name), _key=key, **k):
                c0 = time.process_time()
                try:
                    return _orig(self, *a, **k)
                finally:
                    prof.cpu_s[_key] = prof.cpu_s.get(_key, 0.0) + time.process_time() - c0
                    prof.calls[_key] = prof.calls.get(_key, 0) + 1

            setattr(Profiled, name, wrapper)
        Profiled.__name__ = Profiled.__qualname__ = cls.__name__
        return Profiled

    def block(self, frames: int) -> dict:
        """CPU ms per frame and per call of each wrapped method since the last block, and sizes."""
        per_frame, per_call = {}, {}
        for key in sorted(self.cpu_s):
            c0, n0 = self._prev.get(key, (0.0, 0))
            dc, dn = self.cpu_s[key] - c0, self.calls[key] - n0
            per_frame[key] = round(dc * 1e3 / frames, 2)
            per_call[key] = round(dc * 1e3 / max(dn, 1), 2)
            self._prev[key] = (self.cpu_s[key], self.calls[key])
        sizes: dict = {}
        loops = self.objects.get("loops")
        if loops is not None:
            voc = getattr(loops, "vocabulary", None)
            db = getattr(loops, "database", None)
            if voc is not None:
                sizes["vocabulary_words"] = len(voc)
                words = getattr(voc, "_words", None)
                if words is not None:
                    sizes["vocabulary_array_mb"] = round(words.nbytes / 2**20, 1)
            if db is not None:
                sizes["bow_documents"] = len(db)
                postings = getattr(db, "_postings", None)
                if postings is not None:
                    sizes["bow_postings"] = sum(len(p) for p in postings)
            kfs = getattr(loops, "_keyframes", None)
            if kfs:
                sizes["loop_keyframes"] = len(kfs)
                sizes["loop_keyframe_features_mb"] = round(
                    sum(sum(a.nbytes for a in vars(kf.features).values() if isinstance(a, np.ndarray)) for kf in kfs.values()) / 2**20, 1
                )
        return {"stage_cpu_ms_per_frame": per_frame, "stage_cpu_ms_per_call": per_call, **sizes}


def slope_per_1000(x: np.ndarray, y: np.ndarray) -> float | None:
    """Least-squares slope of y against x, times 1000 (None with fewer than 2 distinct x)."""
    if len(x) < 2 or np.ptp(x) == 0:
        return None
    return float(np.polyfit(x, y, 1)[0] * 1000.0)


def analyse(rows: list[dict], kf_stamps: np.ndarray) -> dict:
    for r in rows:
        r["keyframes"] = int(np.searchsorted(kf_stamps, r["last_stamp_s"] + 1e-6, side="right"))
    kf = np.array([r["keyframes"] for r in rows], float)
    mem = np.array([r["rss_mb"] for r in rows], float)
    h = len(rows) // 2
    first, last = rows[0], rows[-1]
    return {
        "rss_mb_per_1000_keyframes": slope_per_1000(kf, mem),
        "rss_mb_per_1000_keyframes_first_half": slope_per_1000(kf[: h + 1], mem[: h + 1]),
        "rss_mb_per_1000_keyframes_second_half": slope_per_1000(kf[h:], mem[h:]),
        "pipeline_ms_ratio_last_to_first_block": round(last["pipeline_ms_per_frame"] / first["pipeline_ms_per_frame"], 3),
        "pipeline_cpu_ms_ratio_last_to_first_block": round(last["pipeline_cpu_ms_per_frame"] / max(first["pipeline_cpu_ms_per_frame"], 1e-9), 3),
        "pipeline_cpu_ms_per_frame_slope_per_1000_keyframes": slope_per_1000(kf, np.array([r["pipeline_cpu_ms_per_frame"] for r in rows], float)),
        "wall_ms_ratio_last_to_first_block": round(last["wall_ms_per_frame"] / first["wall_ms_per_frame"], 3),
    }


def markdown(rows: list[dict], summary: dict) -> str:
    lines = [
        "| frames | keyframes | wall ms/frame | render ms/frame | pipeline ms/frame | render CPU ms/frame | pipeline CPU ms/frame | RSS, MB | peak RSS, MB | load avg |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['frames']} | {r['keyframes']} | {r['wall_ms_per_frame']:.1f} | {r['render_ms_per_frame']:.1f} | "
            f"{r['pipeline_ms_per_frame']:.1f} | {r.get('render_cpu_ms_per_frame', float('nan')):.1f} | "
            f"{r.get('pipeline_cpu_ms_per_frame', float('nan')):.1f} | {r['rss_mb']:.0f} | {r['peak_mb']:.0f} | {r['load_average']:.1f} |"
        )
    s = summary

    def f(v, fmt="{:.1f}"):
        return "-" if v is None else fmt.format(v)

    lines += [
        "",
        f"- memory vs keyframes (least squares over the checkpoints): {f(s['rss_mb_per_1000_keyframes'])} MB per 1,000 "
        f"keyframes (first half {f(s['rss_mb_per_1000_keyframes_first_half'])}, second half "
        f"{f(s['rss_mb_per_1000_keyframes_second_half'])})",
        f"- pipeline time per frame, last block / first block: CPU {f(s.get('pipeline_cpu_ms_ratio_last_to_first_block'), '{:.2f}')}, "
        f"wall {s['pipeline_ms_ratio_last_to_first_block']:.2f} (wall with rendering: {s['wall_ms_ratio_last_to_first_block']:.2f}); "
        f"pipeline CPU ms/frame against keyframes, least squares: {f(s.get('pipeline_cpu_ms_per_frame_slope_per_1000_keyframes'), '{:+.2f}')} ms per 1,000 keyframes",
        f"- whole run: {s['frames']} frames, {s['keyframes']} keyframes, {s['loops_accepted']} loops accepted, "
        f"ATE RMSE {f(s.get('ate_rmse_cm'), '{:.2f}')} cm, {s['total_s']:.0f} s "
        f"(outputs after the last frame: {s['finish_s']:.1f} s), peak RSS {s['peak_mb']:.0f} MB",
    ]
    if s.get("ate_block_cm"):
        lines.append("- ATE RMSE per block of frames (the whole run's alignment), cm: " + ", ".join(f(v, "{:.2f}") for v in s["ate_block_cm"]))
    if s.get("stopped"):
        st = s["stopped"]
        lines.append(f"- **the run stopped at frame {st.get('frame_index')} of {s['requested_frames']}** ({st.get('reason')}, stage "
                     f"{st.get('stage')})" + (f": {st.get('cause') or st.get('message')}" if (st.get('cause') or st.get('message')) else ""))
    if s.get("stopped_early_at"):
        lines.append(f"- the time budget (--max-minutes) ended the sequence at frame {s['stopped_early_at']} of {s['requested_frames']}")
    if rows and "stage_cpu_ms_per_frame" in rows[0]:
        stages = ["features", "odometry", "covisibility", "loops", "graph"]
        lines += [
            "",
            "Per block, CPU ms per frame of each stage (`--profile`), the loop detector's CPU ms per keyframe and its online vocabulary:",
            "",
            "| frames | keyframes | " + " | ".join(stages) + " | loops ms per keyframe | vocabulary words | BoW postings | keyframe features, MB |",
            "|---:|---:|" + "---:|" * (len(stages) + 4),
        ]
        for r in rows:
            pf = r["stage_cpu_ms_per_frame"]
            cells = [sum(v for k, v in pf.items() if k.startswith(st + ".")) for st in stages]
            lines.append(
                f"| {r['frames']} | {r['keyframes']} | " + " | ".join(f"{c:.1f}" for c in cells)
                + f" | {r['stage_cpu_ms_per_call'].get('loops.process', float('nan')):.1f} | {r.get('vocabulary_words', '-')} | "
                f"{r.get('bow_postings', '-')} | {r.get('loop_keyframe_features_mb', '-')} |"
            )
    return "\n".join(lines) + "\n"


def markers(name: str) -> tuple[str, str]:
    """The lines around a section this script owns in a markdown file (one per --section name)."""
    tag = "long_run.py" if name == "default" else f"long_run.py {name}"
    return f"<!-- {tag}: begin -->", f"<!-- {tag}: end -->"


def benchmarks_section(doc: dict, md: str, machine: str, name: str = "default") -> str:
    s = doc["summary"]
    begin, end = markers(name)
    overrides = doc.get("overrides") or []
    title = f"### long run: on-the-fly synthetic sequence, {s['frames']} of {s['requested_frames']} frames at {doc['width']}x{doc['height']}"
    if overrides:
        title += ", " + ", ".join(f"`{o}`" for o in overrides)
    return "\n".join([
        begin,
        title,
        "",
        f"- Measured: {doc['measured_utc']}; machine: {machine}",
        f"- Command: `{doc['command']}` (written by `benchmarks/long_run.py`; rerun it to refresh this section)",
        "- The frames are rendered while the pipeline runs (`slam.synth.stream.SynthStream`, never written): the "
        "camera repeats its tour of the house (there and back through the rooms). Per block of frames: wall time "
        "per frame, split into rendering (inside the source) and pipeline (everything else); resident memory "
        "(psutil) and peak resident memory at the block's end; keyframes so far (from keyframes.tum). Detector "
        f"none; focal length scaled to the resolution ({doc['fx_px']:g} px).",
        "",
        md.rstrip(),
        end,
    ]) + "\n"


def write_section(path: Path, section: str, name: str = "default") -> None:
    """Replace the marked section `name` of `path` (append it when absent), leaving the rest as it is."""
    begin, end = markers(name)
    text = path.read_text() if path.exists() else ""
    a, b = text.find(begin), text.find(end)
    if a >= 0 and b > a:
        text = text[:a] + section + text[b + len(end):].lstrip("\n")
    else:
        text = text.rstrip("\n") + "\n\n" + section
    write_text_atomic(path, text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--every", type=int, default=2000, help="checkpoint every N frames")
    ap.add_argument("--width", type=int, default=640, help="image width, px (focal length scales with it)")
    ap.add_argument("--height", type=int, default=480, help="image height, px")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rooms", type=int, default=None, help="rooms in the house (default synth.rooms)")
    ap.add_argument("--threads", type=int, default=0, help="ray-casting threads (0 = all cores)")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "runs" / "bench-long-run")
    ap.add_argument("--max-minutes", type=float, default=None, help="end the sequence at the first checkpoint after this long (the run then finishes normally)")
    ap.add_argument("--profile", action="store_true", help="also CPU time per stage and sizes of the growing structures per block")
    ap.add_argument("--write", type=Path, default=None, help="put the table into this markdown file's long-run section")
    ap.add_argument("--section", default="default", help="name of the section --write replaces (one per kind of run)")
    ap.add_argument("--from-json", type=Path, default=None, help="no run: take the table from this long_run.json (with --write)")
    ap.add_argument("--from-log", type=Path, default=None, help="no run: the checkpoints this script printed (a log) and the results in OUT/run")
    ap.add_argument("--set", action="append", default=[], help="configuration override section.key=value")
    args = ap.parse_args()
    if args.frames < 2 or args.every < 1:
        ap.error("--frames must be >= 2 and --every >= 1")
    if args.from_json is not None:
        if args.write is None:
            ap.error("--from-json needs --write")
        doc = json.loads(args.from_json.read_text())
        doc.setdefault("measured_utc", time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(args.from_json.stat().st_mtime)))
        doc.setdefault("machine", f"{os.cpu_count()} logical CPUs, {psutil.virtual_memory().total / 2**30:.0f} GiB RAM, shared with other jobs (load average in the table)")
        write_section(args.write, benchmarks_section(doc, markdown(doc["checkpoints"], doc["summary"]), doc["machine"], args.section), args.section)
        print(f"written to {args.write}", flush=True)
        return

    config, tools = load_configs(overrides=["semantics.detector=none", *args.set])
    update = {"frames": args.frames, "seed": args.seed, "width_px": args.width, "height_px": args.height,
              "fx_px": tools.synth.fx_px * args.width / 640.0, "fy_px": tools.synth.fy_px * args.height / 480.0}  # fmt: skip
    if args.rooms is not None:
        update["rooms"] = args.rooms
    synth_cfg = tools.synth.model_copy(update=update)
    if args.from_log is not None:  # no run: the checkpoints printed by an earlier one, its results in OUT/run
        rows = [json.loads(line) for line in args.from_log.read_text().splitlines() if line.startswith('{"frames"')]
        if not rows:
            ap.error(f"{args.from_log}: no checkpoint lines")
        finish(args, tools.evaluation, synth_cfg, rows, None, None, None, None, None)
        return
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    stream = SynthStream(synth_cfg, threads=args.threads)
    setup_s = time.perf_counter() - t0
    profiler = StageProfiler() if args.profile else None
    max_s = None if args.max_minutes is None else args.max_minutes * 60.0
    metered = MeteredStream(stream, args.every, max_s=max_s, profiler=profiler)
    print(f"{args.frames} frames at {args.width}x{args.height} (fx {synth_cfg.fx_px:g} px), setup {setup_s:.1f} s, "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}", flush=True)  # fmt: skip
    t_run = time.perf_counter()
    stopped = None
    try:
        summary_line = run_pipeline(metered, config, args.out / "run", overwrite=True)
    except RunStopped as exc:  # a stage failed (or a signal): the results so far are written, report them
        summary_line = exc.line()
        stopped = {k: v for k, v in exc.stopped.items() if isinstance(v, (str, int, float, type(None)))}
        if exc.__cause__ is not None:
            stopped["cause"] = f"{type(exc.__cause__).__name__}: {str(exc.__cause__).strip().splitlines()[-1][:300]}"
        if exc.frame_index is not None:
            metered.close_block(exc.frame_index)  # frames before the stopping one went all through
    total_s = time.perf_counter() - t_run
    print(summary_line, flush=True)
    finish(args, tools.evaluation, synth_cfg, metered.checkpoints, total_s, setup_s, stream.render_seconds, metered.stopped_early_at, stopped)


def block_ate_cm(run: Path, rows: list[dict], T_gt_est: np.ndarray, max_dt_s: float) -> list[float | None]:
    """ATE RMSE (cm) of the frames of each checkpoint's block, under the whole run's alignment
    `T_gt_est`: whether the error stays where it was or grows with the tours (None: no frame)."""
    est, gt = read_tum(run / "trajectory.tum"), read_tum(run / "groundtruth.tum")
    ok, G = poses_at(gt, est.stamps_s, max_dt_s)
    p = est.T_world_cam[ok][:, :3, 3] @ T_gt_est[:3, :3].T + T_gt_est[:3, 3]
    err, stamps = np.linalg.norm(p - G[:, :3, 3], axis=1), est.stamps_s[ok]
    out, start = [], -np.inf
    for r in rows:
        sel = (stamps > start) & (stamps <= r["last_stamp_s"] + 1e-6)
        out.append(round(float(np.sqrt(np.mean(err[sel] ** 2))) * 100, 2) if sel.any() else None)
        start = r["last_stamp_s"] + 1e-6
    return out


def finish(args, evaluation, synth_cfg, rows, total_s, setup_s, render_s, stopped_early_at, stopped) -> None:
    """Keyframes per checkpoint, slopes, ATE; writes long_run.json / .md (and the BENCHMARKS section)."""
    run = args.out / "run"
    report = json.loads((run / "report.json").read_text())
    kf_stamps = np.sort(read_tum(run / "keyframes.tum").stamps_s)
    if stopped is None and report.get("stopped") and not report["stopped"].get("completed", False):
        stopped = {k: v for k, v in report["stopped"].items() if isinstance(v, (str, int, float, type(None)))}
    summary = analyse(rows, kf_stamps)
    block_s = sum(r["wall_ms_per_frame"] * (r["frames"] - (rows[i - 1]["frames"] if i else 0)) for i, r in enumerate(rows)) / 1e3
    summary.update(
        frames=report["frames"],
        keyframes=report["keyframes"],
        loops_accepted=report["loops"]["accepted"],
        loops_rejected=report["loops"]["rejected"],
        total_s=round(total_s if total_s is not None else report["seconds"], 1),
        finish_s=round(max((total_s if total_s is not None else report["seconds"]) - block_s, 0.0), 1),
        peak_mb=round(peak_mb() if total_s is not None else report["peak_memory_mb"], 1),
        stage_ms_per_frame=report["stage_ms_per_frame"],
        render_seconds=None if render_s is None else round(render_s, 1),
        requested_frames=args.frames,
        stopped_early_at=stopped_early_at,
        stopped=stopped,
    )
    try:
        m = evaluate_trajectory_files(run / "trajectory.tum", run / "groundtruth.tum", evaluation)
        summary["ate_rmse_cm"] = round(m.ate_rmse_m * 100, 2)
        summary["ate_max_cm"] = round(m.ate_max_m * 100, 2)
        summary["ate_block_cm"] = block_ate_cm(run, rows, m.T_gt_est, evaluation.association_max_dt_s)
    except Exception as exc:  # an evaluation failure must not lose the timing table
        summary["ate_error"] = str(exc)
    argv = sys.argv[1:]
    if args.from_log is not None:  # the command of the run itself, not of this recovery
        i = argv.index("--from-log") if "--from-log" in argv else -1
        argv = argv[:i] + argv[i + 2 :] if i >= 0 else [a for a in argv if not a.startswith("--from-log")]
        argv = [a for a in argv if a not in ("--write", str(args.write), "--section", args.section)]
    command = "python benchmarks/long_run.py " + " ".join(argv)
    measured = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime((run / "report.json").stat().st_mtime))
    machine = f"{os.cpu_count()} logical CPUs, {psutil.virtual_memory().total / 2**30:.0f} GiB RAM, shared with other jobs (load average in the table)"
    doc = {"command": command, "measured_utc": measured, "machine": machine, "width": args.width, "height": args.height, "fx_px": synth_cfg.fx_px,
           "overrides": list(args.set), "setup_s": setup_s if setup_s is None else round(setup_s, 2), "checkpoints": rows, "summary": summary}  # fmt: skip
    write_text_atomic(args.out / "long_run.json", json.dumps(doc, indent=1) + "\n")
    md = markdown(rows, summary)
    write_text_atomic(args.out / "long_run.md", f"Command: `{command}`\n\n" + md)
    print(md)
    if args.write is not None:
        write_section(args.write, benchmarks_section(doc, md, machine, args.section), args.section)
        print(f"written to {args.write}", flush=True)


if __name__ == "__main__":
    main()
