"""Localisation from object landmarks alone (`slam localize --landmarks`): the constellation
matcher on synthetic point sets (a known rigid transform recovered with and without up, another
arrangement refused, classes telling apart two copies of one arrangement, a symmetric map
refused as ambiguous), and one end-to-end CLI run on a small synthetic house."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from slam.localize.constellation import (Constellation, MatchParams, chance_probabilities, match_constellation,
                                         pose_covariance)
from tests.conftest import run_slam

CLASSES = ("chair", "table", "lamp", "sofa", "picture", "box")
UP = np.array([0.0, 0.0, 1.0])


def _house(seed: int, n: int = 24, classes=CLASSES) -> Constellation:
    """n landmarks in a 10 x 6 x 2 m house (z up), random classes and positions."""
    rng = np.random.default_rng(seed)
    c = rng.uniform([0, 0, 0.2], [10, 6, 2.0], (n, 3))
    return Constellation(np.arange(n) + 100, tuple(rng.choice(classes, n)), c, np.tile(np.eye(3) * 0.02**2, (n, 1, 1)), UP)


def _T(yaw_deg: float, tilt_deg: float, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("zx", [yaw_deg, tilt_deg], degrees=True).as_matrix()
    T[:3, 3] = t
    return T


def _local(map_: Constellation, idx, T_map_local: np.ndarray, noise_m: float, seed: int = 1, classes=None) -> Constellation:
    """Map landmarks `idx` seen in a local frame: p_local = T_map_local^-1 p_map + noise, the
    local up is the map's z seen from there; new ids 0.."""
    rng = np.random.default_rng(seed)
    T_local_map = np.linalg.inv(T_map_local)
    p = map_.centroids_m[idx] @ T_local_map[:3, :3].T + T_local_map[:3, 3] + rng.normal(0, noise_m, (len(idx), 3))
    cls = tuple(map_.classes[i] for i in idx) if classes is None else tuple(classes)
    return Constellation(np.arange(len(idx)), cls, p, np.tile(np.eye(3) * noise_m**2, (len(idx), 1, 1)), T_local_map[:3, :3] @ UP)


def _pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    d = np.linalg.inv(T_true) @ T_est
    return float(np.linalg.norm(d[:3, 3])), float(np.rad2deg(np.linalg.norm(Rotation.from_matrix(d[:3, :3]).as_rotvec())))


@pytest.mark.parametrize("use_up", [True, False])
def test_known_rigid_transform_is_recovered(use_up):
    """6 of 24 map landmarks seen from a frame turned 130 deg about up and tilted 12 deg, 3 cm
    centroid noise: localised on all 6 with the right map ids; T_map_local within 5 cm and 1.5
    deg, with up (2 points + up) and without (triplets); the pose covariance is positive definite
    and its position sigma of the order of the noise."""
    map_ = _house(0)
    idx = [2, 5, 7, 11, 13, 20]
    T_true = _T(130.0, 12.0, [4.0, 2.5, 1.1])
    local = _local(map_, idx, T_true, 0.03)
    res = match_constellation(local, map_, MatchParams(use_up=use_up))
    assert res.localised, res.reason
    assert sorted(map_.ids[j] for _, j in res.best.pairs) == sorted(map_.ids[idx])
    assert all(map_.ids[j] == map_.ids[idx[i]] for i, j in res.best.pairs)
    dt, dr = _pose_error(res.best.T_map_local, T_true)
    assert dt < 0.05 and dr < 1.5
    assert res.best.rms_m < 0.08 and res.hypotheses > 0
    cov = pose_covariance(res.best, local, map_, MatchParams(use_up=use_up), T_true)
    assert cov.shape == (6, 6) and np.all(np.linalg.eigvalsh(cov) > 0)
    assert 0.005 < np.sqrt(np.diag(cov)[:3]).max() < 0.2


def test_another_arrangement_is_refused():
    """The constellation of another house (another seed, same classes) matches no placement of
    3 landmarks within the residual bound: not localised, for each of 5 local views."""
    map_ = _house(0)
    other = _house(7)
    for k in range(5):
        idx = np.random.default_rng(k).choice(len(other), 6, replace=False)
        res = match_constellation(_local(other, idx, _T(40.0 * k, 5.0, [1.0, 2.0, 0.5]), 0.03, seed=k), map_)
        assert not res.localised, (k, res.best.n_matched, res.best.rms_m)


