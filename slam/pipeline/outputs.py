"""Every output file of a run, written from its records (slam/pipeline/records.py) and stages.

Into the results folder: trajectory.tum (every frame with a pose, T_world_kf(optimised) @
T_kf_cam), keyframes.tum, groundtruth.tum (when the source has ground truth, at the stamps of
trajectory.tum), loops.csv (one row per geometrically verified loop candidate), graph.g2o,
report.json, the semantics stage's files (landmarks.json, semantic_map.ply, thumbnails/), the
saved map (map/, slam/maps/) and report.html; config.yaml is written before the run (`run_pipeline`). The same at the normal end
and after an early stop. Each output is written on its own: one that fails is listed in
report.json's stopped.write_errors and the others are still written (the first failure is
raised after a complete run).
"""

from __future__ import annotations

import json
import math
import resource
import time
from collections import Counter
from pathlib import Path

import numpy as np
import psutil

from slam.pipeline.records import LOOPS_CSV_HEADER, RunRecords, TrackMethod
from slam.pipeline.steps import Stages, optimisation
from slam.pipeline.stop import one_line
from slam.trajectory import poses_at, write_tum
from slam.atomic_files import write_text_atomic
from slam.types import Trajectory


def ranges(indices: list[int]) -> list[list[int]]:
    """[3, 4, 5, 9] -> [[3, 5], [9, 9]] (inclusive frame index ranges)."""
    out: list[list[int]] = []
    for i in indices:
        if out and i == out[-1][1] + 1:
            out[-1][1] = i
        else:
            out.append([i, i])
    return out


def reset_peak_memory() -> bool:
    """Reset this process's peak resident set size (Linux: /proc/self/clear_refs, "5") so that
    `peak_memory_mb` measures from now: a run in a reused batch worker reports its own peak.
    False where it cannot be reset (the peak then spans the process's earlier work too)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def peak_memory_mb() -> float:
    """The process's peak resident set size since its start or the last `reset_peak_memory`, MB."""
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):  # the high-water mark clear_refs resets (ru_maxrss is not reset)
                return max(int(line.split()[1]) / 1024.0, psutil.Process().memory_info().rss / 2**20)
    except (OSError, ValueError, IndexError):
        pass
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kilobytes on Linux
    return max(peak_kb / 1024.0, psutil.Process().memory_info().rss / 2**20)


class _Attempts:
    """Runs each output on its own: a failure is kept and listed in `stopped["write_errors"]`."""

    def __init__(self, stopped: dict) -> None:
        self.stopped = stopped
        self.failures: list[Exception] = []

    def __call__(self, name: str, write, default=None):
        try:
            return write()
        except Exception as exc:  # must neither stop the other outputs nor mask why the run stopped
            self.failures.append(exc)
            self.stopped.setdefault("write_errors", []).append(f"{name}: {one_line(exc)}")
            return default


def loops_csv(records: RunRecords) -> str:
    return "\n".join([LOOPS_CSV_HEADER, *(r.csv_row() for r in records.loops if r.verified)]) + "\n"


def write_estimates(st: Stages, out: Path, attempt: _Attempts) -> dict:
    """trajectory.tum, keyframes.tum, loops.csv, graph.g2o and groundtruth.tum; returns the
    counts report.json gives: keyframes, frames_with_pose, groundtruth_frames (None: none)."""
    records, graph, config = st.records, st.map.graph, st.config
    kf_poses = attempt("graph poses", graph.poses, {})
    frames = records.frames
    with_pose = np.array([f.kf_id in kf_poses and f.T_kf_cam is not None for f in frames], dtype=bool)
    T_world = np.array([kf_poses[f.kf_id] @ f.T_kf_cam for f, ok in zip(frames, with_pose) if ok]).reshape(-1, 4, 4)
    stamps = np.array([f.stamp_s for f in frames], dtype=np.float64)
    attempt("trajectory.tum", lambda: write_tum(out / "trajectory.tum", Trajectory(stamps[with_pose], T_world)))
    kf_stamps = st.map.keyframe_stamps_s
    kf_ids = sorted(k for k in kf_poses if k in kf_stamps)
    attempt("keyframes.tum", lambda: write_tum(
        out / "keyframes.tum",
        Trajectory(np.array([kf_stamps[k] for k in kf_ids]), np.array([kf_poses[k] for k in kf_ids]).reshape(-1, 4, 4)),
    ))
    attempt("loops.csv", lambda: write_text_atomic(out / "loops.csv", loops_csv(records)))
    attempt("graph.g2o", lambda: graph.write_g2o(out / "graph.g2o"))
    counts = {"keyframes": len(kf_ids), "frames_with_pose": int(with_pose.sum()), "groundtruth_frames": None}
    gt = st.source.ground_truth
    if gt is None or not frames:
        return counts

    def write_gt() -> int:
        # at the stamps of trajectory.tum: the frames with a pose
        mask, poses = poses_at(gt, stamps[with_pose], config.source.sync_tolerance_s)
        write_tum(out / "groundtruth.tum", Trajectory(stamps[with_pose][mask], poses))
        return int(mask.sum())

    counts["groundtruth_frames"] = attempt("groundtruth.tum", write_gt)
    return counts


