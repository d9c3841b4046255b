"""The pipeline: wires the stages over a source and writes a run's results folder.

Per frame: decode (the source, read ahead by a background thread: slam/sources/prefetch.py,
`source.prefetch_frames`) -> ORB features -> visual odometry against the current keyframe.
Per new keyframe: its odometry edge into the GTSAM pose graph, then bag-of-words loop detection,
geometric verification, and each verified loop offered to the graph (which may reject it).
Every frame's pose is kept relative to its keyframe, so the written trajectory follows the
loop-closed graph: T_world_cam(frame) = T_world_kf(optimised) @ T_kf_cam(frame).

Tracking loss: a frame the odometry cannot track gets no pose. While lost, each frame with enough
features is tried against the keyframe database (`LoopDetector.relocalise`); a match restarts
tracking at that frame, tied to the matched keyframe. After `relocalisation.timeout_s` without
one, the next such frame starts a new map segment (a new connected part of the graph, see
backend/graph.py), which a later pair of agreeing loops merges into the older one.

Writes into the results folder: trajectory.tum (every frame with a pose), keyframes.tum,
groundtruth.tum (when the source has ground truth, at the stamps of trajectory.tum), loops.csv (one row per geometrically verified
loop candidate), graph.g2o, config.yaml and report.json.

A run stopped early (Ctrl-C, SIGTERM, an exception in a stage or the source) still writes all of
that for the frames fully processed so far; report.json's "stopped" says where and why, and
`run_pipeline` then raises `RunStopped` (the CLI turns it into exit status 130, 143 or 1).
"""

from __future__ import annotations

import json
import resource
import shutil
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import psutil

from slam.config import BundleConfig, SlamConfig, dump_config
from slam.errors import InputError
from slam.pipeline.clock import STAGES, StageClock
from slam.pipeline.records import LOOPS_CSV_HEADER
from slam.sources.base import Source
from slam.trajectory import poses_at, write_text_atomic, write_tum
from slam.types import CameraIntrinsics, Trajectory

STOP_EXIT_STATUS = {"SIGINT": 130, "SIGTERM": 143, "exception": 1}  # exit status of `slam run` per stop reason


class Terminated(BaseException):
    """A second SIGTERM during a run: stop at once (the first one stops at the next frame boundary)."""


class RunStopped(Exception):
    """The run stopped before the end of its input; raised by `run_pipeline` after everything
    estimated so far was written. `stopped` is report.json's "stopped" section (reason "SIGINT",
    "SIGTERM" or "exception", frame_index, stamp_s, stage, message); an exception's cause is
    chained as `__cause__`."""

    def __init__(self, summary: str, stopped: dict, out: Path) -> None:
        self.summary = summary
        self.stopped = stopped
        self.out = Path(out)
        self.reason: str = stopped["reason"]
        self.frame_index: int | None = stopped["frame_index"]
        super().__init__(self.line())

    def line(self) -> str:
        where = "before the first frame" if self.frame_index is None else f"at frame {self.frame_index}"
        return f"stopped {where} ({self.reason}): outputs written to {self.out}"

    @property
    def exit_status(self) -> int:
        """130 (SIGINT), 143 (SIGTERM), 2 (bad input met mid-run), 1 (any other exception)."""
        if self.reason == "exception" and isinstance(self.__cause__, InputError):
            return 2
        return STOP_EXIT_STATUS[self.reason]


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class _StopOnSignal:
    """SIGINT/SIGTERM during a run ask it to stop at the next frame boundary, so no frame is left
    half processed; a second signal stops at once (KeyboardInterrupt / Terminated). While the
    results are written (stage "output") the first signal is only noted, the next aborts. Installed
    only in the main thread (signals reach no other); `restore` puts the previous handlers back."""

    def __init__(self, clock: StageClock) -> None:
        self.signal_name: str | None = None  # "SIGINT" or "SIGTERM" once one arrived
        self.stage_at_signal: str | None = None
        self._clock = clock  # its stage is the one running now (the loop keeps it up to date)
        self._previous: dict[int, object] = {}
        self._noted_while_writing = False

    def install(self) -> "_StopOnSignal":
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    previous = signal.signal(sig, self._handle)
                except (ValueError, OSError):
                    continue
                self._previous[sig] = signal.SIG_DFL if previous is None else previous
        return self

    @property
    def stage(self) -> str:
        return self._clock.stage

    def restore(self) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        self._previous.clear()

    def _handle(self, signum: int, _frame) -> None:
        name = "SIGINT" if signum == signal.SIGINT else "SIGTERM"
        if self.stage == "output":
            if not self._noted_while_writing:
                self._noted_while_writing = True
                print(f"{name}: writing the results, please wait (again to abort)", file=sys.stderr)
                return
        elif self.signal_name is None:
            self.signal_name, self.stage_at_signal = name, self.stage
            print(f"{name}: stopping after this frame and writing the results (again to stop at once)", file=sys.stderr)
            return
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise Terminated