def test_classes_tell_two_copies_of_one_arrangement_apart():
    """The map holds one arrangement twice, 5 m apart, once as chair/table/lamp/sofa and once as
    picture/box/picture/box: a local view with the second copy's classes is placed on the second
    copy; with classes no map arrangement holds it is refused."""
    base = np.array([[0.0, 0.0, 0.5], [1.2, 0.3, 0.8], [0.4, 1.5, 1.6], [1.8, 1.4, 0.4]])
    c = np.concatenate([base + [1.0, 1.0, 0.0], base + [6.0, 1.0, 0.0]])
    classes = ("chair", "table", "lamp", "sofa", "picture", "box", "picture", "box")
    map_ = Constellation(np.arange(8) + 10, classes, c, np.tile(np.eye(3) * 1e-4, (8, 1, 1)), UP)
    T_true = _T(-70.0, 8.0, [6.5, 1.5, 1.0])
    res = match_constellation(_local(map_, [4, 5, 6, 7], T_true, 0.02), map_)
    assert res.localised, res.reason
    assert sorted(int(map_.ids[j]) for _, j in res.best.pairs) == [14, 15, 16, 17]
    assert _pose_error(res.best.T_map_local, T_true)[0] < 0.05
    wrong = _local(map_, [4, 5, 6, 7], T_true, 0.02, classes=("sofa", "sofa", "chair", "chair"))
    assert not match_constellation(wrong, map_).localised


def test_a_repeated_arrangement_is_ambiguous():
    """Both copies of the arrangement carry the same classes: two placements match 4 landmarks
    each, no margin, refused as ambiguous (and with min_margin 0 it is taken)."""
    base = np.array([[0.0, 0.0, 0.5], [1.2, 0.3, 0.8], [0.4, 1.5, 1.6], [1.8, 1.4, 0.4]])
    c = np.concatenate([base + [1.0, 1.0, 0.0], base + [6.0, 1.0, 0.0]])
    map_ = Constellation(np.arange(8), ("chair", "table", "lamp", "sofa") * 2, c, np.tile(np.eye(3) * 1e-4, (8, 1, 1)), UP)
    local = _local(map_, [0, 1, 2, 3], _T(30.0, 0.0, [1.0, 1.0, 1.0]), 0.02)
    res = match_constellation(local, map_)
    assert not res.localised and "ambiguous" in res.reason and res.second_support == 4
    assert match_constellation(local, map_, MatchParams(min_margin=0)).localised


def test_common_classes_weigh_less_than_rare_ones():
    """A map of 27 pictures and one sofa, bed and tv: three pictures placed right are refused as
    possible chance (log10 NFA above 0), the sofa, bed and tv placed right are localised; a
    picture's chance probability is 27 times the sofa's."""
    rng = np.random.default_rng(5)
    c = rng.uniform([0, 0, 0.3], [10, 6, 2.0], (30, 3))
    classes = ("picture",) * 27 + ("sofa", "bed", "tv")
    map_ = Constellation(np.arange(30), classes, c, np.tile(np.eye(3) * 1e-4, (30, 1, 1)), UP)
    T_true = _T(75.0, 6.0, [5.0, 3.0, 1.2])
    pictures = match_constellation(_local(map_, [3, 9, 14], T_true, 0.02), map_)
    assert not pictures.localised and "chance" in pictures.reason and pictures.best.n_matched == 3
    rare = match_constellation(_local(map_, [27, 28, 29], T_true, 0.02), map_)
    assert rare.localised, rare.reason
    assert rare.best.log10_nfa < 0.0 < pictures.best.log10_nfa
    chance = chance_probabilities(map_, MatchParams(), True)
    assert chance["picture"] == pytest.approx(27 * chance["sofa"])


