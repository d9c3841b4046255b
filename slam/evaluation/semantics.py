"""Landmark and semantic-map evaluation against a synthetic world's objects.json (`slam eval semantics`).

The run's trajectory.tum is aligned to the ground truth (`evaluate_trajectory`, Umeyama SE(3));
its `T_gt_est` moves the run's landmarks and map points into the ground-truth world.

Landmarks (`match_landmarks`) are compared by position: with `landmark_position: box_centre`
(the default) the centre of a landmark's oriented box against the centre of the object's box,
with `centroid` the landmark's centroid against the object's (area-weighted surface) centroid —
a landmark's centroid is that of the surfaces its keyframes saw, so it leans towards the
camera's side of large objects. Ground-truth class names go through `semantic_class_aliases`
(desk -> table, tv -> monitor), and so do the landmarks'; objects whose class is then none
of the run's classes are ignored — the run's classes are those its landmarks.json lists (the
detector's: the shipped SSD weights know 16 synthetic-house classes, the COCO map other ones),
else the project's `semantics.classes`. Per
class, every (landmark, object) pair with centroid distance <= `landmark_match_distance_m` is a
candidate; candidates are taken greedily by increasing distance, each landmark and object once.
A matched landmark is a true positive; an unmatched one is a false positive, and a duplicate
when an object of its class it could have matched was taken by another landmark. Precision =
TP / landmarks; recall = matched objects / objects, counting only objects boxed in at least
`landmark_min_gt_frames` frames from within `landmark_max_gt_distance_m` of the object (the
camera centre of groundtruth.tum to the nearest point of the object's box; `frames_in_range`,
from the sequence's boxes.json — objects.json's `frames_with_box` counts boxes at any distance).
An object seen only from farther is one the sensor gives no depth for (the synthetic Kinect
model's `synth.depth_max_range_m` is 4.5 m, `semantics.labels.max_distance_m` 4 m): the demo's
far room shows a bed and three pictures through a door 7.6-10.7 m away and nowhere nearer. A
landmark may still match a rarely seen object and is then a true positive. The centroid error is
over the matches.

Map points (`label_points`, `point_metrics`): a point's ground-truth class is that of the
object whose oriented box (grown by `semantic_box_margin_m`) contains it — the smallest such
box — mapped as above; points in no box, or in a box of no project class, are background.
Class accuracy is the fraction of points whose argmax class is that label; per-class IoU is
|pred = c and gt = c| / |pred = c or gt = c|, mIoU its mean over the labels the ground truth has.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from slam.config import EvaluationConfig
from slam.errors import InputError
from slam.jsonio import read_json
from slam.trajectory import poses_at
from slam.types import Trajectory

BACKGROUND = "background"


@dataclass(frozen=True)
class GroundTruthObject:
    """One object of objects.json (world frame, m), its class already mapped to the project's."""

    instance_id: int
    class_name: str  # project class after the alias map (or the raw name if none applies)
    centroid_m: np.ndarray  # (3,)
    box_centre_m: np.ndarray  # (3,)
    box_size_m: np.ndarray  # (3,)
    box_rotation: np.ndarray  # (3, 3), columns = box axes
    frames_with_box: int
    frames_in_range: int | None = None  # boxed frames with the camera within range (None: not known)

    def frames_counted(self) -> int:
        return self.frames_with_box if self.frames_in_range is None else self.frames_in_range


@dataclass(frozen=True)
class LandmarkMatching:
    """Landmarks against ground-truth objects (see the module docstring)."""

    n_landmarks: int
    n_objects: int  # objects counted in recall
    true_positives: int
    objects_found: int  # counted objects matched
    duplicates: int
    precision: float  # NaN without landmarks
    recall: float  # NaN without counted objects
    median_error_m: float  # NaN without matches
    matches: tuple[tuple[int, int, float], ...]  # (landmark index, object index, distance m)
    per_class: dict[str, tuple[int, int, int]] = field(default_factory=dict)  # class -> (landmarks, objects, TP)


