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

ConfigOpt = typer.Option(None, "--config", "-c", help="YAML file(s) overriding config/default.yaml (a name such as 7scenes.yaml is looked up in config/).")
SetOpt = typer.Option(None, "--set", help="Override one key: section.key=value (repeatable).")


def _config(config: Optional[List[Path]], overrides: Optional[List[str]], **topics: Optional[str]):
    from slam.config import load_config

    sets = list(overrides or [])
    for name, value in topics.items():
        if value:
            sets.append(f"source.{name}={value}")
    return load_config(config or [], sets)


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
    from slam.sources import open_source

    cfg = _config(config, set_, rgb_topic=rgb_topic, depth_topic=depth_topic, info_topic=info_topic)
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
    rows += [
        ("depth", i.depth_encoding),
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
    storage: str = typer.Option("sqlite3", help="ROS2 storage: sqlite3 (.db3) or mcap."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
    config: Optional[List[Path]] = ConfigOpt,
    set_: Optional[List[str]] = SetOpt,
) -> None:
    """Write any source as a bag with colour, depth and camera_info topics (and ground truth if any)."""
    from slam.sources import open_source
    from slam.sources.bag_writer import write_bag

    if format not in ("ros1", "ros2"):
        raise typer.BadParameter("--format must be ros1 or ros2")
    cfg = _config(config, set_)
    source = open_source(src, cfg)
    n = write_bag(source, out, format=format, compressed=compressed, storage=storage, overwrite=overwrite)
    typer.echo(f"wrote {n} frames to {out}")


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
    detector: str = typer.Option("none", help="Object detector: none (more in later versions)."),
) -> None:
    """Run the pipeline on a sequence and write trajectory, report and configuration into OUT."""
    from slam.pipeline import run_pipeline
    from slam.sources import open_bag, open_dataset

    if (bag is None) == (dataset is None):
        raise typer.BadParameter("give exactly one of --bag and --dataset")
    cfg = _config(config, set_, rgb_topic=rgb_topic, depth_topic=depth_topic, info_topic=info_topic)
    source = open_bag(bag, cfg) if bag is not None else open_dataset(dataset, cfg)
    summary = run_pipeline(source, cfg, out, overwrite=overwrite, progress=sys.stderr.isatty())
    typer.echo(summary)


@app.command()
def demo(
    out: Path = typer.Option(Path("runs/demo"), "--out", help="Where the sequence and the run's outputs go."),
) -> None:
    """Generate the default sequence (no network, no data needed), run the pipeline on it and print a summary."""
    from slam.demo import run_demo

    typer.echo(run_demo(out))


@app.command("config-reference")
def config_reference() -> None:
    """Every configuration key with its default and description (unit in the description)."""
    from slam.config import reference_table

    for key, default, desc in reference_table():
        typer.echo(f"{key:<40} {default:<12} {desc}")


def main() -> None:
    from slam.errors import InputError

    try:
        app()
    except InputError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        sys.exit(130)


if __name__ == "__main__":
    main()
