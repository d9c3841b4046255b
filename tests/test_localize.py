"""Saved maps and `slam localize --map` end to end, with the real CLI on the synthetic walk (the
`small_synth` fixture: 200 frames at 640x480, 15 Hz): a run writes map/, a later part of the
walk (and the whole walk from another start) is localised in it, another house is not, and bad
maps are one-line errors that leave the map as it was."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from slam.errors import InputError
from slam.evaluation.localisation import score_localisation
from slam.maps import read_map
from slam.trajectory import read_tum

from .conftest import run_slam, small_synth_config


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def mapped(small_synth, tmp_path_factory) -> Path:
    """The first 120 frames of the walk mapped (no detector)."""
    out = tmp_path_factory.mktemp("localize") / "map_run"
    r = run_slam("run", "--dataset", small_synth, "--frames", "0:120", "--detector", "none", "--out", out)
    assert r.returncode == 0, r.stderr
    return out


def test_a_run_writes_a_map_that_reads_back(mapped):
    saved = read_map(mapped)
    keyframes = read_tum(mapped / "keyframes.tum")
    assert len(saved.keyframes) == len(keyframes) >= 5
    T = np.array([k.T_world_kf for k in saved.keyframes])
    np.testing.assert_allclose(T[:, :3, 3], keyframes.positions_m, atol=1e-4)  # keyframes.tum rounds
    doc = json.loads((mapped / "map" / "map.json").read_text())
    assert doc["version"] == 1 and doc["frames"] == 120 and doc["keyframes"] == len(keyframes)
    k = saved.keyframes[0]
    assert k.features.descriptors.dtype == np.uint8 and k.features.descriptors.shape[1] == 32
    assert len(saved.vocabulary_words) == doc["words"] > 1000
    assert np.all(k.words < len(saved.vocabulary_words)) and abs(k.word_tf.sum() - 1) < 1e-9
    assert "VERTEX_SE3:QUAT" in saved.graph_g2o


def test_a_later_part_of_the_walk_is_localised_in_the_map(mapped, small_synth, tmp_path):
    before = _digest(mapped / "map")
    out = tmp_path / "loc"
    r = run_slam("localize", "--map", mapped, "--dataset", small_synth, "--frames", "60:200", "--out", out)
    assert r.returncode == 0, r.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["frames"] == 140
    assert report["localised_frames"] >= 0.95 * 140, report["frames_by_method"]
    assert report["first_localised_after_s"] <= 1.0
    assert report["frames_by_method"]["map"] >= 20  # verified against the map every localize.map_every_frames-th frame
    assert {f["method"] for f in report["frames_detail"]} <= {"map", "odometry", "relocalised", "unlocalised"}
    err = score_localisation(mapped, out)
    assert err.frames == report["localised_frames"] and err.rmse_m <= 0.03, err  # frames 120-166 lie outside the map: odometry
    assert _digest(mapped / "map") == before  # the map it read is unchanged


def test_another_house_is_not_localised(mapped, tmp_path):
    from slam.synth import write_sequence

    other = tmp_path / "other"
    write_sequence(other, small_synth_config(seed=5, frames=30, width_px=640, height_px=480, fx_px=525.0, fy_px=525.0))
    out = tmp_path / "loc"
    r = run_slam("localize", "--map", mapped, "--dataset", other, "--out", out)
    assert r.returncode == 0, r.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["localised"] is False and report["localised_frames"] == 0 and "not localised" in report["note"]
    assert not (out / "trajectory.tum").exists()  # no pose invented
    assert "not localised" in r.stdout


def _expect_error(args, *needles):
    r = run_slam(*args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    for n in needles:
        assert n in lines[0], lines[0]


def test_bad_maps_are_one_line_errors(mapped, small_synth, tmp_path):
    seq = ["--dataset", small_synth, "--frames", "0:5"]
    _expect_error(["localize", "--map", small_synth, *seq, "--out", tmp_path / "a"], "not a saved map")
    copy = tmp_path / "copy"
    shutil.copytree(mapped / "map", copy / "map")
    doc = json.loads((copy / "map" / "map.json").read_text())
    (copy / "map" / "map.json").write_text(json.dumps({**doc, "version": 99}))
    _expect_error(["localize", "--map", copy, *seq, "--out", tmp_path / "b"], "version 99")
    (copy / "map" / "map.json").write_text(json.dumps(doc))
    data = bytearray((copy / "map" / "keyframes.npz").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (copy / "map" / "keyframes.npz").write_bytes(bytes(data))
    _expect_error(["localize", "--map", copy, *seq, "--out", tmp_path / "c"], "keyframes.npz", "damaged")
    with pytest.raises(InputError, match="damaged"):
        read_map(copy)


def test_a_map_is_never_written_by_the_run_that_reads_it(mapped, small_synth, tmp_path):
    before = _digest(mapped / "map")
    seq = ["--dataset", small_synth, "--frames", "0:5"]
    _expect_error(["localize", "--map", mapped, *seq, "--out", mapped / "loc"], "overlaps")
    _expect_error(["localize", "--map", mapped, *seq, "--out", mapped, "--overwrite"], "overlaps")
    assert _digest(mapped / "map") == before and not (mapped / "loc").exists()


def test_a_sequence_of_another_camera_is_refused(mapped, tmp_path):
    from slam.synth import write_sequence

    small = tmp_path / "small"
    write_sequence(small, small_synth_config(frames=3))  # 320x240
    _expect_error(["localize", "--map", mapped, "--dataset", small, "--out", tmp_path / "loc"], "camera", "differs")


def test_a_second_session_extends_the_map_in_its_frame(mapped, small_synth, tmp_path):
    before = _digest(mapped / "map")
    out = tmp_path / "session2"
    r = run_slam("run", "--map", mapped, "--dataset", small_synth, "--frames", "60:200", "--detector", "none", "--out", out)
    assert r.returncode == 0, r.stderr
    report = json.loads((out / "report.json").read_text())
    prior = report["prior_map"]
    assert prior["merged"] and prior["session_keyframes_in_prior_frame"] == prior["session_keyframes"] > 5
    err = score_localisation(mapped, out)  # the new session, in the prior map's frame, with the prior's alignment
    assert err.frames == 140 and err.rmse_m <= 0.03, err
    merged = read_map(out)
    assert len(merged.keyframes) == prior["keyframes"] + prior["session_keyframes"]
    assert {k.segment for k in merged.keyframes} == {0}
    old = {k.kf_id: k.T_world_kf for k in read_map(mapped).keyframes}
    moved_m = [np.linalg.norm(k.T_world_kf[:3, 3] - old[k.kf_id][:3, 3]) for k in merged.keyframes if k.kf_id in old]
    assert max(moved_m) < 0.05  # the prior keyframes keep their place (the graph may refine them)
    assert _digest(mapped / "map") == before
    _expect_error(["run", "--map", mapped, "--dataset", small_synth, "--frames", "0:5", "--out", mapped / "x"], "overlaps")


class _Interrupting:
    """A real source that, when frame `at` is read, sends this process SIGINT (`kind` "signal")
    or raises (`kind` "error"), as a Ctrl-C or a damaged file mid-run would."""

    def __init__(self, source, at: int, kind: str) -> None:
        self._source, self._at, self._kind = source, at, kind

    def __getattr__(self, name):
        return getattr(self._source, name)

    def __iter__(self):
        import os
        import signal

        for frame in self._source:
            if frame.index == self._at:
                if self._kind == "error":
                    raise OSError(f"frame {self._at}: unreadable")
                os.kill(os.getpid(), signal.SIGINT)
            yield frame


@pytest.mark.parametrize("kind, reason, status", [("signal", "SIGINT", 130), ("error", "exception", 1)])
def test_an_interrupted_localisation_writes_the_frames_done(mapped, small_synth, tmp_path, kind, reason, status):
    """SIGINT mid-sequence stops `slam localize` at the next frame boundary, an exception where it
    strikes; either way trajectory.tum and report.json are written for the frames done and
    report.json's "stopped" says why (exit status 130 / 1, as `slam run`)."""
    from slam.config import load_config
    from slam.localize.in_map import localize_in_map
    from slam.pipeline import RunStopped
    from slam.sources import open_dataset

    config = load_config([mapped / "config.yaml"], ["source.frames=60:200", "source.prefetch_frames=0"])
    source = _Interrupting(open_dataset(small_synth, config), at=40, kind=kind)
    out = tmp_path / "loc"
    out.mkdir()
    with pytest.raises(RunStopped) as stopped:
        localize_in_map(source, config, read_map(mapped), mapped / "map", out)
    assert stopped.value.exit_status == status
    report = json.loads((out / "report.json").read_text())
    done = 41 if kind == "signal" else 40  # the signal lets frame 40 finish; the error comes before it
    assert report["frames"] == done and report["stopped"]["reason"] == reason and not report["stopped"]["completed"]
    assert report["stopped"]["frame_index"] == done - 1
    if kind == "error":  # where it struck, not where the results were written
        assert report["stopped"]["stage"] == "decode"
    est = read_tum(out / "trajectory.tum")
    assert len(est) == report["localised_frames"] >= 0.9 * done


