"""Where a run is and how long each stage took: report.json's stage_ms, and the stage a stop names."""

from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Iterator

STAGES = ("decode", "features", "odometry", "dense", "semantics", "backend", "loops", "output")


class StageClock:
    """`with clock("backend"): ...` makes "backend" the current stage (`stage`, read by the
    signal handler: slam/pipeline/stop.py) and adds the block's wall time to `seconds["backend"]`.
    The stage stays current after the block until the next one starts."""

    def __init__(self, stages: tuple[str, ...] = STAGES) -> None:
        self.seconds: dict[str, float] = dict.fromkeys(stages, 0.0)
        self.stage = stages[0]

    @contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        self.stage = stage
        t0 = time.perf_counter()
        yield
        self.seconds[stage] += time.perf_counter() - t0

    @contextmanager
    def counting(self, stage: str) -> Iterator[None]:
        """Time the block under `stage` without making it current (the outputs, written under
        "output", count their optimisation under "backend")."""
        t0 = time.perf_counter()
        yield
        self.seconds[stage] += time.perf_counter() - t0

    def add(self, stage: str, seconds: float) -> None:
        """Count `seconds` measured elsewhere (another thread) under `stage`."""
        self.seconds[stage] += seconds

    def stage_ms(self) -> dict[str, float]:
        return {k: round(v * 1e3, 1) for k, v in self.seconds.items()}

    def stage_ms_per_frame(self, frames: int) -> dict[str, float]:
        return {k: round(v * 1e3 / max(frames, 1), 2) for k, v in self.seconds.items()}
