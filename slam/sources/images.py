"""Reading colour and depth image files of dataset folders, with clear errors."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from slam.errors import InputError


def read_rgb(path: Path) -> np.ndarray:
    """A colour image file as HxWx3 uint8 RGB."""
    if not path.exists():
        raise InputError(path, "colour image does not exist")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(path, "not a readable image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_depth_raw(path: Path) -> np.ndarray:
    """A 16-bit depth PNG as it is stored (uint16)."""
    if not path.exists():
        raise InputError(path, "depth image does not exist")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(path, "not a readable image")
    if img.dtype != np.uint16 or img.ndim != 2:
        raise InputError(path, f"depth must be a 16-bit single-channel PNG, got {img.dtype} with shape {img.shape}")
    return img
