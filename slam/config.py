"""Configuration: the pydantic models of every section, YAML loading and `--set` overrides.

This is the one place where configuration is defined, defaults included: the models below are
their one source (`config/default.yaml` is generated from them, `defaults_yaml`). Two trees:
`SlamConfig`, what a run uses (written as every run's config.yaml), and `ToolsConfig`, what the
tools beside a run use (synthetic worlds, evaluation, detector training, benchmark baselines).
A file may hold sections of both; each command reads the tree(s) it needs. On top of the
defaults: the files in $SLAM_CONFIG, sensor files, `--config FILE`, then `--set a.b=v`.
Unknown keys, wrong types and out-of-range values are `InputError`s that name the file and key.
Stages receive their own section (a frozen pydantic model) as a typed value.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterable, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from slam.errors import InputError

CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"
DEFAULT_CONFIG = CONFIG_DIR / "default.yaml"  # generated from the models (defaults_yaml), never read
ENV_CONFIG = "SLAM_CONFIG"  # environment variable: configuration files read before --config


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class CameraConfig(_Section):
    """Pinhole intrinsics in pixels."""

    fx: float = Field(gt=0, description="focal length x, px")
    fy: float = Field(gt=0, description="focal length y, px")
    cx: float = Field(description="principal point x, px")
    cy: float = Field(description="principal point y, px")
    width: int = Field(gt=0, description="image width, px")
    height: int = Field(gt=0, description="image height, px")

    def intrinsics(self):
        from slam.types import CameraIntrinsics

        return CameraIntrinsics(**self.model_dump())


class DepthNoiseConfig(_Section):
    """The depth camera's noise model, one for the whole run: sigma(z) = base + quadratic * z^2.
    The odometry's 3D residuals and depth-agreement checks, the bundle adjustment's depth factors
    and the object landmarks' centroids all use it."""

    base_m: float = Field(0.002, gt=0.0, description="depth sigma at zero range, m")
    quadratic_per_m: float = Field(0.0025, ge=0.0, description="depth sigma growth with the square of the depth, 1/m")

    def sigma_m(self, z_m):
        """Depth sigma (m) at depth(s) `z_m` (m): a float or an array like `z_m`."""
        return self.base_m + self.quadratic_per_m * z_m * z_m


class SourceConfig(_Section):
    """How sequences are read."""

    rgb_topic: str | None = Field(None, description="colour topic override (bags)")
    depth_topic: str | None = Field(None, description="depth topic override (bags)")
    info_topic: str | None = Field(None, description="CameraInfo topic override (bags)")
    sync_tolerance_s: float = Field(
        0.02, gt=0, le=1.0, description="colour/depth pairing tolerance, s"
    )
    frames: str | None = Field(
        None, pattern=r"^\s*-?\d*\s*:\s*-?\d*\s*$",
        description="frames \"A:B\" of the sequence (a quoted string in YAML), Python slice rules (A included, B not; either may be empty or negative); stamps unchanged; null = all",
    )
    max_frames: int | None = Field(None, gt=0, description="read at most this many frames (after `frames`)")
    tum_depth_scale: float = Field(5000.0, gt=0, description="TUM depth PNG value per metre")
    sevenscenes_fps: float = Field(30.0, gt=0, description="7-Scenes frame rate, Hz")
    sevenscenes_depth_focal_px: float | None = Field(
        None, gt=0, description="7-Scenes: the depth camera's focal length (fx = fy, camera-intrinsics.txt's principal point), px; null = camera-intrinsics.txt's K as it is"
    )
    sevenscenes_colour_focal_px: float | None = Field(
        None, gt=0, description="7-Scenes: the colour camera's focal length (fx = fy, the depth camera's principal point, zero baseline), px; null = the depth camera's (features.colour_focal_scale then applies)"
    )
    prefetch_frames: int = Field(
        4, ge=0, le=64, description="frames decoded, and their ORB features extracted, ahead by a background thread (0 = in the main loop), frames"
    )


class BackendConfig(_Section):
    """The GTSAM pose graph (backend/graph.py): prior, loop noise model, consistency gate, iSAM2."""

    prior_rotation_sigma_rad: float = Field(
        1e-6, gt=0, description="prior on the first keyframe, rotation 1-sigma, rad"
    )
    prior_translation_sigma_m: float = Field(
        1e-6, gt=0, description="prior on the first keyframe, translation 1-sigma, m"
    )
    loop_robust_kernel: Literal["cauchy", "huber", "dcs", "none"] = Field(
        "cauchy", description="robust M-estimator on loop factors (none = Gaussian), -"
    )
    loop_robust_width: float = Field(
        1.0, gt=0, description="robust kernel parameter, in whitened units (sigmas), -"
    )
    loop_gate_probability: float = Field(
        0.999,
        gt=0,
        lt=1,
        description="consistency gate: chi-square (6 dof) quantile a loop's innovation, its "
        "residual after optimisation and 2x the graph-error increase must stay under, -",
    )
    loop_check_max_iterations: int = Field(
        50, gt=0, description="Levenberg-Marquardt iterations of the trial optimisation, -"
    )
    loop_update_iterations: int = Field(
        2, ge=1, description="iSAM2 update iterations after an accepted loop, -"
    )
    relinearize_threshold: float = Field(
        0.05, gt=0, description="iSAM2 relinearisation threshold on the tangent delta (the run ends with one batch optimisation, backend.final_optimisation, which the outputs come from), rad or m"
    )
    relinearize_skip: int = Field(1, ge=1, description="iSAM2 relinearises every N updates, -")
    final_optimisation: bool = Field(
        True, description="at the end of a run, one batch Levenberg-Marquardt optimisation of the whole graph before the outputs are written"
    )
    landmark_robust_kernel: Literal["cauchy", "huber", "dcs", "none"] = Field(
        "cauchy", description="robust M-estimator on landmark observation factors (none = Gaussian), -"
    )
    landmark_robust_width: float = Field(
        1.345, gt=0, description="landmark robust kernel parameter, in whitened units (sigmas), -"
    )
    landmark_min_sigma_m: float = Field(
        2.0, ge=0, description="floor on each axis of a landmark observation's 1-sigma in the graph (the centroid of the visible surface moves with the view; at 0.3 m the SSD's one-sided furniture boxes pulled the seed-1 house's ATE from 1.5 to 2.3 cm), m"
    )
    landmark_merge_sigma_m: float = Field(
        1e-3, gt=0, description="two merged landmarks are tied by a zero Point3 difference with this 1-sigma, m"
    )
    merge_agreement_m: float = Field(
        0.1, gt=0, description="two loops between map segments confirm a merge when their alignments agree this well at the keyframe, m"
    )
    merge_agreement_deg: float = Field(
        5.0, gt=0, description="two loops between map segments confirm a merge when their alignments agree this well in rotation, deg"
    )


class EvaluationConfig(_Section):
    """Trajectory and loop-closure evaluation (slam/evaluation/, `slam eval`)."""

    association_max_dt_s: float = Field(
        0.02, gt=0, description="stamp association: max |t_est - t_gt|, s"
    )
    rpe_delta_frames: int = Field(1, ge=1, description="RPE over pairs this many poses apart, -")
    rpe_delta_s: float = Field(1.0, gt=0, description="second RPE over pairs this far apart, s")
    loop_true_max_distance_m: float = Field(
        0.75, gt=0, description="a loop is true when GT camera centres are this close, m"
    )
    loop_true_max_angle_deg: float = Field(
        45.0, gt=0, le=180, description="... and GT orientations differ by at most this, deg"
    )
    loop_min_time_gap_s: float = Field(
        10.0, ge=0, description="GT loop pairs must be at least this far apart in time, s"
    )
    loop_pose_max_error_m: float = Field(
        0.10, gt=0, description="accepted loop's estimated relative pose agrees with GT: translation, m"
    )
    loop_pose_max_error_deg: float = Field(
        5.0, gt=0, description="... and rotation, deg"
    )
    landmark_match_distance_m: float = Field(
        0.5, gt=0, description="`slam eval semantics`: a landmark matches a ground-truth object of its class this close (aligned centroids), m"
    )
    landmark_position: Literal["box_centre", "centroid"] = Field(
        "box_centre", description="`slam eval semantics` compares landmark and object box centres, or centroids, -"
    )
    landmark_min_gt_frames: int = Field(
        10, ge=0, description="ground-truth objects with a 2D box in fewer frames (seen from within landmark_max_gt_distance_m) are not counted in recall, frames"
    )
    landmark_max_gt_distance_m: float = Field(
        4.0, ge=0, description="only frames whose camera is within this of an object's box count towards landmark_min_gt_frames (the sensor gives no depth farther; 0: any distance), m"
    )
    semantic_box_margin_m: float = Field(
        0.03, ge=0, description="map points within this of a ground-truth object's box take its class, m"
    )
    semantic_class_aliases: dict[str, str] = Field(
        {"desk": "table", "tv": "monitor"},
        description="ground-truth class -> project class for semantic evaluation (others by equal name), -",
    )
    detection_iou_threshold: float = Field(
        0.5, gt=0, le=1, description="`slam eval detections`: a detection matches ground truth at this IoU, -"
    )
    detection_ap_method: Literal["11point", "area"] = Field(
        "11point", description="AP: mean of the max-precision envelope at recall 0, 0.1, ..., 1 (thesis), or its area, -"
    )


class DetectionConfig(_Section):
    """When the detector runs and which of its boxes are kept (every detector)."""

    score_threshold: float = Field(
        0.3, ge=0, le=1, description="detections below this score are dropped, -"
    )
    nms_iou: float = Field(
        0.45, gt=0, le=1, description="per-class NMS: boxes overlapping more than this IoU are removed, -"
    )
    file_stamp_tolerance_s: float = Field(
        0.02, gt=0, description="file detector: a frame gets the boxes of the nearest stamp within this, s"
    )
    every_n_frames: int = Field(
        5, ge=1, description="run the detector every N frames (and on keyframes); tracking in between, frames"
    )


class OnnxConfig(_Section):
    """YOLOX-style ONNX detectors (semantics/onnx_yolox.py)."""

    input_size_px: int = Field(
        416, gt=0, description="square network input of YOLOX-style ONNX models, px"
    )
    pad_value: int = Field(
        114, ge=0, le=255, description="letterbox padding value of the ONNX input, grey level 0-255"
    )
    threads: int = Field(
        1, ge=1, description="onnxruntime intra-op threads of the ONNX detector (1: the pipeline's other thread is busy with its own work), threads"
    )


class BoxTrackingConfig(_Section):
    """Median-flow box tracking between detections (thesis §4.2, semantics/tracking.py)."""

    match_iou: float = Field(
        0.7, gt=0, le=1, description="a same-class detection above this IoU replaces a tracked box, -"
    )
    window_frames: int = Field(
        15, ge=1, description="moving average of tracked-box scores over this many frames (W), frames"
    )
    min_score: float = Field(
        0.05, ge=0, le=1, description="tracked boxes whose score falls below this are dropped, -"
    )
    grid_points: int = Field(
        10, ge=2, description="median flow: grid of N x N points inside each box, points per side"
    )
    lk_window_px: int = Field(
        11, ge=3, description="Lucas-Kanade window side, px"
    )
    lk_levels: int = Field(
        3, ge=0, description="Lucas-Kanade pyramid levels above the full image, levels"
    )
    fb_error_max_px: float = Field(
        2.0, gt=0, description="median flow: points with forward-backward error above this are dropped, px"
    )
    lk_error_max: float = Field(
        20.0, gt=0, description="median flow: points whose LK patch error (mean |grey difference|) exceeds this are dropped, grey levels 0-255"
    )
    max_residual_px: float = Field(
        10.0, gt=0, description="median flow fails when the median |displacement - median| exceeds this, px"
    )
    min_points: int = Field(
        4, ge=2, description="median flow fails with fewer surviving points than this, points"
    )
    min_box_px: float = Field(
        4.0, gt=0, description="tracked boxes narrower or lower than this (after clipping) are dropped, px"
    )


