"""Readers of a run folder's files for the report and the viewer: report.json, semantic_map.ply
(a small PLY reader: ascii and binary, any vertex properties), landmarks.json, keyframe
thumbnails; and the writer of those thumbnails (`save_keyframe_thumbnail`).

Every reader tolerates a missing file (returns None) and turns a malformed one into InputError."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from slam.errors import InputError
from slam.jsonio import read_json
from slam.atomic_files import write_bytes_atomic

THUMBNAIL_DIR = "thumbnails"  # RUN_DIR/thumbnails/<stamp>.jpg, boxes already drawn

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


@dataclass(frozen=True)
class SemanticMap:
    """The points of semantic_map.ply: world positions, colours and (when present) class ids and
    confidences."""

    points_m: np.ndarray  # (N, 3) float64, world frame
    colours: np.ndarray  # (N, 3) uint8 RGB
    class_ids: np.ndarray | None  # (N,) int
    confidence: np.ndarray | None  # (N,) float
    class_names: tuple[str, ...] | None = None  # from `comment class <index> <name>` header lines

    def __len__(self) -> int:
        return len(self.points_m)


@dataclass(frozen=True)
class Landmark:
    """One entry of landmarks.json (fields the report uses; the file may hold more)."""

    id: str
    label: str  # class name (or "class <id>" when the file gives only an id)
    class_id: int | None
    confidence: float | None
    centroid_m: np.ndarray  # (3,) world frame
    extent_m: np.ndarray | None  # (3,) full size (along box_rotation's columns when given, else the world axes)
    box_centre_m: np.ndarray | None = None  # (3,) centre of the oriented box
    box_rotation: np.ndarray | None = None  # (3, 3) world_from_box, columns = box axes

    def corners_m(self) -> np.ndarray | None:
        """(8, 3) world corners of the landmark's box, None without an extent."""
        if self.extent_m is None:
            return None
        R = self.box_rotation if self.box_rotation is not None else np.eye(3)
        c = self.box_centre_m if self.box_centre_m is not None else self.centroid_m
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
        return c + (signs * (self.extent_m / 2.0)) @ R.T


def read_report_json(run_dir: Path) -> dict[str, Any]:
    """RUN_DIR/report.json as a dict ({} when absent)."""
    path = Path(run_dir) / "report.json"
    if not path.exists():
        return {}
    data = read_json(path, "report")
    if not isinstance(data, dict):
        raise InputError(path, "must hold a JSON object")
    return data


