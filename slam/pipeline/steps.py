"""The named steps of a run, over the stage objects of one run (`Stages`) and its live map
(`Stages.map`, slam/pipeline/map.py: keyframes, pose graph, semantic observations, landmarks).

Per frame: `next_frame` (the frame with its ORB features, extracted in the read-ahead thread by
`slam.pipeline.reading.with_features`), `tracking` (odometry, tracking loss: slam/tracking_loss.py), the semantics
stage's `on_frame`, then for every keyframe the odometry decided on (`TrackResult.new_keyframes`)
`keyframe` (into the map: the store and the pose graph with its odometry edge, plus covisibility edges), the semantics
stage's `on_keyframe` and loop closing (slam/pipeline/loop_closing.py); then `reuse_edge` when
the odometry switched to an earlier keyframe. At the end `optimisation`: the final batch
optimisation and bundle adjustment. Each step times itself on the run's `StageClock`.
"""

from __future__ import annotations

import time
from contextlib import nullcontext
from dataclasses import dataclass, field, replace
from functools import partial
from typing import TYPE_CHECKING, Callable, ContextManager

import numpy as np

# the stage modules load with the pipeline (a run's first frame does not wait for them); their
# classes are looked up when a run builds its stages, so a profiler may wrap them first
# (benchmarks/long_run.py)
import backend.graph  # noqa: F401
import frontend.covisibility  # noqa: F401
import frontend.dense  # noqa: F401
import frontend.features  # noqa: F401
import frontend.loops  # noqa: F401
import frontend.odometry  # noqa: F401
import frontend.reuse  # noqa: F401
import frontend.tracks  # noqa: F401
import slam.input_checks  # noqa: F401
import slam.tracking_loss  # noqa: F401
from slam.config import BundleConfig, DepthNoiseConfig, SlamConfig
from slam.pipeline.clock import StageClock
from slam.pipeline.doubt import DenseWithdrawal, UnseenStretch
from slam.pipeline.loop_closing import LoopCloser
from slam.pipeline.map import Map
from slam.pipeline.recording import record_frame, record_loop
from slam.pipeline.reading import ReadFrame, read_next
from slam.pipeline.records import FrameRecord, RunRecords, TrackMethod
from slam.pipeline.resync import DepthResync
from slam.pipeline.stop import one_line
from slam.sources.base import Source
from slam.types import CameraIntrinsics

if TYPE_CHECKING:
    from frontend.covisibility import CovisibilityEdges
    from frontend.dense import DenseAligner
    from frontend.features import FeatureExtractor
    from frontend.loops import LoopDetector
    from frontend.odometry import VisualOdometry
    from frontend.reuse import KeyframeReuse
    from slam.input_checks import InputMonitor
    from slam.tracking_loss import TrackingLoss
    from slam.rerun_log import RerunLogger
    from slam.semantic_stage import SemanticStage


