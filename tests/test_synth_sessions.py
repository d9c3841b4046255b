"""Sessions of one synthetic house (synth.session, synth.moved, synth.removed): the same house and
world frame, another walk that sees what session 1 saw, other lights and noise, objects moved to
free floor spots or removed (and listed), and session 1 exactly as before sessions existed."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from slam.config import load_config, load_tools_config
from slam.errors import InputError
from slam.sources import open_dataset
from slam.synth import write_sequence
from slam.synth.camera_path import pose_from_angles
from slam.synth.changes import MOVABLE_CLASSES
from slam.synth.layout import walk_zone
from slam.synth.render import Renderer
from slam.synth.stream import SynthStream
from slam.synth.writer import frame_rng, make_world, synth_camera

REPO = Path(__file__).resolve().parents[1]
TINY = dict(frames=3, width_px=80, height_px=60, fx_px=65.625, fy_px=65.625, texture_size_px=64)

# Digests of the TINY session-1 files (images: of their decoded pixels) as the generator wrote them
# before sessions existed (main at 9a690f1), the colour image as generator version 2 renders it (rays
# rotated without BLAS, the same on every x86 CPU; version 1's rgb/000002.png was b6c0905a57ccd87c
# with an AVX2 OpenBLAS, 18fd2f100bddf548 with another kernel). A deliberate change of the
# generator's output bumps GENERATOR_VERSION and these.
FIRST_SESSION_DIGESTS = {
    "groundtruth.tum": "9c016312eda309b4",
    "objects.json": "4caca57ec387fc81",
    "boxes.json": "b25b05bc1e8c8199",
    "scene.ply": "b7de49a676cd3e79",
    "revisits.csv": "6c8c0a069dbf3a84",
    "rgb/000002.png": "18fd2f100bddf548",
    "depth/000002.png": "9b0aa45561973913",
    "masks/instance/000002.png": "97f9ce2a4c38b98f",
    "masks/class/000002.png": "245060c6ed74b989",
}


def tiny(**kw):
    return load_tools_config().synth.model_copy(update={**TINY, **kw})


def _digest(path: Path) -> str:
    data = cv2.imread(str(path), cv2.IMREAD_UNCHANGED).tobytes() if path.suffix == ".png" else path.read_bytes()
    return hashlib.sha256(data).hexdigest()[:16]


def _ply_faces(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (n,3) m, faces with fields i (3 vertex ids) and inst) of a scene.ply."""
    raw = path.read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    head = raw[:end].decode()
    nv = int(head.split("element vertex ")[1].split()[0])
    nf = int(head.split("element face ")[1].split()[0])
    va = np.frombuffer(raw, np.dtype([("p", "<f4", 3), ("c", "u1", 3)]), nv, end)
    fa = np.frombuffer(raw, np.dtype([("n", "u1"), ("i", "<i4", 3), ("inst", "<i4"), ("cls", "u1")]), nf, end + va.nbytes)
    return va["p"].astype(np.float64), fa


@pytest.fixture(scope="module")
def sessions(tmp_path_factory) -> tuple[Path, Path]:
    """Session 1 and session 2 (3 moved, 2 removed objects) of the TINY house."""
    root = tmp_path_factory.mktemp("sessions")
    write_sequence(root / "s1", tiny())
    summary = write_sequence(root / "s2", tiny(session=2, moved=3, removed=2))
    assert summary.text().count("\n") == 1 and "session 2: moved " in summary.text()
    return root / "s1", root / "s2"


def test_first_session_is_the_generator_before_sessions(sessions):
    s1, _ = sessions
    assert {f: _digest(s1 / f) for f in FIRST_SESSION_DIGESTS} == FIRST_SESSION_DIGESTS
    assert not (s1 / "session.json").exists()
    assert "session" not in json.loads((s1 / "objects.json").read_text())
    config = json.loads((s1 / "synth.json").read_text())["config"]
    assert not {"session", "moved", "removed"} & set(config) and config["seed"] == 0


