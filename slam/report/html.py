"""Assembles RUN_DIR/report.html from a run folder: a summary table and the figures of
slam/report/plots.py, every image embedded as a base64 data URI (one self-contained file, no
network). Sections whose inputs the run lacks are replaced by a one-line note."""

from __future__ import annotations

import base64
import html
import json
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slam.config import EvaluationConfig, SlamConfig, load_config, load_tools_config
from slam.errors import InputError
from slam.report import plots
from slam.report.files import read_landmarks, read_report_json, read_semantic_map, thumbnail_paths
from slam.trajectory import poses_at, read_tum
from slam.atomic_files import write_text_atomic

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:24px auto;max-width:1100px;color:#222}
h1{font-size:1.5em;margin-bottom:0}h2{font-size:1.15em;margin-top:1.8em;border-bottom:1px solid #ddd}
table{border-collapse:collapse;margin:8px 0}td,th{padding:3px 12px 3px 0;text-align:left;vertical-align:top}
th{color:#555;font-weight:600}.note{color:#777;font-style:italic}.muted{color:#777;font-size:.9em}
img.plot{max-width:100%;height:auto;border:1px solid #eee}
.strip{display:flex;flex-wrap:wrap;gap:6px}.strip figure{margin:0}.strip figcaption{font-size:.75em;color:#666}
"""


@dataclass
class _Section:
    title: str
    body: str  # HTML
    images: int = 0


@dataclass
class ReportContent:
    """What write_report put into the page (for callers and tests): summary rows, sections and
    the notes of sections that were skipped."""

    summary: list[tuple[str, str]] = field(default_factory=list)
    sections: list[str] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)
    images: int = 0


def _img(png: bytes, alt: str, mime: str = "image/png", cls: str = "plot", width: int | None = None) -> str:
    data = base64.b64encode(png).decode("ascii")
    w = f' width="{width}"' if width else ""
    return f'<img class="{cls}" alt="{html.escape(alt)}"{w} src="data:{mime};base64,{data}">'


def _note(text: str) -> str:
    return f'<p class="note">{html.escape(text)}</p>'


def _table(rows: list[tuple[str, str]]) -> str:
    return "<table>" + "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in rows) + "</table>"


def run_config(run_dir: Path) -> SlamConfig:
    """The configuration the run used (RUN_DIR/config.yaml), else the defaults."""
    path = run_dir / "config.yaml"
    if path.exists():
        try:
            return load_config([path])
        except InputError:
            pass  # written by another version of the models: the defaults still draw the report
    return load_config()


def _get(d: dict, *keys: str, default: Any = None) -> Any:
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return default
        d = d[k]
    return d


def _fmt(v: Any, unit: str = "", digits: int = 2) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}f}{unit}"
    return f"{v}{unit}"


def _stamp_text(stem: str) -> str:
    try:
        return f"{float(stem):.3f}"
    except ValueError:
        return stem


def _read_poses(path: Path):
    """A TUM file of the run, or None when it is absent or holds no pose (a run that never
    tracked a frame writes empty ones)."""
    if not path.exists() or not any(ln.strip() and not ln.lstrip().startswith("#") for ln in path.read_text().splitlines()):
        return None
    return read_tum(path)


@dataclass
class _Run:
    """What the page is drawn from: the run's files and the evaluations they allow."""

    run_dir: Path
    cfg: SlamConfig
    evaluation: EvaluationConfig  # the tools' evaluation settings the scores use
    report: dict
    est: Any  # Trajectory or None: trajectory.tum
    keyframes: Any  # keyframes.tum
    gt: Any  # groundtruth.tum
    candidates: Any  # loops.csv (LoopCandidates) or None
    metrics: Any = None  # TrajectoryMetrics or None
    metrics_problem: str | None = None
    loop_eval: Any = None
    loop_problem: str = "needs loops.csv, keyframes.tum and ground truth"

    def to_gt(self, T: np.ndarray) -> np.ndarray:
        """The run's world mapped into the ground truth's (identity without ground truth)."""
        S = self.metrics.T_gt_est if self.metrics is not None else np.eye(4)
        return S @ T


def _read_run(run_dir: Path, cfg: SlamConfig, ev_cfg: EvaluationConfig) -> _Run:
    from slam.evaluation.report import evaluate_run_loops, read_loops_csv
    from slam.evaluation.trajectory import evaluate_trajectory

    est, keyframes, gt = (_read_poses(run_dir / n) for n in ("trajectory.tum", "keyframes.tum", "groundtruth.tum"))
    loops_path = run_dir / "loops.csv"
    run = _Run(run_dir, cfg, ev_cfg, read_report_json(run_dir), est, keyframes, gt,
               read_loops_csv(loops_path) if loops_path.exists() else None)
    if est is not None and gt is not None:
        try:
            run.metrics = evaluate_trajectory(
                est, gt, ev_cfg.association_max_dt_s, rpe_delta_frames=ev_cfg.rpe_delta_frames, rpe_delta_s=ev_cfg.rpe_delta_s
            )
        except ValueError as exc:
            run.metrics_problem = str(exc)
    if run.candidates is not None and keyframes is not None and gt is not None:
        try:
            run.loop_eval = evaluate_run_loops(run_dir, ev_cfg)
        except ValueError as exc:  # the evaluation cannot score this run: say so, draw the rest
            run.loop_problem = f"loop evaluation failed: {exc}"
    return run


def _summary_rows(run: _Run) -> list[tuple[str, str]]:
    report, est, keyframes, metrics, candidates = run.report, run.est, run.keyframes, run.metrics, run.candidates
    frames = report.get("frames", len(est) if est is not None else None)
    if candidates is not None:  # loops.csv holds every verified candidate and the decision
        acc, rej = int(candidates.accepted.sum()), int((~candidates.accepted).sum())
    else:
        acc, rej = _get(report, "loops", "accepted"), _get(report, "loops", "rejected")
    rows = [
        ("source", str(report.get("source", "-"))),
        ("frames", _fmt(frames)),
        ("keyframes", _fmt(report.get("keyframes", len(keyframes) if keyframes is not None else None))),
    ]
    if metrics is not None:
        rows += [
            ("ATE RMSE", f"{100 * metrics.ate_rmse_m:.2f} cm (max {100 * metrics.ate_max_m:.2f} cm, {metrics.matched} poses, SE(3) alignment)"),
            (f"RPE over {metrics.rpe_delta_frames} frame(s)", f"{1000 * metrics.rpe_trans_rmse_m:.2f} mm, {metrics.rpe_rot_rmse_deg:.3f} deg RMSE"),
        ]
    else:
        rows.append(("ATE RMSE", "no ground truth" if run.gt is None else f"not computed: {run.metrics_problem or 'no trajectory'}"))
    loops_txt = f"{_fmt(acc)} accepted, {_fmt(rej)} rejected"
    if run.loop_eval is not None:
        loops_txt += f" ({run.loop_eval.true_positives} of the accepted true, {run.loop_eval.loop_queries} loop queries in the ground truth)"
    rows.append(("loops", loops_txt))
    return rows + _run_rows(report)


def _run_rows(report: dict) -> list[tuple[str, str]]:
    """Summary rows from report.json alone: speed, memory, odometry, tracking, input checks."""
    rows = []
    fps = report.get("frames_per_second")
    rows.append(("frames per second", _fmt(float(fps) if fps is not None else None)))
    if report.get("seconds") is not None:
        rows.append(("run time", _fmt(float(report["seconds"]), " s", 1)))
    if report.get("peak_memory_mb") is not None:
        rows.append(("peak memory", _fmt(float(report["peak_memory_mb"]), " MB", 0)))
    methods = _get(report, "odometry", "frames_by_method")
    if isinstance(methods, dict):
        rows.append(("odometry by method", ", ".join(f"{k} {v}" for k, v in methods.items())))
    tracking = report.get("tracking") if isinstance(report.get("tracking"), dict) else {}
    for ep in tracking.get("lost_episodes") or []:
        rows.append(("tracking lost", f"frames {ep.get('first_frame')}-{ep.get('last_frame')}: {ep.get('outcome')}"
                                      f" ({ep.get('relocalisation_tries', 0)} relocalisation tries)"))  # fmt: skip
    if len(tracking.get("segments") or []) > 1 or tracking.get("merges"):
        rows.append(("map segments", f"{len(tracking.get('segments') or [])} at the end, {len(tracking.get('merges') or [])} merged"))
    checks = report.get("input_checks") if isinstance(report.get("input_checks"), dict) else {}
    if checks:
        rows.append(("input checks", "; ".join(f"{k} ({v.get('frames')} frames)" for k, v in checks.items() if isinstance(v, dict))))
    if report.get("problems"):
        rows.append(("problems", "; ".join(map(str, report["problems"]))))
    return rows


def _skipped(title: str, why: str, content: ReportContent) -> _Section:
    content.skipped[title] = why
    return _Section(title, _note(why))


def _trajectory_sections(run: _Run, content: ReportContent) -> list[_Section]:
    est, gt, metrics, dpi = run.est, run.gt, run.metrics, run.cfg.report.dpi
    out = []
    title = "Trajectory"
    if est is None:
        content.skipped[title] = "no trajectory.tum"
        out.append(_Section(title, _note("no trajectory.tum in the run folder")))
    else:
        if metrics is not None:
            basis = plots.top_down_basis(gt.T_world_cam)
            png = plots.trajectory_png(metrics.aligned.positions_m, gt.positions_m, basis, dpi,
                                       title="trajectory vs ground truth (top-down, SE(3)-aligned)")
        else:
            basis = plots.top_down_basis(est.T_world_cam)
            png = plots.trajectory_png(est.positions_m, None, basis, dpi, title="trajectory (top-down, no ground truth)")
        out.append(_Section(title, _img(png, "top-down trajectory"), 1))
    title = "Translation error over time"
    if metrics is not None:
        out.append(_Section(title, _img(plots.error_png(metrics.aligned.stamps_s, metrics.ate_errors_m, dpi), "translation error"), 1))
    else:
        out.append(_skipped(title, "no ground truth in the run" if gt is None else (run.metrics_problem or "no trajectory"), content))
    return out


def _loop_sections(run: _Run, content: ReportContent) -> list[_Section]:
    from slam.evaluation.report import format_loop_evaluation, write_pr_curve_png

    candidates, keyframes, gt, loop_eval, dpi = run.candidates, run.keyframes, run.gt, run.loop_eval, run.cfg.report.dpi
    out = []
    title = "Loop closures"
    if candidates is None or keyframes is None:
        out.append(_skipped(title, "no loops.csv / keyframes.tum in the run folder", content))
    else:
        tol = run.evaluation.association_max_dt_s
        mq, Tq = poses_at(keyframes, candidates.query_stamps_s, tol)
        mm, Tm = poses_at(keyframes, candidates.match_stamps_s, tol)
        Q = np.full((len(candidates), 4, 4), np.nan)
        M = np.full((len(candidates), 4, 4), np.nan)
        Q[mq], M[mm] = Tq, Tm
        ok = mq & mm
        seg = plots.LoopSegments(
            query_m=(run.to_gt(Q[ok]) if ok.any() else Q[ok])[:, :3, 3],
            match_m=(run.to_gt(M[ok]) if ok.any() else M[ok])[:, :3, 3],
            accepted=candidates.accepted[ok],
            is_true=loop_eval.is_true[ok] if loop_eval is not None else None,
        )
        kf_pos = run.to_gt(keyframes.T_world_cam)[:, :3, 3]
        basis = plots.top_down_basis(gt.T_world_cam if gt is not None else keyframes.T_world_cam)
        png = plots.trajectory_png(
            kf_pos, gt.positions_m if gt is not None else None, basis, dpi, loops=seg, est_label="keyframes",
            title=f"loop closures on the keyframes: {int(seg.accepted.sum())} accepted, {int((~seg.accepted).sum())} rejected",
        )
        body = _img(png, "loop closures")
        if len(candidates) == 0:
            body += _note("the run verified no loop candidate (loops.csv has no rows)")
        out.append(_Section(title, body, 1))
    title = "Loop closure precision / recall"
    if loop_eval is None:
        out.append(_skipped(title, run.loop_problem, content))
    else:
        with tempfile.TemporaryDirectory() as tmp:
            p = Path(tmp) / "pr.png"
            write_pr_curve_png(loop_eval, p)
            png = p.read_bytes()
        body = _img(png, "PR curve") + f"<pre>{html.escape(format_loop_evaluation(loop_eval))}</pre>"
        out.append(_Section(title, body, 1))
    return out


def _stage_section(run: _Run, content: ReportContent) -> _Section:
    title = "Time per frame by stage"
    stage = run.report.get("stage_ms_per_frame")
    if isinstance(stage, dict) and stage and all(isinstance(v, (int, float)) for v in stage.values()):
        body = _img(plots.stage_times_png({k: float(v) for k, v in stage.items()}, run.cfg.report.dpi), "stage times")
        return _Section(title, body, 1)
    return _skipped(title, "report.json has no stage_ms_per_frame", content)


def _semantic_section(run: _Run, content: ReportContent) -> _Section:
    from slam.report.files import SemanticMap

    title = "Semantic map"
    rc = run.cfg.report
    class_names = tuple(run.cfg.semantics.classes)
    smap = read_semantic_map(run.run_dir)
    landmarks = read_landmarks(run.run_dir, class_names)
    if smap is None and not landmarks:
        return _skipped(title, "no semantic_map.ply / landmarks.json in the run folder (run with a detector)", content)
    if smap is None:
        smap = SemanticMap(np.zeros((0, 3)), np.zeros((0, 3), np.uint8), None, None)
    cam_T = run.est.T_world_cam if run.est is not None else np.zeros((0, 4, 4))
    basis = plots.top_down_basis(cam_T if len(cam_T) else np.eye(4)[None], smap.points_m if len(smap) else None)
    png = plots.semantic_map_png(smap, landmarks, class_names, basis, rc.dpi,
                                 trajectory_m=cam_T[:, :3, 3] if len(cam_T) else None, max_points=rc.max_map_points)
    body = _img(png, "semantic map")
    if landmarks:
        lrows = "".join(
            f"<tr><td>{html.escape(lm.id)}</td><td>{html.escape(lm.label)}</td><td>{_fmt(lm.confidence)}</td>"
            f"<td>{' '.join(f'{v:.2f}' for v in lm.centroid_m)}</td>"
            f"<td>{'-' if lm.extent_m is None else ' '.join(f'{v:.2f}' for v in lm.extent_m)}</td></tr>"
            for lm in landmarks
        )
        body += ("<table><tr><th>id</th><th>class</th><th>confidence</th><th>centroid, m</th><th>extent, m</th></tr>"
                 + lrows + "</table>")
    return _Section(title, body, 1)


def _keyframe_strip(run: _Run, content: ReportContent) -> _Section:
    title = "Keyframes with tracked boxes"
    rc = run.cfg.report
    thumbs = thumbnail_paths(run.run_dir)
    if not thumbs or rc.max_thumbnails == 0:
        return _skipped(title, "no keyframe thumbnails in the run folder (thumbnails/)", content)
    pick = thumbs if len(thumbs) <= rc.max_thumbnails else [thumbs[i] for i in np.linspace(0, len(thumbs) - 1, rc.max_thumbnails).astype(int)]
    figs = []
    for p in pick:
        mime = "image/png" if p.suffix.lower() == ".png" else "image/jpeg"
        figs.append(f"<figure>{_img(p.read_bytes(), p.stem, mime, 'thumb', rc.thumbnail_width_px)}<figcaption>t = {html.escape(_stamp_text(p.stem))} s</figcaption></figure>")
    body = f'<div class="strip">{"".join(figs)}</div><p class="muted">{len(pick)} of {len(thumbs)} keyframes</p>'
    return _Section(title, body, len(pick))


def _page(run_dir: Path, rows: list[tuple[str, str]], sections: list[_Section], content: ReportContent) -> str:
    name = html.escape(run_dir.resolve().name)
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>slam run report: {name}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>Run report: {name}</h1>",
        f'<p class="muted">{html.escape(str(run_dir.resolve()))}</p>',
        "<h2>Summary</h2>",
        _table(rows),
    ]
    for s in sections:
        parts.append(f"<h2>{html.escape(s.title)}</h2>")
        parts.append(s.body)
    parts.append(f'<script type="application/json" id="report-data">{html.escape(json.dumps({"images": content.images, "sections": content.sections}))}</script>')
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def build_report(
    run_dir: Path, config: SlamConfig | None = None, evaluation: EvaluationConfig | None = None
) -> tuple[str, ReportContent]:
    """The page's HTML and what went into it (write_report writes it). `evaluation` defaults to
    the tools' (`load_tools_config`)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(run_dir, "run folder does not exist")
    run = _read_run(run_dir, config if config is not None else run_config(run_dir),
                    evaluation if evaluation is not None else load_tools_config().evaluation)
    content = ReportContent()
    content.summary = _summary_rows(run)
    sections = [
        *_trajectory_sections(run, content), *_loop_sections(run, content), _stage_section(run, content),
        _semantic_section(run, content), _keyframe_strip(run, content),
    ]
    content.sections = [s.title for s in sections]
    content.images = sum(s.images for s in sections)
    return _page(run_dir, content.summary, sections, content), content


def write_report(run_dir: Path, config: SlamConfig | None = None, evaluation: EvaluationConfig | None = None) -> Path:
    """(Re)write RUN_DIR/report.html from the run's files and return its path. `config` defaults
    to the run's own config.yaml, `evaluation` to the tools' settings."""
    text, _ = build_report(Path(run_dir), config, evaluation)
    out = Path(run_dir) / "report.html"
    write_text_atomic(out, text)
    return out