@dataclass
class Stages:
    """The stage objects of one run and its live map, built from its configuration and source (`build`)."""

    config: SlamConfig
    source: Source
    colour: CameraIntrinsics  # the colour camera (frontend.features.colour_camera)
    extractor: FeatureExtractor
    odometry: VisualOdometry
    loop_detector: LoopDetector  # bag of words over the keyframes (the object detector is the semantics stage's)
    covisibility: CovisibilityEdges
    map: Map  # what the run knows: keyframes, pose graph, semantic observations, landmarks
    reuse: KeyframeReuse | None  # map reuse (keyframes.reuse)
    monitor: InputMonitor
    resync: DepthResync  # depth re-paired with its colour while a desync lasts (slam/pipeline/resync.py)
    loss: TrackingLoss
    semantics: SemanticStage
    closer: LoopCloser
    clock: StageClock
    records: RunRecords
    recording: RerunLogger | None  # --rerun / --rerun-spawn
    prior: dict | None = None  # the saved map this session extends (report.json prior_map), slam/pipeline/prior_map.py
    dense: DenseAligner | None = None  # dense refinement (dense.enabled), frontend/dense.py
    dense_edges: int = 0  # extra graph edges from dense alignment with older keyframes
    withdrawal: DenseWithdrawal = field(default_factory=DenseWithdrawal)  # dense edges of depth doubted after the fact (slam/pipeline/doubt.py)
    stretch: UnseenStretch | None = None  # frames without lag evidence, for re-pairing their keyframes (slam/pipeline/doubt.py)

    @classmethod
    def build(cls, source: Source, config: SlamConfig, semantics: SemanticStage, recording: RerunLogger | None = None) -> "Stages":
        from backend.graph import PoseGraph
        from frontend.covisibility import CovisibilityEdges
        from frontend.features import FeatureExtractor, colour_camera
        from frontend.loops import LoopDetector
        from frontend.odometry import VisualOdometry
        from frontend.reuse import KeyframeReuse
        from slam.input_checks import InputMonitor
        from slam.tracking_loss import TrackingLoss

        camera = source.camera
        colour = colour_camera(camera, config.features)
        odometry = VisualOdometry(config.odometry, config.keyframes, colour, depth_camera=camera, depth_noise=config.depth_noise)
        graph = PoseGraph(config.backend)
        live_map = Map(graph)
        detector = LoopDetector(config.loops, colour, source.depth_registered, keyframes=live_map.keyframes, depth_noise=config.depth_noise)
        semantics.attach_map(live_map)
        reuse = KeyframeReuse(config.keyframes, graph, detector) if config.keyframes.reuse else None
        odometry.reuse = reuse
        clock, records, ic = StageClock(), RunRecords(), config.input_checks
        dense = None
        if config.dense.enabled and (source.depth_registered or config.dense.unregistered_depth):
            from frontend.dense import DenseAligner

            dense = DenseAligner(config.dense, colour, camera, config.depth_noise)
        refine = None
        if dense is not None and config.dense.refine_loops:
            from frontend.dense import refined_loop

            refine = partial(refined_loop, dense)
        closer = LoopCloser(
            detector, graph, config.loops, config.relocalisation, reuse=reuse, clock=clock, records=records.loops,
            after_correction=[("semantics", semantics.on_optimised)],
            on_decided=None if recording is None else (lambda r, stamp_s: record_loop(recording, r, stamp_s, graph)),
            refine=refine,
        )
        return cls(
            config, source, colour, FeatureExtractor(config.features, camera), odometry, detector,
            CovisibilityEdges(config.covisibility, colour), live_map, reuse, InputMonitor(ic),
            DepthResync(ic.desync_max_lag_frames, ic.desync_resync, ic.desync_geometry_margin if ic.desync_geometry else None),
            TrackingLoss(config.relocalisation, odometry, detector, graph), semantics, closer, clock, records, recording,
            dense=dense,
            stretch=UnseenStretch(ic) if dense is not None and ic.enabled and ic.desync_doubt_unseen else None,
        )


def next_frame(st: Stages, frames):
    """The next frame to process (a `ReadFrame`: with its features) and its input check, (None,
    None) at the end of the input; a frame the input checks skip (a duplicate or out-of-order
    stamp) comes with `check.skip`."""
    item = read_next(frames, st.clock)
    if item is None:
        return None, None
    check = st.monitor.check(item.frame, item.evidence)
    carried = check.depth_lag_frames > 0 and not check.depth_lag_scored
    agreement = st.odometry.prior_depth_agreement if carried else None
    resynced, own_instant = st.resync.apply(item, check.depth_lag_frames, st.extractor, agreement)
    if own_instant:  # re-paired with its colour, or its own depth confirmed by geometry: it counts again
        check = replace(check, depth_trusted=True)
    return resynced, check


def tracking(st: Stages, item: ReadFrame, check):
    """Odometry against the current keyframe and the tracking-loss restart (relocalised or a
    new segment when lost): the frame's `TrackResult`."""
    frame, feats = item.frame, item.features
    with st.clock("odometry"):
        track = st.odometry.track(frame, feats, depth_trusted=check.depth_trusted)
        return st.loss.on_frame(frame, feats, track, st.map.keyframe_frames)


