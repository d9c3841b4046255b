"""Injected faults end to end on the synthetic walk (the `small_synth` fixture: 200 frames, its
revisit at 167-183): `slam perturb` then `slam run` through the real CLI. The damaged copy, a
ROS1 bag (a TUM folder's file lists are read sorted by stamp, which would undo a reorder), has
salt-and-pepper noise on frames 30-49, zero depth on 70-79 and dropped, duplicated and swapped
frames from 100 to 150.
The run exits 0, the input checks report each fault on the frames that have it and nothing else,
no false loop is accepted and the ATE of the estimated frames stays within max(1.5 x, + 2 cm)
of the clean run's. Every kind on its own, at 640x480, with landmarks: benchmarks/faults.py.
Kidnap and blackout: tests/test_relocalisation.py."""

from __future__ import annotations

import json

import pytest

from slam.config import load_config, load_tools_config
from slam.evaluation.report import evaluate_run_loops
from slam.evaluation.trajectory import evaluate_trajectory
from slam.input_checks import InputMonitor
from slam.sources import open_source
from slam.trajectory import read_tum

from .conftest import run_slam

ATE_FACTOR, ATE_MARGIN_M = 1.5, 0.02  # faulted ATE <= max(ATE_FACTOR x clean, clean + ATE_MARGIN_M)
FAULTS = ["noise:0.05@30-50", "zero_depth@70-80", "drop:0.1@100-150", "duplicate:0.15@100-150", "reorder:0.1@100-150"]
EXPECTED = {"no_depth", "noise", "stamp_gap", "duplicate_stamp", "out_of_order_stamp"}


def _run(src, out):
    res = run_slam("run", "--bag" if src.suffix == ".bag" else "--dataset", src, "--out", out)
    assert res.returncode == 0, res.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    est, gt = read_tum(out / "trajectory.tum"), read_tum(out / "groundtruth.tum")
    ate = evaluate_trajectory(est, gt).ate_rmse_m
    loops = evaluate_run_loops(out, load_tools_config().evaluation)
    return report, ate, loops


@pytest.fixture(scope="module")
def clean(small_synth, tmp_path_factory):
    return _run(small_synth, tmp_path_factory.mktemp("faults") / "clean")


@pytest.fixture(scope="module")
def faulted(small_synth, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("faults-damaged")
    damaged = tmp / "damaged.bag"
    args = [x for s in FAULTS for x in ("--fault", s)]
    res = run_slam("perturb", small_synth, damaged, *args, "--format", "ros1", "--seed", "0")
    assert res.returncode == 0, res.stderr
    yield damaged, _run(damaged, tmp / "run")
    damaged.unlink()  # a raw-image bag: 2 MB a frame


def test_clean_run_is_the_reference(clean):
    report, ate, loops = clean
    assert ate < 0.1 and loops.accepted >= 1 and loops.false_positives == 0
    assert report.get("input_checks", {}) == {}  # nothing to report on the clean sequence
    # the loops were aligned densely (dense.refine_loops): an edge for each believed alignment of an accepted one
    d = report["dense"]
    assert d["loops"] >= loops.accepted and 1 <= d["loop_edges"] <= min(d["loops_used"], loops.accepted), d


def test_faulted_run_completes_reports_and_stays_accurate(faulted, clean):
    damaged, (report, ate, loops) = faulted
    cfg = load_config()
    mon = InputMonitor(cfg.input_checks)
    frames = sum(1 for f in open_source(damaged, cfg) if mon.check(f) is not None)
    found = mon.report()
    # each fault is seen where it is, nothing else anywhere
    assert set(found) == EXPECTED, found
    assert found["noise"]["ranges"] == [[30, 49]]
    assert found["no_depth"]["ranges"] == [[70, 79]]
    for issue in ("stamp_gap", "duplicate_stamp", "out_of_order_stamp"):
        assert found[issue]["frames"] >= 2 and found[issue]["ranges"][0][0] >= 100, (issue, found[issue])
    assert report["input_checks"] == found  # the pipeline checks every decoded frame: the same verdicts
    assert report["frames"] <= frames
    assert loops.false_positives == 0
    _, ate_clean, _ = clean
    assert ate <= max(ATE_FACTOR * ate_clean, ate_clean + ATE_MARGIN_M), (ate, ate_clean)
