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
| `desync` | depth edges line up with the colour of another frame (lag within `desync_max_lag_frames`) better than with their own, over a window of recent frames | no |

Everything is measured on a subsample (every `stride_px`-th pixel of every `stride_px`-th row
and column; the 1-px differences along every `stride_px`-th full row and column), so a 640x480
frame costs under a millisecond (about 0.3 ms; the desync test adds about 0.4 ms). The running medians (frame rate, valid depth fraction,
1-px differences) are over a window of recent healthy frames only, so a fault that lasts does not
become the new normal; relative tests (`stamp_gap`, `depth_holes`, `blur`) wait for
`min_history_frames` healthy frames, so a fault present from the first frame is not seen by
them. A median that has flagged `relearn_after_frames` frames in a row starts again (a lasting
change of scene). Colour checks (noise, blur) are skipped on black or saturated frames.

A reordered pair of frames shows as a `stamp_gap` (the later frame first) then an
`out_of_order_stamp` (skipped).

Colour-depth desynchronisation (`slam perturb --fault desync:N`) is a relative test, a frame
against its neighbours (an absolute "colour step at depth edges" score varies with the view more
than a delay changes it). The last K = `desync_max_lag_frames` frames' depth edges (jumps between
neighbouring subsampled pixels over `desync_depth_step_m` and `desync_depth_step_fraction` of the
nearer depth, along rows and along columns) and colour steps (1-px steps of the grey subsample
over their frame mean) are kept. For the newest frame t, lag l >= 0 pairs the depth of frame t-l
with the colour of t (depth from l frames later than its colour, what `desync:l` writes), l < 0
the depth of t with the colour of t-|l|; score = mean normalised colour step across the depth
edges, same direction (1: no alignment). A frame with too few edges, or whose lags all score
within `desync_min_spread` of each other (a still camera), is no evidence. Any other frame votes
for its best lag if that is not 0 and scores `desync_lag_ratio` x lag 0, else for 0; it is
flagged `desync` when the median vote of the last `desync_window_frames` such frames is non-zero
and within 1 of its own best lag (so a delay is reported about half a window after it starts);
report.json adds `lag_frames`, the median estimate (> 0: depth from later frames than its
colour). All this is judged only while depth looks registered to colour: the median over the
last `desync_registration_frames` informative frames of best score / median score over the lags
is at least `desync_min_peak` (one sharp peak).

Measured (K = 5): on the default synthetic walk the lag-0 score is 2.0-4.1 (10th-90th
percentile), the best lag is 0 on 99 % of the frames and the registration median stays at
1.9-3.2; with `desync:3@120-180` the best lag is +3 on every scored frame of the fault, at 2.3 x
the lag-0 score (median), and 49 of its 60 frames are flagged (lag +3; lags 1, 2 and 5 are found
the same way, 6 only in part, as 4). 7-Scenes depth is not registered to colour: lag-0 scores
0.9-1.9, the best lag wanders (0 on 9 % of the frames), the registration median stays at
1.2-1.4 over 1000 frames, so the test is never judged there: no false alarm, and a desync on
7-Scenes is not reported (a known gap). The sharp peak does not depend on the lag, so a desync
present from the first frame is found too (`desync:3` on the whole walk: from frame 19, 305 of
360 frames). A delay longer than K frames, or one while the camera barely moves, is not seen;
its effect shows in the odometry instead. Nor are the frames of a delay before the view shows
depth edges: on the seed-1 house `desync:2@180-240` faces a wall for its first 20 frames. When a
delay's start or end is first seen after frames without evidence of their own (a changed own lag
within `desync_unseen_change_frames` informative frames of them), the frame says where those frames began
(`FrameCheck.lag_unseen_from`), and the keyframes made since lose their dense edges
(slam/pipeline/doubt.py).