def keyframe(st: Stages, kf, track, edge) -> None:
    """A keyframe the odometry decided on enters the map (its store and the pose graph): with its
    odometry `edge` (None for the first keyframe and the first of a new map segment), then the
    covisibility edges of the recent window."""
    graph = st.map.graph
    with st.clock("backend"):
        lost = track.method == TrackMethod.SEGMENT and kf.kf_id == track.kf_id
        # the first keyframe of a session that extends a saved map (slam/pipeline/prior_map.py) starts a segment too
        new_segment = lost or (edge is None and bool(graph.keyframe_ids))
        lost_from = max_offset_m = None
        if edge is not None:
            guess = graph.pose(edge.from_kf) @ edge.T_from_to
        elif lost:  # where tracking was lost, and how far the camera can be from there
            start = st.loss.segment_start
            guess, lost_from, max_offset_m = start["guess"], start["lost_from"], start["max_offset_m"]
        else:
            guess = np.eye(4)
    dense_more, sparse = [], edge
    if st.dense is not None and kf.depth_trusted:  # doubted depth (slam/input_checks.py) is neither aligned nor kept
        with st.clock("dense"):
            edge, dense_more = dense_keyframe_edges(st, kf, edge)
    with st.clock("backend"):
        st.map.add_keyframe(kf, guess, edge, new_segment=new_segment, lost_from=lost_from, max_offset_m=max_offset_m)
        if dense_more:
            st.dense_edges += st.map.add_edges(dense_more)
        st.withdrawal.note_keyframe(sparse, edge, dense_more)
        window_poses = {k: st.map.pose(k) for k in (*st.covisibility.recent_kf_ids, kf.kf_id) if st.map.has_keyframe(k)}
        st.map.add_edges(st.covisibility.process(kf, window_poses))


def dense_keyframe_edges(st: Stages, kf, edge):
    """Dense alignment of keyframe `kf` with the kept earlier keyframes (frontend/dense.py), each
    started from the graph's relative pose through the odometry `edge`: the believed alignment
    with the edge's own keyframe replaces the edge's relative pose and sigmas; those with older
    keyframes become extra edges. Returns (edge, extra edges)."""
    from frontend.dense import dense_edge
    from slam.se3 import invert

    guesses = {}
    if edge is not None and st.map.has_keyframe(edge.from_kf):
        T_world_new = st.map.pose(edge.from_kf) @ edge.T_from_to
        for k in st.dense.neighbour_ids():
            if k == edge.from_kf:
                guesses[k] = np.asarray(edge.T_from_to)
            elif st.map.has_keyframe(k):
                guesses[k] = invert(st.map.pose(k)) @ T_world_new
    results = st.dense.keyframe_edges(kf.kf_id, kf.frame_index, guesses, None if edge is None else edge.sigmas)
    more = []
    for k, r in results.items():
        if not r.ok:
            continue
        if k == edge.from_kf:
            edge = replace(edge, T_from_to=r.T_target_source.copy(), sigmas=r.sigmas.copy())
        else:
            more.append(dense_edge(k, kf.kf_id, r))
    return edge, more


def dense_frame(st: Stages, frame, track) -> None:
    """`dense.refine_frames`: the frame's record gets its densely refined pose in its keyframe."""
    rec = st.records.frames[-1]
    if rec.T_kf_cam is None or rec.frame_index != frame.index:
        return
    if any(kf.frame_index == frame.index for kf in track.new_keyframes):
        return
    with st.clock("dense"):
        r = st.dense.refine_frame(rec.kf_id, frame.index, rec.T_kf_cam, track.sigmas)
    if r is not None and r.ok:
        st.records.frames[-1] = replace(rec, T_kf_cam=r.T_target_source.copy())


