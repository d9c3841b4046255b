"""Per-frame input checks: what is wrong with the frames a source delivers (stamps, colour, depth).

`InputMonitor.check(frame)` is called once per decoded frame, in stream order, and says whether
the pipeline must skip the frame (`FrameCheck.skip`: a duplicate or out-of-order stamp) and which
issues it has; `report()` is report.json's "input_checks" section: per issue met, the frame count,
the ranges of frame indices and a one-line description with the threshold.

Issues (thresholds in the `input_checks` config section, `InputChecksConfig`):

| issue | test | skip |
|---|---|---|
| `duplicate_stamp` | stamp within `stamp_tolerance_s` of the last processed frame's | yes |
| `out_of_order_stamp` | stamp earlier than the last processed frame's | yes |
| `stamp_gap` | dt > `gap_factor` x the median dt of recent frames (frames are missing) | no |
| `black` | mean grey below `black_max_grey` | no |
| `saturated` | more than `saturated_fraction` of the pixels at or above `saturated_min_grey` | no |
| `no_depth` | valid depth fraction below `no_depth_max_fraction` | no |
| `depth_holes` | valid depth fraction below `depth_holes_ratio` x the median of recent healthy frames | no |
| `noise` | more than `noise_max_fraction` of the pixels pure black/white and unlike their neighbours | no |
| `blur` | mean 1-px grey difference along the rows, or along the columns, below `blur_ratio` x its recent healthy median | no |

Everything is measured on a subsample (every `stride_px`-th pixel of every `stride_px`-th row
and column; the 1-px differences along every `stride_px`-th full row and column), so a 640x480
frame costs well under a millisecond. The running medians (frame rate, valid depth fraction,
1-px differences) are over a window of recent healthy frames only, so a fault that lasts does not
become the new normal; relative tests (`stamp_gap`, `depth_holes`, `blur`) wait for
`min_history_frames` healthy frames, so a fault present from the first frame is not seen by
them. A median that has flagged `relearn_after_frames` frames in a row starts again (a lasting
change of scene). Colour checks (noise, blur) are skipped on black or saturated frames.

A reordered pair of frames shows as a `stamp_gap` (the later frame first) then an
`out_of_order_stamp` (skipped). Colour-depth desynchronisation (`slam perturb --fault desync`)
is not detected. Tried: the colour step at depth edges over the colour step elsewhere (2.5-3.5
on registered synthetic frames, where object boundaries are colour edges); 3 frames of delay
bring it to ~0.35 of its running median, but clean frames dip to 0.37 (views with few depth
edges), and on 7-Scenes, whose depth is not registered to colour, it is ~1 with or without delay.
Its effect shows in the odometry instead.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import cv2
import numpy as np

from slam.config import InputChecksConfig
from slam.types import RGBDFrame

SKIP_ISSUES = ("duplicate_stamp", "out_of_order_stamp")


@dataclass(frozen=True)
class FrameCheck:
    skip: bool  # the pipeline must not process this frame (duplicate / out-of-order stamp)
    issues: tuple[str, ...]  # e.g. ("black",), ("no_depth",), ("duplicate_stamp",)


@dataclass(frozen=True)
class FrameMeasures:
    """The cheap per-frame numbers the checks compare (all on the subsample)."""

    mean_grey: float  # grey levels, 0..255
    saturated_fraction: float  # fraction of pixels at or above the saturation grey
    valid_depth_fraction: float  # fraction of pixels with depth > 0
    isolated_extreme_fraction: float  # fraction of pure black/white pixels unlike their neighbours
    step_rows_grey: float  # mean |1-px horizontal grey difference| on the sampled rows, grey levels
    step_cols_grey: float  # mean |1-px vertical grey difference| on the sampled columns, grey levels


def measure(rgb: np.ndarray, depth_m: np.ndarray, config: InputChecksConfig) -> FrameMeasures:
    """The numbers the checks use, from every `stride_px`-th row/column of the frame."""
    s = config.stride_px
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)  # full resolution: SIMD, cheaper than a strided copy
    h, w = grey.shape
    grid = grey[::s, ::s]
    mean_grey = float(grid.mean())
    saturated = float(np.count_nonzero(grid >= config.saturated_min_grey)) / grid.size
    d = depth_m[::s, ::s]
    valid = float(np.count_nonzero(d > 0)) / max(d.size, 1)
    # salt-and-pepper: a pixel pure black or white (grey 0 or 255) whose right and lower
    # neighbours (full resolution) differ from it by more than noise_neighbour_grey
    c = grey[: h - 1 : s, : w - 1 : s]
    extreme = (c == 0) | (c == 255)
    isolated_fraction = 0.0
    if extreme.any():
        ey, ex = np.nonzero(extreme)
        y, x = ey * s, ex * s
        g = grey[y, x].astype(np.int16)
        far = config.noise_neighbour_grey
        isolated = (np.abs(g - grey[y, x + 1]) > far) & (np.abs(g - grey[y + 1, x]) > far)
        isolated_fraction = float(np.count_nonzero(isolated)) / c.size
    rows = grey[::s]  # every s-th row, full length: horizontal 1-px differences
    cols = np.ascontiguousarray(grey[:, ::s])  # every s-th column: vertical 1-px differences
    step_rows = cv2.norm(rows[:, 1:], rows[:, :-1], cv2.NORM_L1) / max(rows[:, 1:].size, 1)
    step_cols = cv2.norm(cols[1:], cols[:-1], cv2.NORM_L1) / max(cols[1:].size, 1)
    return FrameMeasures(mean_grey, saturated, valid, isolated_fraction, float(step_rows), float(step_cols))


class _Ranges:
    """Frame indices of one issue, kept as a count and [first, last] runs."""

    def __init__(self) -> None:
        self.count = 0
        self.ranges: list[list[int]] = []

    def add(self, index: int) -> None:
        self.count += 1
        if self.ranges and index == self.ranges[-1][1] + 1:
            self.ranges[-1][1] = index
        elif self.ranges and self.ranges[-1][0] <= index <= self.ranges[-1][1]:
            pass
        else:
            self.ranges.append([index, index])


class _Baseline:
    """Running median of one measure over recent healthy frames. `low(x)` says whether x is
    under `ratio` x that median; after `relearn_after` low frames in a row the baseline starts
    again from the current frames (a lasting change of scene is the new normal, not a fault)."""

    def __init__(self, window: int, min_history: int, ratio: float, relearn_after: int) -> None:
        self.values: deque[float] = deque(maxlen=window)
        self.min_history, self.ratio, self.relearn_after = min_history, ratio, relearn_after
        self.low_run = 0

    def low(self, x: float) -> bool:
        if len(self.values) >= self.min_history and x < self.ratio * float(np.median(self.values)):
            self.low_run += 1
            if self.relearn_after and self.low_run >= self.relearn_after:
                self.values.clear()
                self.low_run = 0
            return True
        self.low_run = 0
        return False

    def add(self, x: float) -> None:
        self.values.append(x)


class InputMonitor:
    """Checks every frame of a stream against fixed thresholds and running medians of recent
    healthy frames; `report()` lists the issues met."""

    def __init__(self, config: InputChecksConfig) -> None:
        self.config = config
        c = config
        self._last_stamp_s: float | None = None
        # a gap is a dt over gap_factor x the median dt; as a baseline that is "1/dt under 1/gap_factor x"
        self._rate = _Baseline(c.history_frames, c.min_history_frames, 1.0 / c.gap_factor, c.relearn_after_frames)
        self._valid = _Baseline(c.history_frames, c.min_history_frames, c.depth_holes_ratio, c.relearn_after_frames)
        self._step_rows = _Baseline(c.history_frames, c.min_history_frames, c.blur_ratio, c.relearn_after_frames)
        self._step_cols = _Baseline(c.history_frames, c.min_history_frames, c.blur_ratio, c.relearn_after_frames)
        self._met: dict[str, _Ranges] = {}
        self.frames_checked = 0
        self.last_measures: FrameMeasures | None = None

    def check(self, frame: RGBDFrame) -> FrameCheck:
        """The verdict on the next frame of the stream (call once per decoded frame, in order)."""
        cfg = self.config
        self.frames_checked += 1
        if not cfg.enabled:
            return FrameCheck(False, ())
        issues: list[str] = []
        stamp = float(frame.stamp_s)
        last = self._last_stamp_s
        if last is not None:
            dt = stamp - last
            if abs(dt) <= cfg.stamp_tolerance_s:
                return self._note(frame.index, ("duplicate_stamp",), skip=True)
            if dt < 0:
                return self._note(frame.index, ("out_of_order_stamp",), skip=True)
            if self._rate.low(1.0 / dt):
                issues.append("stamp_gap")
            else:
                self._rate.add(1.0 / dt)
        self._last_stamp_s = stamp

        m = measure(frame.rgb, frame.depth_m, cfg)
        self.last_measures = m
        colour_bad = False
        if m.mean_grey < cfg.black_max_grey:
            issues.append("black")
            colour_bad = True
        elif m.saturated_fraction > cfg.saturated_fraction:
            issues.append("saturated")
            colour_bad = True
        if m.valid_depth_fraction < cfg.no_depth_max_fraction:
            issues.append("no_depth")
        elif self._valid.low(m.valid_depth_fraction):
            issues.append("depth_holes")
        else:
            self._valid.add(m.valid_depth_fraction)
        if not colour_bad:
            if m.isolated_extreme_fraction > cfg.noise_max_fraction:
                issues.append("noise")
            else:
                low_rows, low_cols = self._step_rows.low(m.step_rows_grey), self._step_cols.low(m.step_cols_grey)
                if low_rows or low_cols:
                    issues.append("blur")
                else:
                    self._step_rows.add(m.step_rows_grey)
                    self._step_cols.add(m.step_cols_grey)
        return self._note(frame.index, tuple(issues), skip=False)

    def _note(self, index: int, issues: tuple[str, ...], skip: bool) -> FrameCheck:
        for issue in issues:
            self._met.setdefault(issue, _Ranges()).add(int(index))
        return FrameCheck(skip, issues)

    def report(self) -> dict:
        """report.json's "input_checks": {issue: {"frames", "ranges", "description"}} for each issue met."""
        return {
            issue: {"frames": r.count, "ranges": [list(x) for x in r.ranges], "description": self.describe(issue)}
            for issue, r in self._met.items()
        }

    def describe(self, issue: str) -> str:
        c = self.config
        return {
            "duplicate_stamp": f"same stamp (within {c.stamp_tolerance_s:g} s) as the previous frame: skipped",
            "out_of_order_stamp": "stamp earlier than the previous frame's: skipped",
            "stamp_gap": f"time since the previous frame over {c.gap_factor:g} x the median frame interval: frames missing",
            "black": f"colour mean grey below {c.black_max_grey:g} grey levels",
            "saturated": f"over {100 * c.saturated_fraction:g} % of colour pixels at or above {c.saturated_min_grey:g} grey levels",
            "no_depth": f"valid depth on under {100 * c.no_depth_max_fraction:g} % of pixels",
            "depth_holes": f"valid depth fraction under {c.depth_holes_ratio:g} x the median of the last {c.history_frames} healthy frames",
            "noise": f"over {100 * c.noise_max_fraction:g} % of colour pixels isolated pure black or white (salt-and-pepper)",
            "blur": f"mean 1-px grey difference (rows or columns) under {c.blur_ratio:g} x the median of the last "
                    f"{c.history_frames} healthy frames",
        }.get(issue, issue)  # fmt: skip
