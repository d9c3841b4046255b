"""The semantics stage of a run: detection, box tracking, keyframe labelling, object landmarks and their export.

`SemanticStage` is what `slam.pipeline.run_pipeline` calls, at four points. It reads and
changes the run's map (slam/pipeline/map.py `Map`, given with `attach_map`): the keyframes'
poses in its pose graph, the semantic observations and the landmarks it adds there.

* `on_frame(frame, keyframe_frames)` on every frame, after odometry: the detector runs on the
  frames that became keyframes (`semantic_stage.detect_on_keyframes`) and whenever
  `semantics.detection.every_n_frames` frames passed since its last run; median-flow tracking
  (semantics/tracking.py) carries the boxes on every frame, on the grey image resized by
  `semantic_stage.track_image_scale`. The last two frames (depth and tracked boxes) are kept,
  because odometry may promote the previous frame to a keyframe.
* `on_keyframe(kf_id, frame_index)` after the keyframe is in the map: the
  tracked boxes of its frame, less the drifted copies of boxes the detector confirmed there
  (semantics/tracking.py `without_stale_copies`, `semantic_stage.stale_box_inside_fraction`),
  label the keyframe's depth (semantics/labels.py: a keyframe-local observation, kept in the
  map by keyframe id), which joins the live semantic map (semantics/live_map.py) at the keyframe's
  pose, after the map's keyframes that the graph updates since the last keyframe moved by more
  than `semantics.labels.reanchor_tolerance_m` were re-fused; the labels are segmented into
  object observations, which are associated with the landmarks; those enter the graph as
  `L(k)` with one factor per observation (slam/objects.py `add_keyframe_objects`).
* `on_optimised()` after an accepted loop: the landmarks are re-anchored to the new poses
  and the duplicates the loop reveals are merged, in the map and in the graph; the live map's
  keyframes that moved are re-fused.
* `finish(out_dir)` at the end: the landmarks are re-anchored to the
  final poses, and every live-map keyframe whose pose changed at all is re-fused, so the map is
  the one fused from scratch at the final poses (semantics/labels.py `fuse`);
  the fused map gives the true up direction and the floor (semantics/ground.py,
  `landmarks.ground_from_map`), with which the landmark extents are recomputed and the boxes of
  floor-standing classes reach down to the floor, after which every landmark pair is put to the
  duplicate test again (merges tie the pair in the graph; the landmarks and the live map then
  follow the poses that moved); and the stage writes, into the results
  folder, in the world frame of trajectory.tum:
  - `landmarks.json` and `semantic_map.ply` (slam/export.py, docs/landmarks.md);
  - `thumbnails/<stamp>.jpg`: every N-th keyframe's colour image (`report.thumbnail_width_px`
    wide) with its tracked boxes and class names drawn (slam/report/files.py
    `save_keyframe_thumbnail`; `<stamp>` is the keyframe's stamp in seconds, `%017.6f`),
    at most `semantic_stage.max_thumbnails`, spread evenly over the run;
  - `thumbnails/boxes.json`: the boxes of those thumbnails, undrawn:
    `{"format": "semantic-slam keyframe boxes", "version": 1, "classes": [...],
      "keyframes": [{"image": "<stamp>.jpg", "kf_id": 3, "frame_index": 40, "stamp_s": 1.33,
                     "image_width_px": 640, "image_height_px": 480, "thumbnail_scale": 0.3125,
                     "boxes": [{"box_xyxy": [x1, y1, x2, y2],   # full-image px (x right, y down)
                                "class": "chair", "class_id": 0, "score": 0.8,
                                "avg_score": 0.7, "track_id": 5, "detected": true}]}]}`
    (multiply `box_xyxy` by `thumbnail_scale` for thumbnail pixels);
  and returns the report section (`report.json["semantics"]`): detector, frames and detector
  runs, boxes, keyframes labelled, landmarks by class, files written, milliseconds per stage,
  and `reanchoring`: the live map's re-anchoring, `events` (one per re-anchoring that moved
  keyframes: `frame_index`, `trigger` keyframe / loop / final, `keyframes_moved`,
  `points_refused`, `max_point_shift_m`, `ms`), `checks` (re-anchorings, those that moved
  nothing included) and their total `ms`.

With a rerun recording (`attach_recorder`) the live map is logged to `world/map` every
`rerun.map_every_n_keyframes` labelled keyframes and after every loop that moved it.

With the detector `none` the stage is disabled: every call returns at once and `finish`
writes nothing and says so. Landmark extents are computed about the world up axis: by default
(`semantic_stage.up_axis_from_first_keyframe`) the first keyframe camera's -y (OpenCV optical:
y points down) snapped to the nearest world axis, since a run's world frame is its first
camera's frame; otherwise `landmarks.up_axis`.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from slam.config import SlamConfig
from slam.atomic_files import write_text_atomic
from slam.types import CameraIntrinsics, Detections, RGBDFrame, TrackedBoxes

STAGE_TIMERS = ("detect", "track", "label", "segment", "landmarks", "reanchor", "fuse", "ground", "export", "thumbnails")
BOXES_FORMAT = "semantic-slam keyframe boxes"
_AXES = ("x", "y", "z")


def up_axis_name(T_world_cam: np.ndarray) -> str:
    """The world axis nearest to the camera's up (-y of the OpenCV optical frame), e.g. "-y"."""
    up = -np.asarray(T_world_cam, np.float64)[:3, 1]
    k = int(np.argmax(np.abs(up)))
    return ("" if up[k] > 0 else "-") + _AXES[k]