def odometry_section(st: Stages) -> dict:
    records, stats, reuse = st.records, st.odometry.stats, st.reuse
    return {
        "frames_by_method": records.method_counts(),
        "icp_frames": ranges(records.frames_by(TrackMethod.ICP)),
        "lost_frames": ranges(records.frames_by(TrackMethod.LOST)),
        "keyframe_promotions": stats.promotions,
        "depth_refused_frames": stats.depth_refused,
        "icp_attempts": stats.icp_attempts,
        "icp_failures": stats.icp_failures,
        "icp_degenerate": stats.icp_degenerate,
        "icp_rejected": sum(1 for _, kind, c in st.odometry.fallback_checks if kind == "icp" and not c.passed),
        "fallback_rejected": dict(Counter(kind for _, kind, c in st.odometry.fallback_checks if not c.passed)),
        "fallback_checks": [
            {"frame_index": i, "kind": kind, "fitness": round(c.fitness, 3), "overlap": round(c.overlap, 3),
             "ncc": None if math.isnan(c.ncc) else round(c.ncc, 3),  # None: too little texture to tell
             "depth_previous": None if math.isnan(c.depth_previous) else round(c.depth_previous, 3), "passed": c.passed}
            for i, kind, c in st.odometry.fallback_checks
        ],
        "reuse": None if reuse is None else {
            "switches": stats.reasons.get("reused", 0),
            "decisions_with_candidates": reuse.offered,
            "pnp_attempts": stats.reuse_attempts,
            "rejected_by_graph": reuse.rejected_by_graph,
            "edges_added": records.reuse_edges,
        },
    }


def dense_section(st: Stages) -> dict:
    """report.json's `dense`: keyframe pairs aligned and believed, extra edges, frames refined, refusals by reason."""
    if st.dense is None:
        return {"enabled": False}
    return {"enabled": True, **st.dense.stats, "refused": dict(st.dense.stats["refused"]), "extra_edges": st.dense_edges,
            "loop_edges": st.closer.loop_edges, "ms": round(1000 * st.clock.seconds.get("dense", 0.0), 1)}


def build_report(st: Stages, stopped: dict, sections: dict, timing: dict, attempt: _Attempts) -> dict:
    """report.json (its schema: README "What a run writes"). `sections`: bundle_adjustment,
    semantics, tracking, keyframes, frames_with_pose, groundtruth_frames; `timing`: seconds and cpu_seconds of the run."""
    records, graph, source = st.records, st.map.graph, st.source
    n = len(records.frames)
    total_s, cpu_s = timing["seconds"], timing["cpu_seconds"]
    report = {
        "source": str(source.path),
        "format": source.format,
        "frames": n,
        "keyframes": sections["keyframes"],
        "keyframe_reasons": dict(st.odometry.stats.reasons),
        "odometry": odometry_section(st),
        "tracking": sections["tracking"],
        "covisibility": {
            "attempts": st.covisibility.attempts,
            "edges": graph.num_extra_edges - records.reuse_edges - st.dense_edges - st.closer.loop_edges,
            "failures": dict(st.covisibility.failures),
        },
        "dense": dense_section(st),
        "bundle_adjustment": sections["bundle_adjustment"],
        "loops": st.closer.report(),
        "graph_error": attempt("graph error", graph.total_error),
        "semantics": sections["semantics"],
        "stage_ms": st.clock.stage_ms(),
        "stage_ms_per_frame": st.clock.stage_ms_per_frame(n),
        "seconds": round(total_s, 3),
        "frames_per_second": round(n / total_s, 2) if total_s > 0 else None,
        # CPU time of this process (all threads): on a shared machine a steadier speed figure
        "cpu_seconds": round(cpu_s, 3),
        "frames_per_cpu_second": round(n / cpu_s, 2) if cpu_s > 0 else None,
        "peak_memory_mb": round(peak_memory_mb(), 1),
        "problems": source.problems,
        "input_checks": st.monitor.report(),
        # frames given the depth of an earlier frame while a desync lasted (slam/pipeline/resync.py)
        "depth_resync": {"frames": len(st.resync.resynced_frames), "ranges": ranges(st.resync.resynced_frames),
                         "kept_by_geometry": ranges(st.resync.kept_by_geometry),
                         # dense edges taken out when a delay was first seen after frames that could not show it (slam/pipeline/doubt.py)
                         "withdrawn": st.withdrawal.withdrawn},
        "stopped": stopped,
    }
    if st.prior is not None:
        report["prior_map"] = prior_map_section(st)
    if sections["groundtruth_frames"] is not None:
        report["groundtruth_frames"] = sections["groundtruth_frames"]
    if sections["frames_with_pose"] != n:
        report["frames_with_pose"] = sections["frames_with_pose"]
    return report