class LabelsConfig(_Section):
    """Per-point class distributions from the tracked boxes (thesis §4.3, semantics/labels.py) and the live map."""

    max_distance_m: float = Field(
        4.0, gt=0, description="depth beyond this gets no class distribution, m"
    )
    voxel_size_m: float = Field(
        0.05, gt=0, description="voxel size of keyframe points and of the fused map, m"
    )
    pixel_stride: int = Field(
        2, ge=1, description="back-project every N-th depth pixel in u and v before voxelising, px"
    )
    background_boost: float = Field(
        5.0, ge=0, description="points in no box (objects mode: in no object): background score raised by this fraction (the thesis' 0.10 needs about 50 such views to undo one box of score 0.9; 5.0 about 3: on three held-out houses with SSD-RGB and F-R-CNN-D point accuracy 87.2 -> 89.5 %, mean IoU 57.4 -> 59.8 %), -"
    )
    max_box_score: float = Field(
        0.7, gt=0, lt=1, description="box scores are clipped to this in the class update, so no class reaches probability 0 and one view of a box outweighs about two views of the point outside every object (with background_boost 5), not four (0.99: 0.7 on three held-out houses with SSD-RGB and F-R-CNN-D point accuracy 89.45 -> 89.93 %, mean IoU 59.78 -> 60.92 %, landmarks unchanged), -"
    )
    mode: Literal["boxes", "objects"] = Field(
        "objects", description="boxes: every point in a box gets its class likelihood (thesis §4.3); objects: only the box's object (the depth-consistent cluster semantics/landmarks.py segments, the landmarks' points) does, every other point the background boost, -"
    )
    reanchor_tolerance_m: float = Field(
        0.002, ge=0, description="live semantic map: after an optimisation, a keyframe whose pose moved (origin or the point 1 m in front) by more than this is re-fused at its new pose, the others are reused (the map written at the end is re-fused at the final poses exactly), m"
    )


class NetworkConfig(_Section):
    """The project's torch detectors, ssd and frcnn (semantics/ssd.py, semantics/frcnn.py)."""

    threads: int = Field(1, ge=0, description="ssd and frcnn detectors: torch.set_num_threads when it is built (0 = leave torch's default), threads")
    ssd_top_k: int = Field(200, ge=1, description="ssd detector: candidates per class before NMS, boxes")
    max_detections: int = Field(100, ge=1, description="ssd and frcnn detectors: detections per frame after NMS, boxes")
    frcnn_proposals: int = Field(40, ge=1, description="frcnn detector: RPN proposals (after NMS at IoU 0.7) the box head scores per frame, boxes")


class FusionConfig(_Section):
    """Two SSD networks fused, `ssd:A,B` (thesis §4.1.2)."""

    level: Literal["detection", "decision"] = Field(
        "detection", description="ssd:A,B fusion: both networks' candidate boxes pooled into one NMS (detection) or weighted average per default box (decision), -"
    )
    decision_weight: float = Field(0.5, ge=0, le=1, description="decision-level fusion: weight of network A (B gets 1 - this) where no class weights are used, -")
    decision_class_weights: str = Field(
        "auto", description="decision-level fusion: per-class weights of network A (`slam learn-fusion`'s JSON): auto (A_STEM+B_STEM.fusion.json beside A's weights when present), none (decision_weight for every class), or a path, -"
    )


class SemanticsConfig(_Section):
    """Detectors, box tracking (thesis §4.2), per-point class distributions (§4.3) — semantics/."""

    detector: str = Field(
        "none", description="detector: none | onnx:MODEL.onnx | file:DETECTIONS.json, -"
    )
    classes: tuple[str, ...] = Field(
        ("chair", "table", "sofa", "bed", "monitor", "cup", "bottle", "laptop", "plant",
         "book", "keyboard", "microwave", "oven", "sink", "refrigerator", "toilet", "clock",
         "vase"),
        min_length=1,
        description="the project's object classes (background is implicit, after the last), -",
    )
    class_map: str = Field(
        "coco_classes.yaml",
        description="COCO name -> project class map for onnx detectors (path, or a file in config/), -",
    )
    detection: DetectionConfig = DetectionConfig()
    onnx: OnnxConfig = OnnxConfig()
    tracking: BoxTrackingConfig = BoxTrackingConfig()
    labels: LabelsConfig = LabelsConfig()
    network: NetworkConfig = NetworkConfig()
    fusion: FusionConfig = FusionConfig()


class LandmarksConfig(_Section):
    """Object landmarks (semantics/landmarks.py): segmenting tracked boxes into object
    observations, associating them across keyframes, their noise in the pose graph."""

    session_min_expected_views: int = Field(3, ge=1, description="a prior session's landmark counts as gone from its place when this many keyframes of the new session had it in view and none observed it, count")
    session_max_seen_fraction: float = Field(0.2, ge=0.0, lt=1.0, description="... and at most this fraction of those keyframes observed it, fraction")
    session_max_move_m: float = Field(8.0, gt=0.0, description="a gone landmark has moved to a new-session landmark of its class first seen within this distance (the nearest), m")
    session_min_visible_fraction: float = Field(0.5, gt=0.0, le=1.0, description="in view = at least this fraction of the landmark box's projected rectangle inside the image, the box in front of the camera, its centre within semantics.labels.max_distance_m, fraction")
    session_split_max_inside: float = Field(0.2, ge=0.0, le=1.0, description="a prior session's landmark that the new session's observations joined is split in two at the session's end when at most this fraction of those observations' points lie inside the box of the prior ones (grown by box_margin_m): the object moved less than the association reaches (a lamp moved 0.5 m) and the prior part is tested as gone; 0: never split, fraction")
    min_box_score: float = Field(
        0.3, ge=0, le=1, description="boxes whose (moving-average) score is below this make no object observation, -"
    )
    centre_fraction: float = Field(
        0.5, gt=0, le=1, description="the central part of a box (this fraction of its width and height) gives the object's reference depth, -"
    )
    nested_box_fraction: float = Field(
        1.0, gt=0, le=1, description="a box of another class with this fraction of its area inside a box is nested: its points are not the outer object's, -"
    )
    reference_depth_percentile: float = Field(
        15.0, ge=0, le=100, description="an object's reference depth: this percentile of the depths in its box's central part, %"
    )
    depth_band_factor: float = Field(
        0.75, gt=0, description="object points lie within this x the box's metric size (larger side at the reference depth) of the reference depth, -"
    )
    depth_band_min_m: float = Field(
        0.15, gt=0, description="... but at least this far, m"
    )
    cluster_radius_m: float = Field(
        0.08, gt=0, description="object points closer than this are one connected cluster, m"
    )
    free_standing: Literal["off", "labels", "all"] = Field(
        "labels", description="the free-standing test (semantics/landmarks.py `_free_standing`: a box's clusters that do not continue past it are a free-standing object seen against what is behind it, the wall behind a floor lamp's pole): off; labels: for the objects the point labels use (semantics.labels.mode objects), landmark observations without it; all: for both (on three held-out houses with SSD-RGB and F-R-CNN-D, labels raised point accuracy 89.93 -> 90.25 % and mean IoU 60.92 -> 61.63 % with landmarks unchanged; all (with 0.3 / 0.5) gave 90.27 % and 61.60 % but landmark precision 90.5 -> 89.9 % and recall 90.4 -> 89.9 %: a floor lamp segmented without its base gives a box that no longer reaches the floor), -"
    )
    free_standing_max_leak: float = Field(
        0.5, gt=0, description="... a cluster is contained in its box when at most this fraction of its points' count lies in a ring around the box (2 x cluster_radius_m wide at the reference depth, in the depth band) connected to it, fraction"
    )
    free_standing_min_iou: float = Field(
        0.4, gt=0, le=1, description="... span the box: the image rectangle of their points overlaps the box by at least this IoU (0.5 / 0.4 chosen from 0.3-0.5 / 0.4-0.5 on the three held-out houses: mean IoU 61.55-61.63 %, all within 0.1), -"
    )
    free_standing_min_part: float = Field(
        0.25, gt=0, le=1, description="... the contained clusters with at least this fraction of the largest contained one's points (a lamp's shade and pole, not a patch of wall beside a sofa), -"
    )
    min_points: int = Field(5, ge=1, description="object observations with fewer points are dropped, points")
    same_object_overlap: float = Field(
        0.5, gt=0, le=1, description="two same-class boxes of one keyframe sharing this fraction of the smaller one's points are one object, -"
    )
    centroid_depth_sigma_extra_m: float = Field(
        0.003, ge=0, description="a centroid's depth sigma: the depth camera's (depth_noise) at the centroid's depth plus this (box and segmentation errors), m"
    )
    view_sigma_fraction: float = Field(
        0.15, ge=0, description="centroid noise from seeing only part of an object: this fraction of the observed extent, -"
    )
    view_sigma_min_m: float = Field(0.02, gt=0, description="... but at least this, m")
    gate_probability: float = Field(
        0.99, gt=0, lt=1, description="association and duplicate merging: chi-square (3 dof) quantile of the centroid Mahalanobis distance, -"
    )
    max_association_distance_m: float = Field(
        1.0, gt=0, description="an observation never joins a landmark whose centroid is farther than this, m"
    )
    overlap_fraction: float = Field(
        0.5, gt=0, le=1, description="an observation (or landmark) with this fraction of its points inside a same-class landmark's box also joins it, -"
    )
    box_margin_m: float = Field(
        0.05, ge=0, description="landmark boxes are grown by this on every side for that test, m"
    )
    duplicate_surface_fraction: float = Field(
        0.5, gt=0, le=1, description="two same-class landmarks no keyframe saw together are also one when this fraction of the smaller one's map points lie within cluster_radius_m of the other's (one surface: a long sofa's two ends seen apart), -"
    )
    coincident_box_fraction: float = Field(
        0.8, gt=0, le=1, description="two same-class landmarks a keyframe saw together are still one when each one's box lies this much inside the other's (grown by box_margin_m): solid objects share no volume, so one object the detector split in a view (0.89 for the demo house's two such, at most 0.66 for distinct neighbours), fraction of the box volume"
    )
    other_class_box_iou: float = Field(
        0.45, ge=0, le=1, description="a confirmed landmark whose box overlaps a confirmed landmark of another class by this volume IoU (boxes grown by box_margin_m), the other with both more observations and a higher confidence, is one object the detector also named wrongly (a chair box over a desk) and is not confirmed; 0 = off (on the demo house and three held-out houses with SSD-RGB and F-R-CNN-D the pairs it left out, all false landmarks, had IoU 0.54-0.58 and 0.79; pairs of two true objects at most 0.35), -"
    )
    min_observations: int = Field(
        5, ge=1, description="landmarks seen by fewer keyframes are not confirmed (not exported; about 2 s of view at the synthetic walks' 2.4 keyframes/s: on three held-out houses with SSD-RGB and F-R-CNN-D, 3 gave precision 81.5 % and recall 92.7 %, 5 gives 90.5 % and 90.4 %), keyframes"
    )
    min_confidence: float = Field(
        0.4, ge=0, le=1, description="landmarks whose confidence (mean observation score x (1 - 0.5^observations)) is under this are not confirmed (not exported), ratio"
    )
    up_axis: Literal["x", "y", "z", "-x", "-y", "-z", "none"] = Field(
        "z", description="world up axis for the ground-plane oriented extent (none: 3D PCA), -"
    )
    extent_percentile: float = Field(
        1.0, ge=0, lt=50, description="extents span the percentiles p .. 100-p of the points along each axis, %"
    )
    voxel_support_fraction: float = Field(
        0.3, ge=0, le=1, description="a landmark's extent uses the voxels included by at least this fraction of the best-supported voxel's observations, -"
    )
    box_support_fraction: float = Field(
        0.5, ge=0, le=1, description="a landmark's extent uses the voxels that at least this fraction of its extent observations whose image holds them have inside their box (the wall beside a picture that an oblique view's box catches; 0: off), -"
    )
    ground_from_map: bool = Field(
        True, description="at the end of a run the up direction and the floor come from the map's horizontal surfaces (semantics/ground.py); extents then use that up, -"
    )
    ground_normal_radius_m: float = Field(0.15, gt=0, description="map point normals from the 16 nearest neighbours, when all are within this radius, m")
    ground_cone_deg: list[float] = Field(
        [45.0, 30.0, 20.0, 10.0, 5.0], min_length=1, description="up: mean of the normals within each of these angles of the last estimate in turn, deg"
    )
    ground_min_points: int = Field(100, ge=3, description="fewer horizontal map points than this in a cone: the prior up stays, no floor, points")
    ground_floor_fraction: float = Field(
        0.3, gt=0, le=1, description="floor: the lowest 2 cm height bin of horizontal points holding this fraction of the fullest bin's count, ratio"
    )
    ground_min_camera_height_m: float = Field(0.3, ge=0, description="the floor lies at least this far below every keyframe camera, m")
    floor_classes: list[str] = Field(
        ["chair", "table", "sofa", "bed", "dresser", "night stand", "garbage bin", "refrigerator", "toilet",
         "oven"],
        description="classes that stand on the floor and are lower than the camera: their boxes extend down to it (legs rarely give depth points; tall ones such as bookshelves and doors are left out, as their tops are often out of view), -",
    )
    floor_snap_max_m: float = Field(
        0.8, ge=0, description="a floor-class box extends to the floor when its bottom is at most this far above it (or below it), m"
    )
    floor_band_m: float = Field(
        0.05, ge=0, description="with a floor: a landmark's points at most this far above it are the floor in front of or under the object, not the object: left out of its extent, and a box that reached down into the band extends to the floor when its bottom is then within 2 x this of it (0: off), m"
    )
    reanchor_tolerance_m: float = Field(
        0.002, ge=0, description="re-anchoring recomputes a landmark when one of its keyframes (origin or the point 1 m in front) moved more than this, m"
    )
    extent_max_observations: int = Field(
        20, ge=1, description="a landmark's extent uses at most this many of its observations, spread over its history, observations"
    )
    map_voxel_size_m: float = Field(
        0.03, gt=0, description="a landmark's world points are voxelised at this size for its extent, m"
    )

