"""Median-flow box tracking between frames and the thesis' score update rule (§4.2).

Median flow (Kalal et al.), built on cv2.calcOpticalFlowPyrLK because the OpenCV wheel has no
legacy tracker: an N x N grid of points inside each box is tracked forward to the next image
and back again; points whose forward-backward error exceeds a bound, or the box's median error,
are dropped, and so are points whose forward LK patch error (mean absolute grey difference)
is too large; the box moves by the median displacement of the survivors and scales by the
median ratio of their pairwise distances. A track fails when too few points survive or their
displacements disagree (median residual too large).

Update rule (thesis §4.2), on frames where the detector ran: a detection of the same class
whose IoU with a tracked box is above `semantics.tracking.match_iou` (0.7) and the highest among that class's
tracked boxes gains half the tracked box's score (capped at 1, so scores stay probabilities)
and replaces the tracked box (the track keeps its id and score history); tracked boxes no
detection confirmed have their scores halved; other detections start new tracks. On frames
without a detector run the boxes are only carried by the tracker, scores unchanged. Tracks
below `semantics.tracking.min_score` are dropped. Every frame each track's score enters a moving average
over the last W (`semantics.tracking.window_frames`, 15) frames.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np

from slam.config import BoxTrackingConfig
from slam.types import Detections, TrackedBox, TrackedBoxes
from semantics.boxes import inside_fraction_matrix, iou_matrix


# --- median flow --------------------------------------------------------------------------


def grid_points(box_xyxy: np.ndarray, n: int) -> np.ndarray:
    """(n*n, 2) float32 points at the centres of an n x n grid of cells covering the box."""
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    fx = (np.arange(n) + 0.5) / n
    xs = x1 + fx * (x2 - x1)
    ys = y1 + fx * (y2 - y1)
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx.ravel(), gy.ravel()], axis=1).astype(np.float32)


@lru_cache(maxsize=None)
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs i < j of n points (made once per count: a box has at most grid_points^2)."""
    return np.triu_indices(n, k=1)


def _pairwise_ratio_median(p0: np.ndarray, p1: np.ndarray) -> float:
    i, j = _pairs(len(p0))
    d0 = np.linalg.norm(p0[i] - p0[j], axis=1)
    d1 = np.linalg.norm(p1[i] - p1[j], axis=1)
    ok = d0 > 1e-6
    return float(np.median(d1[ok] / d0[ok])) if np.any(ok) else 1.0


