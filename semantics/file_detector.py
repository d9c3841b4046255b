"""Precomputed detections read from a JSON file (`--detector file:DETECTIONS.json`).

Any outside detector can be plugged in by writing this file. Schema (units in the names):

    {
      "classes": ["chair", "cup", ...],        # optional: the names "class_id" refers to
      "frames": [
        {"stamp_s": 0.0333,                     # frame stamp, seconds (same clock as the source)
         "boxes": [
           {"xyxy": [x1, y1, x2, y2],           # image pixels, x right, y down, x2 > x1, y2 > y1
            "score": 0.87,                      # confidence in [0, 1]
            "class": "chair"}                   # a project class, or a COCO name the class map
         ]}                                     #   maps ("diningtable"); or "class_id": int
      ]                                         #   indexing "classes"
    }

A frame gets the boxes of the nearest stamp within `semantics.detection.file_stamp_tolerance_s`, else
none. Boxes of classes the class map drops (COCO "person", ...) are skipped; names that are
neither project classes nor in the class map, bad numbers and bad shapes are InputErrors.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from slam.config import SemanticsConfig
from slam.errors import InputError
from slam.jsonio import read_json
from slam.atomic_files import write_text_atomic
from slam.types import Detections
from semantics.classmap import load_class_map


def read_detections_json(
    path: str | Path, classes: tuple[str, ...], class_map: dict[str, int | None] | None = None
) -> list[Detections]:
    """Every frame of a detections file, sorted by stamp, class ids indexing `classes`."""
    path = Path(path)
    data = read_json(path, "detections file")
    if not isinstance(data, dict) or not isinstance(data.get("frames"), list):
        raise InputError(path, "expected an object with a list 'frames'")
    file_classes = data.get("classes")
    if file_classes is not None and not (
        isinstance(file_classes, list) and all(isinstance(c, str) for c in file_classes)
    ):
        raise InputError(path, "'classes' must be a list of names")
    index = {name: i for i, name in enumerate(classes)}
    class_map = class_map or {}

    def class_index(name: str, where: str) -> int | None:
        if name in index:
            return index[name]
        if name in class_map:
            return class_map[name]
        raise InputError(path, f"{where}: class '{name}' is neither a project class nor in the class map")

    out: list[Detections] = []
    for fi, frame in enumerate(data["frames"]):
        where = f"frames[{fi}]"
        if not isinstance(frame, dict) or not isinstance(frame.get("boxes", []), list):
            raise InputError(path, f"{where}: expected an object with 'stamp_s' and a list 'boxes'")
        stamp = frame.get("stamp_s")
        if not isinstance(stamp, (int, float)) or not math.isfinite(stamp):
            raise InputError(path, f"{where}: 'stamp_s' must be a finite number of seconds")
        boxes, scores, ids = [], [], []
        for bi, box in enumerate(frame.get("boxes", [])):
            bw = f"{where}.boxes[{bi}]"
            if not isinstance(box, dict):
                raise InputError(path, f"{bw}: expected an object")
            xyxy, score = box.get("xyxy"), box.get("score")
            if not (isinstance(xyxy, list) and len(xyxy) == 4 and all(isinstance(v, (int, float)) for v in xyxy)):
                raise InputError(path, f"{bw}: 'xyxy' must be 4 numbers (x1, y1, x2, y2), px")
            if not all(math.isfinite(v) for v in xyxy) or xyxy[2] <= xyxy[0] or xyxy[3] <= xyxy[1]:
                raise InputError(path, f"{bw}: 'xyxy' {xyxy} is not a box with x2 > x1 and y2 > y1")
            if not isinstance(score, (int, float)) or not 0.0 <= score <= 1.0:
                raise InputError(path, f"{bw}: 'score' must be a number in [0, 1]")
            if "class" in box:
                name = box["class"]
                if not isinstance(name, str):
                    raise InputError(path, f"{bw}: 'class' must be a name")
            elif "class_id" in box:
                cid = box["class_id"]
                if file_classes is None or not isinstance(cid, int) or not 0 <= cid < len(file_classes):
                    raise InputError(path, f"{bw}: 'class_id' needs 'classes' and must index it")
                name = file_classes[cid]
            else:
                raise InputError(path, f"{bw}: needs 'class' or 'class_id'")
            cls = class_index(name, bw)
            if cls is None:
                continue
            boxes.append(xyxy)
            scores.append(score)
            ids.append(cls)
        out.append(
            Detections(
                np.array(boxes, np.float32).reshape(-1, 4),
                np.array(scores, np.float32),
                np.array(ids, np.int64),
                float(stamp),
            )
        )
    out.sort(key=lambda d: d.stamp_s)
    return out


def write_detections_json(path: str | Path, detections: list[Detections], classes: tuple[str, ...]) -> None:
    """Write detections in the schema above (class names), atomically."""
    frames = [
        {
            "stamp_s": float(d.stamp_s),
            "boxes": [
                {"xyxy": [round(float(v), 3) for v in b], "score": round(float(s), 6), "class": classes[int(c)]}
                for b, s, c in zip(d.boxes_xyxy, d.scores, d.class_ids)
            ],
        }
        for d in detections
    ]
    write_text_atomic(Path(path), json.dumps({"classes": list(classes), "frames": frames}, indent=1) + "\n")


class FileDetector:
    """`detect(rgb, depth_m, stamp_s)` returns the file's boxes for the nearest stamp."""

    def __init__(self, path: str | Path, config: SemanticsConfig) -> None:
        self.path = Path(path)
        self.class_names: tuple[str, ...] = tuple(config.classes)
        class_map = load_class_map(config.class_map, config.classes)
        self._frames = read_detections_json(self.path, self.class_names, class_map)
        self._stamps = np.array([d.stamp_s for d in self._frames], dtype=np.float64)
        self._tolerance_s = config.detection.file_stamp_tolerance_s

    def __len__(self) -> int:
        return len(self._frames)

    def detect(self, rgb: np.ndarray | None, depth_m: np.ndarray | None, stamp_s: float) -> Detections:
        if len(self._stamps):
            i = int(np.searchsorted(self._stamps, stamp_s))
            cands = [j for j in (i - 1, i) if 0 <= j < len(self._stamps)]
            j = min(cands, key=lambda k: abs(self._stamps[k] - stamp_s))
            if abs(self._stamps[j] - stamp_s) <= self._tolerance_s:
                d = self._frames[j]
                return Detections(d.boxes_xyxy.copy(), d.scores.copy(), d.class_ids.copy(), float(stamp_s))
        return Detections.empty(float(stamp_s))
