"""Training of the Faster R-CNN networks (`slam train-detector --arch frcnn|frcnn_d|frcnn_rgbd_input`): target assignment with sampling, the two-stage loss, the loop.

- RPN targets: an anchor is positive when its IoU with a ground-truth box reaches
  `RPN_POS_IOU` (0.7) or it is a box's best anchor, negative below `RPN_NEG_IOU` (0.3), else
  ignored; `RPN_BATCH` anchors per frame are sampled, at most half positive.
- Head targets: the frame's proposals (RPN outputs, no gradient) plus its ground-truth boxes;
  a RoI is foreground of a box's class at IoU >= `HEAD_FG_IOU` (0.5), else background;
  `HEAD_BATCH` RoIs per frame are sampled, at most a quarter foreground.
- Loss: binary cross-entropy of the sampled anchors' objectness + smooth-L1 of the positives'
  deltas / sampled anchors, cross-entropy of the sampled RoIs' classes + smooth-L1 of the
  foreground RoIs' deltas of their own class / sampled RoIs (approximate joint training).
- Input preparation, augmentation (crop, flip, colour jitter on the colour channels), the
  learning-rate schedule and the result record are the SSD's (`semantics.ssd_train`).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from slam.config import TrainingConfig
from semantics.boxes import iou_matrix
from semantics.frcnn import (
    ARCHS,
    FrcnnArch,
    FrcnnMeta,
    FrcnnNet,
    ProposalParams,
    anchor_boxes,
    encode_deltas,
    load_weights,
    proposals,
    save_weights,
)
from semantics.ssd import normalise, uint8_to_float
from semantics.ssd_train import (
    Augment, TrainFrame, TrainResult, augment, colour_jitter, learning_rate, load_fitting, prepare_inputs, start_training,
)

RPN_POS_IOU, RPN_NEG_IOU, RPN_BATCH, RPN_POS_FRACTION = 0.7, 0.3, 128, 0.5
HEAD_FG_IOU, HEAD_BATCH, HEAD_FG_FRACTION = 0.5, 64, 0.25
TRAIN_PROPOSALS = ProposalParams(pre_nms=300, nms_iou=0.7, post_nms=100)


def _sample(candidates: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    return candidates if len(candidates) <= n else rng.choice(candidates, n, replace=False)


def rpn_targets(gt_xyxy: np.ndarray, anchors_xyxy: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Labels (A,) (1 positive, 0 negative, -1 not sampled) and deltas (A, 4) of one frame."""
    A = len(anchors_xyxy)
    labels = np.full(A, -1, np.int64)
    deltas = np.zeros((A, 4), np.float32)
    gt = np.asarray(gt_xyxy, np.float64).reshape(-1, 4)
    if len(gt):
        ious = iou_matrix(gt, anchors_xyxy)  # (G, A)
        best_gt, best_iou = ious.argmax(axis=0), ious.max(axis=0)
        best_anchor = ious.argmax(axis=1)
        best_gt[best_anchor] = np.arange(len(gt))
        best_iou[best_anchor] = 1.0
        pos_all = np.flatnonzero(best_iou >= RPN_POS_IOU)
        neg_all = np.flatnonzero(best_iou < RPN_NEG_IOU)
    else:
        best_gt, pos_all, neg_all = np.zeros(A, np.int64), np.zeros(0, np.int64), np.arange(A)
    pos = _sample(pos_all, int(RPN_BATCH * RPN_POS_FRACTION), rng)
    neg = _sample(neg_all, RPN_BATCH - len(pos), rng)
    labels[neg] = 0
    labels[pos] = 1
    if len(pos):
        deltas[pos] = encode_deltas(gt[best_gt[pos]], anchors_xyxy[pos])
    return labels, deltas