class FeaturesConfig(_Section):
    """ORB features on the colour image, lifted to 3D with the depth map (frontend.features)."""

    max_features: int = Field(1000, gt=0, description="ORB keypoints per frame, count")
    scale_factor: float = Field(1.2, gt=1.0, le=2.0, description="ORB pyramid scale between levels, ratio")
    pyramid_levels: int = Field(8, ge=1, le=16, description="ORB pyramid levels, count")
    fast_threshold: int = Field(20, ge=1, le=255, description="FAST corner threshold, grey levels")
    image_scale: float = Field(1.0, gt=0.1, le=1.0, description="detect on the grey image resized by this factor, ratio")
    min_depth_m: float = Field(0.3, ge=0.0, description="depth below this is no depth, m")
    max_depth_m: float = Field(4.5, gt=0.0, description="depth beyond this is no depth, m")
    depth_window_px: int = Field(2, ge=0, le=5, description="half-size of the depth window checked around a keypoint, px")
    max_depth_spread: float = Field(0.04, gt=0.0, description="no depth where the window's (max-min)/depth exceeds this (edges), ratio")
    opencv_threads: int = Field(2, ge=0, description="cv2.setNumThreads for the run (features, matching, optical flow; 0 = OpenCV default), count")
    colour_focal_scale: float = Field(1.0, gt=0.5, lt=2.0, description="colour camera focal length / the source's (depth) intrinsics; 1 = registered images, ratio")


class OdometryConfig(_Section):
    """Frame-to-keyframe visual odometry with a KISS-ICP depth fallback (frontend.odometry, frontend.icp)."""

    match_ratio: float = Field(0.85, gt=0.0, le=1.0, description="Lowe ratio between best and second match, ratio")
    max_hamming_bits: int = Field(64, ge=1, le=256, description="largest descriptor distance of a match, bits")
    prior_gate_px: float = Field(50.0, gt=0.0, description="drop matches farther than this from the motion prior's prediction, px")
    ransac_reprojection_px: float = Field(3.0, gt=0.0, description="PnP RANSAC inlier threshold, px")
    ransac_iterations: int = Field(100, ge=1, description="PnP RANSAC iterations, count")
    ransac_confidence: float = Field(0.99, gt=0.0, lt=1.0, description="PnP RANSAC confidence, probability")
    refine_iterations: int = Field(8, ge=0, description="Gauss-Newton refinement iterations, count")
    huber_px: float = Field(2.0, gt=0.0, description="Huber threshold of the refinement, px")
    min_inliers: int = Field(20, ge=6, description="fewest PnP inliers for a tracked frame, count")
    symmetric_refinement: bool = Field(True, description="average the PnP pose with the reverse refinement (frame depth -> keyframe pixels)")
    depth_residual: bool | Literal["auto"] = Field("auto", description="add 3D point-to-point residuals (both frames' depth) to the PnP refinement; auto: when the source's depth is registered to colour (not 7-Scenes; a bag whose depth topic says registered/aligned)")
    guided_radius_px: float = Field(0.0, ge=0.0, description="after PnP, the keyframe's 3D points are projected with the pose and matched within this radius (x pyramid scale), the pose refined on them (ATE: default synthetic 1.08 -> 0.87 cm, but seed-1 house 1.52 -> 1.71, 7-Scenes 4.51 -> 4.65; odometry 2x slower); 0 = off, px")
    depth_max_median_sigma: float = Field(2.0, gt=0.0, description="3D residuals enter only when both depths agree at the pixels' pose: median residual at most this, sigmas")
    depth_max_pose_chi2: float = Field(50.0, gt=0.0, description="3D residuals also enter only when the pose they give lies within this squared Mahalanobis distance of the pixels-only pose, under its covariance (the symmetric refinement's reverse pose likewise against the forward one, under its own): depth of another instant moves it far beyond what the pixels allow (seed-1 house: 430 at the first frame of desync:2 from frame 180, 98 and 93 at the first two of desync:1 from frame 180, where the pose with depth is 5 cm off and the pixels' 2 cm; tracked clean frames of the two test houses at most 26 and 15, the reverse pose at most 9), chi2 with 6 dof")
    min_sigma_rot_rad: float = Field(0.002, gt=0.0, description="floor of an odometry edge's rotation sigma, rad")
    min_sigma_trans_m: float = Field(0.003, gt=0.0, description="floor of an odometry edge's translation sigma, m")
    sigma_scale: float = Field(9.0, gt=0.0, description="factor on the PnP covariance sigmas (correlated errors, depth/colour misalignment), ratio")
    icp_fallback: bool = Field(True, description="use KISS-ICP on the depth cloud when features fail")
    icp_stride_px: int = Field(4, ge=1, description="depth image subsampling for the ICP cloud, px")
    icp_min_range_m: float = Field(0.3, ge=0.0, description="KISS-ICP data.min_range, m")
    icp_max_range_m: float = Field(5.0, gt=0.0, description="KISS-ICP data.max_range, m")
    icp_voxel_size_m: float = Field(0.05, gt=0.0, description="KISS-ICP mapping.voxel_size, m")
    icp_max_points_per_voxel: int = Field(20, ge=1, description="KISS-ICP mapping.max_points_per_voxel, count")
    icp_initial_threshold_m: float = Field(0.1, gt=0.0, description="KISS-ICP adaptive_threshold.initial_threshold, m")
    icp_min_motion_m: float = Field(0.01, gt=0.0, description="KISS-ICP adaptive_threshold.min_motion_th, m")
    icp_max_iterations: int = Field(50, ge=1, description="KISS-ICP registration.max_num_iterations, count")
    icp_min_points: int = Field(500, ge=10, description="fewest valid depth points for ICP, count")
    icp_max_correction_m: float = Field(0.15, gt=0.0, description="reject an ICP pose farther than this from the prior, m")
    icp_max_correction_deg: float = Field(10.0, gt=0.0, description="reject an ICP pose rotated more than this from the prior, deg")
    icp_degenerate_ratio: float = Field(0.01, ge=0.0, lt=1.0, description="an ICP translation direction whose normal-scatter eigenvalue is below this fraction of the largest keeps the motion prior's translation (a view of one wall lets ICP slide along it; 0 = off), ratio")
    icp_sigma_rot_rad: float = Field(0.02, gt=0.0, description="rotation sigma of an ICP odometry edge, rad")
    icp_sigma_trans_m: float = Field(0.03, gt=0.0, description="translation sigma of an ICP odometry edge, m")
    fallback_fitness_distance_m: float = Field(0.05, gt=0.0, description="fallback check: a frame depth point within this of the keyframe's cloud fits, m")
    check_inlier_fraction: float = Field(0.25, ge=0.0, le=1.0, description="a PnP pose against the keyframe with fewer inliers than this fraction of the keyframe's first tracked frame's is checked as a fallback pose is (a few matches near the prediction can fit a wrong pose after a kidnap; 0 = never), fraction")
    fallback_min_fitness: float = Field(0.4, ge=0.0, le=1.0, description="fallback check: fewest frame depth points that fit the keyframe's cloud at the fallback pose (ICP, or PnP after a promotion), fraction")
    fallback_min_overlap: float = Field(0.3, ge=0.0, le=1.0, description="fallback check: fewest keyframe pixels that land in the frame at the fallback pose (ICP, or PnP after a promotion), fraction")
    fallback_min_ncc: float = Field(0.5, ge=-1.0, le=1.0, description="fallback check: lowest grey-value correlation between keyframe and frame at the fallback pose, -1..1")
    fallback_min_depth_previous: float = Field(0.6, ge=0.0, le=1.0, description="fallback check: fewest of the previous frame's depth pixels that the frame repeats at the relative pose the fallback pose implies (the true pose 0.76-1.0, a kidnap's look-alike poses that pass the keyframe checks 0.27-0.73: benchmarks/fallback_checks.py), fraction")
    fallback_previous_depth_tolerance_m: float = Field(0.03, gt=0.0, description="... a pixel's depth is repeated within this (times the range beyond 1 m), m")
    fallback_min_gradient: float = Field(2.0, ge=0.0, description="fallback check: only keyframe pixels with at least this grey gradient (shrunk image) enter the correlation, grey levels/px")
    fallback_min_textured_px: int = Field(100, ge=1, description="fallback check: fewer textured pixels than this in the frame and the correlation abstains (geometry decides), count")
    fallback_image_scale: float = Field(0.25, gt=0.0, le=1.0, description="fallback check: images shrunk by this for the photometric check, factor")
    max_jump_m: float = Field(0.3, gt=0.0, description="a tracked pose farther than this from the motion prior is a jump: the frame is lost, m")
    max_jump_deg: float = Field(30.0, gt=0.0, description="a tracked pose turned more than this from the motion prior is a jump: the frame is lost, deg")