def prior_map_section(st: Stages) -> dict:
    """report.json prior_map: the saved map this session extends and whether it joined it (its
    keyframes in the prior map's segment, hence in the prior map's frame)."""
    graph = st.map.graph
    kf_ids = sorted(st.map.keyframe_stamps_s)
    prior_segment = graph.segment_of(min(graph.keyframe_ids))
    joined = [k for k in kf_ids if graph.has_keyframe(k) and graph.segment_of(k) == prior_segment]
    return {**st.prior, "merged": bool(joined), "session_keyframes": len(kf_ids), "session_keyframes_in_prior_frame": len(joined)}


def summary_line(st: Stages, report: dict, out: Path) -> str:
    """The one line `slam run` prints."""
    counts, tracking, graph = report["odometry"]["frames_by_method"], report["tracking"], st.map.graph
    extra = ""
    if tracking["lost_episodes"]:
        extra = (f", {len(tracking['lost_episodes'])} tracking losses ({tracking['relocalisation']['relocalised']} "
                 f"relocalised, {counts['segment']} new segments, {len(graph.merges)} merged)")
    return (
        f"{report['frames']} frames ({counts['pnp']} pnp, {counts['icp']} icp, {counts['lost']} lost){extra}, "
        f"{report['keyframes']} keyframes, loops {graph.num_loops_accepted} accepted / {graph.num_loops_rejected} rejected, "
        f"{report['frames_per_second']} frames/s; results in {out}"
    )


def _semantics(st: Stages, out: Path, attempt: _Attempts) -> dict:
    with st.clock.counting("semantics"):
        section = attempt("semantics", lambda: st.semantics.finish(out))
    if section is None:
        section = {"enabled": False, "detector": st.semantics.detector_spec, "files": [],
                   "note": "writing the semantic outputs failed (see stopped.write_errors)"}
    return section


def write_saved_map(st: Stages, out: Path) -> None:
    """map/ (slam/maps/format.py): the keyframes at the final poses, their words, the graph,
    the landmarks (landmarks.json as the semantics stage wrote it) and their observations."""
    from slam.jsonio import read_json
    from slam.maps import saved_map_from_run, write_map

    frames = st.records.frames
    landmarks = read_json(out / "landmarks.json", "landmarks file") if (out / "landmarks.json").is_file() else None
    info = {"source": str(st.source.path), "format_of_source": st.source.format, "frames": len(frames),
            "first_stamp_s": frames[0].stamp_s if frames else None, "last_stamp_s": frames[-1].stamp_s if frames else None,
            "config": "config.yaml of the run folder"}
    write_map(out, saved_map_from_run(st, landmarks, info))


def write_outputs(st: Stages, out: Path, stopped: dict, started: tuple[float, float]) -> str:
    """Every end-of-run output (module docstring); `started` is (perf_counter, process_time) at
    the run's start. Returns the summary line."""
    from slam.pipeline.recording import record_map
    from slam.report import write_report

    attempt = _Attempts(stopped)
    st.clock.stage = "output"
    sections = {"bundle_adjustment": optimisation(st, attempt), "semantics": _semantics(st, out, attempt)}
    with st.clock.counting("output"):
        sections.update(write_estimates(st, out, attempt))
        attempt("map", lambda: write_saved_map(st, out))
    timing = {"seconds": time.perf_counter() - started[0], "cpu_seconds": time.process_time() - started[1]}
    records = st.records
    sections["tracking"] = st.loss.report(
        ranges(records.frames_by(TrackMethod.LOST)), st.map.keyframe_frames, stopped["frame_index"])
    report = build_report(st, stopped, sections, timing, attempt)

    def write_json() -> None:
        write_text_atomic(out / "report.json", json.dumps(report, indent=2) + "\n")

    attempt("report.json", write_json)
    failed_before = len(attempt.failures)
    if st.recording is not None:
        last_stamp_s = records.frames[-1].stamp_s if records.frames else 0.0
        attempt("rerun map", lambda: record_map(st.recording, out, last_stamp_s, st.config))
        attempt("rerun", st.recording.close)
    attempt("report.html", lambda: write_report(out, st.config))
    if len(attempt.failures) > failed_before:  # report.json lists those failures too
        attempt("report.json", write_json)
    if attempt.failures and stopped["completed"]:
        raise attempt.failures[0]
    return summary_line(st, report, out)
