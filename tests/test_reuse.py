"""Map reuse (frontend/reuse.py, `keyframes.reuse`): on a walk there and back along the same path,
the way back tracks against the way out's keyframes instead of making new ones."""

from __future__ import annotations

import json
from typing import Iterator

import numpy as np
import pytest

from slam.config import load_config, load_tools_config
from slam.evaluation.trajectory import evaluate_trajectory
from slam.pipeline import run_pipeline
from slam.sources.base import Source
from slam.synth.render import Renderer
from slam.synth.stream import quantise_depth_m
from slam.synth.writer import frame_rng, make_world, synth_camera
from slam.trajectory import read_tum
from slam.types import RGBDFrame, SourceInfo, Trajectory

OUT_FRAMES = 46  # the first 46 frames of the default walk (640x480, 15 Hz), then back along them


class _Frames(Source):
    """Rendered frames held in memory, with their ground truth."""

    format = "synthetic"

    def __init__(self, frames: list[RGBDFrame], gt: Trajectory) -> None:
        self.path = "there-and-back"
        self._frames, self._gt, self._camera = frames, gt, frames[0].camera

    def __len__(self) -> int:
        return len(self._frames)

    def __iter__(self) -> Iterator[RGBDFrame]:
        return iter(self._frames)

    @property
    def stamps_s(self) -> np.ndarray:
        return self._gt.stamps_s.copy()

    def info(self) -> SourceInfo:
        return SourceInfo(path=self.path, format=self.format, frame_count=len(self), camera=self._camera,
                          camera_origin="config", depth_encoding="rendered", duration_s=float(self._gt.stamps_s[-1] - self._gt.stamps_s[0]),
                          has_ground_truth=True)


@pytest.fixture(scope="module")
def there_and_back() -> _Frames:
    """Frames 0..45 of the default walk, then 44..0 again (the same poses, new sensor noise)."""
    cfg = load_tools_config().synth.model_copy(update={"frames": OUT_FRAMES})
    house, stamps, T = make_world(cfg)
    renderer = Renderer(house, synth_camera(cfg), cfg)
    order = list(range(OUT_FRAMES)) + list(range(OUT_FRAMES - 2, -1, -1))
    frames, poses = [], []
    for k, i in enumerate(order):
        t_s = k / cfg.fps_hz
        r = renderer.render(T[i], t_s, frame_rng(cfg.seed, k))
        frames.append(RGBDFrame(k, float(stamps[0] + t_s), r.rgb, quantise_depth_m(r.depth_m), synth_camera(cfg)))
        poses.append(T[i])
    return _Frames(frames, Trajectory(np.array([f.stamp_s for f in frames]), np.stack(poses)))


def _run(source: _Frames, out, reuse: bool):
    cfg = load_config([], ["semantics.detector=none", f"keyframes.reuse={str(reuse).lower()}"])
    run_pipeline(source, cfg, out)
    report = json.loads((out / "report.json").read_text())
    kf_stamps = read_tum(out / "keyframes.tum").stamps_s
    back_start_s = source.stamps_s[OUT_FRAMES]
    ate = evaluate_trajectory(read_tum(out / "trajectory.tum"), source.ground_truth, 0.01).ate_rmse_m
    return report, int(np.sum(kf_stamps >= back_start_s - 1e-6)), ate


def test_the_way_back_reuses_the_way_outs_keyframes(there_and_back, tmp_path):
    report_off, back_kfs_off, ate_off = _run(there_and_back, tmp_path / "off", reuse=False)
    report_on, back_kfs_on, ate_on = _run(there_and_back, tmp_path / "on", reuse=True)
    assert report_off["odometry"]["reuse"] is None
    assert back_kfs_off >= 3  # without reuse the way back maps the same path again
    reuse = report_on["odometry"]["reuse"]
    assert reuse["switches"] >= 3
    # the way back retraces the way out: a switch goes to the neighbour of the keyframe it leaves,
    # a pair the odometry edges already join, so the graph gets (next to) no new factor
    assert reuse["edges_added"] <= 1
    assert back_kfs_on <= 1 and report_on["keyframes"] <= report_off["keyframes"] - 2
    assert report_on["frames"] == report_off["frames"] == len(there_and_back)  # every frame has a pose
    assert ate_on <= 0.02 and ate_on <= ate_off + 0.005