class RelocalisationConfig(_Section):
    """Tracking loss (frontend.odometry, frontend.loops.relocalise, slam.tracking_loss): while lost every
    frame is tried against the keyframe database; after `timeout_s` a new map segment starts."""

    enabled: bool = Field(True, description="try lost frames against the keyframe database (else a lost run of frames always ends in a new map segment)")
    timeout_s: float = Field(2.0, ge=0.0, description="lost for this long without relocalising: a new map segment starts at the next frame with enough features, s")
    min_features: int = Field(40, ge=6, description="fewest keypoints with depth of a lost frame that is tried or starts a segment, count")
    max_candidates: int = Field(3, ge=1, description="best bag-of-words candidates verified per lost frame, count")
    min_common_words: float = Field(0.05, ge=0.0, le=1.0, description="least shared words of a relocalisation candidate, fraction of the frame's words")
    max_speed_m_s: float = Field(1.0, ge=0.0, description="a relocalised pose, or a merged segment's start, lies at most max_speed x time lost + prior_margin_m from the last pose before the loss (a look-alike room elsewhere fails this; 0 = no bound, for real kidnaps), m/s")
    prior_margin_m: float = Field(0.5, ge=0.0, description="the distance added to that bound, m")
    merge_neighbours: int = Field(2, ge=0, description="a loop between two map segments is confirmed by verifying its keyframes' neighbours (this many on each side) against each other, count")
    merge_seam_links: int = Field(6, ge=0, description="after two segments merge, keyframe pairs of the two that the merged poses put within loops.max_translation_m and max_rotation_deg are verified (nearest first, matched by projection) until this many more loops tie them, each keyframe in one at most (0 = off), count")
    confirm_neighbours: int = Field(2, ge=0, description="a relocalisation counts only when the lost frame also verifies, matched by projection from the pose it implies, against one of the matched keyframe's neighbours (this many on each side; 0 = off): a look-alike patch verifies against one keyframe, seldom against the views beside it, count")
    confirm_max_m: float = Field(0.25, gt=0.0, description="that neighbour's verified pose of the frame agrees with the implied one within this (a right relocalisation from one keyframe can be 12 cm off where its neighbours' 80-215 inliers agree; a look-alike's neighbours fail their depth check), m")
    confirm_max_deg: float = Field(10.0, gt=0.0, description="... and within this, deg")


class LocalizeConfig(_Section):
    """`slam localize --map` (slam/localize/): tracking a sequence against a saved map without
    changing it. Global relocalisation is the loop detector's (bag-of-words + PnP +
    the loop verification, `relocalisation.max_candidates` / `min_common_words` / `min_features`);
    every map pose comes through `loops`' verification gates. The `landmark_*` keys are
    `slam localize --landmarks`' (from a landmarks.json alone, docs/localisation.md)."""

    map_every_frames: int = Field(4, ge=1, description="while the odometry tracks, a frame is verified against the map every this many frames (those between are posed by odometry from the last map pose), frames")
    map_retry_frames: int = Field(8, ge=1, description="after a frame no map keyframe verified, the next map verification (and global relocalisation) waits this many frames, frames")
    global_retry_s: float = Field(1.0, ge=0.0, description="while the odometry carries the pose outside the map, global relocalisation is tried at most once per this long (a local map verification every map_retry_frames), s")
    max_relocalisation_jump_m: float = Field(0.5, gt=0.0, description="a global relocalisation while the odometry carries a map pose counts only within this distance of it (else it is a new proposal to confirm), m")
    anchor_window: int = Field(10, ge=1, description="an odometry chain's place in the map is the mean of its last this many map verifications (1 = the last alone), count")
    map_candidates: int = Field(2, ge=1, description="nearest map keyframes a localised frame is verified against, by projection from its predicted pose, until one passes, count")
    local_map_keyframes: int = Field(4, ge=1, description="a localised frame is first registered to the points of this many nearest map keyframes together (a local map; 1 = off), then to single keyframes, count")
    map_radius_m: float = Field(1.5, gt=0.0, description="a map keyframe is a candidate when its position lies this close to the predicted camera position, m")
    map_max_angle_deg: float = Field(60.0, gt=0.0, le=180.0, description="... and its optical axis within this angle of the predicted one, deg")
    confirm: bool = Field(True, description="a global relocalisation counts only once the next frame, predicted from it by the odometry, verifies against the map too (else the first verification counts)")
    max_odometry_s: float = Field(10.0, ge=0.0, description="frames are posed by odometry alone from the last map pose for at most this long, then unlocalised until the map is found again (0 = never by odometry alone), s")
    # `slam localize --landmarks` (slam/localize/landmarks.py, slam/localize/constellation.py)
    landmark_seconds: float = Field(3.0, gt=0.0, description="--landmarks: the local landmarks come from a run over the source's first this many seconds, s")
    landmark_min_observations: int = Field(2, ge=1, description="--landmarks: the local run keeps landmarks seen by this many of its keyframes (its landmarks.min_observations: 3 s make few keyframes), keyframes")
    landmark_match_radius_m: float = Field(0.4, gt=0.0, description="--landmarks: a local landmark matches a same-class map landmark whose centroid lies this close to its placed centroid, m")
    landmark_pair_tolerance_m: float = Field(0.3, gt=0.0, description="--landmarks: a pair (or triplet) of map landmarks seeds a hypothesis when its separations agree with the local ones within this, m")
    landmark_min_baseline_m: float = Field(0.3, gt=0.0, description="--landmarks: a local pair seeds hypotheses only when this far apart across up (else its yaw is ill-defined), m")
    landmark_sigma_floor_m: float = Field(0.1, gt=0.0, description="--landmarks: added (squared) to each centroid's covariance in the fit: partial views shift a centroid more than its covariance says, m")
    landmark_use_up: bool = Field(True, description="--landmarks: with an up vector in both landmarks files, hypotheses are 2 points + up and the fit keeps the up vectors aligned (else triplets, 6 DoF)")
    landmark_up_sigma_deg: float = Field(3.0, gt=0.0, description="--landmarks: sigma of the prior that the two files' up vectors agree, deg")
    landmark_min_matches: int = Field(3, ge=2, description="--landmarks: fewest matched landmarks of a localisation, count")
    landmark_min_matched_fraction: float = Field(0.6, ge=0.0, le=1.0, description="--landmarks: a localisation matches at least this fraction of the local landmarks (a right placement explains most of what the robot saw), ratio")
    landmark_max_rms_m: float = Field(0.2, gt=0.0, description="--landmarks: largest RMS centroid residual of a localisation, m")
    landmark_min_margin: int = Field(1, ge=0, description="--landmarks: the best placement must match this many landmarks more than the second best distinct one, count")
    landmark_max_missing: int = Field(0, ge=0, description="--landmarks: most map landmarks the placement puts where the local depth sees free space (unmatched), count")
    landmark_free_margin_m: float = Field(0.3, gt=0.0, description="--landmarks: a point of a placed map landmark's box is seen through when the depth there lies this much beyond it (met within it), m")
    landmark_free_fraction: float = Field(0.8, gt=0.0, le=1.0, description="--landmarks: a keyframe sees free space at a landmark when this fraction of its box points that tell are seen through, ratio")
    landmark_free_min_views: int = Field(2, ge=1, description="--landmarks: a landmark is missing when this many keyframes (and more than half of those that tell) see free space at it, keyframes")
    landmark_max_hypotheses: int = Field(20000, ge=1, description="--landmarks: most hypotheses scored (a seeded random subset above), count")
    landmark_refine_modes: int = Field(5, ge=2, description="--landmarks: best-scoring distinct placements refined and compared, count")
    landmark_distinct_m: float = Field(0.5, gt=0.0, description="--landmarks: two placements are distinct when they put the local landmarks' centre this far apart ..., m")
    landmark_distinct_deg: float = Field(20.0, gt=0.0, description="--landmarks: ... or turn this far apart, deg")
    landmark_max_log10_nfa: float = Field(0.0, description="--landmarks: largest log10 of the expected number of placements as good by chance (a contrario, docs/localisation.md), -")


class KeyframesConfig(_Section):
    """When the tracked frame becomes a keyframe (frontend.keyframes)."""

    max_translation_m: float = Field(0.25, gt=0.0, description="new keyframe after this much motion from the keyframe, m")
    max_rotation_deg: float = Field(15.0, gt=0.0, description="new keyframe after this much rotation from the keyframe, deg")
    min_inliers: int = Field(50, ge=1, description="new keyframe when PnP inliers against the keyframe fall below this, count")
    min_inlier_fraction: float = Field(0.55, ge=0.0, le=1.0, description="new keyframe when inliers fall below this fraction of the first tracked frame's, ratio")
    max_frames: int = Field(150, ge=1, description="new keyframe after this many frames at the latest, count")
    min_frames: int = Field(2, ge=1, description="no new keyframe sooner than this many frames after the last (unless tracking degrades), count")
    reuse: bool = Field(False, description="on a revisit, track against an earlier keyframe that covers the view instead of making a new one (frontend.reuse): the map stops growing where it is complete")
    reuse_max_distance_m: float = Field(0.3, gt=0.0, description="an earlier keyframe is a reuse candidate when its graph pose is this close to the frame's, m")
    reuse_max_rotation_deg: float = Field(20.0, gt=0.0, description="... and its optical axis within this angle of the frame's, deg")
    reuse_candidates: int = Field(2, ge=1, description="nearest candidates tried (PnP from the predicted pose) per keyframe decision, count")
    reuse_min_inliers: int = Field(80, ge=1, description="fewest PnP inliers against the earlier keyframe, count")
    reuse_min_inlier_fraction: float = Field(0.3, ge=0.0, le=1.0, description="... and at least this fraction of the inliers the current keyframe had with its first tracked frame, ratio")
    reuse_refresh_keyframes: int = Field(50, ge=1, description="the candidate search re-reads every keyframe's pose from the graph after this many new keyframes (and after every accepted loop), count")


