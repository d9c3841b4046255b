"""Per-frame boxes along a labelled video against its ground truth (thesis Tables 5.6-5.8).

The tracking comparison (benchmarks/tracking_comparison.py) scores, on every frame of a video,
the raw detections, the boxes of the median-flow tracker with the update rule, and the same
tracked boxes re-scored by a moving average over W frames, with the VOC AP of
slam.evaluation.detections. This module holds the parts that are not the benchmark's loop:

- `ground_truth_detections`: a labelled folder's `boxes.json` (what `slam synth` writes, format in
  slam/labelled_frames.py) as one `Detections` per entry, restricted to a detector's classes and
  to boxes big enough to be seen;
- `moving_average_detections`: the tracked boxes of a whole run re-scored by the mean of their
  track's last W scores. The window never changes the tracker's state (tracks are kept, matched
  and dropped by their update-rule score, never by the average), so one tracker run gives the
  boxes of every W, identical to what `BoxTracker` with `semantics.tracking.window_frames = W` hands out as
  `avg_score` (a test checks it).
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import Sequence

import numpy as np

from slam.labelled_frames import read_boxes_json
from slam.types import Detections, TrackedBoxes


def ground_truth_detections(
    boxes_json: str | Path, class_names: Sequence[str], min_side_px: float = 0.0
) -> list[Detections]:
    """One Detections (scores 1) per frame entry of `boxes_json`, in file order: the boxes whose
    class is in `class_names` (class ids index it) and whose width and height (continuous px,
    [x_min, x_max + 1)) are both at least `min_side_px`. Bad files are InputErrors."""
    _, entries = read_boxes_json(Path(boxes_json))
    index = {c: i for i, c in enumerate(class_names)}
    out = []
    for stamp_s, boxes in entries:
        kept = [(index[name], b) for name, b, _ in boxes if name in index
                and b[2] - b[0] >= min_side_px and b[3] - b[1] >= min_side_px]  # fmt: skip
        out.append(Detections(
            np.array([b for _, b in kept], np.float32).reshape(-1, 4), np.ones(len(kept), np.float32),
            np.array([c for c, _ in kept], np.int64), float(stamp_s),
        ))  # fmt: skip
    return out


def moving_average_detections(frames: Sequence[TrackedBoxes], window_frames: int) -> list[Detections]:
    """Every frame's tracked boxes scored by the mean of their track's update-rule scores
    (`TrackedBox.score`) over its last `window_frames` frames (fewer while the track is younger).
    `frames` are the tracker's outputs of consecutive frames of one run (track ids never reused);
    window 1 gives the update-rule scores themselves."""
    if window_frames < 1:
        raise ValueError(f"window_frames must be at least 1, got {window_frames}")
    history: dict[int, deque] = {}
    out = []
    for tracked in frames:
        alive = {}
        scores = []
        for b in tracked.boxes:
            h = history.get(b.track_id)
            if h is None:
                h = deque(maxlen=window_frames)
            h.append(float(b.score))
            alive[b.track_id] = h
            scores.append(float(np.mean(h)))
        history = alive  # a track missing from a frame has ended
        if not tracked.boxes:
            out.append(Detections.empty(tracked.stamp_s))
            continue
        out.append(Detections(
            np.array([b.box_xyxy for b in tracked.boxes], np.float32).reshape(-1, 4), np.array(scores, np.float32),
            np.array([b.class_id for b in tracked.boxes], np.int64), float(tracked.stamp_s),
        ))  # fmt: skip
    return out