def prepare_out_dir(out: Path, overwrite: bool) -> Path:
    """Create the results folder; refuse a non-empty one unless `overwrite`."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(out, "exists and is not a folder")
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise InputError(out, "results folder is not empty (use --overwrite to replace it)")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def _ranges(indices: list[int]) -> list[list[int]]:
    """[3, 4, 5, 9] -> [[3, 5], [9, 9]] (inclusive frame index ranges)."""
    out: list[list[int]] = []
    for i in indices:
        if out and i == out[-1][1] + 1:
            out[-1][1] = i
        else:
            out.append([i, i])
    return out


def _peak_memory_mb() -> float:
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kilobytes on Linux
    return max(peak_kb / 1024.0, psutil.Process().memory_info().rss / 2**20)


class _Progress:
    """A rich progress bar on a terminal, nothing otherwise."""

    def __init__(self, enabled: bool, total: int) -> None:
        self._p = None
        if enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self._p = Progress(
                TextColumn("[bold]slam run"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[info]}"),
                TimeRemainingColumn(),
                transient=False,
            )
            self._p.start()
            self._task = self._p.add_task("frames", total=total or None, info="")

    def advance(self, info: str) -> None:
        if self._p is not None:
            self._p.update(self._task, advance=1, info=info)

    def close(self) -> None:
        if self._p is not None:
            self._p.stop()


def _open_recording(config: SlamConfig, path: Path | None, spawn: bool):
    """A RerunLogger for `--rerun FILE.rrd` / `--rerun-spawn`, or None."""
    if path is None and not spawn:
        return None
    from slam.rerun_log import RerunLogger

    logger = RerunLogger(config.rerun, config.semantics.classes)
    return logger.spawn() if spawn else logger.open(path)


def _record_frame(rec, frame, tracked, T_world_cam: np.ndarray) -> None:
    boxes = ids = None
    if tracked is not None and len(tracked):
        boxes = np.array([b.box_xyxy for b in tracked.boxes], dtype=np.float64)
        ids = [b.class_id for b in tracked.boxes]
    rec.log_frame(frame.rgb, frame.depth_m, boxes, T_world_cam, frame.stamp_s, camera=frame.camera, box_class_ids=ids)


def _record_map(rec, out: Path, stamp_s: float, config: SlamConfig) -> None:
    """The exported semantic map and landmarks, at the end of the recording."""
    from slam.report.files import read_landmarks, read_semantic_map

    smap = read_semantic_map(out)
    if smap is not None and len(smap):
        rec.log_map(stamp_s, smap.points_m, colours=smap.colours, class_ids=smap.class_ids)
    landmarks = read_landmarks(out, config.semantics.classes) or []
    if landmarks:
        rec.log_landmarks(
            stamp_s,
            np.array([lm.box_centre_m if lm.box_centre_m is not None else lm.centroid_m for lm in landmarks]),
            np.array([lm.extent_m if lm.extent_m is not None else np.full(3, 0.1) for lm in landmarks]),
            [lm.label for lm in landmarks],
            [lm.class_id if lm.class_id is not None else 0 for lm in landmarks],
        )


def _record_loop(rec, r, stamp_s: float, graph) -> None:
    """A decided loop in the recording: the corrected keyframes when accepted."""
    if r.accepted:
        rec.update_keyframes(stamp_s, graph.poses())
    rec.log_loop(stamp_s, r.query_kf, r.match_kf, r.accepted)


def resolve_auto(config: SlamConfig, source: Source) -> SlamConfig:
    """The configuration with its source-dependent "auto" values decided (what config.yaml then
    records): `odometry.depth_residual` is on when the source's depth is registered to colour."""
    if config.odometry.depth_residual == "auto":
        odometry = config.odometry.model_copy(update={"depth_residual": bool(source.depth_registered)})
        config = config.model_copy(update={"odometry": odometry})
    return config


