"""Writes and reads a run's object landmarks (`landmarks.json`) and semantic point map (`semantic_map.ply`).

Both are in the world frame of the run's `trajectory.tum` (the poses T_world_cam written
there), in metres, and both are written atomically (a temporary file, then a rename).

`landmarks.json` (docs/landmarks.md has the same schema with an example):

    {
      "format": "semantic-slam landmarks",
      "version": 1,
      "frame": "world frame of trajectory.tum (T_world_cam), metres",
      "up_axis": "z",                        # world up axis prior ("none": 3D PCA extents)
      "up": [ux, uy, uz],                    # unit up vector the extents and yaw use (the prior's
                                             # axis, or the map's horizontal surfaces'), world
      "floor_height_m": -1.26,               # floor plane {p : p . up = this}, m (null: none found)
      "classes": ["chair", ..., "background"],   # the order of class_id / distributions
      "landmarks": [
        {
          "id": 3,                           # stable landmark id (the graph's L(3))
          "class": "chair", "class_id": 0,
          "confidence": 0.91,                # [0, 1]: mean observation score x (1 - 0.5^n)
          "class_distribution": {"chair": 0.93, ..., "background": 0.01},   # sums to 1
          "centroid_m": [x, y, z],           # world, m: the pose graph's optimised L(id)
          "covariance_m2": [[...], [...], [...]],   # 3x3, world, m^2: of the observations'
                                             # information-weighted mean centroid
          "box": {
            "centre_m": [x, y, z],           # world, m: centre of the oriented extent
            "size_m": [sx, sy, sz],          # m, along the columns of "rotation"
            "rotation": [[...], [...], [...]],   # 3x3 world_from_box, columns = box axes
            "yaw_rad": 0.52                  # first box axis about the up axis, rad
          },
          "observations": 12,                # keyframe observations
          "keyframes": [0, 5, 9],            # ids of the keyframes that saw it
          "keyframe_stamps_s": [..]          # their stamps, s (when known)
        }
      ]
    }

The box follows objects.json of the synthetic generator: a point p is inside when
|R^T (p - centre)| <= size / 2 on every axis.

`semantic_map.ply` (the run's live semantic map, semantics/live_map.py, at the final poses):
binary little-endian PLY, one vertex per map point with `float x, y, z`
(m, world), `uchar red, green, blue` (the colour of the argmax class, `CLASS_COLOURS`),
`uchar class` (argmax index into the classes, background = number of classes) and
`float confidence` (the argmax probability). Header comments name the frame and every class:
`comment class <index> <name>`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from slam.errors import InputError
from slam.jsonio import read_json
from slam.atomic_files import write_bytes_atomic, write_text_atomic
from slam.types import AXIS_VECTORS

FORMAT = "semantic-slam landmarks"
VERSION = 1
FRAME = "world frame of trajectory.tum (T_world_cam), metres"
BACKGROUND = "background"

_VERTEX = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"),
                    ("blue", "u1"), ("class", "u1"), ("confidence", "<f4")])


@dataclass(frozen=True)
class LandmarkRecord:
    """One landmark as read back from landmarks.json (world frame, m)."""

    id: int
    class_name: str
    confidence: float
    class_distribution: dict[str, float]
    centroid_m: np.ndarray  # (3,)
    covariance_m2: np.ndarray  # (3, 3)
    box_centre_m: np.ndarray  # (3,)
    box_size_m: np.ndarray  # (3,)
    box_rotation: np.ndarray  # (3, 3)
    yaw_rad: float
    observations: int
    keyframes: tuple[int, ...]


def class_colours(n_classes: int) -> np.ndarray:
    """(n_classes + 1, 3) uint8 RGB: distinct hues for the classes, grey for background (last)."""
    import colorsys

    out = np.zeros((n_classes + 1, 3), np.uint8)
    for i in range(n_classes):
        h = (i * 0.618033988749895) % 1.0  # golden-ratio hues: neighbours differ
        out[i] = np.round(np.array(colorsys.hsv_to_rgb(h, 0.85, 0.95)) * 255)
    out[n_classes] = (160, 160, 160)
    return out


def _r(x, nd: int = 6):
    return [round(float(v), nd) for v in np.asarray(x).reshape(-1)]


def landmarks_document(
    landmarks: Sequence, class_names: Sequence[str], *, up_axis: str = "z",
    keyframe_stamps_s: Mapping[int, float] | None = None, up: Sequence[float] | None = None,
    floor_height_m: float | None = None, session_changes: Mapping[int, dict] | None = None,
    missing: Sequence[dict] = (),
) -> dict:
    """The landmarks.json document of `semantics.landmarks.Landmark` values; `session_changes`
    (landmark id -> semantics.session_changes.SessionChange.as_json) flags the landmarks a new
    session of a saved map found moved, `missing` lists those it found gone (no longer landmarks)."""
    names = list(class_names) + [BACKGROUND]
    items = []
    for lm in landmarks:
        d = np.asarray(lm.distribution, np.float64)
        if len(d) != len(names):
            raise ValueError(f"landmark {lm.id}: distribution over {len(d)} labels, classes give {len(names)}")
        item = {
            "id": int(lm.id),
            "class": lm.class_name,
            "class_id": int(lm.class_id),
            "confidence": round(float(lm.confidence), 6),
            "class_distribution": {n: round(float(p), 6) for n, p in zip(names, d)},
            "centroid_m": _r(lm.centroid_m),
            "covariance_m2": [_r(row, 9) for row in np.asarray(lm.covariance_m2)],
            "box": {
                "centre_m": _r(lm.box_centre_m),
                "size_m": _r(lm.extent_m),
                "rotation": [_r(row, 7) for row in np.asarray(lm.rotation)],
                "yaw_rad": round(float(lm.yaw_rad), 6),
            },
            "observations": int(lm.n_observations),
            "keyframes": [int(k) for k in lm.keyframes],
        }
        if session_changes and int(lm.id) in session_changes:
            item["session_change"] = session_changes[int(lm.id)]
        if keyframe_stamps_s is not None:
            item["keyframe_stamps_s"] = [round(float(keyframe_stamps_s[k]), 6) for k in lm.keyframes]
        items.append(item)
    if up is None and up_axis in AXIS_VECTORS:
        up = AXIS_VECTORS[up_axis]
    doc = {"format": FORMAT, "version": VERSION, "frame": FRAME, "up_axis": up_axis,
           "up": None if up is None else _r(up, 7),
           "floor_height_m": None if floor_height_m is None else round(float(floor_height_m), 6),
           "classes": names, "landmarks": items}
    if missing:
        doc["missing"] = list(missing)
    return doc


def write_landmarks_json(
    path: str | Path, landmarks: Sequence, class_names: Sequence[str], *, up_axis: str = "z",
    keyframe_stamps_s: Mapping[int, float] | None = None, up: Sequence[float] | None = None,
    floor_height_m: float | None = None, session_changes: Mapping[int, dict] | None = None, missing: Sequence[dict] = (),
) -> None:
    """Write `landmarks` (semantics.landmarks.Landmark) as landmarks.json, atomically."""
    doc = landmarks_document(landmarks, class_names, up_axis=up_axis, keyframe_stamps_s=keyframe_stamps_s,
                             up=up, floor_height_m=floor_height_m, session_changes=session_changes, missing=missing)
    write_text_atomic(path, json.dumps(doc, indent=1) + "\n")


def read_landmarks_json(path: str | Path) -> list[LandmarkRecord]:
    """The landmarks of a landmarks.json file (InputError naming the file when it is not one)."""
    path = Path(path)
    return landmarks_from_doc(read_json(path, "landmarks file"), path)


def landmarks_from_doc(doc, path: Path) -> list[LandmarkRecord]:
    """The landmarks of landmarks.json's parsed JSON `doc` (`path` names the file in errors)."""
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or not isinstance(doc.get("landmarks"), list):
        raise InputError(path, f"not a landmarks file (expected format '{FORMAT}' and a list 'landmarks')")
    out = []
    for i, lm in enumerate(doc["landmarks"]):
        try:
            box = lm["box"]
            rec = LandmarkRecord(
                int(lm["id"]), str(lm["class"]), float(lm["confidence"]),
                {str(k): float(v) for k, v in lm["class_distribution"].items()},
                np.array(lm["centroid_m"], np.float64).reshape(3),
                np.array(lm["covariance_m2"], np.float64).reshape(3, 3),
                np.array(box["centre_m"], np.float64).reshape(3),
                np.array(box["size_m"], np.float64).reshape(3),
                np.array(box["rotation"], np.float64).reshape(3, 3),
                float(box["yaw_rad"]), int(lm["observations"]), tuple(int(k) for k in lm["keyframes"]),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise InputError(path, f"landmarks[{i}]: missing or malformed field ({exc.__class__.__name__}: {exc})") from None
        if not (np.all(np.isfinite(rec.centroid_m)) and np.all(np.isfinite(rec.box_size_m))):
            raise InputError(path, f"landmarks[{i}]: non-finite numbers")
        out.append(rec)
    return out


# --- semantic_map.ply ---------------------------------------------------------------------------


def write_semantic_map_ply(
    path: str | Path, points_world_m: np.ndarray, distributions: np.ndarray, class_names: Sequence[str]
) -> None:
    """Write the fused map (points (V, 3) m world, distributions (V, C + 1), background last)
    as semantic_map.ply (module docstring), atomically."""
    pts = np.asarray(points_world_m, np.float64).reshape(-1, 3)
    n_classes = len(class_names)
    if len(pts) == 0:
        dist = np.zeros((0, n_classes + 1))
    else:
        dist = np.asarray(distributions, np.float64)
        if dist.shape != (len(pts), n_classes + 1):
            raise ValueError(f"distributions {dist.shape} do not match {len(pts)} points and {n_classes} classes + background")
    if n_classes + 1 > 256:
        raise ValueError("the PLY class property is a uchar: at most 255 classes")
    cls = dist.argmax(axis=1) if len(pts) else np.zeros(0, np.int64)
    v = np.empty(len(pts), _VERTEX)
    v["x"], v["y"], v["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    rgb = class_colours(n_classes)[cls]
    v["red"], v["green"], v["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    v["class"] = cls
    v["confidence"] = dist[np.arange(len(pts)), cls] if len(pts) else np.zeros(0)
    names = list(class_names) + [BACKGROUND]
    header = ["ply", "format binary_little_endian 1.0", f"comment semantic-slam semantic map, {FRAME}"]
    header += [f"comment class {i} {n}" for i, n in enumerate(names)]
    header += [f"element vertex {len(pts)}", "property float x", "property float y", "property float z",
               "property uchar red", "property uchar green", "property uchar blue",
               "property uchar class", "property float confidence", "end_header"]
    write_bytes_atomic(Path(path), ("\n".join(header) + "\n").encode("ascii") + v.tobytes())


@dataclass(frozen=True)
class SemanticMap:
    """semantic_map.ply read back."""

    points_m: np.ndarray  # (V, 3) float64, world
    rgb: np.ndarray  # (V, 3) uint8
    class_ids: np.ndarray  # (V,) int64, background = len(class_names) - 1
    confidence: np.ndarray  # (V,) float64
    class_names: tuple[str, ...]  # with "background" last


def read_semantic_map_ply(path: str | Path) -> SemanticMap:
    """Read a semantic_map.ply written by `write_semantic_map_ply`."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "semantic map file does not exist")
    data = path.read_bytes()
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply\n") or end < 0:
        raise InputError(path, "not a PLY file")
    lines = data[:end].decode("ascii", "replace").splitlines()
    body = data[end + len(b"end_header\n"):]
    if "format binary_little_endian 1.0" not in lines:
        raise InputError(path, "expected a binary little-endian PLY")
    props = [ln.split()[-1] for ln in lines if ln.startswith("property")]
    if props != list(_VERTEX.names):
        raise InputError(path, f"unexpected vertex properties {props} (expected {list(_VERTEX.names)})")
    counts = [int(ln.split()[-1]) for ln in lines if ln.startswith("element vertex")]
    names = {}
    for ln in lines:
        parts = ln.split(maxsplit=3)
        if len(parts) == 4 and parts[:2] == ["comment", "class"] and parts[2].isdigit():
            names[int(parts[2])] = parts[3]
    if len(counts) != 1 or len(body) != counts[0] * _VERTEX.itemsize or sorted(names) != list(range(len(names))):
        raise InputError(path, "vertex count, data size or class comments do not agree")
    v = np.frombuffer(body, _VERTEX)
    cls = v["class"].astype(np.int64)
    if len(cls) and cls.max() >= len(names):
        raise InputError(path, "a vertex class is outside the classes named in the header")
    return SemanticMap(
        np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64),
        np.stack([v["red"], v["green"], v["blue"]], axis=1),
        cls, v["confidence"].astype(np.float64), tuple(names[i] for i in range(len(names))),
    )


def export_semantics(
    out_dir: str | Path, landmarks: Sequence, points_world_m: np.ndarray, distributions: np.ndarray,
    class_names: Sequence[str], *, up_axis: str = "z", keyframe_stamps_s: Mapping[int, float] | None = None,
    up: Sequence[float] | None = None, floor_height_m: float | None = None, session_changes: Mapping[int, dict] | None = None,
    missing: Sequence[dict] = (),
) -> tuple[Path, Path]:
    """Write landmarks.json and semantic_map.ply into `out_dir`; returns their paths."""
    out = Path(out_dir)
    lj, ply = out / "landmarks.json", out / "semantic_map.ply"
    write_landmarks_json(lj, landmarks, class_names, up_axis=up_axis, keyframe_stamps_s=keyframe_stamps_s,
                         up=up, floor_height_m=floor_height_m, session_changes=session_changes, missing=missing)
    write_semantic_map_ply(ply, points_world_m, distributions, class_names)
    return lj, ply