def test_sessions_share_the_house_and_world_frame_and_see_the_same_views():
    cfg = load_tools_config().synth.model_copy(update={"texture_size_px": 64})  # 360 frames at 15 Hz: poses only
    h1, st1, T1 = make_world(cfg)
    walks = {}
    for k in (2, 3):
        hk, stk, Tk = make_world(cfg.model_copy(update={"session": k}))
        for name in ("vertices_m", "triangles", "material", "u_axes", "instance", "class_id"):
            assert np.array_equal(getattr(hk.mesh, name), getattr(h1.mesh, name)), name
        assert np.array_equal(hk.atlas, h1.atlas)
        assert [(o.instance_id, o.class_name, tuple(o.box_centre_m)) for o in hk.objects] == [
            (o.instance_id, o.class_name, tuple(o.box_centre_m)) for o in h1.objects
        ]
        assert np.array_equal(stk, st1) and len(Tk) == 360
        c1, ck = T1[:, :3, 3], Tk[:, :3, 3]
        # another walk: it starts elsewhere and is elsewhere at most moments
        assert np.linalg.norm(ck[0] - c1[0]) > 0.5 and np.median(np.linalg.norm(ck - c1, axis=1)) > 0.5
        # ... in the same world frame, through the same room, at the same posture
        room = h1.rooms[0]
        assert np.all((ck[:, 0] > room.x0_m) & (ck[:, 0] < room.x0_m + room.width_m) & (np.abs(ck[:, 1]) < room.depth_m / 2))
        assert 1.1 < ck[:, 2].min() and ck[:, 2].max() < 1.5
        # ... seeing what session 1 saw: every frame has a session-1 frame within 0.5 m and 30 deg
        dist = np.linalg.norm(ck[:, None] - c1[None], axis=2)
        cosang = Tk[:, :3, 2] @ T1[:, :3, 2].T
        near = ((dist <= 0.5) & (cosang >= np.cos(np.deg2rad(30)))).any(axis=1)
        assert near.mean() >= 0.95, near.mean()
        # ... turning no faster than session 1 (deg per frame)
        turn = lambda T: np.degrees(np.arccos(np.clip(np.einsum("nij,nij->n", T[1:, :3, :3], T[:-1, :3, :3]) / 2 - 0.5, -1, 1)))  # noqa: E731
        assert turn(Tk).max() < 1.1 * turn(T1).max()
        walks[k] = ck
    assert np.linalg.norm(walks[2] - walks[3], axis=1).mean() > 0.3


def test_other_lights_and_noise_same_geometry():
    c1 = tiny(width_px=160, height_px=120, fx_px=131.25, fy_px=131.25)
    c2 = c1.model_copy(update={"session": 2})
    house, stamps, T = make_world(c1)
    r1, r2 = Renderer(house, synth_camera(c1), c1), Renderer(make_world(c2)[0], synth_camera(c2), c2)
    a = r1.render(T[1], 1.0, frame_rng(0, 1))
    b = r2.render(T[1], 1.0, frame_rng(0, 1, 2))
    assert np.array_equal(a.depth_clean_m, b.depth_clean_m) and np.array_equal(a.instance, b.instance)
    assert r1.lighting != r2.lighting
    assert np.abs(a.rgb.astype(float) - b.rgb.astype(float)).mean() > 3.0  # grey levels
    ok = (a.depth_m > 0) & (b.depth_m > 0)
    assert not np.array_equal(a.depth_m[ok], b.depth_m[ok])  # other noise


def test_moved_and_removed_objects_are_listed_and_moved(sessions):
    s1, s2 = sessions
    doc = json.loads((s2 / "session.json").read_text())
    assert doc["session"] == 2 and len(doc["moved_instance_ids"]) == 3 and len(doc["removed_instance_ids"]) == 2
    changes = {c["instance_id"]: c for c in doc["changed_objects"]}
    assert json.loads((s2 / "objects.json").read_text())["changed_objects"] == doc["changed_objects"]
    before = {o["instance_id"]: o for o in json.loads((s1 / "objects.json").read_text())["objects"]}
    after = {o["instance_id"]: o for o in json.loads((s2 / "objects.json").read_text())["objects"]}
    assert set(after) == set(before) - set(doc["removed_instance_ids"])
    rooms = json.loads((s1 / "objects.json").read_text())["rooms"]
    V, F = _ply_faces(s2 / "scene.ply")
    for i, c in changes.items():
        assert c["class"] in MOVABLE_CLASSES and c["class"] == before[i]["class"]
        assert c["old_centre_m"] == before[i]["box"]["centre_m"]
        if c["action"] == "removed":
            assert c["new_centre_m"] is None and not (F["inst"] == i).any()
            continue
        box = after[i]["box"]
        assert box["centre_m"] == c["new_centre_m"]
        assert np.linalg.norm(np.subtract(box["centre_m"], before[i]["box"]["centre_m"])[:2]) >= 0.5
        assert abs(box["centre_m"][2] - box["size_m"][2] / 2) < 1e-4  # on the floor
        verts = V[F["i"][F["inst"] == i].ravel()]
        R = np.array(box["rotation"])
        assert np.all(np.abs((verts - box["centre_m"]) @ R) <= np.array(box["size_m"]) / 2 + 2e-4)
        r = rooms[after[i]["room"]]
        assert r["x_min_m"] < verts[:, 0].min() and verts[:, 0].max() < r["x_max_m"]
        assert r["y_min_m"] < verts[:, 1].min() and verts[:, 1].max() < r["y_max_m"]
        for j, o in after.items():  # clear of every other standing object's box
            if j != i and o["box"]["centre_m"][2] - o["box"]["size_m"][2] / 2 < 0.05:
                Rj = np.array(o["box"]["rotation"])
                inside = np.all(np.abs((verts - o["box"]["centre_m"]) @ Rj) < np.array(o["box"]["size_m"]) / 2, axis=1)
                assert not inside.any(), (i, j)
    for i in set(after) - set(changes):  # every other object exactly where it was
        assert {k: v for k, v in after[i].items() if k != "frames_with_box"} == {k: v for k, v in before[i].items() if k != "frames_with_box"}
    # the stream renders the frames the folder holds
    frames = list(open_dataset(s2, load_config()))
    stream = SynthStream(tiny(session=2, moved=3, removed=2))
    assert np.array_equal(stream.render(2).rgb, frames[2].rgb) and "session=2" in str(stream.path)


