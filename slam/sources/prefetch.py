"""Frames decoded ahead by a background thread, so decoding overlaps the processing of the
frame before on the machine's second core (image decoding in OpenCV and the numpy depth
conversion release the GIL).

`Prefetched(frames, depth)` is an iterator over the same items in the same order. The source
iterator runs only in the reader thread. An exception it raises is re-raised by `__next__` at
the position where it happened, after the frames before it, so a run stops at the same frame
as without read-ahead. `close()` stops the reader after the frame it is decoding and closes the
source iterator in the reader thread; the pipeline calls it whenever its frame loop ends. The
reader is not a daemon thread, so the process never exits while it is inside a decoder; it
stops by itself when the main thread ends without calling `close()`.
"""

from __future__ import annotations

import queue
import signal
import threading
from typing import Iterator, TypeVar

T = TypeVar("T")

_FRAME, _END, _ERROR = 0, 1, 2


class Prefetched(Iterator[T]):
    """Iterate `frames` with up to `depth` items decoded ahead by one reader thread."""

    def __init__(self, frames: Iterator[T], depth: int) -> None:
        if depth < 1:
            raise ValueError(f"read-ahead depth must be at least 1, not {depth}")
        self._frames = frames
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._done = False
        # not a daemon: the interpreter waits for it at exit instead of killing it inside
        # OpenCV's C++ decoder (which aborts the process: "terminate called without an active
        # exception"); it stops by itself once the main thread has ended
        self._thread = threading.Thread(target=self._read, name="frame-reader", daemon=False)
        self._thread.start()

    def _stopped(self) -> bool:
        """close() was called, or the main thread is gone (the interpreter is exiting)."""
        return self._stop.is_set() or not threading.main_thread().is_alive()

    def _put(self, item: tuple) -> bool:
        """Queue `item` unless stopped meanwhile; whether it was queued."""
        while not self._stopped():
            try:
                self._queue.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def _read(self) -> None:
        if hasattr(signal, "pthread_sigmask"):  # Ctrl-C and SIGTERM are the main thread's (its
            # handlers run there anyway); they must not interrupt a decoder's system call here
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            for item in self._frames:
                if self._stopped() or not self._put((_FRAME, item)):
                    return
            self._put((_END, None))
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer, raised there
            self._put((_ERROR, exc))
        finally:
            close = getattr(self._frames, "close", None)
            if close is not None:
                close()

    def __iter__(self) -> "Prefetched[T]":
        return self

    def __next__(self) -> T:
        if self._done:
            raise StopIteration
        kind, value = self._queue.get()
        if kind == _FRAME:
            return value
        self._done = True
        if kind == _ERROR:
            raise value
        raise StopIteration

    def close(self) -> None:
        """Stop reading ahead; frames already decoded are dropped. Does not wait: the reader
        stops after the frame it is decoding, so a second Ctrl-C cannot land in a join here."""
        self._stop.set()
        self._done = True
        while True:
            try:
                self._queue.get_nowait()
            except queue.Empty:
                break


def prefetched(frames: Iterator[T], depth: int) -> Iterator[T]:
    """`frames` read ahead by `depth` frames in a background thread; `frames` itself when
    `depth` is 0."""
    return frames if depth <= 0 else Prefetched(frames, depth)