def median_flow(
    prev_grey: np.ndarray, next_grey: np.ndarray, boxes_xyxy: np.ndarray, config: BoxTrackingConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Boxes (N, 4) px of `prev_grey` moved into `next_grey`, and (N,) bool: tracking succeeded
    (failed boxes are returned unchanged). One LK call forward and one backward for all boxes."""
    boxes = np.asarray(boxes_xyxy, dtype=np.float32).reshape(-1, 4)
    n = config.grid_points
    out = boxes.copy()
    ok = np.zeros(len(boxes), dtype=bool)
    if len(boxes) == 0:
        return out, ok
    p0 = np.concatenate([grid_points(b, n) for b in boxes]).reshape(-1, 1, 2)
    lk = dict(
        winSize=(config.lk_window_px, config.lk_window_px),
        maxLevel=config.lk_levels,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03),
    )
    p1, st1, err1 = cv2.calcOpticalFlowPyrLK(prev_grey, next_grey, p0, None, **lk)
    p0b, st0, _ = cv2.calcOpticalFlowPyrLK(next_grey, prev_grey, p1, None, **lk)
    p0, p1, p0b = p0.reshape(-1, 2), p1.reshape(-1, 2), p0b.reshape(-1, 2)
    fb = np.linalg.norm(p0 - p0b, axis=1)
    good = (
        (st1.ravel() == 1) & (st0.ravel() == 1) & np.isfinite(fb)
        & (fb <= config.fb_error_max_px)
        & (err1.ravel() <= config.lk_error_max)  # patch no longer looks like itself
    )
    h, w = next_grey.shape[:2]
    per = n * n
    for k, box in enumerate(boxes):
        sl = slice(k * per, (k + 1) * per)
        g = good[sl]
        if g.sum() < config.min_points:
            continue
        g &= fb[sl] <= np.median(fb[sl][g])  # keep the better half, as MedianFlow does
        if g.sum() < config.min_points:
            continue
        a, b = p0[sl][g], p1[sl][g]
        disp = b - a
        d = np.median(disp, axis=0)
        if np.median(np.linalg.norm(disp - d, axis=1)) > config.max_residual_px:
            continue
        s = _pairwise_ratio_median(a, b)
        cx, cy = (box[0] + box[2]) / 2 + d[0], (box[1] + box[3]) / 2 + d[1]
        bw, bh = (box[2] - box[0]) * s, (box[3] - box[1]) * s
        nb = np.array([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], np.float32)
        nb[[0, 2]] = np.clip(nb[[0, 2]], 0, w)
        nb[[1, 3]] = np.clip(nb[[1, 3]], 0, h)
        if nb[2] - nb[0] < config.min_box_px or nb[3] - nb[1] < config.min_box_px:
            continue
        out[k] = nb
        ok[k] = True
    return out, ok


# --- update rule ----------------------------------------------------------------------------


@dataclass
class Track:
    """Mutable state of one tracked box (the tracker's own; TrackedBox is the value it hands out)."""

    box_xyxy: np.ndarray
    class_id: int
    score: float
    track_id: int
    window: int
    age: int = 0
    detected: bool = True
    history: deque = field(default_factory=deque)

    def __post_init__(self) -> None:
        self.history = deque(self.history, maxlen=self.window)

    @property
    def avg_score(self) -> float:
        return float(np.mean(self.history)) if self.history else self.score

    def value(self) -> TrackedBox:
        return TrackedBox(
            np.asarray(self.box_xyxy, np.float32).copy(), int(self.class_id), float(self.score),
            self.avg_score, int(self.track_id), int(self.age), bool(self.detected),
        )


def apply_update_rule(
    tracks: list[Track], detections: Detections | None, config: BoxTrackingConfig, next_id: int
) -> tuple[list[Track], int]:
    """The thesis' rule on tracks already moved into the current frame (see the module docstring);
    returns the surviving tracks (matched and carried ones first, then new ones) and the next
    free track id. Appends each survivor's score to its moving-average window."""
    if detections is not None:
        for t in tracks:
            t.detected = False
        matched = np.zeros(len(tracks), dtype=bool)
        new_tracks: list[Track] = []
        order = np.argsort(-np.asarray(detections.scores, np.float64), kind="stable")
        boxes_t = np.array([t.box_xyxy for t in tracks], np.float64).reshape(-1, 4)
        ious = iou_matrix(detections.boxes_xyxy, boxes_t)
        classes_t = np.array([t.class_id for t in tracks], np.int64)
        for i in order:
            cls, score = int(detections.class_ids[i]), float(detections.scores[i])
            cand = (classes_t == cls) & ~matched & (ious[i] > config.match_iou)
            if np.any(cand):
                j = int(np.argmax(np.where(cand, ious[i], -1.0)))
                t = tracks[j]
                t.score = min(1.0, score + 0.5 * t.score)
                t.box_xyxy = np.asarray(detections.boxes_xyxy[i], np.float32).copy()
                t.detected = True
                matched[j] = True
            else:
                new_tracks.append(
                    Track(np.asarray(detections.boxes_xyxy[i], np.float32).copy(), cls, score,
                          next_id, config.window_frames)
                )
                next_id += 1
        for t, m in zip(tracks, matched):
            if not m:
                t.score *= 0.5
        tracks = list(tracks) + new_tracks
    else:
        for t in tracks:
            t.detected = False
    tracks = [t for t in tracks if t.score >= config.min_score]
    for t in tracks:
        t.history.append(t.score)
    return tracks, next_id


def without_stale_copies(boxes: TrackedBoxes, min_inside_fraction: float) -> TrackedBoxes:
    """`boxes` less the tracked boxes the detector did not confirm in this frame that overlap a
    confirmed box of their class by at least `min_inside_fraction` of the smaller box's area
    (one lies mostly inside the other): a track that drifted off its object, or grew or shrank
    round it (median flow over a gap of dropped frames, a partly occluded object), while a new
    detection of the same object started a new track, since their IoU stayed under
    `semantics.tracking.match_iou`. The update rule keeps such a track alive (its score halved per detector
    run); the keyframe's labels and object observations must not see the object twice. Frames
    without a detector run have no confirmed box and keep all their boxes."""
    confirmed = [b for b in boxes.boxes if b.detected]
    stale = [b for b in boxes.boxes if not b.detected]
    if not confirmed or not stale:
        return boxes
    s_xyxy, c_xyxy = np.array([b.box_xyxy for b in stale]), np.array([b.box_xyxy for b in confirmed])
    overlap = np.maximum(inside_fraction_matrix(s_xyxy, c_xyxy), inside_fraction_matrix(c_xyxy, s_xyxy).T)
    same_class = np.array([[s.class_id == c.class_id for c in confirmed] for s in stale])
    copies = {id(s) for s, row in zip(stale, np.where(same_class, overlap, 0.0)) if row.max() >= min_inside_fraction}
    if not copies:
        return boxes
    return TrackedBoxes(boxes.stamp_s, tuple(b for b in boxes.boxes if id(b) not in copies))


# --- the tracker ------------------------------------------------------------------------------


def to_grey(image: np.ndarray) -> np.ndarray:
    """uint8 grey from an RGB (HxWx3) or grey (HxW) image."""
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


class BoxTracker:
    """Frame-to-frame tracking of detection boxes: `update(rgb, detections | None, stamp_s)`."""

    def __init__(self, config: BoxTrackingConfig) -> None:
        self.config = config
        self.tracks: list[Track] = []
        self._prev_grey: np.ndarray | None = None
        self._next_id = 0
        self.last_failed = 0  # tracks median flow lost in the last update

    def update(self, image: np.ndarray, detections: Detections | None, stamp_s: float) -> TrackedBoxes:
        """Move every track into `image` by median flow (lost tracks are dropped), then apply the
        update rule with `detections` (None: the detector did not run on this frame)."""
        grey = to_grey(image)
        self.last_failed = 0
        if self.tracks and self._prev_grey is not None:
            boxes = np.array([t.box_xyxy for t in self.tracks], np.float32)
            moved, ok = median_flow(self._prev_grey, grey, boxes, self.config)
            kept = []
            for t, b, good in zip(self.tracks, moved, ok):
                if good:
                    t.box_xyxy = b
                    t.age += 1
                    kept.append(t)
            self.last_failed = int((~ok).sum())
            self.tracks = kept
        self.tracks, self._next_id = apply_update_rule(self.tracks, detections, self.config, self._next_id)
        self._prev_grey = grey
        return TrackedBoxes(float(stamp_s), tuple(t.value() for t in self.tracks))

    def reset(self) -> None:
        self.tracks, self._prev_grey = [], None