@dataclass(frozen=True)
class PointMetrics:
    """Per-point class accuracy and per-label IoU of the semantic map."""

    n_points: int
    accuracy: float
    iou: dict[str, float]  # label -> IoU, for labels in the prediction or the ground truth
    mean_iou: float  # over labels the ground truth has


@dataclass(frozen=True)
class SemanticsEvaluation:
    landmarks: LandmarkMatching
    points: PointMetrics | None  # None when the run has no semantic_map.ply
    ate_rmse_m: float  # of the alignment used
    position: str = "box_centre"  # what the landmark errors compare (evaluation.landmark_position)


def map_class(name: str, aliases: Mapping[str, str]) -> str:
    return aliases.get(name, name)


def match_landmarks(
    landmark_classes: Sequence[str],
    landmark_centroids_m: np.ndarray,
    objects: Sequence[GroundTruthObject],
    classes: Sequence[str],
    max_distance_m: float,
    min_gt_frames: int = 0,
    use_box_centres: bool = False,
) -> LandmarkMatching:
    """Greedy per-class matching by distance (module docstring) of the landmark positions (in
    the objects' frame already) to the objects' centroids, or their box centres."""
    P = np.asarray(landmark_centroids_m, np.float64).reshape(-1, 3)
    known = set(classes)
    objs = [o for o in objects if o.class_name in known]
    counted = np.array([o.frames_counted() >= min_gt_frames for o in objs], bool)
    cand = []
    near_any = np.zeros(len(P), bool)
    for i, (c, p) in enumerate(zip(landmark_classes, P)):
        for j, o in enumerate(objs):
            if o.class_name == c:
                d = float(np.linalg.norm(p - (o.box_centre_m if use_box_centres else o.centroid_m)))
                if d <= max_distance_m:
                    cand.append((d, i, j))
                    near_any[i] = True
    cand.sort()
    used_l, used_o, matches = set(), set(), []
    for d, i, j in cand:
        if i not in used_l and j not in used_o:
            used_l.add(i)
            used_o.add(j)
            matches.append((i, j, d))
    duplicates = int(sum(1 for i in range(len(P)) if i not in used_l and near_any[i]))
    found = int(sum(1 for _, j, _ in matches if counted[j]))
    n_obj = int(counted.sum())
    per_class = {}
    for c in sorted(set(landmark_classes) | {o.class_name for o in objs}):
        nl = sum(1 for x in landmark_classes if x == c)
        no = sum(1 for o, k in zip(objs, counted) if k and o.class_name == c)
        tp = sum(1 for i, _, _ in matches if landmark_classes[i] == c)
        per_class[c] = (nl, no, tp)
    errs = [d for _, _, d in matches]
    return LandmarkMatching(
        n_landmarks=len(P), n_objects=n_obj, true_positives=len(matches), objects_found=found,
        duplicates=duplicates,
        precision=len(matches) / len(P) if len(P) else float("nan"),
        recall=found / n_obj if n_obj else float("nan"),
        median_error_m=float(np.median(errs)) if errs else float("nan"),
        matches=tuple(sorted(matches)), per_class=per_class,
    )


def label_points(
    points_m: np.ndarray, objects: Sequence[GroundTruthObject], classes: Sequence[str], margin_m: float
) -> np.ndarray:
    """(N,) ground-truth label index of each point: index into `classes`, len(classes) for
    background (module docstring)."""
    pts = np.asarray(points_m, np.float64).reshape(-1, 3)
    index = {c: i for i, c in enumerate(classes)}
    labels = np.full(len(pts), len(classes), np.int64)
    best_vol = np.full(len(pts), np.inf)
    for o in objects:
        local = (pts - o.box_centre_m) @ o.box_rotation
        inside = np.all(np.abs(local) <= o.box_size_m / 2 + margin_m, axis=1)
        vol = float(np.prod(o.box_size_m + 2 * margin_m))
        take = inside & (vol < best_vol)
        labels[take] = index.get(o.class_name, len(classes))
        best_vol[take] = vol
    return labels


