"""Bag-of-words place recognition over keyframes: an inverted index, TF-IDF weighting, the L1
score of DBoW2, normalisation by the score against the most recent keyframes, no candidates from
the last seconds, islands of neighbouring keyframes and temporal consistency over consecutive
queries (Galvez-Lopez & Tardos, "Bags of binary words for fast place recognition", 2012).

IDF is computed at query time from the current document frequencies, so the online vocabulary's
new words are weighted correctly as the map grows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam.config import LoopsConfig


@dataclass(frozen=True)
class Candidate:
    """A place-recognition candidate for `query_kf`: `match_kf` with normalised score `score`."""

    query_kf: int
    match_kf: int
    score: float  # BoW score / reference score against recent keyframes, ratio
    raw_score: float  # L1 TF-IDF score in [0, 1]
    island: tuple[int, int]  # first and last keyframe id of the island


@dataclass(frozen=True)
class Island:
    """Candidates with neighbouring keyframe ids; `score` is the sum of their scores."""

    span: tuple[int, int]
    score: float
    candidates: tuple[Candidate, ...]


class BowDatabase:
    """Keyframe documents (word histograms) with an inverted index word -> keyframe rows."""

    def __init__(self, config: LoopsConfig) -> None:
        self.config = config
        self._kf_ids: list[int] = []
        self._stamps_s: list[float] = []
        self._words: list[np.ndarray] = []  # unique word ids per document
        self._tf: list[np.ndarray] = []  # term frequencies per document (sum 1)
        self._postings: list[list[int]] = []  # word id -> document rows
        self._df = np.zeros(0, dtype=np.int64)  # documents containing each word

    def __len__(self) -> int:
        return len(self._kf_ids)

    @staticmethod
    def histogram(word_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w, counts = np.unique(word_ids[word_ids >= 0], return_counts=True)
        return w, counts / max(counts.sum(), 1)

    def _ensure(self, max_word: int) -> None:
        if max_word >= len(self._df):
            extra = max_word + 1 - len(self._df)
            self._df = np.concatenate([self._df, np.zeros(extra, dtype=np.int64)])
            self._postings.extend([] for _ in range(extra))

    def add(self, kf_id: int, stamp_s: float, word_ids: np.ndarray) -> None:
        self.add_document(kf_id, stamp_s, *self.histogram(np.asarray(word_ids)))

    def add_document(self, kf_id: int, stamp_s: float, w: np.ndarray, tf: np.ndarray) -> None:
        """Add a keyframe's document as (unique word ids, their term frequencies): `add`'s
        histogram, or one read back from a saved map."""
        w, tf = np.asarray(w, np.int64), np.asarray(tf, np.float64)
        row = len(self._kf_ids)
        if len(w):
            self._ensure(int(w.max()))
        self._kf_ids.append(kf_id)
        self._stamps_s.append(stamp_s)
        self._words.append(w)
        self._tf.append(tf)
        for word in w:
            self._postings[word].append(row)
        self._df[w] += 1

    def documents(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Every keyframe's document: kf id -> (unique word ids, term frequencies)."""
        return {k: (w, tf) for k, w, tf in zip(self._kf_ids, self._words, self._tf)}

    def _idf(self, words: np.ndarray) -> np.ndarray:
        n_docs = len(self._kf_ids) + 1  # the query counts as a document
        df = np.zeros(len(words))
        inside = words < len(self._df)
        df[inside] = self._df[words[inside]]
        return np.log(n_docs / (df + 1.0))

    def _weights(self, words: np.ndarray, tf: np.ndarray) -> np.ndarray:
        v = tf * self._idf(words)
        s = v.sum()
        return v / s if s > 0 else v

    def scores(self, word_ids: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """L1 score (sum of min of the L1-normalised TF-IDF vectors) of a query against `rows`."""
        qw, qtf = self.histogram(np.asarray(word_ids))
        out = np.zeros(len(rows))
        if len(qw) == 0 or len(rows) == 0:
            return out
        qv = self._weights(qw, qtf)
        for k, r in enumerate(rows):
            w, tf = self._words[r], self._tf[r]
            v = self._weights(w, tf)
            common, iq, ic = np.intersect1d(qw, w, assume_unique=True, return_indices=True)
            if len(common):
                out[k] = float(np.minimum(qv[iq], v[ic]).sum())
        return out

    def _common_words(self, qw: np.ndarray) -> np.ndarray | None:
        """Inverted index: how many of the query's (unique) words each document shares, or None
        when no document shares any."""
        if not self._kf_ids or len(qw) == 0:
            return None
        known = qw[qw < len(self._postings)]
        lists = [self._postings[w] for w in known if self._postings[w]]
        if not lists:
            return None
        return np.bincount(np.concatenate([np.asarray(p, dtype=np.int64) for p in lists]), minlength=len(self._kf_ids))

    def rank(self, word_ids: np.ndarray, min_common_words: float, top: int) -> list[Candidate]:
        """The `top` keyframes with the best raw L1 score against a frame, best first, among
        those sharing at least `min_common_words` of its words: relocalisation, where there is
        no recent keyframe to normalise by and every keyframe (recent ones too) may match."""
        qw, _ = self.histogram(np.asarray(word_ids))
        common = self._common_words(qw)
        if common is None:
            return []
        rows = np.flatnonzero(common >= max(min_common_words * len(qw), 1))
        if len(rows) == 0:
            return []
        raw = self.scores(word_ids, rows)
        best = np.argsort(-raw, kind="stable")[:top]
        return [
            Candidate(-1, int(self._kf_ids[rows[b]]), float(raw[b]), float(raw[b]), (int(self._kf_ids[rows[b]]),) * 2)
            for b in best
        ]

    def query(self, kf_id: int, stamp_s: float, word_ids: np.ndarray, exempt_kfs: frozenset[int] = frozenset()) -> list[Island]:
        """Islands of candidates for a new keyframe (not yet added), best island first, each
        island's candidates best first; empty when none qualifies. `exempt_kfs` may be
        candidates even when recent (keyframes of another map segment: no odometry joins them
        to the query, so a recent one is no trivial match)."""
        c = self.config
        if not self._kf_ids:
            return []
        qw, _ = self.histogram(np.asarray(word_ids))
        if len(qw) == 0:
            return []
        # reference: best score against the most recent keyframes (they are never candidates)
        recent = np.arange(max(len(self._kf_ids) - c.normalization_keyframes, 0), len(self._kf_ids))
        ref = float(self.scores(word_ids, recent).max()) if len(recent) else 0.0
        if ref < c.min_reference_score:
            return []
        common = self._common_words(qw)
        if common is None:
            return []
        stamps = np.asarray(self._stamps_s)
        old = stamps < stamp_s - c.exclude_recent_s
        if exempt_kfs:
            old |= np.isin(np.asarray(self._kf_ids), np.fromiter(exempt_kfs, dtype=np.int64))
        eligible = (common >= c.min_common_words * len(qw)) & old
        rows = np.flatnonzero(eligible)
        if len(rows) == 0:
            return []
        raw = self.scores(word_ids, rows)
        norm = raw / ref
        keep = norm >= c.min_normalized_score
        rows, raw, norm = rows[keep], raw[keep], norm[keep]
        if len(rows) == 0:
            return []
        ids = np.asarray(self._kf_ids)[rows]
        order = np.argsort(ids)
        ids, raw, norm = ids[order], raw[order], norm[order]
        # islands of neighbouring keyframe ids; the island's score is the sum of its members'
        islands: list[Island] = []
        start = 0
        for k in range(1, len(ids) + 1):
            if k == len(ids) or ids[k] - ids[k - 1] > c.island_keyframes:
                members = sorted(range(start, k), key=lambda m: -norm[m])
                span = (int(ids[start]), int(ids[k - 1]))
                cands = tuple(Candidate(kf_id, int(ids[m]), float(norm[m]), float(raw[m]), span) for m in members)
                islands.append(Island(span, float(norm[start:k].sum()), cands))
                start = k
        islands.sort(key=lambda isl: -isl.score)
        return islands


class TemporalConsistency:
    """An island counts only after `required` consecutive queries found overlapping islands
    (each grown by `island_keyframes` ids). Several islands are followed at once, so a query
    that revisits two places (the start and a middle pass) can close both."""

    def __init__(self, required: int, island_keyframes: int) -> None:
        self.required = required
        self.margin = island_keyframes
        self._previous: list[tuple[tuple[int, int], int]] = []

    def update(self, islands: list[Island]) -> list[Island]:
        """The islands of this query that are temporally consistent, in the order given."""
        current: list[tuple[tuple[int, int], int]] = []
        consistent: list[Island] = []
        for isl in islands:
            a, b = isl.span
            count = 1 + max(
                (n for (pa, pb), n in self._previous if a <= pb + self.margin and b >= pa - self.margin), default=0
            )
            current.append((isl.span, count))
            if count >= self.required:
                consistent.append(isl)
        self._previous = current
        return consistent
