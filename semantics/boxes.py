"""Axis-aligned box geometry in image pixels: IoU, per-class non-maximum suppression, clipping.

Boxes are (x1, y1, x2, y2) in continuous pixel coordinates (x right, y down), as in
`slam.types.Detections`. Everything is plain numpy; nothing here knows about detectors.
"""

from __future__ import annotations

import numpy as np


def box_area(boxes_xyxy: np.ndarray) -> np.ndarray:
    """Areas (px²) of (N, 4) boxes; degenerate boxes have area 0."""
    b = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    return np.clip(b[:, 2] - b[:, 0], 0, None) * np.clip(b[:, 3] - b[:, 1], 0, None)


def iou_matrix(a_xyxy: np.ndarray, b_xyxy: np.ndarray) -> np.ndarray:
    """(N, M) intersection over union between boxes `a` (N, 4) and `b` (M, 4); 0 where the
    union is empty."""
    a = np.asarray(a_xyxy, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b_xyxy, dtype=np.float64).reshape(-1, 4)
    x1 = np.maximum(a[:, None, 0], b[None, :, 0])
    y1 = np.maximum(a[:, None, 1], b[None, :, 1])
    x2 = np.minimum(a[:, None, 2], b[None, :, 2])
    y2 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    union = box_area(a)[:, None] + box_area(b)[None, :] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)
    return out


def inside_fraction_matrix(a_xyxy: np.ndarray, b_xyxy: np.ndarray) -> np.ndarray:
    """(N, M) fraction of each box `a` (N, 4)'s area that lies inside box `b` (M, 4); 0 for a
    degenerate `a`."""
    a = np.asarray(a_xyxy, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b_xyxy, dtype=np.float64).reshape(-1, 4)
    w = np.clip(np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]), 0, None)
    h = np.clip(np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]), 0, None)
    area = box_area(a)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(area > 0, w * h / np.where(area > 0, area, 1.0), 0.0)


def iou(a_xyxy: np.ndarray, b_xyxy: np.ndarray) -> float:
    """IoU of two single boxes."""
    return float(iou_matrix(a_xyxy, b_xyxy)[0, 0])


def nms(boxes_xyxy: np.ndarray, scores: np.ndarray, iou_threshold: float, max_keep: int | None = None) -> np.ndarray:
    """Greedy non-maximum suppression (thesis §3.1.3): start from the highest score, remove
    every remaining box whose IoU with it is above `iou_threshold`, repeat. Returns the kept
    indices, highest score first. Ties in score keep the lower index first. With `max_keep`,
    it stops after that many (the same first indices; from one IoU matrix, for a few hundred
    boxes such as region proposals)."""
    boxes = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    order = np.argsort(-scores, kind="stable")
    if max_keep is not None:
        return _nms_first(boxes[order], iou_threshold, max_keep, order)
    keep: list[int] = []
    while order.size:
        i = int(order[0])
        keep.append(i)
        if order.size == 1:
            break
        rest = order[1:]
        overlaps = iou_matrix(boxes[i : i + 1], boxes[rest])[0]
        order = rest[overlaps <= iou_threshold]
    return np.array(keep, dtype=np.int64)


def _nms_first(boxes_sorted: np.ndarray, iou_threshold: float, max_keep: int, order: np.ndarray) -> np.ndarray:
    """Greedy NMS over boxes already sorted by score, at most max_keep kept (indices into order)."""
    overlaps = iou_matrix(boxes_sorted, boxes_sorted)
    suppressed = np.zeros(len(boxes_sorted), dtype=bool)
    keep: list[int] = []
    for i in range(len(boxes_sorted)):
        if len(keep) >= max_keep:
            break
        if suppressed[i]:
            continue
        keep.append(i)
        suppressed |= overlaps[i] > iou_threshold
    return order[np.array(keep, dtype=np.int64)]


def batched_nms(
    boxes_xyxy: np.ndarray, scores: np.ndarray, class_ids: np.ndarray, iou_threshold: float
) -> np.ndarray:
    """NMS applied separately within each class (boxes of different classes never suppress
    each other). Returns kept indices sorted by descending score."""
    class_ids = np.asarray(class_ids).reshape(-1)
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    kept = [
        np.flatnonzero(class_ids == c)[nms(boxes_xyxy[class_ids == c], scores[class_ids == c], iou_threshold)]
        for c in np.unique(class_ids)
    ]
    if not kept:
        return np.zeros(0, dtype=np.int64)
    idx = np.concatenate(kept)
    return idx[np.argsort(-scores[idx], kind="stable")]


def clip_boxes(boxes_xyxy: np.ndarray, width: int, height: int) -> np.ndarray:
    """Boxes clipped to the image [0, width] x [0, height] (float32)."""
    b = np.asarray(boxes_xyxy, dtype=np.float32).reshape(-1, 4).copy()
    b[:, [0, 2]] = np.clip(b[:, [0, 2]], 0, width)
    b[:, [1, 3]] = np.clip(b[:, [1, 3]], 0, height)
    return b


def box_pixel_mask(box_xyxy: np.ndarray, width: int, height: int) -> tuple[slice, slice]:
    """Row and column slices of the pixels whose centres (u + 0.5, v + 0.5) lie inside the box."""
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    u0 = int(np.clip(np.ceil(x1 - 0.5), 0, width))
    u1 = int(np.clip(np.ceil(x2 - 0.5), 0, width))
    v0 = int(np.clip(np.ceil(y1 - 0.5), 0, height))
    v1 = int(np.clip(np.ceil(y2 - 0.5), 0, height))
    return slice(v0, max(v0, v1)), slice(u0, max(u0, u1))
