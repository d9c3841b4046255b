"""Object landmarks: tracked boxes segmented into per-keyframe object observations, associated across keyframes.

Segmentation (`segment_objects`), per keyframe and per tracked box (score >= `min_box_score`):
the keyframe's labelled points (semantics/labels.py) that project into the box but into no box
of another class nested in it (`nested_box_fraction` of its area inside: the cup on the
table), and whose distribution rates the box's class above background. The object's reference
depth is the `reference_depth_percentile` of the depths of those points in the box's central
part (`centre_fraction`; a low percentile, as objects stand in front of what their box also
shows: the wall through a chair's back, the table under a cup). Points within a depth band
around it (`depth_band_factor` x the box's metric size, at least `depth_band_min_m`) are linked
into clusters (points closer than `cluster_radius_m` are connected) and the cluster holding the
most central points is the object. That fails for a thin object in front of a wall (a floor
lamp: its pole is a few central points among many of the wall between its sides). The
free-standing test (`_free_standing`, chosen by `_object_clusters`) looks for the clusters that end
inside the box instead. `landmarks.free_standing` chooses where it applies: by default
(`labels`) to the objects the point labels use, not to the landmark observations. A floor
lamp's pole and shade, without its base, give a landmark box that no longer reaches the floor,
and on three held-out houses `all` cost landmark recall (BENCHMARKS.md, sixth 2026-12-24
session). Same-class boxes of one keyframe whose objects share at
least `same_object_overlap` of the smaller one's points are one object. An `ObjectObservation`
keeps everything in the keyframe's camera frame: points, centroid, mean class distribution,
score and the centroid's 1-sigma noise (depth noise base + quadratic z^2 along the optical
axis, plus a partial-view term proportional to the observed extent on every axis).

Association (`LandmarkMap.update`): an observation, moved into the world by its keyframe's
pose, joins a landmark of the same class when the Mahalanobis distance of the centroids under
the sum of both covariances and a partial-view term (`view_sigma_fraction` of the landmark's
largest extent: the offset of one-sided views from the object's centre, which the mean of
several views of the same side keeps) is inside the chi-square (3 dof) `gate_probability` quantile and
the distance under `max_association_distance_m` — or, for partial views of large objects, when
at least `overlap_fraction` of its points lie inside the landmark's oriented box grown by
`box_margin_m`. The observations of one keyframe are assigned jointly (Hungarian, at most one
observation per landmark); the others start landmarks. Association and the duplicate merges
below stay within one map segment (the `segments` the pipeline hands in: until a merge joins
them, the poses of two segments are in unrelated frames, and a match across them would move a
landmark onto another object once the merge puts both right). A landmark is a function of its
observations and the current poses: `reanchor(poses)` recomputes the landmarks whose keyframes
moved and then merges duplicates — two same-class landmarks that no keyframe saw together and
that pass the same test (the smaller one, by points, against the other), or that share a surface
(`duplicate_surface_fraction` of the smaller one's map points within `cluster_radius_m` of the
other's: a long sofa's two ends, seen from different places), become one, keeping the
one with more observations (then the lower id). Two that a keyframe saw together become one only
when their boxes coincide (each `coincident_box_fraction` inside the other's): solid objects share
no volume, so that is one object the detector split into two boxes in that view. Landmarks seen
by fewer than `min_observations` keyframes, or whose confidence is under `min_confidence`, are kept but not confirmed
(`landmarks()` leaves them out), and so is one whose box coincides with a confirmed landmark of
another class (volume IoU `other_class_box_iou`) that has both more observations and a higher
confidence: the detector named one object two ways (a chair box over a desk).
`min_observations` (5 keyframes, about 2 s of view) was chosen on three houses other than the
demo's (seeds 1-3; BENCHMARKS.md, fifth 2026-12-24 session). On
the demo's house with the shipped SSD-RGB, `min_confidence` 0.4 leaves out two false landmarks
(a chair on the desk and a picture on a lamp, confidence 0.34 and 0.36) and no true one (the
least confident, a lamp, has 0.47); on 7-Scenes with YOLOX-nano the least confident object the
tests count, the second screen, has 0.47.

A landmark's position has one source of truth, the pose graph's variable L(k) (bearing-range
factors to its keyframes, optimised with the poses; slam/objects.py passes the graph's
positions in): its centroid is L(k) once the graph holds it. Before that (a landmark started in
this update) and for a landmark the graph does not hold, the centroid is the
information-weighted mean of its observations' world centroids (`mean_centroid_m`), which is
also L(k)'s initial guess. The association gate and the duplicate test compare observations
with that mean and its covariance (`covariance_m2`): a mean and the covariance that belongs to
it, where the graph's marginal covariance would cost a Bayes-tree query per landmark and
keyframe, and where L(k) (robust bearing-range factors, a large object's partial views) can sit
tens of centimetres from the mean of the centroids the gate tests against. Its oriented
extent comes from the union of its observations' world points, voxelised at `map_voxel_size_m`;
voxels included by fewer than `voxel_support_fraction` of the observations that the
best-supported voxel has are dropped (what a box catches around its object changes with the
view, the object stays), and so are the voxels that fewer than `box_support_fraction` of the
observations whose image holds them have inside their box (`_box_support`: a point of the
object is in the box of every view that sees it, the wall beside a picture only in the oblique
views whose box reaches past it — observations carry their keyframe's camera for this); at most `extent_max_observations` observations, spread evenly over
its history, enter the extent (its cost stays bounded): PCA in the plane orthogonal to `up_axis` (or 3D PCA with `up_axis:
none`), spanning the `extent_percentile` .. 100 - p percentiles on each axis. Its class
distribution is the mean of its observations' distributions, its confidence the mean
observation score times 1 - 0.5^n (n observations). At the end of a run `set_ground` replaces the
up axis by the map's true vertical (semantics/ground.py) and, with a floor, leaves the points
within `floor_band_m` of it out of the extents (the floor in front of a sofa, a door or a
bookshelf, which the lower part of its box catches at the object's depth: it moved their box
centres 10-20 cm towards the camera on the demo house) and lets the boxes of `floor_classes`
whose bottom is within `floor_snap_max_m` of it, and the other boxes that reached into the band,
reach down to it; then every pair is put to the duplicate test again (`merge_duplicates`), as
those extents can reveal duplicates the run's own up axis hid (a box at the image corner that
caught mostly floor in front of a chair: with the floor out, what is left of it lies inside the
chair's box).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Mapping, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from scipy.stats import chi2

from slam.config import DepthNoiseConfig, LandmarksConfig
from slam.types import AXIS_VECTORS, CameraIntrinsics, Detections, TrackedBoxes
from semantics.boxes import inside_fraction_matrix, iou
from semantics.labels import KeyframeObservation, voxel_means

# a 9 x 9 x 9 grid over the unit cube centred at 0: a box's volume, sampled (LandmarkMap._box_inside)
_UNIT_GRID = np.stack(np.meshgrid(*[np.linspace(-0.5, 0.5, 9)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)


# --- per-keyframe object observations ---------------------------------------------------------


@dataclass(frozen=True)
class ObjectObservation:
    """One object seen in one keyframe, in that keyframe's camera frame (OpenCV optical, m)."""

    kf_id: int
    class_id: int  # index into the class list (as Detections.class_ids)
    score: float  # the box's score (moving average for tracked boxes), [0, 1]
    track_id: int  # the tracked box's id (-1 for plain detections)
    box_xyxy: np.ndarray  # (4,) px
    points_cam: np.ndarray  # (M, 3) m, the object's points
    centroid_cam: np.ndarray  # (3,) m, mean of points_cam
    distribution: np.ndarray  # (C + 1,) mean class distribution of the points, background last
    sigmas_cam: np.ndarray  # (3,) m, 1-sigma of the centroid along camera x, y, z
    camera: CameraIntrinsics | None = None  # the keyframe's camera (None: the box cannot carve the extent)
    point_index: np.ndarray | None = None  # (M,) the points' rows in the keyframe observation it was segmented from (None: restored from a saved map)

    @property
    def covariance_cam(self) -> np.ndarray:
        """(3, 3) m^2, diagonal in the camera frame."""
        return np.diag(self.sigmas_cam**2)