class LoopsConfig(_Section):
    """Bag-of-words loop detection and geometric verification (frontend.vocabulary, frontend.bow, frontend.loops)."""

    enabled: bool = Field(True, description="detect loops at all")
    word_radius_bits: int = Field(48, ge=1, le=256, description="a descriptor joins the nearest word within this distance, else founds a new word, bits")
    bow_features: int = Field(400, ge=10, description="strongest keypoints of a keyframe that enter its bag of words, count")
    vocabulary_index_min_words: int = Field(65536, ge=0, description="from this many vocabulary words on, the nearest word is searched in a FAISS binary HNSW index instead of exhaustively (0: always the index), count")
    vocabulary_hnsw_neighbours: int = Field(16, ge=2, le=256, description="HNSW graph links per word (FAISS M), count")
    vocabulary_hnsw_ef_search: int = Field(64, ge=1, description="HNSW search beam width (FAISS efSearch): larger finds the nearest word more often, slower, count")
    vocabulary_hnsw_ef_construction: int = Field(40, ge=1, description="HNSW construction beam width (FAISS efConstruction), count")
    exclude_recent_s: float = Field(10.0, ge=0.0, description="no candidates from the last this many seconds of the trajectory, s")
    normalization_keyframes: int = Field(3, ge=1, description="normalise scores by the best score against this many most recent keyframes, count")
    min_reference_score: float = Field(0.01, ge=0.0, description="skip the query when its score against recent keyframes is below this, score")
    min_normalized_score: float = Field(0.15, ge=0.0, description="least BoW score / recent-keyframe score of a candidate, ratio")
    min_common_words: float = Field(0.03, ge=0.0, le=1.0, description="least shared words of a candidate, fraction of the query's words")
    island_keyframes: int = Field(3, ge=0, description="candidates within this many keyframe ids form one island, count")
    temporal_consistency: int = Field(2, ge=1, description="consecutive queries whose islands agree before a candidate is verified, count")
    max_islands: int = Field(3, ge=1, description="best islands followed and verified per query, count")
    max_verifications: int = Field(3, ge=1, description="keyframes of an island verified per query (until one passes), count")
    expand_neighbours: int = Field(2, ge=0, description="after a loop q -> m, the next keyframe whose own candidates close none is verified against m's neighbours (this many each side; 0 = off), count")
    expand_backward: bool = Field(True, description="after a loop q -> m, the keyframe before q, when it closed none, is verified against m's neighbours too, matched by projection from the pose the loop gives it (guided_radius_px)")
    guided_radius_px: float = Field(12.0, gt=0.0, description="backward expansion: a match by projection lies within this of the predicted pixel (x pyramid scale), px")
    guided_max_hamming_bits: int = Field(96, ge=1, le=256, description="backward expansion: largest descriptor distance of a match by projection (its position does most of the matching), bits")
    verify_previous_query: bool = Field(True, description="when an island becomes temporally consistent, also verify the previous query's island for the previous keyframe (else a revisit's first keyframe is never a loop)")
    match_ratio: float = Field(0.85, gt=0.0, le=1.0, description="Lowe ratio of the verification matches, ratio")
    max_hamming_bits: int = Field(64, ge=1, le=256, description="largest descriptor distance of a verification match, bits")
    ransac_reprojection_px: float = Field(4.0, gt=0.0, description="verification PnP RANSAC inlier threshold, px")
    ransac_iterations: int = Field(500, ge=1, description="verification PnP RANSAC iterations, count")
    rigid_ransac_iterations: int = Field(200, ge=1, description="3D-3D RANSAC iterations that seed the verification PnP, count")
    depth_agreement_ratio: float = Field(0.05, gt=0.0, description="matched 3D points of the two keyframes agree when this close, fraction of their depth, ratio")
    min_depth_agreement: float = Field(0.6, ge=0.0, le=1.0, description="least fraction of the loop's inliers (with depth in both) whose 3D points agree, ratio")
    depth_residual: bool = Field(True, description="where the source's depth is registered to colour, a verified loop's (and relocalisation's) pose is refined on the query's own depth too (3D residuals, as odometry.depth_residual) where both keyframes' depth is trusted: from pixels alone it trades rotation for translation on far surfaces (seed-1 house: loop poses 1-13 cm off against one wall 3.2 m away)")
    min_inliers: int = Field(40, ge=6, description="fewest PnP inliers of a verified loop, count")
    min_inlier_fraction: float = Field(0.25, ge=0.0, le=1.0, description="fewest inliers / matches of a verified loop, ratio")
    max_translation_m: float = Field(0.75, gt=0.0, description="reject a loop whose relative pose moves more than this (a revisit is within 0.75 m, as the loop evaluation counts it), m")
    max_rotation_deg: float = Field(45.0, gt=0.0, description="reject a loop whose relative pose turns more than this (a revisit is within 45 deg, as the loop evaluation counts it), deg")
    wide_rotation_deg: float = Field(35.0, gt=0.0, description="a loop turning more than this must show an accurate pose (ORB is not affine invariant; such poses can err by 3-6 deg): wide_depth_agreement_ratio, deg")
    wide_depth_agreement_ratio: float = Field(0.015, gt=0.0, description="... its inliers' 3D points must agree this closely (fraction of depth; min_depth_agreement of them), ratio")
    min_sigma_rot_rad: float = Field(0.01, gt=0.0, description="floor of a loop's rotation sigma, rad")
    min_sigma_trans_m: float = Field(0.02, gt=0.0, description="floor of a loop's translation sigma, m")
    sigma_scale: float = Field(9.0, gt=0.0, description="factor on the loop PnP covariance sigmas, ratio")
    full_covariance: bool = Field(True, description="a loop factor keeps its PnP covariance whole (scaled by sigma_scale^2, the floors' squares added on the diagonal): a loop seen against one far wall trades rotation for translation, and independent sigmas would hold it firmly in the direction it cannot tell (seed-1 house: loop poses 2-13 cm off, correlated); false: the diagonal's sigmas, floored")


class CovisibilityConfig(_Section):
    """Extra pose-graph edges from each new keyframe to earlier non-consecutive keyframes it overlaps (frontend.covisibility)."""

    enabled: bool = Field(True, description="add covisibility edges at all")
    window_keyframes: int = Field(4, ge=1, description="earlier keyframes (before the odometry predecessor) tried for each new keyframe, count")
    match_ratio: float = Field(0.85, gt=0.0, le=1.0, description="Lowe ratio of the matches, ratio")
    max_hamming_bits: int = Field(64, ge=1, le=256, description="largest descriptor distance of a match, bits")
    prior_gate_px: float = Field(30.0, gt=0.0, description="drop matches farther than this from the graph's predicted pose, px")
    ransac_reprojection_px: float = Field(3.0, gt=0.0, description="PnP RANSAC inlier threshold, px")
    ransac_iterations: int = Field(100, ge=1, description="PnP RANSAC iterations, count")
    refine_iterations: int = Field(8, ge=0, description="Gauss-Newton refinement iterations, count")
    huber_px: float = Field(2.0, gt=0.0, description="Huber threshold of the refinement, px")
    min_inliers: int = Field(60, ge=6, description="fewest PnP inliers of an edge, count")
    max_correction_m: float = Field(0.08, gt=0.0, description="drop an edge whose pose is farther than this from the graph's, m")
    max_correction_deg: float = Field(4.0, gt=0.0, description="drop an edge whose pose turns more than this from the graph's, deg")
    sigma_scale: float = Field(9.0, gt=0.0, description="factor on the PnP covariance sigmas, ratio")
    min_sigma_rot_rad: float = Field(0.002, gt=0.0, description="floor of an edge's rotation sigma, rad")
    min_sigma_trans_m: float = Field(0.003, gt=0.0, description="floor of an edge's translation sigma, m")


class DenseConfig(_Section):
    """Dense refinement (frontend.dense): Open3D's hybrid photometric + depth RGB-D odometry on
    an image pyramid, from the sparse estimate, for keyframe edges and optionally every frame."""

    enabled: bool = Field(True, description="align each new keyframe densely with its recent predecessors")
    unregistered_depth: bool = Field(False, description="align also where depth is not registered to colour (7-Scenes: the hybrid term then follows the depth camera, 1.10 -> 3.86 cm against the colour SfM reference)")
    neighbours: int = Field(2, ge=1, description="last keyframes kept and aligned with each new keyframe (the odometry predecessor; each older one adds an edge), count")
    refine_frames: bool = Field(True, description="also align every tracked frame with its keyframe (frame_method; the output trajectory's frame poses, not the tracking)")
    scale: float = Field(0.5, gt=0.0, le=1.0, description="image scale of the alignment (0.5: 320x240 from 640x480), ratio")
    iterations_per_level: list[int] = Field([5, 3, 3], min_length=1, description="keyframe alignment: Gauss-Newton iterations per pyramid level, coarsest first (its length: the levels), count")
    frame_iterations_per_level: list[int] = Field([3], min_length=1, description="open3d frame alignment and the convergence check: iterations per pyramid level, coarsest first, count")
    frame_method: Literal["direct", "open3d"] = Field("direct", description="refine_frames' alignment: direct (frontend/direct.py: the keyframe's strongest-gradient pixels, photometric + depth residuals, a few ms) or open3d (every pixel, about 100 ms), -")
    direct_iterations_per_level: list[int] = Field([3, 3], min_length=1, description="direct frame alignment: Gauss-Newton iterations per pyramid level, coarsest first (its length: the levels, each half the next), count")
    direct_points: int = Field(10000, ge=50, description="direct frame alignment: keyframe pixels used per level (strongest intensity gradient, with depth), count")
    direct_intensity_sigma: float = Field(0.02, gt=0.0, description="direct frame alignment: sigma of the photometric residual (grey in [0, 1]), -")
    direct_huber: float = Field(2.0, gt=0.0, description="direct frame alignment: Huber kernel width, sigmas")
    max_depth_spread_m: float = Field(0.05, gt=0.0, description="a downsampled depth pixel is dropped when its source pixels' depths spread (std) more than this (a depth edge), m")
    depth_diff_max_m: float = Field(0.03, gt=0.0, description="largest depth difference of a correspondence, m")
    min_depth_m: float = Field(0.3, ge=0.0, description="depth below this is ignored, m")
    max_depth_m: float = Field(4.0, gt=0.0, description="depth beyond this is ignored, m")
    min_correspondence_fraction: float = Field(0.2, ge=0.0, le=1.0, description="refuse an alignment with fewer pixels in correspondence, fraction of the image")
    max_correction_m: float = Field(0.08, gt=0.0, description="refuse an alignment moving the sparse estimate farther than this, m")
    max_correction_deg: float = Field(3.0, gt=0.0, description="refuse an alignment turning the sparse estimate more than this, deg")
    correction_sigmas: float = Field(2.0, ge=0.0, description="an alignment started from a sparse estimate with sigmas (a keyframe's odometry edge, a tracked frame: the PnP covariance x odometry.sigma_scale) is believed when its correction lies within this many of them (Mahalanobis distance over the 6 axes; frontend/alignment_gate.py), instead of max_correction_m / _deg; 0 = the fixed bounds, sigmas")
    correction_sigmas_max_m: float = Field(0.2, gt=0.0, description="... and moves it at most this far, m")
    convergence_check: bool = Field(False, description="run one more pass after each keyframe alignment and refuse it when that still moves it (max_final_step_m/deg); about 130 ms of CPU more per keyframe")
    max_final_step_m: float = Field(0.002, gt=0.0, description="refuse a keyframe alignment that one more pass moves farther than this (not converged), and a direct frame alignment whose last step does, m")
    max_final_step_deg: float = Field(0.05, gt=0.0, description="refuse a keyframe alignment that one more pass turns more than this (not converged), and a direct frame alignment whose last step does, deg")
    point_sigma_m: float = Field(0.01, gt=0.0, description="per-pixel sigma scaling Open3D's information matrix into edge sigmas, m")
    min_sigma_rot_rad: float = Field(0.0005, gt=0.0, description="floor of a dense edge's rotation sigma, rad")
    min_sigma_trans_m: float = Field(0.001, gt=0.0, description="floor of a dense edge's translation sigma, m")
    refine_loops: bool = Field(True, description="also align each verified loop's two keyframes densely, from the loop's PnP pose (every keyframe's scaled grey and depth in mm are kept for it as PNG, about 0.09 MB each at scale 0.5): a believed alignment replaces the loop's relative pose for the graph's gate (PnP covariance kept) and enters as a dense edge once the loop is accepted (seed-1 house with kidnap:30@240: loop poses 0.9-8 cm off by PnP, 0.01-0.13 cm dense; ATE 0.40 -> 0.08 cm)")
    loop_max_correction_m: float = Field(0.15, gt=0.0, description="refuse a loop alignment moving the loop's PnP pose farther than this (PnP loop poses against one far wall err by up to 13 cm), m")
    loop_max_correction_deg: float = Field(3.0, gt=0.0, description="refuse a loop alignment turning the loop's PnP pose more than this, deg")
    loop_sigma_scale: float = Field(2.0, gt=0.0, description="a refined loop's dense edge: factor on the alignment's sigmas (those of a keyframe edge, from Open3D's information matrix and floored), ratio")


