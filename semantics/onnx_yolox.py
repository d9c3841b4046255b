"""YOLOX-style ONNX detectors through onnxruntime (`--detector onnx:MODEL.onnx`).

onnxruntime, not OpenCV's DNN module: on the shipped YOLOX-nano at 416 px it takes 15.1 ms of
one core per image against cv2.dnn's 36.6 ms (AMD EPYC family 26, 2026-12-24; outputs agree to
3e-4), so cv2.dnn was dropped. It runs on `semantics.onnx.threads` threads (1: the pipeline's
other thread has work of its own).

Pre- and post-processing as the model card of ../shared/models/yolox-nano/ gives them:
letterbox to S x S (aspect kept, image at the top-left, padded with 114), BGR 0-255 float
without normalisation; output (1, A, 5 + C) rows (cx, cy, w, h, objectness, C class scores)
over strides 8, 16, 32: xy = (xy + grid) * stride, wh = exp(wh) * stride, score = obj * cls,
per-class NMS (numpy, semantics/boxes.py), boxes divided by the resize ratio. The model's
classes (COCO) are mapped onto the project's classes; unmapped classes are dropped.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import onnxruntime as ort

from slam.config import SemanticsConfig
from slam.errors import InputError
from slam.types import Detections
from semantics.boxes import batched_nms, clip_boxes
from semantics.classmap import load_class_map, read_class_names

STRIDES = (8, 16, 32)


def letterbox(rgb: np.ndarray, size_px: int, pad_value: int) -> tuple[np.ndarray, float]:
    """The network input (1, 3, S, S) float32 BGR 0-255 and the resize ratio r (input = r * image)."""
    h, w = rgb.shape[:2]
    r = min(size_px / h, size_px / w)
    nh, nw = int(round(h * r)), int(round(w * r))
    canvas = np.full((size_px, size_px, 3), pad_value, dtype=np.uint8)
    resized = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_LINEAR)
    canvas[:nh, :nw] = resized[:, :, ::-1]  # RGB -> BGR
    blob = np.ascontiguousarray(canvas.transpose(2, 0, 1)[None], dtype=np.float32)
    return blob, r


def grids(size_px: int, strides: tuple[int, ...] = STRIDES) -> tuple[np.ndarray, np.ndarray]:
    """Anchor-point grid (A, 2) in cells (x, y) and the stride (A, 1) of each output row."""
    cells, stride_col = [], []
    for s in strides:
        n = size_px // s
        yv, xv = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        cells.append(np.stack([xv, yv], axis=-1).reshape(-1, 2))
        stride_col.append(np.full((n * n, 1), s))
    return np.concatenate(cells).astype(np.float32), np.concatenate(stride_col).astype(np.float32)


def decode(
    raw: np.ndarray,
    size_px: int,
    ratio: float,
    score_threshold: float,
    image_wh: tuple[int, int],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, 5 + C) raw rows -> boxes (N, 4) image px (clipped), scores (N,) and model class ids
    (N,) of the rows whose best score obj * cls reaches `score_threshold` (before NMS)."""
    grid, stride = grids(size_px)
    if raw.shape[0] != grid.shape[0]:
        raise ValueError(f"expected {grid.shape[0]} output rows for a {size_px} px input, got {raw.shape[0]}")
    xy = (raw[:, :2] + grid) * stride
    wh = np.exp(np.clip(raw[:, 2:4], -20, 20)) * stride
    cls_scores = raw[:, 5:] * raw[:, 4:5]
    cls = np.argmax(cls_scores, axis=1)
    score = cls_scores[np.arange(len(cls)), cls]
    keep = score >= score_threshold
    xy, wh, cls, score = xy[keep], wh[keep], cls[keep], score[keep]
    boxes = np.concatenate([xy - wh / 2, xy + wh / 2], axis=1) / ratio
    boxes = clip_boxes(boxes, image_wh[0], image_wh[1])
    return boxes, score.astype(np.float32), cls.astype(np.int64)


class OnnxYoloxDetector:
    """`detect(rgb, depth_m, stamp_s)` with a YOLOX ONNX model; `class_names` are the project's."""

    def __init__(self, model_path: str | Path, config: SemanticsConfig) -> None:
        self.model_path = Path(model_path)
        if not self.model_path.is_file():
            raise InputError(self.model_path, "ONNX model file does not exist")
        options = ort.SessionOptions()
        options.intra_op_num_threads = config.onnx.threads  # >= 1 (OnnxConfig)
        options.inter_op_num_threads = 1
        options.log_severity_level = 3  # errors only: onnxruntime's own warnings are not the user's problem
        try:
            self._session = ort.InferenceSession(str(self.model_path), options, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types (Fail, InvalidGraph, ...)
            msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
            raise InputError(self.model_path, f"onnxruntime cannot load this ONNX model ({msg[:200]})") from None
        self._input_name = self._session.get_inputs()[0].name
        self._config = config
        self.class_names: tuple[str, ...] = tuple(config.classes)
        class_map = load_class_map(config.class_map, config.classes)
        model_names = self._model_class_names(class_map)
        missing = [n for n in model_names if n not in class_map]
        if missing:
            raise InputError(config.class_map, f"class map has no entry for model class '{missing[0]}'")
        # model class index -> project class index, -1 = dropped
        self._to_project = np.array(
            [-1 if class_map[n] is None else class_map[n] for n in model_names], dtype=np.int64
        )
        self.model_class_names = tuple(model_names)

    def _model_class_names(self, class_map: dict[str, int | None]) -> list[str]:
        """Output order of the model's classes: a *classes.txt beside the model, else the map's order."""
        beside = sorted(self.model_path.parent.glob("*classes.txt"))
        return read_class_names(beside[0]) if beside else list(class_map)

    def raw_output(self, rgb: np.ndarray) -> tuple[np.ndarray, float]:
        """The network's (A, 5 + C) output rows for an RGB image, and the letterbox ratio."""
        blob, ratio = letterbox(rgb, self._config.onnx.input_size_px, self._config.onnx.pad_value)
        out = np.asarray(self._session.run(None, {self._input_name: blob})[0])
        out = out.reshape(-1, out.shape[-1])
        if out.shape[1] != 5 + len(self._to_project):
            raise InputError(
                self.model_path,
                f"output has {out.shape[1] - 5} class scores, the class list has {len(self._to_project)}",
            )
        return out, ratio

    def detect_model_classes(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Boxes, scores and the model's own class ids (all model classes, before the class map),
        after per-class NMS, highest score first."""
        raw, ratio = self.raw_output(rgb)
        c = self._config
        boxes, scores, cls = decode(raw, c.onnx.input_size_px, ratio, c.detection.score_threshold,
                                    (rgb.shape[1], rgb.shape[0]))
        idx = batched_nms(boxes, scores, cls, c.detection.nms_iou)
        return boxes[idx], scores[idx], cls[idx]

    def detect(self, rgb: np.ndarray, depth_m: np.ndarray | None, stamp_s: float) -> Detections:
        """Detections in the project's classes (depth is not used by an RGB model)."""
        raw, ratio = self.raw_output(rgb)
        c = self._config
        boxes, scores, model_cls = decode(raw, c.onnx.input_size_px, ratio, c.detection.score_threshold,
                                          (rgb.shape[1], rgb.shape[0]))
        project = self._to_project[model_cls]
        keep = project >= 0
        boxes, scores, project = boxes[keep], scores[keep], project[keep]
        idx = batched_nms(boxes, scores, project, c.detection.nms_iou)  # NMS among the project's classes
        return Detections(boxes[idx], scores[idx], project[idx], float(stamp_s))
