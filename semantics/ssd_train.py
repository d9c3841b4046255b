"""Training of the SSD networks (`slam train-detector`): default-box matching, the multibox loss with hard negative mining, augmentation, the loop.

- Matching (SSD): every ground-truth box takes its best default box; every other default box
  whose best IoU with a ground-truth box reaches `training.ssd_match_iou` is a positive of that box's
  class; the rest are background.
- Loss: smooth-L1 on the positives' offsets plus cross-entropy on the positives and on the
  hardest negatives (`training.ssd_neg_pos_ratio` per positive, at least `MIN_NEGATIVES` per frame, so
  frames without objects still teach background), both divided by the number of positives.
- Augmentation (on the encoded input): random crop that zooms in (boxes kept when their centre
  lies in the crop), horizontal flip, and for the colour encodings gain / contrast / saturation
  jitter.
- AdamW, linear warm-up then cosine decay to 1 % of the peak. Deterministic for a seed and a
  thread count unless a wall-time limit stops it early.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Protocol, Sequence

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from slam.config import TrainingConfig
from semantics.ssd import (
    ENCODINGS,
    SsdArch,
    SsdMeta,
    SsdNet,
    cxcywh_to_xyxy,
    default_boxes,
    encode_input,
    encode_offsets,
    load_weights,
    normalise,
    resize_frame,
    save_weights,
    uint8_to_float,
    xyxy_to_cxcywh,
)

MIN_NEGATIVES = 16  # background default boxes in the class loss of a frame without objects


class TrainFrame(Protocol):
    """One labelled RGB-D frame: rgb HxWx3 uint8, depth_m HxW float32 (0 = none), boxes (N, 4)
    continuous px (x1, y1, x2, y2) in this frame's pixels, class_ids (N,) 0-based."""

    rgb: np.ndarray
    depth_m: np.ndarray
    boxes_xyxy: np.ndarray
    class_ids: np.ndarray


@dataclass(frozen=True)
class Augment:
    """Augmentation parameters (from TrainingConfig)."""

    crop_prob: float = 0.5
    crop_min_scale: float = 0.5
    flip_prob: float = 0.5
    brightness: float = 0.25
    contrast: float = 0.25
    saturation: float = 0.25

    @staticmethod
    def from_config(c: TrainingConfig) -> "Augment":
        return Augment(c.aug_crop_prob, c.aug_crop_min_scale, c.aug_flip_prob,
                       c.aug_brightness, c.aug_contrast, c.aug_saturation)  # fmt: skip


def _iou_against(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(G, A) IoU in float32 (as semantics.boxes.iou_matrix, faster for many default boxes)."""
    x1 = np.maximum(a[:, None, 0], b[None, :, 0])
    y1 = np.maximum(a[:, None, 1], b[None, :, 1])
    x2 = np.minimum(a[:, None, 2], b[None, :, 2])
    y2 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return inter / np.maximum(union, 1e-12)


def match_defaults(
    gt_xyxy_norm: np.ndarray, gt_class_ids: np.ndarray, defaults_cxcywh: np.ndarray, iou_threshold: float
) -> tuple[np.ndarray, np.ndarray]:
    """Target offsets (A, 4) and labels (A,) (0 = background, k = class k - 1) of one frame's
    ground truth (boxes (G, 4) normalised xyxy, class ids (G,) 0-based)."""
    A = len(defaults_cxcywh)
    gt = np.asarray(gt_xyxy_norm, np.float64).reshape(-1, 4)
    if len(gt) == 0:
        return np.zeros((A, 4), np.float32), np.zeros(A, np.int64)
    ious = _iou_against(gt.astype(np.float32), cxcywh_to_xyxy(np.asarray(defaults_cxcywh, np.float32)))  # (G, A)
    best_gt = ious.argmax(axis=0)
    best_iou = ious.max(axis=0)
    best_default = ious.argmax(axis=1)  # every ground-truth box keeps its best default box
    best_gt[best_default] = np.arange(len(gt))
    best_iou[best_default] = 2.0
    labels = np.where(best_iou >= iou_threshold, np.asarray(gt_class_ids, np.int64)[best_gt] + 1, 0)
    offsets = encode_offsets(xyxy_to_cxcywh(gt[best_gt]), defaults_cxcywh)
    offsets[labels == 0] = 0.0
    return offsets, labels


def multibox_loss(
    offsets_pred: torch.Tensor,
    logits: torch.Tensor,
    offsets_target: torch.Tensor,
    labels: torch.Tensor,
    neg_pos_ratio: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(box loss, class loss) of a batch: smooth-L1 over positives, cross-entropy over positives
    and hard negatives (the background boxes with the largest loss), each / number of positives."""
    pos = labels > 0
    n_pos_img = pos.sum(dim=1)
    n_pos = max(int(n_pos_img.sum()), 1)
    box_loss = F.smooth_l1_loss(offsets_pred[pos], offsets_target[pos], reduction="sum") / n_pos
    ce = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), labels.reshape(-1), reduction="none").reshape(labels.shape)
    with torch.no_grad():
        mining = ce.clone()
        mining[pos] = -1.0
        order = mining.argsort(dim=1, descending=True)
        rank = order.argsort(dim=1)
        n_neg = torch.clamp((n_pos_img.float() * neg_pos_ratio).long(), min=MIN_NEGATIVES)
        n_neg = torch.minimum(n_neg, (~pos).sum(dim=1))
        neg = rank < n_neg[:, None]
    cls_loss = ce[pos | neg].sum() / n_pos
    return box_loss, cls_loss


