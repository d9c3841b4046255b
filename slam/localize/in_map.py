"""`slam localize --map`: every frame of a sequence posed in a saved map's world frame, the map
unchanged (slam/localize/map_tracker.py holds the map).

Per frame: ORB features; the sequence's own visual odometry (frontend/odometry.py; a loss
restarts it as a new chain of odometry keyframes); then, when the frame has a predicted map pose
(its odometry chain is anchored in the map, or the previous frame was posed), it is verified
against the nearest map keyframes (`map`); failing that, the odometry carries the last map pose
for up to `localize.max_odometry_s` (`odometry`). A frame with no prediction, or whose prediction
no map keyframe confirms, tries global relocalisation; with `localize.confirm` a relocalisation
counts once the next frame, predicted from it by the odometry, verifies against the map too
(`relocalised`). Every other frame is `unlocalised` and has no pose: none is invented.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from frontend.features import FeatureExtractor, colour_camera
from frontend.odometry import TrackResult, VisualOdometry
from slam.config import SlamConfig, dump_config
from slam.localize.map_tracker import MapPose, MapTracker
from slam.maps.saved_map import SavedMap, check_camera
from slam.pipeline.clock import StageClock
from slam.pipeline.reading import ReadFrame, read_next, with_features
from slam.pipeline.stop import RunStopped, StopOnSignal, Terminated, stop_of, stopped_section
from slam.se3 import invert
from slam.sources.base import Source
from slam.sources.prefetch import Prefetched, prefetched
from slam.trajectory import poses_at, write_tum
from slam.atomic_files import write_text_atomic
from slam.types import CameraIntrinsics, StrEnum, Trajectory


class LocaliseMethod(StrEnum):
    """How a frame got its map pose (report.json frames[].method)."""

    MAP = "map"  # verified against a map keyframe near its predicted pose
    ODOMETRY = "odometry"  # the odometry from the last map pose (the view left the map)
    RELOCALISED = "relocalised"  # global relocalisation (bag-of-words + PnP), confirmed
    UNLOCALISED = "unlocalised"  # no pose


@dataclass
class LocalisedFrame:
    index: int
    stamp_s: float
    T_world_cam: np.ndarray | None
    method: LocaliseMethod
    map_kf: int | None = None
    inliers: int = 0


class ChainAnchor:
    """Where an odometry chain lies in the map: T_world_chain, the mean of its last `window` map
    measurements (each a verified frame pose times the inverse of the frame's odometry pose).
    One verification against a single keyframe whose points lie far away on one surface trades
    rotation for translation (a few cm at 3 m); the odometry between measurements is far more
    precise than that, so the chain's frame averages them (the rotations in the tangent space of
    the latest, the translations weighted by inliers, measurements 3 median deviations off left
    out)."""

    def __init__(self, window: int) -> None:
        self.window = window
        self._measured: list[tuple[np.ndarray, float]] = []
        self.T_world_chain = np.eye(4)
        self.stamp_s = 0.0  # of the last measurement, s

    def add(self, T_world_chain: np.ndarray, weight: float, stamp_s: float) -> np.ndarray:
        """Add a measurement; the chain's new T_world_chain."""
        self._measured = [*self._measured[-(self.window - 1):], (T_world_chain, max(weight, 1.0))] if self.window > 1 else [(T_world_chain, 1.0)]
        self.stamp_s = stamp_s
        T = np.array([m for m, _ in self._measured])
        w = np.array([x for _, x in self._measured])
        dev = np.linalg.norm(T[:, :3, 3] - np.median(T[:, :3, 3], axis=0), axis=1)
        keep = dev <= max(3.0 * np.median(dev), 1e-3)
        T, w = T[keep], w[keep] / w[keep].sum()
        R0 = T_world_chain[:3, :3]
        mean = np.eye(4)
        tangent = Rotation.from_matrix(np.einsum("ji,njk->nik", R0, T[:, :3, :3])).as_rotvec()
        mean[:3, :3] = R0 @ Rotation.from_rotvec((w[:, None] * tangent).sum(axis=0)).as_matrix()
        mean[:3, 3] = (w[:, None] * T[:, :3, 3]).sum(axis=0)
        self.T_world_chain = mean
        return mean


