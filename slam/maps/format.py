"""Writes and reads a saved map folder (`map/`; docs/map-format.md is the reference).

    map/map.json          format, version, camera, counts, provenance, sha256 of every other file
    map/keyframes.npz     keyframe ids, frames, stamps, segments, T_world_kf, their features
    map/vocabulary.npz    the bag-of-words words and every keyframe's document (the inverted
                          index is rebuilt from the documents when read)
    map/observations.npz  object observations per keyframe, with their landmark ids and points
    map/graph.g2o         the pose graph
    map/landmarks.json    the object landmarks (landmarks.json's schema), when the run had a detector

Arrays are numpy .npz read with `allow_pickle=False`; no pickle anywhere. The folder is written
under a temporary name beside `map/` and renamed when complete. A reader checks the format,
the version, every file's checksum and every array's shape: anything else is an `InputError`
naming the file and the problem.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import zipfile
from pathlib import Path

import numpy as np

from frontend.features import FrameFeatures
from slam.errors import InputError
from slam.jsonio import read_json
from slam.maps.saved_map import MapKeyframe, ObjectObservations, SavedMap
from slam.types import CameraIntrinsics

MAP_FORMAT = "semantic-slam map"
MAP_VERSION = 1
MAP_DIR = "map"
_FEATURE_FIELDS = ("keypoints_px", "descriptors", "points_cam_m", "has_depth", "level_scale", "response")


def _camera_doc(c: CameraIntrinsics) -> dict:
    return {"fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy, "width": c.width, "height": c.height}


def _npz_bytes(**arrays: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def _keyframes_arrays(kfs) -> dict[str, np.ndarray]:
    start = np.cumsum([0, *(len(k.features) for k in kfs)]).astype(np.int64)
    out = {
        "kf_id": np.array([k.kf_id for k in kfs], np.int64), "frame_index": np.array([k.frame_index for k in kfs], np.int64),
        "stamp_s": np.array([k.stamp_s for k in kfs], np.float64), "segment": np.array([k.segment for k in kfs], np.int64),
        "T_world_kf": np.array([k.T_world_kf for k in kfs], np.float64).reshape(-1, 4, 4),
        "depth_trusted": np.array([k.depth_trusted for k in kfs], bool), "feature_start": start,
    }
    for name in _FEATURE_FIELDS:
        parts = [np.asarray(getattr(k.features, name)) for k in kfs]
        out[name] = np.concatenate(parts) if parts else np.zeros((0, 32) if name == "descriptors" else 0)
    return out


def _vocabulary_arrays(m: SavedMap) -> dict[str, np.ndarray]:
    kfs = m.keyframes
    return {
        "words": m.vocabulary_words.astype(np.uint8), "radius_bits": np.array(m.word_radius_bits, np.int64),
        "document_kf_id": np.array([k.kf_id for k in kfs], np.int64),
        "document_start": np.cumsum([0, *(len(k.words) for k in kfs)]).astype(np.int64),
        "document_words": np.concatenate([k.words for k in kfs]).astype(np.int64) if kfs else np.zeros(0, np.int64),
        "document_tf": np.concatenate([k.word_tf for k in kfs]).astype(np.float64) if kfs else np.zeros(0),
    }


def write_map(run_dir: str | Path, m: SavedMap) -> Path:
    """Write `m` as `run_dir/map/` (module docstring), atomically; returns the folder."""
    run_dir = Path(run_dir)
    files = {
        "keyframes.npz": _npz_bytes(**_keyframes_arrays(m.keyframes)),
        "vocabulary.npz": _npz_bytes(**_vocabulary_arrays(m)),
        "observations.npz": _npz_bytes(**{k: np.asarray(v) for k, v in vars(m.observations).items()}),
        "graph.g2o": m.graph_g2o.encode(),
    }
    if m.landmarks is not None:
        files["landmarks.json"] = (json.dumps(m.landmarks, indent=1) + "\n").encode()
    manifest = {
        "format": MAP_FORMAT, "version": MAP_VERSION,
        "frame": "world frame of the run's trajectory.tum (T_world_cam), metres",
        "camera": _camera_doc(m.camera), "colour_camera": _camera_doc(m.colour_camera),
        "depth_registered": m.depth_registered,
        "keyframes": len(m.keyframes), "words": int(len(m.vocabulary_words)), "observations": len(m.observations),
        "segments": sorted({k.segment for k in m.keyframes}), **m.info,
        "files": {name: hashlib.sha256(data).hexdigest() for name, data in files.items()},
    }
    final = run_dir / MAP_DIR
    tmp = run_dir / f".{MAP_DIR}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for name, data in files.items():
        (tmp / name).write_bytes(data)
    (tmp / "map.json").write_text(json.dumps(manifest, indent=1) + "\n")
    if final.exists():
        shutil.rmtree(final)
    tmp.rename(final)
    return final


def _inside(a: Path, b: Path) -> bool:
    """Whether `a` is `b` or lies inside it."""
    a, b = a.resolve(), b.resolve()
    return a == b or b in a.parents


def check_out_apart(out: Path, read: Path) -> None:
    """The results folder may neither be nor hold nor lie in what is read: a map is never
    written by the run that reads it."""
    if _inside(out, read) or _inside(read, out):
        raise InputError(out, f"results folder overlaps {read}, which this command reads (give another --out)")


def resolve_map_dir(path: str | Path) -> Path:
    """The map folder of `path`: a run's results folder (its `map/`) or the map folder itself."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "does not exist")
    if (path / "map.json").is_file():
        return path
    if (path / MAP_DIR / "map.json").is_file():
        return path / MAP_DIR
    raise InputError(path, "not a saved map: no map.json here nor in map/ (a run's results folder holds map/)")