Each frame's own lag (`FrameCheck.depth_lag_frames`, `depth_trusted`), judged only while depth
looks registered: its vote; else its best lag when that is the window's median vote or the last
informative frame's own lag (a delay's frames often miss the vote's margin over lag 0); with no
evidence of its own (too few edges, a still camera), the window's median vote, else, for a
window's length, the last informative frame's own lag if the one before it had one too (a delay
that starts where the view has few depth edges; one stray vote is not carried). Once a frame is
flagged, the lag of that episode lasts, whatever the frames without evidence or short of the
vote's margin say, until a frame's lag 0 scores `desync_lag_ratio` x the episode's lag or two
informative frames in a row have their best at lag 0: a delay is corrected as a whole or not at
all (a part-corrected one mixes keyframes on two depths, worse than none). A frame whose lag is
not 0 has its depth doubted; one whose lag is positive is given the depth delivered that many frames earlier by
the pipeline (slam/pipeline/resync.py).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import cv2
import numpy as np

from slam.config import InputChecksConfig
from slam.types import RGBDFrame

SKIP_ISSUES = ("duplicate_stamp", "out_of_order_stamp")
DEPTH_DOUBT_ISSUES = ("desync", "noise")  # the frame's depth may not be where its colour is


@dataclass(frozen=True)
class FrameCheck:
    skip: bool  # the pipeline must not process this frame (duplicate / out-of-order stamp)
    issues: tuple[str, ...]  # e.g. ("black",), ("no_depth",), ("duplicate_stamp",)
    # whether the frame's depth may enter the odometry's 3D residuals and the dense alignment:
    # not when flagged with a DEPTH_DOUBT_ISSUES issue, nor when this frame's own lag (module
    # docstring) is not 0 while depth looks registered to colour (a desync is flagged only once
    # the window agrees; its first frames already vote; unregistered depth, 7-Scenes', votes at random)
    depth_trusted: bool = True
    # that own lag where positive: the depth delivered this many frames earlier lines up with
    # this colour (slam/pipeline/resync.py), else 0
    depth_lag_frames: int = 0
    # whether that lag is the frame's own finding (its depth edges scored), not carried over
    # frames without evidence of their own (a view of walls: too few depth edges)
    depth_lag_scored: bool = True
    # set on the frame whose edges first show a delay, or its end, after frames without evidence
    # (a view of walls): it may have begun or ended at any frame from this index on, unseen, and the
    # depth of the keyframes made since is withdrawn from the dense edges (slam/pipeline/doubt.py);
    # else None
    lag_unseen_from: int | None = None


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
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)  # full resolution: SIMD, cheaper than a strided copy
    return _measure_grey(grey, depth_m, config)


def _measure_grey(grey: np.ndarray, depth_m: np.ndarray, config: InputChecksConfig) -> FrameMeasures:
    s = config.stride_px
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


@dataclass
class EdgeFrame:
    """One frame's subsampled depth edges and colour steps (flattened float32, (h-1) x (w-1) cells):
    None where that half of the frame is unusable (black, saturated, noisy colour; no depth)."""

    edges_x: np.ndarray | None  # 1 where depth jumps to the right-hand neighbour
    edges_y: np.ndarray | None  # 1 where depth jumps to the lower neighbour
    edge_count: int
    steps_x: np.ndarray | None  # |grey step| to the right-hand neighbour / its frame mean
    steps_y: np.ndarray | None  # |grey step| to the lower neighbour / its frame mean

    def usable(self, colour: bool, depth: bool) -> EdgeFrame:
        """This frame with the half that is not usable dropped (as `edge_frame` without it)."""
        if colour and depth:
            return self
        ex, ey, n = (self.edges_x, self.edges_y, self.edge_count) if depth else (None, None, 0)
        sx, sy = (self.steps_x, self.steps_y) if colour else (None, None)
        return EdgeFrame(ex, ey, n, sx, sy)


@dataclass(frozen=True)
class FrameEvidence:
    """What the checks read from one frame alone: its measures and its edges, both halves (the
    check drops a half it judges unusable). A function of the frame's images only, so it is
    computed where the frame is read (slam/pipeline/reading.py: in the read-ahead thread, off the
    frame's path), from the grey image the ORB extraction also uses."""

    measures: FrameMeasures
    edges: EdgeFrame


def frame_evidence(grey: np.ndarray, depth_m: np.ndarray, config: InputChecksConfig) -> FrameEvidence:
    """The evidence of a frame from its grey image and its depth (m)."""
    s = config.stride_px
    return FrameEvidence(_measure_grey(grey, depth_m, config), edge_frame(grey[::s, ::s], depth_m[::s, ::s], config))


