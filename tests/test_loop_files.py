"""`slam eval loops` beyond one run: another system's loop candidates (a CSV written here) scored
against a ground-truth match matrix (NewCollege / CityCentre style, as .mat and as text) and
against a ground-truth trajectory, and several inputs pooled into one precision-recall curve."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.io import savemat

from slam.config import load_tools_config
from slam.errors import InputError
from slam.evaluation.loop_files import evaluate_loop_paths, read_match_matrix
from slam.trajectory import write_tum
from slam.types import Trajectory

from .conftest import run_slam

EVAL = load_tools_config().evaluation

# 6 images; image 4 revisits image 0, image 5 revisits images 1 and 2 (entries (i, j), j < i)
MATRIX = np.zeros((6, 6), dtype=np.uint8)
MATRIX[4, 0] = MATRIX[5, 1] = MATRIX[5, 2] = 1
# (query, match, score): true, false, true (given the other way round), false
CANDIDATES = [(4, 0, 0.9), (5, 3, 0.8), (2, 5, 0.7), (2, 0, 0.6)]


def _csv(path: Path, rows, base: int = 0) -> Path:
    path.write_text("query_stamp,match_stamp,score\n" + "".join(f"{q + base},{m + base},{s}\n" for q, m, s in rows))
    return path


def test_matrix_truth_precision_recall(tmp_path: Path) -> None:
    savemat(tmp_path / "truth.mat", {"truth": MATRIX})
    found = evaluate_loop_paths([_csv(tmp_path / "det.csv", CANDIDATES)], EVAL, matrix=tmp_path / "truth.mat")
    ev = found.pooled
    assert ev.truth == "matrix" and ev.loop_queries == 2 and ev.gt_loop_pairs == 3 and ev.keyframes == 6
    assert ev.is_true.tolist() == [True, False, True, False]
    assert ev.curve_thresholds.tolist() == [0.9, 0.8, 0.7, 0.6]
    assert ev.curve_precision.tolist() == pytest.approx([1.0, 0.5, 2 / 3, 0.5])
    # (2, 5) is true but its query, 2, is not a loop query (it has no earlier partner): no recall
    assert ev.curve_recall.tolist() == pytest.approx([0.5, 0.5, 0.5, 0.5])
    assert ev.recall_at_100_precision == pytest.approx(0.5) and ev.threshold_at_100_precision == pytest.approx(0.9)


def test_pooled_detector_files_on_the_command_line(tmp_path: Path) -> None:
    np.savetxt(tmp_path / "truth.txt", MATRIX, fmt="%d")
    assert (read_match_matrix(tmp_path / "truth.txt") == MATRIX).all()
    a = _csv(tmp_path / "a.csv", [(4, 0, 0.9), (5, 3, 0.5)], base=1)  # alone: recall@100%P 1/2
    b = _csv(tmp_path / "b.csv", [(5, 2, 0.8), (4, 0, 0.7), (4, 3, 0.3)], base=1)  # alone: 2/2
    png = tmp_path / "pr.png"
    res = run_slam("eval", "loops", a, b, "--matrix", tmp_path / "truth.txt", "--one-based", "--png", png)
    assert res.returncode == 0, res.stderr
    # pooled: 4 loop queries (2 per file); 0.9 T, 0.8 T, 0.7 T, then 0.5 F: 3 of 4 at precision 1
    assert "runs pooled              2\n" in res.stdout
    assert "recall @ 100% precision  75.0 % (score >= 0.7)" in res.stdout
    assert f"{a}: 2 accepted (1 true, 1 false), recall @ 100% precision 50.0 %" in res.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # an index beyond the matrix, several inputs without --png: one-line errors
    res = run_slam("eval", "loops", _csv(tmp_path / "c.csv", [(7, 0, 0.5)]), "--matrix", tmp_path / "truth.txt")
    assert res.returncode == 2 and "outside the 6x6 match matrix" in res.stderr and res.stderr.count("\n") == 1
    res = run_slam("eval", "loops", a, b, "--matrix", tmp_path / "truth.txt")
    assert res.returncode == 2 and "--png" in res.stderr


def test_detector_csv_against_a_trajectory(tmp_path: Path) -> None:
    # out along x at 0.1 m/s for 30 s and back: frame t revisits frame 59 - t
    stamps = np.arange(60, dtype=np.float64)
    T = np.repeat(np.eye(4)[None], 60, axis=0)
    T[:, 0, 3] = np.where(stamps < 30, 0.1 * stamps, 0.1 * (59 - stamps))
    write_tum(tmp_path / "gt.tum", Trajectory(stamps, T))
    # brute force: loop queries are frames with an earlier frame >= 10 s before and <= 0.75 m away
    x = T[:, 0, 3]
    queries = [q for q in range(60) if any(q - m >= 10 and abs(x[q] - x[m]) <= 0.75 for m in range(q))]
    cands = [(55, 4, 0.9), (50, 20, 0.8), (45, 14, 0.4)]  # 0.0 m true, 1.1 m false, 0.0 m true
    found = evaluate_loop_paths([_csv(tmp_path / "det.csv", cands)], EVAL, gt=tmp_path / "gt.tum")
    ev = found.pooled
    assert ev.loop_queries == len(queries) and ev.is_true.tolist() == [True, False, True]
    assert ev.recall_at_100_precision == pytest.approx(1 / len(queries))
    assert ev.recall == pytest.approx(2 / len(queries)) and ev.precision == pytest.approx(2 / 3)
    assert np.isnan(ev.pose_error_m).all()  # no estimated poses: no pose agreement
    with pytest.raises(InputError, match="need --gt GT.tum or --matrix"):
        evaluate_loop_paths([tmp_path / "det.csv"], EVAL)
