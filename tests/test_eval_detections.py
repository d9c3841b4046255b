"""VOC-style AP / mAP (thesis §3.1.4): the worked example of Tables 3.1-3.2 reproduced from boxes,
the matching rules, the exact-area variant, mAP over classes, and the JSON-file entry point."""

from __future__ import annotations

import json

import numpy as np
import pytest

from slam.config import load_config, load_tools_config
from slam.errors import InputError
from slam.evaluation.detections import (
    ELEVEN_RECALLS,
    average_precision,
    evaluate_detection_files,
    evaluate_detections,
    max_precision,
    precision_recall,
    rank_and_match,
)
from slam.types import Detections

# Table 3.1: confidence, positive?, precision, recall (as printed, two decimals)
TABLE_3_1 = [
    (0.99, True, 1.00, 0.25), (0.95, True, 1.00, 0.50), (0.93, False, 0.66, 0.50),
    (0.81, False, 0.50, 0.50), (0.79, True, 0.60, 0.75), (0.76, False, 0.50, 0.75),
    (0.74, False, 0.43, 0.75), (0.68, True, 0.50, 1.00), (0.66, False, 0.44, 1.00),
    (0.61, False, 0.40, 1.00),
]
# Table 3.2: max precision at recall 0, 0.1, ..., 1
TABLE_3_2 = [1.00, 1.00, 1.00, 1.00, 1.00, 1.00, 0.60, 0.60, 0.50, 0.50, 0.50]

# Four ground-truth boxes in two frames and ten detections whose matching gives Table 3.1
GT = {0: [[0, 0, 100, 100], [0, 200, 100, 300]], 1: [[200, 0, 300, 100], [240, 0, 340, 100]]}
DETS = [  # (frame, box, score) — why each is a TP or FP
    (0, [5, 0, 105, 100], 0.99),      # g0a, IoU 0.90: TP
    (0, [0, 205, 100, 305], 0.95),    # g0b, IoU 0.90: TP
    (0, [0, 10, 100, 110], 0.93),     # g0a again (IoU 0.82) but taken by rank 1: FP
    (0, [400, 400, 500, 500], 0.81),  # nothing there: FP
    (1, [210, 0, 310, 100], 0.79),    # g1a IoU 0.82 and g1b IoU 0.54: the best (g1a): TP
    (1, [280, 0, 380, 100], 0.76),    # g1b IoU 0.43 < 0.5: FP
    (1, [500, 0, 600, 100], 0.74),    # nothing: FP
    (1, [240, 0, 340, 100], 0.68),    # g1b exactly: TP
    (0, [0, 195, 100, 295], 0.66),    # g0b again, taken: FP
    (1, [0, 300, 50, 350], 0.61),     # nothing: FP
]


def _frames(class_id=0):
    gt = [Detections(np.array(GT[f], np.float32), np.ones(len(GT[f]), np.float32),
                     np.full(len(GT[f]), class_id, np.int64), f * 1.0) for f in (0, 1)]
    pred = []
    rng = np.random.default_rng(3)
    for f in (0, 1):
        rows = [d for d in DETS if d[0] == f]
        rows = [rows[i] for i in rng.permutation(len(rows))]  # input order must not matter
        pred.append(Detections(np.array([r[1] for r in rows], np.float32), np.array([r[2] for r in rows], np.float32),
                               np.full(len(rows), class_id, np.int64), f * 1.0))
    return pred, gt


def test_thesis_worked_example_tables_3_1_and_3_2():
    pred, gt = _frames()
    ev = evaluate_detections(pred, gt, ["chair"], iou_threshold=0.5, method="11point")
    c = ev.per_class["chair"]
    assert c.n_ground_truth == 4 and c.n_detections == 10
    np.testing.assert_allclose(c.scores, [r[0] for r in TABLE_3_1], rtol=1e-6)
    assert c.true_positive.tolist() == [r[1] for r in TABLE_3_1]
    np.testing.assert_allclose(c.recall, [r[3] for r in TABLE_3_1])
    np.testing.assert_allclose(c.precision, [r[2] for r in TABLE_3_1], atol=0.01)  # printed 2/3 as 0.66
    np.testing.assert_allclose(c.precision, [1, 1, 2 / 3, 2 / 4, 3 / 5, 3 / 6, 3 / 7, 4 / 8, 4 / 9, 4 / 10])
    np.testing.assert_allclose(max_precision(c.precision, c.recall, ELEVEN_RECALLS), TABLE_3_2)
    # AP = mean of Table 3.2 = (6 x 1.0 + 2 x 0.6 + 3 x 0.5) / 11
    assert c.ap == pytest.approx(8.7 / 11)
    assert ev.mAP == pytest.approx(8.7 / 11)
    # the exact area under the envelope: 0.5 x 1 + 0.25 x 0.6 + 0.25 x 0.5
    area = evaluate_detections(pred, gt, ["chair"], method="area").per_class["chair"].ap
    assert area == pytest.approx(0.775)


