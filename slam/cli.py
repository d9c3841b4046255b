"""The `slam` command line. Imports are lazy so `slam --help` is instant; every `InputError`
ends as one line `error: <path>: <problem>` on stderr and exit status 2, without a traceback."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import List, Optional

import typer

app = typer.Typer(
    name="slam",
    help="Factor-graph RGB-D SLAM with semantic landmarks: read sequences, run, evaluate.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

ConfigOpt = typer.Option(None, "--config", "-c", help="YAML file(s) overriding the defaults (config/default.yaml lists them; files in $SLAM_CONFIG come first; a name such as 7scenes.yaml or thesis-mapping is looked up in config/).")
FramesOpt = typer.Option(None, "--frames", help="Use frames A:B of the source only (Python slice rules: A included, B not, either may be empty or negative; stamps unchanged).")
SetOpt = typer.Option(None, "--set", help="Override one key: section.key=value (repeatable).")


def _config(config: Optional[List[Path]], overrides: Optional[List[str]], path: Optional[Path] = None, **topics: Optional[str]):
    """The configuration: the defaults, $SLAM_CONFIG, the sensor file of the sequence at `path` (7-Scenes:
    config/7scenes.yaml), --config files, --set overrides (topic options as source.* sets)."""
    from slam.sources import load_source_config

    sets = list(overrides or [])
    for name, value in topics.items():
        if value:
            sets.append(f"source.{name}={value}")
    return load_source_config(path, config or [], sets)


def _tools(config: Optional[List[Path]], overrides: Optional[List[str]]):
    """The tools' configuration (synth, evaluation, training, benchmarks) from the same
    --config files and --set overrides."""
    from slam.config import load_tools_config

    return load_tools_config(config or [], overrides or [])


@app.command()
def info(
    path: Path = typer.Argument(..., help="A bag (.bag, .db3, .mcap, ROS2 bag folder) or a dataset folder (TUM, 7-Scenes)."),
    config: Optional[List[Path]] = ConfigOpt,
    set_: Optional[List[str]] = SetOpt,
    rgb_topic: Optional[str] = typer.Option(None, help="Colour topic (bags)."),
    depth_topic: Optional[str] = typer.Option(None, help="Depth topic (bags)."),
    info_topic: Optional[str] = typer.Option(None, help="CameraInfo topic (bags)."),
) -> None:
    """Describe a sequence: format, topics, frames, resolution, intrinsics, depth units, duration, ground truth."""
    from frontend.features import colour_camera
    from slam.sources import open_source

    cfg = _config(config, set_, path, rgb_topic=rgb_topic, depth_topic=depth_topic, info_topic=info_topic)
    src = open_source(path, cfg)
    i = src.info()
    cam = i.camera
    rows = [
        ("path", i.path),
        ("format", i.format),
        ("frames", str(i.frame_count)),
    ]
    if i.rgb_topic:
        rows += [("colour topic", i.rgb_topic), ("depth topic", i.depth_topic or "-"), ("camera_info topic", i.info_topic or "-")]
        rows.append(("other topics", ", ".join(i.other_topics) or "-"))
    if cam is not None:
        rows += [
            ("resolution", f"{cam.width}x{cam.height}"),
            ("intrinsics", f"fx={cam.fx:g} fy={cam.fy:g} cx={cam.cx:g} cy={cam.cy:g} (from {i.camera_origin})"),
        ]
        colour = i.colour_camera or colour_camera(cam, cfg.features)
        if colour != cam:
            origin = i.colour_camera_origin if i.colour_camera else f"features.colour_focal_scale {cfg.features.colour_focal_scale:g}"
            rows[-1] = ("depth intrinsics", rows[-1][1])
            rows.append(("colour intrinsics", f"fx={colour.fx:g} fy={colour.fy:g} cx={colour.cx:g} cy={colour.cy:g} (from {origin})"))
    rows += [
        ("depth", i.depth_encoding),
        ("depth registered", "yes (to the colour camera)" if src.depth_registered else "no (colour and depth cameras not aligned)"),
        ("duration", f"{i.duration_s:.2f} s"),
        ("ground truth", "yes" if i.has_ground_truth else "no"),
    ]
    if i.unpaired_rgb or i.unpaired_depth:
        rows.append(("unpaired", f"{i.unpaired_rgb} colour, {i.unpaired_depth} depth"))
    for problem in src.problems:
        rows.append(("problem", problem))
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        typer.echo(f"{k:<{width}}  {v}")


@app.command()
def convert(
    src: Path = typer.Argument(..., help="Any source (dataset folder or bag)."),
    out: Path = typer.Argument(..., help="Bag to write: a .bag file (ros1), or a ROS2 bag folder (ros2)."),
    format: str = typer.Option("ros1", "--format", help="ros1 or ros2."),
    compressed: bool = typer.Option(False, "--compressed", help="JPEG colour and compressedDepth PNG depth instead of raw images."),
    rgb_format: str = typer.Option("jpeg", help="Colour codec with --compressed: jpeg or png (lossless)."),
    storage: str = typer.Option("sqlite3", help="ROS2 storage: sqlite3 (.db3) or mcap."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
    config: Optional[List[Path]] = ConfigOpt,
    set_: Optional[List[str]] = SetOpt,
) -> None:
    """Write any source as a bag with colour, depth and camera_info topics (and ground truth if any)."""
    from frontend.features import colour_camera
    from slam.sources import open_source
    from slam.sources.bag_writer import write_bag

    if format not in ("ros1", "ros2"):
        raise typer.BadParameter("--format must be ros1 or ros2")
    if rgb_format not in ("jpeg", "png"):
        raise typer.BadParameter("--rgb-format must be jpeg or png")
    cfg = _config(config, set_, src)
    source = open_source(src, cfg)
    # unregistered depth with its own colour camera (7-Scenes: config/7scenes.yaml): two CameraInfos
    colour = source.colour_camera or colour_camera(source.camera, cfg.features)
    n = write_bag(source, out, format=format, compressed=compressed, storage=storage, rgb_format=rgb_format, overwrite=overwrite, colour_camera=colour)
    typer.echo(f"wrote {n} frames to {out}")


@app.command()
def perturb(
    src: Path = typer.Argument(..., help="Any source (dataset folder or bag)."),
    out: Path = typer.Argument(..., help="The damaged copy: a TUM folder, a .bag or a ROS2 bag folder."),
    fault: List[str] = typer.Option(..., "--fault", help="KIND[:PARAM][@START-END], repeatable; kinds in `slam perturb --help`."),
    format: str = typer.Option("tum", "--format", help="tum, ros1 or ros2."),
    seed: int = typer.Option(0, help="Seed of the random damage."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
    config: Optional[List[Path]] = ConfigOpt,
    set_: Optional[List[str]] = SetOpt,
) -> None:
    """Write a damaged copy of a source: drop, duplicate, reorder, desync, black, depth_holes,
    zero_depth, noise, blur, kidnap, corrupt (bag messages), truncate (bag messages)."""
    from slam.perturb import parse_fault, perturb as write_perturbed
    from slam.sources import open_source

    if format not in ("tum", "ros1", "ros2"):
        raise typer.BadParameter("--format must be tum, ros1 or ros2")
    faults = [parse_fault(f) for f in fault]
    n = write_perturbed(open_source(src, _config(config, set_, src)), out, faults, fmt=format, seed=seed, overwrite=overwrite)
    typer.echo(f"wrote {n} frames with {', '.join(str(f) for f in faults)} to {out}")


@app.command()
def run(
    bag: Optional[Path] = typer.Option(None, "--bag", help="A ROS1/ROS2 bag."),
    dataset: Optional[Path] = typer.Option(None, "--dataset", help="A dataset folder (TUM, 7-Scenes, synthetic)."),
    out: Path = typer.Option(..., "--out", help="Results folder (created; never silently overwritten)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the results in OUT."),
    config: Optional[List[Path]] = ConfigOpt,
    set_: Optional[List[str]] = SetOpt,
    rgb_topic: Optional[str] = typer.Option(None, help="Colour topic (bags)."),
    depth_topic: Optional[str] = typer.Option(None, help="Depth topic (bags)."),
    info_topic: Optional[str] = typer.Option(None, help="CameraInfo topic (bags)."),
    detector: Optional[str] = typer.Option(None, help="Object detector: none, onnx:MODEL.onnx, file:DETECTIONS.json, ssd:WEIGHTS or frcnn:WEIGHTS (default: semantics.detector of the configuration)."),
    rerun: Optional[Path] = typer.Option(None, "--rerun", help="Record the run (images, boxes, trajectory, loops, map, landmarks) to FILE.rrd for the rerun viewer."),
    rerun_spawn: bool = typer.Option(False, "--rerun-spawn", help="Stream the run to a rerun viewer started on this machine."),
    frames: Optional[str] = FramesOpt,
    map_: Optional[Path] = typer.Option(None, "--map", help="Extend a saved map (a `slam run` results folder or its map/): this run is a new session, merged into it at its first verified inter-session loop; the map read is never written."),
) -> None:
    """Run the pipeline on a sequence and write trajectory, report, configuration and the saved map (map/) into OUT."""
    from slam.pipeline import run_pipeline
    from slam.sources import open_bag, open_dataset

    if (bag is None) == (dataset is None):
        raise typer.BadParameter("give exactly one of --bag and --dataset")
    if detector is not None:
        set_ = [*(set_ or []), f"semantics.detector={detector}"]
    if frames is not None:
        set_ = [*(set_ or []), f"source.frames='{frames}'"]
    cfg = _config(config, set_, dataset, rgb_topic=rgb_topic, depth_topic=depth_topic, info_topic=info_topic)
    source = open_bag(bag, cfg) if bag is not None else open_dataset(dataset, cfg)
    summary = run_pipeline(source, cfg, out, overwrite=overwrite, progress=sys.stderr.isatty(), rerun=rerun, rerun_spawn=rerun_spawn, prior_map=map_)
    typer.echo(summary)


@app.command()
def localize(
    map_: Optional[Path] = typer.Option(None, "--map", help="A saved map: a `slam run` results folder (its map/) or the map/ folder."),
    landmarks: Optional[Path] = typer.Option(None, "--landmarks", help="A landmarks.json: localise from object landmarks alone (needs --detector)."),
    bag: Optional[Path] = typer.Option(None, "--bag", help="A ROS1/ROS2 bag."),
    dataset: Optional[Path] = typer.Option(None, "--dataset", help="A dataset folder (TUM, 7-Scenes, synthetic)."),
    out: Path = typer.Option(..., "--out", help="Results folder (created; never the map's own folder)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace the results in OUT."),
    frames: Optional[str] = FramesOpt,
    detector: Optional[str] = typer.Option(None, help="Object detector (--landmarks): onnx:MODEL.onnx, file:DETECTIONS.json or ssd:WEIGHTS."),
    config: Optional[List[Path]] = ConfigOpt,
    set_: Optional[List[str]] = SetOpt,
) -> None:
    """Localise a sequence in a saved map (--map) or from object landmarks (--landmarks), without changing either; write poses and report.json into OUT."""
    from slam.localize.cli import localize_command

    if (bag is None) == (dataset is None):
        raise typer.BadParameter("give exactly one of --bag and --dataset")
    if (map_ is None) == (landmarks is None):
        raise typer.BadParameter("give exactly one of --map and --landmarks")
    sets = [*(set_ or []), *([f"source.frames='{frames}'"] if frames is not None else []),
            *([f"semantics.detector={detector}"] if detector is not None else [])]
    typer.echo(localize_command(map_, landmarks, bag, dataset, out, overwrite, _config(config, sets, dataset)))


@app.command()
def batch(
    inputs: List[Path] = typer.Argument(..., help="Bags, dataset folders and manifest YAML files (sequences with per-sequence name, path, config, set, detector, frames)."),
    out: Path = typer.Option(..., "--out", help="Batch folder: runs/NAME/ per sequence, summary.csv, summary.html."),
    config: Optional[List[Path]] = ConfigOpt,
    set_: Optional[List[str]] = SetOpt,
    detector: Optional[str] = typer.Option(None, help="Object detector of every run (a manifest entry's own detector wins)."),
    address: Optional[str] = typer.Option(None, "--address", help="Join a Ray cluster: auto or HOST:PORT (default: a local Ray instance on this machine)."),
    cpus_per_run: Optional[float] = typer.Option(None, "--cpus-per-run", help="Ray CPUs each run reserves, which bounds how many run at once (default batch.cpus_per_run)."),
    resume: bool = typer.Option(False, "--resume", help="Go on with OUT: skip the sequences whose run read its whole input, run the rest."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Start OUT again (its runs and summary are removed)."),
) -> None:
    """Run many sequences as Ray tasks (locally or on a cluster), each into OUT/runs/NAME/ as `slam run` would; write OUT/summary.csv and summary.html."""
    from slam.batch.manifest import expand_inputs
    from slam.batch.scheduler import run_batch
    from slam.batch.summary import counts_line
    from slam.errors import InputError

    if resume and overwrite:
        raise InputError(out, "give --resume (go on with the batch) or --overwrite (start it again), not both")
    if cpus_per_run is not None and not cpus_per_run > 0:
        raise InputError(None, f"--cpus-per-run must be positive, got {cpus_per_run:g}")
    sets = [*(set_ or []), *([f"semantics.detector={detector}"] if detector else [])]
    cfg = _config(config, sets)
    items = expand_inputs(inputs, config or [], sets)
    settings = cfg.batch if cpus_per_run is None else cfg.batch.model_copy(update={"cpus_per_run": cpus_per_run})
    result = run_batch(items, out, settings, address=address, resume=resume, overwrite=overwrite,
                       progress=sys.stderr.isatty(), echo=lambda line: typer.echo(line, err=True))
    typer.echo(f"{counts_line(result.rows)}; summary in {result.summary_csv} and {result.summary_html}")
    if result.interrupted:
        sys.exit(130)
    if any(row.get("status") != "complete" for row in result.rows):
        sys.exit(1)


@app.command()
def synth(
    out: Path = typer.Option(..., "--out", help="Sequence folder to write (TUM layout plus ground truth, see docs/synthetic.md)."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Random seed (default synth.seed)."),
    frames: Optional[int] = typer.Option(None, "--frames", help="Frames to render (default synth.frames)."),
    rooms: Optional[int] = typer.Option(None, "--rooms", help="Rooms in the house (default synth.rooms)."),
    session: Optional[int] = typer.Option(None, "--session", help="Session K of the same house: another camera path, lighting and noise in the same world frame (default synth.session = 1)."),
    moved: Optional[int] = typer.Option(None, "--moved", help="Movable objects put elsewhere in this session, listed in session.json (default synth.moved = 0)."),
    removed: Optional[int] = typer.Option(None, "--removed", help="Movable objects taken away in this session, listed in session.json (default synth.removed = 0)."),
    bag: Optional[Path] = typer.Option(None, "--bag", help="Also write the frames as a bag: FILE.bag (ROS1), else a ROS2 bag."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT (and the bag) if they exist."),
    config: Optional[List[Path]] = ConfigOpt,
    set_: Optional[List[str]] = SetOpt,
) -> None:
    """Generate a synthetic house and a walk through it: colour, depth, poses, masks, boxes, objects, mesh, revisits."""
    from slam.synth import write_sequence

    sets = list(set_ or [])
    for key, value in (("seed", seed), ("frames", frames), ("rooms", rooms), ("session", session), ("moved", moved), ("removed", removed)):
        if value is not None:
            sets.append(f"synth.{key}={value}")
    cfg, synth_cfg = _config(config, sets), _tools(config, sets).synth
    if sys.stderr.isatty():
        from rich.progress import Progress

        with Progress(transient=True) as bar:
            task = bar.add_task("rendering", total=synth_cfg.frames)
            summary = write_sequence(out, synth_cfg, overwrite=overwrite, progress=lambda k, n: bar.update(task, completed=k))
    else:
        summary = write_sequence(out, synth_cfg, overwrite=overwrite)
    typer.echo(summary.text())
    if bag is not None:
        from slam.sources import open_dataset
        from slam.sources.bag_writer import write_bag

        fmt = "ros1" if bag.suffix == ".bag" else "ros2"
        n = write_bag(open_dataset(out, cfg), bag, format=fmt, overwrite=overwrite)
        typer.echo(f"wrote {n} frames to {bag} ({fmt})")


@app.command()
def demo(
    out: Path = typer.Option(Path("runs/demo"), "--out", help="Where the sequence and the run's outputs go."),
    detector: str = typer.Option("ssd:rgb", help="Object detector for the run: the shipped SSD-RGB weights (trained on other synthetic houses), another spec, or none; with one the summary scores the landmarks against the generator's objects."),
) -> None:
    """Generate the default sequence (no network, no data needed), run the pipeline on it and print a summary."""
    from slam.config import load_configs
    from slam.demo import run_demo

    typer.echo(run_demo(out, *load_configs(overrides=[f"semantics.detector={detector}"])))


@app.command("train-detector")
def train_detector(
    data: List[Path] = typer.Option(..., "--data", help="Labelled RGB-D folder: TUM layout + boxes.json, as `slam synth` writes (repeatable)."),
    out: Path = typer.Option(..., "--out", help="Weights file to write (.pt; saved after every epoch)."),
    arch: str = typer.Option("ssd", "--arch", help="Network: ssd (docs/ssd.md), or a Faster R-CNN (docs/frcnn.md): frcnn (F-R-CNN, colour), frcnn_d (F-R-CNN-D, colour + depth middle fusion), frcnn_rgbd_input (R[GB]-D input fusion)."),
    encoding: Optional[str] = typer.Option(None, "--encoding", help="SSD input: rgb (SSD-RGB, default), depth_jet (SSD-D), depth_overlay (SSD-D+), rgbd_input_fusion (R[GB]-D)."),
    epochs: Optional[int] = typer.Option(None, "--epochs", help="Passes over the frames (default training.epochs)."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Seed of initialisation, order and augmentation (default training.seed)."),
    threads: Optional[int] = typer.Option(None, "--threads", help="torch threads (default training.threads)."),
    max_minutes: Optional[float] = typer.Option(None, "--max-minutes", help="Stop and save after this wall time, min (default: no limit)."),
    init: Optional[Path] = typer.Option(None, "--init", help="Start from these weights (the layers whose shapes fit), e.g. SSD-RGB for SSD-D."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
    config: Optional[List[Path]] = ConfigOpt,
    set_: Optional[List[str]] = SetOpt,
) -> None:
    """Train one network of the thesis' SSD (§4.1.2) or Faster R-CNN (§4.1.1) family on labelled folders and write its weights."""
    from slam.train_detector import run_train_detector

    cfg = _config(config, set_)
    typer.echo(run_train_detector(data, out, encoding, cfg, _tools(config, set_).training, arch=arch, epochs=epochs, seed=seed, threads=threads,
                                  max_minutes=max_minutes, init=init, overwrite=overwrite))


