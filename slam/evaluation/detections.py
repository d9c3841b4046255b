"""VOC-style detection evaluation (thesis §3.1.4): AP per class at an IoU threshold, and mAP.

For one class: (i) rank every detection of every frame by confidence, highest first; (ii) walk
down the ranking and match each detection to the ground-truth box of its frame with the highest
IoU; it is a true positive when that IoU reaches the threshold (0.5) and the ground-truth box is
not taken yet by a higher-ranked detection, else a false positive; (iii) precision and recall
after each rank; (iv) the precision-recall curve is replaced by its maximum-precision envelope
(the precision at recall r is the largest precision at any recall >= r) and (v) AP is its area.
The thesis samples the envelope at the 11 recall levels 0, 0.1, ..., 1 (Table 3.2, PASCAL VOC
2007) — `method="11point"`, the default; `method="area"` integrates the envelope exactly
(VOC 2010 and later). mAP is the mean AP over the classes that have ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from slam.types import Detections
from semantics.boxes import iou_matrix

METHODS = ("11point", "area")


def rank_and_match(
    frames_det: Sequence[tuple[np.ndarray, np.ndarray]],
    frames_gt: Sequence[np.ndarray],
    iou_threshold: float = 0.5,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Steps (i)-(ii) for one class. `frames_det[f]` = (boxes (N_f, 4), scores (N_f,)) and
    `frames_gt[f]` = boxes (G_f, 4) of the same frame f. Returns the scores sorted high to low,
    the true-positive flag of each ranked detection, and the number of ground-truth boxes.
    Equal scores keep frame order, then the order within the frame."""
    scores, frame_of, index_in = [], [], []
    for f, (boxes, sc) in enumerate(frames_det):
        sc = np.asarray(sc, np.float64).reshape(-1)
        scores.append(sc)
        frame_of.append(np.full(len(sc), f))
        index_in.append(np.arange(len(sc)))
    if scores:
        scores_all, frame_all, idx_all = map(np.concatenate, (scores, frame_of, index_in))
    else:
        scores_all = frame_all = idx_all = np.zeros(0)
    order = np.argsort(-scores_all, kind="stable")
    taken = [np.zeros(len(np.asarray(g).reshape(-1, 4)), dtype=bool) for g in frames_gt]
    ious = [
        iou_matrix(frames_det[f][0], frames_gt[f]) if f < len(frames_gt) else np.zeros((len(frames_det[f][1]), 0))
        for f in range(len(frames_det))
    ]
    tp = np.zeros(len(order), dtype=bool)
    for rank, k in enumerate(order):
        f, i = int(frame_all[k]), int(idx_all[k])
        row = ious[f][i] if ious[f].shape[1] else np.zeros(0)
        if row.size == 0:
            continue
        j = int(np.argmax(row))  # the ground-truth box with the highest IoU
        if row[j] >= iou_threshold and not taken[f][j]:
            taken[f][j] = True
            tp[rank] = True
    n_gt = int(sum(len(t) for t in taken))
    return scores_all[order], tp, n_gt


def precision_recall(tp_ranked: np.ndarray, n_gt: int) -> tuple[np.ndarray, np.ndarray]:
    """Step (iii): precision and recall after each rank (recall is 0 when there is no ground truth)."""
    tp = np.cumsum(np.asarray(tp_ranked, dtype=np.float64))
    ranks = np.arange(1, len(tp) + 1)
    precision = tp / ranks if len(tp) else np.zeros(0)
    recall = tp / n_gt if n_gt > 0 else np.zeros_like(tp)
    return precision, recall


def max_precision(precision: np.ndarray, recall: np.ndarray, recall_levels: np.ndarray) -> np.ndarray:
    """Step (iv): for each recall level r, the largest precision at any recall >= r (0 if none)."""
    precision, recall = np.asarray(precision, np.float64), np.asarray(recall, np.float64)
    out = np.zeros(len(recall_levels))
    for k, r in enumerate(np.asarray(recall_levels, np.float64)):
        sel = recall >= r
        out[k] = precision[sel].max() if np.any(sel) else 0.0
    return out


ELEVEN_RECALLS = np.arange(11) / 10.0


def average_precision(precision: np.ndarray, recall: np.ndarray, method: str = "11point") -> float:
    """Step (v): the area under the maximum-precision envelope — the mean of the envelope at
    recall 0, 0.1, ..., 1 (`11point`, the thesis' Table 3.2) or its exact area (`area`)."""
    if method not in METHODS:
        raise ValueError(f"unknown AP method '{method}' (expected one of {METHODS})")
    if len(precision) == 0:
        return 0.0
    if method == "11point":
        return float(max_precision(precision, recall, ELEVEN_RECALLS).mean())
    r = np.concatenate([[0.0], recall, [1.0]])
    p = np.concatenate([[0.0], precision, [0.0]])
    p = np.maximum.accumulate(p[::-1])[::-1]  # envelope: max precision to the right
    steps = np.flatnonzero(r[1:] != r[:-1])
    return float(np.sum((r[steps + 1] - r[steps]) * p[steps + 1]))


