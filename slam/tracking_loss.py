"""Tracking loss in the pipeline: relocalise lost frames against the keyframe database, else start a new map segment.

While the odometry is lost (it gives no pose) every frame with at least
`relocalisation.min_features` keypoints with depth is tried against all keyframes
(`LoopDetector.relocalise`: bag of words + the loop verification). A match is accepted only
when the pose it implies lies within `max_speed_m_s` x (time since the last pose) +
`prior_margin_m` of the last pose — a look-alike room elsewhere in the house fails this — and
when a neighbour of the matched keyframe (`confirm_neighbours` on each side) verifies the frame
too, matched by projection from the pose the match implies, within `confirm_max_m` /
`confirm_max_deg` of it: a look-alike patch (the default walk's frame 165 after a 3 s blackout
fitted 42 inliers of keyframe 3 at a pose 53 cm and 72 deg off) verifies against one keyframe,
seldom against the views beside it. It then restarts the odometry at that frame, tied to the
matched keyframe by the verified pose. When
`timeout_s` has passed since the loss began without one, the frame starts a new map segment
instead; the graph is told where tracking was lost and how far the camera can have gone, which
bounds the merge that may later join the segments (backend/graph.py).

Each loss is an episode in report.json's "tracking" section: first frame, relocalisation tries,
outcome ("relocalised", "new segment", or "unresolved at end"), the frame that restarted it.
"""

from __future__ import annotations

import numpy as np

from slam.config import RelocalisationConfig
from slam.se3 import invert, rotation_angle_rad
from slam.types import OdometryEdge, TrackMethod


