"""The report's figures with matplotlib (Agg, no display), each returned as PNG bytes: top-down
trajectory against ground truth, translation error over time, loop closures on the trajectory,
per-stage time per frame, and the top-down semantic map with its landmarks."""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from slam.report.files import Landmark, SemanticMap


@dataclass(frozen=True)
class LoopSegments:
    """Loop candidates drawn on a trajectory: the two keyframe positions of each (world frame)."""

    query_m: np.ndarray  # (N, 3)
    match_m: np.ndarray  # (N, 3)
    accepted: np.ndarray  # (N,) bool
    is_true: np.ndarray | None  # (N,) bool when ground truth judged them


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def to_png(fig) -> bytes:
    """Render and close a figure."""
    plt = _plt()
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png")
    finally:
        plt.close(fig)
    return buf.getvalue()


def top_down_basis(T_world_cam: np.ndarray, points_m: np.ndarray | None = None) -> np.ndarray:
    """(3, 3) rows (e1, e2, up) of a top-down view. Up is minus the mean camera y axis (cameras
    are held upright: OpenCV y points down); e1 is the main horizontal direction of the camera
    positions (or of `points_m`), e2 = up x e1, so (e1, e2) is seen from above."""
    T = np.asarray(T_world_cam).reshape(-1, 4, 4)
    down = T[:, :3, 1].mean(axis=0) if len(T) else np.array([0.0, 1.0, 0.0])
    if np.linalg.norm(down) < 1e-6:
        down = np.array([0.0, 1.0, 0.0])
    up = -down / np.linalg.norm(down)
    pts = T[:, :3, 3] if points_m is None or len(points_m) < 3 else np.asarray(points_m)
    flat = pts - pts.mean(axis=0) if len(pts) else np.zeros((0, 3))
    flat = flat - np.outer(flat @ up, up)
    e1 = None
    if len(flat) >= 2:
        _, s, vt = np.linalg.svd(flat, full_matrices=False)
        if s[0] > 1e-9:
            e1 = vt[0]
    if e1 is None:
        e1 = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    e1 = e1 - (e1 @ up) * up
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    return np.stack([e1, e2, up])


def _project(points_m: np.ndarray, basis: np.ndarray) -> np.ndarray:
    return np.asarray(points_m, dtype=np.float64).reshape(-1, 3) @ basis[:2].T


def _axes(plt, dpi: int, size=(6.4, 5.2)):
    fig, ax = plt.subplots(figsize=size, dpi=dpi)
    ax.grid(True, alpha=0.3)
    return fig, ax


def trajectory_png(
    est_m: np.ndarray,
    gt_m: np.ndarray | None,
    basis: np.ndarray,
    dpi: int,
    loops: LoopSegments | None = None,
    title: str = "trajectory (top-down)",
    est_label: str = "estimate",
) -> bytes:
    """Top-down estimated positions, the ground truth (when given) and loop segments (when
    given): accepted green (orange when ground truth calls them false), rejected red dotted."""
    plt = _plt()
    fig, ax = _axes(plt, dpi)
    if gt_m is not None and len(gt_m):
        g = _project(gt_m, basis)
        ax.plot(g[:, 0], g[:, 1], color="0.35", lw=2.0, alpha=0.6, label="ground truth")
    e = _project(est_m, basis)
    ax.plot(e[:, 0], e[:, 1], color="tab:blue", lw=1.2, label=est_label + (" (aligned)" if gt_m is not None else ""))
    ax.plot(e[:1, 0], e[:1, 1], "o", color="tab:blue", ms=5)
    if loops is not None and len(loops.accepted):
        q, m = _project(loops.query_m, basis), _project(loops.match_m, basis)
        drawn = set()
        for k in range(len(q)):
            if loops.accepted[k]:
                false = loops.is_true is not None and not loops.is_true[k]
                style = dict(color="tab:orange" if false else "tab:green", lw=1.6, ls="-")
                label = "accepted loop (false)" if false else "accepted loop"
            else:
                style = dict(color="tab:red", lw=1.0, ls=":")
                label = "rejected loop"
            ax.plot([q[k, 0], m[k, 0]], [q[k, 1], m[k, 1]], label=None if label in drawn else label, **style)
            ax.plot([q[k, 0], m[k, 0]], [q[k, 1], m[k, 1]], "o", ms=3, color=style["color"])
            drawn.add(label)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("m")
    ax.set_ylabel("m")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return to_png(fig)


def error_png(t_s: np.ndarray, err_m: np.ndarray, dpi: int) -> bytes:
    """Position error after alignment over time."""
    plt = _plt()
    fig, ax = _axes(plt, dpi, (7.0, 3.2))
    t = np.asarray(t_s) - (t_s[0] if len(t_s) else 0.0)
    ax.plot(t, 100 * np.asarray(err_m), color="tab:red", lw=1.0)
    rmse = float(np.sqrt(np.mean(np.square(err_m)))) if len(err_m) else float("nan")
    ax.axhline(100 * rmse, color="0.3", ls="--", lw=0.8, label=f"RMSE {100 * rmse:.2f} cm")
    ax.set_xlabel("time since first frame, s")
    ax.set_ylabel("translation error, cm")
    ax.set_title("translation error over time (after alignment)")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return to_png(fig)


