"""Writes a synthetic sequence folder: TUM-style frames plus every piece of ground truth (docs/synthetic.md).

The folder is written under a temporary name next to `out` and renamed when complete, so a
reader never sees half a sequence. A session other than the first (`synth.session` >= 2, or
objects moved or removed) also writes `session.json`; the first session's files are those of
the generator before sessions existed. Nothing in it depends on the time or the machine: the same
configuration and seed give byte-identical files.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import yaml

from slam.errors import InputError
from slam.synth.camera_path import camera_path, session_walk
from slam.synth.changes import change_objects
from slam.synth.layout import CLASSES, House, build_house
from slam.synth.render import Renderer, session_lighting
from slam.synth.revisits import find_revisits, revisit_events
from slam.trajectory import format_tum
from slam.atomic_files import write_text_atomic
from slam.types import CameraIntrinsics, Trajectory

GENERATOR_VERSION = 2  # bump whenever the files of a given configuration change (it keys the demo cache)


@dataclass(frozen=True)
class SynthSummary:
    out: Path
    frames: int
    objects: int
    classes: list[str]
    revisit_pairs: int
    revisit_events: int
    render_seconds: float
    total_seconds: float
    session: int = 1
    changes: tuple = ()  # changes.ObjectChange

    def text(self) -> str:
        line = (
            f"{self.frames} frames, {self.objects} objects of {len(self.classes)} classes, "
            f"{self.revisit_pairs} revisit pairs in {self.revisit_events} revisits; rendered at "
            f"{self.frames / max(self.render_seconds, 1e-9):.1f} frames/s, {self.total_seconds:.1f} s in all; "
            f"written to {self.out}"
        )
        if self.session == 1 and not self.changes:
            return line
        moved = ", ".join(f"{c.class_name} {c.instance_id}" for c in self.changes if c.action == "moved") or "none"
        removed = ", ".join(f"{c.class_name} {c.instance_id}" for c in self.changes if c.action == "removed") or "none"
        return f"{line}\nsession {self.session}: moved {moved}; removed {removed} (session.json)"


def synth_camera(cfg) -> CameraIntrinsics:
    """The generator's pinhole camera (principal point at the image centre)."""
    return CameraIntrinsics(cfg.fx_px, cfg.fy_px, (cfg.width_px - 1) / 2.0, (cfg.height_px - 1) / 2.0, cfg.width_px, cfg.height_px)


def is_first_session(cfg) -> bool:
    """Session 1 with nothing moved or removed: the files of the generator before sessions."""
    return cfg.session == 1 and cfg.moved == 0 and cfg.removed == 0


def _session_rng(seed: int, stream: int, session: int) -> np.random.Generator:
    return np.random.default_rng([seed, stream] if session == 1 else [seed, stream, session])


def make_world(cfg) -> tuple[House, np.ndarray, np.ndarray]:
    """(house, stamps_s, T_world_cam) of a configuration; all randomness from cfg.seed: the house
    from rng (seed, 0) whatever the session, the path of session K from (seed, 1[, K]) (no K for
    session 1), the objects moved or removed (house.changes) from (seed, 4, K)."""
    house = build_house(np.random.default_rng([cfg.seed, 0]), cfg)
    stamps, T = camera_path(house, cfg, _session_rng(cfg.seed, 1, cfg.session))
    change_objects(house, cfg, np.random.default_rng([cfg.seed, 4, cfg.session]), T)
    return house, stamps, T


def frame_rng(seed: int, index: int, session: int = 1) -> np.random.Generator:
    """The noise generator of one frame (independent of the order frames are rendered in)."""
    return np.random.default_rng([seed, 2, index] if session == 1 else [seed, 2, index, session])


def _png(path: Path, img: np.ndarray) -> None:
    if not cv2.imwrite(str(path), img):
        raise InputError(path, "could not write the image")


def write_ply(path: Path, house: House) -> None:
    """Binary PLY: vertices with colour, faces with their instance and class ids."""
    m = house.mesh
    V = m.vertices_m.astype("<f4")
    F = m.triangles.astype("<i4")
    mean_tex = house.atlas.reshape(len(house.atlas), -1, 3).mean(axis=1)
    tri_rgb = np.clip(mean_tex[m.material] * m.tint, 0, 255).astype(np.uint8)
    vrgb = np.zeros((len(V), 3), np.uint8)
    vrgb[F.ravel()] = np.repeat(tri_rgb, 3, axis=0)
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        "comment semantic-slam synthetic house, metres, z up\n"
        f"element vertex {len(V)}\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        f"element face {len(F)}\nproperty list uchar int vertex_indices\n"
        "property int instance\nproperty uchar class\nend_header\n"
    )
    vdt = np.dtype([("p", "<f4", 3), ("c", "u1", 3)])
    va = np.empty(len(V), vdt)
    va["p"], va["c"] = V, vrgb
    fdt = np.dtype([("n", "u1"), ("i", "<i4", 3), ("inst", "<i4"), ("cls", "u1")])
    fa = np.empty(len(F), fdt)
    fa["n"], fa["i"], fa["inst"], fa["cls"] = 3, F, m.instance, m.class_id.astype(np.uint8)
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(va.tobytes())
        fh.write(fa.tobytes())


