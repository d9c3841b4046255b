"""The on-the-fly synthetic source: the same frames as the written sequence, lazily, for any length.

SynthStream against write_sequence + the TUM reader (pixels, quantised depth, stamps, ground
truth, and the pipeline's trajectory on both), frames dropped once yielded, and a stream far
longer than the default tour that keeps walking smoothly through the house."""

from __future__ import annotations

import gc
import weakref
from pathlib import Path

import numpy as np
import pytest

from slam.config import load_config
from slam.pipeline import run_pipeline
from slam.sources import open_dataset
from slam.synth import write_sequence
from slam.synth.layout import build_house
from slam.synth.stream import SynthStream, quantise_depth_m
from slam.trajectory import read_tum
from tests.conftest import small_synth_config


small_cfg = small_synth_config  # 320x240, 24 frames at the default 15 Hz


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("stream") / "seq"
    write_sequence(out, small_cfg())
    return out


def test_stream_equals_written_sequence(written):
    config = load_config()
    folder = open_dataset(written, config)
    stream = SynthStream(small_cfg())
    assert len(stream) == len(folder) == 24
    assert stream.camera == folder.camera
    np.testing.assert_allclose(stream.stamps_s, folder.stamps_s, atol=1e-6)  # the folder rounds to 1 us
    gt_file = read_tum(written / "groundtruth.tum")
    np.testing.assert_allclose(stream.ground_truth.stamps_s, gt_file.stamps_s, atol=1e-6)
    np.testing.assert_allclose(stream.ground_truth.T_world_cam, gt_file.T_world_cam, atol=1e-6)
    n = 0
    for a, b in zip(stream, folder):
        assert a.index == b.index
        assert abs(a.stamp_s - b.stamp_s) < 1e-6
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.depth_m, b.depth_m)  # both 1/5000 m steps, as float32
        assert a.depth_m.dtype == np.float32 and (a.depth_m > 0).mean() > 0.5
        n += 1
    assert n == 24
    assert stream.render_seconds > 0


def test_pipeline_on_stream_equals_pipeline_on_folder(written, tmp_path):
    config = load_config(overrides=["semantics.detector=none"])
    run_pipeline(SynthStream(small_cfg()), config, tmp_path / "stream")
    run_pipeline(open_dataset(written, config), config, tmp_path / "folder")
    a, b = read_tum(tmp_path / "stream" / "trajectory.tum"), read_tum(tmp_path / "folder" / "trajectory.tum")
    assert len(a.stamps_s) == len(b.stamps_s) == 24
    np.testing.assert_allclose(a.T_world_cam, b.T_world_cam, atol=1e-6)
    assert (tmp_path / "stream" / "groundtruth.tum").exists()


def test_quantised_depth_is_millimetre_fifths():
    d = np.array([[0.0, 1.23456, 4.0, 20.0]], np.float32)
    q = quantise_depth_m(d)
    assert q.dtype == np.float32
    np.testing.assert_allclose(q, [[0.0, 1.2346, 4.0, 13.107]], atol=1e-6)  # 65535 / 5000 caps


def test_stream_does_not_hold_frames():
    stream = SynthStream(small_cfg(frames=6))
    refs = []
    for frame in stream:
        refs.append(weakref.ref(frame.rgb))
        refs.append(weakref.ref(frame.depth_m))
    del frame
    gc.collect()
    assert all(r() is None for r in refs)
    with pytest.raises(IndexError):
        stream.render(6)


def test_long_stream_keeps_walking_the_house():
    """12,000 frames (13 minutes at 15 Hz, ~280 m): many times the default tour, still smooth,
    inside the house, passing the start again and again; its start is the default path."""
    cfg = small_cfg(frames=12000)
    stream = SynthStream(cfg)
    assert len(stream) == 12000
    stamps, T = stream.ground_truth.stamps_s, stream.ground_truth.T_world_cam
    np.testing.assert_array_equal(stamps, stream.stamps_s)
    np.testing.assert_allclose(np.diff(stamps), 1.0 / cfg.fps_hz, atol=1e-9)
    short = SynthStream(small_cfg(frames=360)).ground_truth.T_world_cam
    np.testing.assert_allclose(T[:360], short, atol=1e-12)  # lengthening the sequence keeps its start
    step_m = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    nominal = cfg.speed_m_s / cfg.fps_hz
    assert step_m.max() < 1.2 * nominal and step_m.min() > 0.8 * nominal
    R_rel = np.einsum("nji,njk->nik", T[:-1, :3, :3], T[1:, :3, :3])
    turn_deg = np.degrees(np.arccos(np.clip((np.trace(R_rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    assert turn_deg.max() < 5.0  # at 15 Hz: under 75 deg/s
    assert np.allclose(np.linalg.det(T[:, :3, :3]), 1.0, atol=1e-9)
    house = build_house(np.random.default_rng([cfg.seed, 0]), cfg)
    x0 = min(r.x0_m for r in house.rooms)
    x1 = max(r.x0_m + r.width_m for r in house.rooms)
    half_depth = min(r.depth_m for r in house.rooms) / 2
    p = T[:, :3, 3]
    assert (p[:, 0] > x0).all() and (p[:, 0] < x1).all() and (np.abs(p[:, 1]) < half_depth).all()
    assert (p[:, 2] > 0.5).all() and (p[:, 2] < house.rooms[0].height_m).all()
    # repeated tours: the camera is back near its start many times, and reaches the last room each time
    near_start = np.linalg.norm(p[:, :2] - p[0, :2], axis=1) < 0.1
    returns = np.count_nonzero(np.diff(near_start.astype(int)) == 1)
    assert returns >= 10
    far_room = house.rooms[-1]
    in_far = p[:, 0] > far_room.x0_m
    assert np.count_nonzero(np.diff(in_far.astype(int)) == 1) >= 6
    last = stream.render(len(stream) - 1)  # a frame at the end still sees the house
    assert last.index == 11999 and (last.depth_m > 0).mean() > 0.5 and last.rgb.std() > 5