def withdraw_dense(st: Stages, from_frame: int, at_frame: int, lag_frames: int) -> None:
    """A delay first seen at frame `at_frame` (its lag `lag_frames`) may have begun unseen at
    `from_frame`: the dense edges of the keyframes made since leave the graph, which then moved;
    where the depth stream's jump places the change, those made before it keep theirs and those
    made on depth delivered after it are re-paired and aligned again (slam/pipeline/doubt.py)."""
    frames = st.map.keyframe_frames
    kf_ids = {int(k) for k, f in frames.items() if f >= from_frame}
    onset = None if st.stretch is None else st.stretch.onset(from_frame, at_frame)
    kept = {k for k in kf_ids if onset is not None and frames[k] < onset}
    kf_ids -= kept
    repaired, gap = {}, {}
    for k in sorted(kf_ids) if onset is not None else ():
        # delivered after the jump: this keyframe's instant under the new lag; a keyframe within
        # the lag of the jump, whose own instant's depth was never delivered, gets the nearest
        # (the first after the jump), good enough to pair pixels for a photometric alignment
        pair = st.stretch.repaired(k, max(frames[k] - lag_frames, onset))
        if pair is not None:
            (repaired if frames[k] - lag_frames >= onset else gap)[k] = pair
    entry = withdrawn(st, kf_ids, from_frame, at_frame)
    edges = []
    if repaired or gap:
        with st.clock("dense"):
            edges = repaired_edges(st, repaired, gap, min(frames[k] for k in kf_ids | kept))
    realigned(st, entry, edges, onset_frame=onset, kept=sorted(kept), repaired=sorted(repaired), photometric=sorted(gap))


def withdrawn(st: Stages, kf_ids: set[int], from_frame: int, at_frame: int) -> dict:
    """The dense edges of keyframes `kf_ids` (and their refined loops) out of the graph, the
    keyframes doubted (slam/pipeline/doubt.py `DenseWithdrawal`); the report entry."""
    with st.clock("backend"):
        entry = st.withdrawal.withdraw(st.map.graph, st.dense, kf_ids, st.closer.take_refined(kf_ids), from_frame, at_frame)
        st.map.doubt_depth(kf_ids)
    st.dense_edges -= entry["keyframe_edges"]
    return entry


def believed_chain(st: Stages, first_frame: int) -> dict:
    """kf_id -> the dense RGB-D image (None: forgotten, never kept) of every keyframe from frame
    `first_frame` on, and of the newest one before it whose image is kept (of the 4 newest)."""
    frames = st.map.keyframe_frames
    chain = {k: st.dense.kept_image(k) for k in sorted(frames) if frames[k] >= first_frame}
    for k in sorted((k for k in frames if frames[k] < first_frame), reverse=True)[:4]:
        img = st.dense.kept_image(k)
        if img is not None:
            chain[k] = img
            break
    return chain


def realigned(st: Stages, entry: dict, edges: list, **report) -> None:
    """After a withdrawal: the dense edges aligned again enter the graph (and the withdrawal's
    ledger), the report entry is completed, and the loop closer learns that the graph moved."""
    if edges:
        with st.clock("backend"):
            st.dense_edges += st.map.add_edges(edges)
        st.withdrawal.note_keyframe(None, None, edges)
    entry.update(**report, repaired_edges=len(edges))
    st.closer.loop_edges -= entry["loop_edges"]
    st.closer.graph_moved()


def repaired_edges(st: Stages, repaired: dict, gap: dict, first_frame: int) -> list:
    """Dense edges of the re-paired keyframes (kf_id -> colour, depth at the dense scale; the
    keyframes from frame `first_frame` on, and the newest believed one before, are the chain),
    each aligned with the newest keyframe before it whose depth is believed (kept, or re-paired)
    from the graph's relative pose; the re-paired keyframes are aligned with again later. Each
    `gap` keyframe (colour, the nearest depth) is aligned photometrically with the believed ones
    on either side, warped by their depth."""
    from frontend.dense import dense_edge
    from slam.se3 import invert

    chain = believed_chain(st, first_frame)
    edges = []
    for k in sorted(repaired):
        chain[k] = st.dense.restore(k, *repaired[k])
        prev = sorted(a for a in chain if a < k and chain[a] is not None)
        if not prev:
            continue
        a = prev[-1]
        r = st.dense.align(chain[k], chain[a], invert(st.map.pose(a)) @ st.map.pose(k), loop=True)
        if r.ok:
            edges.append(dense_edge(a, k, r))
    for k in sorted(gap):
        edges += photometric_edges(st, k, st.dense.scaled_image(*gap[k]), chain)
    return edges


