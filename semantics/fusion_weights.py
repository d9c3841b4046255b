"""Class-specific decision-level fusion of two SSDs (thesis §4.1.2.1, §5.1.2): per-class weights learned on held-out frames, their JSON file.

The thesis learns "a class-specific relation between the two networks". Here network A's weight
w_c in [0, 1] (B gets 1 - w_c) is chosen per object class c from a grid (0, 0.1, ..., 1) as the
one with the highest VOC AP of class c on labelled validation frames (houses that are neither
training nor test houses). With per-class NMS every class's detections depend only on its own
weight, so one pass of the grid over the cached network outputs finds all of them. Classes
without ground truth in the validation frames keep 0.5. The combined network is not fine-tuned.

The file (JSON, no pickle) names both networks' weights files with their SHA-256, so it is
used only with the very networks it was learned for:

    {"format": "semantic-slam-ssd-fusion", "version": 1,
     "networks": ["ssd_rgb.pt", "ssd_depth_jet.pt"], "sha256": ["...", "..."],
     "class_names": [...], "weight_a": [w_c per class],
     "learned_on": [folders], "validation": {grid, AP per class and grid weight, mAP}}

`FusedSsdDetector` in decision mode reads it through `semantics.fusion.decision_class_weights`
(`auto`: `<A stem>+<B stem>.fusion.json` beside A's weights when present). Learning them on
labelled frames: `slam/learn_fusion.py` (`slam learn-fusion`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from slam.errors import InputError
from slam.jsonio import read_json

FORMAT = "semantic-slam-ssd-fusion"
VERSION = 1
WEIGHT_GRID = tuple(round(0.1 * i, 1) for i in range(11))  # candidate weights of network A


@dataclass(frozen=True)
class FusionWeights:
    """Network A's decision-level weight per object class, and what they were learned for."""

    networks: tuple[str, str]  # file names of the weights of A and B
    sha256: tuple[str, str]  # their SHA-256 (hex)
    class_names: tuple[str, ...]
    weight_a: tuple[float, ...]  # per class, in [0, 1]
    learned_on: tuple[str, ...] = ()
    validation: dict[str, Any] = field(default_factory=dict)  # informational

    def to_json(self) -> str:
        return json.dumps({
            "format": FORMAT, "version": VERSION, "networks": list(self.networks), "sha256": list(self.sha256),
            "class_names": list(self.class_names), "weight_a": list(self.weight_a),
            "learned_on": list(self.learned_on), "validation": self.validation,
        }, indent=1) + "\n"  # fmt: skip


def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def default_path(weights_a: str | Path, weights_b: str | Path) -> Path:
    """Where `auto` looks for the weights of the pair: `<A stem>+<B stem>.fusion.json` beside A."""
    a, b = Path(weights_a), Path(weights_b)
    return a.parent / f"{a.stem}+{b.stem}.fusion.json"


def save_fusion_weights(path: str | Path, weights: FusionWeights) -> None:
    """Write the JSON file atomically."""
    from slam.atomic_files import write_text_atomic

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, weights.to_json())


def load_fusion_weights(path: str | Path) -> FusionWeights:
    """Read a fusion weights file; anything else (not JSON, another format or version, weights
    missing, out of [0, 1] or not one per class) is an InputError naming the file."""
    path = Path(path)
    doc = read_json(path, "fusion weights file")
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InputError(path, f"not a fusion weights file (format is not '{FORMAT}')")
    if doc.get("version") != VERSION:
        raise InputError(path, f"fusion weights version {doc.get('version')!r}, this build reads version {VERSION}")
    try:
        names = tuple(str(n) for n in doc["class_names"])
        w = tuple(float(x) for x in doc["weight_a"])
        nets = tuple(str(x) for x in doc["networks"])
        sha = tuple(str(x) for x in doc["sha256"])
    except (KeyError, TypeError, ValueError):
        raise InputError(path, "fusion weights file lacks networks, sha256, class_names or weight_a") from None
    if len(w) != len(names) or len(nets) != 2 or len(sha) != 2:
        raise InputError(path, f"{len(w)} weights for {len(names)} classes, {len(nets)} networks: expected one weight per class and two networks")
    if not all(0.0 <= x <= 1.0 for x in w):
        raise InputError(path, "a class weight lies outside [0, 1]")
    return FusionWeights(nets, sha, names, w, tuple(str(x) for x in doc.get("learned_on", [])), dict(doc.get("validation") or {}))  # type: ignore[arg-type]


def fitting_class_weights(path: str | Path, weights_a: Path, weights_b: Path, class_names: Sequence[str]) -> np.ndarray:
    """(C,) network A's weights per class from `path`, after checking that the file was learned
    for exactly these two weights files (SHA-256) and classes; InputError otherwise."""
    fw = load_fusion_weights(path)
    if tuple(class_names) != fw.class_names:
        raise InputError(path, "fusion weights are for other classes than the networks'")
    if (file_sha256(weights_a), file_sha256(weights_b)) != fw.sha256:
        raise InputError(path, f"fusion weights were learned for other networks ({fw.networks[0]}, {fw.networks[1]} with other contents); learn them again (slam learn-fusion)")
    return np.asarray(fw.weight_a, np.float64)


def choose_class_weights(ap_by_weight: dict[float, dict[str, float]], class_names: Sequence[str]) -> tuple[float, ...]:
    """Per class, the grid weight with the highest AP (ties: the one nearest 0.5); 0.5 where no
    weight has an AP (no ground truth of the class). `ap_by_weight`: weight -> class -> AP."""
    out = []
    for c in class_names:
        cands = [(ap[c], -abs(w - 0.5), w) for w, ap in ap_by_weight.items() if np.isfinite(ap.get(c, np.nan))]
        out.append(max(cands)[2] if cands else 0.5)
    return tuple(float(w) for w in out)