def point_metrics(pred: np.ndarray, gt: np.ndarray, labels: Sequence[str]) -> PointMetrics:
    """Accuracy and per-label IoU of predicted vs ground-truth label indices (into `labels`)."""
    pred = np.asarray(pred, np.int64)
    gt = np.asarray(gt, np.int64)
    iou = {}
    for k, name in enumerate(labels):
        p, g = pred == k, gt == k
        union = int((p | g).sum())
        if union:
            iou[name] = int((p & g).sum()) / union
    present = [labels[k] for k in np.unique(gt)] if len(gt) else []
    return PointMetrics(
        n_points=len(pred),
        accuracy=float(np.mean(pred == gt)) if len(pred) else float("nan"),
        iou=iou,
        mean_iou=float(np.mean([iou[n] for n in present])) if present else float("nan"),
    )


# --- files -------------------------------------------------------------------------------------


def read_objects_json(path: str | Path, aliases: Mapping[str, str]) -> list[GroundTruthObject]:
    """The objects of a synthetic world's objects.json (slam/synth/writer.py), classes mapped."""
    path = Path(path)
    doc = read_json(path, "objects file")
    try:
        out = []
        for o in doc["objects"]:
            b = o["box"]
            out.append(GroundTruthObject(
                int(o["instance_id"]), map_class(str(o["class"]), aliases),
                np.array(o["centroid_m"], np.float64).reshape(3), np.array(b["centre_m"], np.float64).reshape(3),
                np.array(b["size_m"], np.float64).reshape(3), np.array(b["rotation"], np.float64).reshape(3, 3),
                int(o.get("frames_with_box", 0)),
            ))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(path, f"not an objects file: missing or malformed field ({exc.__class__.__name__}: {exc})") from None
    return out


def distance_to_box_m(points_m: np.ndarray, obj: GroundTruthObject) -> np.ndarray:
    """(N,) distance of each point (N, 3) to the nearest point of the object's oriented box, m
    (0 inside)."""
    local = (np.asarray(points_m, np.float64).reshape(-1, 3) - obj.box_centre_m) @ obj.box_rotation
    return np.linalg.norm(np.maximum(np.abs(local) - obj.box_size_m / 2.0, 0.0), axis=1)


def with_frames_in_range(
    objects: Sequence[GroundTruthObject], boxes_path: str | Path, gt: Trajectory, max_distance_m: float, max_dt_s: float,
) -> list[GroundTruthObject]:
    """`objects` with `frames_in_range`: the frames of boxes.json (slam/synth/writer.py) that box
    the object while the ground-truth camera is within `max_distance_m` of its box (its pose from
    `slam.trajectory.poses_at` within `max_dt_s`; a frame without one does not count)."""
    doc = read_json(boxes_path, "boxes file")
    by_id = {o.instance_id: o for o in objects}
    counts = dict.fromkeys(by_id, 0)
    try:
        frames = [(float(f["stamp_s"]), [int(b["instance_id"]) for b in f["boxes"]]) for f in doc["frames"]]
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(boxes_path, f"not a boxes file: missing or malformed field ({exc.__class__.__name__}: {exc})") from None
    has_pose, poses = poses_at(gt, np.array([s for s, _ in frames], np.float64), max_dt_s)
    camera_m = np.full((len(frames), 3), np.nan)
    camera_m[has_pose] = poses[:, :3, 3]
    for (_, ids), posed, p in zip(frames, has_pose, camera_m):
        if not posed:
            continue
        for i in ids:
            if i in by_id and distance_to_box_m(p, by_id[i])[0] <= max_distance_m:
                counts[i] += 1
    return [replace(o, frames_in_range=counts[o.instance_id]) for o in objects]


def _transform(S: np.ndarray, p: np.ndarray) -> np.ndarray:
    return np.asarray(p, np.float64).reshape(-1, 3) @ S[:3, :3].T + S[:3, 3]