def head_targets(
    rois_xyxy: np.ndarray, gt_xyxy: np.ndarray, gt_ids: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sampled RoIs (S, 4), their labels (S,) (0 background, k class k - 1) and deltas (S, 4)
    of one frame, from its proposals and ground-truth boxes (the boxes are RoIs too)."""
    gt = np.asarray(gt_xyxy, np.float64).reshape(-1, 4)
    rois = np.concatenate([np.asarray(rois_xyxy, np.float64).reshape(-1, 4), gt])
    if len(gt):
        ious = iou_matrix(rois, gt)
        best, best_iou = ious.argmax(axis=1), ious.max(axis=1)
    else:
        best, best_iou = np.zeros(len(rois), np.int64), np.zeros(len(rois))
    fg = _sample(np.flatnonzero(best_iou >= HEAD_FG_IOU), int(HEAD_BATCH * HEAD_FG_FRACTION), rng)
    bg = _sample(np.flatnonzero(best_iou < HEAD_FG_IOU), HEAD_BATCH - len(fg), rng)
    keep = np.concatenate([fg, bg])
    labels = np.zeros(len(keep), np.int64)
    deltas = np.zeros((len(keep), 4), np.float32)
    if len(fg):
        labels[: len(fg)] = np.asarray(gt_ids, np.int64)[best[fg]] + 1
        deltas[: len(fg)] = encode_deltas(gt[best[fg]], rois[fg])
    return rois[keep].astype(np.float32), labels, deltas


def frcnn_loss(
    model: FrcnnNet, x: torch.Tensor, gt_boxes: Sequence[np.ndarray], gt_ids: Sequence[np.ndarray],
    anchors_xyxy: np.ndarray, rng: np.random.Generator,
) -> dict[str, torch.Tensor]:
    """The four loss terms of a batch (x normalised input, boxes in input px per frame)."""
    a = model.arch
    f = model.features(x)
    obj, deltas = model.rpn(f)
    targets = [rpn_targets(b, anchors_xyxy, rng) for b in gt_boxes]
    labels = torch.from_numpy(np.stack([t[0] for t in targets]))
    target_deltas = torch.from_numpy(np.stack([t[1] for t in targets]))
    sampled, pos = labels >= 0, labels == 1
    n_sampled = max(int(sampled.sum()), 1)
    rpn_obj = F.binary_cross_entropy_with_logits(obj[sampled], labels[sampled].float(), reduction="sum") / n_sampled
    rpn_box = F.smooth_l1_loss(deltas[pos], target_deltas[pos], reduction="sum") / n_sampled
    obj_np, deltas_np = obj.detach().numpy(), deltas.detach().numpy()
    rois, head_labels, head_deltas = [], [], []
    for k in range(len(gt_boxes)):
        props = proposals(obj_np[k], deltas_np[k], anchors_xyxy, (a.input_width_px, a.input_height_px), TRAIN_PROPOSALS)
        r, lab, d = head_targets(props, gt_boxes[k], gt_ids[k], rng)
        rois.append(torch.from_numpy(r))
        head_labels.append(lab)
        head_deltas.append(d)
    logits, box = model.head(f, rois)
    lab_t = torch.from_numpy(np.concatenate(head_labels))
    d_t = torch.from_numpy(np.concatenate(head_deltas))
    fg = torch.nonzero(lab_t > 0).flatten()
    head_cls = F.cross_entropy(logits, lab_t)
    head_box = F.smooth_l1_loss(box[fg, lab_t[fg] - 1], d_t[fg], reduction="sum") / max(len(lab_t), 1)
    return {"rpn_objectness": rpn_obj, "rpn_box": rpn_box, "head_class": head_cls, "head_box": head_box}


def prepare_streams(frames: Sequence[TrainFrame], arch: FrcnnArch, config: TrainingConfig) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Per frame the H x W x (3 * streams) input at the network size and its boxes (input px)."""
    per_stream = [prepare_inputs(frames, arch, e, config) for e in arch.encodings]  # type: ignore[arg-type]
    images = [np.concatenate(parts, axis=-1) for parts in zip(*(p[0] for p in per_stream))]
    return images, per_stream[0][1], per_stream[0][2]


def _batch(images, boxes, ids, index, arch: FrcnnArch, aug: Augment | None, rng, config: TrainingConfig):
    xs, bs, cs = [], [], []
    for i in index:
        img, b, c = images[i], boxes[i], ids[i]
        if aug is not None:
            img, b, c = augment(img, b, c, arch.encodings[0], aug, rng)
        b = np.asarray(b, np.float64).reshape(-1, 4)
        big = ((b[:, 2] - b[:, 0]) >= config.min_box_px) & ((b[:, 3] - b[:, 1]) >= config.min_box_px)
        xs.append(img)
        bs.append(b[big].astype(np.float32))
        cs.append(np.asarray(c, np.int64)[big])
    x = uint8_to_float(np.stack(xs))  # (B, 3 * streams, H, W)
    if aug is not None:
        x = colour_jitter(x, arch.encodings[0], aug, rng)
    return normalise(x), bs, cs


def train_frcnn(
    frames: Sequence[TrainFrame],
    class_names: Sequence[str],
    kind: str,
    config: TrainingConfig,
    *,
    epochs: int | None = None,
    seed: int | None = None,
    threads: int | None = None,
    max_minutes: float | None = None,
    max_iterations: int | None = None,
    init_weights: str | Path | None = None,
    out: str | Path | None = None,
    log: Callable[[str], None] | None = None,
    notes: dict | None = None,
) -> TrainResult:
    """Train one Faster R-CNN (`kind` in ARCHS) on labelled frames; arguments left None come
    from `config` (ssd_train_* shared with the SSD, frcnn_* of its own). With `out`, weights are
    saved after every epoch and at the end."""
    if kind not in ARCHS:
        raise ValueError(f"unknown architecture '{kind}' (expected one of {', '.join(ARCHS)})")
    if not frames:
        raise ValueError("no training frames")
    epochs, seed, threads, max_minutes, rng = start_training(config, epochs, seed, threads, max_minutes)
    arch = FrcnnArch(kind, config.frcnn_input_width_px, config.frcnn_input_height_px, len(class_names))
    model = FrcnnNet(arch)
    if init_weights is not None:
        load_fitting(model, load_weights(init_weights)[0])
    anchors = anchor_boxes(arch)
    images, boxes, ids = prepare_streams(frames, arch, config)
    aug = Augment.from_config(config)
    batch = min(config.frcnn_batch_size, len(images))
    per_epoch = max(1, len(images) // batch)
    total = epochs * per_epoch if max_iterations is None else min(epochs * per_epoch, max_iterations)
    lr_peak = config.frcnn_lr
    opt = torch.optim.AdamW(model.parameters(), lr=lr_peak, weight_decay=config.weight_decay)
    result = TrainResult(model, FrcnnMeta(arch, tuple(class_names), config.encoding_max_depth_m))  # type: ignore[arg-type]
    t0, it, lr = time.perf_counter(), 0, lr_peak
    limit_s = max_minutes * 60.0 if max_minutes else math.inf

    def meta_now() -> FrcnnMeta:
        training = {"frames": len(images), "epochs": result.epochs_done, "iterations": it, "seed": seed, "threads": threads,
                    "batch_size": batch, "lr": lr_peak, "seconds": round(time.perf_counter() - t0, 1),
                    "stopped_by_time": result.stopped_by_time,
                    "final_loss": round(float(np.mean(result.losses[-per_epoch:])), 4) if result.losses else None, **(notes or {})}  # fmt: skip
        return FrcnnMeta(arch, tuple(class_names), config.encoding_max_depth_m, training)

    model.train()
    for epoch in range(epochs):
        order = rng.permutation(len(images))
        epoch_losses: list[float] = []
        for k in range(per_epoch):
            elapsed = time.perf_counter() - t0
            if it >= total or elapsed >= limit_s:
                result.stopped_by_time = elapsed >= limit_s
                break
            lr = learning_rate(lr_peak, it, config.warmup_iterations, max(it / total, elapsed / limit_s))
            for g in opt.param_groups:
                g["lr"] = lr
            x, bs, cs = _batch(images, boxes, ids, order[k * batch : (k + 1) * batch], arch, aug, rng, config)
            loss = sum(frcnn_loss(model, x, bs, cs, anchors, rng).values())
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            result.losses.append(float(loss.detach()))
            epoch_losses.append(result.losses[-1])
            it += 1
        if len(epoch_losses) == per_epoch:
            result.epochs_done = epoch + 1
        result.iterations = it
        if log is not None and epoch_losses:
            log(f"epoch {epoch + 1}/{epochs}: loss {np.mean(epoch_losses):.3f}, {it} iterations, {time.perf_counter() - t0:.0f} s, lr {lr:.2e}")
        if out is not None and epoch_losses:
            model.eval()
            save_weights(out, model, meta_now())
            model.train()
        if it >= total or result.stopped_by_time:
            break
    model.eval()
    result.seconds = time.perf_counter() - t0
    result.meta = meta_now()  # type: ignore[assignment]
    if out is not None:
        save_weights(out, model, result.meta)  # type: ignore[arg-type]
    return result