@app.command("learn-fusion")
def learn_fusion(
    a: str = typer.Option(..., "--a", help="Network A: SSD weights path or shipped name (rgb, depth_jet, depth_overlay, rgbd_input_fusion)."),
    b: str = typer.Option(..., "--b", help="Network B, same architecture and classes as A."),
    data: List[Path] = typer.Option(..., "--data", help="Labelled validation folder (not a test house; repeatable)."),
    out: Optional[Path] = typer.Option(None, "--out", help="JSON to write (default: A_STEM+B_STEM.fusion.json beside A's weights, where ssd:A,B finds it)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
    config: Optional[List[Path]] = ConfigOpt,
    set_: Optional[List[str]] = SetOpt,
) -> None:
    """Learn class-specific decision-level fusion weights of two SSDs on validation frames (thesis §4.1.2.1, docs/ssd.md)."""
    from slam.learn_fusion import run_learn_fusion

    typer.echo(run_learn_fusion(a, b, data, out, _config(config, set_), overwrite, _tools(config, set_)))


@app.command()
def report(
    run_dir: Path = typer.Argument(..., help="A run folder written by `slam run --out`."),
    config: Optional[List[Path]] = ConfigOpt,
    set_: Optional[List[str]] = SetOpt,
) -> None:
    """(Re)write RUN_DIR/report.html: summary, trajectory vs ground truth, error over time, loops, PR curve, stage times, semantic map, keyframes."""
    from slam.report import write_report

    cfg = _config(config, set_) if (config or set_) else None
    typer.echo(f"report written to {write_report(run_dir, cfg, _tools(config, set_).evaluation)}")


@app.command()
def view(
    run_dir: Path = typer.Argument(..., help="A run folder written by `slam run --out`."),
    png: Path = typer.Option(..., "--png", help="PNG image to write (no display needed)."),
    config: Optional[List[Path]] = ConfigOpt,
    set_: Optional[List[str]] = SetOpt,
) -> None:
    """Render the semantic map and landmarks from above (without semantics: the trajectory and loops) to a PNG."""
    from slam.view import render_view

    cfg = _config(config, set_) if (config or set_) else None
    what = render_view(run_dir, png, cfg, _tools(config, set_).evaluation)
    typer.echo(f"{what}; written to {png}")


eval_app = typer.Typer(help="Evaluate results: trajectory error (ATE, RPE), loop closures, landmarks and semantic maps, detections.", no_args_is_help=True)
app.add_typer(eval_app, name="eval")


@eval_app.command("traj")
def eval_traj(
    est: Path = typer.Argument(..., help="Estimated trajectory, TUM format."),
    gt: Optional[Path] = typer.Argument(None, help="Ground-truth trajectory, TUM format (or give one or more with --gt)."),
    gts: Optional[List[Path]] = typer.Option(None, "--gt", help="A reference trajectory, TUM format (repeatable): one table row per reference."),
    sim3: bool = typer.Option(False, "--sim3", help="Align with scale (Sim(3)) instead of SE(3) (one reference; the table shows both)."),
    config: Optional[List[Path]] = ConfigOpt,
    set_: Optional[List[str]] = SetOpt,
) -> None:
    """ATE RMSE after Umeyama alignment (as `evo_ape tum GT EST -a`) and RPE; stamps associated like the TUM tools. With --gt (repeatable): one row per reference, ATE SE(3), ATE Sim(3) and scale, RPE."""
    from slam.errors import InputError
    from slam.evaluation.report import evaluate_trajectory_files, format_trajectory_metrics

    ev_cfg = _tools(config, set_).evaluation
    refs = ([gt] if gt is not None else []) + list(gts or [])
    if not refs:
        raise InputError(est, "no reference trajectory: give GT or --gt FILE (repeatable)")
    if gt is not None and not gts:
        typer.echo(format_trajectory_metrics(evaluate_trajectory_files(est, gt, ev_cfg, with_scale=sim3)))
        return
    from slam.evaluation.references import format_reference_table, score_files

    typer.echo(format_reference_table(score_files(est, refs, ev_cfg)))


@eval_app.command("loops")
def eval_loops(
    paths: List[Path] = typer.Argument(..., help="Run folders (loops.csv, keyframes.tum), batch folders (`slam batch --out`: all their runs with ground truth) or another system's candidates (CSV query_stamp,match_stamp,score)."),
    gt: Optional[Path] = typer.Option(None, "--gt", help="Ground truth, TUM format (default RUN_DIR/groundtruth.tum); the truth of a candidates CSV."),
    matrix: Optional[Path] = typer.Option(None, "--matrix", help="Ground-truth match matrix for a candidates CSV whose columns are image indices (.mat as NewCollege/CityCentre, .npy or text; entry i,j: image i revisits image j)."),
    one_based: bool = typer.Option(False, "--one-based", help="With --matrix: the CSV's image indices count from 1 (MATLAB)."),
    png: Optional[Path] = typer.Option(None, "--png", help="PR curve PNG (default PATH/loops_pr.png for one folder, CSV_pr.png for one CSV; needed for several inputs)."),
    config: Optional[List[Path]] = ConfigOpt,
    set_: Optional[List[str]] = SetOpt,
) -> None:
    """Precision/recall of the loop candidates as the score threshold sweeps, recall at 100 % precision, PR curve PNG; several runs (or a batch) pooled into one curve."""
    from slam.errors import InputError
    from slam.evaluation.loop_files import evaluate_loop_paths
    from slam.evaluation.report import format_loop_evaluation, write_pr_curve_png

    if png is None:
        if len(paths) != 1:
            raise InputError(None, "several inputs are pooled into one PR curve: give --png FILE")
        png = paths[0] / "loops_pr.png" if paths[0].is_dir() else paths[0].with_name(paths[0].stem + "_pr.png")
    found = evaluate_loop_paths(paths, _tools(config, set_).evaluation, gt=gt, matrix=matrix, one_based=one_based)
    for name, why in found.skipped:
        typer.echo(f"left out {name}: {why}")
    if found.pooled is None:
        raise InputError(paths[0], "no run with loop candidates and ground truth to evaluate")
    if len(found.evaluations) > 1:
        for name, ev in found.evaluations:
            typer.echo(f"{name}: {ev.accepted} accepted ({ev.true_positives} true, {ev.false_positives} false), "
                       f"recall @ 100% precision {100 * ev.recall_at_100_precision:.1f} %")
    typer.echo(format_loop_evaluation(found.pooled))
    write_pr_curve_png(found.pooled, png)
    typer.echo(f"PR curve written to {png}")


@eval_app.command("semantics")
def eval_semantics(
    run_dir: Path = typer.Argument(..., help="A run folder with trajectory.tum, landmarks.json (and semantic_map.ply)."),
    gt: Path = typer.Option(..., "--gt", help="The synthetic sequence folder (groundtruth.tum, objects.json)."),
    config: Optional[List[Path]] = ConfigOpt,
    set_: Optional[List[str]] = SetOpt,
) -> None:
    """Landmark precision, recall, median centroid error and duplicates against objects.json, and the semantic map's per-point class accuracy and IoU."""
    from slam.evaluation.semantics import evaluate_semantics_run, format_semantics_evaluation

    cfg = _config(config, set_)
    ev_cfg = _tools(config, set_).evaluation
    typer.echo(format_semantics_evaluation(evaluate_semantics_run(run_dir, gt, ev_cfg, cfg.semantics.classes)))


@eval_app.command("detections")
def eval_detections(
    pred: Path = typer.Argument(..., help="Predicted boxes, detections JSON (schema in semantics/file_detector.py)."),
    gt: Path = typer.Argument(..., help="Ground-truth boxes, same schema (scores ignored)."),
    config: Optional[List[Path]] = ConfigOpt,
    set_: Optional[List[str]] = SetOpt,
) -> None:
    """VOC-style AP per class at evaluation.detection_iou_threshold and mAP (thesis §3.1.4)."""
    from semantics.classmap import load_class_map
    from slam.evaluation.detections import evaluate_detection_files

    sc, ev_cfg = _config(config, set_).semantics, _tools(config, set_).evaluation
    ev = evaluate_detection_files(pred, gt, sc.classes, load_class_map(sc.class_map, sc.classes),
                                  ev_cfg.detection_iou_threshold, ev_cfg.detection_ap_method, sc.detection.file_stamp_tolerance_s)
    typer.echo(f"{'class':<16} {'AP':>8} {'GT boxes':>9} {'detections':>11}")
    for name, ap, n_gt, n_det in ev.table():
        typer.echo(f"{name:<16} {'n/a' if ap != ap else f'{100 * ap:.2f} %':>8} {n_gt:>9} {n_det:>11}")
    typer.echo(f"mAP ({ev.method}, IoU {ev.iou_threshold:g}, {ev.frames} frames): "
               + ("n/a" if ev.mAP != ev.mAP else f"{100 * ev.mAP:.2f} %"))


@app.command("config-reference")
def config_reference(
    markdown: bool = typer.Option(False, "--markdown", help="A markdown table (as in the README)."),
) -> None:
    """Every configuration key with its default and description (unit in the description)."""
    from slam.config import SlamConfig, ToolsConfig, reference_markdown, reference_table

    if markdown:
        typer.echo(reference_markdown(), nl=False)
        return
    for key, default, desc in [*reference_table(SlamConfig), *reference_table(ToolsConfig)]:  # a run's keys first
        typer.echo(f"{key:<40} {default:<12} {desc}")


@app.command("config-defaults")
def config_defaults() -> None:
    """Every key with its default and description as commented YAML: config/default.yaml is this output (the models in slam/config.py are the one source)."""
    from slam.config import defaults_yaml

    typer.echo(defaults_yaml(), nl=False)


def main() -> None:
    from slam.errors import InputError

    try:
        app()
    except InputError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except Exception as exc:  # a run stopped early, its outputs written: say where, exit 130/143/1 (2: bad input)
        pipeline = sys.modules.get("slam.pipeline")  # loaded by whatever raised it (not imported here: --help stays fast)
        if pipeline is None or not isinstance(exc, pipeline.RunStopped):
            raise
        typer.echo(exc.summary)
        typer.echo(exc.line())
        if exc.reason == "exception":
            cause = exc.__cause__
            typer.echo(f"error: {cause}" if isinstance(cause, InputError) else f"error: {exc.stopped['message']}", err=True)
        sys.exit(exc.exit_status)
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        sys.exit(130)


if __name__ == "__main__":
    main()