def _manifest(folder: Path) -> dict:
    doc = read_json(folder / "map.json", "map manifest")
    if not isinstance(doc, dict) or doc.get("format") != MAP_FORMAT:
        raise InputError(folder / "map.json", f"not a saved map (format is not '{MAP_FORMAT}')")
    if doc.get("version") != MAP_VERSION:
        raise InputError(folder / "map.json", f"map format version {doc.get('version')!r}, this program reads version {MAP_VERSION}")
    if not isinstance(doc.get("files"), dict):
        raise InputError(folder / "map.json", "lists no files")
    for name, digest in doc["files"].items():
        p = folder / name
        if not p.is_file():
            raise InputError(p, "missing from the saved map")
        if hashlib.sha256(p.read_bytes()).hexdigest() != digest:
            raise InputError(p, "damaged: its checksum differs from the one map.json records")
    return doc


def _load_npz(path: Path, required: tuple[str, ...]) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise InputError(path, f"not a readable numpy archive ({exc.__class__.__name__})") from None
    missing = [k for k in required if k not in arrays]
    if missing:
        raise InputError(path, f"lacks the arrays {', '.join(missing)}")
    return arrays


def _camera(doc: dict, key: str, path: Path) -> CameraIntrinsics:
    try:
        c = doc[key]
        return CameraIntrinsics(float(c["fx"]), float(c["fy"]), float(c["cx"]), float(c["cy"]), int(c["width"]), int(c["height"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(path, f"{key} is missing or malformed ({exc.__class__.__name__})") from None


def _check_rows(path: Path, arrays: dict, names: tuple[str, ...], n: int, what: str) -> None:
    for name in names:
        if len(arrays[name]) != n:
            raise InputError(path, f"{name} has {len(arrays[name])} rows for {n} {what}")


def _read_keyframes(folder: Path, vocab: dict) -> tuple[MapKeyframe, ...]:
    path = folder / "keyframes.npz"
    a = _load_npz(path, ("kf_id", "frame_index", "stamp_s", "segment", "T_world_kf", "depth_trusted", "feature_start", *_FEATURE_FIELDS))
    k = len(a["kf_id"])
    _check_rows(path, a, ("frame_index", "stamp_s", "segment", "T_world_kf", "depth_trusted"), k, "keyframes")
    start, n = a["feature_start"], len(a["keypoints_px"])
    if len(start) != k + 1 or start[0] != 0 or start[-1] != n or np.any(np.diff(start) < 0):
        raise InputError(path, "feature_start does not index the features")
    _check_rows(path, a, _FEATURE_FIELDS, n, "features")
    if a["descriptors"].dtype != np.uint8 or a["descriptors"].ndim != 2:
        raise InputError(path, "descriptors are not (N, 32) uint8")
    docs, dstart = vocab["document_kf_id"], vocab["document_start"]
    if not np.array_equal(docs, a["kf_id"]) or len(dstart) != k + 1 or dstart[-1] != len(vocab["document_words"]):
        raise InputError(folder / "vocabulary.npz", "its documents do not match keyframes.npz")
    out = []
    for i in range(k):
        s = slice(int(start[i]), int(start[i + 1]))
        feats = FrameFeatures(*(np.asarray(a[name][s]) for name in _FEATURE_FIELDS))
        d = slice(int(dstart[i]), int(dstart[i + 1]))
        out.append(MapKeyframe(int(a["kf_id"][i]), int(a["frame_index"][i]), float(a["stamp_s"][i]), int(a["segment"][i]),
                               a["T_world_kf"][i].astype(np.float64), feats, vocab["document_words"][d].astype(np.int64),
                               vocab["document_tf"][d].astype(np.float64), bool(a["depth_trusted"][i])))
    return tuple(out)


def read_map(path: str | Path) -> SavedMap:
    """The saved map at `path` (a run's results folder or its map/ folder); InputError naming
    the file when it is not one, is of another version or is damaged."""
    folder = resolve_map_dir(path)
    doc = _manifest(folder)
    vocab = _load_npz(folder / "vocabulary.npz", ("words", "radius_bits", "document_kf_id", "document_start", "document_words", "document_tf"))
    keyframes = _read_keyframes(folder, vocab)
    obs = _load_npz(folder / "observations.npz", tuple(ObjectObservations.__dataclass_fields__))
    landmarks = read_json(folder / "landmarks.json", "landmarks file") if "landmarks.json" in doc["files"] else None
    info_keys = ("source", "format_of_source", "frames", "first_stamp_s", "last_stamp_s", "config")
    return SavedMap(
        camera=_camera(doc, "camera", folder / "map.json"), colour_camera=_camera(doc, "colour_camera", folder / "map.json"),
        depth_registered=bool(doc.get("depth_registered", True)), keyframes=keyframes,
        vocabulary_words=vocab["words"].astype(np.uint8), word_radius_bits=int(vocab["radius_bits"]),
        graph_g2o=(folder / "graph.g2o").read_text(), landmarks=landmarks,
        observations=ObjectObservations(**{k: obs[k] for k in ObjectObservations.__dataclass_fields__}),
        info={k: doc[k] for k in info_keys if k in doc},
    )