class OdometryChains:
    """The odometry's keyframes, each in the frame of its chain: keyframes joined by odometry
    edges share a chain; a restart after a loss starts a new one."""

    def __init__(self) -> None:
        self.chain: dict[int, int] = {}
        self.T_chain_kf: dict[int, np.ndarray] = {}
        self._next = 0

    def add(self, track: TrackResult) -> None:
        edges = {e.to_kf: e for e in track.edges}
        for kf in track.new_keyframes:
            e = edges.get(kf.kf_id)
            if e is not None and e.from_kf in self.chain:
                self.chain[kf.kf_id] = self.chain[e.from_kf]
                self.T_chain_kf[kf.kf_id] = self.T_chain_kf[e.from_kf] @ e.T_from_to
            else:
                self.chain[kf.kf_id], self._next = self._next, self._next + 1
                self.T_chain_kf[kf.kf_id] = np.eye(4)

    def pose(self, track: TrackResult) -> tuple[int, np.ndarray] | None:
        """(chain, T_chain_cam) of a tracked frame, None when the odometry has no pose."""
        if track.T_kf_cam is None or track.kf_id not in self.chain:
            return None
        return self.chain[track.kf_id], self.T_chain_kf[track.kf_id] @ track.T_kf_cam


class MapLocaliser:
    """One sequence localised in one map, frame by frame (module docstring)."""

    def __init__(self, tracker: MapTracker, config: SlamConfig, camera: CameraIntrinsics, clock: StageClock) -> None:
        self.tracker, self.config, self.clock = tracker, config, clock
        colour = colour_camera(camera, config.features)
        self.extractor = FeatureExtractor(config.features, camera)
        self.odometry = VisualOdometry(config.odometry, config.keyframes, colour, depth_camera=camera, depth_noise=config.depth_noise)
        self.chains = OdometryChains()
        self.anchors: dict[int, ChainAnchor] = {}  # odometry chain -> where it lies in the map
        self.pending: tuple[int, int, MapPose] | None = None  # (frame record, chain, relocalisation) awaiting confirmation
        self.frames: list[LocalisedFrame] = []
        self._last: LocalisedFrame | None = None
        self._next_map = 0  # the frame (record count) from which the next map verification is due
        self._last_global_s = -np.inf  # stamp of the last global relocalisation tried while the odometry carried the pose

    def _posed(self, frame, method: LocaliseMethod, mp: MapPose | None, T: np.ndarray | None = None) -> LocalisedFrame:
        if mp is None:
            return LocalisedFrame(frame.index, frame.stamp_s, T, method)
        return LocalisedFrame(frame.index, frame.stamp_s, mp.T_world_cam, method, mp.map_kf, mp.inliers)

    def _anchor(self, odo, mp: MapPose, stamp_s: float) -> MapPose:
        """A map measurement joins the frame's chain anchor; the frame's pose from the anchor
        (the measurement itself without odometry)."""
        if odo is None:
            return mp
        anchor = self.anchors.setdefault(odo[0], ChainAnchor(self.config.localize.anchor_window))
        T_world_chain = anchor.add(mp.T_world_cam @ invert(odo[1]), mp.inliers, stamp_s)
        return MapPose(T_world_chain @ odo[1], mp.map_kf, mp.inliers)

    def _confirm(self) -> None:
        """The pending relocalisation is confirmed: its frame gets its pose."""
        idx, chain, mp = self.pending
        self.pending = None
        f = self.frames[idx]
        self.frames[idx] = LocalisedFrame(f.index, f.stamp_s, mp.T_world_cam, LocaliseMethod.RELOCALISED, mp.map_kf, mp.inliers)

    def _predicted(self, odo) -> tuple[np.ndarray | None, bool]:
        """(the frame's predicted map pose or None, whether it rests on a pending relocalisation)."""
        if odo is not None and odo[0] in self.anchors:
            pending = self.pending is not None and self.pending[1] == odo[0]
            return self.anchors[odo[0]].T_world_chain @ odo[1], pending
        if self._last is not None and self._last.T_world_cam is not None:
            return self._last.T_world_cam, False
        return None, False

    def _fresh(self, odo, stamp_s: float) -> bool:
        """Whether the frame's odometry chain carries a confirmed map pose recent enough."""
        if odo is None or odo[0] not in self.anchors or (self.pending is not None and self.pending[1] == odo[0]):
            return False
        return stamp_s - self.anchors[odo[0]].stamp_s <= self.config.localize.max_odometry_s

    def _locate(self, frame, feats, odo) -> LocalisedFrame:
        c, n = self.config.localize, len(self.frames)
        pred, on_pending = self._predicted(odo)
        fresh = self._fresh(odo, frame.stamp_s)
        if pred is not None and (on_pending or not fresh or n >= self._next_map):
            with self.clock("map"):
                first = self._last.map_kf if self._last is not None else None
                mp = self.tracker.track(frame.index, frame.stamp_s, feats, pred, first)
            if mp is not None:
                if on_pending:
                    self._confirm()
                self._next_map = n + c.map_every_frames
                return self._posed(frame, LocaliseMethod.MAP, self._anchor(odo, mp, frame.stamp_s))
            self._next_map = n + c.map_retry_frames
            if on_pending:  # the relocalisation was not confirmed: forget it
                self.anchors.pop(self.pending[1], None)
                self.pending = None
            elif fresh:  # the view may have left the map: the odometry carries the pose; the map is searched anew
                mp = None
                if frame.stamp_s - self._last_global_s >= c.global_retry_s:
                    self._last_global_s = frame.stamp_s
                    with self.clock("relocalisation"):
                        mp = self.tracker.relocalise(frame.index, frame.stamp_s, feats)
                if mp is not None and np.linalg.norm(mp.T_world_cam[:3, 3] - pred[:3, 3]) <= c.max_relocalisation_jump_m:
                    return self._posed(frame, LocaliseMethod.RELOCALISED, self._anchor(odo, mp, frame.stamp_s))
                return self._posed(frame, LocaliseMethod.ODOMETRY, None, pred)
        elif fresh:
            return self._posed(frame, LocaliseMethod.ODOMETRY, None, pred)
        return self._relocalise(frame, feats, odo)

    def _relocalise(self, frame, feats, odo) -> LocalisedFrame:
        """Global relocalisation of a frame with no usable prediction (module docstring)."""
        with self.clock("relocalisation"):
            mp = self.tracker.relocalise(frame.index, frame.stamp_s, feats)
        if mp is None:
            return self._posed(frame, LocaliseMethod.UNLOCALISED, None)
        if odo is not None:  # a fresh start: what the chain held before is not carried into it
            self.anchors.pop(odo[0], None)
        mp = self._anchor(odo, mp, frame.stamp_s)
        if self.config.localize.confirm:
            if odo is not None:
                self.pending = (len(self.frames), odo[0], mp)
            return self._posed(frame, LocaliseMethod.UNLOCALISED, None)
        return self._posed(frame, LocaliseMethod.RELOCALISED, mp)

    def on_frame(self, item: ReadFrame) -> LocalisedFrame:
        """Localise one frame (read with its features: slam/pipeline/reading.py)."""
        frame, feats = item.frame, item.features
        with self.clock("odometry"):
            track = self.odometry.restart(frame, feats) if self.odometry.lost else self.odometry.track(frame, feats)
            self.chains.add(track)
        odo = self.chains.pose(track)
        if self.pending is not None and (odo is None or odo[0] != self.pending[1]):
            self.anchors.pop(self.pending[1], None)
            self.pending = None
        out = self._locate(frame, feats, odo)
        self.frames.append(out)
        self._last = out
        return out


