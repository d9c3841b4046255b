"""An online binary visual vocabulary: ORB descriptors quantised to words that are created as the
robot sees new things, so no vocabulary file is needed.

Why online rather than a trained vocabulary shipped with the project (the DBoW2 way): a trained
tree needs a large, varied training set of images the project may redistribute (the 7-Scenes
frames may not be copied into the repository, and a vocabulary trained on the very frames it is
evaluated on would flatter the results); a small shipped vocabulary generalises poorly to other
scenes. An online vocabulary (as in iBoW-LCD / OBIndex) adapts to whatever scene is mapped and
works the same on bags, datasets and synthetic worlds. A word is the first descriptor that
founded it; a descriptor joins the nearest word within `radius_bits` (Hamming), else it founds a
new word. Revisited places reuse many of their words, but not all: on the long synthetic run
(benchmarks/long_run.py) about 175 words are founded per keyframe even in rooms already seen, so
the vocabulary grows with time too. Quantisation is exhaustive (OpenCV's Hamming brute force, in
chunks of `CHUNK_WORDS`: its matcher refuses 2^18 stored descriptors or more), fine for the
hundreds of thousands of words of a house-sized map over an hour; a larger map would want an LSH
or tree index and the pruning of words seen once.
"""

from __future__ import annotations

import cv2
import numpy as np


CHUNK_WORDS = 1 << 17  # words matched at once (OpenCV's BFMatcher refuses >= 2^18 train rows)


class OnlineVocabulary:
    """Binary words of 32-byte ORB descriptors, grown on demand."""

    def __init__(self, radius_bits: int, descriptor_bytes: int = 32) -> None:
        self.radius_bits = radius_bits
        self._words = np.zeros((1024, descriptor_bytes), dtype=np.uint8)
        self._size = 0
        self._matcher = cv2.BFMatcher(cv2.NORM_HAMMING)

    def __len__(self) -> int:
        return self._size

    @property
    def words(self) -> np.ndarray:
        return self._words[: self._size]

    def _append(self, descriptors: np.ndarray) -> np.ndarray:
        n = len(descriptors)
        while self._size + n > len(self._words):
            grown = np.zeros((2 * len(self._words), self._words.shape[1]), dtype=np.uint8)
            grown[: self._size] = self._words[: self._size]
            self._words = grown
        ids = np.arange(self._size, self._size + n)
        self._words[self._size : self._size + n] = descriptors
        self._size += n
        return ids

    def quantize(self, descriptors: np.ndarray, grow: bool = True) -> np.ndarray:
        """Word id of every descriptor (N,) int64; -1 for a descriptor without a word within the
        radius when `grow` is False, else such descriptors found new words."""
        descriptors = np.ascontiguousarray(descriptors, dtype=np.uint8)
        n = len(descriptors)
        ids = np.full(n, -1, dtype=np.int64)
        if n == 0:
            return ids
        if self._size > 0:
            best = np.full(n, np.inf)
            for start in range(0, self._size, CHUNK_WORDS):
                chunk = self._words[start : min(start + CHUNK_WORDS, self._size)]
                for m in self._matcher.match(descriptors, chunk):
                    if m.distance <= self.radius_bits and m.distance < best[m.queryIdx]:
                        best[m.queryIdx] = m.distance
                        ids[m.queryIdx] = start + m.trainIdx
        if grow:
            new = np.flatnonzero(ids < 0)
            if len(new):
                ids[new] = self._append(descriptors[new])
        return ids