class BundleConfig(_Section):
    """The final bundle adjustment: keyframe poses and the world points of ORB tracks across
    keyframes, jointly with the pose graph (frontend.tracks, backend.graph)."""

    enabled: bool = Field(True, description="bundle-adjust keyframes and point tracks once at the end of a run")
    max_keyframes: int = Field(3000, ge=2, description="skip it for a graph of more keyframes (its cost grows with the map: long runs without map reuse), count")
    match_ratio: float = Field(0.85, gt=0.0, le=1.0, description="Lowe ratio of the matches between keyframes, ratio")
    max_hamming_bits: int = Field(64, ge=1, le=256, description="largest descriptor distance of a match, bits")
    gate_px: float = Field(1.0, gt=0.0, description="a match agrees with the graph when its 3D point reprojects this close (x pyramid scale), px")
    min_observations: int = Field(2, ge=2, description="fewest keyframes seeing a track, count")
    pixel_sigma_px: float = Field(1.0, gt=0.0, description="keypoint sigma at the finest pyramid level (x scale), px")
    huber_px: float = Field(2.0, gt=0.0, description="Huber threshold of the reprojection factors, sigmas")
    unregistered_depth_sigma_scale: float = Field(3.0, ge=1.0, description="depth sigmas times this where depth is not registered to colour (7-Scenes: depth read at the colour pixel is off at edges), ratio")
    max_iterations: int = Field(30, ge=1, description="Levenberg-Marquardt iterations of each pass, count")
    outlier_probability: float = Field(0.95, gt=0.0, lt=1.0, description="after a pass, observations over this chi-square quantile (2 or 3 dof) are dropped, probability")
    outlier_passes: int = Field(0, ge=0, description="passes followed by outlier removal before the last one (the 1 px gate leaves almost none: 1 of 20,579 on 7-Scenes), count")


class TrainingConfig(_Section):
    """`slam train-detector` (semantics/ssd_train.py, semantics/frcnn_train.py): network input, depth encodings, optimiser, augmentation; `ssd_*` and `frcnn_*` keys belong to that architecture only."""

    encoding_max_depth_m: float = Field(
        8.0, gt=0, description="depth encodings map [0, this] onto the colour scale, m"
    )
    overlay_grey_min: float = Field(
        0.6, gt=0, description="RGB-overlaid depth: grey image shifted into [min, max], lower end, -"
    )
    overlay_grey_max: float = Field(
        1.4, gt=0, description="RGB-overlaid depth: upper end of the grey interval, -"
    )
    ssd_input_width_px: int = Field(160, ge=32, description="network input width (stored in the weights), px")
    ssd_input_height_px: int = Field(120, ge=32, description="network input height (stored in the weights), px")
    epochs: int = Field(30, ge=1, description="passes over the training frames, epochs")
    ssd_batch_size: int = Field(16, ge=1, description="frames per iteration, frames")
    ssd_lr: float = Field(0.01, gt=0, description="AdamW peak learning rate (cosine decay to 1 %), 1/iteration")
    weight_decay: float = Field(0.0001, ge=0, description="AdamW weight decay, -")
    warmup_iterations: int = Field(100, ge=0, description="linear learning-rate warm-up, iterations")
    seed: int = Field(0, ge=0, description="seed of initialisation, order and augmentation, -")
    threads: int = Field(2, ge=1, description="torch.set_num_threads, threads")
    max_minutes: float = Field(0.0, ge=0, description="stop (and save) after this wall time, 0 = no limit (then not reproducible), min")
    ssd_match_iou: float = Field(0.5, gt=0, le=1, description="default boxes with IoU above this with a ground-truth box are positives, -")
    ssd_neg_pos_ratio: float = Field(3.0, gt=0, description="hard negatives per positive in the class loss, ratio")
    min_box_px: float = Field(6.0, ge=0, description="ground-truth boxes narrower or lower than this at the input size are ignored, px")
    aug_crop_prob: float = Field(0.5, ge=0, le=1, description="probability of a random crop (zoom in), probability")
    aug_crop_min_scale: float = Field(0.5, gt=0, le=1, description="smallest crop side, fraction of the image side")
    aug_flip_prob: float = Field(0.5, ge=0, le=1, description="probability of a horizontal flip, probability")
    aug_brightness: float = Field(0.25, ge=0, lt=1, description="colour gain drawn in [1 - this, 1 + this], fraction")
    aug_contrast: float = Field(0.25, ge=0, lt=1, description="contrast factor drawn in [1 - this, 1 + this], fraction")
    aug_saturation: float = Field(0.25, ge=0, lt=1, description="saturation factor drawn in [1 - this, 1 + this], fraction")
    labels_stamp_tolerance_s: float = Field(0.02, gt=0, description="labelled folders: a frame gets the boxes.json entry of the nearest stamp within this, s")
    frcnn_input_width_px: int = Field(160, ge=32, description="frcnn: network input width (stored in the weights), px")
    frcnn_input_height_px: int = Field(120, ge=32, description="frcnn: network input height (stored in the weights), px")
    frcnn_batch_size: int = Field(8, ge=1, description="frcnn: frames per iteration, frames")
    frcnn_lr: float = Field(0.01, gt=0, description="frcnn: AdamW peak learning rate (cosine decay to 1 %), 1/iteration")


class SynthConfig(_Section):
    """The synthetic world generator (`slam synth`, `slam demo`): house, camera path, renderer,
    Kinect-like depth model and the ground truth it derives."""

    seed: int = Field(0, ge=0, description="random seed of house, textures, path and noise, -")
    session: int = Field(1, ge=1, le=1000, description="session of the same house (same objects, textures and world frame): 1 = the original walk; K >= 2 another camera path, lighting and sensor noise drawn from (seed, K), -")
    moved: int = Field(0, ge=0, le=50, description="movable objects (chair, box, garbage bin, lamp, pillow) put on another free floor spot of their room in this session, listed in session.json, count")
    removed: int = Field(0, ge=0, le=50, description="movable objects taken out of the house in this session, listed in session.json, count")
    frames: int = Field(360, ge=1, description="frames to render, count")
    rooms: int = Field(2, ge=1, le=6, description="rooms in a row, joined by corridors, count")
    width_px: int = Field(640, ge=16, description="image width, px")
    height_px: int = Field(480, ge=16, description="image height, px")
    fx_px: float = Field(525.0, gt=0, description="focal length x (principal point at the image centre), px")
    fy_px: float = Field(525.0, gt=0, description="focal length y, px")
    fps_hz: float = Field(15.0, gt=0, description="frame rate, Hz")
    start_stamp_s: float = Field(100.0, ge=0, description="stamp of the first frame, s")
    speed_m_s: float = Field(0.35, gt=0, le=2.0, description="walking speed along the path, m/s")
    camera_height_m: float = Field(1.3, gt=0, description="mean camera height above the floor, m")
    height_amplitude_m: float = Field(0.06, ge=0, description="slow up/down motion of the camera, m")
    pitch_deg: float = Field(-10.0, ge=-45, le=45, description="mean pitch (negative looks down), deg")
    pitch_amplitude_deg: float = Field(3.0, ge=0, description="pitch oscillation amplitude, deg")
    roll_amplitude_deg: float = Field(2.0, ge=0, description="roll oscillation amplitude, deg")
    path_lobe_radius_m: float = Field(0.65, gt=0, description="radius of the two touching loops walked in each room, m")
    path_clearance_m: float = Field(0.35, ge=0, description="furniture keeps this distance from the walked loops, m")
    look_outward_deg: float = Field(35.0, ge=0, le=90, description="largest turn of the view from the walking direction towards the walls, deg")
    bare_wall_s: float = Field(0.0, ge=0, description="look straight at a bare wall for this long in the first loop (0 = never), s")
    identical_rooms: bool = Field(False, description="furnish every room like the first: same size, furniture, layout, textures and posters (perceptual aliasing)")
    path_smoothing_m: float = Field(0.1, gt=0, description="Gaussian smoothing of the path's corners (sigma along the path), m")
    room_width_min_m: float = Field(5.2, gt=2.0, description="room size along the row of rooms, lower bound, m")
    room_width_max_m: float = Field(6.2, gt=2.0, description="room size along the row of rooms, upper bound, m")
    room_depth_min_m: float = Field(6.4, gt=2.0, description="room size across the row, lower bound, m")
    room_depth_max_m: float = Field(7.0, gt=2.0, description="room size across the row, upper bound, m")
    room_height_m: float = Field(2.6, gt=2.1, description="ceiling height, m")
    corridor_length_m: float = Field(2.0, gt=0, description="corridor between two rooms, m")
    corridor_width_m: float = Field(1.1, gt=0.6, description="corridor (and door opening) width, m")
    texture_size_px: int = Field(256, ge=32, le=2048, description="side of every procedural texture, texels")
    ambient: float = Field(0.5, ge=0, description="ambient light, fraction of albedo")
    key_light: float = Field(0.45, ge=0, description="Lambert weight of the moving key light, fraction of albedo")
    fill_light: float = Field(0.15, ge=0, description="Lambert weight of the opposite fill light, fraction of albedo")
    light_gain_amplitude: float = Field(0.15, ge=0, lt=1, description="light intensity varies by +- this over the sequence, fraction")
    light_period_s: float = Field(12.0, gt=0, description="period of the light intensity variation, s")
    light_azimuth_rate_deg_s: float = Field(4.0, description="the key light's direction turns at this rate, deg/s")
    colour_noise_std: float = Field(1.0, ge=0, description="Gaussian sensor noise on colour, grey levels (0-255)")
    depth_min_range_m: float = Field(0.4, ge=0, description="no depth closer than this, m")
    depth_max_range_m: float = Field(4.5, gt=0, description="no depth beyond this, m")
    depth_noise_base_m: float = Field(0.001, ge=0, description="depth noise sigma = base + quadratic * z^2: base, m")
    depth_noise_quadratic_per_m: float = Field(0.0012, ge=0, description="depth noise sigma = base + quadratic * z^2: quadratic, 1/m")
    depth_baseline_m: float = Field(0.075, gt=0, description="projector-camera baseline of the disparity quantisation, m")
    depth_subpixel: int = Field(8, ge=0, description="disparity quantised to 1/N px (0 = no quantisation), 1/px")
    depth_max_incidence_deg: float = Field(78.0, gt=0, le=90, description="no depth where the ray meets the surface more obliquely than this, deg")
    depth_edge_jump_ratio: float = Field(0.05, gt=0, description="neighbours differing by more than this fraction of depth form an edge, ratio")
    depth_edge_dropout_prob: float = Field(0.7, ge=0, le=1, description="probability that an edge pixel has no depth, probability")
    depth_random_dropout_prob: float = Field(0.002, ge=0, le=1, description="probability that any pixel has no depth, probability")
    visibility_stride_px: int = Field(4, ge=1, description="visible fraction of objects computed on every N-th pixel, px")
    min_box_pixels: int = Field(30, ge=1, description="objects covering fewer pixels get no 2D box, px")
    revisit_min_gap_s: float = Field(4.0, gt=0, description="revisit pairs are at least this far apart in time, s")
    revisit_min_overlap: float = Field(0.5, gt=0, le=1, description="revisit pairs share at least this fraction of their views (both ways), fraction")
    revisit_max_distance_m: float = Field(1.5, gt=0, description="revisit candidates: camera centres at most this far apart, m")
    revisit_max_angle_deg: float = Field(60.0, gt=0, le=180, description="revisit candidates: viewing directions at most this far apart, deg")
    revisit_depth_tolerance_m: float = Field(0.05, gt=0, description="a reprojected point counts as shared within this depth difference, m")
    revisit_stride_px: int = Field(8, ge=1, description="overlap computed on every N-th pixel, px")


class ReportConfig(_Section):
    """The run report (slam/report_html.py: `report.html`) and `slam view` (slam/view.py)."""

    dpi: int = Field(100, ge=30, le=600, description="resolution of the report's plots, dots per inch")
    max_thumbnails: int = Field(12, ge=0, description="keyframe thumbnails shown in the report's strip, count")
    thumbnail_width_px: int = Field(200, ge=16, description="width of a keyframe thumbnail, px")
    max_map_points: int = Field(200000, ge=100, description="semantic map points drawn (evenly subsampled beyond this), count")
    view_width_px: int = Field(1200, ge=100, description="width of the `slam view` image, px")
    view_height_px: int = Field(900, ge=100, description="height of the `slam view` image, px")


