"""Shared fixtures: paths to ../shared and a helper to run the real `slam` command."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
REDKITCHEN = SHARED / "data" / "7scenes-redkitchen"
YOLOX = SHARED / "models" / "yolox-nano" / "yolox_nano.onnx"


def pytest_addoption(parser):
    parser.addoption("--slam-set", action="append", default=[], metavar="KEY=VALUE",
                     help="run the tests with this config override (repeatable), e.g. features.max_features=950: in "
                          "the configs the tests load in process and in the `slam` commands they run (through $SLAM_CONFIG).")
    parser.addoption("--opencv-threads", type=int, default=None, metavar="N",
                     help="--slam-set features.opencv_threads=N, and OpenCV's own default thread count N in every "
                          "process (OPENCV_FOR_THREADS_NUM: in-process rendering, subprocesses)")


def pytest_configure(config):
    """With overrides: a YAML file holding them is put first in $SLAM_CONFIG, so every
    load_config in this process and in the `slam` commands the tests run reads it."""
    overrides = list(config.getoption("--slam-set"))
    n = config.getoption("--opencv-threads")
    if n is not None:
        os.environ["OPENCV_FOR_THREADS_NUM"] = str(n)  # before cv2 is imported
        overrides.append(f"features.opencv_threads={n}")
    if not overrides:
        return
    import tempfile

    import yaml

    import slam.config

    data: dict = {}
    for ov in overrides:
        data = slam.config._apply_override(data, ov)
    slam.config._validate(data, "--slam-set")
    path = Path(tempfile.mkdtemp(prefix="slam-test-config-")) / "overrides.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    os.environ[slam.config.ENV_CONFIG] = os.pathsep.join([str(path), *filter(None, [os.environ.get(slam.config.ENV_CONFIG)])])
    if n is not None:
        import cv2

        cv2.setNumThreads(n)


@pytest.fixture(scope="session")
def redkitchen() -> Path:
    if not REDKITCHEN.exists():
        pytest.skip(f"{REDKITCHEN} is absent (the real 7-Scenes frames live in ../shared)")
    return REDKITCHEN


def run_slam(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run the installed `slam` console command (the real CLI, in a subprocess)."""
    exe = Path(sys.executable).parent / "slam"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "slam.cli"]
    env = dict(os.environ, COLUMNS="200")
    args = [str(a) for a in args]
    return subprocess.run(cmd + args, capture_output=True, text=True, timeout=timeout, env=env)


def boxes_found(detector, frames) -> int:
    """Ground-truth boxes of labelled `frames` that `detector` finds: a detection of the box's
    class at IoU >= 0.5."""
    from semantics.boxes import iou_matrix

    found = 0
    for f in frames:
        d = detector.detect(f.rgb, f.depth_m, f.stamp_s)
        for box, cls in zip(f.boxes_xyxy, f.class_ids):
            same = d.boxes_xyxy[d.class_ids == cls]
            found += bool(len(same) and iou_matrix(box[None], same).max() >= 0.5)
    return found


SMALL_SYNTH = ["synth.frames=200"]


def small_synth_config(**overrides):
    """The default synth section at 320x240 (focal length scaled with it), 24 frames, with
    `overrides` (SynthConfig fields) on top: the small worlds the generator and stream tests render."""
    from slam.config import load_tools_config

    base = dict(frames=24, width_px=320, height_px=240, fx_px=262.5, fy_px=262.5)
    base.update(overrides)
    return load_tools_config().synth.model_copy(update=base)


@pytest.fixture(scope="session")
def small_synth(tmp_path_factory) -> Path:
    """The first 200 frames of the default synthetic walk (640x480, 15 Hz; frames 167-183
    revisit frames 0-11), rendered once per test session (about 25 s on an idle 2-core
    machine): the sequence the robustness tests damage and run."""
    from slam.config import load_tools_config
    from slam.synth import write_sequence

    out = tmp_path_factory.mktemp("small_synth") / "seq"
    write_sequence(out, load_tools_config(overrides=SMALL_SYNTH).synth)
    return out


def gt_detections(seq: Path, out: Path, min_visible: float = 0.3, classes=None) -> Path:
    """The synthetic sequence's ground-truth boxes of the project's classes (of `classes` when
    given) as a `file:` detector's detections (slam/synth/detections.py)."""
    from slam.config import load_config
    from slam.synth.detections import write_ground_truth_detections

    return write_ground_truth_detections(seq, out, classes or load_config().semantics.classes, min_visible)