@dataclass(frozen=True)
class ClassAP:
    """AP of one class and the curve it came from."""

    name: str
    ap: float  # NaN when the class has no ground truth
    n_ground_truth: int
    n_detections: int
    scores: np.ndarray  # ranked, high to low
    true_positive: np.ndarray  # per ranked detection
    precision: np.ndarray
    recall: np.ndarray


@dataclass(frozen=True)
class DetectionEvaluation:
    """AP per class and mAP (over the classes with ground truth)."""

    per_class: dict[str, ClassAP]
    mAP: float  # NaN when no class has ground truth
    iou_threshold: float
    method: str
    frames: int  # ground-truth frames evaluated

    def table(self) -> list[tuple[str, float, int, int]]:
        """(class, AP, ground-truth boxes, detections) rows for classes seen in either."""
        return [(c.name, c.ap, c.n_ground_truth, c.n_detections) for c in self.per_class.values()
                if c.n_ground_truth or c.n_detections]


def pair_frames(
    predictions: Sequence[Detections], ground_truth: Sequence[Detections], stamp_tolerance_s: float
) -> list[Detections | None]:
    """For each ground-truth frame, the prediction with the nearest stamp within the tolerance
    (each prediction used at most once), or None (no predictions on that frame)."""
    stamps = np.array([p.stamp_s for p in predictions], np.float64)
    used = np.zeros(len(predictions), dtype=bool)
    out: list[Detections | None] = []
    for g in ground_truth:
        if len(stamps) == 0:
            out.append(None)
            continue
        dt = np.abs(stamps - g.stamp_s)
        dt[used] = np.inf
        k = int(np.argmin(dt))
        if dt[k] <= stamp_tolerance_s:
            used[k] = True
            out.append(predictions[k])
        else:
            out.append(None)
    return out


def evaluate_detections(
    predictions: Sequence[Detections],
    ground_truth: Sequence[Detections],
    class_names: Sequence[str],
    iou_threshold: float = 0.5,
    method: str = "11point",
    stamp_tolerance_s: float = 0.02,
) -> DetectionEvaluation:
    """AP per class and mAP of `predictions` against `ground_truth` (ground-truth scores are
    ignored). Frames are paired by stamp; predictions on frames without ground truth are not
    evaluated; ground-truth frames without predictions count their boxes as missed."""
    if method not in METHODS:
        raise ValueError(f"unknown AP method '{method}' (expected one of {METHODS})")
    paired = pair_frames(predictions, ground_truth, stamp_tolerance_s)
    per_class: dict[str, ClassAP] = {}
    empty = (np.zeros((0, 4)), np.zeros(0))
    for c, name in enumerate(class_names):
        dets, gts = [], []
        for g, p in zip(ground_truth, paired):
            gts.append(g.boxes_xyxy[g.class_ids == c])
            dets.append((p.boxes_xyxy[p.class_ids == c], p.scores[p.class_ids == c]) if p is not None else empty)
        scores, tp, n_gt = rank_and_match(dets, gts, iou_threshold)
        precision, recall = precision_recall(tp, n_gt)
        ap = average_precision(precision, recall, method) if n_gt else float("nan")
        per_class[name] = ClassAP(name, ap, n_gt, len(scores), scores, tp, precision, recall)
    aps = [v.ap for v in per_class.values() if v.n_ground_truth > 0]
    m = float(np.mean(aps)) if aps else float("nan")
    return DetectionEvaluation(per_class, m, iou_threshold, method, len(ground_truth))


def evaluate_detection_files(
    predictions_json: str | Path,
    ground_truth_json: str | Path,
    classes: Sequence[str],
    class_map: dict[str, int | None] | None = None,
    iou_threshold: float = 0.5,
    method: str = "11point",
    stamp_tolerance_s: float = 0.02,
) -> DetectionEvaluation:
    """`evaluate_detections` on two files in the detections JSON schema of
    semantics/file_detector.py (bad files are InputErrors naming the file)."""
    from semantics.file_detector import read_detections_json

    pred = read_detections_json(predictions_json, tuple(classes), class_map)
    gt = read_detections_json(ground_truth_json, tuple(classes), class_map)
    return evaluate_detections(pred, gt, classes, iou_threshold, method, stamp_tolerance_s)