def _objects_json(house: House, frames_seen: np.ndarray, session: dict | None = None) -> str:
    """objects.json; `session` (not for the first session) adds its number and changed objects."""
    objs = []
    for o in house.objects:
        objs.append(
            {
                "instance_id": o.instance_id,
                "class": o.class_name,
                "class_id": CLASSES.index(o.class_name),
                "room": o.room,
                "centroid_m": [round(float(x), 5) for x in o.centroid_m],
                "box": {
                    "centre_m": [round(float(x), 5) for x in o.box_centre_m],
                    "size_m": [round(float(x), 5) for x in o.box_size_m],
                    "rotation": [[round(float(x), 7) for x in row] for row in o.box_rotation],
                    "yaw_rad": round(float(np.arctan2(o.box_rotation[1, 0], o.box_rotation[0, 0])), 6),
                },
                "frames_with_box": int(frames_seen[o.instance_id]),
            }
        )
    rooms = [
        {"index": r.index, "kind": r.kind, "x_min_m": round(r.x0_m, 5), "x_max_m": round(r.x0_m + r.width_m, 5),
         "y_min_m": round(-r.depth_m / 2, 5), "y_max_m": round(r.depth_m / 2, 5), "height_m": r.height_m}
        for r in house.rooms
    ]  # fmt: skip
    doc = {
        "frame": "world: metres, z up, floor at z = 0 (the frame of groundtruth.tum)",
        "box_convention": "an object's points p satisfy |R^T (p - centre)| <= size / 2 per axis; R's columns are the box axes",
        "rooms": rooms,
        "objects": objs,
    }
    if session is not None:
        doc["session"] = session["session"]
        doc["changed_objects"] = session["changed_objects"]
    return json.dumps(doc, indent=1) + "\n"


def _session_doc(cfg, house: House) -> dict | None:
    """The content of session.json (None for the first session, which writes none)."""
    if is_first_session(cfg):
        return None
    walk = session_walk(cfg.session, _session_rng(cfg.seed, 1, cfg.session))
    return {
        "session": cfg.session,
        "seed": cfg.seed,
        "frame": "world: the frame of session 1 of this seed (same house, same objects.json rooms)",
        "camera_walk": {k: getattr(walk, k) for k in walk.__dataclass_fields__},
        "lighting": {k: getattr(session_lighting(cfg.seed, cfg.session), k) for k in ("azimuth0_deg", "gain_phase_rad", "gain_scale")},
        "changed_objects": [c.as_json() for c in house.changes],
        "moved_instance_ids": [c.instance_id for c in house.changes if c.action == "moved"],
        "removed_instance_ids": [c.instance_id for c in house.changes if c.action == "removed"],
    }


def _config_doc(cfg) -> dict:
    """The `synth` configuration for synth.json; the first session leaves out the session keys
    (session, moved, removed), so its synth.json is the one written before sessions existed."""
    doc = cfg.model_dump(mode="json")
    if is_first_session(cfg):
        for key in ("session", "moved", "removed"):
            doc.pop(key)
    return doc


