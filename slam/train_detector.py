"""`slam train-detector`: read labelled RGB-D folders, train one SSD or Faster R-CNN network, write its weights file."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Callable, Sequence

from slam.config import SlamConfig, TrainingConfig
from slam.errors import InputError

ARCHS = ("ssd", "frcnn", "frcnn_d", "frcnn_rgbd_input")


def run_train_detector(
    data: Sequence[Path],
    out: Path,
    encoding: str | None,
    config: SlamConfig,
    training: TrainingConfig,
    *,
    arch: str = "ssd",
    epochs: int | None = None,
    seed: int | None = None,
    threads: int | None = None,
    max_minutes: float | None = None,
    init: Path | None = None,
    classes: Sequence[str] | None = None,
    overwrite: bool = False,
    log: Callable[[str], None] | None = None,
) -> str:
    """Train on the folders' frames (resized to training.ssd_input_*_px, or training.frcnn_input_*_px for
    the Faster R-CNNs) and save to `out` (after every epoch, and at the end); returns a one-line
    summary. `encoding` (default rgb) picks the SSD's input; a Faster R-CNN's inputs follow from
    its architecture."""
    from semantics.ssd import ENCODINGS, ENCODING_NAMES
    from slam.labelled_frames import read_labelled_folders

    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    if arch not in ARCHS:
        raise InputError("--arch", f"unknown architecture '{arch}' (expected one of {', '.join(ARCHS)})")
    if arch != "ssd" and encoding is not None:
        raise InputError("--encoding", f"--arch {arch} fixes its inputs; --encoding is for --arch ssd")
    encoding = encoding or "rgb"
    if encoding not in ENCODINGS:
        raise InputError("--encoding", f"unknown encoding '{encoding}' (expected one of {', '.join(ENCODINGS)})")
    if not data:
        raise InputError("--data", "give at least one labelled folder")
    out = Path(out)
    if out.exists() and not overwrite:
        raise InputError(out, "exists (use --overwrite to replace it)")
    if out.suffix != ".pt":
        raise InputError(out, "weights files end in .pt")
    t = training
    size = (t.ssd_input_width_px, t.ssd_input_height_px) if arch == "ssd" else (t.frcnn_input_width_px, t.frcnn_input_height_px)
    names, frames = read_labelled_folders(list(data), config, classes, size, t.labels_stamp_tolerance_s)
    n_boxes = sum(len(f.class_ids) for f in frames)
    log(f"{len(frames)} frames with {n_boxes} boxes of {len(names)} classes ({', '.join(names)}) from {len(data)} folder(s)")
    kwargs = dict(epochs=epochs, seed=seed, threads=threads, max_minutes=max_minutes, init_weights=init, out=out, log=log,
                  notes={"data": [str(p) for p in data], "boxes": n_boxes, "init": str(init) if init else None})  # fmt: skip
    if arch == "ssd":
        from semantics.ssd_train import train_ssd

        result = train_ssd(frames, names, encoding, t, **kwargs)
        name = ENCODING_NAMES[encoding]
    else:
        from semantics.frcnn import ARCH_NAMES
        from semantics.frcnn_train import train_frcnn

        result = train_frcnn(frames, names, arch, t, **kwargs)
        name = ARCH_NAMES[arch]
    size_kb = out.stat().st_size / 1024
    stop = " (stopped by the time limit)" if result.stopped_by_time else ""
    last = result.meta.training.get("final_loss") if result.meta.training else None
    return (
        f"{name} trained on {len(frames)} frames: {result.iterations} iterations, "
        f"{result.epochs_done} epochs in {result.seconds:.0f} s{stop}, final loss {last}; "
        f"weights written to {out} ({size_kb:.0f} KiB)"
    )
