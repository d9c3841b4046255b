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

`FusedSsdDetector` in decision mode reads it through `semantics.ssd_decision_class_weights`
(`auto`: `<A stem>+<B stem>.fusion.json` beside A's weights when present).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from slam.errors import InputError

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
    from slam.trajectory import write_text_atomic

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, weights.to_json())


def load_fusion_weights(path: str | Path) -> FusionWeights:
    """Read a fusion weights file; anything else (not JSON, another format or version, weights
    missing, out of [0, 1] or not one per class) is an InputError naming the file."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(path, "fusion weights file does not exist") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(path, f"not a fusion weights file (not JSON: {exc.__class__.__name__})") from None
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


def learn_fusion_weights(weights_a: str | Path, weights_b: str | Path, data: Sequence[str | Path], config, min_gt_px: float = 12.0) -> FusionWeights:
    """Learn network A's per-class weights on the labelled folders `data` (ground truth: boxes
    with both sides >= min_gt_px): every grid weight's fused detections (down to score 0.01, as
    the benchmarks score them) evaluated per class, the best weight per class kept."""
    import torch

    from semantics.ssd import PostProcess, SsdNetwork, detections_from_outputs, fuse_decision, resolve_weights
    from slam.evaluation.detections import evaluate_detections
    from slam.labelled_frames import ground_truth_detections, read_labelled_folders
    from slam.types import Detections

    pa, pb = resolve_weights(str(weights_a)), resolve_weights(str(weights_b))
    a, b = SsdNetwork(pa), SsdNetwork(pb)
    if a.meta.class_names != b.meta.class_names or a.meta.arch != b.meta.arch:
        raise InputError(pb, f"classes or architecture differ from {pa}'s; decision-level fusion needs the same default boxes and classes")
    classes = a.meta.class_names
    _, frames = read_labelled_folders(list(data), config, classes)
    gt = ground_truth_detections(frames, min_gt_px)
    s = config.semantics
    post = PostProcess(0.01, s.nms_iou, s.ssd_top_k, s.ssd_max_detections)
    torch.set_num_threads(max(1, s.ssd_threads))
    outs = [(a.outputs(f.rgb, f.depth_m), b.outputs(f.rgb, f.depth_m)) for f in frames]

    def evaluate(weight):
        preds = []
        for f, ((la, qa), (lb, qb)) in zip(frames, outs):
            loc, p = fuse_decision(la, qa, lb, qb, weight)
            bx, sc, c = detections_from_outputs(loc, p, a.defaults, post, (f.rgb.shape[1], f.rgb.shape[0]))
            preds.append(Detections(np.asarray(bx, np.float32).reshape(-1, 4), sc, c, f.stamp_s))
        return evaluate_detections(preds, gt, classes, s.eval_iou_threshold, s.eval_ap_method)

    ap_by_weight = {}
    for w in WEIGHT_GRID:
        ev = evaluate(w)
        ap_by_weight[w] = {c: ev.per_class[c].ap for c in classes}
    chosen = choose_class_weights(ap_by_weight, classes)
    learned = evaluate(np.asarray(chosen))
    validation = {
        "frames": len(frames), "min_gt_px": min_gt_px, "grid": list(WEIGHT_GRID),
        "ap": {c: [None if not np.isfinite(ap_by_weight[w][c]) else round(ap_by_weight[w][c], 5) for w in WEIGHT_GRID] for c in classes},
        "mAP_fixed_0.5": round(float(np.nanmean(list(ap_by_weight[0.5].values()))), 5) if ap_by_weight else None,
        "mAP_learned": round(float(learned.mAP), 5),
    }  # fmt: skip
    return FusionWeights((pa.name, pb.name), (file_sha256(pa), file_sha256(pb)), classes, chosen,
                         tuple(str(Path(d).resolve()) for d in data), validation)  # fmt: skip


def run_learn_fusion(weights_a: str, weights_b: str, data: Sequence[Path], out: Path | None, config, overwrite: bool = False) -> str:
    """`slam learn-fusion`: learn, write (beside A's weights unless `out`), and a summary."""
    from semantics.ssd import resolve_weights

    for d in data:
        if not Path(d).is_dir():
            raise InputError(d, "labelled folder does not exist")
    target = Path(out) if out is not None else default_path(resolve_weights(weights_a), resolve_weights(weights_b))
    if target.exists() and not overwrite:
        raise InputError(target, "exists (use --overwrite to replace it)")
    fw = learn_fusion_weights(weights_a, weights_b, data, config)
    save_fusion_weights(target, fw)
    v = fw.validation
    per_class = ", ".join(f"{c} {w:.1f}" for c, w in zip(fw.class_names, fw.weight_a))
    return (f"learned on {v['frames']} frames: network A's weight per class: {per_class}\n"
            f"validation mAP {100 * v['mAP_fixed_0.5']:.2f} % at 0.5 for every class, {100 * v['mAP_learned']:.2f} % learned; written to {target}")  # fmt: skip
