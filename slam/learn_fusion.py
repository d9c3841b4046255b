"""`slam learn-fusion`: class-specific decision-level fusion weights of two SSDs learned on labelled validation frames (thesis §4.1.2.1, §5.1.2).

The weights, their grid and their file: `semantics/fusion_weights.py`; the method: docs/ssd.md.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from semantics.fusion_weights import WEIGHT_GRID, FusionWeights, choose_class_weights, default_path, file_sha256, save_fusion_weights
from slam.errors import InputError


def learn_fusion_weights(weights_a: str | Path, weights_b: str | Path, data: Sequence[str | Path], config,
                         min_gt_px: float = 12.0, tools=None) -> FusionWeights:
    """Learn network A's per-class weights on the labelled folders `data` (ground truth: boxes
    with both sides >= min_gt_px): every grid weight's fused detections (down to score 0.01, as
    the benchmarks score them) evaluated per class (`tools.evaluation`, default the tools'
    configuration), the best weight per class kept."""
    from slam.config import load_tools_config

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
    tools = tools or load_tools_config()
    _, frames = read_labelled_folders(list(data), config, classes, stamp_tolerance_s=tools.training.labels_stamp_tolerance_s)
    gt = ground_truth_detections(frames, min_gt_px)
    s = config.semantics
    post = PostProcess(0.01, s.detection.nms_iou, s.network.ssd_top_k, s.network.max_detections)
    torch.set_num_threads(max(1, s.network.threads))
    outs = [(a.outputs(f.rgb, f.depth_m), b.outputs(f.rgb, f.depth_m)) for f in frames]

    def evaluate(weight):
        preds = []
        for f, ((la, qa), (lb, qb)) in zip(frames, outs):
            loc, p = fuse_decision(la, qa, lb, qb, weight)
            bx, sc, c = detections_from_outputs(loc, p, a.defaults, post, (f.rgb.shape[1], f.rgb.shape[0]))
            preds.append(Detections(np.asarray(bx, np.float32).reshape(-1, 4), sc, c, f.stamp_s))
        return evaluate_detections(preds, gt, classes, tools.evaluation.detection_iou_threshold, tools.evaluation.detection_ap_method)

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


def run_learn_fusion(weights_a: str, weights_b: str, data: Sequence[Path], out: Path | None, config, overwrite: bool = False,
                     tools=None) -> str:
    """`slam learn-fusion`: learn, write (beside A's weights unless `out`), and a summary."""
    from semantics.ssd import resolve_weights

    for d in data:
        if not Path(d).is_dir():
            raise InputError(d, "labelled folder does not exist")
    target = Path(out) if out is not None else default_path(resolve_weights(weights_a), resolve_weights(weights_b))
    if target.exists() and not overwrite:
        raise InputError(target, "exists (use --overwrite to replace it)")
    fw = learn_fusion_weights(weights_a, weights_b, data, config, tools=tools)
    save_fusion_weights(target, fw)
    v = fw.validation
    per_class = ", ".join(f"{c} {w:.1f}" for c, w in zip(fw.class_names, fw.weight_a))
    return (f"learned on {v['frames']} frames: network A's weight per class: {per_class}\n"
            f"validation mAP {100 * v['mAP_fixed_0.5']:.2f} % at 0.5 for every class, {100 * v['mAP_learned']:.2f} % learned; written to {target}")  # fmt: skip
