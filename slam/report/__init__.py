"""The run report: `write_report(run_dir)` writes RUN_DIR/report.html (self-contained, plots
embedded); files.py reads the run folder, plots.py draws, html.py assembles."""

from __future__ import annotations

from pathlib import Path

__all__ = ["write_report", "save_keyframe_thumbnail"]


def write_report(run_dir: Path, config=None, evaluation=None) -> Path:
    """(Re)write RUN_DIR/report.html and return its path (see slam.report.html.write_report)."""
    from slam.report.html import write_report as _write

    return _write(run_dir, config, evaluation)


def save_keyframe_thumbnail(run_dir: Path, stamp_s: float, rgb, boxes_xyxy=None, labels=(), width_px: int = 200) -> Path:
    """Write RUN_DIR/thumbnails/<stamp>.jpg with the tracked boxes drawn (see slam.report.files)."""
    from slam.report.files import save_keyframe_thumbnail as _save

    return _save(run_dir, stamp_s, rgb, boxes_xyxy, labels, width_px)
