"""The synthetic world generator checks its ground truth against itself: depth on the mesh, boxes
= mask bounding boxes, centroids inside oriented boxes, revisits that overlap, a realistic depth
noise and ORB corner count, determinism, and the TUM reader / bag writer / demo on its output."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import open3d as o3d
import pytest

from slam.config import load_config, load_configs, load_tools_config
from slam.sources import open_dataset
from slam.synth import write_sequence
from slam.synth.layout import CLASSES
from slam.synth.render import Renderer, depth_sigma_m, disparity_step_m
from slam.synth.revisits import find_revisits, revisit_events
from slam.synth.writer import frame_rng, make_world, synth_camera
from slam.trajectory import read_tum
from tests.conftest import small_synth_config

REPO = Path(__file__).resolve().parents[1]
THESIS_CLASSES = set(CLASSES[1:20])


def small_cfg(**kw):
    """320x240, 1 Hz (0.35 m between frames), so 24 frames walk both loops of the first room."""
    return small_synth_config(**{"fps_hz": 1.0, **kw})


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "seq"
    write_sequence(out, small_cfg())
    return out


def _read(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert img is not None, path
    return img


def test_tum_reader_yields_the_frames(seq):
    src = open_dataset(seq, load_config())
    assert src.format == "tum" and len(src) == 24
    assert (src.camera.width, src.camera.height, src.camera.fx) == (320, 240, 262.5)
    frames = list(src)
    assert [f.index for f in frames] == list(range(24))
    assert frames[3].rgb.shape == (240, 320, 3) and frames[3].depth_m.dtype == np.float32
    raw = _read(seq / "depth" / "000003.png")
    assert raw.dtype == np.uint16
    assert np.allclose(frames[3].depth_m, raw / 5000.0, atol=1e-6)
    assert 0.6 < (frames[3].depth_m > 0).mean() < 1.0  # mostly valid, some dropouts
    gt = src.ground_truth
    assert gt is not None and len(gt) == 24
    assert np.allclose(gt.stamps_s, [f.stamp_s for f in frames])
    assert read_tum(seq / "groundtruth.tum").T_world_cam.shape == (24, 4, 4)
    classes = (seq / "classes.txt").read_text().split("\n")
    assert classes[2] == "2 bed" and classes[20] == "20 wall"


def test_depth_backprojected_with_gt_pose_lies_on_the_mesh(seq):
    cfg = small_cfg()
    mesh = o3d.io.read_triangle_mesh(str(seq / "scene.ply"))
    assert len(mesh.triangles) > 1000
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    src = open_dataset(seq, load_config())
    cam, gt = src.camera, src.ground_truth
    ratios = []
    for f in src:
        if f.index % 4:
            continue
        v, u = np.nonzero(f.depth_m > 0)
        z = f.depth_m[v, u].astype(np.float64)
        P = np.stack([(u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z], 1)
        T = gt.T_world_cam[f.index]
        Pw = P @ T[:3, :3].T + T[:3, 3]
        d = scene.compute_distance(o3d.core.Tensor(Pw.astype(np.float32))).numpy()
        # distance to the surface <= depth error; the error is noise plus half a disparity step
        bound = depth_sigma_m(z, cfg) + disparity_step_m(z, cam.fx, cfg) / 2 + 2e-4
        ratios.append(d / bound)
    r = np.concatenate(ratios)
    assert np.percentile(r, 50) < 1.0
    assert np.percentile(r, 99) < 3.5
    assert np.mean(r < 5.0) > 0.999


def test_boxes_are_the_bounding_boxes_of_the_instance_masks(seq):
    cfg = small_cfg()
    doc = json.loads((seq / "boxes.json").read_text())
    assert len(doc["frames"]) == 24
    n_boxes = 0
    for fr in doc["frames"]:
        inst = _read(seq / "masks" / "instance" / f"{fr['index']:06d}.png")
        cls = _read(seq / "masks" / "class" / f"{fr['index']:06d}.png")
        assert inst.dtype == np.uint16 and cls.dtype == np.uint8
        counts = np.bincount(inst.ravel())
        expected = {k for k in range(1, len(counts)) if counts[k] >= cfg.min_box_pixels}
        assert {b["instance_id"] for b in fr["boxes"]} == expected
        H, W = inst.shape
        for b in fr["boxes"]:
            ys, xs = np.nonzero(inst == b["instance_id"])
            assert b["box_xyxy"] == [xs.min(), ys.min(), xs.max(), ys.max()]
            assert b["pixels"] == len(xs)
            assert set(np.unique(cls[ys, xs])) == {b["class_id"]} and CLASSES[b["class_id"]] == b["class"]
            assert 0.0 < b["visible_fraction"] <= 1.0
            x0, y0, x1, y1 = b["box_xyxy"]
            if x0 == 0 or y0 == 0 or x1 == W - 1 or y1 == H - 1:
                assert b["truncated"], b  # visible at the border: it extends beyond the image
            n_boxes += 1
    assert n_boxes > 24
    # some objects are partly hidden by others, most are not
    vis = np.array([b["visible_fraction"] for fr in doc["frames"] for b in fr["boxes"]])
    assert (vis < 0.9).any() and np.median(vis) > 0.8


def test_object_centroids_and_mesh_lie_inside_their_oriented_boxes(seq):
    doc = json.loads((seq / "objects.json").read_text())
    objs = doc["objects"]
    assert len(THESIS_CLASSES & {o["class"] for o in objs}) >= 8
    # the PLY's faces carry instance ids: every vertex of an object lies in its box
    data = (seq / "scene.ply").read_bytes()
    head, body = data.split(b"end_header\n", 1)
    nv = int(head.split(b"element vertex ")[1].split(b"\n")[0])
    nf = int(head.split(b"element face ")[1].split(b"\n")[0])
    V = np.frombuffer(body[: nv * 15], dtype=np.dtype([("p", "<f4", 3), ("c", "u1", 3)]))["p"].astype(np.float64)
    F = np.frombuffer(body[nv * 15 :], dtype=np.dtype([("n", "u1"), ("i", "<i4", 3), ("inst", "<i4"), ("cls", "u1")]))
    assert len(F) == nf and (F["n"] == 3).all()
    sizes = {}
    for o in objs:
        R = np.array(o["box"]["rotation"])
        c = np.array(o["box"]["centre_m"])
        half = np.array(o["box"]["size_m"]) / 2
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-6)
        local = R.T @ (np.array(o["centroid_m"]) - c)
        assert np.all(np.abs(local) <= half + 1e-6), o
        verts = V[F["i"][F["inst"] == o["instance_id"]].ravel()]
        assert len(verts) > 0
        assert np.all(np.abs((verts - c) @ R) <= half + 2e-4), o["class"]
        assert set(F["cls"][F["inst"] == o["instance_id"]]) == {o["class_id"]}
        sizes.setdefault(o["class"], []).append(tuple(np.round(o["box"]["size_m"], 3)))
    # objects of one class differ in size
    multi = [v for v in sizes.values() if len(v) > 1]
    assert multi and any(len(set(v)) > 1 for v in multi)


def test_revisit_pairs_really_overlap(seq):
    cfg = small_cfg()
    rows = list(csv.DictReader(open(seq / "revisits.csv")))
    meta = json.loads((seq / "synth.json").read_text())
    assert len(meta["revisit_events"]) >= 2 and len(rows) == meta["revisit_pairs"]
    src = open_dataset(seq, load_config())
    cam, gt = src.camera, src.ground_truth
    depth = {f.index: f.depth_m for f in src}
    for row in rows:
        a, b = int(row["frame_a"]), int(row["frame_b"])
        assert float(row["stamp_b_s"]) - float(row["stamp_a_s"]) >= cfg.revisit_min_gap_s
        assert min(float(row["overlap_ab"]), float(row["overlap_ba"])) >= cfg.revisit_min_overlap
        # independent check at full resolution on the noisy depth images
        for p, q in ((a, b), (b, a)):
            v, u = np.nonzero(depth[p] > 0)
            z = depth[p][v, u].astype(np.float64)
            P = np.stack([(u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z], 1)
            Tp, Tq = gt.T_world_cam[p], gt.T_world_cam[q]
            Pq = ((P @ Tp[:3, :3].T + Tp[:3, 3]) - Tq[:3, 3]) @ Tq[:3, :3]
            zq = Pq[:, 2]
            front = zq > 0.1
            uq = np.rint(cam.fx * Pq[front, 0] / zq[front] + cam.cx).astype(int)
            vq = np.rint(cam.fy * Pq[front, 1] / zq[front] + cam.cy).astype(int)
            inside = (uq >= 0) & (uq < cam.width) & (vq >= 0) & (vq < cam.height)
            dq = depth[q][vq[inside], uq[inside]]
            tol = cfg.revisit_depth_tolerance_m + 3 * depth_sigma_m(zq[front][inside], cfg)
            shared = (dq > 0) & (np.abs(dq - zq[front][inside]) < tol)
            # noisy depth has holes the exact depth has not: allow 10 % fewer shared points
            assert shared.sum() / len(z) >= 0.9 * cfg.revisit_min_overlap, (a, b)


def test_default_sequence_path_and_revisits():
    cfg = load_tools_config().synth
    house, stamps, T = make_world(cfg)
    assert len(THESIS_CLASSES & {o.class_name for o in house.objects}) >= 8
    pos = T[:, :3, 3]
    assert 1.0 <= pos[:, 2].min() and pos[:, 2].max() <= 1.6
    speed = np.linalg.norm(np.diff(pos, axis=0), axis=1) * cfg.fps_hz
    assert 0.3 <= speed.min() and speed.max() <= 0.5
    fwd = T[:, :3, 2]
    pitch = np.rad2deg(np.arcsin(fwd[:, 2]))
    assert -16 < pitch.min() and pitch.max() < -4
    roll = np.rad2deg(np.arcsin(T[:, 2, 0]))  # the camera x axis' height: roll
    assert 0.5 < np.abs(roll).max() < 5
    yaw = np.unwrap(np.arctan2(fwd[:, 1], fwd[:, 0]))
    assert np.rad2deg(np.abs(np.diff(yaw))).max() * cfg.fps_hz < 60  # deg/s, smooth
    cam = synth_camera(cfg)
    r = Renderer(house, cam, cfg)
    grids = [r.depth_grid(T[k], cfg.revisit_stride_px) for k in range(cfg.frames)]
    pairs = find_revisits(T, stamps, grids, cam, cfg)
    events = revisit_events(pairs, stamps)
    assert len(events) >= 2
    # every revisit returns after at least 10 s (the loop-closure evaluation's time gap)
    assert all(stamps[e["first_frame"]] - stamps[e["earlier_frames"][0]] >= 10.0 for e in events)


def test_orb_finds_500_keypoints_per_default_frame():
    cfg = load_tools_config().synth
    assert (cfg.width_px, cfg.height_px) == (640, 480)
    house, stamps, T = make_world(cfg)
    r = Renderer(house, synth_camera(cfg), cfg)
    orb = cv2.ORB_create(nfeatures=1000)
    counts = []
    for k in range(0, cfg.frames, 36):
        out = r.render(T[k], float(stamps[k] - stamps[0]), frame_rng(cfg.seed, k))
        counts.append(len(orb.detect(cv2.cvtColor(out.rgb, cv2.COLOR_RGB2GRAY), None)))
    assert np.mean(counts) >= 500, counts


def test_depth_noise_matches_the_model():
    cfg = small_cfg(depth_subpixel=0, depth_edge_dropout_prob=0.0, depth_random_dropout_prob=0.0)
    house, stamps, T = make_world(cfg)
    r = Renderer(house, synth_camera(cfg), cfg)
    res, zs = [], []
    for k in range(0, 24, 3):
        out = r.render(T[k], 0.0, frame_rng(cfg.seed, k))
        ok = out.depth_m > 0
        res.append((out.depth_m - out.depth_clean_m)[ok])
        zs.append(out.depth_clean_m[ok])
        # no depth where the exact depth is beyond the range limits
        far = out.depth_clean_m > cfg.depth_max_range_m + 0.05
        assert not (out.depth_m[far] > 0).any()
    res, zs = np.concatenate(res).astype(np.float64), np.concatenate(zs).astype(np.float64)
    assert abs(np.mean(res / depth_sigma_m(zs, cfg))) < 0.02
    for lo, hi in ((0.8, 1.5), (1.5, 2.5), (2.5, 4.0)):
        sel = (zs >= lo) & (zs < hi)
        assert sel.sum() > 2000
        measured = res[sel].std()
        predicted = np.sqrt(np.mean(depth_sigma_m(zs[sel], cfg) ** 2))
        assert abs(measured / predicted - 1) < 0.05, (lo, hi, measured, predicted)
    # with quantisation every depth lies on the disparity grid: fb * N / z is an integer
    cfg_q = small_cfg()
    rq = Renderer(house, synth_camera(cfg_q), cfg_q)
    out = rq.render(T[5], 0.0, frame_rng(cfg_q.seed, 5))
    z = out.depth_m[out.depth_m > 0].astype(np.float64)
    steps = cfg_q.fx_px * cfg_q.depth_baseline_m * cfg_q.depth_subpixel / z
    assert np.abs(steps - np.rint(steps)).max() < 1e-3
    assert len(np.unique(z)) < 0.2 * len(z)
    # dropouts at grazing incidence, edges and random pixels leave 0.5-25 % of hits without depth
    hit = out.depth_clean_m > 0
    frac = 1 - (out.depth_m > 0).sum() / hit.sum()
    assert 0.005 < frac < 0.25


def test_same_seed_same_bytes_other_seed_other_house(tmp_path):
    cfg = small_cfg(frames=4, width_px=160, height_px=120, fx_px=131.25, fy_px=131.25)
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    write_sequence(a, cfg)
    write_sequence(b, cfg)
    write_sequence(c, cfg.model_copy(update={"seed": 7}))
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert len(files) == 4 * 4 + 11
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    assert (a / "objects.json").read_bytes() != (c / "objects.json").read_bytes()
    assert (a / "scene.ply").read_bytes() != (c / "scene.ply").read_bytes()
    assert (a / "rgb" / "000000.png").read_bytes() != (c / "rgb" / "000000.png").read_bytes()


def test_cli_synth_writes_a_sequence_and_a_bag(tmp_path):
    pytest.importorskip("slam.sources.bag_writer")
    out = tmp_path / "s"
    cmd = [sys.executable, "-m", "slam.cli", "synth", "--out", str(out), "--frames", "3", "--seed", "3", "--rooms", "1",
           "--set", "synth.width_px=160", "--set", "synth.height_px=120", "--set", "synth.fx_px=131.25",
           "--set", "synth.fy_px=131.25", "--bag", str(tmp_path / "s.bag")]  # fmt: skip
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    assert p.returncode == 0, p.stderr
    assert "3 frames" in p.stdout and (out / "rgb" / "000002.png").exists()
    meta = json.loads((out / "synth.json").read_text())
    assert meta["config"]["seed"] == 3 and meta["config"]["rooms"] == 1
    from slam.sources import open_bag

    bag = open_bag(tmp_path / "s.bag", load_config())
    frames = list(bag)
    assert len(frames) == 3
    ds = list(open_dataset(out, load_config()))
    assert np.array_equal(frames[1].rgb, ds[1].rgb)
    # a second run refuses the non-empty folder: one error line, exit status 2
    p = subprocess.run(cmd[:6], capture_output=True, text=True, cwd=REPO)
    assert p.returncode == 2 and p.stderr.startswith("error: ") and "not empty" in p.stderr


def test_demo_generates_caches_and_evaluates(tmp_path, monkeypatch):
    from slam.demo import run_demo

    monkeypatch.setenv("SLAM_CACHE_DIR", str(tmp_path / "cache"))
    cfg = load_configs(overrides=["synth.frames=30", "synth.width_px=320", "synth.height_px=240",
                                  "synth.fx_px=262.5", "synth.fy_px=262.5"])  # fmt: skip
    table = run_demo(tmp_path / "demo", *cfg)
    assert "generated" in table and "30 frames" in table
    assert (tmp_path / "demo" / "sequence" / "boxes.json").exists()
    assert (tmp_path / "demo" / "run" / "report.json").exists()
    if (tmp_path / "demo" / "run" / "trajectory.tum").exists():
        assert "ATE RMSE" in table
    again = run_demo(tmp_path / "demo", *cfg)
    assert "cached" in again


def test_bare_wall_stretch_has_no_features():
    cfg = small_cfg(bare_wall_s=4.0)
    house, stamps, T = make_world(cfg)
    r = Renderer(house, synth_camera(cfg), cfg)
    orb = cv2.ORB_create(nfeatures=1000)
    counts = {}
    for k in (1, 5, 6, 10):
        out = r.render(T[k], 0.0, frame_rng(cfg.seed, k))
        counts[k] = len(orb.detect(cv2.cvtColor(out.rgb, cv2.COLOR_RGB2GRAY), None))
        if k in (5, 6):  # looking straight at the bare wall: nothing but wall, and depth
            assert set(np.unique(out.class_id)) <= {CLASSES.index("wall"), CLASSES.index("floor")}
            assert (out.depth_m > 0).mean() > 0.9
    assert counts[5] < 20 and counts[6] < 20, counts
    assert counts[1] > 150 and counts[10] > 150, counts