def _clusters(points: np.ndarray, radius_m: float) -> np.ndarray:
    """(N,) connected-component label of each point (points closer than radius_m are linked)."""
    n = len(points)
    if n == 0:
        return np.zeros(0, np.int64)
    pairs = cKDTree(points).query_pairs(radius_m, output_type="ndarray")
    adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(adj, directed=False)[1]


def _centroid_sigmas(points_cam: np.ndarray, centroid_cam: np.ndarray, config: LandmarksConfig, depth_noise: DepthNoiseConfig) -> np.ndarray:
    extent = float(np.max(np.ptp(points_cam, axis=0))) if len(points_cam) > 1 else 0.0
    view = max(config.view_sigma_min_m, config.view_sigma_fraction * extent)
    z = float(centroid_cam[2])
    depth = depth_noise.sigma_m(z) + config.centroid_depth_sigma_extra_m
    return np.array([view, view, float(np.hypot(view, depth))])


def _boxes(boxes: TrackedBoxes | Detections) -> list[tuple[np.ndarray, int, float, int]]:
    if isinstance(boxes, TrackedBoxes):
        return [(np.asarray(b.box_xyxy, np.float64), int(b.class_id), float(b.avg_score), int(b.track_id)) for b in boxes.boxes]
    return [
        (np.asarray(b, np.float64), int(c), float(s), -1)
        for b, c, s in zip(boxes.boxes_xyxy, boxes.class_ids, boxes.scores)
    ]


