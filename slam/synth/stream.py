"""An on-the-fly synthetic source: renders frame k of a synthetic sequence when iterated, writing nothing.

`SynthStream(cfg)` (cfg a SynthConfig) yields the frames `write_sequence(out, cfg)` would write,
as a `TumSource` reading that folder would decode them: the same colour pixels and the depth
quantised to 1/5000 m as in the 16-bit PNGs. So a run on the stream equals a run on the written
folder, without the folder. The camera walk is `camera_path` of the same configuration, which
repeats its tour of the house (there and back through the rooms) for as long as `cfg.frames`
needs: a 20,000-frame stream walks the house for 22 minutes. Only the poses (`cfg.frames` 4x4
matrices) are held; each frame is rendered in `__iter__` and dropped by the stream once yielded.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Iterator

import numpy as np

from slam.sources.base import Source
from slam.synth.render import Renderer
from slam.synth.writer import frame_rng, make_world, synth_camera
from slam.types import RGBDFrame, SourceInfo, Trajectory

DEPTH_PNG_SCALE = 5000.0  # the writer's depth PNG value per metre


def quantise_depth_m(depth_m: np.ndarray) -> np.ndarray:
    """Depth as the writer stores it (uint16 at 1/5000 m) and a TUM reader decodes it, float32 m."""
    depth_u16 = np.clip(np.rint(depth_m.astype(np.float64) * DEPTH_PNG_SCALE), 0, 65535).astype(np.uint16)
    return depth_u16.astype(np.float32) / np.float32(DEPTH_PNG_SCALE)


class SynthStream(Source):
    """Frames of the synthetic sequence `cfg`, rendered lazily (`threads`: ray-casting threads,
    0 = all cores). `render_seconds` accumulates the wall time spent rendering."""

    format = "synthetic"

    def __init__(self, cfg, threads: int = 0) -> None:
        self.cfg = cfg
        session = "".join(f",{k}={getattr(cfg, k)}" for k, first in (("session", 1), ("moved", 0), ("removed", 0)) if getattr(cfg, k) != first)
        self.path = Path(f"synth:seed={cfg.seed}{session},frames={cfg.frames},{cfg.width_px}x{cfg.height_px}")
        self._house, self._stamps, self._T = make_world(cfg)
        self._camera = synth_camera(cfg)
        self._gt = Trajectory(self._stamps, self._T)
        self._threads = threads
        self._renderer: Renderer | None = None
        self.render_seconds = 0.0

    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def stamps_s(self) -> np.ndarray:
        return self._stamps.copy()

    def render(self, k: int) -> RGBDFrame:
        """Frame k (0-based), exactly as iteration yields it."""
        if not 0 <= k < len(self):
            raise IndexError(f"frame {k} of a {len(self)}-frame stream")
        if self._renderer is None:  # the BVH build is the slow part of setup: only when needed
            self._renderer = Renderer(self._house, self._camera, self.cfg, threads=self._threads)
        t0 = time.perf_counter()
        r = self._renderer.render(self._T[k], float(self._stamps[k] - self._stamps[0]), frame_rng(self.cfg.seed, k, self.cfg.session))
        frame = RGBDFrame(k, float(self._stamps[k]), r.rgb, quantise_depth_m(r.depth_m), self._camera)
        self.render_seconds += time.perf_counter() - t0
        return frame

    def __iter__(self) -> Iterator[RGBDFrame]:
        for k in range(len(self)):
            yield self.render(k)

    def info(self) -> SourceInfo:
        return SourceInfo(
            path=str(self.path),
            format=self.format,
            frame_count=len(self),
            camera=self._camera,
            camera_origin="config",
            depth_encoding=f"rendered, quantised to 1/{DEPTH_PNG_SCALE:g} m",
            duration_s=float(self._stamps[-1] - self._stamps[0]),
            has_ground_truth=True,
        )
