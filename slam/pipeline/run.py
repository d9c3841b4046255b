"""`run_pipeline`: the loop over a source's frames, each through the named steps
(slam/pipeline/steps.py), then every output written (slam/pipeline/outputs.py)."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

from slam.config import SlamConfig, dump_config
from slam.errors import InputError
from slam.pipeline.outputs import reset_peak_memory, write_outputs
from slam.pipeline.recording import open_recording
from slam.progress import Progress
from slam.pipeline.reading import with_features
from slam.pipeline.steps import Stages, next_frame, process_frame
from slam.pipeline.stop import RunStopped, StopOnSignal, Terminated, keep_frame_under_way, stop_of, stopped_section
from slam.sources.base import Source
from slam.sources.prefetch import Prefetched, prefetched
from slam.atomic_files import write_text_atomic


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


def resolve_auto(config: SlamConfig, source: Source) -> SlamConfig:
    """The configuration with its source-dependent values decided (what config.yaml then
    records): `odometry.depth_residual` "auto" is on when the source's depth is registered to
    colour; a bag's colour CameraInfo beside its depth one sets the colour camera
    (slam.sources.with_source_colour_camera)."""
    from slam.sources import with_source_colour_camera

    config = with_source_colour_camera(config, source)
    if config.odometry.depth_residual == "auto":
        odometry = config.odometry.model_copy(update={"depth_residual": bool(source.depth_registered)})
        config = config.model_copy(update={"odometry": odometry})
    return config


def _read_prior(prior_map: Path, out: Path, source: Source, config: SlamConfig, semantics):
    """The saved map a session extends, checked against the source's camera and, when both have
    landmarks, the detector's classes; the results folder may not overlap it (a map is never
    written by the run that reads it)."""
    from frontend.features import colour_camera
    from slam.maps import check_camera, read_map, resolve_map_dir
    from slam.maps.format import check_out_apart

    map_dir = resolve_map_dir(prior_map)
    check_out_apart(Path(out), map_dir.parent if map_dir.name == "map" else map_dir)
    saved = read_map(map_dir)
    check_camera(saved, source.camera, colour_camera(source.camera, config.features), map_dir / "map.json")
    if saved.landmarks is not None and semantics.enabled and len(saved.observations):
        theirs = [str(c) for c in saved.landmarks.get("classes", [])][:-1]  # background last
        if theirs != list(semantics.class_names):
            raise InputError(map_dir / "landmarks.json", f"the map's classes ({len(theirs)}: {', '.join(theirs[:4])}, ...) differ from "
                                                         f"the detector's ({len(semantics.class_names)}: {', '.join(semantics.class_names[:4])}, ...)")
    return saved


def _frame_loop(st: Stages, frames, stopper: StopOnSignal, bar: Progress) -> tuple[tuple | None, int]:
    """Every frame through the steps until the input ends or a stop: (the stop as (reason,
    exception or None), None at the end; the frames fully processed)."""
    done = 0
    try:
        while stopper.signal_name is None:
            frame, check = next_frame(st, frames)
            if frame is None:
                return None, done
            if check.skip:  # a duplicate or out-of-order stamp: reported, not processed
                continue
            process_frame(st, frame, check, stopper.shielded)
            bar.advance(f"kf {st.map.num_session_keyframes}  loops {st.map.graph.num_loops_accepted}  {st.records.frames[-1].method}")
            done += 1
        return (stopper.signal_name, None), done
    except (KeyboardInterrupt, Terminated, Exception) as exc:  # write what there is, then say why
        return stop_of(exc), done
    finally:
        stopper.frames_over()  # first: a signal from here on must not cut the writing of the results
        bar.close()
        if isinstance(frames, Prefetched):
            frames.close()


def run_pipeline(
    source: Source,
    config: SlamConfig,
    out: Path,
    *,
    overwrite: bool = False,
    progress: bool = False,
    rerun: Path | None = None,
    rerun_spawn: bool = False,
    prior_map: Path | None = None,
) -> str:
    """Run SLAM over `source`, write the results folder `out` (with report.html), return a
    one-line summary. `rerun` records the run to an .rrd file; `rerun_spawn` streams it to a
    rerun viewer. `prior_map` (a saved map, slam/maps/) makes the run a new session of that
    map (slam/pipeline/prior_map.py); it is read, never written. A run stopped early writes the same for the frames done, then raises
    `RunStopped` (slam/pipeline/stop.py)."""
    from slam.semantic_stage import SemanticStage

    config = resolve_auto(config, source)
    # detector from semantics.detector (`--detector`); a bad spec fails before anything is written
    semantics = SemanticStage(config, source.camera, None)
    saved = _read_prior(prior_map, out, source, config, semantics) if prior_map is not None else None
    out = prepare_out_dir(out, overwrite)
    write_text_atomic(out / "config.yaml", dump_config(config))
    recording = open_recording(config, rerun, rerun_spawn)
    semantics.attach_recorder(recording)  # rerun shows the live semantic map during the run
    st = Stages.build(source, config, semantics, recording)
    if saved is not None:
        from slam.pipeline.prior_map import load_prior_map

        st.prior = {"path": str(prior_map), **load_prior_map(st, saved)}
    reset_peak_memory()  # report.json's peak memory is this run's (a batch worker runs several)
    started = (time.perf_counter(), time.process_time())
    frames = prefetched(with_features(iter(source), st.extractor, config.input_checks), config.source.prefetch_frames)
    stopper = StopOnSignal(st.clock).install()
    try:
        stop, done = _frame_loop(st, frames, stopper, Progress(progress, len(source)))
        # a stop mid-frame keeps the frame under way only when it is whole (keep_frame_under_way)
        kept = keep_frame_under_way(done, st.records.frames, st.map.has_keyframe)
        del st.records.frames[done + kept:]
        last = st.records.frames[-1] if st.records.frames else None
        stopped = stopped_section(stop, stopper, kept, None if last is None else (last.frame_index, last.stamp_s))
        summary = write_outputs(st, out, stopped, started)
    finally:
        stopper.restore()
    if stop is not None:
        raise RunStopped(summary, stopped, out) from stop[1]
    return summary
