"""The pipeline: wires the stages over a source and writes a run's results folder.

Per frame (slam/pipeline/steps.py): decode (the source, read ahead by a background thread:
slam/sources/prefetch.py, `source.prefetch_frames`) -> tracking (ORB features, visual odometry
against the current keyframe, tracking loss) -> semantics (`SemanticStage.on_frame`). Per
keyframe the odometry decided on: into the GTSAM pose graph with its odometry and covisibility
edges -> semantics (`on_keyframe`) -> loop closing (slam/pipeline/loop_closing.py: bag-of-words
candidates, geometric verification, the graph's gate, expansion and merge confirmation, and
after every accepted loop the re-anchoring hooks). At the end: optimisation (final batch
optimisation, bundle adjustment) and every output file (slam/pipeline/outputs.py), written from
the run's typed records (slam/pipeline/records.py). Every frame's pose is kept relative to its
keyframe, so the written trajectory follows the loop-closed graph:
T_world_cam(frame) = T_world_kf(optimised) @ T_kf_cam(frame).

Tracking loss: a frame the odometry cannot track gets no pose. While lost, each frame with enough
features is tried against the keyframe database (`LoopDetector.relocalise`); a match restarts
tracking at that frame, tied to the matched keyframe. After `relocalisation.timeout_s` without
one, the next such frame starts a new map segment (a new connected part of the graph, see
backend/graph.py), which a later pair of agreeing loops merges into the older one.

A run stopped early (Ctrl-C, SIGTERM, an exception in a stage or the source) still writes all of
that for the frames fully processed so far; report.json's "stopped" says where and why, and
`run_pipeline` then raises `RunStopped` (slam/pipeline/stop.py; the CLI turns it into exit
status 130, 143 or 1). docs/architecture.md has the whole picture.
"""

from __future__ import annotations

from slam.pipeline.clock import STAGES
from slam.pipeline.records import LOOPS_CSV_HEADER
from slam.pipeline.run import prepare_out_dir, resolve_auto, run_pipeline
from slam.pipeline.steps import bundle_adjust
from slam.pipeline.stop import STOP_EXIT_STATUS, RunStopped, StopReason, Terminated, keep_frame_under_way

__all__ = [
    "LOOPS_CSV_HEADER", "STAGES", "STOP_EXIT_STATUS", "RunStopped", "StopReason", "Terminated", "bundle_adjust",
    "keep_frame_under_way", "prepare_out_dir", "resolve_auto", "run_pipeline",
]
