"""Perceptual aliasing: a house of two identically furnished rooms (`synth.identical_rooms`). The
rooms render alike from the same room-relative pose, the loop detector finds candidates between
them, the pose graph rejects every one of them, and true revisits inside each room are still
accepted (precision 100 %). The full-size figures: benchmarks/aliasing.py."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from slam.config import load_config, load_tools_config
from slam.se3 import rotation_angle_deg
from slam.pipeline import run_pipeline
from slam.sources import open_dataset
from slam.synth import write_sequence
from slam.synth.camera_path import pose_from_angles
from slam.synth.render import Renderer
from slam.synth.writer import make_world, synth_camera
from slam.trajectory import read_tum


def twin_cfg(**kw):
    """320x240 at 5 Hz (7 cm between frames): 330 frames walk both loops of the first room, the
    corridor and both loops of the second."""
    base = dict(identical_rooms=True, rooms=2, frames=330, width_px=320, height_px=240, fx_px=262.5, fy_px=262.5, fps_hz=5.0)
    base.update(kw)
    return load_tools_config().synth.model_copy(update=base)


def _room_relative_views(cfg) -> list[np.ndarray]:
    """Colour images of each room from the same pose relative to the room (three headings)."""
    house, _, _ = make_world(cfg)
    renderer = Renderer(house, synth_camera(cfg), cfg)
    views = []
    for room in house.rooms:
        p = np.array([room.x0_m + room.width_m / 2 + 0.3, 0.4, 1.3])
        views.append(
            np.concatenate([renderer.render(pose_from_angles(p, yaw, -0.15, 0.0), 0.0, np.random.default_rng(0)).rgb for yaw in (1.6, -1.6, 2.5)])
        )
    return views


def test_identical_rooms_are_identical():
    cfg = twin_cfg(frames=2)
    house, _, _ = make_world(cfg)
    r0, r1 = house.rooms
    assert (r0.width_m, r0.depth_m, r0.kind) == (r1.width_m, r1.depth_m, r1.kind)
    shift = np.array([r1.x0_m - r0.x0_m, 0.0, 0.0])
    objs = [[o for o in house.objects if o.room == k] for k in (0, 1)]
    assert len(objs[0]) == len(objs[1]) >= 15
    for a, b in zip(*objs):
        assert a.class_name == b.class_name and a.instance_id != b.instance_id
        np.testing.assert_allclose(b.centroid_m, a.centroid_m + shift, atol=1e-9)
        np.testing.assert_allclose(b.box_size_m, a.box_size_m, atol=1e-12)
        np.testing.assert_allclose(b.box_rotation, a.box_rotation, atol=1e-12)
    twin = _room_relative_views(cfg)
    diff_twin = np.abs(twin[0].astype(int) - twin[1].astype(int))
    assert diff_twin.mean() < 1.0 and (diff_twin.max(axis=2) > 20).mean() < 0.01
    # the same seed without the option: two different rooms (what makes the check above mean something)
    plain = _room_relative_views(twin_cfg(frames=2, identical_rooms=False))
    assert np.abs(plain[0].astype(int) - plain[1].astype(int)).mean() > 10 * diff_twin.mean() + 5


@pytest.fixture(scope="module")
def twin_run(tmp_path_factory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("twin")
    seq, run = base / "seq", base / "run"
    write_sequence(seq, twin_cfg())
    cfg = load_config([], ["semantics.detector=none"])
    run_pipeline(open_dataset(seq, cfg), cfg, run)
    return seq, run


def _room_of(seq: Path):
    rooms = json.loads((seq / "objects.json").read_text())["rooms"]
    T = read_tum(seq / "groundtruth.tum").T_world_cam

    def room(frame: int) -> int:
        x = T[frame, 0, 3]
        return next((r["index"] for r in rooms if r["x_min_m"] <= x <= r["x_max_m"]), -1)

    return room, T


def test_loops_between_twin_rooms_are_all_rejected(twin_run):
    seq, run = twin_run
    room, T = _room_of(seq)
    ev = load_tools_config().evaluation
    loops = json.loads((run / "report.json").read_text())["loops"]

    def is_true(q: int, m: int) -> bool:
        d = np.linalg.norm(T[q, :3, 3] - T[m, :3, 3])
        return d <= ev.loop_true_max_distance_m and rotation_angle_deg(T[m, :3, :3].T @ T[q, :3, :3]) <= ev.loop_true_max_angle_deg

    between = [c for c in loops["candidates"] if {room(c["query_frame"]), room(c["match_frame"])} == {0, 1}]
    # (b) place recognition is fooled: candidates between the rooms, some passing geometric verification
    assert len(between) >= 5
    verified_between = [c for c in between if c["result"] == "ok"]
    assert len(verified_between) >= 3
    assert not any(is_true(c["query_frame"], c["match_frame"]) for c in between)
    # ... and the graph's consistency check rejects each of them: odometry says the other room
    # (the innovation gate), or, where tracking was lost between the rooms (in the texture-poor
    # doorway the fallback checks refuse an ICP pose whose grey values disagree), the second room
    # is a segment of its own and the merge gate refuses them (they disagree with one another)
    decisions = {(d["query_frame"], d["match_frame"]): d for d in loops["decisions"]}
    for c in verified_between:
        d = decisions[(c["query_frame"], c["match_frame"])]
        assert not d["accepted"] and (d["reason"].startswith("innovation") or d["reason"].startswith("merge of segments")), d
    # (c) precision 100 %: every accepted loop is true
    accepted = [d for d in loops["decisions"] if d["accepted"]]
    assert all(is_true(d["query_frame"], d["match_frame"]) for d in accepted), accepted
    # (d) true revisits inside each room are still accepted
    accepted_rooms = {room(d["query_frame"]) for d in accepted if room(d["query_frame"]) == room(d["match_frame"])}
    assert accepted_rooms >= {0, 1}, accepted_rooms