def test_iou_threshold_changes_the_matching():
    pred, gt = _frames()
    # at 0.4 the 0.76 box (IoU 0.43 with g1b) takes g1b first; the exact 0.68 box becomes FP
    c = evaluate_detections(pred, gt, ["chair"], iou_threshold=0.4).per_class["chair"]
    assert c.true_positive.tolist() == [True, True, False, False, True, True, False, False, False, False]
    # at 0.95 only the exact box matches
    c = evaluate_detections(pred, gt, ["chair"], iou_threshold=0.95).per_class["chair"]
    assert c.true_positive.sum() == 1 and c.ap == pytest.approx(np.mean(max_precision(
        c.precision, c.recall, ELEVEN_RECALLS)))


def test_map_over_classes_and_missing_frames():
    pred0, gt0 = _frames(0)
    # class 1: one perfect detection in frame 0; class 2: detections but no ground truth
    gt = [Detections(np.concatenate([gt0[0].boxes_xyxy, [[300, 300, 400, 400]]]).astype(np.float32),
                     np.ones(3, np.float32), np.array([0, 0, 1]), 0.0), gt0[1]]
    pred = [Detections(np.concatenate([pred0[0].boxes_xyxy, [[300, 300, 400, 400], [0, 0, 10, 10]]]).astype(np.float32),
                       np.concatenate([pred0[0].scores, [0.9, 0.8]]).astype(np.float32),
                       np.concatenate([pred0[0].class_ids, [1, 2]]), 0.0), pred0[1]]
    ev = evaluate_detections(pred, gt, ["chair", "table", "cup"])
    assert ev.per_class["table"].ap == 1.0
    assert np.isnan(ev.per_class["cup"].ap) and ev.per_class["cup"].n_detections == 1
    assert ev.mAP == pytest.approx((8.7 / 11 + 1.0) / 2)
    assert [r[0] for r in ev.table()] == ["chair", "table", "cup"]
    # no predictions for frame 1 (stamp far off): its two boxes are missed, recall tops at 0.5
    shifted = [pred[0], Detections(pred[1].boxes_xyxy, pred[1].scores, pred[1].class_ids, 5.0)]
    c = evaluate_detections(shifted, gt, ["chair", "table"]).per_class["chair"]
    assert c.n_detections == 5 and c.recall.max() == 0.5
    assert c.ap == pytest.approx(6 / 11)  # precision 1 up to recall 0.5, nothing after


def test_building_blocks():
    scores, tp, n = rank_and_match([(np.zeros((0, 4)), np.zeros(0))], [np.array([[0, 0, 1, 1]])])
    assert len(scores) == 0 and n == 1
    p, r = precision_recall(tp, n)
    assert average_precision(p, r) == 0.0
    p, r = precision_recall(np.array([True, False]), 0)
    np.testing.assert_allclose(p, [1, 0.5])
    with pytest.raises(ValueError, match="AP method"):
        average_precision(np.ones(1), np.ones(1), "voc")
    assert load_tools_config().evaluation.detection_iou_threshold == 0.5


def test_files_entry_point(tmp_path):
    pred, gt = _frames()
    classes = load_config().semantics.classes

    def dump(path, frames):
        path.write_text(json.dumps({"frames": [
            {"stamp_s": d.stamp_s, "boxes": [{"xyxy": b.tolist(), "score": float(s), "class": "chair"}
                                             for b, s in zip(d.boxes_xyxy, d.scores)]} for d in frames]}))
        return path

    ev = evaluate_detection_files(dump(tmp_path / "p.json", pred), dump(tmp_path / "g.json", gt), classes)
    assert ev.per_class["chair"].ap == pytest.approx(8.7 / 11) and ev.mAP == pytest.approx(8.7 / 11)
    (tmp_path / "bad.json").write_text("[]")
    with pytest.raises(InputError, match="bad.json"):
        evaluate_detection_files(tmp_path / "bad.json", tmp_path / "g.json", classes)
