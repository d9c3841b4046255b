"""Exact nearest neighbours of binary (ORB) descriptors by Hamming distance: FAISS's flat binary
index, on one thread.

It replaces OpenCV's brute-force matcher on the frame's path (frame-to-keyframe matching, loop
verification, the vocabulary's exhaustive regime): the same integer distances and the same
indices (ties go to the lower train index in both, checked on descriptor sets built to tie), at
about a seventh of the CPU time here (1000 x 700 descriptors, k = 2: 1.6 ms against 12 ms on
the AMD EPYC, and OpenCV spent it on both cores, taking the second from the read-ahead thread
that extracts the next frame's ORB). One FAISS thread: the distances are integers, so the thread
count cannot change a result, only whom the cores go to.
"""

from __future__ import annotations

import faiss
import numpy as np

faiss.omp_set_num_threads(1)


def nearest(query: np.ndarray, train: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The `k` nearest `train` rows of every `query` row (both (N, B) uint8, B bytes): (distances
    in bits (Nq, k) int64, train indices (Nq, k) int64), nearest first; index -1 where `train` has
    fewer than `k` rows."""
    query = np.ascontiguousarray(query, dtype=np.uint8)
    train = np.ascontiguousarray(train, dtype=np.uint8)
    if len(query) == 0:
        return np.zeros((0, k), np.int64), np.zeros((0, k), np.int64)
    index = faiss.IndexBinaryFlat(8 * train.shape[1])
    index.add(train)
    distance_bits, ids = index.search(query, k)
    return distance_bits.astype(np.int64), ids.astype(np.int64)