def localisation_report(frames: list[LocalisedFrame], map_dir: Path, source: Source, timing: dict, clock: StageClock, tracker: MapTracker) -> dict:
    """report.json of `slam localize --map`."""
    n = len(frames)
    posed = [f for f in frames if f.T_world_cam is not None]
    first = posed[0] if posed else None
    t0 = frames[0].stamp_s if frames else 0.0
    report = {
        "mode": "map", "map": str(map_dir), "source": str(source.path), "format": source.format, "frames": n,
        "localised": bool(posed), "localised_frames": len(posed), "localised_fraction": round(len(posed) / n, 4) if n else 0.0,
        "first_localised_frame": None if first is None else first.index,
        "first_localised_after_s": None if first is None else round(first.stamp_s - t0, 3),
        "frames_by_method": {m.value: sum(1 for f in frames if f.method == m) for m in LocaliseMethod},
        "map_keyframes": len(tracker), "global_queries": tracker.global_queries, "map_verifications": tracker.local_verifications,
        "frames_detail": [{"index": f.index, "stamp_s": f.stamp_s, "method": f.method, "map_keyframe": f.map_kf, "inliers": f.inliers}
                          for f in frames],
        "stage_ms": clock.stage_ms(), "stage_ms_per_frame": clock.stage_ms_per_frame(n),
        "seconds": round(timing["seconds"], 3), "frames_per_second": round(n / timing["seconds"], 2) if timing["seconds"] > 0 else None,
        "cpu_seconds": round(timing["cpu_seconds"], 3),
        "frames_per_cpu_second": round(n / timing["cpu_seconds"], 2) if timing["cpu_seconds"] > 0 else None,
    }
    if not posed:
        report["note"] = "not localised: no frame of the sequence verified against the map (another place?); no pose written"
    return report


