"""Frames as the frame loops (`slam run`'s and `slam localize`'s) read them: each with its ORB
features and, for `slam run`, the input checks' evidence of the frame alone
(slam/input_checks.py `frame_evidence`), both from one grey image, computed where the frame is
read. Inside the read-ahead (slam/sources/prefetch.py) that is the reader thread, beside the
processing of the frame before (ORB, the depth lifting and OpenCV's image statistics release the
GIL): that work is off the frame's path, on the second core."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Iterator

import cv2

from frontend.features import FeatureExtractor, FrameFeatures
from slam.config import InputChecksConfig
from slam.input_checks import FrameEvidence, frame_evidence
from slam.pipeline.clock import StageClock
from slam.sources.prefetch import Prefetched
from slam.types import RGBDFrame


@dataclass(frozen=True)
class ReadFrame:
    """A frame as the frame loop reads it: with its ORB features (and its input-check evidence
    when asked for), made where it was read."""

    frame: RGBDFrame
    features: FrameFeatures
    features_s: float  # wall time of the extraction (and of the evidence), s
    evidence: FrameEvidence | None = None


def with_features(
    frames: Iterator[RGBDFrame], extractor: FeatureExtractor, checks: InputChecksConfig | None = None
) -> Iterator[ReadFrame]:
    """Each frame with its features, and its `frame_evidence` when `checks` are given and enabled
    (module docstring); they are the same wherever they are made: neither keeps state between
    frames."""
    evidence_on = checks is not None and checks.enabled
    for frame in frames:
        t0 = time.perf_counter()
        grey = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2GRAY)
        features = extractor.extract_grey(grey, frame.depth_m)
        evidence = frame_evidence(grey, frame.depth_m, checks) if evidence_on else None
        yield ReadFrame(frame, features, time.perf_counter() - t0, evidence)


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
