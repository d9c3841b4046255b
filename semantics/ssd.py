"""The thesis' SSD detector family in PyTorch (§4.1.2): a small SSD, its default boxes, the two fusions, the weights files.

- `SsdNet`: a MobileNet-like backbone of depthwise-separable convolutions and an SSDLite
  multibox head on five feature maps (strides 8 to 128). One network per input encoding:
  `rgb` (SSD-RGB), `depth_jet` (SSD-D, jet-coloured depth), `depth_overlay` (SSD-D+, the
  RGB-overlaid depth of §4.1.3) and `rgbd_input_fusion` (R[GB]-D, §4.1.1.1); the encodings
  themselves are `semantics.encodings`.
- Default boxes (cx, cy, w, h), normalised by the input width and height; box offsets are
  encoded as in SSD: ((g_c - d_c) / (0.1 d_wh), log(g_wh / d_wh) / 0.2).
- Fusions of two networks (§4.1.2): decision level — weighted average of the two networks'
  class probabilities and box offsets per default box (one weight, or one per class learned on
  held-out frames: `semantics.fusion_weights`), then one NMS; detection level — both networks'
  candidate boxes pooled into one NMS.
- Weights: `torch.save` of a dict of plain values (format tag, JSON metadata string, state
  dict of tensors), read back with `torch.load(weights_only=True)`, so a file that would run
  code is refused (InputError).

Network class index 0 is background; class k >= 1 is `class_names[k - 1]`. Detections'
`class_ids` index `class_names` (the weights' classes).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np
import torch
from torch import nn

from slam.config import SemanticsConfig
from slam.errors import InputError
from slam.types import Detections
from semantics.boxes import batched_nms, clip_boxes
from semantics.encodings import input_fusion_rgbd, jet_depth, rgb_overlaid_jet
from semantics.weights_file import load_network, save_weights_file

ENCODINGS = ("rgb", "depth_jet", "depth_overlay", "rgbd_input_fusion")
ENCODING_NAMES = {"rgb": "SSD-RGB", "depth_jet": "SSD-D", "depth_overlay": "SSD-D+", "rgbd_input_fusion": "SSD-R[GB]-D"}
WEIGHTS_FORMAT = "semantic-slam-ssd"
WEIGHTS_VERSION = 1
WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
CENTRE_VARIANCE = 0.1  # SSD's box-offset variances (centre, size)
SIZE_VARIANCE = 0.2
INPUT_MEAN = 127.5  # input pixels (0-255) are mapped to (x - mean) / scale
INPUT_SCALE = 64.0


# ---------------------------------------------------------------------------------------------
# input encodings


def encode_input(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    encoding: str,
    max_depth_m: float = 8.0,
    grey_min: float = 0.6,
    grey_max: float = 1.4,
) -> np.ndarray:
    """HxWx3 uint8 network input of one frame in the given encoding (images already at the
    network's input size)."""
    if encoding == "rgb":
        return np.ascontiguousarray(rgb, dtype=np.uint8)
    if encoding == "depth_jet":
        return jet_depth(depth_m, max_depth_m)
    if encoding == "depth_overlay":
        return rgb_overlaid_jet(rgb, depth_m, grey_min, grey_max)
    if encoding == "rgbd_input_fusion":
        return input_fusion_rgbd(rgb, depth_m, max_depth_m)
    raise ValueError(f"unknown encoding '{encoding}' (expected one of {', '.join(ENCODINGS)})")


def resize_frame(rgb: np.ndarray, depth_m: np.ndarray, width_px: int, height_px: int) -> tuple[np.ndarray, np.ndarray]:
    """Colour resized with area/linear interpolation, depth with nearest neighbour (no mixing of
    'no depth' with valid depth)."""
    h, w = rgb.shape[:2]
    if (w, h) == (width_px, height_px):
        return rgb, np.asarray(depth_m, np.float32)
    interp = cv2.INTER_AREA if width_px < w else cv2.INTER_LINEAR
    rgb_r = cv2.resize(rgb, (width_px, height_px), interpolation=interp)
    depth_r = cv2.resize(np.asarray(depth_m, np.float32), (width_px, height_px), interpolation=cv2.INTER_NEAREST)
    return rgb_r, depth_r


def to_tensor(images_hwc: Sequence[np.ndarray] | np.ndarray) -> torch.Tensor:
    """(B, 3, H, W) float32 network input from B HxWx3 uint8 images."""
    return normalise(uint8_to_float(images_hwc))


def uint8_to_float(images_hwc: Sequence[np.ndarray] | np.ndarray) -> torch.Tensor:
    """(B, 3, H, W) float32 0-255 from B HxWx3 uint8 images."""
    arr = np.ascontiguousarray(np.asarray(images_hwc, np.uint8))
    arr = arr.reshape(-1, *arr.shape[-3:])
    return torch.from_numpy(arr).permute(0, 3, 1, 2).to(torch.float32).contiguous()


def normalise(x_0_255: torch.Tensor) -> torch.Tensor:
    """The network's input scaling of 0-255 pixel values."""
    return (x_0_255 - INPUT_MEAN) / INPUT_SCALE


# ---------------------------------------------------------------------------------------------
# architecture and default boxes


@dataclass(frozen=True)
class SsdArch:
    """Everything that fixes the network's shape and its default boxes."""

    input_width_px: int = 160
    input_height_px: int = 120
    num_classes: int = 16  # object classes, background excluded
    widths: tuple[int, ...] = (16, 32, 64, 128, 192, 128, 128)  # stem, stride 4, 8, 16, 32, 64, 128
    scales: tuple[float, ...] = (0.07, 0.15, 0.33, 0.55, 0.8, 0.95)  # default-box size / shorter input side per map (+1)
    aspect_ratios: tuple[tuple[float, ...], ...] = ((2.0,), (2.0, 3.0), (2.0, 3.0), (2.0, 3.0), (2.0, 3.0))

    def to_json(self) -> dict[str, Any]:
        return {
            "input_width_px": self.input_width_px,
            "input_height_px": self.input_height_px,
            "num_classes": self.num_classes,
            "widths": list(self.widths),
            "scales": list(self.scales),
            "aspect_ratios": [list(a) for a in self.aspect_ratios],
        }

    @staticmethod
    def from_json(d: dict[str, Any]) -> "SsdArch":
        return SsdArch(
            int(d["input_width_px"]), int(d["input_height_px"]), int(d["num_classes"]),
            tuple(int(x) for x in d["widths"]), tuple(float(x) for x in d["scales"]),
            tuple(tuple(float(x) for x in a) for a in d["aspect_ratios"]),
        )  # fmt: skip

    @property
    def boxes_per_cell(self) -> list[int]:
        """Default boxes per cell of each feature map: ratio 1 at two sizes, then r and 1/r per ratio."""
        return [2 + 2 * len(a) for a in self.aspect_ratios]

    def feature_map_sizes(self) -> list[tuple[int, int]]:
        """(rows, cols) of the five prediction maps (strides 8, 16, 32, 64, 128); every 3x3
        stride-2 convolution with padding 1 maps n to ceil(n / 2)."""
        h, w = self.input_height_px, self.input_width_px
        sizes = []
        for level in range(7):  # stem (2), 4, 8, 16, 32, 64, 128
            h, w = (h + 1) // 2, (w + 1) // 2
            if level >= 2:
                sizes.append((h, w))
        return sizes


def default_boxes(arch: SsdArch) -> np.ndarray:
    """(A, 4) default boxes (cx, cy, w, h), normalised by the input width and height, in the
    order of the network's output: map, row, column, box in cell."""
    W, H = arch.input_width_px, arch.input_height_px
    short = float(min(W, H))
    out = []
    for k, ((fh, fw), ratios) in enumerate(zip(arch.feature_map_sizes(), arch.aspect_ratios)):
        s, s_next = arch.scales[k], arch.scales[k + 1]
        sizes_px = [(s * short, s * short), (math.sqrt(s * s_next) * short,) * 2]
        for r in ratios:
            q = math.sqrt(r)
            sizes_px += [(s * short * q, s * short / q), (s * short / q, s * short * q)]
        wh = np.array([(w / W, h / H) for w, h in sizes_px])  # (B, 2)
        cy, cx = np.meshgrid((np.arange(fh) + 0.5) / fh, (np.arange(fw) + 0.5) / fw, indexing="ij")
        centres = np.stack([cx, cy], axis=-1).reshape(-1, 1, 2)
        cells = np.concatenate([np.broadcast_to(centres, (len(centres), len(wh), 2)),
                                np.broadcast_to(wh[None], (len(centres), len(wh), 2))], axis=-1)  # fmt: skip
        out.append(cells.reshape(-1, 4))
    return np.concatenate(out).astype(np.float32)


def cxcywh_to_xyxy(b: np.ndarray) -> np.ndarray:
    b = np.asarray(b)
    return np.concatenate([b[..., :2] - b[..., 2:] / 2, b[..., :2] + b[..., 2:] / 2], axis=-1)


def xyxy_to_cxcywh(b: np.ndarray) -> np.ndarray:
    b = np.asarray(b)
    return np.concatenate([(b[..., :2] + b[..., 2:]) / 2, b[..., 2:] - b[..., :2]], axis=-1)


def encode_offsets(gt_cxcywh: np.ndarray, defaults_cxcywh: np.ndarray) -> np.ndarray:
    """SSD box offsets of ground-truth boxes against their default boxes (both (N, 4) cxcywh)."""
    g, d = np.asarray(gt_cxcywh, np.float64), np.asarray(defaults_cxcywh, np.float64)
    c = (g[:, :2] - d[:, :2]) / (CENTRE_VARIANCE * d[:, 2:])
    s = np.log(np.maximum(g[:, 2:], 1e-9) / d[:, 2:]) / SIZE_VARIANCE
    return np.concatenate([c, s], axis=1).astype(np.float32)


def decode_offsets(offsets: np.ndarray, defaults_cxcywh: np.ndarray) -> np.ndarray:
    """Inverse of `encode_offsets`: (N, 4) cxcywh boxes from offsets and default boxes."""
    o, d = np.asarray(offsets, np.float64), np.asarray(defaults_cxcywh, np.float64)
    c = d[:, :2] + o[:, :2] * CENTRE_VARIANCE * d[:, 2:]
    s = d[:, 2:] * np.exp(np.clip(o[:, 2:] * SIZE_VARIANCE, -10.0, 10.0))
    return np.concatenate([c, s], axis=1)


def conv_bn(cin: int, cout: int, stride: int) -> nn.Sequential:
    """3x3 convolution (stride) with batch norm and ReLU (the SSD and Faster R-CNN stems)."""
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


def separable(cin: int, cout: int, stride: int) -> nn.Sequential:
    """Depthwise 3x3 (stride) + pointwise 1x1, each with batch norm and ReLU (MobileNet)."""
    return nn.Sequential(
        nn.Conv2d(cin, cin, 3, stride, 1, groups=cin, bias=False), nn.BatchNorm2d(cin), nn.ReLU(inplace=True),
        nn.Conv2d(cin, cout, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True),
    )  # fmt: skip


class SsdNet(nn.Module):
    """Backbone of depthwise-separable convolutions; an SSDLite head (depthwise 3x3 + pointwise
    1x1) on each of the five maps predicts per default box 4 offsets and num_classes + 1 logits."""

    def __init__(self, arch: SsdArch) -> None:
        super().__init__()
        self.arch = arch
        w = arch.widths
        self.stem = nn.Sequential(conv_bn(3, w[0], 2), separable(w[0], w[1], 2), separable(w[1], w[1], 1))
        self.stage8 = nn.Sequential(separable(w[1], w[2], 2), separable(w[2], w[2], 1))
        self.stage16 = nn.Sequential(separable(w[2], w[3], 2), separable(w[3], w[3], 1), separable(w[3], w[3], 1))
        self.stage32 = nn.Sequential(separable(w[3], w[4], 2), separable(w[4], w[4], 1))
        self.stage64 = separable(w[4], w[5], 2)
        self.stage128 = separable(w[5], w[6], 2)
        n_out = 4 + arch.num_classes + 1
        self.heads = nn.ModuleList()
        for cin, b in zip(w[2:], arch.boxes_per_cell):
            self.heads.append(nn.Sequential(
                nn.Conv2d(cin, cin, 3, 1, 1, groups=cin, bias=False), nn.BatchNorm2d(cin), nn.ReLU(inplace=True),
                nn.Conv2d(cin, b * n_out, 1),
            ))  # fmt: skip

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 3, H, W) -> offsets (B, A, 4) and class logits (B, A, num_classes + 1)."""
        f8 = self.stage8(self.stem(x))
        f16 = self.stage16(f8)
        f32 = self.stage32(f16)
        f64 = self.stage64(f32)
        f128 = self.stage128(f64)
        n_out = 4 + self.arch.num_classes + 1
        outs = []
        for f, head in zip((f8, f16, f32, f64, f128), self.heads):
            o = head(f)  # (B, boxes * n_out, h, w)
            outs.append(o.permute(0, 2, 3, 1).reshape(o.shape[0], -1, n_out))
        out = torch.cat(outs, dim=1)
        return out[..., :4], out[..., 4:]


# ---------------------------------------------------------------------------------------------
# post-processing and the two fusions


@dataclass(frozen=True)
class PostProcess:
    """Thresholds of turning per-default-box outputs into detections."""

    score_threshold: float = 0.3  # class probability below this is no candidate
    nms_iou: float = 0.45  # per-class NMS threshold
    top_k: int = 200  # candidates per class before NMS
    max_detections: int = 100  # detections per image after NMS

    @staticmethod
    def from_config(config: SemanticsConfig) -> "PostProcess":
        return PostProcess(config.detection.score_threshold, config.detection.nms_iou, config.network.ssd_top_k, config.network.max_detections)


def candidates_from_outputs(
    offsets: np.ndarray,
    probs: np.ndarray,
    defaults_cxcywh: np.ndarray,
    post: PostProcess,
    image_wh: tuple[int, int],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The candidates before NMS: boxes (N, 4) image px (clipped), scores (N,), class ids (N,)
    (0-based object classes) of every (default box, class) whose probability is at least the
    threshold, at most top_k per class. `offsets` are (A, 4), or (A, C, 4) with one box per
    object class (class-specific decision-level fusion); `probs` (A, C + 1), column 0 background."""
    obj = np.asarray(probs, np.float64)[:, 1:]
    anchor_idx, cls = np.nonzero(obj >= post.score_threshold)
    scores = obj[anchor_idx, cls]
    if len(scores) == 0:
        return np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64)
    keep = []
    for c in np.unique(cls):
        sel = np.flatnonzero(cls == c)
        keep.append(sel[np.argsort(-scores[sel], kind="stable")[: post.top_k]])
    sel = np.concatenate(keep)
    anchor_idx, cls, scores = anchor_idx[sel], cls[sel], scores[sel]
    off = np.asarray(offsets)
    off = off[anchor_idx, cls] if off.ndim == 3 else off[anchor_idx]
    boxes = cxcywh_to_xyxy(decode_offsets(off, defaults_cxcywh[anchor_idx]))
    boxes = boxes * np.array([image_wh[0], image_wh[1], image_wh[0], image_wh[1]], np.float64)
    boxes = clip_boxes(boxes, image_wh[0], image_wh[1])
    return boxes, scores.astype(np.float32), cls.astype(np.int64)


