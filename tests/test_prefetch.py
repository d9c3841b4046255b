"""Frames read ahead by a background thread (slam/sources/prefetch.py)."""

from __future__ import annotations

import threading
import time

import pytest

from slam.sources.prefetch import Prefetched, prefetched


def test_same_items_in_the_same_order_from_another_thread():
    readers = set()

    def frames():
        for i in range(50):
            readers.add(threading.current_thread().name)
            yield i

    assert list(Prefetched(frames(), 3)) == list(range(50))
    assert readers == {"frame-reader"}


def test_an_error_of_the_source_comes_after_the_frames_before_it():
    def frames():
        yield from range(5)
        raise OSError("frame-000005.depth.png: truncated PNG")

    got = []
    it = Prefetched(frames(), 2)
    with pytest.raises(OSError, match="frame-000005.depth.png"):
        for i in it:
            got.append(i)
    assert got == [0, 1, 2, 3, 4]
    with pytest.raises(StopIteration):  # and then nothing more
        next(it)


def test_close_stops_the_reader_and_closes_the_source():
    read, closed = [], threading.Event()

    def frames():
        try:
            for i in range(10_000):
                read.append(i)
                yield i
        finally:
            closed.set()

    it = Prefetched(frames(), 4)
    assert [next(it) for _ in range(3)] == [0, 1, 2]
    it.close()
    assert closed.wait(5.0)
    it._thread.join(5.0)
    assert not it._thread.is_alive()
    n = len(read)
    time.sleep(0.05)
    assert len(read) == n <= 3 + 4 + 2  # read at most the queue's depth ahead, then stopped
    with pytest.raises(StopIteration):
        next(it)


def test_depth_zero_is_the_source_itself():
    src = iter(range(3))
    assert prefetched(src, 0) is src
    with pytest.raises(ValueError):
        Prefetched(iter(()), 0)
