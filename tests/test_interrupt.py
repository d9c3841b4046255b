"""Interrupted runs lose nothing: SIGINT / SIGTERM sent to a running `slam run` (the real CLI in a
subprocess, on the real 7-Scenes frames), a damaged frame met mid-run, and a source that raises
mid-run all leave every output written, consistent and parseable, with report.json's "stopped"
saying where and why, and the exit status saying so too."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np
import pytest

from slam.config import load_config
from slam.pipeline import LOOPS_CSV_HEADER, RunStopped, run_pipeline
from slam.sources import open_dataset
from slam.sources.base import Source
from slam.trajectory import read_tum
from slam.types import RGBDFrame, SourceInfo
from tests.conftest import run_slam

FRAMES = 1000  # the 7-Scenes sequence; a full run takes ~30 s or more, so a stop after a few seconds is mid-run


def _slam_cmd() -> list[str]:
    exe = Path(sys.executable).parent / "slam"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "slam.cli"]


def _start_run(redkitchen: Path, out: Path) -> subprocess.Popen:
    """Start `slam run` and return once it is genuinely mid-run: config.yaml is written just before
    the frame loop starts, and a few seconds later a few dozen frames are done."""
    proc = subprocess.Popen(
        [*_slam_cmd(), "run", "--dataset", str(redkitchen), "--out", str(out), "--detector", "none"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ, COLUMNS="200"),
    )
    deadline = time.monotonic() + 60
    while not (out / "config.yaml").exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the run never started its frame loop"
        time.sleep(0.1)
    time.sleep(4.0)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    return proc


def _check_outputs(out: Path, reason: str) -> dict:
    """Every output exists, parses and agrees with report.json; no temporary file is left."""
    report = json.loads((out / "report.json").read_text())
    stopped = report["stopped"]
    assert stopped["reason"] == reason and stopped["completed"] is False, stopped
    assert "write_errors" not in stopped, stopped
    n = report["frames"]
    assert 0 < n < FRAMES
    assert stopped["frame_index"] == n - 1  # 7-Scenes frames are indexed from 0, none skipped
    assert stopped["stamp_s"] == pytest.approx((n - 1) / 30.0, abs=1e-6)
    assert stopped["stage"] in ("decode", "features", "odometry", "dense", "semantics", "backend", "loops")
    est = read_tum(out / "trajectory.tum")
    assert len(est) == n
    assert np.allclose(est.stamps_s, np.arange(n) / 30.0, atol=1e-6)
    assert len(read_tum(out / "groundtruth.tum")) == report["groundtruth_frames"] == n
    kfs = read_tum(out / "keyframes.tum")
    assert len(kfs) == report["keyframes"] >= 1
    # keyframe poses are the trajectory's poses at those frames: both come from the same graph
    idx = np.rint(kfs.stamps_s * 30).astype(int)
    assert np.allclose(kfs.T_world_cam, est.T_world_cam[idx], atol=1e-6)
    rows = (out / "loops.csv").read_text().splitlines()
    assert rows[0] == LOOPS_CSV_HEADER and len(rows) - 1 == report["loops"]["verified"]
    g2o = (out / "graph.g2o").read_text().splitlines()
    assert sum(line.startswith("VERTEX_SE3:QUAT") for line in g2o) == report["keyframes"]
    assert load_config([out / "config.yaml"]).semantics.detector == "none"
    assert (out / "report.html").stat().st_size > 1000
    loops = report["loops"]
    assert len(loops["candidates"]) == loops["candidates_verified"]
    assert sum(c["result"] != "ok" for c in loops["candidates"]) == sum(loops["geometric_failures"].values())
    leftovers = [p.name for p in out.rglob("*") if p.name.startswith(".") or ".tmp" in p.name]
    assert not leftovers, leftovers
    return report


@pytest.mark.parametrize(("sig", "reason", "status"), [(signal.SIGINT, "SIGINT", 130), (signal.SIGTERM, "SIGTERM", 143)])
def test_a_signal_mid_run_writes_everything(redkitchen, tmp_path, sig, reason, status):
    out = tmp_path / "run"
    proc = _start_run(redkitchen, out)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == status, (proc.returncode, stdout, stderr)
    assert "Traceback" not in stderr, stderr
    report = _check_outputs(out, reason)
    assert f"stopped at frame {report['frames'] - 1} ({reason}): outputs written to {out}" in stdout.splitlines()
    assert f"{report['frames']} frames" in stdout  # the summary line too


def test_two_quick_ctrl_c_still_write_everything(redkitchen, tmp_path):
    """The second Ctrl-C stops at once, mid-frame if one is running: that frame is kept when its
    pose and its keyframe are already in the graph (keyframes.tum never lists a keyframe whose
    frame trajectory.tum lacks), else dropped; the rest is written all the same."""
    out = tmp_path / "run"
    proc = _start_run(redkitchen, out)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, (proc.returncode, stdout, stderr)
    _check_outputs(out, "SIGINT")


def test_a_damaged_frame_mid_run_keeps_the_frames_before_it(redkitchen, tmp_path):
    """Frame 20 of a copy of the sequence has a depth image of the wrong size: the run stops there
    with the one-line error and exit status 2, and the 20 frames before it are written."""
    folder = tmp_path / "seven"
    folder.mkdir()
    shutil.copy(redkitchen / "camera-intrinsics.txt", folder)
    for i in range(30):
        for ext in ("color.jpg", "depth.png", "pose.txt"):
            shutil.copy(redkitchen / f"frame-{i:06d}.{ext}", folder)
    depth = folder / "frame-000020.depth.png"
    cv2.imwrite(str(depth), cv2.imread(str(depth), cv2.IMREAD_UNCHANGED)[::2, ::2])
    out = tmp_path / "run"
    res = run_slam("run", "--dataset", folder, "--out", out, "--detector", "none")
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    assert res.stderr.strip().splitlines() == [f"error: {depth}: colour is 640x480 but depth is 320x240"]
    assert f"stopped at frame 19 (exception): outputs written to {out}" in res.stdout.splitlines()
    report = json.loads((out / "report.json").read_text())
    assert report["frames"] == 20 and report["stopped"]["stage"] == "decode"
    assert "colour is 640x480 but depth is 320x240" in report["stopped"]["message"]
    assert len(read_tum(out / "trajectory.tum")) == 20


class _FailingSource(Source):
    """The real 7-Scenes frames, whose stream raises RuntimeError when frame `fail_at` is due
    (a reader failing mid-sequence)."""

    def __init__(self, inner: Source, fail_at: int) -> None:
        self._inner, self._fail_at = inner, fail_at
        self.path, self.format = inner.path, inner.format
        self._camera, self._gt = inner.camera, inner.ground_truth

    def __len__(self) -> int:
        return len(self._inner)

    def __iter__(self) -> Iterator[RGBDFrame]:
        for frame in self._inner:
            if frame.index == self._fail_at:
                raise RuntimeError(f"reader lost frame {frame.index}")
            yield frame

    @property
    def stamps_s(self) -> np.ndarray:
        return self._inner.stamps_s

    def info(self) -> SourceInfo:
        return self._inner.info()


def test_an_exception_mid_run_writes_everything_and_is_raised(redkitchen, tmp_path):
    cfg = load_config([], ["source.max_frames=40", "semantics.detector=none"])
    out = tmp_path / "run"
    handlers_before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)  # SIG_IGN under nohup
    with pytest.raises(RunStopped) as info:
        run_pipeline(_FailingSource(open_dataset(redkitchen, cfg), 25), cfg, out)
    stop = info.value
    assert isinstance(stop.__cause__, RuntimeError) and str(stop.__cause__) == "reader lost frame 25"
    assert stop.reason == "exception" and stop.frame_index == 24 and stop.exit_status == 1
    assert stop.summary.startswith("25 frames")
    report = json.loads((out / "report.json").read_text())
    assert report["stopped"] == {
        "completed": False, "reason": "exception", "message": "RuntimeError: reader lost frame 25",
        "frame_index": 24, "stamp_s": pytest.approx(24 / 30.0), "stage": "decode",
    }
    assert report["frames"] == 25 and len(read_tum(out / "trajectory.tum")) == 25
    assert len(read_tum(out / "keyframes.tum")) == report["keyframes"]
    assert (out / "graph.g2o").is_file() and (out / "loops.csv").read_text().startswith(LOOPS_CSV_HEADER)
    # the handlers run_pipeline installed for the run are gone again
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == handlers_before


def test_the_frame_under_way_is_kept_only_with_its_keyframe_in_the_graph():
    """The rule the stop applies to a frame stopped half way (slam.pipeline.keep_frame_under_way):
    kept when its record was written and its keyframe is in the graph."""
    from slam.pipeline import keep_frame_under_way
    from slam.pipeline.records import FrameRecord

    in_graph = {0, 1, 2}.__contains__
    done = [FrameRecord(0, 0.0, 0, np.eye(4), "pnp"), FrameRecord(1, 0.1, 1, np.eye(4), "pnp")]
    assert keep_frame_under_way(2, done + [FrameRecord(2, 0.2, 2, np.eye(4), "pnp")], in_graph)  # its new keyframe 2 is in the graph
    assert not keep_frame_under_way(2, done + [FrameRecord(2, 0.2, 3, np.eye(4), "pnp")], in_graph)  # keyframe 3 never reached the graph
    assert not keep_frame_under_way(2, done, in_graph)  # no frame under way (decode, or the end)


def test_a_second_signal_waits_for_a_shielded_block_and_none_cuts_the_writing():
    """StopOnSignal with real signals to this process: the first asks for a stop; a second within
    `shielded` lets the block finish and is raised as it ends; once the frames are over the next
    one is only noted and the one after it aborts."""
    from slam.pipeline.clock import StageClock
    from slam.pipeline.stop import StopOnSignal

    stopper = StopOnSignal(StageClock()).install()
    try:
        signal.raise_signal(signal.SIGINT)
        assert stopper.signal_name == "SIGINT"
        finished = []
        with pytest.raises(KeyboardInterrupt):
            with stopper.shielded():
                signal.raise_signal(signal.SIGINT)
                finished.append("the rest of the block")
        assert finished == ["the rest of the block"]
        with pytest.raises(KeyboardInterrupt):  # a third signal cuts the block
            with stopper.shielded():
                signal.raise_signal(signal.SIGINT)
                signal.raise_signal(signal.SIGINT)
                finished.append("never")
        assert finished == ["the rest of the block"]
        stopper.frames_over()
        signal.raise_signal(signal.SIGTERM)  # noted while writing
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)
    finally:
        stopper.restore()


def test_a_second_signal_inside_a_keyframes_commit_leaves_the_map_whole(redkitchen, tmp_path, monkeypatch):
    """Both Ctrl-Cs land inside the map's insertion of the keyframe made at frame 30 (between the
    pose graph's insertion and the keyframe store's: a stop there once left the graph with a
    keyframe the store lacked, and the saved map failed). The stop waits for the frame's commit:
    every output, the saved map included, is written, and the frame is kept."""
    from slam.maps import read_map
    from slam.pipeline.map import Map

    cfg = load_config([], ["source.max_frames=60", "semantics.detector=none"])
    sent: list[int] = []  # the frame whose keyframe's insertion the second signal cut

    def add_keyframe(self, kf, *args, **kwargs):
        if kf.frame_index >= 30 and not sent:
            signal.raise_signal(signal.SIGINT)  # the first: stop after this frame
            real_graph_add = self.graph.add_keyframe

            def graph_add(*a, **k):
                real_graph_add(*a, **k)
                sent.append(kf.frame_index)
                signal.raise_signal(signal.SIGINT)  # the second: after the graph, before the store

            monkeypatch.setattr(self.graph, "add_keyframe", graph_add)
        return real_map_add(self, kf, *args, **kwargs)

    real_map_add = Map.add_keyframe
    monkeypatch.setattr(Map, "add_keyframe", add_keyframe)
    out = tmp_path / "run"
    with pytest.raises(RunStopped) as info:
        run_pipeline(open_dataset(redkitchen, cfg), cfg, out)
    assert len(sent) == 1
    stop = info.value
    assert stop.reason == "SIGINT" and isinstance(stop.__cause__, KeyboardInterrupt) and stop.frame_index == sent[0]
    report = json.loads((out / "report.json").read_text())
    assert "write_errors" not in report["stopped"], report["stopped"]
    assert report["stopped"]["message"] == "a second SIGINT: stopped at once, the rest of the frame under way skipped"
    saved = read_map(out / "map")
    kfs = read_tum(out / "keyframes.tum")
    assert len(saved.keyframes) == len(kfs) == report["keyframes"] and np.rint(kfs.stamps_s[-1] * 30) == sent[0]