def _in_box(u: np.ndarray, v: np.ndarray, box: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
    """(M,) projections (u, v) inside box (x1, y1, x2, y2) grown by `margin_px` on every side."""
    return (u >= box[0] - margin_px) & (u < box[2] + margin_px) & (v >= box[1] - margin_px) & (v < box[3] + margin_px)


def _object_clusters(
    pts: np.ndarray, uv: np.ndarray, idx: np.ndarray, central: np.ndarray, box: np.ndarray, z_ref: float,
    band: float, other_boxes: Sequence[np.ndarray], camera: CameraIntrinsics, config: LandmarksConfig,
    variants: Sequence[bool],
) -> list[np.ndarray]:
    """The box's object among its points `idx` (in its depth band; `central`: in its central
    part), once per entry of `variants` (whether with the free-standing test), the clusters made
    once: the cluster holding the most central points, then the largest.

    With the free-standing test, each cluster is also tested for going on past the box (points
    in a ring around it, in the band, connected to it): one that does not is contained in the
    box, unless most of its points lie in a box of another class (`other_boxes`) that is at
    least half inside this one (the chair in front of a desk: that box's object). The contained
    clusters of at least `free_standing_min_part` of the largest one's points together are the
    object when they span the box (a floor lamp's shade and pole). Else a cluster that goes on
    past the box and lies behind every contained one by more than 2 x cluster_radius_m (the
    wall behind the lamp's pole) is not a candidate."""
    labels = _clusters(pts[idx], config.cluster_radius_m)
    n_lab = labels.max() + 1
    sizes = np.bincount(labels, minlength=n_lab)
    votes = np.bincount(labels[central], minlength=n_lab) if central.any() else np.zeros(n_lab)
    out = []
    for free_standing in variants:
        eligible = sizes > 0
        if free_standing:
            keep, eligible = _free_standing(pts, uv, idx, labels, sizes, box, z_ref, band, other_boxes, camera, config)
            if keep is not None:
                out.append(keep)
                continue
        score = np.where(eligible, votes, -1)
        best = int(np.lexsort((np.where(eligible, sizes, -1), score))[-1])  # most central points, then largest
        out.append(idx[labels == best])
    return out


def _free_standing(
    pts: np.ndarray, uv: np.ndarray, idx: np.ndarray, labels: np.ndarray, sizes: np.ndarray, box: np.ndarray,
    z_ref: float, band: float, other_boxes: Sequence[np.ndarray], camera: CameraIntrinsics, config: LandmarksConfig,
) -> tuple[np.ndarray | None, np.ndarray]:
    """The free-standing test of `_object_clusters`: the object's points when the contained
    clusters span the box (else None), and which clusters stay candidates (n_clusters,)."""
    n_lab = len(sizes)
    eligible = sizes > 0
    outer = _ring_points(pts, uv, idx, labels, box, z_ref, band, camera, config)
    u, v = uv[idx, 0], uv[idx, 1]
    claimed = np.zeros(len(idx), bool)
    for o in other_boxes:
        if inside_fraction_matrix(o, box)[0, 0] >= 0.5:
            claimed |= _in_box(u, v, o)
    others = np.bincount(labels[claimed], minlength=n_lab)
    contained = (sizes >= config.min_points) & (outer <= config.free_standing_max_leak * sizes) & (2 * others < sizes)
    if not contained.any():
        return None, eligible
    contained &= sizes >= config.free_standing_min_part * sizes[contained].max()
    keep = idx[contained[labels]]
    ku, kv = uv[keep, 0], uv[keep, 1]
    if iou(np.array([ku.min(), kv.min(), ku.max(), kv.max()]), box) >= config.free_standing_min_iou:
        return keep, eligible
    z = pts[idx, 2]
    depth = np.array([np.median(z[labels == k]) if sizes[k] else np.inf for k in range(n_lab)])
    behind = depth > depth[contained].max() + 2.0 * config.cluster_radius_m
    return None, eligible & ~(~contained & behind)


def _ring_points(
    pts: np.ndarray, uv: np.ndarray, idx: np.ndarray, labels: np.ndarray, box: np.ndarray, z_ref: float,
    band: float, camera: CameraIntrinsics, config: LandmarksConfig,
) -> np.ndarray:
    """(n_clusters,) for each cluster of the box's points `idx` (`labels`), the points in a ring
    around the box (2 x cluster_radius_m wide at the reference depth, in the depth band) that
    are connected to it: 0 for a cluster that ends inside the box."""
    u, v, z = uv[:, 0], uv[:, 1], pts[:, 2]
    ring_px = 2.0 * config.cluster_radius_m * camera.fx / max(z_ref, 1e-6)
    ring = np.flatnonzero(_in_box(u, v, box, ring_px) & ~_in_box(u, v, box) & (np.abs(z - z_ref) <= band))
    n_lab = labels.max() + 1
    if len(ring) == 0:
        return np.zeros(n_lab, np.int64)
    joint = _clusters(pts[np.concatenate([idx, ring])], config.cluster_radius_m)
    ring_count = np.bincount(joint[len(idx):], minlength=joint.max() + 1)
    outer = np.zeros(n_lab, np.int64)
    for k in range(n_lab):
        outer[k] = ring_count[np.unique(joint[: len(idx)][labels == k])].sum()
    return outer


def segment_objects(
    observation: KeyframeObservation,
    boxes: TrackedBoxes | Detections,
    camera: CameraIntrinsics,
    config: LandmarksConfig,
    depth_noise: DepthNoiseConfig,
    free_standing: bool = False,
) -> list[ObjectObservation]:
    """The objects of one keyframe: for each box, the depth-consistent cluster of its labelled
    points (module docstring; `free_standing`: with the test for clusters that end inside the
    box), same-class boxes on one object merged; highest score first."""
    return segment_objects_variants(observation, boxes, camera, config, depth_noise, (free_standing,))[0]


def segment_objects_variants(
    observation: KeyframeObservation,
    boxes: TrackedBoxes | Detections,
    camera: CameraIntrinsics,
    config: LandmarksConfig,
    depth_noise: DepthNoiseConfig,
    variants: Sequence[bool],
) -> list[list[ObjectObservation]]:
    """`segment_objects` once per entry of `variants` (`free_standing`), each box's reference
    depth, band and clusters computed once for all of them."""
    pts, uv, dist = observation.points_cam, observation.pixels_uv, observation.distributions
    if len(pts) == 0:
        return [[] for _ in variants]
    u, v, z = uv[:, 0], uv[:, 1], pts[:, 2]
    found: list[list[tuple[int, float, int, np.ndarray, np.ndarray]]] = [[] for _ in variants]  # class, score, track, box, point idx
    strong = [b for b in _boxes(boxes) if b[2] >= config.min_box_score and 0 <= b[1] < dist.shape[1] - 1]

    def in_box(b: np.ndarray) -> np.ndarray:
        return _in_box(u, v, b)

    def area(b: np.ndarray) -> float:
        return float((b[2] - b[0]) * (b[3] - b[1]))

    for box, cls, score, track in sorted(strong, key=lambda b: -b[2]):
        x1, y1, x2, y2 = box
        inside = in_box(box) & (dist[:, cls] > dist[:, -1])
        for other, o_cls, _, _ in strong:  # a box of another class (nearly) inside this one: its object
            if o_cls != cls and area(other) < area(box) and inside_fraction_matrix(other, box)[0, 0] >= config.nested_box_fraction:
                inside &= ~in_box(other)
        idx = np.flatnonzero(inside)
        if len(idx) < config.min_points:
            continue
        cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
        hw, hh = (x2 - x1) * config.centre_fraction / 2, (y2 - y1) * config.centre_fraction / 2
        central = (np.abs(u[idx] - cx) <= hw) & (np.abs(v[idx] - cy) <= hh)
        z_ref = float(np.percentile(z[idx][central] if central.any() else z[idx], config.reference_depth_percentile))
        size_m = max(x2 - x1, y2 - y1) * z_ref / camera.fx
        band = max(config.depth_band_min_m, config.depth_band_factor * size_m)
        keep = np.abs(z[idx] - z_ref) <= band
        idx, central = idx[keep], central[keep]
        if len(idx) < config.min_points:
            continue
        others = [o for o, o_cls, _, _ in strong if o_cls != cls]
        chosen = _object_clusters(pts, uv, idx, central, box, z_ref, band, others, camera, config, variants)
        for found_k, idx_k in zip(found, chosen):
            if len(idx_k) >= config.min_points:
                found_k.append((cls, score, track, box, idx_k))
    return [_merged_objects(observation, f, camera, config, depth_noise) for f in found]


def _merged_objects(
    observation: KeyframeObservation, found: list[tuple[int, float, int, np.ndarray, np.ndarray]],
    camera: CameraIntrinsics, config: LandmarksConfig, depth_noise: DepthNoiseConfig,
) -> list[ObjectObservation]:
    """The object observations of one keyframe's segmented boxes (highest score first), a later
    same-class box whose points overlap an earlier one's joining it."""
    pts, dist = observation.points_cam, observation.distributions
    objects: list[tuple[int, float, int, np.ndarray, np.ndarray]] = []
    for cand in found:  # highest score first: a later same-object box joins the earlier one
        for k, obj in enumerate(objects):
            if obj[0] != cand[0]:
                continue
            shared = len(np.intersect1d(obj[4], cand[4], assume_unique=True))
            if shared >= config.same_object_overlap * min(len(obj[4]), len(cand[4])):
                objects[k] = (obj[0], obj[1], obj[2], obj[3], np.union1d(obj[4], cand[4]))
                break
        else:
            objects.append(cand)

    out = []
    for cls, score, track, box, idx in objects:
        p = pts[idx]
        c = p.mean(axis=0)
        d = dist[idx].mean(axis=0)
        out.append(
            ObjectObservation(
                int(observation.kf_id), cls, score, track, np.asarray(box, np.float64), p, c,
                d / d.sum(), _centroid_sigmas(p, c, config, depth_noise), camera, idx,
            )
        )
    return out


# --- landmarks --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Landmark:
    """One physical object in the world frame of the poses it was computed with (m)."""

    id: int
    class_id: int
    class_name: str
    confidence: float  # mean observation score x (1 - 0.5^n), [0, 1]
    distribution: np.ndarray  # (C + 1,) mean class distribution, background last
    centroid_m: np.ndarray  # (3,) world: the pose graph's L(id) (the mean below until the graph holds it)
    covariance_m2: np.ndarray  # (3, 3) world, covariance of the mean below
    box_centre_m: np.ndarray  # (3,) world, centre of the oriented extent
    extent_m: np.ndarray  # (3,) box size along the columns of rotation
    rotation: np.ndarray  # (3, 3) world_from_box, columns = box axes (right-handed)
    yaw_rad: float  # rotation of the first box axis about the up axis (0 with up_axis none)
    n_observations: int
    keyframes: tuple[int, ...]
    # (3,) world, information-weighted mean of the observation centroids: what the gate tests
    # against (LandmarkMap always sets it; None: centroid_m)
    mean_centroid_m: np.ndarray | None = None

    @property
    def gate_centroid_m(self) -> np.ndarray:
        return self.centroid_m if self.mean_centroid_m is None else self.mean_centroid_m


@dataclass(frozen=True)
class LandmarkUpdate:
    """What `LandmarkMap.update` did: `assigned[i]` is the landmark id observation i joined (or
    started; those ids are in `created`); `merged` lists (kept id, dropped id) duplicates."""

    assigned: tuple[int, ...]
    created: tuple[int, ...]
    merged: tuple[tuple[int, int], ...]


@dataclass
class _Track:
    id: int
    class_id: int
    observations: list[ObjectObservation] = field(default_factory=list)
    value: Landmark | None = None
    world_points: np.ndarray | None = None  # (P, 3) m, voxelised union of the observations' points
    poses_used: dict[int, np.ndarray] = field(default_factory=dict)  # kf -> T_world_cam used for `value`
    position_used: np.ndarray | None = None  # the graph's L(id) `value` took its centroid from (None: none)


def _moved(T_old: np.ndarray | None, T_new: np.ndarray, tolerance_m: float) -> bool:
    """Whether a pose moved: its origin or a point 1 m in front of it (rotation) by more
    than tolerance_m."""
    if T_old is None:
        return True
    T_new = np.asarray(T_new, np.float64)
    d0 = T_new[:3, 3] - T_old[:3, 3]
    d1 = d0 + T_new[:3, 2] - T_old[:3, 2]
    return bool(max(np.linalg.norm(d0), np.linalg.norm(d1)) > tolerance_m)


def _horizontal_basis(up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit axes (e1, e2) of the plane orthogonal to `up`: e1 = world x (y when up is +-x) made
    orthogonal to up, e2 = up x e1 — for up = z, yaw = atan2(R[1, 0], R[0, 0]) as in objects.json."""
    ref = np.array([1.0, 0, 0]) if abs(up[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = ref - (ref @ up) * up
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(up, e1)


def _oriented_extent(points: np.ndarray, up: np.ndarray | None, percentile: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(box centre (3,), extent (3,), rotation (3, 3) world_from_box) of world points."""
    mean = points.mean(axis=0)
    q = points - mean
    if up is not None:
        up = up / np.linalg.norm(up)
        e1, e2 = _horizontal_basis(up)
        flat = np.stack([q @ e1, q @ e2], axis=1)
        if len(points) >= 2:
            w, V = np.linalg.eigh(flat.T @ flat)
            a = V[:, np.argmax(w)]
        else:
            a = np.array([1.0, 0.0])
        ax1 = a[0] * e1 + a[1] * e2
        R = np.stack([ax1, np.cross(up, ax1), up], axis=1)
    else:
        if len(points) >= 3:
            w, V = np.linalg.eigh(q.T @ q)
            R = V[:, ::-1].copy()
        else:
            R = np.eye(3)
        if np.linalg.det(R) < 0:
            R[:, 2] *= -1
    local = q @ R
    lo = np.percentile(local, percentile, axis=0)
    hi = np.percentile(local, 100 - percentile, axis=0)
    return mean + R @ ((lo + hi) / 2), hi - lo, R


def _box_support(world_m: np.ndarray, observations: Sequence[ObjectObservation], poses: Mapping[int, np.ndarray]) -> np.ndarray:
    """(P,) per world point: the fraction of the observations (with a camera) whose image it
    falls in that have it inside their box (the box grown to the observation's own points, which
    a same-object merge can take from a second box); 1 where no image holds it. A point of the
    object is in the box of every view that sees it; the wall beside a picture or behind a chair
    only in the views whose box reaches past the object (an oblique one)."""
    seen = np.zeros(len(world_m))
    boxed = np.zeros(len(world_m))
    for o in observations:
        cam = o.camera
        if cam is None:
            continue
        T = np.asarray(poses[o.kf_id], np.float64)
        p = (world_m - T[:3, 3]) @ T[:3, :3]  # camera frame
        z = np.maximum(p[:, 2], 1e-9)
        u, v = cam.fx * p[:, 0] / z + cam.cx, cam.fy * p[:, 1] / z + cam.cy
        in_image = (p[:, 2] > 1e-6) & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
        own = o.points_cam
        uo, vo = cam.fx * own[:, 0] / own[:, 2] + cam.cx, cam.fy * own[:, 1] / own[:, 2] + cam.cy
        x1, y1 = min(o.box_xyxy[0], uo.min()), min(o.box_xyxy[1], vo.min())
        x2, y2 = max(o.box_xyxy[2], uo.max()), max(o.box_xyxy[3], vo.max())
        seen += in_image
        boxed += in_image & (u >= x1) & (u <= x2) & (v >= y1) & (v <= y2)
    return np.where(seen > 0, boxed / np.maximum(seen, 1), 1.0)


def _rest_on_floor(
    box_centre: np.ndarray, extent: np.ndarray, up: np.ndarray, floor_m: float, max_gap_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """The box (centre, extent; its third axis `up`) with its bottom moved down (or up) to the
    floor when it is within `max_gap_m` of it; unchanged otherwise."""
    bottom = float(box_centre @ up) - extent[2] / 2
    top = bottom + extent[2]
    if abs(bottom - floor_m) > max_gap_m or top <= floor_m:
        return box_centre, extent
    extent = extent.copy()
    extent[2] = top - floor_m
    return box_centre + up * ((floor_m - bottom) / 2), extent


class LandmarkMap:
    """Object landmarks from keyframe-local observations and the current keyframe poses."""

    def __init__(self, config: LandmarksConfig, class_names: Sequence[str]) -> None:
        self.config = config
        self.class_names = tuple(class_names)
        self._tracks: dict[int, _Track] = {}
        self._next_id = 0
        self._gate = float(chi2.ppf(config.gate_probability, 3))
        self._up = None if config.up_axis == "none" else np.array(AXIS_VECTORS[config.up_axis], np.float64)
        self._floor_m: float | None = None  # floor height along _up (set_ground), m
        self._floor_classes = frozenset(config.floor_classes)
        self.recomputed: list[int] = []  # landmarks the last reanchor recomputed

    # --- building ----------------------------------------------------------------------------

    def update(
        self, kf_id: int, observations: Sequence[ObjectObservation], poses: Mapping[int, np.ndarray],
        positions: Mapping[int, np.ndarray] | None = None, segments: Mapping[int, int] | None = None,
    ) -> LandmarkUpdate:
        """Re-anchor to `poses` (T_world_cam by keyframe id; must hold `kf_id` and every keyframe
        that saw a landmark) and `positions` (the graph's landmark positions, world m, by id:
        the centroids of the landmarks it holds), then associate the observations of keyframe `kf_id`.
        `segments`: the map segment of each keyframe (None: one segment); a landmark is matched
        and merged only within its segment, as the poses of two unjoined segments are unrelated."""
        positions = {} if positions is None else positions
        merged = list(self.reanchor(poses, positions, segments))
        segment = None if segments is None else segments[int(kf_id)]
        T = np.asarray(poses[int(kf_id)], np.float64)
        R, t = T[:3, :3], T[:3, 3]
        obs = list(observations)
        for o in obs:
            if o.kf_id != int(kf_id):
                raise ValueError(f"observation of keyframe {o.kf_id} given for keyframe {kf_id}")
        ids = [k for k, tr in self._tracks.items() if tr.value is not None]
        cost = np.full((len(obs), len(ids)), np.inf)
        for i, o in enumerate(obs):
            c_w = R @ o.centroid_cam + t
            S_o = R @ o.covariance_cam @ R.T
            p_w = o.points_cam @ R.T + t
            for j, lm_id in enumerate(ids):
                lm = self._tracks[lm_id].value
                if lm.class_id != o.class_id or int(kf_id) in lm.keyframes:
                    continue
                if segment is not None and segments[lm.keyframes[0]] != segment:
                    continue
                cost[i, j] = self._match_cost(c_w, S_o, p_w, lm)
        assigned = [-1] * len(obs)
        if len(obs) and len(ids):
            big = 1e9
            rows, cols = linear_sum_assignment(np.where(np.isfinite(cost), cost, big))
            for r, c in zip(rows, cols):
                if np.isfinite(cost[r, c]):
                    assigned[r] = ids[c]
        created = []
        for i, o in enumerate(obs):
            if assigned[i] < 0:
                assigned[i] = self._next_id
                self._tracks[self._next_id] = _Track(self._next_id, o.class_id)
                created.append(self._next_id)
                self._next_id += 1
            tr = self._tracks[assigned[i]]
            tr.observations.append(o)
            self._recompute(tr, poses, positions)
        merged += self._merge_duplicates(poses, set(assigned), positions, segments)
        final = [self._resolve(a, merged) for a in assigned]
        return LandmarkUpdate(tuple(final), tuple(c for c in created if c in self._tracks), tuple(merged))

    def restore(
        self, lm_id: int, observations: Sequence[ObjectObservation], poses: Mapping[int, np.ndarray],
        positions: Mapping[int, np.ndarray] | None = None,
    ) -> None:
        """A saved map's landmark `lm_id` with its observations, as it was: no association, so
        a prior session's landmarks stay the ones it made (confirmed or not)."""
        if not observations or int(lm_id) in self._tracks:
            raise ValueError(f"landmark {lm_id}: no observations, or the id is taken")
        tr = _Track(int(lm_id), int(observations[0].class_id), list(observations))
        self._tracks[tr.id] = tr
        self._next_id = max(self._next_id, tr.id + 1)
        self._recompute(tr, poses, positions or {})

    def reanchor(
        self, poses: Mapping[int, np.ndarray], positions: Mapping[int, np.ndarray] | None = None,
        segments: Mapping[int, int] | None = None,
    ) -> list[tuple[int, int]]:
        """Recompute the landmarks whose keyframes' poses changed (only those: a keyframe moved
        when its origin or the point 1 m in front of it moved by more than `reanchor_tolerance_m`),
        then merge the duplicates the new poses reveal (within a map segment, `update`); every other
        landmark takes its position in `positions` (the graph's, by id) as it is. Returns the
        (kept id, dropped id) merges."""
        positions = {} if positions is None else positions
        self.recomputed = []
        tol = self.config.reanchor_tolerance_m
        for tr in self._tracks.values():
            if any(_moved(tr.poses_used.get(o.kf_id), poses[o.kf_id], tol) for o in tr.observations):
                self._recompute(tr, poses, positions)
                self.recomputed.append(tr.id)
                continue
            p = positions.get(tr.id)
            if p is not None and (tr.position_used is None or not np.array_equal(p, tr.position_used)):
                # only the graph's estimate moved: the position follows, exactly (the gate's mean,
                # the extent and the duplicate checks depend on the poses alone)
                tr.value = replace(tr.value, centroid_m=np.array(p, np.float64))
                tr.position_used = tr.value.centroid_m.copy()
        return self._merge_duplicates(poses, set(self.recomputed), positions, segments)

    @property
    def up(self) -> np.ndarray | None:
        """The unit up vector the extents use (None: 3D PCA)."""
        return None if self._up is None else self._up / np.linalg.norm(self._up)

    @property
    def floor_height_m(self) -> float | None:
        return self._floor_m

    def set_ground(
        self, up: np.ndarray, floor_height_m: float | None, poses: Mapping[int, np.ndarray],
        positions: Mapping[int, np.ndarray] | None = None,
    ) -> None:
        """Use the up vector `up` (semantics/ground.py) for the extents from now on and, with a
        floor, let boxes of `floor_classes` whose bottom is within `floor_snap_max_m` of it extend
        down to it; every landmark is recomputed at `poses` (and the graph's `positions`)."""
        self._up = np.asarray(up, np.float64) / np.linalg.norm(up)
        self._floor_m = None if floor_height_m is None else float(floor_height_m)
        for tr in self._tracks.values():
            self._recompute(tr, poses, positions or {})

    def merge_duplicates(
        self, poses: Mapping[int, np.ndarray], positions: Mapping[int, np.ndarray] | None = None,
        segments: Mapping[int, int] | None = None,
    ) -> list[tuple[int, int]]:
        """Apply the duplicate test of `reanchor` to every landmark at `poses` (not only those
        whose keyframes moved): after `set_ground`, whose up axis and floor band change the
        extents the test compares. Returns the (kept id, dropped id) merges."""
        return self._merge_duplicates(poses, set(self._tracks), {} if positions is None else positions, segments)

    def split_moved(self, first_session_kf: int, poses: Mapping[int, np.ndarray]) -> list[tuple[int, int]]:
        """A new session of a saved map (its keyframes from `first_session_kf` on): split each
        landmark that observations of both sessions made when at most `session_split_max_inside`
        of the new session's object points lie inside the box the prior observations give (grown
        by `box_margin_m`): the object was moved, by less than association reaches. The prior
        observations keep the id, the new ones make a landmark of their own; both take the mean
        of their observations as centroid (the graph tied them as one). Returns the (prior id,
        new id) splits."""
        limit = self.config.session_split_max_inside
        out: list[tuple[int, int]] = []
        if limit <= 0:
            return out
        for tr in list(self._tracks.values()):
            old = [o for o in tr.observations if o.kf_id < first_session_kf]
            new = [o for o in tr.observations if o.kf_id >= first_session_kf]
            if not old or not new:
                continue
            prior = _Track(tr.id, tr.class_id, old)
            self._recompute(prior, poses, {})
            points_w = np.concatenate([o.points_cam @ np.asarray(poses[o.kf_id])[:3, :3].T + np.asarray(poses[o.kf_id])[:3, 3] for o in new])
            if self._inside_fraction(points_w, prior.value) > limit:
                continue
            self._tracks[tr.id] = prior
            moved = _Track(self._next_id, tr.class_id, new)
            self._tracks[moved.id] = moved
            self._next_id += 1
            self._recompute(moved, poses, {})
            out.append((prior.id, moved.id))
        return out

    # --- reading -----------------------------------------------------------------------------

    def landmarks(self, confirmed_only: bool = True) -> list[Landmark]:
        """Landmarks by id; `confirmed_only`: seen by at least `min_observations` keyframes, with
        a confidence of at least `min_confidence`."""
        out = [tr.value for _, tr in sorted(self._tracks.items()) if tr.value is not None]
        if confirmed_only:
            c = self.config
            out = [lm for lm in out if lm.n_observations >= c.min_observations and lm.confidence >= c.min_confidence]
            out = self._without_misnamed(out)
        return out

    def _without_misnamed(self, confirmed: list[Landmark]) -> list[Landmark]:
        """Leave out each landmark whose box coincides with a landmark of another class (volume IoU
        at least `other_class_box_iou`) that has both more observations and a higher confidence:
        one object the detector also named wrongly in some views. Where the support is split (more
        views for one, more confident views for the other) both stay."""
        iou_min = self.config.other_class_box_iou
        if iou_min <= 0:
            return confirmed
        drop = set()
        for a in confirmed:
            for b in confirmed:
                stronger = b.n_observations > a.n_observations and b.confidence > a.confidence
                if b.class_id != a.class_id and stronger and self._box_iou(a, b) >= iou_min:
                    drop.add(a.id)
                    break
        return [lm for lm in confirmed if lm.id not in drop]

    def _box_iou(self, a: Landmark, b: Landmark) -> float:
        """Volume IoU of two landmark boxes, their intersection the mean of `_box_inside` both ways."""
        reach = (np.linalg.norm(a.extent_m) + np.linalg.norm(b.extent_m)) / 2 + 2 * self.config.box_margin_m
        if np.linalg.norm(a.box_centre_m - b.box_centre_m) > reach:
            return 0.0
        va, vb = float(np.prod(a.extent_m)), float(np.prod(b.extent_m))
        inter = (self._box_inside(a, b) * va + self._box_inside(b, a) * vb) / 2
        return inter / max(va + vb - inter, 1e-12)

    def landmark(self, lm_id: int) -> Landmark:
        return self._tracks[int(lm_id)].value

    def observations(self, lm_id: int) -> list[ObjectObservation]:
        """The keyframe-local observations of landmark `lm_id` (in the order they came)."""
        return list(self._tracks[int(lm_id)].observations)

    def __len__(self) -> int:
        return len(self._tracks)

    # --- internals ---------------------------------------------------------------------------

    @staticmethod
    def _resolve(lm_id: int, merged: list[tuple[int, int]]) -> int:
        for keep, drop in merged:
            if lm_id == drop:
                lm_id = keep
        return lm_id

    def _recompute(self, tr: _Track, poses: Mapping[int, np.ndarray], positions: Mapping[int, np.ndarray]) -> None:
        cents, infos, pts, dists, scores = [], [], [], [], []
        n_obs = len(tr.observations)
        k_max = self.config.extent_max_observations
        for_extent = set(np.unique(np.linspace(0, n_obs - 1, min(n_obs, k_max)).round().astype(int)).tolist())
        extent_obs = [o for k, o in enumerate(tr.observations) if k in for_extent]
        for k, o in enumerate(tr.observations):
            T = np.asarray(poses[o.kf_id], np.float64)
            R, t = T[:3, :3], T[:3, 3]
            cents.append(R @ o.centroid_cam + t)
            infos.append(R @ np.diag(1.0 / o.sigmas_cam**2) @ R.T)
            if k in for_extent:
                pts.append(o.points_cam @ R.T + t)
            dists.append(o.distribution)
            scores.append(o.score)
        info = np.sum(infos, axis=0)
        cov = np.linalg.inv(info)
        mean = cov @ np.sum([I @ c for I, c in zip(infos, cents)], axis=0)
        graph_position = positions.get(tr.id)
        # the one source of landmark positions: the graph's L(id); not (yet) in the graph: the
        # information-weighted mean (L(id)'s initial guess there)
        centroid = mean if graph_position is None else np.array(graph_position, np.float64)
        world, inverse = voxel_means(np.concatenate(pts), self.config.map_voxel_size_m)
        if len(pts) > 1 and self.config.voxel_support_fraction > 0:
            # voxels that few of the observations include (the floor around a table, a wall
            # behind a chair: what each box catches from its own view) are not the object
            owner = np.repeat(np.arange(len(pts)), [len(q) for q in pts])
            pairs = np.unique(inverse.astype(np.int64) * len(pts) + owner)  # (voxel, observation) once
            support = np.bincount(pairs // len(pts), minlength=len(world))
            keep = support >= self.config.voxel_support_fraction * support.max()
            if self.config.box_support_fraction > 0:
                keep &= _box_support(world, extent_obs, poses) >= self.config.box_support_fraction
            if keep.sum() >= 3:
                world = world[keep]
        world, on_floor = self._off_floor(world)
        box_c, extent, R_box = _oriented_extent(world, self._up, self.config.extent_percentile)
        name = self.class_names[tr.class_id] if tr.class_id < len(self.class_names) else str(tr.class_id)
        if self._floor_m is not None and self._up is not None:
            if name in self._floor_classes:
                box_c, extent = _rest_on_floor(box_c, extent, R_box[:, 2], self._floor_m, self.config.floor_snap_max_m)
            elif on_floor:
                box_c, extent = _rest_on_floor(box_c, extent, R_box[:, 2], self._floor_m, 2 * self.config.floor_band_m)
        yaw = 0.0
        if self._up is not None:
            e1, e2 = _horizontal_basis(self._up / np.linalg.norm(self._up))
            yaw = float(np.arctan2(R_box[:, 0] @ e2, R_box[:, 0] @ e1))
        dist = np.mean(dists, axis=0)
        kfs = tuple(sorted({o.kf_id for o in tr.observations}))
        n = len(kfs)  # keyframes (one object split in a view and merged has two observations there)
        tr.value = Landmark(
            tr.id, tr.class_id, name,
            float(np.mean(scores) * (1.0 - 0.5**n)), dist / dist.sum(), centroid, 0.5 * (cov + cov.T),
            box_c, extent, R_box, yaw, n, kfs, mean,
        )
        tr.world_points = world
        tr.poses_used = {o.kf_id: np.array(poses[o.kf_id], np.float64) for o in tr.observations}
        tr.position_used = None if graph_position is None else centroid.copy()

    def _view_bias_m2(self, lm: Landmark) -> np.ndarray:
        """(3, 3) m^2: what the mean of a landmark's observation centroids keeps of their
        partial-view offsets (each one-sided view's centroid sits off the object's centre by a
        part of its size, the same part again when the next keyframe sees the same side):
        `view_sigma_fraction` of its largest extent on every axis, not divided by the views."""
        s = self.config.view_sigma_fraction * float(np.max(lm.extent_m))
        return np.eye(3) * s * s

    def _off_floor(self, world: np.ndarray) -> tuple[np.ndarray, bool]:
        """The world points more than `floor_band_m` above the floor (all without a floor, or when
        fewer than 3 are left) and whether any were in the band: the floor in front of a sofa or
        under a desk, which a box's lower part catches at the object's depth, is not the object."""
        band = self.config.floor_band_m
        if self._floor_m is None or self._up is None or band <= 0 or len(world) == 0:
            return world, False
        above = world @ (self._up / np.linalg.norm(self._up)) - self._floor_m > band
        if above.sum() < 3:
            return world, False
        return world[above], bool(not above.all())

    def _inside_fraction(self, points_m: np.ndarray, lm: Landmark) -> float:
        """Fraction of world points inside the landmark's box grown by `box_margin_m`."""
        if len(points_m) == 0:
            return 0.0
        local = (points_m - lm.box_centre_m) @ lm.rotation
        return float(np.mean(np.all(np.abs(local) <= lm.extent_m / 2 + self.config.box_margin_m, axis=1)))

    def _match_cost(self, c_w: np.ndarray, S: np.ndarray, points_w: np.ndarray, lm: Landmark) -> float:
        """Association cost of a centroid (covariance S) with its points against a landmark:
        the Mahalanobis distance squared when inside the gate (and the centroids closer than
        `max_association_distance_m`), else gate x (1 - overlap) when enough of the points lie in
        the landmark's box, else inf."""
        d = c_w - lm.gate_centroid_m
        if np.linalg.norm(d) <= self.config.max_association_distance_m:
            m2 = float(d @ np.linalg.solve(S + lm.covariance_m2 + self._view_bias_m2(lm), d))
            if m2 <= self._gate:
                return m2
        reach = np.linalg.norm(lm.extent_m) / 2 + self.config.box_margin_m + self.config.max_association_distance_m
        if np.linalg.norm(c_w - lm.box_centre_m) > reach:
            return np.inf
        frac = self._inside_fraction(points_w, lm)
        return self._gate * (1.0 - frac) if frac >= self.config.overlap_fraction else np.inf

    def _shared_surface(self, points_m: np.ndarray, other_m: np.ndarray) -> float:
        """Fraction of world points within `cluster_radius_m` of another landmark's points: the
        same surface (what segmentation would have linked into one object had a view seen both)."""
        if len(points_m) == 0 or len(other_m) == 0:
            return 0.0
        dist_m, _ = cKDTree(other_m).query(points_m, distance_upper_bound=self.config.cluster_radius_m)
        return float(np.mean(np.isfinite(dist_m)))

    def _merge_duplicates(
        self, poses: Mapping[int, np.ndarray], touched: set[int], positions: Mapping[int, np.ndarray],
        segments: Mapping[int, int] | None,
    ) -> list[tuple[int, int]]:
        """Merge duplicate pairs with at least one landmark in `touched` (those that changed), in
        one map segment (`update`); the one with more observations (then the lower id) is kept
        and counts as changed."""
        merged: list[tuple[int, int]] = []
        touched = {t for t in touched if t in self._tracks}
        while touched:
            a_id = min(touched)
            touched.discard(a_id)
            a = self._tracks[a_id]
            for b in sorted(self._tracks.values(), key=lambda tr: (-len(tr.observations), tr.id)):
                la, lb = a.value, b.value
                if b.id == a.id or la.class_id != lb.class_id:
                    continue
                if segments is not None and segments[la.keyframes[0]] != segments[lb.keyframes[0]]:
                    continue
                if set(la.keyframes) & set(lb.keyframes):  # seen together: one only where their boxes coincide
                    if min(self._box_inside(la, lb), self._box_inside(lb, la)) < self.config.coincident_box_fraction:
                        continue
                elif not self._seen_apart_duplicates(a, b):
                    continue
                keep, drop = sorted((a, b), key=lambda tr: (-len(tr.observations), tr.id))
                keep.observations.extend(drop.observations)
                del self._tracks[drop.id]
                touched.discard(drop.id)
                self._recompute(keep, poses, positions)
                merged.append((keep.id, drop.id))
                touched.add(keep.id)
                break
        return merged

    def _seen_apart_duplicates(self, a: _Track, b: _Track) -> bool:
        """Two same-class landmarks no keyframe saw together are one: the smaller one (by points)
        passes the association test against the other, or they share a surface."""
        la, lb = a.value, b.value
        reach = (np.linalg.norm(la.extent_m) + np.linalg.norm(lb.extent_m)) / 2 + self.config.max_association_distance_m
        if np.linalg.norm(la.box_centre_m - lb.box_centre_m) > reach:
            return False
        small, big = (b, a) if len(b.world_points) <= len(a.world_points) else (a, b)
        if np.isfinite(self._match_cost(small.value.gate_centroid_m, small.value.covariance_m2, small.world_points, big.value)):
            return True
        return self._shared_surface(small.world_points, big.world_points) >= self.config.duplicate_surface_fraction

    def _box_inside(self, a: Landmark, b: Landmark) -> float:
        """Fraction of landmark a's box volume inside b's box grown by `box_margin_m` (on a 9^3
        grid of a's box)."""
        return self._inside_fraction((_UNIT_GRID * a.extent_m) @ a.rotation.T + a.box_centre_m, b)
