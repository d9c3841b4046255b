"""An online binary visual vocabulary: ORB descriptors quantised to words that are created as the
robot sees new things, so no vocabulary file is needed.

Why online rather than a trained vocabulary shipped with the project (the DBoW2 way): a trained
tree needs a large, varied training set of images the project may redistribute (the 7-Scenes
frames may not be copied into the repository, and a vocabulary trained on the very frames it is
evaluated on would flatter the results); a small shipped vocabulary generalises poorly to other
scenes. An online vocabulary (as in iBoW-LCD / OBIndex) adapts to whatever scene is mapped and
works the same on bags, datasets and synthetic worlds. A word is the first descriptor that
founded it; a descriptor joins the nearest word within `radius_bits` (Hamming), else it founds a
new word.

Revisited places reuse many of their words, but not all: on the long synthetic run
(benchmarks/long_run.py) about 175 words are founded per keyframe even in rooms already seen, so
the vocabulary grows with time. The nearest-word search therefore has two regimes:

- Exhaustive (frontend/hamming.py: FAISS's flat binary index) while the vocabulary has fewer
  than `index_min_words` words: exact, and cheap for the tens of thousands of words of a
  room-sized run (96 ms per 400 descriptors at 70,000 words on the AMD EPYC, where OpenCV's brute
  force took 430 ms, and linear in the words).
- From `index_min_words` on, a FAISS binary HNSW graph (`faiss.IndexBinaryHNSW`, built once from
  all words at the switch, then grown word by word): about 15 ms per keyframe's 400 descriptors at
  500,000 words against 570 ms exhaustive, and nearly flat in the words (logarithmic). It is
  approximate: on real ORB descriptors (7-Scenes + synthetic, 500,000 words) with `ef_search`
  64 it finds a word within the radius for 95 % of the descriptors that have one (the rest found
  new words), the very nearest word for 79 % (89 % at the same distance); it never returns a word
  beyond the radius, since the distance it returns is the true Hamming distance.

FAISS runs one thread (`faiss.omp_set_num_threads(1)`, set by frontend/hamming.py) so graph
construction is reproducible and does not compete with the pipeline's other stages.
"""

from __future__ import annotations

import faiss
import numpy as np

from frontend.hamming import nearest


class OnlineVocabulary:
    """Binary words of 32-byte ORB descriptors, grown on demand; exhaustive search below
    `index_min_words` words, a FAISS binary HNSW index from there on (0: always the index)."""

    def __init__(
        self,
        radius_bits: int,
        descriptor_bytes: int = 32,
        index_min_words: int = 1 << 16,
        hnsw_neighbours: int = 16,
        hnsw_ef_search: int = 64,
        hnsw_ef_construction: int = 40,
    ) -> None:
        self.radius_bits = radius_bits
        self._words = np.zeros((1024, descriptor_bytes), dtype=np.uint8)
        self._size = 0
        self.index_min_words = index_min_words
        self._hnsw_params = (hnsw_neighbours, hnsw_ef_search, hnsw_ef_construction)
        self._index: faiss.IndexBinaryHNSW | None = None

    def __len__(self) -> int:
        return self._size

    @property
    def words(self) -> np.ndarray:
        return self._words[: self._size]

    @property
    def indexed(self) -> bool:
        """True once the search goes through the HNSW index (the vocabulary passed `index_min_words`)."""
        return self._index is not None

    def _append(self, descriptors: np.ndarray) -> np.ndarray:
        n = len(descriptors)
        while self._size + n > len(self._words):
            grown = np.zeros((2 * len(self._words), self._words.shape[1]), dtype=np.uint8)
            grown[: self._size] = self._words[: self._size]
            self._words = grown
        ids = np.arange(self._size, self._size + n)
        self._words[self._size : self._size + n] = descriptors
        self._size += n
        if self._index is not None:
            self._index.add(descriptors)  # FAISS ids are insertion order: the same as ours
        elif self._size >= self.index_min_words:
            self._build_index()
        return ids

    def load_words(self, words: np.ndarray) -> None:
        """Start from the words of a saved map (id order), replacing any; the HNSW index is
        built when they reach `index_min_words`."""
        words = np.ascontiguousarray(words, dtype=np.uint8).reshape(-1, self._words.shape[1])
        self._words = np.zeros((max(1024, 2 * len(words)), words.shape[1]), dtype=np.uint8)
        self._words[: len(words)] = words
        self._size = len(words)
        self._index = None
        if self._size >= self.index_min_words:
            self._build_index()

    def _build_index(self) -> None:
        neighbours, ef_search, ef_construction = self._hnsw_params
        index = faiss.IndexBinaryHNSW(8 * self._words.shape[1], neighbours)
        index.hnsw.efConstruction = ef_construction
        index.hnsw.efSearch = ef_search
        index.add(np.ascontiguousarray(self.words))
        self._index = index

    def _nearest_exhaustive(self, descriptors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        distance_bits, ids = nearest(descriptors, self.words, k=1)
        return ids[:, 0], distance_bits[:, 0]

    def _nearest_indexed(self, descriptors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        distance_bits, ids = self._index.search(descriptors, 1)
        return ids[:, 0].astype(np.int64), distance_bits[:, 0].astype(np.int64)

    def quantize(self, descriptors: np.ndarray, grow: bool = True) -> np.ndarray:
        """Word id of every descriptor (N,) int64; -1 for a descriptor without a word within the
        radius when `grow` is False, else such descriptors found new words."""
        descriptors = np.ascontiguousarray(descriptors, dtype=np.uint8)
        n = len(descriptors)
        ids = np.full(n, -1, dtype=np.int64)
        if n == 0:
            return ids
        if self._size > 0:
            search = self._nearest_indexed if self._index is not None else self._nearest_exhaustive
            nearest, distance_bits = search(descriptors)
            ok = (nearest >= 0) & (distance_bits <= self.radius_bits)
            ids[ok] = nearest[ok]
        if grow:
            new = np.flatnonzero(ids < 0)
            if len(new):
                ids[new] = self._append(descriptors[new])
        return ids