def evaluate_semantics_run(
    run_dir: str | Path, gt_dir: str | Path, config: EvaluationConfig, classes: Sequence[str]
) -> SemanticsEvaluation:
    """Evaluate RUN_DIR (trajectory.tum, landmarks.json, optional semantic_map.ply) against
    GT_DIR (groundtruth.tum, objects.json)."""
    from slam.evaluation.trajectory import evaluate_trajectory
    from slam.export import landmarks_from_doc, read_semantic_map_ply
    from slam.trajectory import read_tum

    run, gt = Path(run_dir), Path(gt_dir)
    est_path, gt_path = run / "trajectory.tum", gt / "groundtruth.tum"
    try:
        gt_traj = read_tum(gt_path)
        metrics = evaluate_trajectory(read_tum(est_path), gt_traj, config.association_max_dt_s)
    except ValueError as exc:
        raise InputError(est_path, f"{exc} in {gt_path}") from None
    S = metrics.T_gt_est
    aliases = config.semantic_class_aliases
    objects = read_objects_json(gt / "objects.json", aliases)
    if config.landmark_max_gt_distance_m > 0 and (gt / "boxes.json").exists():
        objects = with_frames_in_range(
            objects, gt / "boxes.json", gt_traj, config.landmark_max_gt_distance_m, config.association_max_dt_s
        )
    doc = read_json(run / "landmarks.json", "landmarks file")
    lms = landmarks_from_doc(doc, run / "landmarks.json")
    listed = doc.get("classes") if isinstance(doc, dict) else None
    if isinstance(listed, list) and listed:  # the run's own classes (the detector's), mapped
        classes = list(dict.fromkeys(map_class(str(c), aliases) for c in listed if str(c) != BACKGROUND))
    box = config.landmark_position == "box_centre"
    positions = _transform(S, np.array([lm.box_centre_m if box else lm.centroid_m for lm in lms]).reshape(-1, 3))
    matching = match_landmarks(
        [map_class(lm.class_name, aliases) for lm in lms], positions, objects, classes,
        config.landmark_match_distance_m, config.landmark_min_gt_frames, use_box_centres=box,
    )
    points = None
    ply = run / "semantic_map.ply"
    if ply.exists():
        smap = read_semantic_map_ply(ply)
        labels = list(classes) + [BACKGROUND]
        index = {n: i for i, n in enumerate(labels)}
        # the map's own class order, re-indexed onto ours (unknown names count as background)
        remap = np.array([index.get(map_class(n, aliases), len(classes)) for n in smap.class_names], np.int64)
        pred = remap[smap.class_ids] if len(smap.class_ids) else np.zeros(0, np.int64)
        gt_lab = label_points(_transform(S, smap.points_m), objects, classes, config.semantic_box_margin_m)
        points = point_metrics(pred, gt_lab, labels)
    return SemanticsEvaluation(matching, points, metrics.ate_rmse_m, config.landmark_position)


def format_semantics_evaluation(ev: SemanticsEvaluation) -> str:
    m = ev.landmarks

    def pct(x: float) -> str:
        return "n/a" if x != x else f"{100 * x:.1f} %"

    rows = [
        ("trajectory alignment", f"Umeyama SE(3), ATE RMSE {ev.ate_rmse_m:.4f} m"),
        ("landmarks", f"{m.n_landmarks} ({m.true_positives} matched, {m.duplicates} duplicates)"),
        ("ground-truth objects", f"{m.n_objects} counted ({m.objects_found} found)"),
        ("landmark precision", pct(m.precision)),
        ("landmark recall", pct(m.recall)),
        (f"median {'box centre' if ev.position == 'box_centre' else 'centroid'} error", "n/a" if m.median_error_m != m.median_error_m else f"{m.median_error_m:.4f} m"),
        ("duplicate landmarks", str(m.duplicates)),
    ]
    for c, (nl, no, tp) in m.per_class.items():
        rows.append((f"  {c}", f"{nl} landmarks, {no} objects, {tp} matched"))
    if ev.points is not None:
        p = ev.points
        rows += [("map points", str(p.n_points)), ("point class accuracy", pct(p.accuracy)),
                 ("mean IoU (labels in ground truth)", pct(p.mean_iou))]
        for name, v in p.iou.items():
            rows.append((f"  IoU {name}", pct(v)))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
