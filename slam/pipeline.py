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
from slam.sources.base import Source
from slam.trajectory import poses_at, write_text_atomic, write_tum
from slam.types import CameraIntrinsics, Trajectory

LOOPS_CSV_HEADER = "query_stamp,match_stamp,score,inliers,accepted"
STAGES = ("decode", "features", "odometry", "semantics", "backend", "loops", "output")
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

    def __init__(self) -> None:
        self.signal_name: str | None = None  # "SIGINT" or "SIGTERM" once one arrived
        self.stage_at_signal: str | None = None
        self.stage = "decode"  # the stage running now (the loop keeps it up to date)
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
    semantics.attach_recorder(rec)  # rerun shows the live semantic map during the run

    seconds = dict.fromkeys(STAGES, 0.0)
    stamps: list[float] = []
    frame_kf: list[int] = []
    frame_T_kf_cam: list[np.ndarray] = []
    methods: list[str] = []
    kf_stamps: dict[int, float] = {}
    kf_frames: dict[int, int] = {}
    loop_records: list[tuple[float, float, float, int, dict]] = []  # stamps, score, inliers, decision
    loop_decisions: list[dict] = []
    loop_candidates: list[dict] = []  # every geometrically verified candidate, passed or not
    verification_failures: dict[str, int] = {}
    loss = TrackingLoss(config.relocalisation, odometry, detector, graph)
    bar = _Progress(progress, len(source))

    def offer(v, stamp_s: float):
        """Record a verified candidate and offer its constraint to the graph; returns the
        graph's decision (None when geometry failed)."""
        loop_candidates.append(
            {
                "query_kf": v.candidate.query_kf,
                "match_kf": v.candidate.match_kf,
                "query_frame": kf_frames.get(v.candidate.query_kf),
                "match_frame": kf_frames.get(v.candidate.match_kf),
                "score": round(float(v.candidate.score), 4),
                "inliers": int(v.inliers),
                "result": v.reason,
            }
        )
        if v.constraint is None:
            verification_failures[v.reason] = verification_failures.get(v.reason, 0) + 1
            return None
        stopper.stage = "backend"
        t7 = time.perf_counter()
        decision = graph.add_loop(v.constraint)
        seconds["backend"] += time.perf_counter() - t7
        if decision.accepted:
            loop_partner[v.constraint.query_kf] = v.constraint.match_kf
            if reuse is not None:
                reuse.invalidate()
            stopper.stage = "semantics"
            t_sem = time.perf_counter()
            semantics.on_optimised(graph)
            seconds["semantics"] += time.perf_counter() - t_sem
        c = v.constraint
        if rec is not None:
            if decision.accepted:
                rec.update_keyframes(stamp_s, graph.poses())
            rec.log_loop(stamp_s, c.query_kf, c.match_kf, decision.accepted)
        entry = {
            "query_kf": c.query_kf,
            "match_kf": c.match_kf,
            "query_frame": kf_frames[c.query_kf],
            "match_frame": kf_frames[c.match_kf],
            "score": round(c.score, 4),
            "inliers": c.inliers,
            "accepted": bool(decision.accepted),
            "reason": decision.reason,
        }
        if decision.merge_pending:
            entry["merge_pending"] = True
        if decision.confirms is not None:
            # the held loop between the two segments is accepted with this one
            for held in loop_decisions:
                if (held["query_kf"], held["match_kf"]) == decision.confirms and held.get("merge_pending"):
                    held.update(accepted=True, merge_pending=False,
                                reason=f"{decision.reason} (confirmed by the loop {c.query_kf}->{c.match_kf})")
        loop_decisions.append(entry)
        loop_records.append((kf_stamps[c.query_kf], kf_stamps[c.match_kf], float(c.score), int(c.inliers), entry))
        return decision

    loop_partner: dict[int, int] = {}  # query keyframe -> match keyframe of its last accepted loop

    def verify_and_offer(query_kf: int, match_kf: int, stamp_s: float, guided: bool = False) -> bool:
        """Verify two keyframes directly (no bag-of-words candidate; `guided`: by projection
        from the graph's relative pose of the two) and offer the result to the graph; whether it
        was accepted."""
        stopper.stage = "loops"
        t = time.perf_counter()
        if guided:
            T_match_query = np.linalg.inv(graph.pose(match_kf)) @ graph.pose(query_kf)
            v = detector.verify_pair_guided(query_kf, match_kf, T_match_query, (colour.width, colour.height))
        else:
            v = detector.verify_pair(query_kf, match_kf)
        seconds["loops"] += time.perf_counter() - t
        d = offer(v, stamp_s)
        return d is not None and d.accepted

    def expand_loop(kf_id: int, stamp_s: float, tried: set[int]) -> None:
        """The keyframe before `kf_id` closed a loop to m and `kf_id`'s own candidates did not:
        verify it against m's neighbours (`loops.expand_neighbours` each side, m's segment,
        nearest first, none tried already) and offer them until one is accepted. A revisit goes
        on where the last loop left it, also where the bag of words ranks look-alikes higher."""
        n = config.loops.expand_neighbours
        prev = kf_id - 1
        if n <= 0 or prev not in loop_partner or not graph.has_keyframe(prev):
            return
        segment = graph.segment_of(kf_id)
        m = loop_partner[prev]
        if graph.segment_of(prev) != segment or graph.segment_of(m) != segment:
            return
        near = [
            k for k in graph.keyframe_ids
            if abs(k - m) <= n and k not in tried and k != kf_id and graph.segment_of(k) == segment
            and kf_stamps[kf_id] - kf_stamps[k] >= config.loops.exclude_recent_s
        ]
        for k in sorted(near, key=lambda k: abs(k - m)):
            if verify_and_offer(kf_id, k, stamp_s):
                return

    def expand_backward(kf_id: int, stamp_s: float) -> None:
        """`kf_id` closed a loop to m and the keyframe before it closed none (a revisit's first
        keyframe, its view still too far turned for descriptor matching): verify that one against
        m's neighbours (`loops.expand_neighbours` each side, m's segment, nearest first), matched
        by projection from the pose the graph now gives it, until one is accepted; then on back
        along the revisit while they pass (`loops.expand_backward`)."""
        n, q = config.loops.expand_neighbours, kf_id
        while config.loops.expand_backward and n > 0 and q in loop_partner and q - 1 not in loop_partner and graph.has_keyframe(q - 1):
            prev, m = q - 1, loop_partner[q]
            segment = graph.segment_of(prev)
            if graph.segment_of(q) != segment or graph.segment_of(m) != segment:
                return
            near = [
                k for k in graph.keyframe_ids
                if abs(k - m) <= n and k != prev and graph.segment_of(k) == segment
                and kf_stamps[prev] - kf_stamps[k] >= config.loops.exclude_recent_s
            ]
            if not any(verify_and_offer(prev, k, stamp_s, guided=True) for k in sorted(near, key=lambda k: abs(k - m))):
                return
            q = prev

    def confirm_merge(held, stamp_s: float, query_kfs: list[int] | None = None) -> None:
        """A loop between two map segments waits for a second one: verify the neighbours of
        its two keyframes against each other (`relocalisation.merge_neighbours` on each side,
        within each one's segment) and offer those that pass, until the merge is accepted.
        `query_kfs` replaces the query's neighbours (a new keyframe of the query's segment: while
        the merge is pending each one is tried against the match's neighbours too, since the
        bag of words may rank look-alike places above them)."""
        n = config.relocalisation.merge_neighbours
        q, m = held.query_kf, held.match_kf
        ids = graph.keyframe_ids
        if query_kfs is None:
            near_q = [k for k in ids if 0 < abs(k - q) <= n and graph.segment_of(k) == graph.segment_of(q)]
        else:
            near_q = query_kfs
        near_m = [k for k in ids if abs(k - m) <= n and graph.segment_of(k) == graph.segment_of(m)]
        for q2 in sorted(near_q, key=lambda k: abs(k - q)):
            for m2 in sorted(near_m, key=lambda k: abs(k - m)):
                if graph.segment_of(q2) == graph.segment_of(m2):
                    return  # merged meanwhile
                if verify_and_offer(q2, m2, stamp_s):
                    return

    t_start = time.perf_counter()
    cpu_start = time.process_time()
    frames = prefetched(iter(source), config.source.prefetch_frames)
    # per-frame results are kept for the frames fully processed: `frames_done` of them, the last
    # one `last_frame` (index, stamp); a stop mid-frame keeps or drops the frame under way (below)
    frames_done, last_frame = 0, None
    under_way: tuple[int, float] | None = None  # (index, stamp) of the last frame whose results were recorded
    stop: tuple[str, BaseException | None] | None = None  # (reason, exception) of an early stop
    stopper = _StopOnSignal().install()
    try:
        while True:
            if stopper.signal_name is not None:
                stop = (stopper.signal_name, None)
                break
            stopper.stage = "decode"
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
            stopper.stage = "features"
            feats = extractor.extract(frame.rgb, frame.depth_m)
            t2 = time.perf_counter()
            stopper.stage = "odometry"
            track = odometry.track(frame, feats, depth_trusted=check.depth_trusted)
            track = loss.on_frame(frame, feats, track, kf_frames)  # relocalised or a new segment when lost
            t3 = time.perf_counter()
            seconds["decode"] += t1 - t0
            seconds["features"] += t2 - t1
            seconds["odometry"] += t3 - t2
            stopper.stage = "semantics"
            tracked = semantics.on_frame(frame, [kf.frame_index for kf in track.new_keyframes])
            seconds["semantics"] += time.perf_counter() - t3
            stamps.append(frame.stamp_s)
            frame_kf.append(track.kf_id)
            frame_T_kf_cam.append(track.T_kf_cam)
            methods.append(track.method)
            under_way = (int(frame.index), float(frame.stamp_s))
            edges = {e.to_kf: e for e in track.edges}
            for kf in track.new_keyframes:
                stopper.stage = "backend"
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
                stopper.stage = "semantics"
                t_sem = time.perf_counter()
                seconds["backend"] += t_sem - t4
                semantics.on_keyframe(kf.kf_id, kf.frame_index, graph)
                seconds["semantics"] += time.perf_counter() - t_sem
                if rec is not None:
                    rec.log_keyframe(kf.kf_id, kf.stamp_s, graph.pose(kf.kf_id))
                stopper.stage = "loops"
                t5 = time.perf_counter()
                other_segments = frozenset()
                if graph.num_segments > 1:  # keyframes of the other segments may be candidates though recent
                    segment = graph.segment_of(kf.kf_id)
                    other_segments = frozenset(k for k in graph.keyframe_ids if graph.segment_of(k) != segment)
                verifications = detector.process(kf, other_segments)
                if reuse is not None:
                    reuse.add(kf.kf_id)
                t6 = time.perf_counter()
                seconds["loops"] += t6 - t5
                for v in verifications:
                    decision = offer(v, frame.stamp_s)
                    if decision is not None and decision.merge_pending:
                        confirm_merge(decision, frame.stamp_s)
                if kf.kf_id not in loop_partner:
                    expand_loop(kf.kf_id, frame.stamp_s, {v.candidate.match_kf for v in verifications})
                expand_backward(kf.kf_id, frame.stamp_s)
                for held in graph.pending_merge_loops():
                    segment = graph.segment_of(kf.kf_id)
                    if held.query_kf != kf.kf_id and graph.segment_of(held.query_kf) == segment != graph.segment_of(held.match_kf):
                        confirm_merge(held, frame.stamp_s, [kf.kf_id])
            if track.reuse_edge is not None:  # switched to an earlier keyframe (frontend/reuse.py)
                e = track.reuse_edge
                if not graph.has_edge(e.from_kf, e.to_kf):
                    stopper.stage = "backend"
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

        stopper.stage = "output"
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
        loop_rows = [
            f"{qs:.6f},{ms:.6f},{score:.6f},{inliers},{'true' if entry['accepted'] else 'false'}"
            for qs, ms, score, inliers, entry in loop_records
        ]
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
                "icp_rejected": odometry.stats.icp_rejected,
                "fallback_rejected": dict(odometry.stats.fallback_rejected),
                "fallback_checks": [
                    {"frame_index": i, "kind": kind, "fitness": round(c.fitness, 3), "overlap": round(c.overlap, 3), "ncc": round(c.ncc, 3), "passed": c.passed}
                    for i, kind, c in odometry.fallback_checks
                ],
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
            "loops": {
                "queries": detector.queries,
                "candidates_verified": detector.candidates,
                "geometric_failures": verification_failures,
                "verified": len(loop_rows),
                "accepted": graph.num_loops_accepted,
                "rejected": graph.num_loops_rejected,
                "decisions": loop_decisions,
                "candidates": loop_candidates,
            },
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
