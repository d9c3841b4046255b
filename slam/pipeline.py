"""The pipeline: wires the stages over a source and writes a run's results folder.

Per frame: decode (the source) -> ORB features -> visual odometry against the current keyframe.
Per new keyframe: its odometry edge into the GTSAM pose graph, then bag-of-words loop detection,
geometric verification, and each verified loop offered to the graph (which may reject it).
Every frame's pose is kept relative to its keyframe, so the written trajectory follows the
loop-closed graph: T_world_cam(frame) = T_world_kf(optimised) @ T_kf_cam(frame).

Writes into the results folder: trajectory.tum (every frame), keyframes.tum, groundtruth.tum (when
the source has ground truth, at the frames' stamps), loops.csv (one row per geometrically verified
loop candidate), graph.g2o, config.yaml and report.json.
"""

from __future__ import annotations

import json
import resource
import shutil
import time
from pathlib import Path

import numpy as np
import psutil

from slam.config import SlamConfig, dump_config
from slam.errors import InputError
from slam.sources.base import Source
from slam.trajectory import poses_at, write_text_atomic, write_tum
from slam.types import Trajectory

LOOPS_CSV_HEADER = "query_stamp,match_stamp,score,inliers,accepted"
STAGES = ("decode", "features", "odometry", "semantics", "backend", "loops", "output")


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

    # detector from semantics.detector (`--detector`); a bad spec fails before anything is written
    semantics = SemanticStage(config, source.camera, None)
    out = prepare_out_dir(out, overwrite)
    write_text_atomic(out / "config.yaml", dump_config(config))
    camera = source.camera
    colour = colour_camera(camera, config.features)
    extractor = FeatureExtractor(config.features, camera)
    odometry = VisualOdometry(config.odometry, config.keyframes, colour, depth_camera=camera)
    detector = LoopDetector(config.loops, colour)
    covisibility = CovisibilityEdges(config.covisibility, colour)
    graph = PoseGraph(config.backend)
    rec = _open_recording(config, rerun, rerun_spawn)

    seconds = dict.fromkeys(STAGES, 0.0)
    stamps: list[float] = []
    frame_kf: list[int] = []
    frame_T_kf_cam: list[np.ndarray] = []
    methods: list[str] = []
    kf_stamps: dict[int, float] = {}
    kf_frames: dict[int, int] = {}
    loop_rows: list[str] = []
    loop_decisions: list[dict] = []
    verification_failures: dict[str, int] = {}
    bar = _Progress(progress, len(source))

    t_start = time.perf_counter()
    cpu_start = time.process_time()
    frames = iter(source)
    try:
        while True:
            t0 = time.perf_counter()
            try:
                frame = next(frames)
            except StopIteration:
                break
            t1 = time.perf_counter()
            feats = extractor.extract(frame.rgb, frame.depth_m)
            t2 = time.perf_counter()
            track = odometry.track(frame, feats)
            t3 = time.perf_counter()
            seconds["decode"] += t1 - t0
            seconds["features"] += t2 - t1
            seconds["odometry"] += t3 - t2
            tracked = semantics.on_frame(frame, [kf.frame_index for kf in track.new_keyframes])
            seconds["semantics"] += time.perf_counter() - t3
            stamps.append(frame.stamp_s)
            frame_kf.append(track.kf_id)
            frame_T_kf_cam.append(track.T_kf_cam)
            methods.append(track.method)
            edges = {e.to_kf: e for e in track.edges}
            for kf in track.new_keyframes:
                t4 = time.perf_counter()
                edge = edges.get(kf.kf_id)
                guess = np.eye(4) if edge is None else graph.pose(edge.from_kf) @ edge.T_from_to
                graph.add_keyframe(kf.kf_id, guess, edge)
                kf_stamps[kf.kf_id] = kf.stamp_s
                kf_frames[kf.kf_id] = kf.frame_index
                graph.add_edges(covisibility.process(kf, graph.poses()))
                t_sem = time.perf_counter()
                semantics.on_keyframe(kf.kf_id, kf.frame_index, graph)
                seconds["semantics"] += time.perf_counter() - t_sem
                if rec is not None:
                    rec.log_keyframe(kf.kf_id, kf.stamp_s, graph.pose(kf.kf_id))
                t5 = time.perf_counter()
                verifications = detector.process(kf)
                t6 = time.perf_counter()
                seconds["backend"] += t5 - t4
                seconds["loops"] += t6 - t5
                for v in verifications:
                    if v.constraint is None:
                        verification_failures[v.reason] = verification_failures.get(v.reason, 0) + 1
                        continue
                    t7 = time.perf_counter()
                    decision = graph.add_loop(v.constraint)
                    seconds["backend"] += time.perf_counter() - t7
                    if decision.accepted:
                        t_sem = time.perf_counter()
                        semantics.on_optimised(graph)
                        seconds["semantics"] += time.perf_counter() - t_sem
                    c = v.constraint
                    if rec is not None:
                        if decision.accepted:
                            rec.update_keyframes(frame.stamp_s, graph.poses())
                        rec.log_loop(frame.stamp_s, c.query_kf, c.match_kf, decision.accepted)
                    loop_rows.append(
                        f"{kf_stamps[c.query_kf]:.6f},{kf_stamps[c.match_kf]:.6f},{c.score:.6f},{c.inliers},"
                        f"{'true' if decision.accepted else 'false'}"
                    )
                    loop_decisions.append(
                        {
                            "query_kf": c.query_kf,
                            "match_kf": c.match_kf,
                            "query_frame": kf_frames[c.query_kf],
                            "match_frame": kf_frames[c.match_kf],
                            "score": round(c.score, 4),
                            "inliers": c.inliers,
                            "accepted": bool(decision.accepted),
                            "reason": decision.reason,
                        }
                    )
            if rec is not None:
                _record_frame(rec, frame, tracked, graph.pose(track.kf_id) @ track.T_kf_cam)
            bar.advance(f"kf {len(kf_stamps)}  loops {graph.num_loops_accepted}  {track.method}")
    finally:
        bar.close()

    t_sem = time.perf_counter()
    semantics_report = semantics.finish(out, graph, kf_stamps)
    seconds["semantics"] += time.perf_counter() - t_sem
    t8 = time.perf_counter()
    kf_poses = graph.poses()
    T_world = np.array([kf_poses[k] @ T for k, T in zip(frame_kf, frame_T_kf_cam)]).reshape(-1, 4, 4)
    stamps_a = np.array(stamps, dtype=np.float64)
    write_tum(out / "trajectory.tum", Trajectory(stamps_a, T_world))
    kf_ids = sorted(kf_poses)
    write_tum(
        out / "keyframes.tum",
        Trajectory(np.array([kf_stamps[k] for k in kf_ids]), np.array([kf_poses[k] for k in kf_ids]).reshape(-1, 4, 4)),
    )
    write_text_atomic(out / "loops.csv", "\n".join([LOOPS_CSV_HEADER, *loop_rows]) + "\n")
    graph.write_g2o(out / "graph.g2o")
    gt = source.ground_truth
    gt_frames = None
    if gt is not None and stamps:
        mask, poses = poses_at(gt, stamps_a, config.source.sync_tolerance_s)
        write_tum(out / "groundtruth.tum", Trajectory(stamps_a[mask], poses))
        gt_frames = int(mask.sum())
    seconds["output"] += time.perf_counter() - t8
    total_s = time.perf_counter() - t_start
    cpu_s = time.process_time() - cpu_start

    n = len(stamps)
    counts = {m: methods.count(m) for m in ("init", "pnp", "icp", "lost")}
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
        },
        "covisibility": {
            "attempts": covisibility.attempts,
            "edges": graph.num_extra_edges,
            "failures": dict(covisibility.failures),
        },
        "loops": {
            "queries": detector.queries,
            "candidates_verified": detector.candidates,
            "geometric_failures": verification_failures,
            "verified": len(loop_rows),
            "accepted": graph.num_loops_accepted,
            "rejected": graph.num_loops_rejected,
            "decisions": loop_decisions,
        },
        "graph_error": graph.total_error(),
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
    }
    if gt_frames is not None:
        report["groundtruth_frames"] = gt_frames
    write_text_atomic(out / "report.json", json.dumps(report, indent=2) + "\n")
    if rec is not None:
        _record_map(rec, out, stamps[-1] if stamps else 0.0, config)
        rec.close()
    from slam.report import write_report

    write_report(out, config)
    lost = counts["lost"]
    return (
        f"{n} frames ({counts['pnp']} pnp, {counts['icp']} icp, {lost} lost), {len(kf_ids)} keyframes, "
        f"loops {graph.num_loops_accepted} accepted / {graph.num_loops_rejected} rejected, "
        f"{report['frames_per_second']} frames/s; results in {out}"
    )