@dataclass(frozen=True)
class _FrameMemo:
    index: int
    stamp_s: float
    rgb: np.ndarray
    depth_m: np.ndarray
    boxes: TrackedBoxes


@dataclass(frozen=True)
class _Thumbnail:
    kf_id: int
    frame_index: int
    stamp_s: float
    rgb_small: np.ndarray  # thumbnail-sized RGB
    scale: float  # thumbnail px per image px
    image_size: tuple[int, int]  # (width, height) of the full image, px
    boxes: TrackedBoxes  # full-image px


def _scaled_detections(d: Detections, s: float) -> Detections:
    return Detections(np.asarray(d.boxes_xyxy, np.float32) * np.float32(s), d.scores, d.class_ids, d.stamp_s)


def _scaled_boxes(b: TrackedBoxes, s: float) -> TrackedBoxes:
    return TrackedBoxes(
        b.stamp_s, tuple(dataclasses.replace(t, box_xyxy=np.asarray(t.box_xyxy, np.float32) * np.float32(s)) for t in b.boxes)
    )


class SemanticStage:
    """Detection, tracking, keyframe labelling and object landmarks of one run (module docstring)."""

    def __init__(self, config: SlamConfig, camera: CameraIntrinsics, detector_spec: str | None = None) -> None:
        """`detector_spec`: the `--detector` string (None: `semantics.detector` of the config).
        Builds the detector (InputError for a bad spec or model file)."""
        from semantics.detector import make_detector

        self.config = config
        self.camera = camera
        self.sc = config.semantics
        self.stc = config.semantic_stage
        spec = (detector_spec if detector_spec is not None else self.sc.detector).strip() or "none"
        self.detector_spec = spec
        self.detector = make_detector(spec, self.sc)
        self.class_names: tuple[str, ...] = tuple(self.sc.classes)
        self.seconds = dict.fromkeys(STAGE_TIMERS, 0.0)
        self.frames = 0
        self.frames_detected = 0
        self.detections = 0
        self.tracked_box_frames = 0  # sum over frames of tracked boxes
        self.tracks_lost = 0
        self.keyframes_labelled = 0
        self.keyframes_missed: list[int] = []  # keyframes whose frame was no longer held
        self.object_observations = 0
        self.reanchors = 0
        self.merges = 0
        self._map = None  # slam.pipeline.map.Map (attach_map): observations and landmarks live there
        self.live_map = None  # semantics.live_map.LiveSemanticMap: the fused map, kept at the graph's poses
        self.reanchor_events: list[dict] = []  # one per re-anchoring that moved keyframes (report)
        self._reanchor_s = 0.0  # all re-anchoring of the live map, those that moved nothing included
        self._reanchor_checks = 0
        self._last_frame: tuple[int, float] | None = None  # (index, stamp_s) of the last frame seen
        self._recorder = None  # slam.rerun_log.RerunLogger shown the live map (attach_recorder)
        self.up_axis = config.landmarks.up_axis
        self.session_first_kf: int | None = None  # first keyframe of a session that extends a saved map (slam run --map)
        self._tracker = None
        self._recent: deque[_FrameMemo] = deque(maxlen=2)
        self._since_detection: int | None = None
        self._thumbs: list[_Thumbnail] = []
        self._thumb_every = self.stc.thumbnail_every_n_keyframes
        if self.detector is not None:
            from semantics.live_map import LiveSemanticMap
            from semantics.tracking import BoxTracker

            self._tracker = BoxTracker(self.sc.tracking)
            names = getattr(self.detector, "class_names", None)
            if names:
                self.class_names = tuple(names)
            self.live_map = LiveSemanticMap(self.sc.labels.voxel_size_m, len(self.class_names) + 1)

    @property
    def enabled(self) -> bool:
        """False with the detector `none`: then every call is a no-op."""
        return self.detector is not None

    @property
    def landmark_map(self):
        """The semantics.landmarks.LandmarkMap (None before the first keyframe or when disabled)."""
        return None if self._map is None else self._map.landmarks

    @property
    def map(self):
        """The run's map the stage is attached to (None before `attach_map`)."""
        return self._map

    def attach_map(self, live_map) -> None:
        """The run's map (slam.pipeline.map.Map) this stage reads poses from and adds its
        observations and landmarks to; before the first keyframe."""
        self._map = live_map

    def _new_landmark_map(self, up_axis: str | None):
        from semantics.landmarks import LandmarkMap

        lcfg = self.config.landmarks
        if up_axis is not None:
            self.up_axis = up_axis
            lcfg = lcfg.model_copy(update={"up_axis": up_axis})
        self._map.set_landmarks(LandmarkMap(lcfg, self.class_names))

    # --- every frame -------------------------------------------------------------------------

    def on_frame(self, frame: RGBDFrame, keyframe_frames: Sequence[int] = ()) -> TrackedBoxes | None:
        """Detect (on keyframe frames / every N frames) and track boxes on `frame`; returns the
        tracked boxes in image px (None when disabled). `keyframe_frames`: the frame indices of
        the keyframes odometry created at this step (`[kf.frame_index for kf in track.new_keyframes]`)."""
        if self.detector is None:
            return None
        self.frames += 1
        self._last_frame = (int(frame.index), float(frame.stamp_s))
        t0 = time.perf_counter()
        due = self._since_detection is None or self._since_detection + 1 >= self.sc.detection.every_n_frames
        if self.stc.detect_on_keyframes and frame.index in keyframe_frames:
            due = True
        dets = None
        if due:
            dets = self.detector.detect(frame.rgb, frame.depth_m, frame.stamp_s)
            self.frames_detected += 1
            self.detections += len(dets.scores)
            self._since_detection = 0
        else:
            self._since_detection += 1
        t1 = time.perf_counter()
        s = float(self.stc.track_image_scale)
        if s < 1.0:
            from semantics.tracking import to_grey

            grey = to_grey(frame.rgb)
            h, w = grey.shape[:2]
            small = cv2.resize(grey, (max(1, round(w * s)), max(1, round(h * s))), interpolation=cv2.INTER_AREA)
            sx = small.shape[1] / w
            boxes = self._tracker.update(small, None if dets is None else _scaled_detections(dets, sx), frame.stamp_s)
            boxes = _scaled_boxes(boxes, 1.0 / sx)
        else:
            boxes = self._tracker.update(frame.rgb, dets, frame.stamp_s)
        self.tracks_lost += self._tracker.last_failed
        self.tracked_box_frames += len(boxes)
        self._recent.append(_FrameMemo(frame.index, frame.stamp_s, frame.rgb, frame.depth_m, boxes))
        self.seconds["detect"] += t1 - t0
        self.seconds["track"] += time.perf_counter() - t1
        return boxes

    # --- every keyframe ----------------------------------------------------------------------

    def on_keyframe(self, kf_id: int, frame_index: int) -> int:
        """Label keyframe `kf_id` (already in the map) made from frame `frame_index` (this step's
        frame or the previous one) and add its observation and objects to the map (landmarks, and
        their factors in the graph). Returns the number of object observations (0 when disabled)."""
        if self.detector is None:
            return 0
        from semantics.labels import label_keyframe
        from semantics.landmarks import segment_objects_variants
        from semantics.tracking import without_stale_copies
        from slam.objects import add_keyframe_objects

        memo = next((m for m in reversed(self._recent) if m.index == int(frame_index)), None)
        if memo is None:
            self.keyframes_missed.append(int(kf_id))
            return 0
        graph = self._map.graph
        if self.landmark_map is None:
            self._new_landmark_map(up_axis_name(graph.pose(kf_id)) if self.stc.up_axis_from_first_keyframe else None)
        t0 = time.perf_counter()
        sc = self.sc
        boxes = without_stale_copies(memo.boxes, self.stc.stale_box_inside_fraction)
        kobs = label_keyframe(  # over the detector's classes (the project's for onnx/file detectors)
            int(kf_id), memo.depth_m, self.camera, boxes.as_detections(), len(self.class_names),
            voxel_size_m=sc.labels.voxel_size_m, max_distance_m=sc.labels.max_distance_m,
            background_boost=sc.labels.background_boost, stride_px=sc.labels.pixel_stride,
            max_box_score=sc.labels.max_box_score,
        )
        t1 = time.perf_counter()
        lm_cfg = self.landmark_map.config
        # the landmarks' objects, and (objects mode) the labels' with the free-standing test where only they take it
        variants = [lm_cfg.free_standing == "all"] + ([True] if sc.labels.mode == "objects" and lm_cfg.free_standing == "labels" else [])
        segmented = segment_objects_variants(kobs, boxes, self.camera, lm_cfg, self.config.depth_noise, variants)
        objects = segmented[0]
        if sc.labels.mode == "objects":
            from semantics.labels import relabel_by_objects

            kobs = relabel_by_objects(kobs, segmented[-1], sc.labels.background_boost, sc.labels.max_box_score)
        t2 = time.perf_counter()
        self._fuse_live(kobs, graph.poses())  # (add_keyframe_objects reads the same, cached, estimate)
        t_lm = time.perf_counter()
        update = add_keyframe_objects(self.landmark_map, graph, int(kf_id), objects)
        t3 = time.perf_counter()
        self._map.add_observation(int(kf_id), kobs)
        self.keyframes_labelled += 1
        self.object_observations += len(objects)
        self.merges += len(update.merged)
        self._keep_thumbnail(int(kf_id), memo)
        if self._recorder is not None and self.keyframes_labelled % self.config.rerun.map_every_n_keyframes == 0:
            self._log_live_map()
        self.seconds["label"] += t1 - t0
        self.seconds["segment"] += t2 - t1
        self.seconds["landmarks"] += t3 - t_lm
        self.seconds["thumbnails"] += time.perf_counter() - t3
        return len(objects)

    def add_prior_landmark(self, lm_id: int, observations, up_axis: str | None) -> None:
        """A saved map's landmark `lm_id` with its object observations
        (semantics.landmarks.ObjectObservation, of keyframes already in the map): into the
        landmarks and the graph as the prior session made them, before the first new keyframe.
        The live semantic map holds the new session's keyframes only (a saved map keeps no depth)."""
        if self.detector is None or not observations:
            return
        from slam.objects import restore_objects

        if self.landmark_map is None:
            self._new_landmark_map(up_axis)
        restore_objects(self.landmark_map, self._map.graph, int(lm_id), observations)

    def _fuse_live(self, kobs, poses) -> None:
        """The live map follows the poses (the keyframes the last graph updates moved are
        re-fused), then keyframe `kobs.kf_id`'s observation joins it at its pose."""
        self._reanchor_live(poses, self.sc.labels.reanchor_tolerance_m, "keyframe")
        t0 = time.perf_counter()
        self.live_map.add(kobs, poses[kobs.kf_id])
        self.seconds["fuse"] += time.perf_counter() - t0

    def on_optimised(self) -> None:
        """After an optimisation that moved poses (an accepted loop): re-anchor the landmarks to
        the graph's poses and merge the duplicates that now coincide (map and graph); re-fuse the
        keyframes of the live map that moved (`semantics.labels.reanchor_tolerance_m`)."""
        if self.detector is None or self.landmark_map is None:
            return
        from slam.objects import reanchor_objects

        graph = self._map.graph
        t0 = time.perf_counter()
        self.merges += len(reanchor_objects(self.landmark_map, graph))
        self.reanchors += 1
        self.seconds["reanchor"] += time.perf_counter() - t0
        if self._reanchor_live(graph.poses(), self.sc.labels.reanchor_tolerance_m, "loop") and self._recorder is not None:
            self._log_live_map()

    def attach_recorder(self, recorder) -> None:
        """Show the live map in a rerun recording (slam/rerun_log.py `RerunLogger`, or None):
        every `rerun.map_every_n_keyframes` labelled keyframes and after every loop that moved it."""
        self._recorder = recorder

    def _reanchor_live(self, poses, tolerance_m: float, trigger: str) -> bool:
        """Re-fuse the live map's keyframes that moved more than `tolerance_m`; an event in the
        report when any did (`trigger`: keyframe, loop or final). Whether any did."""
        t0 = time.perf_counter()
        r = self.live_map.reanchor(poses, tolerance_m)
        dt = time.perf_counter() - t0
        self._reanchor_s += dt
        self._reanchor_checks += 1
        if r.keyframes_moved:
            self.reanchor_events.append({
                "frame_index": None if self._last_frame is None else self._last_frame[0],
                "trigger": trigger,
                "keyframes_moved": len(r.keyframes_moved),
                "points_refused": int(r.points_refused),
                "max_point_shift_m": round(r.max_point_shift_m, 6),
                "ms": round(dt * 1e3, 3),
            })
        return bool(r.keyframes_moved)

    def _log_live_map(self) -> None:
        points, dists = self.live_map.map()
        if len(points):
            stamp_s = 0.0 if self._last_frame is None else self._last_frame[1]
            self._recorder.log_map(stamp_s, points, class_ids=dists.argmax(axis=1))

    # --- the end -------------------------------------------------------------------------------

    def _reanchor_landmarks(self, graph) -> None:
        """Re-anchor the landmarks to the graph's poses; a merge ties two landmarks in the graph,
        which moves the poses a little: again until none (at most 3 times)."""
        from slam.objects import reanchor_objects

        if self.landmark_map is None:
            return
        for _ in range(3):
            merged = reanchor_objects(self.landmark_map, graph)
            self.merges += len(merged)
            if not merged:
                break

    def finish(self, out_dir: Path) -> dict:
        """Re-anchor and fuse at the final poses, write landmarks.json, semantic_map.ply and the
        thumbnails into `out_dir` (module docstring); return the report section."""
        if self.detector is None:
            return {"enabled": False, "detector": self.detector_spec, "files": [],
                    "note": "semantics off (detector none): no landmarks.json, semantic_map.ply or thumbnails written"}
        from slam.export import export_semantics
        from slam.objects import merge_duplicate_objects

        out = Path(out_dir)
        graph, keyframe_stamps_s = self._map.graph, self._map.keyframe_stamps_s
        t0 = time.perf_counter()
        self._reanchor_landmarks(graph)
        poses = graph.poses()
        t1 = time.perf_counter()
        # at the final poses every keyframe that moved at all is re-fused: the map written is the
        # one fused from scratch at those poses (semantics/live_map.py)
        self._reanchor_live(poses, 0.0, "final")
        points, dists = self.live_map.map()
        t2 = time.perf_counter()
        ground = None
        if self.landmark_map is not None and self.landmark_map.up is not None and self.config.landmarks.ground_from_map:
            from semantics.ground import estimate_ground

            cams = np.array([np.asarray(T)[:3, 3] for T in poses.values()])
            ground = estimate_ground(points, self.landmark_map.up, cams, self.config.landmarks)
            self.landmark_map.set_ground(ground.up, ground.floor_height_m, poses, graph.landmark_positions())
            # the extents on the ground can reveal duplicates: merged, the graph ties them (the poses
            # move a little), so the landmarks and the live map follow the poses again
            merged = merge_duplicate_objects(self.landmark_map, graph)
            if merged:
                self.merges += len(merged)
                self._reanchor_landmarks(graph)
                poses = graph.poses()
                self._reanchor_live(poses, 0.0, "final")
                points, dists = self.live_map.map()
        splits = []
        if self.landmark_map is not None and self.session_first_kf is not None:  # objects moved a little since the prior session
            splits = self.landmark_map.split_moved(self.session_first_kf, poses)
        if self.landmark_map is not None:
            landmarks = self.landmark_map.landmarks()
            unconfirmed = len(self.landmark_map.landmarks(confirmed_only=False)) - len(landmarks)
        else:
            landmarks, unconfirmed = [], 0
        changes = []
        if self.session_first_kf is not None:  # a new session of a saved map: what moved or went
            from semantics.session_changes import session_changes

            lc = self.config.landmarks
            landmarks, changes = session_changes(landmarks, self.session_first_kf, poses, self.camera, lc.session_min_expected_views,
                                                 lc.session_max_move_m, lc.session_min_visible_fraction, self.sc.labels.max_distance_m,
                                                 lc.session_max_seen_fraction)
        t_ground = time.perf_counter()
        self.seconds["ground"] += t_ground - t2
        stamps = {int(k): float(v) for k, v in keyframe_stamps_s.items()}
        lj, ply = export_semantics(out, landmarks, points, dists, self.class_names, up_axis=self.up_axis,
                                   keyframe_stamps_s=stamps if all(k in stamps for lm in landmarks for k in lm.keyframes) else None,
                                   up=None if self.landmark_map is None else self.landmark_map.up,
                                   floor_height_m=None if self.landmark_map is None else self.landmark_map.floor_height_m,
                                   session_changes={c.landmark_id: c.as_json() for c in changes if c.kind == "moved"},
                                   missing=[{"landmark_id": c.landmark_id, "class": c.class_name, **c.as_json()} for c in changes if c.kind == "missing"])
        t3 = time.perf_counter()
        files = [lj.name, ply.name] + self._write_thumbnails(out)
        t4 = time.perf_counter()
        self.seconds["reanchor"] += t1 - t0
        self.seconds["export"] += t3 - t_ground
        self.seconds["thumbnails"] += t4 - t3
        by_class: dict[str, int] = {}
        for lm in landmarks:
            by_class[lm.class_name] = by_class.get(lm.class_name, 0) + 1
        point_classes = dists.argmax(axis=1) if len(points) else np.zeros(0, np.int64)
        n = max(self.frames, 1)
        per_frame = ("detect", "track")
        return {
            "enabled": True,
            "detector": self.detector_spec,
            "classes": len(self.class_names),
            "frames": self.frames,
            "frames_detected": self.frames_detected,
            "detections": self.detections,
            "tracked_boxes_per_frame": round(self.tracked_box_frames / n, 2),
            "tracks_lost": self.tracks_lost,
            "keyframes_labelled": self.keyframes_labelled,
            "keyframes_missed": self.keyframes_missed,
            "object_observations": self.object_observations,
            "reanchors": self.reanchors,
            "landmark_merges": self.merges,
            "landmarks": len(landmarks),
            "landmarks_unconfirmed": unconfirmed,
            "landmarks_by_class": dict(sorted(by_class.items())),
            "session_changes": [{"landmark_id": c.landmark_id, "class": c.class_name, **c.as_json()} for c in changes],
            "session_splits": [list(p) for p in splits],
            "up_axis": self.up_axis,
            "ground": None if ground is None else {
                "up": [round(float(v), 6) for v in ground.up],
                "tilt_from_up_axis_deg": round(ground.tilt_deg, 3),
                "floor_height_m": None if ground.floor_height_m is None else round(ground.floor_height_m, 4),
                "horizontal_points": ground.horizontal_points,
            },
            "reanchoring": {
                "tolerance_m": self.sc.labels.reanchor_tolerance_m,
                "checks": self._reanchor_checks,
                "events": self.reanchor_events,
                "ms": round(self._reanchor_s * 1e3, 1),
            },
            "map_points": int(len(points)),
            "map_points_labelled": int(np.sum(point_classes < len(self.class_names))) if len(points) else 0,
            "files": files,
            "stage_ms": {k: round(v * 1e3, 1) for k, v in self.seconds.items()},
            "stage_ms_per_frame": {k: round(self.seconds[k] * 1e3 / n, 2) for k in per_frame},
            "stage_ms_per_keyframe": {
                k: round(self.seconds[k] * 1e3 / max(self.keyframes_labelled, 1), 2)
                for k in ("label", "segment", "landmarks")
            },
        }

    # --- thumbnails ------------------------------------------------------------------------------

    def _keep_thumbnail(self, kf_id: int, memo: _FrameMemo) -> None:
        if self.stc.max_thumbnails == 0 or (self.keyframes_labelled - 1) % self._thumb_every:
            return
        h, w = memo.rgb.shape[:2]
        width = min(int(self.config.report.thumbnail_width_px), w)
        s = width / float(w)
        small = cv2.resize(memo.rgb, (width, max(1, int(round(h * s)))), interpolation=cv2.INTER_AREA)
        self._thumbs.append(_Thumbnail(kf_id, memo.index, memo.stamp_s, small, s, (w, h), memo.boxes))
        if len(self._thumbs) > self.stc.max_thumbnails:  # keep them spread evenly: every other one
            self._thumbs = self._thumbs[::2]
            self._thumb_every *= 2

    def _write_thumbnails(self, out: Path) -> list[str]:
        if not self._thumbs:
            return []
        from slam.report.files import THUMBNAIL_DIR, save_keyframe_thumbnail

        entries, files = [], []
        for t in self._thumbs:
            boxes = np.array([b.box_xyxy for b in t.boxes.boxes], np.float64).reshape(-1, 4)
            labels = [self._name(b.class_id) for b in t.boxes.boxes]
            path = save_keyframe_thumbnail(out, t.stamp_s, t.rgb_small, boxes * t.scale, labels, t.rgb_small.shape[1])
            files.append(f"{THUMBNAIL_DIR}/{path.name}")
            entries.append({
                "image": path.name, "kf_id": t.kf_id, "frame_index": t.frame_index,
                "stamp_s": round(t.stamp_s, 6), "image_width_px": t.image_size[0], "image_height_px": t.image_size[1],
                "thumbnail_scale": round(t.scale, 6),
                "boxes": [
                    {"box_xyxy": [round(float(v), 2) for v in b.box_xyxy], "class": self._name(b.class_id),
                     "class_id": int(b.class_id), "score": round(float(b.score), 4),
                     "avg_score": round(float(b.avg_score), 4), "track_id": int(b.track_id), "detected": bool(b.detected)}
                    for b in t.boxes.boxes
                ],
            })
        doc = {"format": BOXES_FORMAT, "version": 1, "classes": list(self.class_names), "keyframes": entries}
        write_text_atomic(out / THUMBNAIL_DIR / "boxes.json", json.dumps(doc, indent=1) + "\n")
        return files + [f"{THUMBNAIL_DIR}/boxes.json"]

    def _name(self, class_id: int) -> str:
        return self.class_names[class_id] if 0 <= class_id < len(self.class_names) else str(class_id)