def edge_frame(grey_grid: np.ndarray | None, depth_grid: np.ndarray | None, config: InputChecksConfig) -> EdgeFrame:
    """Depth edges and normalised colour steps of a subsampled frame (either may be None)."""
    ex = ey = sx = sy = None
    n = 0
    if depth_grid is not None:
        d = np.ascontiguousarray(depth_grid, dtype=np.float32)
        a, right, down = d[:-1, :-1], d[:-1, 1:], d[1:, :-1]
        frac, step = config.desync_depth_step_fraction, config.desync_depth_step_m
        ok = a > 0
        jx = cv2.absdiff(a, right) > np.maximum(step, frac * np.minimum(a, right))
        jy = cv2.absdiff(a, down) > np.maximum(step, frac * np.minimum(a, down))
        mx, my = jx & ok & (right > 0), jy & ok & (down > 0)
        n = int(np.count_nonzero(mx)) + int(np.count_nonzero(my))
        ex, ey = mx.astype(np.float32).ravel(), my.astype(np.float32).ravel()
    if grey_grid is not None:
        g = grey_grid.astype(np.float32)
        a = g[:-1, :-1]
        gx, gy = cv2.absdiff(a, g[:-1, 1:]), cv2.absdiff(a, g[1:, :-1])
        sx = (gx / (float(gx.mean()) + 1e-3)).ravel()
        sy = (gy / (float(gy.mean()) + 1e-3)).ravel()
    return EdgeFrame(ex, ey, n, sx, sy)


def edge_alignment(depth: EdgeFrame, colour: EdgeFrame, min_edges: int) -> float:
    """Mean normalised colour step across the depth edges of `depth`, same direction (1: no
    alignment, > 1: depth edges on colour edges); nan without enough edges or either half."""
    if depth.edges_x is None or colour.steps_x is None or depth.edge_count < max(min_edges, 1):
        return float("nan")
    return (float(np.dot(depth.edges_x, colour.steps_x)) + float(np.dot(depth.edges_y, colour.steps_y))) / depth.edge_count