class BatchConfig(_Section):
    """`slam batch` (slam/batch/): many sequences as Ray tasks, one run each."""

    cpus_per_run: float = Field(1.0, gt=0, description="Ray CPUs each run reserves (`--cpus-per-run`): a node of C CPUs runs at most C / this at once, which bounds the memory, CPUs")
    max_retries: int = Field(3, ge=0, description="a run whose worker process dies is started again this many times (Ray max_retries), count")
    stop_wait_s: float = Field(600.0, ge=0, description="after Ctrl-C, how long the running runs may take to write their partial outputs before the summary is written without them, s")
    reuse_workers: bool = Field(True, description="a Ray worker process runs one sequence after another (the imports paid once per worker; each run's peak memory is its own: the process's peak is reset at its start); false: a fresh process per sequence")
    worker_niceness: int = Field(0, ge=-20, le=19, description="niceness of the worker processes of the local Ray instance `slam batch` starts (Ray's own default, 15, lets any other process on the machine take the CPU first, which slows a batch run against a `slam run` beside it); a cluster joined with --address keeps its own (`RAY_worker_niceness` at `ray start`), nice value")


class BenchmarksConfig(_Section):
    """The baselines of benchmarks/baselines.py: Open3D RGB-D odometry chained frame to frame and
    KISS-ICP on the depth clouds, tuned for indoor range."""

    open3d_min_depth_m: float = Field(0.3, ge=0.0, description="Open3D odometry: depth below this is ignored, m")
    open3d_max_depth_m: float = Field(4.0, gt=0.0, description="Open3D odometry: depth beyond this is ignored (and truncated), m")
    open3d_depth_diff_max_m: float = Field(0.03, gt=0.0, description="Open3D odometry: largest depth difference of a correspondence (Open3D default; 0.07 drifts twice as much on 7-Scenes), m")
    kiss_min_range_m: float = Field(0.3, ge=0.0, description="KISS-ICP data.min_range, m")
    kiss_max_range_m: float = Field(4.5, gt=0.0, description="KISS-ICP data.max_range (its default is 100 m for LiDAR), m")
    kiss_voxel_size_m: float = Field(0.04, gt=0.0, description="KISS-ICP mapping.voxel_size, m")
    kiss_stride_px: int = Field(4, ge=1, description="depth image subsampling for the KISS-ICP cloud, px")


class RerunConfig(_Section):
    """The rerun recording of `--rerun FILE.rrd` (slam/rerun_log.py)."""

    timeline: str = Field("time", description="name of the one timeline, seconds since the first frame (s)")
    image_every_n_frames: int = Field(1, ge=1, description="colour, depth and boxes logged every N-th frame, frames")
    jpeg_quality: int = Field(85, ge=1, le=100, description="colour images are logged as JPEG of this quality, percent")
    trajectory_every_n_frames: int = Field(10, ge=1, description="the camera path line is re-logged every N-th frame, frames")
    map_every_n_keyframes: int = Field(
        10, ge=1, description="the live semantic map is logged every N-th labelled keyframe (and after every loop that moved it; the final map at the end), keyframes"
    )


class SemanticStageConfig(_Section):
    """The semantics stage the pipeline calls (slam/semantic_stage.py): when the detector runs,
    the box tracker's image size, the landmarks' world up axis, keyframe thumbnails."""

    detect_on_keyframes: bool = Field(
        True, description="also run the detector on every frame that becomes a keyframe (besides every semantics.detection.every_n_frames), -"
    )
    track_image_scale: float = Field(
        1.0, gt=0, le=1, description="box tracking runs on the grey image resized by this factor (boxes scaled back), -"
    )
    stale_box_inside_fraction: float = Field(
        0.5, gt=0, le=1, description="on a keyframe, a tracked box the detector did not confirm that overlaps a confirmed box of its class by at least this fraction of the smaller box's area is a drifted copy of it and is left out of labels and objects, ratio"
    )
    up_axis_from_first_keyframe: bool = Field(
        True, description="landmarks' up axis: the first keyframe camera's -y snapped to the nearest world axis (a run's world is its first camera's frame); false: landmarks.up_axis, -"
    )
    thumbnail_every_n_keyframes: int = Field(
        5, ge=1, description="keep a thumbnail with tracked boxes of every N-th keyframe for the report, keyframes"
    )
    max_thumbnails: int = Field(
        48, ge=0, description="thumbnails kept at most (beyond this every other one is dropped and N doubled), count"
    )


class InputChecksConfig(_Section):
    """Per-frame input checks (slam/input_checks.py): stamps, black/saturated/noisy/blurred colour,
    missing depth; measured on a subsample, compared with fixed thresholds and running medians."""

    enabled: bool = Field(True, description="check every frame (false: no frame is skipped or reported), -")
    stride_px: int = Field(4, ge=1, le=32, description="measure every N-th pixel of every N-th row and column, px")
    history_frames: int = Field(15, ge=3, description="running medians over this many recent healthy frames, frames")
    min_history_frames: int = Field(5, ge=1, description="relative checks (stamp_gap, depth_holes, relative blur) wait for this many healthy frames, frames")
    stamp_tolerance_s: float = Field(1e-4, ge=0, description="stamps this close to the previous frame's are duplicates (frame skipped), s")
    gap_factor: float = Field(1.8, gt=1, description="stamp_gap: time since the previous frame over this x the median frame interval, ratio")
    black_max_grey: float = Field(8.0, ge=0, le=255, description="black: colour mean grey below this, grey levels")
    saturated_min_grey: float = Field(250.0, ge=0, le=255, description="saturated: a pixel's grey at or above this is saturated, grey levels")
    saturated_fraction: float = Field(0.8, gt=0, le=1, description="saturated: more than this fraction of pixels saturated, fraction")
    no_depth_max_fraction: float = Field(0.01, ge=0, le=1, description="no_depth: valid depth on fewer than this fraction of pixels, fraction")
    depth_holes_ratio: float = Field(0.8, gt=0, lt=1, description="depth_holes: valid depth fraction under this x the running median, ratio")
    noise_max_fraction: float = Field(0.005, gt=0, le=1, description="noise: more than this fraction of pixels isolated pure black or white, fraction")
    noise_neighbour_grey: float = Field(60.0, ge=0, le=255, description="noise: an isolated pixel differs from its right and lower neighbours by more than this, grey levels")
    blur_ratio: float = Field(0.45, gt=0, lt=1, description="blur: mean 1-px grey difference along rows or along columns under this x its running median, ratio")
    relearn_after_frames: int = Field(150, ge=0, description="a running median that has flagged this many frames in a row starts again from the current frames (a lasting scene change; 0 = never), frames")
    desync_max_lag_frames: int = Field(5, ge=1, le=15, description="desync: lags tried between depth and colour, -N..N, frames")
    desync_depth_step_m: float = Field(0.1, gt=0, description="desync: a depth edge is a jump over this between neighbouring subsampled pixels, both with depth, m")
    desync_depth_step_fraction: float = Field(0.05, ge=0, description="desync: a depth edge also jumps over this fraction of the nearer depth, fraction")
    desync_min_edge_px: int = Field(20, ge=1, description="desync: a frame with fewer depth-edge subsampled pixels is not scored, px")
    desync_min_spread: float = Field(1.3, ge=1, description="desync: frames whose best lag scores under this x their worst are uninformative (camera barely moving), ratio")
    desync_lag_ratio: float = Field(1.5, gt=1, description="desync: a frame votes for its best non-zero lag when that lag scores at least this x lag 0, ratio")
    desync_min_peak: float = Field(1.6, gt=1, description="desync: only judged while the median over recent frames of best lag score / median lag score is at least this (depth registered to colour), ratio")
    desync_window_frames: int = Field(15, ge=3, description="desync: a frame is flagged when the median vote of this many recent informative frames is its lag (within 1), frames")
    desync_registration_frames: int = Field(60, ge=3, description="desync: the registration median (desync_min_peak) is over this many recent informative frames, frames")
    desync_geometry: bool = Field(True, description="desync: a frame whose lag is carried over frames without depth-edge evidence of their own keeps its own depth when the motion prior says it repeats the last tracked frame's depth better (slam/pipeline/resync.py)")
    desync_geometry_margin: float = Field(0.1, ge=0.0, le=1.0, description="desync_geometry: ... by at least this much more of the last frame's depth pixels than the lagged depth, fraction")
    desync_doubt_unseen: bool = Field(True, description="desync: when a delay's start or end is first seen after frames without depth-edge evidence, the keyframes made since (it may have happened among them, unseen) lose their dense edges and are marked doubted; where the depth stream's jump places the change, those before it keep theirs and those after are given the depth the new lag names and aligned again (slam/pipeline/doubt.py; seed-1 house desync:2@180-240: ATE 3.50 -> 0.11 cm)")
    desync_unseen_change_frames: int = Field(4, ge=1, description="desync_doubt_unseen: a delay's start or end is looked for over this many informative frames after frames without evidence (its first vote, or the episode's end at the second lag-0 best in a row, can take a few); their records are dropped after twice as many, frames")
    desync_onset_drop: float = Field(0.03, gt=0.0, lt=1.0, description="desync_doubt_unseen: the depth stream jumped (a delay began or ended) on the frame whose depth agrees with the last frame's this far under the median over the stretch (seed-1 house desync:2@180-240: 0.930 against 0.993-0.998), fraction")
    desync_stash_keyframes: int = Field(16, ge=1, description="desync_doubt_unseen: keyframes of frames without evidence whose colour and candidate depths are kept for re-pairing (the newest; about 2 MB each at the dense scale), keyframes")
    desync_resync: bool = Field(True, description="desync: a frame whose own lag (slam/input_checks.py) puts its depth l > 0 frames ahead of its colour takes the depth delivered l frames earlier, trusted then (slam/pipeline/resync.py)")


class SlamConfig(_Section):
    """What a run uses (`slam run`, `slam localize`, `slam batch`, the report of a run): the
    configuration every run writes as its config.yaml."""

    source: SourceConfig = SourceConfig()
    camera: CameraConfig | None = Field(None, description="fallback intrinsics")
    depth_noise: DepthNoiseConfig = DepthNoiseConfig()
    features: FeaturesConfig = FeaturesConfig()
    odometry: OdometryConfig = OdometryConfig()
    keyframes: KeyframesConfig = KeyframesConfig()
    loops: LoopsConfig = LoopsConfig()
    relocalisation: RelocalisationConfig = RelocalisationConfig()
    localize: LocalizeConfig = LocalizeConfig()
    covisibility: CovisibilityConfig = CovisibilityConfig()
    dense: DenseConfig = DenseConfig()
    bundle: BundleConfig = BundleConfig()
    backend: BackendConfig = BackendConfig()
    semantics: SemanticsConfig = SemanticsConfig()
    landmarks: LandmarksConfig = LandmarksConfig()
    semantic_stage: SemanticStageConfig = SemanticStageConfig()
    report: ReportConfig = ReportConfig()
    batch: BatchConfig = BatchConfig()
    rerun: RerunConfig = RerunConfig()
    input_checks: InputChecksConfig = InputChecksConfig()


class ToolsConfig(_Section):
    """What the tools beside a run use: the synthetic world generator (`slam synth`, `slam
    perturb`, `slam demo`), the evaluation (`slam eval`, the scores in a run's report), detector
    training (`slam train-detector`) and the benchmarks' baselines. A run never reads it."""

    synth: SynthConfig = SynthConfig()
    evaluation: EvaluationConfig = EvaluationConfig()
    training: TrainingConfig = TrainingConfig()
    benchmarks: BenchmarksConfig = BenchmarksConfig()


class _FileConfig(SlamConfig, ToolsConfig):
    """Every section a configuration file may hold: those of a run and those of the tools."""


