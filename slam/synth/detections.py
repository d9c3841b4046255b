"""A synthetic sequence's ground-truth boxes (its boxes.json, docs/synthetic.md) as the detections
file of a `file:` detector (semantics/file_detector.py): what the tests and benchmarks run when
they measure the mapping and not the detector."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterable

from slam.atomic_files import write_text_atomic


def write_ground_truth_detections(seq: str | Path, out: str | Path, classes: Iterable[str], min_visible: float = 0.3,
                                  score: float = 0.9) -> Path:
    """Write `out`: every frame's boxes of `classes` at least `min_visible` visible (fraction of
    the object's pixels not occluded), each with `score`; returns `out`."""
    keep = set(classes)
    doc = json.loads((Path(seq) / "boxes.json").read_text())
    frames = [{"stamp_s": f["stamp_s"], "boxes": [{"xyxy": b["box_xyxy"], "score": score, "class": b["class"]}
                                                for b in f["boxes"] if b["visible_fraction"] >= min_visible and b["class"] in keep]}
              for f in doc["frames"]]
    write_text_atomic(out, json.dumps({"frames": frames}))
    return Path(out)