@dataclass
class _Desync:
    """The lag test's state: recent frames' edges, recent votes and peak ratios, estimates."""

    frames: deque
    votes: deque
    peaks: deque
    estimates: list[int] = field(default_factory=list)  # window median lag of every flagged frame
    own_lags: deque = field(default_factory=lambda: deque([0, 0], maxlen=2))  # of the last two informative frames
    since_informative: int = 0  # frames since the last one
    episode_lag: int = 0  # the lag of the desync being flagged, kept until lag 0 beats it (0: none)
    unseen_from: int | None = None  # the first of the frames without evidence up to the newest (None: it had evidence)
    unseen_lag: int = 0  # the lag those frames were given
    after_unseen: tuple[int, int, int] | None = None  # (unseen_from, unseen_lag, informative frames since) after such frames
    zero_best_run: int = 0  # informative frames in a row whose best lag is 0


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
        k = c.desync_max_lag_frames
        self._desync = _Desync(deque(maxlen=k + 1), deque(maxlen=c.desync_window_frames), deque(maxlen=c.desync_registration_frames))
        self.last_lag_scores: dict[int, float] | None = None  # lag, frames -> edge alignment score of the newest frame
        self.last_lag_vote = 0  # the newest frame's desync vote: its best lag, 0 = in sync or no evidence
        self.last_depth_lag = 0  # the newest frame's own lag (module docstring; 0 unless depth looks registered), frames

    def check(self, frame: RGBDFrame, evidence: FrameEvidence | None = None) -> FrameCheck:
        """The verdict on the next frame of the stream (call once per decoded frame, in order);
        its `frame_evidence`, measured here unless given."""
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

        if evidence is None:
            evidence = frame_evidence(cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY), frame.depth_m, cfg)
        m = evidence.measures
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
        colour_ok = not colour_bad and "noise" not in issues
        depth_ok = "no_depth" not in issues
        if self._desync_lag(evidence.edges.usable(colour_ok, depth_ok)) is not None:
            issues.append("desync")
        trusted = not self.lag_doubts_depth and not any(i in DEPTH_DOUBT_ISSUES for i in issues)
        lag = max(self.last_depth_lag, 0)
        scored = self.last_lag_scores is not None
        unseen_from = self._lag_change_unseen(int(frame.index)) if cfg.desync_doubt_unseen else None
        return self._note(frame.index, tuple(issues), skip=False, depth_trusted=trusted, depth_lag_frames=lag,
                          depth_lag_scored=scored, lag_unseen_from=unseen_from)

    def _lag_change_unseen(self, index: int) -> int | None:
        """Where a delay may have begun or ended unseen (`FrameCheck.lag_unseen_from`): the first
        of the frames without evidence before the newest informative frame, when that frame's own
        lag, or one of the next `desync_unseen_change_frames` informative frames', differs from the lag
        those frames were given (a positive one on either side: only that re-pairs depth)."""
        st = self._desync
        if st.since_informative > 0:  # no evidence of its own
            if st.unseen_from is None:
                st.unseen_from, st.unseen_lag = index, self.last_depth_lag
            return None
        if st.unseen_from is not None:
            st.after_unseen, st.unseen_from = (st.unseen_from, st.unseen_lag, 0), None
        if st.after_unseen is None:
            return None
        since, lag, n = st.after_unseen
        own = self.last_depth_lag
        st.after_unseen = (since, lag, n + 1) if n + 1 < self.config.desync_unseen_change_frames else None
        if own != lag and max(own, lag) > 0:
            st.after_unseen = None
            return since
        return None

    def _desync_lag(self, newest: EdgeFrame) -> int | None:
        """The lag (frames, > 0: depth from later frames than its colour) when the newest frame is
        flagged `desync`, else None (see the module docstring)."""
        cfg, st = self.config, self._desync
        st.frames.append(newest)
        self.last_lag_scores = None
        self.last_lag_vote = 0
        # no evidence of its own (the early returns below): the lag the window agrees on lasts, else,
        # for a window's length, the last informative frame's when the one before it was not 0
        # either (a desync that starts where the view has few depth edges is voted for only by
        # the frames around it; one frame's stray vote is not carried)
        st.since_informative += 1
        recent = st.own_lags[-1] if st.since_informative <= cfg.desync_window_frames else 0
        carried = self._lasting_lag(self._registered()) or (recent if st.own_lags[0] != 0 else 0)
        self.last_depth_lag = st.episode_lag or carried
        k = cfg.desync_max_lag_frames
        if len(st.frames) <= k:
            return None
        frames = list(st.frames)  # oldest .. newest; frames[-1 - l] is frame t-l
        lags = range(-k, k + 1)
        scores = np.array([
            edge_alignment(frames[-1 - l], newest, cfg.desync_min_edge_px) if l >= 0
            else edge_alignment(newest, frames[-1 + l], cfg.desync_min_edge_px)
            for l in lags
        ])  # fmt: skip
        if not np.isfinite(scores).all():
            return None
        self.last_lag_scores = dict(zip(lags, scores.tolist()))
        best_score = float(scores.max())
        if best_score < cfg.desync_min_spread * max(float(scores.min()), 1e-6):
            return None  # all lags alike: the camera barely moved, no evidence either way
        best = int(np.argmax(scores)) - k
        st.peaks.append(best_score / max(float(np.median(scores)), 1e-6))
        vote = best if best != 0 and best_score >= cfg.desync_lag_ratio * float(scores[k]) else 0
        st.votes.append(vote)
        self.last_lag_vote = vote
        # depth not registered to colour (or too few sharp frames yet): no judgement, and a vote doubts nothing
        registered = self._registered()
        window = self._lasting_lag(registered)
        # the frame's own lag: its vote, or its best lag when that is the window's or the last
        # informative frame's lag (a delay's frames often miss the vote's margin over lag 0)
        own = vote if vote != 0 else (best if best != 0 and best in (window, recent) else 0)
        st.zero_best_run = st.zero_best_run + 1 if best == 0 else 0
        st.episode_lag = self._episode_lag(scores, vote, window) if registered else 0
        if st.episode_lag != 0 and own in (0, st.episode_lag):
            own = st.episode_lag
        self.last_depth_lag = own if registered else 0
        st.own_lags.append(self.last_depth_lag)
        st.since_informative = 0
        if vote == 0 or window == 0 or abs(window - vote) > 1:
            return None
        st.estimates.append(window)
        return window

    def _episode_lag(self, scores: np.ndarray, vote: int, window: int) -> int:
        """The lag of the desync episode after an informative frame: a flagged frame (its vote
        within 1 of the window's median vote) starts or moves it to the window's lag; it ends at a
        frame whose lag 0 scores at least `desync_lag_ratio` x the episode's lag, or at the second
        informative frame in a row whose best lag is 0. In between it lasts, so that the frames of
        one delay that miss the vote's margin, or have no evidence, are judged alike and the whole
        delay is corrected, not a part of it."""
        cfg, lag = self.config, self._desync.episode_lag
        k = cfg.desync_max_lag_frames
        if vote != 0 and window != 0 and abs(window - vote) <= 1:
            return window
        if lag != 0 and (self._desync.zero_best_run >= 2 or float(scores[k]) >= cfg.desync_lag_ratio * float(scores[k + lag])):
            return 0
        return lag

    def _registered(self) -> bool:
        """Depth looks registered to colour: the median sharpness of the recent informative frames'
        alignment peaks is at least `desync_min_peak` (over enough of them)."""
        cfg, peaks = self.config, self._desync.peaks
        return len(peaks) >= min(cfg.desync_window_frames, peaks.maxlen) and float(np.median(peaks)) >= cfg.desync_min_peak

    @property
    def lag_doubts_depth(self) -> bool:
        """The newest frame's own lag is not 0 (judged only while depth looks registered to colour)."""
        return self.last_depth_lag != 0

    def _lasting_lag(self, registered: bool) -> int:
        """The median vote of the recent informative frames while depth looks `registered`, else 0."""
        votes = self._desync.votes
        if len(votes) < self.config.desync_window_frames or not registered:
            return 0
        return sorted(votes)[len(votes) // 2]

    def _note(
        self, index: int, issues: tuple[str, ...], skip: bool, depth_trusted: bool = True, depth_lag_frames: int = 0,
        depth_lag_scored: bool = True, lag_unseen_from: int | None = None,
    ) -> FrameCheck:
        for issue in issues:
            self._met.setdefault(issue, _Ranges()).add(int(index))
        return FrameCheck(skip, issues, depth_trusted, depth_lag_frames, depth_lag_scored, lag_unseen_from)

    def report(self) -> dict:
        """report.json's "input_checks": {issue: {"frames", "ranges", "description"}} for each issue met."""
        out = {
            issue: {"frames": r.count, "ranges": [list(x) for x in r.ranges], "description": self.describe(issue)}
            for issue, r in self._met.items()
        }
        if "desync" in out:
            out["desync"]["lag_frames"] = self.desync_lag_frames()
        return out

    def desync_peak_ratio(self) -> float | None:
        """Median over recent informative frames of best lag score / median lag score (the
        registration gate, `desync_min_peak`), ratio; None before any informative frame."""
        peaks = self._desync.peaks
        return float(np.median(peaks)) if peaks else None

    def desync_lag_frames(self) -> int | None:
        """Median estimated colour-depth lag over the flagged frames (> 0: depth from later frames
        than its colour, as `slam perturb --fault desync:N` writes it), frames; None if none flagged."""
        est = sorted(self._desync.estimates)
        return int(est[len(est) // 2]) if est else None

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
            "desync": self._describe_desync(),
        }.get(issue, issue)  # fmt: skip

    def _describe_desync(self) -> str:
        c, lag = self.config, self.desync_lag_frames()
        when = "unknown" if lag is None else f"{abs(lag)} frames {'later' if lag > 0 else 'earlier'}"
        return (f"depth edges line up with the colour of another frame (at least {c.desync_lag_ratio:g} x their own, "
                f"median of {c.desync_window_frames} frames): depth from about {when} than its colour")
