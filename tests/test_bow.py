"""Bag-of-words place recognition and loop verification: the online vocabulary, retrieval on
real 7-Scenes frames (an image finds itself and its neighbours, an unrelated one is rejected),
temporal consistency, and PnP verification of a true and a false loop against ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from frontend.bow import BowDatabase, Island, TemporalConsistency
from frontend.features import FeatureExtractor
from frontend.loops import LoopDetector, verify_loop
from frontend.odometry import Keyframe
from slam.se3 import invert, rotation_angle_rad
from frontend.vocabulary import OnlineVocabulary
from slam.config import LoopsConfig, load_config
from slam.sources import open_dataset


def test_online_vocabulary_reuses_words():
    rng = np.random.default_rng(0)
    voc = OnlineVocabulary(radius_bits=40)
    d = rng.integers(0, 256, size=(100, 32), dtype=np.uint8)
    ids = voc.quantize(d)
    assert len(voc) == 100 and sorted(ids.tolist()) == list(range(100))  # random ones found words
    noisy = d.copy()
    noisy[:, :2] ^= 0x0F  # 8 bits flipped: still the same words
    assert np.array_equal(voc.quantize(noisy), ids) and len(voc) == 100
    other = rng.integers(0, 256, size=(5, 32), dtype=np.uint8)
    assert np.all(voc.quantize(other, grow=False) == -1) and len(voc) == 100
    many = rng.integers(0, 256, size=(3000, 32), dtype=np.uint8)  # growth past the first buffer
    assert len(np.unique(voc.quantize(many))) == 3000 and len(voc) == 3100


@pytest.fixture(scope="module")
def kitchen(redkitchen):
    """Keyframes every 10th frame of the first 400, plus frames 975 and 987 (the revisit) and 500."""
    wanted = set(range(0, 400, 10)) | {205, 500, 975, 987}
    cfg = load_config([], ["source.max_frames=988"])
    src = open_dataset(redkitchen, cfg)
    fe = FeatureExtractor(cfg.features, src.camera)
    kfs = {}
    for f in src:
        if f.index in wanted:
            kfs[f.index] = Keyframe(len(kfs), f.index, f.stamp_s, fe.extract(f.rgb, f.depth_m))
    return src, kfs


def _database(kfs, config, indices):
    voc = OnlineVocabulary(config.word_radius_bits)
    db = BowDatabase(config)
    for i in indices:
        kf = kfs[i]
        db.add(kf.kf_id, kf.stamp_s, voc.quantize(kf.features.descriptors[kf.features.strongest(config.bow_features)]))
    return voc, db


def test_bow_retrieval_on_real_frames(kitchen):
    src, kfs = kitchen
    cfg = LoopsConfig(exclude_recent_s=0.0)
    indices = list(range(0, 400, 10))
    voc, db = _database(kfs, cfg, indices)

    def words(i):
        f = kfs[i].features
        return voc.quantize(f.descriptors[f.strongest(cfg.bow_features)], grow=False)

    rows = np.arange(len(db))
    # an image finds itself, far above every other (not exactly 1: a descriptor may now be nearer
    # a word founded after it joined its first one)
    s = db.scores(words(200), rows)
    assert int(np.argmax(s)) == indices.index(200) and s[indices.index(200)] > 0.8
    others = np.delete(s, indices.index(200))
    assert others.max() < 0.5
    # a frame between two keyframes (205) retrieves its neighbours 200/210 first
    s = db.scores(words(205), rows)
    best = [indices[k] for k in np.argsort(-s)[:2]]
    assert set(best) <= {190, 200, 210, 220}
    # an unrelated image (noise texture) scores near zero against every keyframe and yields no candidate
    rng = np.random.default_rng(1)
    noise = rng.integers(0, 256, size=(480, 640, 3), dtype=np.uint8)
    fe = FeatureExtractor(load_config().features, src.camera)
    nf = fe.extract(noise, np.ones((480, 640), np.float32))
    nw = voc.quantize(nf.descriptors[nf.strongest(cfg.bow_features)], grow=False)
    assert db.scores(nw, rows).max() < 0.05
    assert db.query(999, 100.0, nw) == []


def test_query_excludes_recent_keyframes_and_normalises(kitchen):
    src, kfs = kitchen
    cfg = LoopsConfig(exclude_recent_s=5.0, normalization_keyframes=2)
    indices = list(range(0, 400, 10))
    voc, db = _database(kfs, cfg, indices)
    f = kfs[390].features
    w = voc.quantize(f.descriptors[f.strongest(cfg.bow_features)], grow=False)
    islands = db.query(1000, kfs[390].stamp_s + 1e-3, w)
    for isl in islands:
        for c in isl.candidates:
            assert kfs[indices[c.match_kf]].stamp_s < kfs[390].stamp_s - 5.0  # nothing from the last 5 s
            # normalised by the best score against the 2 most recent keyframes (380 and 390)
            ref = db.scores(w, np.array([len(db) - 2, len(db) - 1])).max()
            assert c.score == pytest.approx(c.raw_score / ref)
    # keyframes of another map segment may be candidates although recent (no odometry joins them)
    recent = frozenset(k.kf_id for i, k in kfs.items() if i in indices and k.stamp_s >= kfs[390].stamp_s - 5.0)
    exempt = db.query(1000, kfs[390].stamp_s + 1e-3, w, exempt_kfs=recent)
    found = {c.match_kf for isl in exempt for c in isl.candidates}
    assert found & recent and not (found - recent) - {c.match_kf for isl in islands for c in isl.candidates}


def test_temporal_consistency():
    tc = TemporalConsistency(required=2, island_keyframes=2)
    isl = lambda a, b: Island((a, b), 1.0, ())  # noqa: E731
    assert tc.update([isl(10, 12)]) == []
    assert [i.span for i in tc.update([isl(13, 14), isl(40, 41)])] == [(13, 14)]  # 13 <= 12 + 2
    assert [i.span for i in tc.update([isl(15, 15)])] == [(15, 15)]
    assert tc.update([]) == []
    assert tc.update([isl(16, 16)]) == []  # the chain was broken by the empty query


def test_verify_true_and_false_loops(kitchen):
    src, kfs = kitchen
    cfg = load_config().loops
    gt = src.ground_truth.T_world_cam
    from frontend.bow import Candidate

    q, m = kfs[987], kfs[0]  # the revisit at the end of the sequence, 0.27 m and 26 deg away
    v = verify_loop(q, m, Candidate(q.kf_id, m.kf_id, 1.0, 0.1, (0, 0)), cfg, src.camera.K)
    assert v.reason == "ok" and v.inliers >= cfg.min_inliers
    T_gt = invert(gt[0]) @ gt[987]
    err = invert(T_gt) @ v.constraint.T_match_query
    assert np.linalg.norm(err[:3, 3]) < 0.05
    assert np.degrees(rotation_angle_rad(err)) < 4.0  # measured 3.1 deg (GT is of the depth camera)
    assert v.constraint.query_kf == q.kf_id and v.constraint.match_kf == m.kf_id
    assert np.all(v.constraint.sigmas[3:] >= cfg.min_sigma_trans_m)
    # frame 500 looks at another part of the kitchen: no loop
    q2 = kfs[500]
    v2 = verify_loop(q2, m, Candidate(q2.kf_id, m.kf_id, 1.0, 0.1, (0, 0)), cfg, src.camera.K)
    assert v2.constraint is None


def test_loop_detector_needs_temporal_consistency(kitchen):
    src, kfs = kitchen
    cfg = LoopsConfig(exclude_recent_s=3.0, temporal_consistency=2)
    det = LoopDetector(cfg, src.camera)
    order = list(range(0, 400, 10)) + [987]
    results = {}
    for k, i in enumerate(order):
        kf = kfs[i]
        results[i] = det.process(Keyframe(k, kf.frame_index, kf.stamp_s, kf.features))
    assert det.queries == len(order)
    # no loop among the first frames (a steady sweep), and every verified one is geometrically true
    gt = src.ground_truth.T_world_cam
    for i, vs in results.items():
        for v in vs:
            if v.constraint is not None:
                j, q = order[v.candidate.match_kf], order[v.constraint.query_kf]
                T_gt = invert(gt[j]) @ gt[q]
                err = invert(T_gt) @ v.constraint.T_match_query
                assert np.linalg.norm(err[:3, 3]) < 0.1, (i, j)


def test_first_keyframe_of_a_revisit_is_verified_when_the_second_confirms_it(kitchen):
    """Temporal consistency holds the revisit's first keyframe (975) back; when the next one
    (987) makes the island consistent, 975 is verified against it too (and is a true loop)."""
    src, kfs = kitchen
    gt = src.ground_truth.T_world_cam
    for previous in (True, False):
        cfg = LoopsConfig(exclude_recent_s=3.0, temporal_consistency=2, verify_previous_query=previous)
        det = LoopDetector(cfg, src.camera)
        order = list(range(0, 400, 10)) + [975, 987]
        out = {i: det.process(Keyframe(k, kfs[i].frame_index, kfs[i].stamp_s, kfs[i].features)) for k, i in enumerate(order)}
        assert out[975] == []  # not consistent yet
        first = [v for v in out[987] if v.candidate.query_kf == order.index(975)]
        assert bool(first) == previous
        if previous:
            passed = [v for v in first if v.constraint is not None]
            assert passed, [v.reason for v in first]
            for v in passed:
                err = invert(invert(gt[order[v.candidate.match_kf]]) @ gt[975]) @ v.constraint.T_match_query
                assert np.linalg.norm(err[:3, 3]) < 0.1


def test_relocalise_a_lost_frame_against_every_keyframe(kitchen):
    """A lost frame finds the keyframe it overlaps among all (recent ones too), with the
    loop verification's pose; a frame of an unseen place and a featureless one find nothing."""
    src, kfs = kitchen
    cfg = load_config()
    det = LoopDetector(cfg.loops, src.camera)
    for i in range(0, 400, 10):
        det.process(kfs[i])
    gt = src.ground_truth.T_world_cam
    v = det.relocalise(205, kfs[205].stamp_s, kfs[205].features, cfg.relocalisation)
    assert v is not None and v.constraint.query_kf == -1
    match_frame = next(i for i, k in kfs.items() if k.kf_id == v.constraint.match_kf)
    assert match_frame in (190, 200, 210, 220)
    err = invert(invert(gt[match_frame]) @ gt[205]) @ v.constraint.T_match_query
    assert np.linalg.norm(err[:3, 3]) < 0.05 and np.degrees(rotation_angle_rad(err)) < 4.0
    # frame 500 is 0.5 m and 21 deg from frame 270 (in the database): when found, the pose is right
    v500 = det.relocalise(500, kfs[500].stamp_s, kfs[500].features, cfg.relocalisation)
    if v500 is not None:
        m = next(i for i, k in kfs.items() if k.kf_id == v500.constraint.match_kf)
        err = invert(invert(gt[m]) @ gt[500]) @ v500.constraint.T_match_query
        assert np.linalg.norm(err[:3, 3]) < 0.05
    # an unrelated image (noise texture with depth) finds nothing
    noise = np.random.default_rng(1).integers(0, 256, size=(480, 640, 3), dtype=np.uint8)
    nf = FeatureExtractor(cfg.features, src.camera).extract(noise, np.ones((480, 640), np.float32))
    assert det.relocalise(999, 0.0, nf, cfg.relocalisation) is None
    f = kfs[205].features
    few = f.__class__(f.keypoints_px[:10], f.descriptors[:10], f.points_cam_m[:10], f.has_depth[:10], f.level_scale[:10], f.response[:10])
    assert det.relocalise(205, 0.0, few, cfg.relocalisation) is None
    assert len(det.database) == 40  # relocalisation queries never enter the database