def write_sequence(out: Path, cfg, *, overwrite: bool = False, progress: Callable[[int, int], None] | None = None) -> SynthSummary:
    """Render `cfg` (a SynthConfig) into the sequence folder `out`."""
    t_start = time.perf_counter()
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not overwrite:
        raise InputError(out, "exists and is not empty (use --overwrite to replace it)")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    for sub in ("rgb", "depth", "masks/instance", "masks/class"):
        (tmp / sub).mkdir(parents=True)

    house, stamps, T = make_world(cfg)
    cam = synth_camera(cfg)
    renderer = Renderer(house, cam, cfg)
    s = cfg.revisit_stride_px
    grids: list[np.ndarray] = []
    frames_json = []
    n_inst = max(o.instance_id for o in house.objects) + 1 if house.objects else 1
    frames_seen = np.zeros(n_inst + 1, np.int64)
    render_s = 0.0
    rgb_lines, depth_lines = [], []
    pool = ThreadPoolExecutor(max_workers=1)  # PNG encoding overlaps the next frame's rendering
    pending: list = []
    for k in range(cfg.frames):
        t0 = time.perf_counter()
        r = renderer.render(T[k], float(stamps[k] - stamps[0]), frame_rng(cfg.seed, k, cfg.session))
        boxes = renderer.boxes(T[k], r.instance)
        render_s += time.perf_counter() - t0
        name = f"{k:06d}.png"
        depth_u16 = np.clip(np.rint(r.depth_m.astype(np.float64) * 5000.0), 0, 65535).astype(np.uint16)
        for f in pending:
            f.result()
        pending = [
            pool.submit(_png, tmp / "rgb" / name, cv2.cvtColor(r.rgb, cv2.COLOR_RGB2BGR)),
            pool.submit(_png, tmp / "depth" / name, depth_u16),
            pool.submit(_png, tmp / "masks" / "instance" / name, r.instance),
            pool.submit(_png, tmp / "masks" / "class" / name, r.class_id),
        ]
        grids.append(r.depth_clean_m[::s, ::s].copy())
        stamp = f"{stamps[k]:.6f}"
        rgb_lines.append(f"{stamp} rgb/{name}")
        depth_lines.append(f"{stamp} depth/{name}")
        for b in boxes:
            frames_seen[b.instance_id] += 1
        frames_json.append(
            {
                "index": k,
                "stamp_s": round(float(stamps[k]), 6),
                "boxes": [
                    {
                        "instance_id": b.instance_id,
                        "class": CLASSES[b.class_id],
                        "class_id": b.class_id,
                        "box_xyxy": list(b.box_xyxy),
                        "pixels": b.pixels,
                        "visible_fraction": b.visible_fraction,
                        "truncated": b.truncated,
                    }
                    for b in boxes
                ],
            }
        )
        if progress is not None:
            progress(k + 1, cfg.frames)

    for f in pending:
        f.result()
    pool.shutdown()
    head = "# synthetic sequence (semantic-slam), timestamp filename\n"
    write_text_atomic(tmp / "rgb.txt", head + "\n".join(rgb_lines) + "\n")
    write_text_atomic(tmp / "depth.txt", head + "\n".join(depth_lines) + "\n")
    traj = Trajectory(stamps, T)
    tum = format_tum(traj)
    write_text_atomic(tmp / "groundtruth.txt", "# ground truth T_world_cam: timestamp tx ty tz qx qy qz qw\n" + tum)
    write_text_atomic(tmp / "groundtruth.tum", tum)
    camera_doc = {"camera": {"fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy, "width": cam.width, "height": cam.height}}
    write_text_atomic(tmp / "camera.yaml", yaml.safe_dump(camera_doc, sort_keys=False))
    write_text_atomic(tmp / "classes.txt", "".join(f"{i} {n}\n" for i, n in enumerate(CLASSES)))
    boxes_doc = {
        "box_convention": "box_xyxy = [x_min, y_min, x_max, y_max], pixels, inclusive: the bounding box of the instance mask",
        "classes": CLASSES,
        "frames": frames_json,
    }
    write_text_atomic(tmp / "boxes.json", json.dumps(boxes_doc, separators=(",", ":")) + "\n")
    session_doc = _session_doc(cfg, house)
    write_text_atomic(tmp / "objects.json", _objects_json(house, frames_seen, session_doc))
    if session_doc is not None:
        write_text_atomic(tmp / "session.json", json.dumps(session_doc, indent=1) + "\n")
    write_ply(tmp / "scene.ply", house)
    pairs = find_revisits(T, stamps, grids, cam, cfg)
    events = revisit_events(pairs, stamps)
    lines = ["frame_a,frame_b,stamp_a_s,stamp_b_s,overlap_ab,overlap_ba"]
    lines += [f"{a},{b},{stamps[a]:.6f},{stamps[b]:.6f},{oab:.4f},{oba:.4f}" for a, b, oab, oba in pairs]
    write_text_atomic(tmp / "revisits.csv", "\n".join(lines) + "\n")
    present = sorted({o.class_name for o in house.objects})
    meta = {
        "generator": "semantic-slam synth",
        "generator_version": GENERATOR_VERSION,
        "config": _config_doc(cfg),
        "frames": cfg.frames,
        "objects": len(house.objects),
        "classes_present": present,
        "revisit_pairs": len(pairs),
        "revisit_events": events,
        "depth_png_scale": 5000.0,
    }
    write_text_atomic(tmp / "synth.json", json.dumps(meta, indent=1) + "\n")
    if out.exists():
        shutil.rmtree(out) if out.is_dir() else out.unlink()
    os.replace(tmp, out)
    return SynthSummary(
        out, cfg.frames, len(house.objects), present, len(pairs), len(events), render_s, time.perf_counter() - t_start, cfg.session, tuple(house.changes)
    )
