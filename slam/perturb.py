"""Fault injection: a damaged copy of any source, for robustness tests (`slam perturb`).

A fault is written `KIND[:PARAM][@START-END]` (frame indices of the source, END exclusive;
without a range the fault applies to every frame). Kinds and their PARAM:

| kind | PARAM (default) | what it does |
|---|---|---|
| `drop` | fraction (0.1) | drops frames at random |
| `duplicate` | fraction (0.05) | writes frames twice with the same stamp |
| `reorder` | fraction (0.05) | swaps a frame with the next one (stamps go backwards) |
| `desync` | frames (3) | depth comes from N frames later than its colour (same stamps) |
| `black` | — | colour all black |
| `depth_holes` | fraction (0.3) | zeroes random rectangles covering about that fraction of depth |
| `zero_depth` | — | depth all zero |
| `noise` | fraction (0.05) | salt-and-pepper noise on that fraction of colour pixels |
| `blur` | kernel px (15) | horizontal motion blur |
| `kidnap` | frames (60) | at START the camera jumps: N frames are cut, later stamps close the gap |
| `corrupt` | fraction (0.02) | bags only: scrambles the payload of image messages |
| `truncate` | fraction (0.02) | bags only: cuts image messages to half their length |

Randomness comes from `--seed`, so the same command writes the same damage.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from slam.errors import InputError
from slam.sources.base import Source
from slam.trajectory import poses_at
from slam.types import RGBDFrame, Trajectory

DEFAULTS = {
    "drop": 0.1, "duplicate": 0.05, "reorder": 0.05, "desync": 3, "black": None, "depth_holes": 0.3,
    "zero_depth": None, "noise": 0.05, "blur": 15, "kidnap": 60, "corrupt": 0.02, "truncate": 0.02,
}
BAG_ONLY = ("corrupt", "truncate")


@dataclass(frozen=True)
class Fault:
    kind: str
    param: float | None
    start: int
    end: int | None  # exclusive; None = to the end

    def covers(self, index: int) -> bool:
        return index >= self.start and (self.end is None or index < self.end)

    def __str__(self) -> str:
        p = "" if self.param is None else f":{self.param:g}"
        r = "" if (self.start == 0 and self.end is None) else f"@{self.start}-{'' if self.end is None else self.end}"
        return f"{self.kind}{p}{r}"


def parse_fault(text: str) -> Fault:
    spec, _, rng = text.partition("@")
    kind, _, param = spec.partition(":")
    kind = kind.strip().lower().replace("-", "_")
    if kind not in DEFAULTS:
        raise InputError("--fault", f"unknown fault '{kind}' (kinds: {', '.join(DEFAULTS)})")
    value = DEFAULTS[kind]
    if param:
        try:
            value = float(param)
        except ValueError:
            raise InputError("--fault", f"'{text}': parameter '{param}' is not a number") from None
        if value < 0 or (kind in ("drop", "duplicate", "reorder", "depth_holes", "noise", "corrupt", "truncate") and value > 1):
            raise InputError("--fault", f"'{text}': parameter {value:g} is out of range")
    start, end = 0, None
    if rng:
        a, _, b = rng.partition("-")
        try:
            start = int(a)
            end = int(b) if b else None
        except ValueError:
            raise InputError("--fault", f"'{text}': range must be START-END frame indices") from None
        if start < 0 or (end is not None and end <= start):
            raise InputError("--fault", f"'{text}': empty or negative frame range")
    return Fault(kind, value, start, end)


@dataclass(frozen=True)
class _Out:
    stamp_s: float
    rgb_index: int  # source frame that gives colour (and the ground-truth pose)
    depth_index: int  # source frame that gives depth


def plan_frames(stamps_s: np.ndarray, faults: list[Fault], rng: np.random.Generator) -> list[_Out]:
    """Which source frames are written, in which order and with which stamps (no decoding)."""
    n = len(stamps_s)
    desync = [f for f in faults if f.kind == "desync"]
    out: list[_Out] = []
    shift_s = 0.0
    skip_until = -1
    for i in range(n):
        if i < skip_until:
            continue
        for f in faults:
            if f.kind == "kidnap" and i == f.start and f.param:
                cut = int(f.param)
                if i + cut < n:
                    shift_s += stamps_s[i + cut] - stamps_s[i]
                    skip_until = i + cut
        if i < skip_until:
            continue
        if any(f.kind == "drop" and f.covers(i) and rng.random() < f.param for f in faults):
            continue
        d = i
        for f in desync:
            if f.covers(i):
                d = min(i + int(f.param), n - 1)
        o = _Out(float(stamps_s[i] - shift_s), i, d)
        out.append(o)
        if any(f.kind == "duplicate" and f.covers(i) and rng.random() < f.param for f in faults):
            out.append(o)
    for f in faults:
        if f.kind != "reorder":
            continue
        k = 0
        while k < len(out) - 1:
            if f.covers(out[k].rgb_index) and rng.random() < f.param:
                out[k], out[k + 1] = out[k + 1], out[k]
                k += 2
            else:
                k += 1
    return out


def _damage_pixels(frame_index: int, rgb: np.ndarray, depth: np.ndarray, faults: list[Fault], seed: int):
    rng = np.random.default_rng([seed, 7, frame_index])
    for f in faults:
        if not f.covers(frame_index):
            continue
        if f.kind == "black":
            rgb = np.zeros_like(rgb)
        elif f.kind == "zero_depth":
            depth = np.zeros_like(depth)
        elif f.kind == "depth_holes":
            depth = depth.copy()
            h, w = depth.shape
            target = f.param * h * w
            holed = 0
            while holed < target:
                hh, ww = rng.integers(h // 20 + 1, h // 4 + 2), rng.integers(w // 20 + 1, w // 4 + 2)
                y, x = rng.integers(0, h - hh + 1), rng.integers(0, w - ww + 1)
                holed += int(np.count_nonzero(depth[y:y + hh, x:x + ww] > 0)) + 1
                depth[y:y + hh, x:x + ww] = 0.0
        elif f.kind == "noise":
            rgb = rgb.copy()
            mask = rng.random(rgb.shape[:2]) < f.param
            salt = rng.random(rgb.shape[:2]) < 0.5
            rgb[mask & salt] = 255
            rgb[mask & ~salt] = 0
        elif f.kind == "blur":
            k = max(int(f.param), 1)
            kernel = np.full((1, k), 1.0 / k, dtype=np.float32)
            rgb = cv2.filter2D(rgb, -1, kernel)
    return rgb, depth


class PerturbedSource(Source):
    """`base` with the frame-level faults applied, streamed lazily."""

    def __init__(self, base: Source, faults: list[Fault], seed: int = 0) -> None:
        self.base = base
        self.path = base.path
        self.format = base.format
        self.depth_registered = base.depth_registered
        self.faults = [f for f in faults if f.kind not in BAG_ONLY]
        self.seed = seed
        self._camera = base.camera
        self._plan = plan_frames(base.stamps_s, self.faults, np.random.default_rng([seed, 3]))
        gt = base.ground_truth
        self._gt = None
        if gt is not None:
            mask, poses = poses_at(gt, base.stamps_s[[o.rgb_index for o in self._plan]], 0.02)
            stamps = np.array([o.stamp_s for o in self._plan])[mask]
            order = np.argsort(stamps, kind="stable")
            self._gt = Trajectory(stamps[order], poses[order])

    @property
    def stamps_s(self) -> np.ndarray:
        return np.array([o.stamp_s for o in self._plan])

    def __len__(self) -> int:
        return len(self._plan)

    def __iter__(self) -> Iterator[RGBDFrame]:
        need: dict[int, int] = {}  # source index -> times still needed
        for o in self._plan:
            need[o.rgb_index] = need.get(o.rgb_index, 0) + 1
            need[o.depth_index] = need.get(o.depth_index, 0) + 1
        held: dict[int, RGBDFrame] = {}
        src = iter(self.base)
        next_src = 0
        for k, o in enumerate(self._plan):
            while max(o.rgb_index, o.depth_index) not in held or min(o.rgb_index, o.depth_index) not in held:
                frame = next(src)
                if next_src in need:
                    held[next_src] = frame
                next_src += 1
            c, d = held[o.rgb_index], held[o.depth_index]
            rgb, depth = _damage_pixels(o.rgb_index, c.rgb, d.depth_m, self.faults, self.seed)
            yield RGBDFrame(k, o.stamp_s, rgb, depth, c.camera)
            for idx in (o.rgb_index, o.depth_index):
                need[idx] -= 1
                if need[idx] == 0:
                    held.pop(idx, None)

    def info(self):
        return self.base.info()


def damaging(faults: list[Fault], seed: int):
    """A `damage` hook for write_bag: scrambles (corrupt) or cuts (truncate) image messages at random."""
    bad = [f for f in faults if f.kind in BAG_ONLY]
    if not bad:
        return None
    rng = np.random.default_rng([seed, 11])

    def damage(frame_index: int, raw: bytes) -> bytes:
        for f in bad:
            if f.covers(frame_index) and rng.random() < f.param:
                if f.kind == "truncate":
                    return raw[: len(raw) // 2]
                b = bytearray(raw)
                if len(b) > 32:
                    b[32:] = rng.integers(0, 256, len(b) - 32, dtype=np.uint8).tobytes()
                return bytes(b)
        return raw

    return damage


def perturb(source: Source, out: Path, faults: list[Fault], *, fmt: str, seed: int = 0, overwrite: bool = False) -> int:
    """Write the damaged copy: a TUM folder (fmt "tum") or a bag ("ros1", "ros2")."""
    if fmt == "tum" and any(f.kind in BAG_ONLY for f in faults):
        raise InputError("--fault", "corrupt and truncate damage bags: give --format ros1 or ros2")
    damaged = PerturbedSource(source, faults, seed)
    if fmt == "tum":
        from slam.sources.tum_writer import write_tum_folder

        return write_tum_folder(damaged, damaged.camera, out, ground_truth=damaged.ground_truth, overwrite=overwrite)
    from slam.sources.bag_writer import write_bag

    return write_bag(damaged, out, format=fmt, overwrite=overwrite, damage=damaging(faults, seed))
