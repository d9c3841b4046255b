"""Writing any source as a TUM RGB-D folder: lossless PNG colour, depth PNG in 1/5000 m,
rgb.txt, depth.txt, groundtruth.txt and camera.yaml. Written under a temporary name and renamed
when complete."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Iterable

import cv2
import numpy as np
import yaml

from slam.errors import InputError
from slam.trajectory import format_tum
from slam.types import CameraIntrinsics, RGBDFrame, Trajectory

DEPTH_SCALE = 5000.0  # TUM: depth PNG value per metre


def write_tum_folder(
    frames: Iterable[RGBDFrame],
    camera: CameraIntrinsics,
    out: str | Path,
    *,
    ground_truth: Trajectory | None = None,
    overwrite: bool = False,
) -> int:
    """Write `frames` (in the order given; stamps may repeat or go backwards) to `out`."""
    out = Path(out)
    if out.exists() and not overwrite:
        raise InputError(out, "exists already (use --overwrite to replace it)")
    tmp = out.with_name(f".{out.name}.partial{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "rgb").mkdir(parents=True)
    (tmp / "depth").mkdir()
    rgb_lines = ["# colour images: stamp_s file"]
    depth_lines = ["# depth images (uint16 PNG, 1/5000 m, 0 = no depth): stamp_s file"]
    n = 0
    try:
        for n, frame in enumerate(frames, start=1):
            name = f"{n - 1:06d}.png"
            if not cv2.imwrite(str(tmp / "rgb" / name), cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR)):
                raise InputError(tmp / "rgb" / name, "could not write the image")
            depth = np.clip(np.rint(np.nan_to_num(frame.depth_m) * DEPTH_SCALE), 0, 65535).astype(np.uint16)
            if not cv2.imwrite(str(tmp / "depth" / name), depth):
                raise InputError(tmp / "depth" / name, "could not write the image")
            rgb_lines.append(f"{frame.stamp_s:.6f} rgb/{name}")
            depth_lines.append(f"{frame.stamp_s:.6f} depth/{name}")
        (tmp / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
        (tmp / "depth.txt").write_text("\n".join(depth_lines) + "\n")
        cam = {k: getattr(camera, k) for k in ("fx", "fy", "cx", "cy", "width", "height")}
        (tmp / "camera.yaml").write_text(yaml.safe_dump({"camera": cam}, sort_keys=False))
        if ground_truth is not None and len(ground_truth):
            (tmp / "groundtruth.txt").write_text("# timestamp tx ty tz qx qy qz qw\n" + format_tum(ground_truth))
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out.exists():
        shutil.rmtree(out) if out.is_dir() else out.unlink()
    os.replace(tmp, out)
    return n
