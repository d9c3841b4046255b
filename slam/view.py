"""`slam view RUN_DIR --png FILE`: renders a run's semantic map and landmarks from above to a PNG
without a display (matplotlib Agg); a run without semantics gets its trajectory, keyframes and
loop closures instead."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slam.config import EvaluationConfig, SlamConfig, load_tools_config
from slam.errors import InputError
from slam.atomic_files import write_bytes_atomic


def render_view(run_dir: Path, png: Path, config: SlamConfig | None = None, evaluation: EvaluationConfig | None = None) -> str:
    """Write the top-down view of RUN_DIR to `png`; returns what was drawn (one line). Loops are
    matched to keyframes within `evaluation.association_max_dt_s` (default: the tools')."""
    from slam.report import plots
    from slam.report.files import SemanticMap, read_landmarks, read_semantic_map
    from slam.report.html import run_config
    from slam.trajectory import read_tum

    run_dir, png = Path(run_dir), Path(png)
    if not run_dir.is_dir():
        raise InputError(run_dir, "run folder does not exist")
    if png.parent and not png.parent.exists():
        raise InputError(png.parent, "folder for the image does not exist")
    cfg = config if config is not None else run_config(run_dir)
    rc = cfg.report
    class_names = tuple(cfg.semantics.classes)
    traj_path = run_dir / "trajectory.tum"
    est = read_tum(traj_path) if traj_path.exists() else None
    smap = read_semantic_map(run_dir)
    landmarks = read_landmarks(run_dir, class_names)
    size_in = (rc.view_width_px / rc.dpi, rc.view_height_px / rc.dpi)
    if smap is not None or landmarks:
        if smap is None:
            smap = SemanticMap(np.zeros((0, 3)), np.zeros((0, 3), np.uint8), None, None)
        cam_T = est.T_world_cam if est is not None else np.eye(4)[None]
        basis = plots.top_down_basis(cam_T, smap.points_m if len(smap) else None)
        data = plots.semantic_map_png(
            smap, landmarks, class_names, basis, rc.dpi,
            trajectory_m=est.positions_m if est is not None else None, max_points=rc.max_map_points, size_in=size_in,
        )
        what = f"semantic map: {len(smap)} points, {len(landmarks or [])} landmarks"
    elif est is not None:
        data = _trajectory_view(run_dir, est, rc.dpi, size_in, evaluation or load_tools_config().evaluation)
        what = f"trajectory: {len(est)} poses (the run has no semantic map)"
    else:
        raise InputError(run_dir, "nothing to view: no semantic_map.ply, landmarks.json or trajectory.tum")
    write_bytes_atomic(png, data)
    return what


def _trajectory_view(run_dir: Path, est, dpi: int, size_in: tuple[float, float], evaluation: EvaluationConfig) -> bytes:
    """Top-down trajectory with its keyframes and the loop closures (run world frame)."""
    from slam.evaluation.report import read_loops_csv
    from slam.report import plots
    from slam.trajectory import poses_at, read_tum

    plt = plots._plt()
    basis = plots.top_down_basis(est.T_world_cam)
    fig, ax = plt.subplots(figsize=size_in, dpi=dpi)
    ax.grid(True, alpha=0.3)
    p = est.positions_m @ basis[:2].T
    ax.plot(p[:, 0], p[:, 1], color="tab:blue", lw=1.2, label="camera")
    kf_path, loops_path = run_dir / "keyframes.tum", run_dir / "loops.csv"
    if kf_path.exists():
        kf = read_tum(kf_path)
        k = kf.positions_m @ basis[:2].T
        ax.plot(k[:, 0], k[:, 1], "s", ms=3, color="tab:purple", label="keyframes")
        if loops_path.exists():
            c = read_loops_csv(loops_path)
            tol = evaluation.association_max_dt_s
            mq, Tq = poses_at(kf, c.query_stamps_s, tol)
            mm, Tm = poses_at(kf, c.match_stamps_s, tol)
            both = mq & mm
            qi, mi = np.cumsum(mq) - 1, np.cumsum(mm) - 1
            for j in np.nonzero(both)[0]:
                a = Tq[qi[j], :3, 3] @ basis[:2].T
                b = Tm[mi[j], :3, 3] @ basis[:2].T
                style = dict(color="tab:green", ls="-") if c.accepted[j] else dict(color="tab:red", ls=":")
                ax.plot([a[0], b[0]], [a[1], b[1]], lw=1.2, **style)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("m")
    ax.set_ylabel("m")
    ax.set_title(f"{run_dir.resolve().name}: trajectory from above (loops: green accepted, red rejected)")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return plots.to_png(fig)