def stage_times_png(ms_per_frame: dict[str, float], dpi: int) -> bytes:
    """Horizontal bars: mean milliseconds per frame of each pipeline stage."""
    plt = _plt()
    names = list(ms_per_frame)
    values = [float(ms_per_frame[k]) for k in names]
    fig, ax = _axes(plt, dpi, (6.4, 0.45 * len(names) + 1.2))
    y = np.arange(len(names))
    ax.barh(y, values, color="tab:blue")
    ax.set_yticks(y, names)
    ax.invert_yaxis()
    for yi, v in zip(y, values):
        ax.text(v, yi, f" {v:.2f}", va="center", fontsize=8)
    ax.set_xlabel("ms per frame")
    ax.set_title(f"time per frame by stage (total {sum(values):.1f} ms)")
    ax.set_xlim(0, max(values + [1e-3]) * 1.25)
    fig.tight_layout()
    return to_png(fig)


def class_colours(n_classes: int) -> np.ndarray:
    """(n_classes + 1, 3) RGB floats in [0, 1], background (last) grey: the colours
    semantic_map.ply uses (slam.export.class_colours)."""
    from slam.export import class_colours as _colours

    return _colours(n_classes).astype(np.float64) / 255.0


def map_class_names(smap: SemanticMap, fallback: Sequence[str]) -> tuple[str, ...]:
    """The classes the map's ids index (its PLY header's, else `fallback`), background excluded."""
    names = tuple(smap.class_names) if smap.class_names else tuple(fallback)
    if names and names[-1] == "background":
        names = names[:-1]
    return names


def semantic_map_png(
    smap: SemanticMap,
    landmarks: Sequence[Landmark] | None,
    class_names: Sequence[str],
    basis: np.ndarray,
    dpi: int,
    trajectory_m: np.ndarray | None = None,
    max_points: int = 200000,
    size_in: tuple[float, float] = (7.0, 6.0),
) -> bytes:
    """Top-down semantic map: points coloured by class (background grey, drawn first and small;
    points without class ids in their own colour), landmarks as boxes of their extent with labels,
    and the camera trajectory."""
    plt = _plt()
    fig, ax = _axes(plt, dpi, size_in)
    n = len(smap)
    idx = np.arange(n)
    if n > max_points:
        idx = np.linspace(0, n - 1, max_points).astype(int)
    p = _project(smap.points_m[idx], basis)
    heights = smap.points_m[idx] @ basis[2]
    order = np.argsort(heights)  # higher points drawn last (seen from above)
    class_names = map_class_names(smap, class_names)
    ncls = len(class_names)
    if smap.class_ids is not None:
        cols = class_colours(ncls)
        cid = smap.class_ids[idx]
        known = (cid >= 0) & (cid < ncls)
        bg = order[~known[order]]
        fg = order[known[order]]
        ax.scatter(p[bg, 0], p[bg, 1], s=0.6, c=[cols[-1]], marker=".", linewidths=0, rasterized=True)
        ax.scatter(p[fg, 0], p[fg, 1], s=1.5, c=cols[cid[fg]], marker=".", linewidths=0, rasterized=True)
        from matplotlib.patches import Patch

        present = sorted(set(int(c) for c in np.unique(cid[known])))
        handles = [Patch(color=cols[c], label=class_names[c]) for c in present]
        if len(bg):
            handles.append(Patch(color=cols[-1], label="background"))
    else:
        ax.scatter(p[order, 0], p[order, 1], s=0.5, c=smap.colours[idx][order] / 255.0, marker=".", linewidths=0, rasterized=True)
        handles = []
    if trajectory_m is not None and len(trajectory_m):
        t = _project(trajectory_m, basis)
        ax.plot(t[:, 0], t[:, 1], color="k", lw=0.8, alpha=0.7, label="camera")
    for lm in landmarks or []:
        c = _project(lm.centroid_m[None], basis)[0]
        colour = class_colours(ncls)[lm.class_id] if lm.class_id is not None and 0 <= lm.class_id < ncls else (0, 0, 0)
        corners = lm.corners_m()
        if corners is not None:  # the footprint of the (oriented) box seen from above
            from matplotlib.patches import Polygon
            from scipy.spatial import ConvexHull, QhullError

            xy = _project(corners, basis)
            try:
                ax.add_patch(Polygon(xy[ConvexHull(xy).vertices], closed=True, fill=False, ec=colour, lw=1.2))
            except (QhullError, ValueError):
                pass  # a flat box seen edge-on: the marker alone
        ax.plot(c[0], c[1], "x", color=colour, ms=6, mew=1.5)
        conf = f" {lm.confidence:.2f}" if lm.confidence is not None else ""
        ax.annotate(f"{lm.label}{conf}", (c[0], c[1]), xytext=(3, 3), textcoords="offset points", fontsize=7,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.7))
    if handles:
        ax.legend(handles=handles, loc="upper right", fontsize=7, ncol=2 if len(handles) > 8 else 1)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("m")
    ax.set_ylabel("m")
    nl = len(landmarks or [])
    ax.set_title(f"semantic map from above: {n} points, {nl} landmarks")
    fig.tight_layout()
    return to_png(fig)