def augment(
    image: np.ndarray, boxes_xyxy: np.ndarray, class_ids: np.ndarray, encoding: str, aug: Augment, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One random augmentation of an encoded input image (H, W, 3 uint8) and its boxes (px)."""
    H, W = image.shape[:2]
    boxes = np.asarray(boxes_xyxy, np.float64).reshape(-1, 4)
    ids = np.asarray(class_ids, np.int64)
    if rng.random() < aug.crop_prob:
        cw = max(8, int(round(W * rng.uniform(aug.crop_min_scale, 1.0))))
        ch = max(8, int(round(H * rng.uniform(aug.crop_min_scale, 1.0))))
        x0, y0 = int(rng.integers(0, W - cw + 1)), int(rng.integers(0, H - ch + 1))
        centres = (boxes[:, :2] + boxes[:, 2:]) / 2
        inside = (centres[:, 0] >= x0) & (centres[:, 0] < x0 + cw) & (centres[:, 1] >= y0) & (centres[:, 1] < y0 + ch)
        if inside.any() or len(boxes) == 0:
            b = boxes[inside] - [x0, y0, x0, y0]
            b = np.clip(b, 0, [cw, ch, cw, ch]) * [W / cw, H / ch, W / cw, H / ch]
            boxes, ids = b, ids[inside]
            image = cv2.resize(image[y0 : y0 + ch, x0 : x0 + cw], (W, H), interpolation=cv2.INTER_LINEAR)
    if rng.random() < aug.flip_prob:
        image = image[:, ::-1]
        boxes = np.stack([W - boxes[:, 2], boxes[:, 1], W - boxes[:, 0], boxes[:, 3]], axis=1)
    return np.ascontiguousarray(image), boxes.astype(np.float32), ids


def colour_jitter(x_0_255: torch.Tensor, encoding: str, aug: Augment, rng: np.random.Generator) -> torch.Tensor:
    """Per image of a (B, 3, H, W) 0-255 batch: contrast about the image mean, gain, and (rgb)
    saturation about the grey value, on the colour channels of the encoding (all 3 for rgb,
    red and green-blue for rgbd_input_fusion, none for the depth encodings); clipped to 0-255."""
    n = {"rgb": 3, "rgbd_input_fusion": 2}.get(encoding, 0)
    if n == 0:
        return x_0_255
    B = x_0_255.shape[0]
    gain = torch.from_numpy(rng.uniform(1 - aug.brightness, 1 + aug.brightness, B).astype(np.float32)).view(B, 1, 1, 1)
    contrast = torch.from_numpy(rng.uniform(1 - aug.contrast, 1 + aug.contrast, B).astype(np.float32)).view(B, 1, 1, 1)
    sat = torch.from_numpy(rng.uniform(1 - aug.saturation, 1 + aug.saturation, B).astype(np.float32)).view(B, 1, 1, 1)
    out = x_0_255.clone()
    c = out[:, :n]  # a view: the operations below work in place
    mean = c.mean(dim=(1, 2, 3), keepdim=True)
    c.mul_(contrast).add_(mean * (gain - contrast))  # (c - mean) * contrast + mean * gain
    if n == 3:
        grey = c.mean(dim=1, keepdim=True)
        c.mul_(sat).add_(grey * (1 - sat))  # grey + (c - grey) * sat
    return out.clamp_(0.0, 255.0)


@dataclass
class TrainResult:
    """What a training run produced."""

    model: SsdNet
    meta: SsdMeta
    losses: list[float] = field(default_factory=list)  # total loss per iteration
    iterations: int = 0
    epochs_done: int = 0
    seconds: float = 0.0
    stopped_by_time: bool = False


def prepare_inputs(
    frames: Sequence[TrainFrame], arch: SsdArch, encoding: str, config: TrainingConfig
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Encoded input images at the network size and their boxes (px at that size), once per frame."""
    W, H = arch.input_width_px, arch.input_height_px
    images, boxes, ids = [], [], []
    for f in frames:
        h, w = f.rgb.shape[:2]
        rgb, depth = resize_frame(f.rgb, f.depth_m, W, H)
        images.append(encode_input(rgb, depth, encoding, config.encoding_max_depth_m, config.overlay_grey_min, config.overlay_grey_max))
        boxes.append(np.asarray(f.boxes_xyxy, np.float64).reshape(-1, 4) * [W / w, H / h, W / w, H / h])
        ids.append(np.asarray(f.class_ids, np.int64).reshape(-1))
    return images, boxes, ids


def _batch_targets(
    images: list[np.ndarray], boxes: list[np.ndarray], ids: list[np.ndarray], index: np.ndarray, defaults: np.ndarray,
    encoding: str, aug: Augment | None, rng: np.random.Generator, config: TrainingConfig,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    H, W = images[0].shape[:2]
    xs, locs, labs = [], [], []
    for i in index:
        img, b, c = images[i], boxes[i], ids[i]
        if aug is not None:
            img, b, c = augment(img, b, c, encoding, aug, rng)
        b = np.asarray(b, np.float64).reshape(-1, 4)
        big = ((b[:, 2] - b[:, 0]) >= config.min_box_px) & ((b[:, 3] - b[:, 1]) >= config.min_box_px)
        loc, lab = match_defaults(b[big] / [W, H, W, H], np.asarray(c)[big], defaults, config.ssd_match_iou)
        xs.append(img)
        locs.append(loc)
        labs.append(lab)
    x = uint8_to_float(np.stack(xs))
    if aug is not None:
        x = colour_jitter(x, encoding, aug, rng)
    return normalise(x), torch.from_numpy(np.stack(locs)), torch.from_numpy(np.stack(labs))


def learning_rate(peak: float, iteration: int, warmup: int, progress: float) -> float:
    """Linear warm-up over `warmup` iterations, then cosine from the peak to 1 % at progress 1."""
    warm = min(1.0, (iteration + 1) / warmup) if warmup > 0 else 1.0
    return peak * warm * (0.01 + 0.99 * 0.5 * (1.0 + math.cos(math.pi * min(max(progress, 0.0), 1.0))))


def start_training(
    config: TrainingConfig, epochs: int | None, seed: int | None, threads: int | None, max_minutes: float | None
) -> tuple[int, int, int, float, np.random.Generator]:
    """The training run's (epochs, seed, threads, max_minutes), those left None from `config`
    (ssd_train_*, shared by both detector families), with torch's threads and seed set and the
    augmentation's generator: (epochs, seed, threads, max_minutes, rng)."""
    epochs = config.epochs if epochs is None else epochs
    seed = config.seed if seed is None else seed
    threads = config.threads if threads is None else threads
    max_minutes = config.max_minutes if max_minutes is None else max_minutes
    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    return epochs, seed, threads, max_minutes, np.random.default_rng(seed)


def load_fitting(model: torch.nn.Module, source: torch.nn.Module) -> None:
    """Start `model` from the layers of `source` whose names and shapes fit (--init)."""
    own = model.state_dict()
    model.load_state_dict({k: v for k, v in source.state_dict().items() if k in own and own[k].shape == v.shape}, strict=False)


def train_ssd(
    frames: Sequence[TrainFrame],
    class_names: Sequence[str],
    encoding: str,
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
    """Train one SSD network on labelled frames. Arguments left None come from `config`
    (ssd_train_*). With `out`, the weights are saved after every epoch and at the end (atomic),
    so a stopped run leaves the last finished epoch. `notes` (plain JSON values, e.g. the data
    folders) go into the weights' training metadata."""
    if encoding not in ENCODINGS:
        raise ValueError(f"unknown encoding '{encoding}' (expected one of {', '.join(ENCODINGS)})")
    if not frames:
        raise ValueError("no training frames")
    epochs, seed, threads, max_minutes, rng = start_training(config, epochs, seed, threads, max_minutes)
    arch = SsdArch(config.ssd_input_width_px, config.ssd_input_height_px, len(class_names))
    model = SsdNet(arch)
    if init_weights is not None:
        load_fitting(model, load_weights(init_weights)[0])
    model = model.to(memory_format=torch.channels_last)  # about 25 % faster on CPU for depthwise convolutions
    defaults = default_boxes(arch)
    images, boxes, ids = prepare_inputs(frames, arch, encoding, config)
    aug = Augment.from_config(config)
    batch = min(config.ssd_batch_size, len(images))
    per_epoch = max(1, len(images) // batch)
    total = epochs * per_epoch
    if max_iterations is not None:
        total = min(total, max_iterations)
    opt = torch.optim.AdamW(model.parameters(), lr=config.ssd_lr, weight_decay=config.weight_decay)
    result = TrainResult(model, SsdMeta(arch, encoding, tuple(class_names), config.encoding_max_depth_m,
                                        config.overlay_grey_min, config.overlay_grey_max))  # fmt: skip
    t0 = time.perf_counter()
    limit_s = max_minutes * 60.0 if max_minutes else math.inf
    it = 0

    def meta_now() -> SsdMeta:
        training = {"frames": len(images), "epochs": result.epochs_done, "iterations": it, "seed": seed,
                    "threads": threads, "batch_size": batch, "lr": config.ssd_lr,
                    "seconds": round(time.perf_counter() - t0, 1), "stopped_by_time": result.stopped_by_time,
                    "final_loss": round(float(np.mean(result.losses[-per_epoch:])), 4) if result.losses else None,
                    **(notes or {})}  # fmt: skip
        return SsdMeta(arch, encoding, tuple(class_names), config.encoding_max_depth_m, config.overlay_grey_min,
                       config.overlay_grey_max, training)  # fmt: skip

    model.train()
    for epoch in range(epochs):
        order = rng.permutation(len(images))
        epoch_losses = []
        for k in range(per_epoch):
            if it >= total:
                break
            elapsed = time.perf_counter() - t0
            if elapsed >= limit_s:
                result.stopped_by_time = True
                break
            lr = learning_rate(config.ssd_lr, it, config.warmup_iterations, max(it / total, elapsed / limit_s))
            for g in opt.param_groups:
                g["lr"] = lr
            x, loc_t, lab_t = _batch_targets(images, boxes, ids, order[k * batch : (k + 1) * batch], defaults, encoding, aug, rng, config)
            loc_p, logits = model(x.contiguous(memory_format=torch.channels_last))
            box_loss, cls_loss = multibox_loss(loc_p, logits, loc_t, lab_t, config.ssd_neg_pos_ratio)
            loss = box_loss + cls_loss
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            result.losses.append(float(loss.detach()))
            epoch_losses.append(result.losses[-1])
            it += 1
        if epoch_losses and len(epoch_losses) == per_epoch:
            result.epochs_done = epoch + 1
        result.iterations = it
        if log is not None and epoch_losses:
            log(f"epoch {epoch + 1}/{epochs}: loss {np.mean(epoch_losses):.3f}, {it} iterations, "
                f"{time.perf_counter() - t0:.0f} s, lr {lr:.2e}")  # fmt: skip
        if out is not None and epoch_losses:
            model.eval()
            save_weights(out, model, meta_now())
            model.train()
        if it >= total or result.stopped_by_time:
            break
    model.eval()
    result.seconds = time.perf_counter() - t0
    result.meta = meta_now()
    if out is not None:
        save_weights(out, model, result.meta)
    return result