def test_nearest_words_are_the_exact_ones_ties_to_the_lower_id():
    """The exhaustive regime (frontend/hamming.py) returns the true nearest word and its distance,
    the lower id among words at the same distance, as a numpy brute force over the bits does."""
    from frontend.features import POPCOUNT
    from frontend.hamming import nearest

    rng = np.random.default_rng(3)
    base = rng.integers(0, 256, size=(40, 32), dtype=np.uint8)
    words = base[rng.integers(0, 40, 900)]  # many copies of each: ties everywhere
    words[rng.random(words.shape) < 0.02] ^= 0x01
    query = base[rng.integers(0, 40, 300)]
    query[rng.random(query.shape) < 0.02] ^= 0x04
    bits = POPCOUNT[np.bitwise_xor(query[:, None], words[None])].sum(axis=2, dtype=np.int64)  # (300, 900)
    distance_bits, ids = nearest(query, words, k=2)
    assert np.array_equal(distance_bits[:, 0], bits.min(axis=1)) and np.array_equal(ids[:, 0], bits.argmin(axis=1))
    assert np.array_equal(distance_bits[:, 1], np.sort(bits, axis=1)[:, 1])
    voc = OnlineVocabulary(radius_bits=256)
    voc.load_words(words)
    assert np.array_equal(voc.quantize(query, grow=False), bits.argmin(axis=1))