def test_free_space_marks_a_box_missing_only_where_the_depth_sees_through_it():
    """A 0.5 m box 2 m in front of 3 keyframes (looking along +z, a wall at 3.5 m): missing
    when the depth sees the wall through it; not when the depth meets it, nor when a screen at
    1 m hides it, nor when the depth has holes there; a chair-like box (its lower 60 % seen
    through) is not missing either. The placement T_map_local moves the box out of view: not
    missing (nothing tells)."""
    from slam.localize.visibility import Boxes, DepthView, FreeSpaceCheck
    from slam.types import CameraIntrinsics

    cam = CameraIntrinsics(100.0, 100.0, 49.5, 39.5, 100, 80)
    boxes = Boxes(np.array([[0.0, 0.0, 2.0]]), np.array([[0.5, 0.5, 0.5]]), np.eye(3)[None])
    poses = [np.eye(4), _T(0.0, 0.0, [0.1, 0.0, 0.0]), _T(0.0, 0.0, [-0.1, 0.0, 0.0])]

    def check(depth):
        return FreeSpaceCheck(tuple(DepthView(T, depth) for T in poses), cam).missing(boxes, np.eye(4))[0]

    wall = np.full((80, 100), 3.5, np.float32)
    assert check(wall)
    met = wall.copy()
    met[20:60, 25:75] = 2.0  # the box's pixels at its depth
    assert not check(met)
    screen = np.full((80, 100), 1.0, np.float32)
    assert not check(screen)
    assert not check(np.zeros((80, 100), np.float32))
    chair = wall.copy()
    chair[20:36, 25:75] = 2.0  # the upper 40 % of the box met, below seen through
    assert not check(chair)
    away = np.eye(4)
    away[:3, :3] = Rotation.from_euler("y", 180.0, degrees=True).as_matrix()  # turned round: behind every camera
    assert not FreeSpaceCheck(tuple(DepthView(T, wall) for T in poses), cam).missing(boxes, away)[0]


def test_a_placement_with_missing_landmarks_is_refused():
    """The right placement of 5 landmarks is refused when the free-space test says a sixth map
    landmark, unmatched, is missing there (and taken with max_missing 1)."""
    map_ = _house(0)
    T_true = _T(30.0, 4.0, [3.0, 2.0, 1.0])
    local = _local(map_, [1, 4, 8, 12, 16], T_true, 0.02)
    flag = np.zeros(len(map_), bool)
    flag[20] = True
    res = match_constellation(local, map_, missing=lambda T: flag)
    assert not res.localised and "missing" in res.reason and res.best.missing == [20]
    assert match_constellation(local, map_, MatchParams(max_missing=1), missing=lambda T: flag).localised


def test_too_few_matches_are_refused():
    """Two local landmarks fit any same-class pair: never localised with min_matches 3."""
    map_ = _house(0)
    res = match_constellation(_local(map_, [2, 5], _T(10.0, 0.0, [1.0, 1.0, 1.0]), 0.01), map_)
    assert not res.localised


# --- end to end ------------------------------------------------------------------------------------

OBJECT_CLASSES = ("bathtub,bed,bookshelf,box,chair,counter,desk,door,dresser,garbage bin,lamp,monitor,"
                  "night stand,pillow,sink,sofa,table,tv,toilet,picture")


def _file_detector(seq: Path, tmp: Path) -> list[str]:
    """The generator's boxes as a file: detector (score 0.9, the synthetic classes as the
    project's), and the --set options that make them the classes."""
    doc = json.loads((seq / "boxes.json").read_text())
    frames = [{"stamp_s": f["stamp_s"], "boxes": [
        {"xyxy": [b["box_xyxy"][0], b["box_xyxy"][1], b["box_xyxy"][2] + 1, b["box_xyxy"][3] + 1], "score": 0.9, "class": b["class"]}
        for b in f["boxes"]]} for f in doc["frames"]]
    (tmp / "detections.json").write_text(json.dumps({"frames": frames}))
    (tmp / "class_map.yaml").write_text("coco_to_project: {person: null}\n")
    return ["--detector", f"file:{tmp / 'detections.json'}", "--set", f"semantics.classes=[{OBJECT_CLASSES}]",
            "--set", f"semantics.class_map={tmp / 'class_map.yaml'}"]


