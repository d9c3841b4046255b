"""The thesis' depth encodings for detector inputs (§4.1), as pure functions on numpy images.

- `jet_depth`: SSD-D's input, depth in [0, max_depth_m] jet-coloured (blue near, red far;
  undefined depth (0) is the darkest blue, as in the thesis' Figure 4.5).
- `rgb_overlaid_depth` / `rgb_overlaid_jet`: SSD-D+'s input (§4.1.3): the grey image normalised
  and shifted into [0.6, 1.4]; undefined depth set to the mean depth; the two multiplied; the
  mean subtracted again from the undefined regions (they keep the RGB texture around 0); then
  jet colouring (over the overlay's own value range, so the embedded texture stays visible).
- `input_fusion_rgbd`: the R[GB]-D input of §4.1.1.1: red, the mean of green and blue, depth.

Images: rgb HxWx3 uint8 RGB; depth_m HxW float metres, 0 = undefined; outputs HxWx3 uint8 RGB.
"""

from __future__ import annotations

import cv2
import numpy as np


def jet_colour(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """HxWx3 uint8 RGB: values mapped linearly from [lo, hi] onto 0-255 (clipped), then jet."""
    span = hi - lo if hi > lo else 1.0
    v = np.clip((np.asarray(values, np.float64) - lo) / span, 0.0, 1.0)
    idx = np.round(v * 255.0).astype(np.uint8)
    return cv2.applyColorMap(idx, cv2.COLORMAP_JET)[:, :, ::-1].copy()  # BGR -> RGB


def jet_depth(depth_m: np.ndarray, max_depth_m: float) -> np.ndarray:
    """Jet-coloured depth (SSD-D input): 0 m -> darkest blue, max_depth_m and beyond -> darkest red."""
    return jet_colour(depth_m, 0.0, max_depth_m)


def normalised_grey(rgb: np.ndarray, grey_min: float = 0.6, grey_max: float = 1.4) -> np.ndarray:
    """HxW float64: the grey image normalised to [0, 1] (its own min and max) and shifted into
    [grey_min, grey_max]; a constant image maps to the middle of the interval."""
    grey = cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2GRAY).astype(np.float64)
    g0, g1 = grey.min(), grey.max()
    norm = (grey - g0) / (g1 - g0) if g1 > g0 else np.full_like(grey, 0.5)
    return grey_min + norm * (grey_max - grey_min)


def rgb_overlaid_depth(
    rgb: np.ndarray, depth_m: np.ndarray, grey_min: float = 0.6, grey_max: float = 1.4
) -> np.ndarray:
    """HxW float64 metres (§4.1.3): undefined depth := mean valid depth, times the normalised,
    shifted grey image, minus the mean again where the depth was undefined."""
    depth = np.asarray(depth_m, np.float64)
    undefined = ~(depth > 0) | ~np.isfinite(depth)
    mean = float(depth[~undefined].mean()) if np.any(~undefined) else 0.0
    filled = np.where(undefined, mean, depth)
    out = filled * normalised_grey(rgb, grey_min, grey_max)
    out[undefined] -= mean
    return out


def rgb_overlaid_jet(
    rgb: np.ndarray, depth_m: np.ndarray, grey_min: float = 0.6, grey_max: float = 1.4
) -> np.ndarray:
    """SSD-D+ input: `rgb_overlaid_depth` jet-coloured over its own [min, max]."""
    over = rgb_overlaid_depth(rgb, depth_m, grey_min, grey_max)
    return jet_colour(over, float(over.min()), float(over.max()))


def input_fusion_rgbd(rgb: np.ndarray, depth_m: np.ndarray, max_depth_m: float) -> np.ndarray:
    """R[GB]-D (§4.1.1.1): channel 0 red, channel 1 the pixel-wise mean of green and blue,
    channel 2 depth mapped linearly from [0, max_depth_m] onto 0-255 (clipped)."""
    rgb = np.asarray(rgb, np.uint8)
    out = np.empty_like(rgb)
    out[..., 0] = rgb[..., 0]
    out[..., 1] = ((rgb[..., 1].astype(np.uint16) + rgb[..., 2] + 1) // 2).astype(np.uint8)
    d = np.clip(np.nan_to_num(np.asarray(depth_m, np.float64)) / max_depth_m, 0.0, 1.0)
    out[..., 2] = np.round(d * 255.0).astype(np.uint8)
    return out