def nms_detections(
    boxes: np.ndarray, scores: np.ndarray, class_ids: np.ndarray, nms_iou: float, max_detections: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-class NMS at `nms_iou` over (boxes (N, 4) px, scores (N,), class ids (N,)); the
    max_detections best survivors, highest score first."""
    boxes = np.asarray(boxes).reshape(-1, 4)
    scores, class_ids = np.asarray(scores, np.float32), np.asarray(class_ids, np.int64)
    if len(scores) == 0:
        return boxes, scores, class_ids
    kept = batched_nms(boxes, scores, class_ids, nms_iou)[:max_detections]
    return boxes[kept], scores[kept], class_ids[kept]


def detections_from_outputs(
    offsets: np.ndarray,
    probs: np.ndarray,
    defaults_cxcywh: np.ndarray,
    post: PostProcess,
    image_wh: tuple[int, int],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boxes (N, 4) image px (clipped), scores (N,), class ids (N,) (0-based object classes)
    from one image's offsets and class probabilities (`candidates_from_outputs`), then per-class
    NMS and the max_detections best."""
    b, s, c = candidates_from_outputs(offsets, probs, defaults_cxcywh, post, image_wh)
    return nms_detections(b, s, c, post.nms_iou, post.max_detections)


def fuse_decision(
    offsets_a: np.ndarray, probs_a: np.ndarray, offsets_b: np.ndarray, probs_b: np.ndarray, weight_a: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Decision-level fusion (§4.1.2.1): per default box, the weighted average of the two
    networks' box offsets and of their class probabilities (weight_a for network a, 1 - weight_a
    for b). `weight_a` is one number, or one per object class (C,) (the class-specific relation
    of §5.1.2, `semantics.fusion_weights`): then class c's probability and its own box offsets
    (A, C, 4) use weight_a[c], the background column their mean. Both networks must share the
    default boxes and the classes."""
    if np.shape(offsets_a) != np.shape(offsets_b) or np.shape(probs_a) != np.shape(probs_b):
        raise ValueError("decision-level fusion needs two networks with the same default boxes and classes")
    oa, ob, pa, pb = (np.asarray(x) for x in (offsets_a, offsets_b, probs_a, probs_b))
    w = np.asarray(weight_a, np.float64)
    if w.ndim == 0:
        wa = float(w)
        return wa * oa + (1.0 - wa) * ob, wa * pa + (1.0 - wa) * pb
    if w.shape != (pa.shape[1] - 1,):
        raise ValueError(f"{w.shape[0]} class weights for {pa.shape[1] - 1} classes")
    w_cols = np.concatenate([[w.mean()], w])  # background, then the object classes
    wo = w[None, :, None]
    offsets = wo * oa[:, None, :] + (1.0 - wo) * ob[:, None, :]
    return offsets.astype(np.float32), (w_cols * pa + (1.0 - w_cols) * pb).astype(np.float32)


def fuse_detections(
    a: tuple[np.ndarray, np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray, np.ndarray], nms_iou: float, max_detections: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Detection-level fusion (§4.1.2.2): both networks' (boxes, scores, class ids) pooled into
    one per-class NMS; the max_detections best, highest score first. The detector pools the
    candidates before any NMS (`candidates_from_outputs`), so each box competes with both
    networks' boxes at once (the thesis' single NMS over all boxes)."""
    boxes = np.concatenate([np.asarray(a[0], np.float32).reshape(-1, 4), np.asarray(b[0], np.float32).reshape(-1, 4)])
    scores = np.concatenate([np.asarray(a[1], np.float32), np.asarray(b[1], np.float32)])
    cls = np.concatenate([np.asarray(a[2], np.int64), np.asarray(b[2], np.int64)])
    return nms_detections(boxes, scores, cls, nms_iou, max_detections)


# ---------------------------------------------------------------------------------------------
# weights files


@dataclass(frozen=True)
class SsdMeta:
    """What a weights file says about its network."""

    arch: SsdArch
    encoding: str
    class_names: tuple[str, ...]
    max_depth_m: float = 8.0  # the encodings' parameters used in training
    grey_min: float = 0.6
    grey_max: float = 1.4
    training: dict[str, Any] | None = None  # how it was trained (informational)

    def to_json(self) -> str:
        return json.dumps({
            "arch": self.arch.to_json(), "encoding": self.encoding, "class_names": list(self.class_names),
            "max_depth_m": self.max_depth_m, "grey_min": self.grey_min, "grey_max": self.grey_max,
            "training": self.training or {},
        }, sort_keys=True)  # fmt: skip

    @staticmethod
    def from_json(text: str) -> "SsdMeta":
        d = json.loads(text)
        enc = str(d["encoding"])
        if enc not in ENCODINGS:
            raise ValueError(f"unknown encoding '{enc}'")
        names = tuple(str(n) for n in d["class_names"])
        arch = SsdArch.from_json(d["arch"])
        if len(names) != arch.num_classes:
            raise ValueError(f"{len(names)} class names for {arch.num_classes} classes")
        return SsdMeta(arch, enc, names, float(d["max_depth_m"]), float(d["grey_min"]), float(d["grey_max"]), d.get("training") or {})


def save_weights(path: str | Path, model: SsdNet, meta: SsdMeta) -> int:
    """Write a weights file (atomically); returns its size in bytes. Tensors are stored as float32."""
    return save_weights_file(path, WEIGHTS_FORMAT, WEIGHTS_VERSION, meta.to_json(), model)


def resolve_weights(spec: str) -> Path:
    """A weights path, or the name of shipped weights: `rgb` -> semantics/weights/ssd_rgb.pt,
    `ssd_rgb` or `ssd_rgb.pt` likewise."""
    p = Path(spec)
    if p.exists():
        return p
    name = spec if spec.startswith("ssd_") else f"ssd_{spec}"
    shipped = WEIGHTS_DIR / (name if name.endswith(".pt") else f"{name}.pt")
    return shipped if shipped.exists() else p


def load_weights(path: str | Path) -> tuple[SsdNet, SsdMeta]:
    """The network (in eval mode) and its metadata. Anything but a plain-tensor weights file of
    this format — a pickle that would run code, a truncated file, a state dict that does not fit
    the metadata — is an InputError naming the file."""
    return load_network(path, WEIGHTS_FORMAT, WEIGHTS_VERSION, "SSD", SsdMeta.from_json, lambda meta: SsdNet(meta.arch))


# ---------------------------------------------------------------------------------------------
# detectors


class SsdNetwork:
    """One loaded network: frame -> per-default-box offsets and class probabilities."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.model, self.meta = load_weights(self.path)
        self.defaults = default_boxes(self.meta.arch)

    def prepare(self, rgb: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        """HxWx3 uint8 input at the network's size, in its encoding."""
        a = self.meta.arch
        rgb_r, depth_r = resize_frame(rgb, depth_m, a.input_width_px, a.input_height_px)
        return encode_input(rgb_r, depth_r, self.meta.encoding, self.meta.max_depth_m, self.meta.grey_min, self.meta.grey_max)

    @torch.no_grad()
    def outputs(self, rgb: np.ndarray, depth_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Offsets (A, 4) and softmax class probabilities (A, C + 1) of one frame."""
        loc, logits = self.model(to_tensor(self.prepare(rgb, depth_m)[None]))
        return loc[0].numpy(), torch.softmax(logits[0], dim=-1).numpy()


def check_frame(rgb: np.ndarray, depth_m: np.ndarray) -> None:
    """ValueError unless `rgb` is HxWx3 and `depth_m` HxW of the same size."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or depth_m.shape != rgb.shape[:2]:
        raise ValueError(f"need HxWx3 colour and HxW depth of the same size, got {rgb.shape} and {depth_m.shape}")


class SsdDetector:
    """`--detector ssd:WEIGHTS`: one SSD network (any encoding). `class_names` are the weights'."""

    def __init__(self, weights: str | Path, config: SemanticsConfig) -> None:
        if config.network.threads > 0:
            torch.set_num_threads(config.network.threads)
        self.net = SsdNetwork(resolve_weights(str(weights)))
        self.class_names: tuple[str, ...] = self.net.meta.class_names
        self.post = PostProcess.from_config(config)
        self.name = ENCODING_NAMES[self.net.meta.encoding]

    def detect(self, rgb: np.ndarray, depth_m: np.ndarray, stamp_s: float) -> Detections:
        check_frame(rgb, depth_m)
        loc, probs = self.net.outputs(rgb, depth_m)
        b, s, c = detections_from_outputs(loc, probs, self.net.defaults, self.post, (rgb.shape[1], rgb.shape[0]))
        return Detections(b.astype(np.float32), s, c, stamp_s)


class FusedSsdDetector:
    """`--detector ssd:A,B`: two SSD networks fused at the decision or the detection level
    (§4.1.2; `semantics.fusion.level`; decision: `semantics.fusion.decision_class_weights` per class
    where learned, else `semantics.fusion.decision_weight` for network A)."""

    def __init__(self, weights_a: str | Path, weights_b: str | Path, config: SemanticsConfig, mode: str | None = None) -> None:
        if config.network.threads > 0:
            torch.set_num_threads(config.network.threads)
        self.mode = mode or config.fusion.level
        if self.mode not in ("decision", "detection"):
            raise InputError("--detector", f"unknown SSD fusion '{self.mode}' (expected decision or detection)")
        self.a = SsdNetwork(resolve_weights(str(weights_a)))
        self.b = SsdNetwork(resolve_weights(str(weights_b)))
        if self.a.meta.class_names != self.b.meta.class_names:
            raise InputError(self.b.path, f"classes differ from {self.a.path}'s; fused networks need the same classes")
        if self.mode == "decision" and self.a.meta.arch != self.b.meta.arch:
            raise InputError(self.b.path, f"architecture differs from {self.a.path}'s; decision-level fusion needs the same default boxes")
        self.class_names: tuple[str, ...] = self.a.meta.class_names
        self.weight_a: float | np.ndarray = config.fusion.decision_weight
        self.class_weights_path: Path | None = None
        self.post = PostProcess.from_config(config)
        self.name = f"{self.mode}({ENCODING_NAMES[self.a.meta.encoding]}, {ENCODING_NAMES[self.b.meta.encoding]})"
        if self.mode == "decision":
            self._use_class_weights(config.fusion.decision_class_weights)

    def _use_class_weights(self, setting: str) -> None:
        """`semantics.fusion.decision_class_weights`: auto (the pair's file beside A's weights when
        present), none, or a path; the file must have been learned for these two networks."""
        from semantics.fusion_weights import default_path, fitting_class_weights

        if setting == "none":
            return
        path = default_path(self.a.path, self.b.path) if setting == "auto" else Path(setting)
        if setting == "auto" and not path.exists():
            return
        self.weight_a = fitting_class_weights(path, self.a.path, self.b.path, self.class_names)
        self.class_weights_path = path
        self.name = f"decision-learned({ENCODING_NAMES[self.a.meta.encoding]}, {ENCODING_NAMES[self.b.meta.encoding]})"

    def detect(self, rgb: np.ndarray, depth_m: np.ndarray, stamp_s: float) -> Detections:
        check_frame(rgb, depth_m)
        wh = (rgb.shape[1], rgb.shape[0])
        loc_a, p_a = self.a.outputs(rgb, depth_m)
        loc_b, p_b = self.b.outputs(rgb, depth_m)
        if self.mode == "decision":
            loc, p = fuse_decision(loc_a, p_a, loc_b, p_b, self.weight_a)
            b, s, c = detections_from_outputs(loc, p, self.a.defaults, self.post, wh)
        else:
            ca = candidates_from_outputs(loc_a, p_a, self.a.defaults, self.post, wh)
            cb = candidates_from_outputs(loc_b, p_b, self.b.defaults, self.post, wh)
            b, s, c = fuse_detections(ca, cb, self.post.nms_iou, self.post.max_detections)
        return Detections(np.asarray(b, np.float32).reshape(-1, 4), np.asarray(s, np.float32), np.asarray(c, np.int64), stamp_s)


def make_ssd_detector(spec: str, config: SemanticsConfig) -> SsdDetector | FusedSsdDetector:
    """`A` -> one network; `A,B` -> two networks fused (semantics.fusion.level). A and B are weights
    paths or shipped names (rgb, depth_jet, depth_overlay, rgbd_input_fusion)."""
    parts = [p.strip() for p in spec.split(",")]
    if len(parts) == 1 and parts[0]:
        return SsdDetector(parts[0], config)
    if len(parts) == 2 and all(parts):
        return FusedSsdDetector(parts[0], parts[1], config)
    raise InputError("--detector", f"ssd:{spec}: expected ssd:WEIGHTS or ssd:WEIGHTS_A,WEIGHTS_B")