def test_masks_show_a_moved_object_at_its_new_place():
    cfg = tiny(width_px=96, height_px=72, fx_px=78.75, fy_px=78.75, session=2, moved=2)
    h1, _, _ = make_world(tiny(width_px=96, height_px=72, fx_px=78.75, fy_px=78.75))
    h2, _, _ = make_world(cfg)
    cam = synth_camera(cfg)

    def texels(h, inst):  # texture coordinates (u, v) of the corners of an object's triangles
        tri = h.mesh.triangles[h.mesh.instance == inst]
        return [np.einsum("tkj,tj->tk", h.mesh.vertices_m[tri], ax[h.mesh.instance == inst, :3]) + ax[h.mesh.instance == inst, 3:]
                for ax in (h.mesh.u_axes, h.mesh.v_axes)]  # fmt: skip

    for ch in h2.changes:
        # the texture moved with the object: same texels at the same corners
        assert all(np.allclose(a, b, atol=1e-6) for a, b in zip(texels(h2, ch.instance_id), texels(h1, ch.instance_id)))
        # look at the new place from 1.2 m away and 1.0 m up, from the room's centre side
        target = ch.new_centre_m
        room_c = np.append(h2.rooms[ch.room].centre_xy, 0.0)
        d = (room_c - target)[:2] / np.linalg.norm((room_c - target)[:2])
        eye = np.array([target[0] + 1.2 * d[0], target[1] + 1.2 * d[1], 1.0])
        look = target - eye
        T = pose_from_angles(eye, np.arctan2(look[1], look[0]), np.arctan2(look[2], np.linalg.norm(look[:2])), 0.0)
        now = Renderer(h2, cam, cfg).render(T, 0.0, frame_rng(0, 0, 2)).instance
        then = Renderer(h1, cam, cfg).render(T, 0.0, frame_rng(0, 0)).instance
        centre = (slice(36 - 6, 36 + 7), slice(48 - 6, 48 + 7))  # 13x13 px around the new centre's image
        assert (now == ch.instance_id).sum() > 30 and (now[centre] == ch.instance_id).any()
        assert not (then[centre] == ch.instance_id).any()
        zones = walk_zone(h2.rooms[ch.room], cfg)  # the camera path stays free
        o = next(o for o in h2.objects if o.instance_id == ch.instance_id)
        for x0, y0, x1, y1 in zones:
            assert not (x0 < o.box_centre_m[0] < x1 and y0 < o.box_centre_m[1] < y1)


def test_bad_session_values_are_rejected(tmp_path):
    for ov in ("synth.session=0", "synth.moved=-1", "synth.removed=-2", "synth.session=two"):
        with pytest.raises(InputError, match=ov.split("=")[0]):
            load_config(overrides=[ov])
    with pytest.raises(InputError, match="only .* movable"):
        make_world(tiny(session=2, moved=40, removed=10))
    cmd = [sys.executable, "-m", "slam.cli", "synth", "--out", str(tmp_path / "x"), "--session", "0"]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "synth.session" in p.stderr
    assert not (tmp_path / "x").exists()
