"""`slam perturb`: each fault does what it says to real frames, deterministically."""

from __future__ import annotations

import numpy as np
import pytest

from slam.config import load_config
from slam.errors import InputError
from slam.perturb import PerturbedSource, parse_fault, plan_frames
from slam.sources import open_source

from .conftest import run_slam


def _src(redkitchen, n=40):
    return open_source(redkitchen, load_config(overrides=[f"source.max_frames={n}"]))


def test_parse_fault_syntax_and_errors():
    f = parse_fault("blur:9@10-20")
    assert (f.kind, f.param, f.start, f.end) == ("blur", 9.0, 10, 20)
    assert parse_fault("black@5-").end is None and parse_fault("drop").param == pytest.approx(0.1)
    for bad in ("melt", "drop:x", "drop:2", "black@9-3", "noise@a-b"):
        with pytest.raises(InputError):
            parse_fault(bad)


def test_plans_drop_duplicate_kidnap_reorder():
    stamps = np.arange(100) / 30.0
    rng = np.random.default_rng(0)
    kept = plan_frames(stamps, [parse_fault("drop:0.3")], rng)
    assert 55 <= len(kept) <= 85
    dup = plan_frames(stamps, [parse_fault("duplicate:1@10-12")], rng)
    assert len(dup) == 102 and dup[10] == dup[11]
    kid = plan_frames(stamps, [parse_fault("kidnap:30@40")], rng)
    assert len(kid) == 70
    assert kid[40].rgb_index == 70 and kid[40].stamp_s == pytest.approx(40 / 30)  # jump in space, not in time
    swapped = plan_frames(stamps, [parse_fault("reorder:1@0-2")], rng)
    assert [o.rgb_index for o in swapped[:3]] == [1, 0, 2]
    assert swapped[0].stamp_s > swapped[1].stamp_s


def test_pixel_faults_on_real_frames(redkitchen):
    base = list(_src(redkitchen, 12))
    faults = [parse_fault(s) for s in ("black@0-2", "zero_depth@2-4", "depth_holes:0.3@4-6", "noise:0.1@6-8", "blur:21@8-10", "desync:2@10-")]
    frames = list(PerturbedSource(_src(redkitchen, 12), faults, seed=1))
    assert len(frames) == 12
    assert frames[0].rgb.max() == 0 and frames[1].rgb.max() == 0 and frames[2].rgb.max() > 0
    assert not frames[2].depth_m.any() and frames[4].depth_m.any()
    holes = 1 - np.count_nonzero(frames[4].depth_m) / max(np.count_nonzero(base[4].depth_m), 1)
    assert 0.25 < holes < 0.8
    salt = np.mean(np.all(frames[6].rgb == 255, axis=2) | np.all(frames[6].rgb == 0, axis=2))
    assert 0.08 < salt < 0.15
    sharp = lambda im: np.abs(np.diff(im.astype(np.float32), axis=1)).mean()
    assert sharp(frames[8].rgb) < 0.5 * sharp(base[8].rgb)
    np.testing.assert_array_equal(frames[10].depth_m, base[11].depth_m)  # clamped at the last frame
    np.testing.assert_array_equal(frames[10].rgb, base[10].rgb)


def test_cli_writes_tum_copy_with_ground_truth_and_is_deterministic(tmp_path, redkitchen):
    args = ["--fault", "drop:0.25", "--fault", "kidnap:10@20", "--set", "source.max_frames=60", "--seed", "3"]
    a, b = tmp_path / "a", tmp_path / "b"
    assert run_slam("perturb", redkitchen, a, *args).returncode == 0
    assert run_slam("perturb", redkitchen, b, *args).returncode == 0
    assert (a / "rgb.txt").read_text() == (b / "rgb.txt").read_text()
    src = open_source(a, load_config())
    assert len(src) < 50 and src.ground_truth is not None and len(src.ground_truth) == len(src)
    res = run_slam("perturb", redkitchen, tmp_path / "c", "--fault", "truncate:0.1")
    assert res.returncode == 2 and "bags" in res.stderr


@pytest.mark.parametrize("fault", ["corrupt:0.2@10-", "truncate:0.2@10-"])
def test_damaged_bag_messages_cost_frames_not_the_run(tmp_path, redkitchen, fault):
    out = tmp_path / "bad.bag"
    res = run_slam("perturb", redkitchen, out, "--format", "ros1", "--fault", fault, "--set", "source.max_frames=40")
    assert res.returncode == 0, res.stderr
    src = open_source(out, load_config())
    frames = list(src)
    assert 15 < len(frames) < 40 and src.skipped_frames == 40 - len(frames)
    assert any("frame skipped" in p for p in src.problems)
    assert [f.index for f in frames] == list(range(len(frames)))