def photometric_edges(st: Stages, k: int, target, chain: dict) -> list:
    """Keyframe `k` (RGB-D image `target`, its depth only pairing pixels) aligned by the colour
    term alone with the believed keyframes on either side in `chain` (kf_id -> RGB-D image or
    None), their depth warping their pixels into it: dense edges k -> neighbour."""
    from frontend.dense import dense_edge
    from slam.se3 import invert

    edges = []
    for a in [max((a for a in chain if a < k and chain[a] is not None), default=None),
              min((a for a in chain if a > k and chain[a] is not None), default=None)]:
        if a is None:
            continue
        r = st.dense.align(chain[a], target, invert(st.map.pose(k)) @ st.map.pose(a), loop=True, colour_only=True)
        if r.ok:
            edges.append(dense_edge(k, a, r))
    return edges


def doubt_jump_gap(st: Stages, first: int, end: int, at_frame: int) -> None:
    """A lag rise seen as it happened (slam/pipeline/doubt.py `UnseenStretch.note_lag`): frames
    `first` .. `end` - 1 had no depth of their own instant, whatever their votes said. Keyframes
    made on them lose their dense edges and are aligned photometrically with their neighbours."""
    frames = st.map.keyframe_frames
    kf_ids = {int(k) for k, f in frames.items() if first <= f < end}
    targets = {k: st.dense.kept_image(k) for k in kf_ids}
    if not any(t is not None for t in targets.values()):
        return  # none aligned densely: nothing to take out
    entry = withdrawn(st, kf_ids, first, at_frame)
    chain = believed_chain(st, first)  # the gap's own keyframes forgotten now
    with st.clock("dense"):
        edges = [e for k in sorted(kf_ids) if targets[k] is not None for e in photometric_edges(st, k, targets[k], chain)]
    realigned(st, entry, edges, onset_frame=first, kept=[], repaired=[], photometric=sorted(kf_ids))


def note_depth_stream(st: Stages, frame, check) -> tuple[bool, tuple[int, int] | None]:
    """What the depth stream says about a lag change (slam/pipeline/doubt.py `UnseenStretch`):
    whether the frame has no lag evidence of its own (its depth's agreement with the last
    frame's is noted, where an unseen start or end would show), and the frames without depth of
    their own instant that a lag rise seen as it happens left (None: none). Every frame's
    delivered depth is compared with the last frame's delivered depth: where it jumped."""
    if st.stretch is None:
        return False, None
    unseen = not check.depth_lag_scored
    delivered, delivered_last = st.resync.delivered(frame.index), st.resync.delivered(frame.index - 1)
    with st.clock("odometry"):
        agree = st.odometry.prior_depth_agreement
        st.stretch.note_frame(frame.index, (agree(frame.depth_m), st.odometry.prior_depth_change()) if unseen else None)
        jump = np.nan if delivered is None or delivered_last is None else agree(delivered, delivered_last)
    return unseen, st.stretch.note_lag(frame.index, check.depth_lag_frames, check.depth_lag_scored, jump)


def stash_keyframe(st: Stages, kf) -> None:
    """A keyframe made without lag evidence: its colour and the depths delivered with its frame
    and the ones before, kept for re-pairing (slam/pipeline/doubt.py `UnseenStretch`)."""
    scaled = st.dense.scaled_frame(kf.frame_index)
    if scaled is None:
        return
    with st.clock("dense"):
        depths = {}
        for i in range(kf.frame_index - st.stretch.max_lag, kf.frame_index + 1):
            d = st.resync.delivered(i)
            if d is not None:
                depths[i] = st.dense.scaled_depth(d)
        st.stretch.note_keyframe(kf.kf_id, scaled[0], depths)


def reuse_edge(st: Stages, track) -> None:
    """The odometry switched to an earlier keyframe (frontend/reuse.py): the relative pose
    joins the two keyframes in the graph unless a factor already does."""
    e = track.reuse_edge
    if e is None or st.map.has_edge(e.from_kf, e.to_kf):
        return
    with st.clock("backend"):
        st.records.reuse_edges += st.map.add_edges([e])