def write_localisation(out: Path, frames: list[LocalisedFrame], source: Source, config: SlamConfig, report: dict) -> None:
    """trajectory.tum (map frame, localised frames only; absent when none is), groundtruth.tum (where the source has
    it, at the same stamps), report.json."""
    posed = [f for f in frames if f.T_world_cam is not None]
    stamps = np.array([f.stamp_s for f in posed], np.float64)
    if posed:  # not localised: no trajectory.tum at all (report.json says so)
        write_tum(out / "trajectory.tum", Trajectory(stamps, np.array([f.T_world_cam for f in posed]).reshape(-1, 4, 4)))
    gt = source.ground_truth
    if gt is not None and len(stamps):
        mask, poses = poses_at(gt, stamps, config.source.sync_tolerance_s)
        write_tum(out / "groundtruth.tum", Trajectory(stamps[mask], poses))
        report["groundtruth_frames"] = int(mask.sum())
    write_text_atomic(out / "report.json", json.dumps(report, indent=1) + "\n")


def summary_line(report: dict, out: Path) -> str:
    m = report["frames_by_method"]
    if not report["localised"]:
        return f"{report['frames']} frames: not localised in the map (no frame verified against it); results in {out}"
    return (f"{report['frames']} frames: {report['localised_frames']} localised ({m['map']} map, {m['odometry']} odometry, "
            f"{m['relocalised']} relocalised, {m['unlocalised']} unlocalised), first at frame {report['first_localised_frame']} "
            f"(+{report['first_localised_after_s']} s), {report['frames_per_second']} frames/s; results in {out}")


def _localise_frames(localiser: MapLocaliser, frames, clock: StageClock, stopper: StopOnSignal) -> tuple[str, BaseException | None] | None:
    """Every frame (read with its features) through the localiser until the input ends (None) or a stop: (reason,
    exception or None). A frame stopped half way leaves nothing in `localiser.frames`."""
    try:
        while stopper.signal_name is None:
            item = read_next(frames, clock)
            if item is None:
                return None
            localiser.on_frame(item)
        return stopper.signal_name, None
    except (KeyboardInterrupt, Terminated, Exception) as exc:  # write what there is, then say why
        return stop_of(exc)
    finally:
        stopper.frames_over()  # a signal now is noted, a second one aborts the writing


def localize_in_map(source: Source, config: SlamConfig, saved: SavedMap, map_dir: Path, out: Path) -> str:
    """Localise every frame of `source` in `saved` (read from `map_dir`), write `out`; the summary
    line. SIGINT/SIGTERM stop at the next frame boundary (a second one at once) and an exception
    where it strikes, as in `slam run` (slam/pipeline/stop.py): the outputs are written for the
    frames done, report.json's "stopped" says where and why, and `RunStopped` is raised."""
    from slam.pipeline.run import resolve_auto

    config = resolve_auto(config, source)
    check_camera(saved, source.camera, colour_camera(source.camera, config.features), map_dir / "map.json")
    write_text_atomic(out / "config.yaml", dump_config(config))
    clock = StageClock(("decode", "features", "odometry", "map", "relocalisation", "output"))
    tracker = MapTracker(saved, config)
    localiser = MapLocaliser(tracker, config, source.camera, clock)
    started = (time.perf_counter(), time.process_time())
    frames = prefetched(with_features(iter(source), localiser.extractor), config.source.prefetch_frames)
    stopper = StopOnSignal(clock).install()
    try:
        stop = _localise_frames(localiser, frames, clock, stopper)
        timing = {"seconds": time.perf_counter() - started[0], "cpu_seconds": time.process_time() - started[1]}
        report = localisation_report(localiser.frames, map_dir, source, timing, clock, tracker)
        last = localiser.frames[-1] if localiser.frames else None
        report["stopped"] = stopped_section(stop, stopper, False, None if last is None else (last.index, last.stamp_s))
        write_localisation(out, localiser.frames, source, config, report)
    finally:
        stopper.restore()
        if isinstance(frames, Prefetched):
            frames.close()
    summary = summary_line(report, out)
    if stop is not None:
        raise RunStopped(summary, report["stopped"], out) from stop[1]
    return summary
