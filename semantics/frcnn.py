"""The thesis' Faster R-CNN family in PyTorch (§4.1.1): a small two-stage detector for one CPU core, its anchors, RoI Align, proposals, weights files and detector.

- `FrcnnNet`: one MobileNet-like convolutional stack per input stream (the SSD's blocks, to
  stride 16 with stride-32 context added back), a region proposal network (objectness and box
  deltas per anchor, proposals by NMS) and a box head on RoI-Aligned features (class scores and
  class-specific box deltas). Three architectures:
  `frcnn` (F-R-CNN, colour), `frcnn_d` (F-R-CNN-D, middle fusion §4.1.1.2: twin stacks on
  colour and on jet-coloured depth, their stride-16 maps concatenated and mixed by a 1x1
  convolution before the RPN) and `frcnn_rgbd_input` (R[GB]-D input fusion §4.1.1.1, the
  SSD's `rgbd_input_fusion` encoding into one stack).
- Anchors: on every cell of the stride-16 map, the sizes `anchor_sizes_px` (at the network input)
  times the aspect ratios (h / w); cell centres at (j + 0.5) * W / cols. Box deltas are the SSD's
  offsets (`semantics.ssd.encode_offsets`: centre / (0.1 wh), log size / 0.2), for the RPN
  against anchors and for the head against proposals.
- RoI Align (`roi_align`): per bin, the mean of `sampling` x `sampling` bilinear samples at the
  sub-bin centres, by `torch.nn.functional.grid_sample` (the feature map's cell j covers
  [j, j + 1) * W / cols of the input, so the grid is simply 2 x / W - 1).
- Weights: `semantics.weights_file` (format `semantic-slam-frcnn`, read with weights_only=True).

Head class index 0 is background; class k >= 1 is `class_names[k - 1]`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from slam.config import SemanticsConfig
from slam.errors import InputError
from slam.types import Detections
from semantics.boxes import batched_nms, clip_boxes, nms
from semantics.ssd import (
    check_frame,
    conv_bn,
    separable,
    cxcywh_to_xyxy,
    decode_offsets,
    encode_input,
    encode_offsets,
    resize_frame,
    to_tensor,
    xyxy_to_cxcywh,
)
from semantics.weights_file import load_network, save_weights_file

ARCHS = ("frcnn", "frcnn_d", "frcnn_rgbd_input")
ARCH_ENCODINGS = {"frcnn": ("rgb",), "frcnn_d": ("rgb", "depth_jet"), "frcnn_rgbd_input": ("rgbd_input_fusion",)}
ARCH_NAMES = {"frcnn": "F-R-CNN", "frcnn_d": "F-R-CNN-D", "frcnn_rgbd_input": "F-R-CNN-R[GB]-D"}
SHIPPED_NAMES = {"rgb": "frcnn", "d": "frcnn_d", "rgbd_input": "frcnn_rgbd_input"}  # --detector frcnn:NAME
WEIGHTS_FORMAT = "semantic-slam-frcnn"
WEIGHTS_VERSION = 1
WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
STRIDE_LEVELS = 4  # stride-2 convolutions to the RPN's map (stride 16)


@dataclass(frozen=True)
class FrcnnArch:
    """Everything that fixes the network's shape, its anchors and its proposals."""

    kind: str = "frcnn"
    input_width_px: int = 160
    input_height_px: int = 120
    num_classes: int = 16  # object classes, background excluded
    widths: tuple[int, ...] = (16, 32, 64, 128, 192)  # stem, stride 4, 8, 16, 32 of each stack
    head_channels: int = 48  # the map the box head pools from (1x1 reduction), channels
    fc_width: int = 256  # the box head's two fully connected layers, units
    roi_size: int = 7  # RoI Align output, bins per side
    roi_sampling: int = 1  # bilinear samples per bin and side (1: the bin centre; 2 costs 4x on a CPU)
    anchor_sizes_px: tuple[float, ...] = (12.0, 24.0, 44.0, 80.0, 140.0)  # sqrt(w h) at the input
    anchor_ratios: tuple[float, ...] = (0.5, 1.0, 2.0)  # h / w

    def to_json(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @staticmethod
    def from_json(d: dict[str, Any]) -> "FrcnnArch":
        kind = str(d["kind"])
        if kind not in ARCHS:
            raise ValueError(f"unknown architecture '{kind}'")
        return FrcnnArch(
            kind, int(d["input_width_px"]), int(d["input_height_px"]), int(d["num_classes"]),
            tuple(int(x) for x in d["widths"]), int(d["head_channels"]), int(d["fc_width"]),
            int(d["roi_size"]), int(d["roi_sampling"]),
            tuple(float(x) for x in d["anchor_sizes_px"]), tuple(float(x) for x in d["anchor_ratios"]),
        )  # fmt: skip

    @property
    def encodings(self) -> tuple[str, ...]:
        return ARCH_ENCODINGS[self.kind]

    @property
    def anchors_per_cell(self) -> int:
        return len(self.anchor_sizes_px) * len(self.anchor_ratios)

    def feature_size(self) -> tuple[int, int]:
        """(rows, cols) of the stride-16 map: every 3x3 stride-2 convolution maps n to ceil(n / 2)."""
        h, w = self.input_height_px, self.input_width_px
        for _ in range(STRIDE_LEVELS):
            h, w = (h + 1) // 2, (w + 1) // 2
        return h, w


def anchor_boxes(arch: FrcnnArch) -> np.ndarray:
    """(A, 4) anchors xyxy in input px, in the RPN's output order: row, column, size, ratio."""
    rows, cols = arch.feature_size()
    W, H = arch.input_width_px, arch.input_height_px
    wh = np.array([(s / math.sqrt(r), s * math.sqrt(r)) for s in arch.anchor_sizes_px for r in arch.anchor_ratios])
    cy, cx = np.meshgrid((np.arange(rows) + 0.5) * H / rows, (np.arange(cols) + 0.5) * W / cols, indexing="ij")
    centres = np.stack([cx, cy], axis=-1).reshape(-1, 1, 2)
    cells = np.concatenate([np.broadcast_to(centres, (len(centres), len(wh), 2)),
                            np.broadcast_to(wh[None], (len(centres), len(wh), 2))], axis=-1)  # fmt: skip
    return cxcywh_to_xyxy(cells.reshape(-1, 4)).astype(np.float32)


def encode_deltas(gt_xyxy: np.ndarray, ref_xyxy: np.ndarray) -> np.ndarray:
    """(N, 4) box deltas of boxes against reference boxes (anchors or proposals), both xyxy px."""
    return encode_offsets(xyxy_to_cxcywh(np.asarray(gt_xyxy, np.float64)), xyxy_to_cxcywh(np.asarray(ref_xyxy, np.float64)))


def decode_deltas(deltas: np.ndarray, ref_xyxy: np.ndarray) -> np.ndarray:
    """Inverse of `encode_deltas`: (N, 4) xyxy boxes."""
    return cxcywh_to_xyxy(decode_offsets(deltas, xyxy_to_cxcywh(np.asarray(ref_xyxy, np.float64))))


def roi_align(features: torch.Tensor, rois_xyxy: Sequence[torch.Tensor], image_wh: tuple[int, int], size: int, sampling: int) -> torch.Tensor:
    """(R, C, size, size) RoI Align of (B, C, h, w) features over image b's RoIs `rois_xyxy[b]`
    ((R_b, 4) input px): each bin is the mean of sampling x sampling bilinear samples at the
    centres of its sub-bins; cell (i, j) of the map is the value at input ((j + 0.5) W / w,
    (i + 0.5) H / h), samples beyond the outer cell centres take the border value."""
    W, H = image_wh
    n = size * sampling
    steps = (torch.arange(n, dtype=features.dtype) + 0.5) / n  # sub-bin centres in [0, 1]
    out = []
    for b, rois in enumerate(rois_xyxy):
        if len(rois) == 0:
            continue
        x = rois[:, 0:1] + steps[None] * (rois[:, 2:3] - rois[:, 0:1])  # (R, n)
        y = rois[:, 1:2] + steps[None] * (rois[:, 3:4] - rois[:, 1:2])
        gx = (2.0 * x / W - 1.0)[:, None, :].expand(-1, n, -1)
        gy = (2.0 * y / H - 1.0)[:, :, None].expand(-1, -1, n)
        grid = torch.stack([gx, gy], dim=-1).reshape(1, -1, n, 2)  # (1, R * n, n, 2)
        s = F.grid_sample(features[b : b + 1], grid, mode="bilinear", padding_mode="border", align_corners=False)
        s = s.reshape(features.shape[1], len(rois), n, n).permute(1, 0, 2, 3)
        out.append(F.avg_pool2d(s, sampling) if sampling > 1 else s)
    if not out:
        return features.new_zeros((0, features.shape[1], size, size))
    return torch.cat(out)


class _Stack(nn.Module):
    """One convolutional stack (the SSD's blocks) to stride 16, stride-32 context added back."""

    def __init__(self, w: Sequence[int]) -> None:
        super().__init__()
        self.stem = nn.Sequential(conv_bn(3, w[0], 2), separable(w[0], w[1], 2), separable(w[1], w[1], 1))
        self.stage8 = nn.Sequential(separable(w[1], w[2], 2), separable(w[2], w[2], 1))
        self.stage16 = nn.Sequential(separable(w[2], w[3], 2), separable(w[3], w[3], 1), separable(w[3], w[3], 1))
        self.stage32 = nn.Sequential(separable(w[3], w[4], 2), separable(w[4], w[4], 1))
        self.lateral = nn.Conv2d(w[4], w[3], 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f16 = self.stage16(self.stage8(self.stem(x)))
        return f16 + F.interpolate(self.lateral(self.stage32(f16)), size=f16.shape[-2:], mode="nearest")


class FrcnnNet(nn.Module):
    """Stacks (one per encoding) -> stride-16 map -> RPN (objectness, deltas per anchor) and,
    on RoI-Aligned proposals, the box head (class logits, class-specific deltas)."""

    def __init__(self, arch: FrcnnArch) -> None:
        super().__init__()
        self.arch = arch
        c = arch.widths[3]
        self.stacks = nn.ModuleList(_Stack(arch.widths) for _ in arch.encodings)
        n = len(arch.encodings)
        self.fuse = nn.Sequential(nn.Conv2d(n * c, c, 1, bias=False), nn.BatchNorm2d(c), nn.ReLU(inplace=True)) if n > 1 else nn.Identity()
        a = arch.anchors_per_cell
        self.rpn_conv = separable(c, c, 1)
        self.rpn_objectness = nn.Conv2d(c, a, 1)
        self.rpn_deltas = nn.Conv2d(c, 4 * a, 1)
        self.reduce = nn.Sequential(nn.Conv2d(c, arch.head_channels, 1), nn.ReLU(inplace=True))
        k = arch.head_channels * arch.roi_size**2
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(k, arch.fc_width), nn.ReLU(inplace=True),
                                nn.Linear(arch.fc_width, arch.fc_width), nn.ReLU(inplace=True))  # fmt: skip
        self.cls = nn.Linear(arch.fc_width, arch.num_classes + 1)
        self.box = nn.Linear(arch.fc_width, 4 * arch.num_classes)
        nn.init.normal_(self.cls.weight, std=0.01)
        nn.init.normal_(self.box.weight, std=0.001)
        nn.init.zeros_(self.cls.bias)
        nn.init.zeros_(self.box.bias)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3 * streams, H, W) -> (B, C, rows, cols): each stream through its own stack, fused."""
        maps = [stack(x[:, 3 * i : 3 * i + 3]) for i, stack in enumerate(self.stacks)]
        return self.fuse(torch.cat(maps, dim=1)) if len(maps) > 1 else maps[0]

    def rpn(self, f: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Objectness logits (B, A) and deltas (B, A, 4) in `anchor_boxes` order."""
        h = self.rpn_conv(f)
        B = f.shape[0]
        obj = self.rpn_objectness(h).permute(0, 2, 3, 1).reshape(B, -1)
        deltas = self.rpn_deltas(h).permute(0, 2, 3, 1).reshape(B, -1, 4)
        return obj, deltas

    def head(self, f: torch.Tensor, rois_xyxy: Sequence[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Class logits (R, C + 1) and class-specific deltas (R, C, 4) of the RoIs (all images, in order)."""
        a = self.arch
        pooled = roi_align(self.reduce(f), rois_xyxy, (a.input_width_px, a.input_height_px), a.roi_size, a.roi_sampling)
        h = self.fc(pooled)
        return self.cls(h), self.box(h).reshape(-1, a.num_classes, 4)


@dataclass(frozen=True)
class ProposalParams:
    """How RPN outputs become proposals."""

    pre_nms: int = 300  # best-scoring anchors decoded before NMS
    nms_iou: float = 0.7
    post_nms: int = 40  # proposals kept after NMS
    min_size_px: float = 2.0  # proposals narrower or lower than this (input px) are dropped


def proposals(obj_logits: np.ndarray, deltas: np.ndarray, anchors_xyxy: np.ndarray, image_wh: tuple[int, int], p: ProposalParams) -> np.ndarray:
    """(P, 4) proposals xyxy input px of one image, best objectness first: the pre_nms best
    anchors decoded, clipped to the image, small ones dropped, NMS, the post_nms best."""
    obj = np.asarray(obj_logits, np.float64)
    top = np.argsort(-obj, kind="stable")[: p.pre_nms]
    boxes = clip_boxes(decode_deltas(np.asarray(deltas)[top], anchors_xyxy[top]), image_wh[0], image_wh[1])
    big = ((boxes[:, 2] - boxes[:, 0]) >= p.min_size_px) & ((boxes[:, 3] - boxes[:, 1]) >= p.min_size_px)
    boxes, scores = boxes[big], obj[top][big]
    keep = nms(boxes, scores, p.nms_iou, max_keep=p.post_nms)
    return boxes[keep]


def detections_from_head(
    probs: np.ndarray, deltas: np.ndarray, rois_xyxy: np.ndarray, score_threshold: float, nms_iou: float, max_detections: int,
    input_wh: tuple[int, int], image_wh: tuple[int, int],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boxes (N, 4) image px, scores (N,), class ids (N,) from the head's probabilities (R, C + 1),
    class-specific deltas (R, C, 4) and RoIs (R, 4 input px): every (RoI, class) with probability
    >= the threshold, its class's box, per-class NMS, the max_detections best."""
    r, cls = np.nonzero(np.asarray(probs)[:, 1:] >= score_threshold)
    if len(r) == 0:
        return np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64)
    scores = np.asarray(probs, np.float64)[r, cls + 1]
    boxes = decode_deltas(np.asarray(deltas)[r, cls], np.asarray(rois_xyxy)[r])
    sx, sy = image_wh[0] / input_wh[0], image_wh[1] / input_wh[1]
    boxes = clip_boxes(boxes * np.array([sx, sy, sx, sy]), image_wh[0], image_wh[1])
    kept = batched_nms(boxes, scores, cls, nms_iou)[:max_detections]
    return boxes[kept], scores[kept].astype(np.float32), cls[kept].astype(np.int64)


# ---------------------------------------------------------------------------------------------
# weights files


@dataclass(frozen=True)
class FrcnnMeta:
    """What a weights file says about its network."""

    arch: FrcnnArch
    class_names: tuple[str, ...]
    max_depth_m: float = 8.0  # the encodings' parameter used in training
    training: dict[str, Any] | None = None  # how it was trained (informational)

    def to_json(self) -> str:
        return json.dumps({"arch": self.arch.to_json(), "class_names": list(self.class_names),
                           "max_depth_m": self.max_depth_m, "training": self.training or {}}, sort_keys=True)  # fmt: skip

    @staticmethod
    def from_json(text: str) -> "FrcnnMeta":
        d = json.loads(text)
        arch = FrcnnArch.from_json(d["arch"])
        names = tuple(str(n) for n in d["class_names"])
        if len(names) != arch.num_classes:
            raise ValueError(f"{len(names)} class names for {arch.num_classes} classes")
        return FrcnnMeta(arch, names, float(d["max_depth_m"]), d.get("training") or {})


def save_weights(path: str | Path, model: FrcnnNet, meta: FrcnnMeta) -> int:
    """Write a weights file (atomically); returns its size in bytes."""
    return save_weights_file(path, WEIGHTS_FORMAT, WEIGHTS_VERSION, meta.to_json(), model)


def load_weights(path: str | Path) -> tuple[FrcnnNet, FrcnnMeta]:
    """The network (eval mode) and its metadata; anything else is an InputError naming the file."""
    return load_network(path, WEIGHTS_FORMAT, WEIGHTS_VERSION, "F-R-CNN", FrcnnMeta.from_json, lambda meta: FrcnnNet(meta.arch))


def resolve_weights(spec: str) -> Path:
    """A weights path, or a shipped name: `rgb`, `d`, `rgbd_input` (or `frcnn_d` etc.) ->
    semantics/weights/frcnn*.pt."""
    p = Path(spec)
    if p.exists():
        return p
    stem = spec[:-3] if spec.endswith(".pt") else spec
    stem = SHIPPED_NAMES.get(stem, stem)
    shipped = WEIGHTS_DIR / f"{stem}.pt"
    return shipped if stem in ARCHS and shipped.exists() else p


def encode_streams(rgb: np.ndarray, depth_m: np.ndarray, arch: FrcnnArch, max_depth_m: float) -> np.ndarray:
    """H x W x (3 * streams) uint8 input of one frame already at the network size."""
    return np.concatenate([encode_input(rgb, depth_m, e, max_depth_m) for e in arch.encodings], axis=-1)


# ---------------------------------------------------------------------------------------------
# detector


class FrcnnDetector:
    """`--detector frcnn:WEIGHTS`: one Faster R-CNN of any of the three architectures."""

    def __init__(self, weights: str | Path, config: SemanticsConfig) -> None:
        if config.network.threads > 0:
            torch.set_num_threads(config.network.threads)
        self.path = resolve_weights(str(weights))
        self.model, self.meta = load_weights(self.path)
        a = self.meta.arch
        self.anchors = anchor_boxes(a)
        self.input_wh = (a.input_width_px, a.input_height_px)
        self.class_names: tuple[str, ...] = self.meta.class_names
        self.proposal_params = ProposalParams(post_nms=config.network.frcnn_proposals)
        self.score_threshold, self.nms_iou, self.max_detections = config.detection.score_threshold, config.detection.nms_iou, config.network.max_detections
        self.name = ARCH_NAMES[a.kind]

    def prepare(self, rgb: np.ndarray, depth_m: np.ndarray) -> torch.Tensor:
        """(1, 3 * streams, H, W) network input of one frame."""
        rgb_r, depth_r = resize_frame(rgb, depth_m, *self.input_wh)
        return to_tensor(encode_streams(rgb_r, depth_r, self.meta.arch, self.meta.max_depth_m)[None])

    @torch.no_grad()
    def outputs(self, rgb: np.ndarray, depth_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Proposals (P, 4 input px), head probabilities (P, C + 1), class deltas (P, C, 4)."""
        f = self.model.features(self.prepare(rgb, depth_m))
        obj, deltas = self.model.rpn(f)
        rois = proposals(obj[0].numpy(), deltas[0].numpy(), self.anchors, self.input_wh, self.proposal_params)
        logits, box = self.model.head(f, [torch.from_numpy(rois.astype(np.float32))])
        return rois, torch.softmax(logits, dim=-1).numpy(), box.numpy()

    def detect(self, rgb: np.ndarray, depth_m: np.ndarray, stamp_s: float, score_threshold: float | None = None) -> Detections:
        check_frame(rgb, depth_m)
        rois, probs, deltas = self.outputs(rgb, depth_m)
        thr = self.score_threshold if score_threshold is None else score_threshold
        b, s, c = detections_from_head(probs, deltas, rois, thr, self.nms_iou, self.max_detections, self.input_wh, (rgb.shape[1], rgb.shape[0]))
        return Detections(np.asarray(b, np.float32).reshape(-1, 4), s, c, stamp_s)


def make_frcnn_detector(spec: str, config: SemanticsConfig) -> FrcnnDetector:
    """`frcnn:WEIGHTS`: a weights path or a shipped name (rgb, d, rgbd_input)."""
    spec = spec.strip()
    if not spec or "," in spec:
        raise InputError("--detector", f"frcnn:{spec}: expected frcnn:WEIGHTS (a .pt path or rgb, d, rgbd_input)")
    return FrcnnDetector(spec, config)
