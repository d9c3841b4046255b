"""What a run did, as typed records: one per frame, per keyframe, per verified loop candidate.

The loop of `run_pipeline` appends them as it goes; `slam/pipeline/outputs.py` writes every
output file from them (trajectory.tum and groundtruth.tum from the frame records, keyframes.tum
from the keyframe records and the graph, loops.csv and report.json's "loops" from the loop
records). A frame's pose is kept relative to its keyframe, so the trajectory written at the end
follows the loop-closed graph: T_world_cam(frame) = T_world_kf(optimised) @ T_kf_cam(frame).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from backend.loop_gate import LoopDecision
from slam.types import StrEnum, TrackMethod

LOOPS_CSV_HEADER = "query_stamp,match_stamp,score,inliers,accepted"


@dataclass(frozen=True)
class FrameRecord:
    """One processed frame: its pose `T_kf_cam` (None when lost) relative to keyframe `kf_id`."""

    frame_index: int
    stamp_s: float
    kf_id: int  # -1 before the first keyframe
    T_kf_cam: np.ndarray | None
    method: TrackMethod


class LoopSource(StrEnum):
    """Where a verified loop candidate came from (slam/pipeline/loop_closing.py)."""

    BOW = "bag of words"  # the detector's candidate for a new keyframe
    EXPANSION = "expansion"  # the match's neighbours, after the previous keyframe closed a loop
    BACKWARD = "backward expansion"  # the match's neighbours for the keyframe before, by projection from the loop's pose
    MERGE = "merge confirmation"  # neighbours of a loop held between two map segments
    SEAM = "merge seam"  # after a merge, keyframes of the two segments that the merged poses put near each other


@dataclass
class LoopRecord:
    """One geometrically verified loop candidate, passed or not, and what the graph decided.
    `decision` is None when geometry failed (`verification` says why). `accepted`, `reason` and
    `merge_pending` change once, when a loop held between two segments is confirmed later."""

    query_kf: int
    match_kf: int
    query_frame: int | None
    match_frame: int | None
    query_stamp_s: float
    match_stamp_s: float
    score: float
    inliers: int
    verification: str  # frontend/loops.py VerificationReason
    source: LoopSource = LoopSource.BOW
    decision: LoopDecision | None = None  # the graph's (None when geometry failed)
    accepted: bool = False
    reason: str = ""
    merge_pending: bool | None = None  # None: never held; True while held; False once confirmed

    @property
    def verified(self) -> bool:
        """Geometry passed, so the graph was offered the constraint."""
        return self.decision is not None

    def confirm(self, reason: str) -> None:
        """The held loop between two segments is accepted with a later one."""
        self.accepted, self.merge_pending, self.reason = True, False, reason

    def candidate_entry(self) -> dict:
        """report.json loops.candidates[]."""
        return {"query_kf": self.query_kf, "match_kf": self.match_kf, "query_frame": self.query_frame,
                "match_frame": self.match_frame, "score": round(float(self.score), 4), "inliers": int(self.inliers),
                "result": self.verification}

    def decision_entry(self) -> dict:
        """report.json loops.decisions[] (only for a verified candidate)."""
        entry = {"query_kf": self.query_kf, "match_kf": self.match_kf, "query_frame": self.query_frame,
                 "match_frame": self.match_frame, "score": round(self.score, 4), "inliers": self.inliers,
                 "accepted": bool(self.accepted), "reason": self.reason}
        if self.merge_pending is not None:
            entry["merge_pending"] = self.merge_pending
        return entry

    def csv_row(self) -> str:
        """loops.csv (LOOPS_CSV_HEADER)."""
        return (f"{self.query_stamp_s:.6f},{self.match_stamp_s:.6f},{float(self.score):.6f},{int(self.inliers)},"
                f"{'true' if self.accepted else 'false'}")


@dataclass
class RunRecords:
    """Everything a run recorded, in order."""

    frames: list[FrameRecord] = field(default_factory=list)
    loops: list[LoopRecord] = field(default_factory=list)  # appended by the LoopCloser, in the order verified
    reuse_edges: int = 0  # reuse edges that entered the graph (a keyframe pair without a factor yet)

    def frames_by(self, method: str) -> list[int]:
        """Positions (in `frames`) of the frames tracked by `method`."""
        return [i for i, f in enumerate(self.frames) if f.method == method]

    def method_counts(self) -> dict[str, int]:
        """Frames by tracking method, every method listed."""
        return {m.value: sum(f.method == m for f in self.frames) for m in TrackMethod}
