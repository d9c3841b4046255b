"""Labelled RGB-D folders for detector training and evaluation: a TUM-style folder plus `boxes.json`.

Format (what `slam synth` writes; any folder in this form can be used with
`slam train-detector --data DIR` and benchmarks/detector_comparison.py):

    DIR/rgb.txt, DIR/depth.txt    TUM lists `stamp path` (colour PNG/JPEG, 16-bit depth PNG, 1/5000 m)
    DIR/camera.yaml               optional intrinsics (not needed for detection)
    DIR/boxes.json                {"classes": [...] (optional), "frames": [
                                     {"stamp_s": 100.0, "boxes": [
                                        {"class": "chair", "box_xyxy": [x_min, y_min, x_max, y_max]}, ...]}, ...]}

`box_xyxy` are inclusive pixel indices (the bounding box of the object's pixels), so the box
covers the continuous area [x_min, x_max + 1) x [y_min, y_max + 1). A frame gets the entry with
the nearest `stamp_s` (within `training.labels_stamp_tolerance_s`); frames without an entry
are skipped, an entry with no boxes is a frame without objects. Optional per-box keys
(`visible_fraction`, `truncated`, `instance_id`) are kept where useful and otherwise ignored.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from slam.config import SlamConfig
from slam.errors import InputError


@dataclass(frozen=True)
class LabelledFrame:
    """One frame with its boxes, resized to the requested size (boxes scaled with it)."""

    stamp_s: float
    rgb: np.ndarray  # HxWx3 uint8 RGB
    depth_m: np.ndarray  # HxW float32 m, 0 = none
    boxes_xyxy: np.ndarray  # (N, 4) float32 continuous px
    class_ids: np.ndarray  # (N,) int64 into the class list
    visible_fraction: np.ndarray  # (N,) float32, 1 where the file does not say


def read_boxes_json(path: Path) -> tuple[list[str] | None, list[tuple[float, list[tuple[str, np.ndarray, float]]]]]:
    """(classes listed or None, [(stamp_s, [(class name, continuous box (4,), visible fraction)])])."""
    if not path.is_file():
        raise InputError(path, "boxes.json does not exist (a labelled folder needs one, see slam/labelled_frames.py)")
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(path, f"not valid JSON: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("frames"), list):
        raise InputError(path, "needs a 'frames' list")
    classes = doc.get("classes")
    if classes is not None and not (isinstance(classes, list) and all(isinstance(c, str) for c in classes)):
        raise InputError(path, "'classes' must be a list of names")
    frames = []
    for k, fr in enumerate(doc["frames"]):
        try:
            stamp = float(fr["stamp_s"])
            boxes = []
            for b in fr.get("boxes", []):
                x1, y1, x2, y2 = (float(v) for v in b["box_xyxy"])
                if not (x2 >= x1 and y2 >= y1):
                    raise ValueError(f"box {b['box_xyxy']} has x_max < x_min or y_max < y_min")
                boxes.append((str(b["class"]), np.array([x1, y1, x2 + 1.0, y2 + 1.0]), float(b.get("visible_fraction", 1.0))))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(path, f"frame {k}: {exc.__class__.__name__} {exc} (need stamp_s and boxes of class + box_xyxy)") from None
        frames.append((stamp, boxes))
    return classes, frames


def folder_classes(paths: Sequence[str | Path]) -> list[str]:
    """The classes that occur in the folders' boxes, in the order of the first `classes` list
    that names them, then alphabetical."""
    order: list[str] = []
    seen: set[str] = set()
    for p in paths:
        listed, frames = read_boxes_json(Path(p) / "boxes.json")
        seen |= {name for _, boxes in frames for name, _, _ in boxes}
        order += [c for c in listed or [] if c not in order]
    return [c for c in order if c in seen] + sorted(seen - set(order))


def read_labelled_folder(
    path: str | Path, config: SlamConfig, class_names: Sequence[str], size_wh: tuple[int, int] | None = None,
    stamp_tolerance_s: float | None = None,
) -> list[LabelledFrame]:
    """The labelled frames of one folder; boxes of classes not in `class_names` are dropped.
    With `size_wh`, images are resized (depth by nearest neighbour) and boxes scaled. A frame
    gets the boxes.json entry of the nearest stamp within `stamp_tolerance_s` (None: the tools'
    `training.labels_stamp_tolerance_s`)."""
    from slam.config import load_tools_config

    import cv2

    from slam.sources import open_dataset

    path = Path(path)
    _, entries = read_boxes_json(path / "boxes.json")
    index = {c: i for i, c in enumerate(class_names)}
    stamps = np.array([s for s, _ in entries], np.float64)
    tol = load_tools_config().training.labels_stamp_tolerance_s if stamp_tolerance_s is None else stamp_tolerance_s
    out = []
    for frame in open_dataset(path, config):
        if len(stamps) == 0:
            break
        k = int(np.argmin(np.abs(stamps - frame.stamp_s)))
        if abs(stamps[k] - frame.stamp_s) > tol:
            continue
        rgb, depth = frame.rgb, frame.depth_m
        h, w = rgb.shape[:2]
        sx = sy = 1.0
        if size_wh is not None and (w, h) != tuple(size_wh):
            W, H = size_wh
            rgb = cv2.resize(rgb, (W, H), interpolation=cv2.INTER_AREA if W < w else cv2.INTER_LINEAR)
            depth = cv2.resize(depth, (W, H), interpolation=cv2.INTER_NEAREST)
            sx, sy = W / w, H / h
        kept = [(index[n], b, v) for n, b, v in entries[k][1] if n in index]
        boxes = np.array([b for _, b, _ in kept], np.float64).reshape(-1, 4) * [sx, sy, sx, sy]
        out.append(LabelledFrame(
            frame.stamp_s, rgb, depth.astype(np.float32), boxes.astype(np.float32),
            np.array([c for c, _, _ in kept], np.int64), np.array([v for _, _, v in kept], np.float32),
        ))  # fmt: skip
    if not out:
        raise InputError(path, f"no frame of the folder has a boxes.json entry within {tol} s of its stamp")
    return out


def read_labelled_folders(
    paths: Sequence[str | Path], config: SlamConfig, class_names: Sequence[str] | None = None, size_wh: tuple[int, int] | None = None,
    stamp_tolerance_s: float | None = None,
) -> tuple[tuple[str, ...], list[LabelledFrame]]:
    """(class names, frames of all folders, read by `read_labelled_folder`); the classes default
    to those in the folders' boxes."""
    names = tuple(class_names) if class_names is not None else tuple(folder_classes(paths))
    if not names:
        raise InputError(paths[0] if paths else None, "the labelled folders have no boxes, so no classes to train")
    frames: list[LabelledFrame] = []
    for p in paths:
        frames += read_labelled_folder(p, config, names, size_wh, stamp_tolerance_s)
    return names, frames


def ground_truth_detections(frames: Sequence[LabelledFrame], min_gt_px: float = 12.0) -> list:
    """The frames' boxes as `Detections` (score 1) for `slam.evaluation.detections`, leaving out
    boxes narrower or lower than `min_gt_px` (image px), as the detector benchmarks score them."""
    from slam.types import Detections

    out = []
    for f in frames:
        b = f.boxes_xyxy
        big = ((b[:, 2] - b[:, 0]) >= min_gt_px) & ((b[:, 3] - b[:, 1]) >= min_gt_px)
        out.append(Detections(b[big], np.ones(int(big.sum()), np.float32), f.class_ids[big], f.stamp_s))
    return out