def bundle_adjust(graph, keyframes, colour: CameraIntrinsics, config: BundleConfig, depth_registered: bool) -> dict:
    """The final bundle adjustment: point tracks over the graph's keyframe pairs
    (frontend.tracks), then keyframes and points optimised with the pose graph; its report."""
    from frontend.tracks import build_tracks

    n = len(graph.keyframe_ids)
    if n > config.max_keyframes:
        return {"enabled": True, "skipped": f"{n} keyframes, over bundle.max_keyframes ({config.max_keyframes})"}
    t0 = time.perf_counter()
    tracks = build_tracks(keyframes, graph.poses(), graph.edge_pairs(), config, colour)
    t1 = time.perf_counter()
    try:
        out = graph.bundle_adjust(tracks, colour, config, depth_registered)
    except RuntimeError as exc:  # GTSAM: an indeterminate system; the pose graph's estimate stays
        out = {"failed": _one_line(exc)}
    return {"enabled": True, "tracks": tracks.num_tracks, "observations": len(tracks), **out,
            "tracks_ms": round(1000 * (t1 - t0), 1), "optimise_ms": round(1000 * (time.perf_counter() - t1), 1)}


def keep_frame_under_way(frames_done: int, per_frame: Sequence[list], in_graph: Callable[[int], bool]) -> bool:
    """After a stop: whether the frame under way (one past the `frames_done` finished ones) is
    kept. A frame stopped half way (a second signal, an exception) is kept when all its per-frame
    results were recorded (`per_frame`: stamps, keyframe ids, T_kf_cam, methods, one entry more
    than `frames_done` each) and the keyframe it is tracked against is in the graph: that
    keyframe may be the frame itself, and keyframes.tum never lists a keyframe whose frame
    trajectory.tum lacks. Only its remaining stages (loops, ...) are skipped then. Otherwise it
    leaves nothing behind."""
    if any(len(values) != frames_done + 1 for values in per_frame):
        return False
    return bool(in_graph(per_frame[1][-1]))