def test_a_frame_between_map_keyframes_registers_to_their_local_map(mapped, small_synth):
    """A frame of the mapped walk that is no keyframe, predicted 9 mm and 0.4 deg off, registers to
    the local map of its nearest map keyframes (their points together, in the first one's frame)
    at the pose the map run gave it, and so does registration to single keyframes."""
    from frontend.features import FeatureExtractor
    from slam.localize.map_tracker import MapTracker
    from slam.se3 import exp, invert, rotation_angle_rad, transform_points
    from slam.sources import load_source_config, open_source

    config = load_source_config(small_synth, [], [])
    saved = read_map(mapped)
    kf_frames = {k.frame_index for k in saved.keyframes}
    index = next(i for i in range(70, 120) if i not in kf_frames and i - 1 not in kf_frames)
    run = read_tum(mapped / "trajectory.tum")
    source = open_source(small_synth, config)
    frame = next(f for f in source if f.index == index)
    features = FeatureExtractor(config.features, source.camera).extract(frame.rgb, frame.depth_m)
    T_world_true = run.T_world_cam[int(np.argmin(np.abs(run.stamps_s - frame.stamp_s)))]
    T_pred = T_world_true @ exp(np.array([np.radians(0.3), 0.0, np.radians(-0.2), 0.005, -0.007, 0.003]))

    tracker = MapTracker(saved, config)
    near = tracker.nearest(T_pred)
    local = tracker.local_reference(near[:3])
    own = [tracker.detector.keyframe(k).features for k in near[:3]]
    assert len(local) == sum(f.num_with_depth for f in own)
    # the second keyframe's points, carried into the first's frame, are where the world says
    f1 = own[1]
    p_world = transform_points(tracker.T_world_kf[near[1]], f1.points_cam_m[f1.has_depth])
    n0 = own[0].num_with_depth
    np.testing.assert_allclose(transform_points(tracker.T_world_kf[near[0]], local.points_cam_m[n0:n0 + len(p_world)]), p_world, atol=1e-9)

    for keyframes in (4, 1):
        c = config.model_copy(update={"localize": config.localize.model_copy(update={"local_map_keyframes": keyframes})})
        mp = MapTracker(saved, c).track(frame.index, frame.stamp_s, features, T_pred)
        assert mp is not None, keyframes
        d = invert(T_world_true) @ mp.T_world_cam
        assert np.linalg.norm(d[:3, 3]) < 0.01 and np.degrees(rotation_angle_rad(d)) < 0.3, (keyframes, d)
