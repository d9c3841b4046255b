"""The detector interface and the factory that builds one from the `--detector` string."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from slam.config import SemanticsConfig
from slam.errors import InputError
from slam.types import Detections

DETECTOR_FORMS = "none, onnx:MODEL.onnx, file:DETECTIONS.json, ssd:WEIGHTS, ssd:WEIGHTS_A,WEIGHTS_B, frcnn:WEIGHTS"


@runtime_checkable
class Detector(Protocol):
    """Anything that turns one RGB-D frame into boxes of the project's classes."""

    class_names: tuple[str, ...]  # what Detections.class_ids index (background is not a class)

    def detect(self, rgb: np.ndarray, depth_m: np.ndarray, stamp_s: float) -> Detections:
        """rgb HxWx3 uint8 RGB, depth_m HxW float32 metres (0 = none), stamp_s seconds."""
        ...


def make_detector(spec: str | None, config: SemanticsConfig) -> Detector | None:
    """`none` (or empty) -> None (semantics off); `onnx:MODEL` -> OnnxYoloxDetector;
    `file:DETECTIONS` -> FileDetector; `ssd:WEIGHTS` -> SsdDetector, `ssd:A,B` -> FusedSsdDetector
    (weights paths or shipped names such as `rgb`, `depth_overlay`); `frcnn:WEIGHTS` -> FrcnnDetector
    (a path or shipped `rgb`, `d`, `rgbd_input`). Anything else is InputError("unknown detector")."""
    spec = (spec if spec is not None else config.detector).strip()
    if spec in ("", "none"):
        return None
    kind, sep, arg = spec.partition(":")
    if sep and arg and kind == "onnx":
        from semantics.onnx_yolox import OnnxYoloxDetector

        return OnnxYoloxDetector(arg, config)
    if sep and arg and kind == "file":
        from semantics.file_detector import FileDetector

        return FileDetector(arg, config)
    if sep and arg and kind == "ssd":  # one SSD network, or two fused (semantics.fusion.level)
        from semantics.ssd import make_ssd_detector

        return make_ssd_detector(arg, config)
    if sep and arg and kind == "frcnn":  # one Faster R-CNN (semantics/frcnn.py)
        from semantics.frcnn import make_frcnn_detector

        return make_frcnn_detector(arg, config)
    raise InputError("--detector", f"unknown detector '{spec}' (expected {DETECTOR_FORMS})")
