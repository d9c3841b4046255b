"""The rerun recording of a run (`--rerun FILE.rrd`, rerun-sdk pinned in pyproject.toml): colour
and depth images, tracked boxes, camera pose and path, keyframes, loop edges, the semantic point
map with class colours and the landmarks with labels, all on one timeline (seconds since the
first frame).

Entity paths (world = the run's world frame, camera = OpenCV optical, "RDF"):
  world                      view coordinates (static), class annotation context (static)
  world/camera               Transform3D T_world_cam of the current frame
  world/camera/image         Pinhole (intrinsics, static)
  world/camera/image/rgb     EncodedImage (JPEG)            every `image_every_n_frames`
  world/camera/image/depth   DepthImage (uint16 mm)         every `image_every_n_frames`
  world/camera/image/boxes   Boxes2D (labels, class ids)    every `image_every_n_frames`
  world/trajectory           LineStrips3D of the camera path
  world/keyframes            Points3D of all keyframe positions so far
  world/loops                LineStrips3D between loop keyframes (green accepted, red rejected)
  world/map                  Points3D with class ids (colours from the annotation context): the
                             live semantic map during the run (slam/semantic_stage.py), the
                             written semantic_map.ply at the end
  world/landmarks            Boxes3D with labels
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from slam.config import RerunConfig
from slam.types import CameraIntrinsics

ACCEPTED_RGB = (40, 180, 60)
REJECTED_RGB = (220, 50, 40)


def class_palette(n_classes: int) -> np.ndarray:
    """(n_classes + 1, 3) uint8 colours, background (the last id) grey: those of semantic_map.ply."""
    from slam.export import class_colours

    return class_colours(n_classes)


class RerunLogger:
    """Writes one recording. Call `open` (file) or `spawn` (viewer) first, then the `log_*`
    methods in stream order, then `close`. Stamps are seconds (the frames' stamps)."""

    def __init__(self, config: RerunConfig, class_names: Sequence[str] = (), application_id: str = "slam") -> None:
        import rerun as rr

        self._rr = rr
        self.config = config
        self.class_names = tuple(class_names)
        self.rec = rr.RecordingStream(application_id)
        self.rec.set_log_time_enabled(False)  # one timeline: ours
        self.rec.set_log_tick_enabled(False)
        self._t0: float | None = None
        self._frames = 0
        self._path_m: list[np.ndarray] = []
        self._kf_m: dict[int, np.ndarray] = {}
        self._kf_stamp: dict[int, float] = {}
        self._loops: list[tuple[np.ndarray, np.ndarray, bool]] = []
        self._camera: CameraIntrinsics | None = None

    # ---- sinks ------------------------------------------------------------------------------
    def open(self, path: str | Path) -> "RerunLogger":
        """Record to an .rrd file."""
        self.rec.save(str(path))
        self._static()
        return self

    def spawn(self) -> "RerunLogger":
        """Stream to a rerun viewer started for it (needs a display)."""
        self.rec.spawn()
        self._static()
        return self

    def close(self) -> None:
        """Flush everything and close the sink."""
        if self._path_m:
            self._log_path()
        self.rec.flush()
        self.rec.disconnect()

    def __enter__(self) -> "RerunLogger":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- logging ----------------------------------------------------------------------------
    def _static(self) -> None:
        rr = self._rr
        self.rec.log("world", rr.ViewCoordinates.RDF, static=True)
        if self.class_names:
            pal = class_palette(len(self.class_names))
            infos = [rr.AnnotationInfo(id=i, label=n, color=tuple(int(c) for c in pal[i])) for i, n in enumerate(self.class_names)]
            infos.append(rr.AnnotationInfo(id=len(self.class_names), label="background", color=tuple(int(c) for c in pal[-1])))
            self.rec.log("world", rr.AnnotationContext(infos), static=True)

    def _time(self, stamp_s: float) -> None:
        if self._t0 is None:
            self._t0 = float(stamp_s)
        self.rec.set_time(self.config.timeline, duration=float(stamp_s) - self._t0)

    def log_frame(
        self,
        rgb: np.ndarray | None,
        depth_m: np.ndarray | None,
        boxes_xyxy: np.ndarray | None,
        T_world_cam: np.ndarray,
        stamp_s: float,
        *,
        camera: CameraIntrinsics | None = None,
        box_class_ids: Sequence[int] | None = None,
        box_labels: Sequence[str] | None = None,
    ) -> None:
        """One frame: its pose; every `image_every_n_frames` also colour (HxWx3 uint8 RGB), depth
        (HxW float32 m, 0 = none) and tracked boxes ((N,4) px x0 y0 x1 y1). The intrinsics are
        logged once, from `camera` (or the image size alone if never given)."""
        rr = self._rr
        self._time(stamp_s)
        T = np.asarray(T_world_cam, dtype=np.float64)
        self.rec.log("world/camera", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        self._path_m.append(T[:3, 3].copy())
        if camera is not None and self._camera is None:
            self._camera = camera
            self.rec.log(
                "world/camera/image",
                rr.Pinhole(image_from_camera=camera.K, resolution=[camera.width, camera.height], camera_xyz=rr.ViewCoordinates.RDF),
                static=True,
            )
        if self._frames % self.config.image_every_n_frames == 0:
            if rgb is not None:
                self.rec.log("world/camera/image/rgb", rr.Image(np.ascontiguousarray(rgb)).compress(jpeg_quality=self.config.jpeg_quality))
            if depth_m is not None:
                mm = np.clip(np.round(np.asarray(depth_m) * 1000.0), 0, 65535).astype(np.uint16)
                self.rec.log("world/camera/image/depth", rr.DepthImage(mm, meter=1000.0))
            if boxes_xyxy is not None:
                b = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
                labels = list(box_labels) if box_labels is not None else None
                if labels is None and box_class_ids is not None and self.class_names:
                    labels = [self.class_names[c] if 0 <= c < len(self.class_names) else str(c) for c in box_class_ids]
                self.rec.log(
                    "world/camera/image/boxes",
                    rr.Boxes2D(array=b, array_format=rr.Box2DFormat.XYXY, labels=labels,
                               class_ids=None if box_class_ids is None else np.asarray(box_class_ids, dtype=np.uint16)),
                )
        if self._frames % self.config.trajectory_every_n_frames == 0:
            self._log_path()
        self._frames += 1

    def _log_path(self) -> None:
        if len(self._path_m) >= 2:
            self.rec.log("world/trajectory", self._rr.LineStrips3D([np.array(self._path_m)], colors=[(30, 120, 220)]))

    def log_keyframe(self, kf_id: int, stamp_s: float, T_world_cam: np.ndarray) -> None:
        """A new (or re-optimised) keyframe: all keyframe positions so far, labelled by id."""
        self._time(stamp_s)
        self._kf_m[int(kf_id)] = np.asarray(T_world_cam, dtype=np.float64)[:3, 3].copy()
        self._kf_stamp[int(kf_id)] = float(stamp_s)
        self._log_keyframes()

    def update_keyframes(self, stamp_s: float, T_world_kf: dict[int, np.ndarray]) -> None:
        """After an optimisation: every keyframe's new pose at once (later loop lines use them)."""
        self._time(stamp_s)
        for k, T in T_world_kf.items():
            self._kf_m[int(k)] = np.asarray(T, dtype=np.float64)[:3, 3].copy()
        self._log_keyframes()

    def _log_keyframes(self) -> None:
        ids = sorted(self._kf_m)
        if ids:
            self.rec.log(
                "world/keyframes",
                self._rr.Points3D(np.array([self._kf_m[i] for i in ids]), labels=[str(i) for i in ids], colors=[(140, 60, 200)], radii=0.02),
            )

    def log_loop(self, stamp_s: float, query_kf: int, match_kf: int, accepted: bool) -> None:
        """A verified loop candidate between two logged keyframes: all loop lines so far."""
        self._time(stamp_s)
        if query_kf not in self._kf_m or match_kf not in self._kf_m:
            raise KeyError(f"loop {query_kf}->{match_kf}: log both keyframes first")
        self._loops.append((self._kf_m[query_kf], self._kf_m[match_kf], bool(accepted)))
        strips = [np.stack([a, b]) for a, b, _ in self._loops]
        colours = [ACCEPTED_RGB if ok else REJECTED_RGB for _, _, ok in self._loops]
        self.rec.log("world/loops", self._rr.LineStrips3D(strips, colors=colours, labels=["accepted" if ok else "rejected" for *_, ok in self._loops]))

    def log_map(self, stamp_s: float, points_m: np.ndarray, colours: np.ndarray | None = None, class_ids: np.ndarray | None = None) -> None:
        """The semantic point map (world frame): (N,3) m, optional (N,3) uint8 colours and (N,)
        class ids (background = len(class_names)); with class ids the annotation context colours
        and names them unless colours are given."""
        self._time(stamp_s)
        pts = np.asarray(points_m, dtype=np.float32).reshape(-1, 3)
        kw = {}
        if class_ids is not None:
            kw["class_ids"] = np.asarray(class_ids, dtype=np.uint16)
        if colours is not None:
            kw["colors"] = np.asarray(colours, dtype=np.uint8)
        self.rec.log("world/map", self._rr.Points3D(pts, radii=0.008, **kw))

    def log_landmarks(
        self,
        stamp_s: float,
        centroids_m: np.ndarray,
        extents_m: np.ndarray,
        labels: Sequence[str],
        class_ids: Sequence[int] | None = None,
    ) -> None:
        """Object landmarks as axis-aligned boxes (world frame): (N,3) centres and full sizes, m."""
        self._time(stamp_s)
        c = np.asarray(centroids_m, dtype=np.float32).reshape(-1, 3)
        e = np.asarray(extents_m, dtype=np.float32).reshape(-1, 3)
        kw = {} if class_ids is None else {"class_ids": np.asarray(class_ids, dtype=np.uint16)}
        self.rec.log("world/landmarks", self._rr.Boxes3D(centers=c, sizes=e, labels=list(labels), **kw))


def read_recording_counts(path: str | Path) -> dict[str, int]:
    """Entity path -> number of logged rows (time points, static ones included) in an .rrd file,
    read back with rerun's chunk reader."""
    from rerun.chunk import RrdReader

    counts: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream():
        counts[chunk.entity_path] = counts.get(chunk.entity_path, 0) + chunk.num_rows
    return counts
