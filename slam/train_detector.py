"""`slam train-detector`: read labelled RGB-D folders, train one SSD network, write its weights file."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Callable, Sequence

from slam.config import SlamConfig
from slam.errors import InputError


def run_train_detector(
    data: Sequence[Path],
    out: Path,
    encoding: str,
    config: SlamConfig,
    *,
    epochs: int | None = None,
    seed: int | None = None,
    threads: int | None = None,
    max_minutes: float | None = None,
    init: Path | None = None,
    classes: Sequence[str] | None = None,
    overwrite: bool = False,
    log: Callable[[str], None] | None = None,
) -> str:
    """Train on the folders' frames (resized to semantics.ssd_input_*_px) and save to `out`
    (after every epoch, and at the end); returns a one-line summary."""
    from semantics.ssd import ENCODINGS, ENCODING_NAMES
    from semantics.ssd_train import train_ssd
    from slam.labelled_frames import read_labelled_folders

    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    if encoding not in ENCODINGS:
        raise InputError("--encoding", f"unknown encoding '{encoding}' (expected one of {', '.join(ENCODINGS)})")
    if not data:
        raise InputError("--data", "give at least one labelled folder")
    out = Path(out)
    if out.exists() and not overwrite:
        raise InputError(out, "exists (use --overwrite to replace it)")
    if out.suffix != ".pt":
        raise InputError(out, "weights files end in .pt")
    s = config.semantics
    size = (s.ssd_input_width_px, s.ssd_input_height_px)
    names, frames = read_labelled_folders(list(data), config, classes, size)
    n_boxes = sum(len(f.class_ids) for f in frames)
    log(f"{len(frames)} frames with {n_boxes} boxes of {len(names)} classes ({', '.join(names)}) from {len(data)} folder(s)")
    result = train_ssd(frames, names, encoding, s, epochs=epochs, seed=seed, threads=threads,
                       max_minutes=max_minutes, init_weights=init, out=out, log=log,
                       notes={"data": [str(p) for p in data], "boxes": n_boxes,
                              "init": str(init) if init else None})  # fmt: skip
    size_kb = out.stat().st_size / 1024
    stop = " (stopped by the time limit)" if result.stopped_by_time else ""
    last = result.meta.training.get("final_loss") if result.meta.training else None
    return (
        f"{ENCODING_NAMES[encoding]} trained on {len(frames)} frames: {result.iterations} iterations, "
        f"{result.epochs_done} epochs in {result.seconds:.0f} s{stop}, final loss {last}; "
        f"weights written to {out} ({size_kb:.0f} KiB)"
    )
