"""Two sessions of one synthetic house merged into one map (`slam run --map`), with the
ground-truth boxes as the detector (a `file:` detector): the second session joins the first's
frame, objects seen by both are one landmark each, a moved object is where it now stands."""

from __future__ import annotations

import json

import numpy as np
import pytest

from slam.evaluation.trajectory import evaluate_trajectory
from slam.maps import read_map
from slam.trajectory import read_tum

from .conftest import gt_detections, run_slam

# the project's classes and the generator's movable ones (slam/synth/changes.py)
NAMES = ("chair", "table", "sofa", "bed", "monitor", "cup", "bottle", "laptop", "plant", "book", "keyboard", "microwave",
         "oven", "sink", "refrigerator", "toilet", "clock", "vase", "box", "garbage bin", "lamp", "pillow")
CLASSES = f"semantics.classes=[{', '.join(NAMES)}]"


@pytest.fixture(scope="module")
def sessions(small_synth, tmp_path_factory):
    """Session 1 (the 200-frame walk) mapped; session 2 (200 frames, three objects moved) run on its map."""
    from slam.config import load_tools_config
    from slam.synth import write_sequence

    root = tmp_path_factory.mktemp("sessions")
    s2 = root / "s2"
    write_sequence(s2, load_tools_config(overrides=["synth.frames=200", "synth.session=2", "synth.moved=3"]).synth)
    runs = {}
    for name, seq, extra in (("m1", small_synth, ()), ("m12", s2, ("--map", root / "m1"))):
        det = gt_detections(seq, root / f"{name}_detections.json", classes=NAMES)
        r = run_slam("run", "--dataset", seq, "--detector", f"file:{det}", "--set", CLASSES, *extra, "--out", root / name)
        assert r.returncode == 0, r.stderr
        runs[name] = root / name
    return runs, s2


def test_the_second_session_is_merged_into_the_first_sessions_map(sessions):
    runs, _ = sessions
    report = json.loads((runs["m12"] / "report.json").read_text())
    prior = report["prior_map"]
    assert prior["merged"] and prior["landmarks"] >= 8 and prior["object_observations"] > 0
    merged = read_map(runs["m12"])
    assert {k.segment for k in merged.keyframes} == {0}
    assert len(merged.keyframes) == prior["keyframes"] + prior["session_keyframes"]


def test_objects_of_both_sessions_are_one_landmark_and_a_moved_one_is_at_its_new_place(sessions):
    runs, s2 = sessions
    doc = json.loads((runs["m12"] / "landmarks.json").read_text())
    first_new = json.loads((runs["m12"] / "report.json").read_text())["prior_map"]["keyframes"]
    both = [lm for lm in doc["landmarks"] if min(lm["keyframes"]) < first_new <= max(lm["keyframes"])]
    assert len(both) >= 3  # seen in session 1 and again in session 2: one landmark each
    c = np.array([lm["centroid_m"] for lm in doc["landmarks"]])
    for i, a in enumerate(doc["landmarks"]):  # no duplicates: no two landmarks of a class on one spot
        for j, b in enumerate(doc["landmarks"][:i]):
            assert a["class"] != b["class"] or np.linalg.norm(c[i] - c[j]) > 0.3, (a["id"], b["id"])
    # the moved garbage bin (session.json), in session 2's ground-truth frame
    change = next(o for o in json.loads((s2 / "session.json").read_text())["changed_objects"] if o["class"] == "garbage bin")
    S = evaluate_trajectory(read_tum(runs["m12"] / "trajectory.tum"), read_tum(s2 / "groundtruth.tum")).T_gt_est
    bins = [S[:3, :3] @ np.array(lm["box"]["centre_m"]) + S[:3, 3] for lm in doc["landmarks"] if lm["class"] == "garbage bin"]
    assert min(np.linalg.norm(b[:2] - np.array(change["new_centre_m"][:2])) for b in bins) < 0.15


def test_a_detector_of_other_classes_is_refused_before_anything_runs(sessions, tmp_path):
    runs, s2 = sessions
    det = gt_detections(s2, tmp_path / "det.json")  # the project's default classes, not the map's
    r = run_slam("run", "--map", runs["m1"], "--dataset", s2, "--detector", f"file:{det}", "--out", tmp_path / "out")
    assert r.returncode == 2 and "differ from the detector's" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