class TrackingLoss:
    """Watches the odometry's results frame by frame (`on_frame`) and restarts it when lost."""

    def __init__(self, config: RelocalisationConfig, odometry, detector, graph) -> None:
        self.config = config
        self._odometry = odometry
        self._detector = detector
        self._graph = graph
        self.episodes: list[dict] = []
        self._episode: dict | None = None  # the loss under way
        self._last_posed: tuple[int, np.ndarray, float] | None = None  # kf_id, T_kf_cam, stamp_s
        self.segment_start: dict | None = None  # of the last "segment" restart (`_segment_start`)
        self.unconfirmed = 0  # relocalisations no neighbour of their keyframe confirmed

    def on_frame(self, frame, feats, track, kf_frames: dict[int, int]):
        """The frame's track result, replaced by a restart ("reloc" or "segment") when the
        frame was lost and relocalises or has waited long enough."""
        if track.method == TrackMethod.LOST and self._graph.keyframe_ids:
            track = self._lost(frame, feats, track, kf_frames)
        if track.T_kf_cam is not None:
            self._last_posed = (track.kf_id, track.T_kf_cam, float(frame.stamp_s))
        return track

    def _reach(self, stamp_s: float) -> tuple[np.ndarray, float] | None:
        """(position of the last pose in the world, how far the camera can be from it now, m),
        or None when there is no bound."""
        if self.config.max_speed_m_s <= 0 or self._last_posed is None:
            return None
        kf, T, t = self._last_posed
        p = (self._graph.pose(kf) @ T)[:3, 3]
        return p, self.config.max_speed_m_s * (stamp_s - t) + self.config.prior_margin_m

    def _lost(self, frame, feats, track, kf_frames):
        from frontend.odometry import TrackResult

        c = self.config
        if self._episode is None:
            self._episode = {"first_frame": int(frame.index), "first_stamp_s": float(frame.stamp_s),
                             "relocalisation_tries": 0}
        ep = self._episode
        enough = feats.num_with_depth >= c.min_features
        reach = self._reach(frame.stamp_s)

        def plausible(v) -> bool:
            if reach is not None:
                p = (self._graph.pose(v.constraint.match_kf) @ v.constraint.T_match_query)[:3, 3]
                if float(np.linalg.norm(p - reach[0])) > reach[1]:
                    return False
            return self._confirmed(v, frame, feats)

        restart = None
        if c.enabled and enough:
            ep["relocalisation_tries"] += 1
            v = self._detector.relocalise(frame.index, frame.stamp_s, feats, c, plausible)
            if v is not None:
                lc = v.constraint
                restart = self._odometry.restart(frame, feats, OdometryEdge(lc.match_kf, -1, lc.T_match_query, lc.sigmas))
                ep.update(outcome="relocalised", match_kf=int(lc.match_kf), match_frame=kf_frames[lc.match_kf],
                          inliers=int(lc.inliers))
        if restart is None and enough and frame.stamp_s - ep["first_stamp_s"] >= c.timeout_s:
            restart = self._odometry.restart(frame, feats)
            ep["outcome"] = "new segment"
            self.segment_start = self._segment_start(frame.stamp_s)
        if restart is None:
            return track
        ep.update(last_frame=int(frame.index) - 1, restart_frame=int(frame.index),
                  duration_s=round(float(frame.stamp_s) - ep["first_stamp_s"], 3))
        self.episodes.append(ep)
        self._episode = None
        # a keyframe the odometry promoted before it lost track stays, with its edge
        return TrackResult(
            frame.index, frame.stamp_s, restart.kf_id, restart.T_kf_cam, restart.method, 0,
            track.new_keyframes + restart.new_keyframes, track.edges + restart.edges, restart.keyframe_reason,
        )

    def _confirmed(self, v, frame, feats) -> bool:
        """A relocalisation `v` of `frame` is confirmed by a neighbour of its matched keyframe
        (`confirm_neighbours` on each side, nearest first): the frame verifies against that
        keyframe too, matched by projection from the pose `v` implies, and that verified pose
        agrees with it. True when confirmation is off or the match has no neighbour."""
        c, lc = self.config, v.constraint
        if c.confirm_neighbours <= 0:
            return True
        T_world_frame = self._graph.pose(lc.match_kf) @ lc.T_match_query
        near = [lc.match_kf + s * d for d in range(1, c.confirm_neighbours + 1) for s in (-1, 1)]
        near = [k for k in near if self._graph.has_keyframe(k) and k in self._detector.keyframes]
        if not near:
            return True
        for k in near:
            T_pred = invert(self._graph.pose(k)) @ T_world_frame
            w = self._detector.verify_frame(frame.index, frame.stamp_s, feats, k, T_pred)
            if w.constraint is None:
                continue
            d = invert(T_pred) @ w.constraint.T_match_query
            if np.linalg.norm(d[:3, 3]) <= c.confirm_max_m and np.degrees(rotation_angle_rad(d)) <= c.confirm_max_deg:
                return True
        self.unconfirmed += 1
        return False

    def _segment_start(self, stamp_s: float) -> dict:
        """Where a new segment starting at `stamp_s` begins: the guess for its first keyframe
        (the last pose before the loss, T_world_cam), that pose as (keyframe id, T_kf_cam), and
        the largest distance the camera can be from it (None: no bound), m."""
        if self._last_posed is None:
            return {"guess": np.eye(4), "lost_from": None, "max_offset_m": None}
        kf, T, _ = self._last_posed
        reach = self._reach(stamp_s)
        return {"guess": self._graph.pose(kf) @ T, "lost_from": (kf, T), "max_offset_m": None if reach is None else reach[1]}

    def report(self, lost_frames: list[list[int]], kf_frames: dict[int, int], last_frame_index: int | None) -> dict:
        """report.json's "tracking" section."""
        graph, detector = self._graph, self._detector
        open_ = [] if self._episode is None else [dict(self._episode, outcome="unresolved at end", last_frame=last_frame_index)]
        return {
            "lost_frames": lost_frames,
            "lost_episodes": self.episodes + open_,
            "relocalisation": {
                "queries": detector.relocalisation_queries,
                "candidates_verified": detector.relocalisation_candidates,
                "implausible": detector.relocalisation_implausible,
                "unconfirmed": self.unconfirmed,
                "relocalised": sum(e.get("outcome") == "relocalised" for e in self.episodes),
            },
            "segments": [
                {"id": sid, "keyframes": len(kfs), "first_frame": kf_frames.get(kfs[0]), "last_frame": kf_frames.get(kfs[-1])}
                for sid, kfs in sorted(graph.segments().items())
            ],
            "merges": graph.merges,
            "cross_segment_landmark_links_skipped": graph.num_cross_segment_landmark_links_skipped,
        }