def read_ply(path: Path) -> tuple[dict[str, np.ndarray], list[str]]:
    """The vertex properties of a PLY file (ascii, binary_little_endian or binary_big_endian) as
    name -> (N,) array, and the header's comment lines. Faces and other elements after the
    vertices are ignored."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(path, f"cannot be read ({exc.__class__.__name__})") from None
    end = raw.find(b"end_header")
    if not raw.startswith(b"ply") or end < 0:
        raise InputError(path, "not a PLY file (no 'ply' magic or no end_header)")
    header = raw[:end].decode("ascii", errors="replace").splitlines()
    body_start = raw.index(b"\n", end) + 1
    fmt = None
    comments: list[str] = []
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []
    for line in header[1:]:
        parts = line.split()
        if parts and parts[0] == "comment":
            comments.append(line.strip()[len("comment"):].strip())
            continue
        if not parts or parts[0] == "obj_info":
            continue
        if parts[0] == "format":
            fmt = parts[1]
        elif parts[0] == "element":
            elements.append((parts[1], int(parts[2]), []))
        elif parts[0] == "property":
            if not elements:
                raise InputError(path, "property before any element in the header")
            if parts[1] == "list":
                elements[-1][2].append((parts[-1], "list"))
            else:
                if parts[1] not in _PLY_TYPES:
                    raise InputError(path, f"unknown PLY property type {parts[1]!r}")
                elements[-1][2].append((parts[2], _PLY_TYPES[parts[1]]))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputError(path, f"unknown PLY format {fmt!r}")
    if not elements or elements[0][0] != "vertex":
        raise InputError(path, "the first PLY element must be 'vertex'")
    _, n, props = elements[0]
    if any(t == "list" for _, t in props):
        raise InputError(path, "list properties on vertices are not supported")
    names = [p for p, _ in props]
    if fmt == "ascii":
        lines = raw[body_start:].decode("ascii", errors="replace").splitlines()
        rows = [ln.split() for ln in lines[:n]]
        if len(rows) < n or any(len(r) < len(props) for r in rows):
            raise InputError(path, f"expected {n} vertex rows of {len(props)} values")
        table = np.array([r[: len(props)] for r in rows], dtype=np.float64).reshape(n, len(props))
        return {name: table[:, i].astype(t) for i, (name, t) in enumerate(props)}, comments
    order = "<" if fmt == "binary_little_endian" else ">"
    dtype = np.dtype([(name, order + t) for name, t in props])
    if len(raw) - body_start < n * dtype.itemsize:
        raise InputError(path, f"truncated: {n} vertices of {dtype.itemsize} bytes expected")
    data = np.frombuffer(raw, dtype=dtype, count=n, offset=body_start)
    return {name: np.asarray(data[name]).astype(data[name].dtype.newbyteorder("=")) for name in names}, comments


def _first(d: dict, names: Sequence[str]):
    for n in names:
        if n in d:
            return d[n]
    return None


def read_semantic_map(run_dir: Path) -> SemanticMap | None:
    """RUN_DIR/semantic_map.ply, or None when the run has none."""
    path = Path(run_dir) / "semantic_map.ply"
    if not path.exists():
        return None
    v, comments = read_ply(path)
    named: dict[int, str] = {}
    for c in comments:  # `comment class <index> <name>` (slam/export.py)
        parts = c.split(None, 2)
        if len(parts) == 3 and parts[0] == "class" and parts[1].isdigit():
            named[int(parts[1])] = parts[2]
    if not all(k in v for k in ("x", "y", "z")):
        raise InputError(path, "vertices need x, y and z")
    pts = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)
    rgb = [_first(v, names) for names in (("red", "r"), ("green", "g"), ("blue", "b"))]
    if all(c is not None for c in rgb):
        col = np.stack(rgb, axis=1).astype(np.float64)
        if col.max(initial=0) <= 1.0 and np.issubdtype(rgb[0].dtype, np.floating):
            col = col * 255.0
        colours = np.clip(col, 0, 255).astype(np.uint8)
    else:
        colours = np.full((len(pts), 3), 128, dtype=np.uint8)
    cls = _first(v, ("class", "class_id", "label", "class_index"))
    conf = _first(v, ("confidence", "class_confidence", "probability", "score"))
    return SemanticMap(
        pts,
        colours,
        None if cls is None else np.asarray(cls).astype(np.int64),
        None if conf is None else np.asarray(conf).astype(np.float64),
        tuple(named.get(i, f"class {i}") for i in range(max(named) + 1)) if named else None,
    )


def _vec3(value: Any) -> np.ndarray | None:
    if isinstance(value, dict):
        value = [value.get(k) for k in ("x", "y", "z")]
    try:
        a = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        return None
    return a[:3] if a.size >= 3 and np.all(np.isfinite(a[:3])) else None


def read_landmarks(run_dir: Path, class_names: Sequence[str] = ()) -> list[Landmark] | None:
    """RUN_DIR/landmarks.json (a list of landmarks, or an object with a 'landmarks' list), or None
    when the run has none. Keys accepted: id; class / class_name / label; class_id; confidence;
    centroid / centroid_m / position_m; extent / extent_m / size_m."""
    path = Path(run_dir) / "landmarks.json"
    if not path.exists():
        return None
    data = read_json(path, "landmarks file")
    items = data.get("landmarks") if isinstance(data, dict) else data
    if isinstance(data, dict) and isinstance(data.get("classes"), list) and data["classes"]:
        class_names = [str(c) for c in data["classes"]]
    if not isinstance(items, list):
        raise InputError(path, "must hold a list of landmarks (or an object with a 'landmarks' list)")
    out = []
    for k, item in enumerate(items):
        if not isinstance(item, dict):
            raise InputError(path, f"landmark {k} is not an object")
        centroid = _vec3(_first(item, ("centroid_m", "centroid", "position_m", "position", "center_m", "center")))
        if centroid is None:
            raise InputError(path, f"landmark {k} has no centroid of 3 finite numbers")
        cls = _first(item, ("class_name", "class", "label"))
        cid = item.get("class_id")
        if isinstance(cls, int) and cid is None:
            cid, cls = cls, None
        if cls is None:
            cls = class_names[cid] if cid is not None and 0 <= int(cid) < len(class_names) else f"class {cid}"
        conf = _first(item, ("confidence", "probability", "score"))
        box = item.get("box") if isinstance(item.get("box"), dict) else {}
        rot = None
        if "rotation" in box:
            try:
                rot = np.asarray(box["rotation"], dtype=np.float64).reshape(3, 3)
            except (TypeError, ValueError):
                raise InputError(path, f"landmark {k}: box rotation is not a 3x3 matrix") from None
        extent = _vec3(_first(box, ("size_m", "extent_m", "size"))) if box else None
        if extent is None:
            extent = _vec3(_first(item, ("extent_m", "extent", "size_m", "size", "dimensions_m")))
        out.append(
            Landmark(
                id=str(item.get("id", k)),
                label=str(cls),
                class_id=None if cid is None else int(cid),
                confidence=None if conf is None else float(conf),
                centroid_m=centroid,
                extent_m=extent,
                box_centre_m=_vec3(_first(box, ("centre_m", "center_m", "centre", "center"))) if box else None,
                box_rotation=rot,
            )
        )
    return out


def thumbnail_paths(run_dir: Path) -> list[Path]:
    """RUN_DIR/thumbnails/*.jpg|png sorted by name (their stamps), [] when absent."""
    folder = Path(run_dir) / THUMBNAIL_DIR
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))


def save_keyframe_thumbnail(
    run_dir: Path,
    stamp_s: float,
    rgb: np.ndarray,
    boxes_xyxy: np.ndarray | None = None,
    labels: Sequence[str] = (),
    width_px: int = 200,
) -> Path:
    """Write RUN_DIR/thumbnails/<stamp>.jpg: the keyframe's colour image (HxWx3 uint8 RGB) shrunk
    to `width_px`, with its tracked boxes (N,4 image px x0 y0 x1 y1) and labels drawn."""
    import cv2

    folder = Path(run_dir) / THUMBNAIL_DIR
    folder.mkdir(parents=True, exist_ok=True)
    h, w = rgb.shape[:2]
    s = width_px / float(w)
    img = cv2.resize(np.ascontiguousarray(rgb[:, :, ::-1]), (width_px, max(1, int(round(h * s)))), interpolation=cv2.INTER_AREA)
    boxes = np.zeros((0, 4)) if boxes_xyxy is None else np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    for i, b in enumerate(boxes):
        x0, y0, x1, y1 = (int(round(v * s)) for v in b)
        colour = _box_colour(labels[i] if i < len(labels) else str(i))
        cv2.rectangle(img, (x0, y0), (x1, y1), colour, 1)
        if i < len(labels):
            cv2.putText(img, labels[i], (x0 + 1, max(y0 - 2, 8)), cv2.FONT_HERSHEY_SIMPLEX, 0.3, colour, 1, cv2.LINE_AA)
    path = folder / f"{stamp_s:017.6f}.jpg"
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])
    if not ok:
        raise InputError(path, "JPEG encoding failed")
    write_bytes_atomic(path, buf.tobytes())
    return path


def _box_colour(label: str) -> tuple[int, int, int]:
    """A stable BGR colour per label."""
    h = sum(ord(c) * (i + 1) for i, c in enumerate(label))
    return (60 + (h * 67) % 196, 60 + (h * 131) % 196, 60 + (h * 29) % 196)
