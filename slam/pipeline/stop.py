"""Stopping a run early: signals, the frame under way, report.json's "stopped" section.

SIGINT/SIGTERM ask the run to stop at the next frame boundary, so no frame is left half
processed; a second signal stops at once, except within a frame's commit (its record, its
keyframes into the map, their loops: `StopOnSignal.shielded`), which it lets end first, so the map
is never left half changed. Either way every output is still written for the
frames processed, and `run_pipeline` then raises `RunStopped` (the CLI turns it into exit status
130, 143, 2 or 1).
"""

from __future__ import annotations

import signal
import sys
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, Sequence

from slam.errors import InputError
from slam.pipeline.records import FrameRecord
from slam.types import StrEnum


class StopReason(StrEnum):
    """Why a run ended (report.json stopped.reason)."""

    END = "end of input"
    SIGINT = "SIGINT"
    SIGTERM = "SIGTERM"
    EXCEPTION = "exception"  # a stage or the source failed


STOP_EXIT_STATUS = {StopReason.SIGINT: 130, StopReason.SIGTERM: 143, StopReason.EXCEPTION: 1}  # exit status of `slam run`


class Terminated(BaseException):
    """A second SIGTERM during a run: stop at once (the first one stops at the next frame boundary)."""


class RunStopped(Exception):
    """The run stopped before the end of its input; raised by `run_pipeline` after everything
    estimated so far was written. `stopped` is report.json's "stopped" section (reason "SIGINT",
    "SIGTERM" or "exception", frame_index, stamp_s, stage, message); an exception's cause is
    chained as `__cause__`."""

    def __init__(self, summary: str, stopped: dict, out: Path) -> None:
        self.summary = summary
        self.stopped = stopped
        self.out = Path(out)
        self.reason: str = stopped["reason"]
        self.frame_index: int | None = stopped["frame_index"]
        super().__init__(self.line())

    def line(self) -> str:
        where = "before the first frame" if self.frame_index is None else f"at frame {self.frame_index}"
        return f"stopped {where} ({self.reason}): outputs written to {self.out}"

    @property
    def exit_status(self) -> int:
        """130 (SIGINT), 143 (SIGTERM), 2 (bad input met mid-run), 1 (any other exception)."""
        if self.reason == StopReason.EXCEPTION and isinstance(self.__cause__, InputError):
            return 2
        return STOP_EXIT_STATUS[self.reason]


def stop_of(exc: BaseException) -> tuple[StopReason, BaseException]:
    """The (reason, exception) of a frame loop ended by `exc`: a second Ctrl-C (or SIGINT with
    another handler in charge), a second SIGTERM, or a stage or the source failing."""
    if isinstance(exc, KeyboardInterrupt):
        return StopReason.SIGINT, exc
    if isinstance(exc, Terminated):
        return StopReason.SIGTERM, exc
    return StopReason.EXCEPTION, exc


def one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class StopOnSignal:
    """SIGINT/SIGTERM during a run ask it to stop at the next frame boundary, so no frame is left
    half processed; a second signal stops at once (KeyboardInterrupt / Terminated), or, within a
    `shielded` block, when the block ends (a third one at once). Once the frames are over (`frames_over`: the results
    are being written) the first signal is only noted, the next aborts. Installed only in the main
    thread (signals reach no other); `restore` puts the previous handlers back. The stage running
    now is the `clock`'s (slam/pipeline/clock.py)."""

    def __init__(self, clock) -> None:
        self.signal_name: StopReason | None = None  # SIGINT or SIGTERM once one arrived
        self.stage_at_signal: str | None = None
        self._clock = clock
        self._previous: dict[int, object] = {}
        self._writing = False  # the frames are over: the results are being written
        self._noted_while_writing = False
        self._shield_depth = 0
        self._deferred: StopReason | None = None  # a second signal met within a shielded block

    @property
    def stage(self) -> str:
        return self._clock.stage

    def install(self) -> "StopOnSignal":
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    previous = signal.signal(sig, self._handle)
                except (ValueError, OSError):
                    continue
                self._previous[sig] = signal.SIG_DFL if previous is None else previous
        return self

    def restore(self) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        self._previous.clear()

    @contextmanager
    def shielded(self) -> Iterator[None]:
        """A block a second signal does not cut (a frame's commit: what it changes in the map and
        the records): the stop is raised when the block ends."""
        self._shield_depth += 1
        try:
            yield
        finally:
            self._shield_depth -= 1
        if self._shield_depth == 0 and self._deferred is not None:
            reason, self._deferred = self._deferred, None
            _raise_stop(reason)

    def frames_over(self) -> None:
        """The frame loop has ended: signals from now on are met while the results are written."""
        self._writing = True

    def _handle(self, signum: int, _frame) -> None:
        name = StopReason.SIGINT if signum == signal.SIGINT else StopReason.SIGTERM
        if self._writing:
            if not self._noted_while_writing:
                self._noted_while_writing = True
                print(f"{name}: writing the results, please wait (again to abort)", file=sys.stderr)
                return
        elif self.signal_name is None:
            self.signal_name, self.stage_at_signal = name, self.stage
            print(f"{name}: stopping after this frame and writing the results (again to stop at once)", file=sys.stderr)
            return
        elif self._shield_depth and self._deferred is None:  # a third one cuts the block too
            self._deferred = name
            print(f"{name}: stopping once this frame's map update is done (again to stop at once)", file=sys.stderr)
            return
        self._deferred = None
        _raise_stop(name)


def _raise_stop(reason: StopReason) -> None:
    """Stop at once: KeyboardInterrupt for SIGINT, Terminated for SIGTERM (`stop_of` reads them back)."""
    if reason == StopReason.SIGINT:
        raise KeyboardInterrupt
    raise Terminated


def keep_frame_under_way(frames_done: int, frames: Sequence[FrameRecord], in_graph: Callable[[int], bool]) -> bool:
    """After a stop: whether the frame under way (one past the `frames_done` finished ones) is
    kept. A frame stopped half way (a second signal, an exception) is kept when its record was
    written (`frames` has one more than `frames_done`) and the keyframe it is tracked against is
    in the graph: that keyframe may be the frame itself, and keyframes.tum never lists a
    keyframe whose frame trajectory.tum lacks. Only its remaining stages (loops, ...) are skipped
    then. Otherwise it leaves nothing behind."""
    if len(frames) != frames_done + 1:
        return False
    return bool(in_graph(frames[-1].kf_id))


def stopped_section(stop: tuple[str, BaseException | None] | None, stopper: StopOnSignal, kept_under_way: bool,
                    last: tuple[int, float] | None) -> dict:
    """report.json's "stopped": `stop` is (reason, exception or None) of an early stop, None at
    the end of the input; `last` the (frame index, stamp s) of the last frame kept."""
    if stop is None or stop[1] is None:
        message = ""
    elif stopper.signal_name is not None and isinstance(stop[1], (KeyboardInterrupt, Terminated)):
        message = f"a second {stop[0]}: stopped at once, " + (
            "the rest of the frame under way skipped" if kept_under_way else "the frame under way dropped")
    else:
        message = one_line(stop[1])
    return {
        "completed": stop is None,
        "reason": StopReason.END if stop is None else stop[0],
        "message": message,
        "frame_index": None if last is None else int(last[0]),
        "stamp_s": None if last is None else float(last[1]),
        "stage": None if stop is None else (stopper.stage_at_signal if stop[1] is None else stopper.stage),
    }