def test_vocabulary_index_finds_the_same_words():
    """Past `index_min_words` the nearest word comes from the FAISS HNSW index: words founded
    before the switch keep their ids, noisy copies still find their own words, and a descriptor
    far from every word gets none (the index returns true Hamming distances)."""
    rng = np.random.default_rng(5)
    voc = OnlineVocabulary(radius_bits=40, index_min_words=1000)
    d = rng.integers(0, 256, size=(3000, 32), dtype=np.uint8)
    first = voc.quantize(d[:800])
    assert not voc.indexed and np.array_equal(first, np.arange(800))
    rest = voc.quantize(d[800:])
    assert voc.indexed and len(voc) == 3000 and np.array_equal(rest, np.arange(800, 3000))
    noisy = d.copy()
    noisy[:, :2] ^= 0x0F  # 8 bits flipped; random words are ~128 bits apart
    found = voc.quantize(noisy, grow=False)
    assert np.mean(found == np.arange(3000)) >= 0.99 and np.all((found == -1) | (found == np.arange(3000)))
    far = rng.integers(0, 256, size=(50, 32), dtype=np.uint8)
    assert np.all(voc.quantize(far, grow=False) == -1) and len(voc) == 3000


def test_vocabulary_index_on_real_descriptors(kitchen):
    """On the kitchen keyframes' ORB descriptors the HNSW vocabulary (index from the first word)
    founds at most 10 % more words than the exhaustive one, and of the revisit keyframe's
    descriptors that have a word within the radius, it finds one for at least 90 %."""
    _, kfs = kitchen
    cfg = LoopsConfig()
    exact = OnlineVocabulary(cfg.word_radius_bits)
    approx = OnlineVocabulary(cfg.word_radius_bits, index_min_words=0)
    for i in range(0, 400, 10):
        descriptors = kfs[i].features.descriptors
        exact.quantize(descriptors)
        approx.quantize(descriptors)
    assert approx.indexed and not exact.indexed
    assert len(exact) <= len(approx) <= 1.1 * len(exact)
    revisit = np.concatenate([kfs[i].features.descriptors for i in (975, 987, 500)])
    have = exact.quantize(revisit, grow=False) >= 0
    assert have.sum() > 100
    assert np.mean(approx.quantize(revisit, grow=False)[have] >= 0) >= 0.9
