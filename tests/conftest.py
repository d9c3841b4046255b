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
    return subprocess.run(cmd + [str(a) for a in args], capture_output=True, text=True, timeout=timeout, env=env)