def test_cli_localises_from_landmarks_and_refuses_another_arrangement(tmp_path):
    """A 120-frame house at 320 x 240 is mapped with the generator's boxes; `slam localize
    --landmarks --frames 60:120` (its first 3 s: 45 frames) finds its keyframes within 25 cm and 10 deg of the ground
    truth (in the map's frame), on at least 3 landmarks; against the same landmarks with their
    centroids shuffled it says "not localised" and writes no poses.tum; a missing landmarks
    file, a file that is not one and a missing detector are one-line errors (exit 2)."""
    from slam.config import load_tools_config
    from slam.evaluation.localisation import map_alignment
    from slam.se3 import rotation_angle_deg
    from slam.synth import write_sequence
    from slam.trajectory import read_tum

    seq = tmp_path / "seq"
    write_sequence(seq, load_tools_config(overrides=["synth.frames=120", "synth.width_px=320", "synth.height_px=240",
                                               "synth.fx_px=262.5", "synth.fy_px=262.5"]).synth)
    det = _file_detector(seq, tmp_path)
    r = run_slam("run", "--dataset", seq, "--out", tmp_path / "map", *det)
    assert r.returncode == 0, r.stderr
    landmarks = tmp_path / "map" / "landmarks.json"
    r = run_slam("localize", "--landmarks", landmarks, "--dataset", seq, "--frames", "60:120", "--out", tmp_path / "loc", *det)
    assert r.returncode == 0, r.stderr
    assert "localised on" in r.stdout
    rep = json.loads((tmp_path / "loc" / "report.json").read_text())
    assert rep["localised"] and rep["matched"] >= 3 and rep["frames"] == 45  # 3 s at 15 Hz of the 60 frames
    assert rep["residual_rms_m"] <= 0.2 and len(rep["matches"]) == rep["matched"]
    map_ids = {lm["id"]: lm["class"] for lm in json.loads(landmarks.read_text())["landmarks"]}
    assert all(map_ids[m["map_id"]] == m["class"] for m in rep["matches"])
    assert len(rep["pose"]["covariance"]) == 6 and rep["pose"]["yaw_sigma_deg"] > 0
    T_gt_map = map_alignment(read_tum(tmp_path / "map" / "trajectory.tum"), read_tum(tmp_path / "map" / "groundtruth.tum"))
    est, gt = read_tum(tmp_path / "loc" / "poses.tum"), read_tum(tmp_path / "loc" / "groundtruth.tum")
    assert len(est) == rep["keyframes"] == len(gt) >= 2
    T = np.einsum("ij,njk->nik", T_gt_map, est.T_world_cam)
    assert np.linalg.norm(T[:, :3, 3] - gt.positions_m, axis=1).max() < 0.25
    assert rotation_angle_deg(np.einsum("nji,njk->nik", T[:, :3, :3], gt.T_world_cam[:, :3, :3])).max() < 10.0

    doc = json.loads(landmarks.read_text())  # another arrangement of the same objects
    perm = np.random.default_rng(3).permutation(len(doc["landmarks"]))
    cents = [doc["landmarks"][i]["centroid_m"] for i in perm]
    for lm, c in zip(doc["landmarks"], cents):
        lm["centroid_m"] = c
    (tmp_path / "shuffled").mkdir()  # the results folder never lies beside the landmarks file
    (tmp_path / "shuffled" / "landmarks.json").write_text(json.dumps(doc))
    r = run_slam("localize", "--landmarks", tmp_path / "shuffled" / "landmarks.json", "--dataset", seq, "--frames", "60:120",
                 "--out", tmp_path / "neg", *det)
    assert r.returncode == 0, r.stderr
    assert "not localised" in r.stdout and not (tmp_path / "neg" / "poses.tum").exists()
    rep = json.loads((tmp_path / "neg" / "report.json").read_text())
    assert not rep["localised"] and rep["reason"] and "pose" not in rep

    for bad, problem in ((tmp_path / "shuffled" / "missing.json", "landmarks file does not exist"),
                         (tmp_path / "loc" / "report.json", "not a landmarks file")):
        r = run_slam("localize", "--landmarks", bad, "--dataset", seq, "--out", tmp_path / "bad", *det)
        assert r.returncode == 2 and problem in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = run_slam("localize", "--landmarks", landmarks, "--dataset", seq, "--out", tmp_path / "bad")
    assert r.returncode == 2 and "needs a detector" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