def _read_yaml(path: Path) -> dict[str, Any]:
    if not path.exists():
        raise InputError(path, "configuration file does not exist")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise InputError(path, f"not valid YAML{where}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot be read ({exc.__class__.__name__})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise InputError(path, "a configuration file must be a mapping of sections")
    return data


def _merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _apply_override(data: dict[str, Any], override: str) -> dict[str, Any]:
    if "=" not in override:
        raise InputError("--set", f"'{override}' is not of the form section.key=value")
    dotted, raw = override.split("=", 1)
    keys = [k for k in dotted.strip().split(".") if k]
    if not keys:
        raise InputError("--set", f"'{override}' names no key")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError:
        value = raw
    update: dict[str, Any] = {keys[-1]: value}
    for key in reversed(keys[:-1]):
        update = {key: update}
    return _merge(data, update)


# keys renamed when the semantics section was split (2026-12): old dotted key -> new, for the error message
_RENAMED_KEYS = {
    "semantics.score_threshold": "semantics.detection.score_threshold",
    "semantics.nms_iou": "semantics.detection.nms_iou",
    "semantics.detect_every_n_frames": "semantics.detection.every_n_frames",
    "semantics.file_stamp_tolerance_s": "semantics.detection.file_stamp_tolerance_s",
    "semantics.onnx_input_size_px": "semantics.onnx.input_size_px",
    "semantics.onnx_pad_value": "semantics.onnx.pad_value",
    "semantics.track_match_iou": "semantics.tracking.match_iou",
    "semantics.track_window_frames": "semantics.tracking.window_frames",
    "semantics.track_min_score": "semantics.tracking.min_score",
    "semantics.track_grid_points": "semantics.tracking.grid_points",
    "semantics.track_lk_window_px": "semantics.tracking.lk_window_px",
    "semantics.track_lk_levels": "semantics.tracking.lk_levels",
    "semantics.track_fb_error_max_px": "semantics.tracking.fb_error_max_px",
    "semantics.track_lk_error_max": "semantics.tracking.lk_error_max",
    "semantics.track_max_residual_px": "semantics.tracking.max_residual_px",
    "semantics.track_min_points": "semantics.tracking.min_points",
    "semantics.track_min_box_px": "semantics.tracking.min_box_px",
    "semantics.label_max_distance_m": "semantics.labels.max_distance_m",
    "semantics.label_voxel_size_m": "semantics.labels.voxel_size_m",
    "semantics.label_pixel_stride": "semantics.labels.pixel_stride",
    "semantics.label_background_boost": "semantics.labels.background_boost",
    "semantics.label_max_box_score": "semantics.labels.max_box_score",
    "semantics.label_reanchor_tolerance_m": "semantics.labels.reanchor_tolerance_m",
    "semantics.ssd_threads": "semantics.network.threads",
    "semantics.ssd_top_k": "semantics.network.ssd_top_k",
    "semantics.ssd_max_detections": "semantics.network.max_detections",
    "semantics.frcnn_proposals": "semantics.network.frcnn_proposals",
    "semantics.ssd_fusion": "semantics.fusion.level",
    "semantics.ssd_decision_weight": "semantics.fusion.decision_weight",
    "semantics.ssd_decision_class_weights": "semantics.fusion.decision_class_weights",
    "semantics.eval_iou_threshold": "evaluation.detection_iou_threshold",
    "semantics.eval_ap_method": "evaluation.detection_ap_method",
    "semantics.encoding_max_depth_m": "training.encoding_max_depth_m",
    "semantics.overlay_grey_min": "training.overlay_grey_min",
    "semantics.overlay_grey_max": "training.overlay_grey_max",
    "semantics.ssd_input_width_px": "training.ssd_input_width_px",
    "semantics.ssd_input_height_px": "training.ssd_input_height_px",
    "semantics.ssd_train_epochs": "training.epochs",
    "semantics.ssd_train_batch_size": "training.ssd_batch_size", "semantics.ssd_train_lr": "training.ssd_lr",
    "semantics.ssd_train_weight_decay": "training.weight_decay",
    "semantics.ssd_train_warmup_iterations": "training.warmup_iterations",
    "semantics.ssd_train_seed": "training.seed", "semantics.ssd_train_threads": "training.threads",
    "semantics.ssd_train_max_minutes": "training.max_minutes",
    "semantics.ssd_match_iou": "training.ssd_match_iou",
    "semantics.ssd_neg_pos_ratio": "training.ssd_neg_pos_ratio",
    "semantics.ssd_min_box_px": "training.min_box_px",
    "semantics.ssd_aug_crop_prob": "training.aug_crop_prob",
    "semantics.ssd_aug_crop_min_scale": "training.aug_crop_min_scale",
    "semantics.ssd_aug_flip_prob": "training.aug_flip_prob",
    "semantics.ssd_aug_brightness": "training.aug_brightness",
    "semantics.ssd_aug_contrast": "training.aug_contrast",
    "semantics.ssd_aug_saturation": "training.aug_saturation",
    "semantics.ssd_labels_stamp_tolerance_s": "training.labels_stamp_tolerance_s",
    "semantics.frcnn_input_width_px": "training.frcnn_input_width_px",
    "semantics.frcnn_input_height_px": "training.frcnn_input_height_px",
    "semantics.frcnn_train_batch_size": "training.frcnn_batch_size",
    "semantics.frcnn_train_lr": "training.frcnn_lr",
}


def _validate(data: dict[str, Any], origin: str) -> _FileConfig:
    try:
        return _FileConfig.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(p) for p in err["loc"]) or "(top level)"
        if err["type"] == "extra_forbidden":
            problem = f"unknown key '{key}'" + (f" (now '{_RENAMED_KEYS[key]}')" if key in _RENAMED_KEYS else "")
        else:
            problem = f"key '{key}': {err['msg']} (got {err.get('input')!r})"
        more = len(exc.errors()) - 1
        if more:
            problem += f" (+{more} more)"
        raise InputError(origin, problem) from None


def named_config_file(name: str | Path) -> Path | None:
    """The file in config/ that a name means: `config/NAME`, else `config/NAME.yaml` (7scenes.yaml,
    thesis-mapping); None when neither is a file."""
    for candidate in (CONFIG_DIR / name, CONFIG_DIR / f"{name}.yaml"):
        if candidate.is_file():
            return candidate
    return None


def config_file(name: str | Path) -> Path:
    """A `--config` argument as a file: the path itself when it exists, else the file in config/
    it names (`named_config_file`), else the path (whose reading then fails naming it)."""
    path = Path(name)
    if path.exists() or path.is_absolute():
        return path
    return named_config_file(path) or path


def base_config_files() -> list[Path]:
    """The files named by the environment variable SLAM_CONFIG (separated by the OS path
    separator), read before every command's own --config files: a machine's or a test
    session's settings."""
    raw = os.environ.get(ENV_CONFIG, "")
    return [Path(p) for p in raw.split(os.pathsep) if p.strip()]


def _load(files: Iterable[str | Path], overrides: Iterable[str]) -> _FileConfig:
    """The defaults (the models'), then $SLAM_CONFIG's files, then each file in order, then each
    `section.key=value` override, every step checked (the error names the file or override)."""
    data: dict[str, Any] = {}
    origin = "defaults"
    for f in [*base_config_files(), *files]:
        path = config_file(f)
        data = _merge(data, _read_yaml(path))
        origin = str(path)
        _validate(data, origin)
    for ov in overrides:
        data = _apply_override(data, ov)
        _validate(data, f"--set {ov}")
    return _validate(data, origin)


def _part(full: _FileConfig, model: type[_Section]):
    return model.model_validate({name: getattr(full, name) for name in model.model_fields})


def load_config(files: Iterable[str | Path] = (), overrides: Iterable[str] = ()) -> SlamConfig:
    """A run's configuration: the defaults, $SLAM_CONFIG, the files in order, the overrides. The
    files and overrides may also set tool sections (`load_tools_config` reads those)."""
    return _part(_load(files, list(overrides)), SlamConfig)


def load_tools_config(files: Iterable[str | Path] = (), overrides: Iterable[str] = ()) -> ToolsConfig:
    """The tools' configuration (synth, evaluation, training, benchmarks) from the same files
    and overrides as `load_config`."""
    return _part(_load(files, list(overrides)), ToolsConfig)


def load_configs(files: Iterable[str | Path] = (), overrides: Iterable[str] = ()) -> tuple[SlamConfig, ToolsConfig]:
    """Both, from one reading: for the commands that run SLAM and score or generate around it."""
    full = _load(files, list(overrides))
    return _part(full, SlamConfig), _part(full, ToolsConfig)


def sensor_config(name: str) -> SlamConfig:
    """The defaults merged with `config/<name>.yaml` (used by sources for dataset intrinsics)."""
    return load_config([CONFIG_DIR / f"{name}.yaml"])


def dump_config(config: SlamConfig | ToolsConfig) -> str:
    """The configuration actually used, as YAML (a run writes its SlamConfig as `config.yaml`)."""
    return yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False)


def _fields(model: type[BaseModel], defaults: dict[str, Any] | None = None, prefix: str = "") -> list[tuple[str, Any, str, bool]]:
    """(dotted key, default as JSON (None for a section), description, is a section) of every
    key and section of `model`, depth first."""
    defaults = model().model_dump(mode="json") if defaults is None else defaults
    rows: list[tuple[str, Any, str, bool]] = []
    for name, field in model.model_fields.items():
        key = f"{prefix}{name}"
        ann = field.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            rows.append((key, None, ann.__doc__ or "", True))
            rows.extend(_fields(ann, defaults[name], key + "."))
        else:
            rows.append((key, defaults[name], field.description or "", False))
    return rows


def reference_table(model: type[BaseModel] = _FileConfig) -> list[tuple[str, str, str]]:
    """(key, default, description) for every key, for documentation that cannot drift."""
    return [(key, repr(value), desc) for key, value, desc, is_section in _fields(model) if not is_section]


def reference_markdown() -> str:
    """The configuration reference as markdown tables, a run's keys then the tools': the README
    embeds exactly this text between its `config-reference` markers, and a test checks that it
    has not drifted."""
    lines = []
    for title, model in (("A run's configuration (`SlamConfig`)", SlamConfig), ("The tools' configuration (`ToolsConfig`)", ToolsConfig)):
        lines += ["", f"{title}:", "", "| key | default | meaning, unit |", "|---|---|---|"]
        for key, default, desc in reference_table(model):
            lines.append(f"| `{key}` | `{default}` | {desc.replace('|', '/')} |")
    return "\n".join(lines[1:]) + "\n"


def _yaml_value(value: Any) -> str:
    return yaml.safe_dump(value, default_flow_style=True, width=10**6).strip().removesuffix("...").strip()


def defaults_yaml() -> str:
    """Every key with its default and its description, as the commented YAML of
    config/default.yaml: generated from the models, which are the one source of the defaults
    (tests/test_config.py checks the file against this text)."""
    out = ["# The defaults of every configuration key, with units: GENERATED from the models in",
           "# slam/config.py (`slam config-defaults > config/default.yaml`); edit those, not this file.",
           "# A file given with --config (or in $SLAM_CONFIG) overrides any subset of these keys."]
    for title, model in (("A run's configuration", SlamConfig), ("The tools' configuration", ToolsConfig)):
        out += ["", f"# ==== {title} ({model.__name__}) ===="]
        for key, value, desc, is_section in _fields(model):
            depth = key.count(".")
            pad, name = "  " * depth, key.rsplit(".", 1)[-1]
            if is_section:
                blank = [""] if depth == 0 else []
                out += blank + [f"{pad}# {line.strip()}" for line in desc.strip().splitlines()] + [f"{pad}{name}:"]
                continue
            if depth == 0 and value is None:
                out += ["", f"{name}: null  # {desc}"]
                continue
            out.append(f"{pad}{name}: {_yaml_value(value)}  # {desc}")
    return "\n".join(out) + "\n"
