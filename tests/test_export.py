"""landmarks.json and semantic_map.ply: written atomically, read back exactly (own reader and Open3D)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from slam.config import load_config
from slam.errors import InputError
from slam.export import (
    class_colours,
    export_semantics,
    read_landmarks_json,
    read_semantic_map_ply,
    write_semantic_map_ply,
)
from semantics.landmarks import LandmarkMap, ObjectObservation

CLASSES = ("chair", "table", "cup")


def _obs(kf_id, centre, class_id, size=(0.4, 0.2, 0.6)):
    g = (np.arange(5) + 0.5) / 5 - 0.5
    pts = np.stack(np.meshgrid(g, g, g), axis=-1).reshape(-1, 3) * np.array(size) + np.asarray(centre, float)
    d = np.full(4, 0.05)
    d[class_id] = 0.85
    return ObjectObservation(kf_id, class_id, 0.8, -1, np.zeros(4), pts, pts.mean(axis=0), d, np.full(3, 0.03))


def _landmarks():
    cfg = load_config(overrides=["landmarks.up_axis=z", "landmarks.min_observations=2"]).landmarks
    lmap = LandmarkMap(cfg, CLASSES)
    poses = {0: np.eye(4), 1: np.eye(4)}
    for k in (0, 1):
        lmap.update(k, [_obs(k, (1.0, 2.0, 0.5), 0), _obs(k, (-1.0, 0.5, 0.4), 1, size=(1.2, 0.8, 0.05))], poses)
    return lmap.landmarks()


def test_landmarks_json_round_trip(tmp_path):
    lms = _landmarks()
    assert len(lms) == 2
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 0.5]])
    dist = np.array([[0.1, 0.1, 0.1, 0.7], [0.7, 0.1, 0.1, 0.1]])
    lj, ply = export_semantics(tmp_path, lms, pts, dist, CLASSES, up_axis="z", keyframe_stamps_s={0: 10.0, 1: 10.5})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["landmarks.json", "semantic_map.ply"]  # no temp files
    doc = json.loads(lj.read_text())
    assert doc["frame"].startswith("world frame of trajectory.tum") and doc["up_axis"] == "z"
    assert doc["classes"] == ["chair", "table", "cup", "background"]
    first = doc["landmarks"][0]
    assert first["class"] == "chair" and first["observations"] == 2 and first["keyframes"] == [0, 1]
    assert first["keyframe_stamps_s"] == [10.0, 10.5]
    assert sum(first["class_distribution"].values()) == pytest.approx(1.0, abs=1e-5)
    back = read_landmarks_json(lj)
    for lm, rec in zip(lms, back):
        assert rec.id == lm.id and rec.class_name == lm.class_name and rec.keyframes == lm.keyframes
        np.testing.assert_allclose(rec.centroid_m, lm.centroid_m, atol=1e-6)
        np.testing.assert_allclose(rec.covariance_m2, lm.covariance_m2, atol=1e-9)
        np.testing.assert_allclose(rec.box_rotation, lm.rotation, atol=1e-7)
        np.testing.assert_allclose(rec.box_size_m, lm.extent_m, atol=1e-6)
        assert rec.yaw_rad == pytest.approx(lm.yaw_rad, abs=1e-6)
    # the table's box is flat: the up axis (z) is its third axis and its height is ~5 cm
    table = back[1]
    np.testing.assert_allclose(table.box_rotation[:, 2], [0, 0, 1], atol=1e-9)
    assert table.box_size_m[2] < 0.06 and 0.9 < table.box_size_m[0] < 1.0  # 5 points over 1.2 m: 0.96 m
    # yaw as in objects.json: the first box axis' angle from world x about z
    assert table.yaw_rad == pytest.approx(np.arctan2(table.box_rotation[1, 0], table.box_rotation[0, 0]), abs=1e-6)
    assert abs(table.box_rotation[0, 0]) == pytest.approx(1.0)  # its long side is along x


def test_semantic_map_ply_round_trip_and_open3d(tmp_path):
    rng = np.random.default_rng(0)
    pts = rng.uniform(-3, 3, (500, 3))
    dist = rng.dirichlet(np.ones(4), 500)
    path = tmp_path / "semantic_map.ply"
    write_semantic_map_ply(path, pts, dist, CLASSES)
    m = read_semantic_map_ply(path)
    assert m.class_names == ("chair", "table", "cup", "background")
    np.testing.assert_allclose(m.points_m, pts, atol=1e-6)  # float32
    np.testing.assert_array_equal(m.class_ids, dist.argmax(axis=1))
    np.testing.assert_allclose(m.confidence, dist.max(axis=1), atol=1e-7)
    np.testing.assert_array_equal(m.rgb, class_colours(3)[dist.argmax(axis=1)])
    assert len({tuple(c) for c in class_colours(3)}) == 4
    import open3d as o3d

    pc = o3d.io.read_point_cloud(str(path))
    np.testing.assert_allclose(np.asarray(pc.points), pts, atol=1e-6)
    np.testing.assert_allclose(np.asarray(pc.colors), m.rgb / 255.0, atol=1e-6)
    # an empty map is a valid file too
    write_semantic_map_ply(path, np.zeros((0, 3)), np.zeros((0, 4)), CLASSES)
    assert len(read_semantic_map_ply(path).points_m) == 0


def test_bad_files_are_input_errors(tmp_path):
    bad = tmp_path / "landmarks.json"
    bad.write_text('{"format": "something else", "landmarks": []}')
    with pytest.raises(InputError, match="not a landmarks file"):
        read_landmarks_json(bad)
    bad.write_text('{"format": "semantic-slam landmarks", "landmarks": [{"id": 1}]}')
    with pytest.raises(InputError, match=r"landmarks\[0\]"):
        read_landmarks_json(bad)
    ply = tmp_path / "semantic_map.ply"
    write_semantic_map_ply(ply, np.zeros((3, 3)), np.full((3, 4), 0.25), CLASSES)
    ply.write_bytes(ply.read_bytes()[:-5])  # truncated
    with pytest.raises(InputError, match="do not agree"):
        read_semantic_map_ply(ply)
    with pytest.raises(InputError, match="does not exist"):
        read_semantic_map_ply(tmp_path / "missing.ply")
