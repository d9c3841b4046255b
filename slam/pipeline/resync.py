"""Depth re-paired with its colour while a desync lasts (`input_checks.desync_resync`).

A frame's own lag (slam/input_checks.py, `FrameCheck.depth_lag_frames`) is the lag l at which
depth lines up with its colour: l > 0 says the depth delivered with frame t - l is the one taken
with colour t (the depth stream runs l frames ahead, what `slam perturb --fault desync:l`
writes). That depth has already arrived, so the frame is given it, and its keypoints lifted with
it again: the keyframes and the semantic points made during a desync stand on depth of their own
instant, and that depth is trusted again (odometry's 3D residuals, dense alignment: on the
default synthetic walk with desync:2@120-180, ATE 1.48 cm with the frames' depth doubted, 1.34 cm
re-paired but doubted, 1.08 cm re-paired and trusted; clean 0.48 cm). A lag l < 0 (depth behind
colour) would need depth not yet delivered: that frame keeps its depth, doubted
(`FrameCheck.depth_trusted`). `DepthResync` keeps the depth images of the last few frames as
delivered (references, no copies) and lists the frames it re-paired (report.json
"depth_resync").

A lag carried over frames without depth-edge evidence of their own (`FrameCheck.depth_lag_scored`
False: a view of walls) can outlast the delay: on the seed-1 house with `desync:3@120-180` the
frames 152-201 faced walls, and the episode's lag gave frames 181-201 depth 3 frames old (ATE
6.14 cm). Such a frame is paired by geometry instead (`input_checks.desync_geometry`): the
odometry's motion prior carries the last tracked frame's depth into the frame
(`VisualOdometry.prior_depth_agreement`), and the frame keeps its own depth when that repeats the
last frame's depth by `desync_geometry_margin` more than the lagged depth does (there: from frame
183 on, 0.997 against 0.36-0.76; while the delay lasts, 0.23-0.92 against 0.98-1.0). Kept so, its
depth is trusted and the frame is listed in "kept_by_geometry".
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from frontend.features import FeatureExtractor, lift_to_3d
from slam.pipeline.reading import ReadFrame


class DepthResync:
    """The depth delivered with each of the last `max_lag_frames` frames, and the re-pairing."""

    def __init__(self, max_lag_frames: int, enabled: bool = True, geometry_margin: float | None = None) -> None:
        """`geometry_margin`: pair frames whose lag is carried by geometry (module docstring;
        None: off)."""
        self.enabled = enabled
        self._depth_by_index: OrderedDict[int, np.ndarray] = OrderedDict()
        self._max_lag = int(max_lag_frames)
        self._margin = geometry_margin
        self.resynced_frames: list[int] = []  # indices of the frames given an earlier frame's depth
        self.kept_by_geometry: list[int] = []  # frames with a carried lag that kept their own depth

    def delivered(self, index: int) -> np.ndarray | None:
        """The depth delivered with frame `index` while it is among the kept ones, else None."""
        return self._depth_by_index.get(int(index))

    def kept_since(self, index: int) -> bool:
        """Whether a frame from `index` on kept its own depth by geometry: there a carried lag's
        end was placed (slam/pipeline/doubt.py need not withdraw anything)."""
        return bool(self.kept_by_geometry) and self.kept_by_geometry[-1] >= index

    def apply(
        self, item: ReadFrame, lag_frames: int, extractor: FeatureExtractor,
        agreement: Callable[[np.ndarray], float] | None = None,
    ) -> tuple[ReadFrame, bool]:
        """`item` with the depth delivered `lag_frames` frames before it (its own lag, > 0) and its
        keypoints lifted with that depth; unchanged when the lag is not positive, resync is off,
        or that frame's depth is not kept (not read, or a frame dropped in between). With
        `agreement` (a carried lag: the odometry's `prior_depth_agreement`) the frame keeps its
        own depth when geometry says so (module docstring). Second: whether the frame's depth is
        now known to be of its colour's instant (re-paired, or kept by geometry)."""
        frame = item.frame
        self._depth_by_index[int(frame.index)] = frame.depth_m
        while len(self._depth_by_index) > self._max_lag + 1:
            self._depth_by_index.popitem(last=False)
        depth_m = self._depth_by_index.get(int(frame.index) - int(lag_frames)) if lag_frames > 0 else None
        if not self.enabled or depth_m is None or depth_m.shape != frame.depth_m.shape:
            return item, False
        if agreement is not None and self._margin is not None:
            own, lagged = agreement(frame.depth_m), agreement(depth_m)
            if own >= lagged + self._margin:  # (NaN: no comparison, the lag stands)
                self.kept_by_geometry.append(int(frame.index))
                return item, True
        f = item.features
        pts, ok = lift_to_3d(f.keypoints_px, depth_m, extractor.camera, extractor.config, extractor.colour)
        self.resynced_frames.append(int(frame.index))
        return replace(item, frame=replace(frame, depth_m=depth_m), features=replace(f, points_cam_m=pts, has_depth=ok)), True