def process_frame(st: Stages, item: ReadFrame, check, commit: Callable[[], ContextManager] = nullcontext) -> None:
    """One frame through every step; its `FrameRecord` is written once it is tracked. What the
    frame changes in the map and the records (its commit: the record, its keyframes with their
    semantics and loops, the edges) runs within `commit()` (the run's: a second signal waits
    for it, slam/pipeline/stop.py), so a stop leaves the map whole."""
    frame = item.frame
    if check.lag_unseen_from is not None and st.dense is not None and not st.resync.kept_since(check.lag_unseen_from):
        with commit():
            withdraw_dense(st, check.lag_unseen_from, frame.index, check.depth_lag_frames)
    unseen, gap = note_depth_stream(st, frame, check)
    if gap is not None:
        with commit():
            doubt_jump_gap(st, *gap, frame.index)
    track = tracking(st, item, check)
    if st.dense is not None:
        st.dense.remember_frame(frame.index, frame.rgb, frame.depth_m)
    with st.clock("semantics"):
        tracked = st.semantics.on_frame(frame, [kf.frame_index for kf in track.new_keyframes])
    with commit():
        st.records.frames.append(FrameRecord(int(frame.index), frame.stamp_s, track.kf_id, track.T_kf_cam, track.method))
        edges = {e.to_kf: e for e in track.edges}
        for kf in track.new_keyframes:
            keyframe(st, kf, track, edges.get(kf.kf_id))
            if unseen:
                stash_keyframe(st, kf)
            with st.clock("semantics"):
                st.semantics.on_keyframe(kf.kf_id, kf.frame_index)
            if st.recording is not None:
                st.recording.log_keyframe(kf.kf_id, kf.stamp_s, st.map.pose(kf.kf_id))
            st.closer.on_keyframe(kf, frame.stamp_s)
        reuse_edge(st, track)
        if st.dense is not None and st.config.dense.refine_frames and check.depth_trusted:
            dense_frame(st, frame, track)
    if st.recording is not None and track.T_kf_cam is not None:
        record_frame(st.recording, frame, tracked, st.map.pose(track.kf_id) @ track.T_kf_cam)


def bundle_adjust(
    graph, keyframes, colour: CameraIntrinsics, config: BundleConfig, depth_registered: bool, depth_noise: DepthNoiseConfig
) -> dict:
    """The final bundle adjustment: point tracks over the graph's keyframe pairs
    (frontend.tracks), then keyframes and points optimised with the pose graph; its report."""
    from frontend.tracks import build_tracks

    n = len(graph.keyframe_ids)
    if n > config.max_keyframes:
        return {"enabled": True, "skipped": f"{n} keyframes, over bundle.max_keyframes ({config.max_keyframes})"}
    t0 = time.perf_counter()
    tracks = build_tracks(keyframes, graph.poses(), graph.edge_pairs(), config, colour)
    t1 = time.perf_counter()
    try:
        out = graph.bundle_adjust(tracks, colour, config, depth_registered, depth_noise)
    except RuntimeError as exc:  # GTSAM: an indeterminate system; the pose graph's estimate stays
        out = {"failed": one_line(exc)}
    return {"enabled": True, "tracks": tracks.num_tracks, "observations": len(tracks), **out,
            "tracks_ms": round(1000 * (t1 - t0), 1), "optimise_ms": round(1000 * (time.perf_counter() - t1), 1)}


def optimisation(st: Stages, attempt) -> dict:
    """The run's end: the final batch optimisation (`backend.final_optimisation`) and bundle
    adjustment (`bundle.enabled`), each through `attempt(name, fn, default)` (the writer's: a
    failure is reported, not raised); the bundle adjustment's report."""
    config = st.config
    if config.backend.final_optimisation:
        with st.clock.counting("backend"):
            attempt("final optimisation", st.map.graph.optimise)
    if not config.bundle.enabled:
        return {"enabled": False}
    with st.clock.counting("backend"):
        return attempt("bundle adjustment", lambda: bundle_adjust(
            st.map.graph, st.map.keyframes, st.colour, config.bundle, st.source.depth_registered, config.depth_noise), {"enabled": False})
