"""Frames as the frame loops (`slam run`'s and `slam localize`'s) read them: each with its ORB
features, extracted where the frame is read. Inside the read-ahead (slam/sources/prefetch.py)
that is the reader thread, beside the processing of the frame before (ORB and the depth lifting
release the GIL): the extraction is off the frame's path, on the second core."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Iterator

from frontend.features import FeatureExtractor, FrameFeatures
from slam.pipeline.clock import StageClock
from slam.sources.prefetch import Prefetched
from slam.types import RGBDFrame


@dataclass(frozen=True)
class ReadFrame:
    """A frame as the frame loop reads it: with its ORB features, extracted where it was read."""

    frame: RGBDFrame
    features: FrameFeatures
    features_s: float  # the extraction's wall time, s


def with_features(frames: Iterator[RGBDFrame], extractor: FeatureExtractor) -> Iterator[ReadFrame]:
    """Each frame with its features (module docstring); they are the same wherever they are
    extracted: the extractor keeps no state between frames."""
    for frame in frames:
        t0 = time.perf_counter()
        features = extractor.extract(frame.rgb, frame.depth_m)
        yield ReadFrame(frame, features, time.perf_counter() - t0)


def read_next(frames: Iterator[ReadFrame], clock: StageClock) -> ReadFrame | None:
    """The next frame of `with_features(...)` (read ahead or not), None at the end. "decode"
    counts the wait for it, "features" its extraction (read ahead, that overlapped the stages of
    the frames before, so the stages then add up to more than the run's time)."""
    clock.stage = "decode"
    t0 = time.perf_counter()
    try:
        item = next(frames)
    except StopIteration:
        clock.add("decode", time.perf_counter() - t0)
        return None
    waited_s = time.perf_counter() - t0
    clock.add("features", item.features_s)
    clock.add("decode", waited_s if isinstance(frames, Prefetched) else waited_s - item.features_s)
    return item
