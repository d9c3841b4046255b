"""Weights files of the project's detectors: a `torch.save` of plain values only, read back with `torch.load(weights_only=True)`.

A file holds `{"format": TAG, "version": N, "meta": JSON string, "state_dict": tensors}`. Reading
refuses (InputError naming the file) anything that would run code when unpickled, junk, another
format or another version; the caller builds its network from the metadata and loads the state.
Shared by the SSD family (semantics/ssd.py) and the Faster R-CNN family (semantics/frcnn.py).
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Callable, TypeVar

import torch
from torch import nn

from slam.errors import InputError
from slam.atomic_files import write_bytes_atomic

Meta = TypeVar("Meta")


def save_weights_file(path: str | Path, fmt: str, version: int, meta_json: str, model: nn.Module) -> int:
    """Write the model's state and its metadata JSON (atomically); returns the size in bytes."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous().clone() for k, v in model.state_dict().items()}
    buf = io.BytesIO()
    torch.save({"format": fmt, "version": version, "meta": meta_json, "state_dict": state}, buf)
    data = buf.getvalue()
    write_bytes_atomic(path, data)
    return len(data)


def read_weights_file(path: str | Path, fmt: str, version: int, kind: str) -> tuple[str, dict]:
    """(metadata JSON string, state dict) of a weights file of format `fmt`; `kind` names the
    family in the messages ("SSD", "F-R-CNN"). Every failure is an InputError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, f"{kind} weights file does not exist")
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # UnpicklingError for code, RuntimeError/EOFError for junk
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(path, f"refused: not a plain-tensor weights file (torch.load weights_only: {first[:200]})") from None
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        raise InputError(path, f"not an {kind} weights file of this project (no format '{fmt}')")
    if doc.get("version") != version:
        raise InputError(path, f"weights format version {doc.get('version')}, this code reads {version}")
    if not isinstance(doc.get("meta"), str) or not isinstance(doc.get("state_dict"), dict):
        raise InputError(path, "weights do not fit their metadata: needs a 'meta' string and a 'state_dict'")
    return doc["meta"], doc["state_dict"]


def load_network(
    path: str | Path, fmt: str, version: int, kind: str, meta_from_json: Callable[[str], Meta], build: Callable[[Meta], nn.Module]
) -> tuple[nn.Module, Meta]:
    """(network in eval mode, metadata) of a weights file: `read_weights_file`, the metadata
    parsed by `meta_from_json`, the network made by `build(meta)` and its state loaded strictly; a
    state dict that does not fit its metadata is an InputError naming the file."""
    path = Path(path)
    meta_json, state = read_weights_file(path, fmt, version, kind)
    try:
        meta = meta_from_json(meta_json)
        model = build(meta)
        model.load_state_dict(state, strict=True)
    except Exception as exc:
        raise InputError(path, f"weights do not fit their metadata: {str(exc).splitlines()[0][:200]}") from None
    return model.eval(), meta