def run_pipeline(
    source: Source,
    config: SlamConfig,
    out: Path,
    *,
    overwrite: bool = False,
    progress: bool = False,
    rerun: Path | None = None,
    rerun_spawn: bool = False,
) -> str:
    """Run SLAM over `source`, write the results folder `out` (with report.html), return a
    one-line summary. `rerun` records the run to an .rrd file; `rerun_spawn` streams it to a
    rerun viewer."""
    from backend.graph import PoseGraph
    from slam.semantic_stage import SemanticStage
    from slam.pipeline.loop_closing import LoopCloser
    from frontend.features import FeatureExtractor, colour_camera
    from frontend.covisibility import CovisibilityEdges
    from frontend.loops import LoopDetector
    from frontend.odometry import VisualOdometry
    from frontend.reuse import KeyframeReuse
    from slam.input_checks import InputMonitor
    from slam.tracking_loss import TrackingLoss
    from slam.sources.prefetch import Prefetched, prefetched

    config = resolve_auto(config, source)
    # detector from semantics.detector (`--detector`); a bad spec fails before anything is written
    semantics = SemanticStage(config, source.camera, None)
    out = prepare_out_dir(out, overwrite)
    write_text_atomic(out / "config.yaml", dump_config(config))
    camera = source.camera
    colour = colour_camera(camera, config.features)
    extractor = FeatureExtractor(config.features, camera)
    odometry = VisualOdometry(config.odometry, config.keyframes, colour, depth_camera=camera)
    detector = LoopDetector(config.loops, colour, source.depth_registered)
    covisibility = CovisibilityEdges(config.covisibility, colour)
    graph = PoseGraph(config.backend)
    reuse = KeyframeReuse(config.keyframes, graph, detector) if config.keyframes.reuse else None
    odometry.reuse = reuse
    reuse_edges = 0  # reuse edges that entered the graph (a keyframe pair without a factor yet)
    monitor = InputMonitor(config.input_checks)
    rec = _open_recording(config, rerun, rerun_spawn)

    clock = StageClock()
    seconds = clock.seconds
    stamps: list[float] = []
    frame_kf: list[int] = []
    frame_T_kf_cam: list[np.ndarray] = []
    methods: list[str] = []
    kf_stamps: dict[int, float] = {}
    kf_frames: dict[int, int] = {}
    loss = TrackingLoss(config.relocalisation, odometry, detector, graph)
    bar = _Progress(progress, len(source))

    closer = LoopCloser(
        detector, graph, config.loops, config.relocalisation, reuse=reuse, clock=clock,
        after_correction=[("semantics", semantics.on_optimised)],
        on_decided=None if rec is None else (lambda r, stamp_s: _record_loop(rec, r, stamp_s, graph)),
    )

    t_start = time.perf_counter()
    cpu_start = time.process_time()
    frames = prefetched(iter(source), config.source.prefetch_frames)
    # per-frame results are kept for the frames fully processed: `frames_done` of them, the last
    # one `last_frame` (index, stamp); a stop mid-frame keeps or drops the frame under way (below)
    frames_done, last_frame = 0, None
    under_way: tuple[int, float] | None = None  # (index, stamp) of the last frame whose results were recorded
    stop: tuple[str, BaseException | None] | None = None  # (reason, exception) of an early stop
    stopper = _StopOnSignal(clock).install()
    try:
        while True:
            if stopper.signal_name is not None:
                stop = (stopper.signal_name, None)
                break
            clock.stage = "decode"
            t0 = time.perf_counter()
            try:
                frame = next(frames)
            except StopIteration:
                break
            check = monitor.check(frame)
            if check.skip:  # a duplicate or out-of-order stamp: reported, not processed
                seconds["decode"] += time.perf_counter() - t0
                continue
            t1 = time.perf_counter()
            clock.stage = "features"
            feats = extractor.extract(frame.rgb, frame.depth_m)
            t2 = time.perf_counter()
            clock.stage = "odometry"
            track = odometry.track(frame, feats, depth_trusted=check.depth_trusted)
            track = loss.on_frame(frame, feats, track, kf_frames)  # relocalised or a new segment when lost
            t3 = time.perf_counter()
            seconds["decode"] += t1 - t0
            seconds["features"] += t2 - t1
            seconds["odometry"] += t3 - t2
            clock.stage = "semantics"
            tracked = semantics.on_frame(frame, [kf.frame_index for kf in track.new_keyframes])
            seconds["semantics"] += time.perf_counter() - t3
            stamps.append(frame.stamp_s)
            frame_kf.append(track.kf_id)
            frame_T_kf_cam.append(track.T_kf_cam)
            methods.append(track.method)
            under_way = (int(frame.index), float(frame.stamp_s))
            edges = {e.to_kf: e for e in track.edges}
            for kf in track.new_keyframes:
                clock.stage = "backend"
                t4 = time.perf_counter()
                edge = edges.get(kf.kf_id)
                new_segment = track.method == "segment" and kf.kf_id == track.kf_id
                lost_from = max_offset_m = None
                if edge is not None:
                    guess = graph.pose(edge.from_kf) @ edge.T_from_to
                elif new_segment:  # where tracking was lost, and how far the camera can be from there
                    start = loss.segment_start
                    guess, lost_from, max_offset_m = start["guess"], start["lost_from"], start["max_offset_m"]
                else:
                    guess = np.eye(4)
                graph.add_keyframe(kf.kf_id, guess, edge, new_segment=new_segment, lost_from=lost_from, max_offset_m=max_offset_m)
                kf_stamps[kf.kf_id] = kf.stamp_s
                kf_frames[kf.kf_id] = kf.frame_index
                window_poses = {k: graph.pose(k) for k in (*covisibility.recent_kf_ids, kf.kf_id) if graph.has_keyframe(k)}
                graph.add_edges(covisibility.process(kf, window_poses))
                clock.stage = "semantics"
                t_sem = time.perf_counter()
                seconds["backend"] += t_sem - t4
                semantics.on_keyframe(kf.kf_id, kf.frame_index, graph)
                seconds["semantics"] += time.perf_counter() - t_sem
                if rec is not None:
                    rec.log_keyframe(kf.kf_id, kf.stamp_s, graph.pose(kf.kf_id))
                closer.on_keyframe(kf, frame.stamp_s)
            if track.reuse_edge is not None:  # switched to an earlier keyframe (frontend/reuse.py)
                e = track.reuse_edge
                if not graph.has_edge(e.from_kf, e.to_kf):
                    clock.stage = "backend"
                    t8 = time.perf_counter()
                    reuse_edges += graph.add_edges([e])
                    seconds["backend"] += time.perf_counter() - t8
            if rec is not None and track.T_kf_cam is not None:
                _record_frame(rec, frame, tracked, graph.pose(track.kf_id) @ track.T_kf_cam)
            bar.advance(f"kf {len(kf_stamps)}  loops {graph.num_loops_accepted}  {track.method}")
            frames_done, last_frame = frames_done + 1, (int(frame.index), float(frame.stamp_s))
    except KeyboardInterrupt as exc:  # a second Ctrl-C, or SIGINT with another handler in charge
        stop = ("SIGINT", exc)
    except Terminated as exc:
        stop = ("SIGTERM", exc)
    except Exception as exc:  # a stage or the source failed: write what there is, then say why
        stop = ("exception", exc)
    finally:
        bar.close()
        if isinstance(frames, Prefetched):
            frames.close()
    kept_under_way = keep_frame_under_way(frames_done, (stamps, frame_kf, frame_T_kf_cam, methods), graph.has_keyframe)
    if kept_under_way:
        frames_done, last_frame = frames_done + 1, under_way
    for per_frame in (stamps, frame_kf, frame_T_kf_cam, methods):
        del per_frame[frames_done:]
    stopped = {
        "completed": stop is None,
        "reason": "end of input" if stop is None else stop[0],
        "message": (
            "" if stop is None or stop[1] is None
            else f"a second {stop[0]}: stopped at once, " + (
                "the rest of the frame under way skipped" if kept_under_way else "the frame under way dropped")
            if stopper.signal_name is not None and isinstance(stop[1], (KeyboardInterrupt, Terminated))
            else _one_line(stop[1])
        ),
        "frame_index": None if last_frame is None else last_frame[0],
        "stamp_s": None if last_frame is None else last_frame[1],
        "stage": None if stop is None else (stopper.stage_at_signal if stop[1] is None else stopper.stage),
    }

    def write_outputs() -> str:
        """Every end-of-run output, at the normal end and after an early stop alike. Each output
        is written on its own: one that fails is listed in report.json's stopped.write_errors and
        the others are still written (the first failure is raised after a complete run)."""
        failures: list[Exception] = []

        def step(name: str, write, default=None):
            try:
                return write()
            except Exception as exc:  # must neither stop the other outputs nor mask why the run stopped
                failures.append(exc)
                stopped.setdefault("write_errors", []).append(f"{name}: {_one_line(exc)}")
                return default

        clock.stage = "output"
        if config.backend.final_optimisation:
            t_b = time.perf_counter()
            step("final optimisation", graph.optimise)
            seconds["backend"] += time.perf_counter() - t_b
        bundle_report = {"enabled": False}
        if config.bundle.enabled:
            t_b = time.perf_counter()
            bundle_report = step("bundle adjustment", lambda: bundle_adjust(graph, detector.keyframes, colour, config.bundle, source.depth_registered), bundle_report)
            seconds["backend"] += time.perf_counter() - t_b
        t_sem = time.perf_counter()
        semantics_report = step("semantics", lambda: semantics.finish(out, graph, kf_stamps))
        if semantics_report is None:
            semantics_report = {"enabled": False, "detector": semantics.detector_spec, "files": [],
                                "note": "writing the semantic outputs failed (see stopped.write_errors)"}
        seconds["semantics"] += time.perf_counter() - t_sem
        t8 = time.perf_counter()
        kf_poses = step("graph poses", graph.poses, {})
        with_pose = np.array([k in kf_poses and T is not None for k, T in zip(frame_kf, frame_T_kf_cam)], dtype=bool)
        T_world = np.array(
            [kf_poses[k] @ T for k, T, ok in zip(frame_kf, frame_T_kf_cam, with_pose) if ok]
        ).reshape(-1, 4, 4)
        stamps_a = np.array(stamps, dtype=np.float64)
        step("trajectory.tum", lambda: write_tum(out / "trajectory.tum", Trajectory(stamps_a[with_pose], T_world)))
        kf_ids = sorted(k for k in kf_poses if k in kf_stamps)
        step("keyframes.tum", lambda: write_tum(
            out / "keyframes.tum",
            Trajectory(np.array([kf_stamps[k] for k in kf_ids]), np.array([kf_poses[k] for k in kf_ids]).reshape(-1, 4, 4)),
        ))
        loop_rows = [r.csv_row() for r in closer.records if r.verified]
        step("loops.csv", lambda: write_text_atomic(out / "loops.csv", "\n".join([LOOPS_CSV_HEADER, *loop_rows]) + "\n"))
        step("graph.g2o", lambda: graph.write_g2o(out / "graph.g2o"))
        gt = source.ground_truth
        gt_frames = None
        if gt is not None and stamps:
            def write_gt() -> int:
                # at the stamps of trajectory.tum: the frames with a pose
                mask, poses = poses_at(gt, stamps_a[with_pose], config.source.sync_tolerance_s)
                write_tum(out / "groundtruth.tum", Trajectory(stamps_a[with_pose][mask], poses))
                return int(mask.sum())

            gt_frames = step("groundtruth.tum", write_gt)
        seconds["output"] += time.perf_counter() - t8
        total_s = time.perf_counter() - t_start
        cpu_s = time.process_time() - cpu_start

        n = len(stamps)
        counts = {m: methods.count(m) for m in ("init", "pnp", "icp", "lost", "reloc", "segment")}
        tracking = loss.report(
            _ranges([i for i, m in enumerate(methods) if m == "lost"]), kf_frames, last_frame[0] if last_frame else None
        )
        report = {
            "source": str(source.path),
            "format": source.format,
            "frames": n,
            "keyframes": len(kf_ids),
            "keyframe_reasons": dict(odometry.stats.reasons),
            "odometry": {
                "frames_by_method": counts,
                "icp_frames": _ranges([i for i, m in enumerate(methods) if m == "icp"]),
                "lost_frames": _ranges([i for i, m in enumerate(methods) if m == "lost"]),
                "keyframe_promotions": odometry.stats.promotions,
                "icp_attempts": odometry.stats.icp_attempts,
                "icp_failures": odometry.stats.icp_failures,
                "reuse": None if reuse is None else {
                    "switches": odometry.stats.reasons.get("reused", 0),
                    "decisions_with_candidates": reuse.offered,
                    "pnp_attempts": odometry.stats.reuse_attempts,
                    "rejected_by_graph": reuse.rejected_by_graph,
                    "edges_added": reuse_edges,
                },
            },
            "tracking": tracking,
            "covisibility": {
                "attempts": covisibility.attempts,
                "edges": graph.num_extra_edges - reuse_edges,
                "failures": dict(covisibility.failures),
            },
            "bundle_adjustment": bundle_report,
            "loops": closer.report(),
            "graph_error": step("graph error", graph.total_error),
            "semantics": semantics_report,
            "stage_ms": {k: round(v * 1e3, 1) for k, v in seconds.items()},
            "stage_ms_per_frame": {k: round(v * 1e3 / max(n, 1), 2) for k, v in seconds.items()},
            "seconds": round(total_s, 3),
            "frames_per_second": round(n / total_s, 2) if total_s > 0 else None,
            # CPU time of this process (all threads): on a shared machine a steadier speed figure
            "cpu_seconds": round(cpu_s, 3),
            "frames_per_cpu_second": round(n / cpu_s, 2) if cpu_s > 0 else None,
            "peak_memory_mb": round(_peak_memory_mb(), 1),
            "problems": source.problems,
            "input_checks": monitor.report(),
            "stopped": stopped,
        }
        if gt_frames is not None:
            report["groundtruth_frames"] = gt_frames
        if int(with_pose.sum()) != n:
            report["frames_with_pose"] = int(with_pose.sum())
        def write_json() -> None:
            write_text_atomic(out / "report.json", json.dumps(report, indent=2) + "\n")

        step("report.json", write_json)
        failed_before = len(failures)
        if rec is not None:
            step("rerun map", lambda: _record_map(rec, out, stamps[-1] if stamps else 0.0, config))
            step("rerun", rec.close)
        from slam.report import write_report

        step("report.html", lambda: write_report(out, config))
        if len(failures) > failed_before:  # report.json lists those failures too
            step("report.json", write_json)
        if failures and stopped["completed"]:
            raise failures[0]
        lost = counts["lost"]
        extra = ""
        if tracking["lost_episodes"]:
            extra = (f", {len(tracking['lost_episodes'])} tracking losses ({tracking['relocalisation']['relocalised']} "
                     f"relocalised, {counts['segment']} new segments, {len(graph.merges)} merged)")
        return (
            f"{n} frames ({counts['pnp']} pnp, {counts['icp']} icp, {lost} lost){extra}, {len(kf_ids)} keyframes, "
            f"loops {graph.num_loops_accepted} accepted / {graph.num_loops_rejected} rejected, "
            f"{report['frames_per_second']} frames/s; results in {out}"
        )

    try:
        summary = write_outputs()
    finally:
        stopper.restore()
    if stop is not None:
        raise RunStopped(summary, stopped, out) from stop[1]
    return summary
