"""The inputs of `slam eval loops`: run folders, batch folders (`slam batch --out DIR`: every run
under DIR/runs/ with ground truth), and loop candidates of other systems (a CSV
`query_stamp,match_stamp,score` scored against a ground-truth trajectory, or against a
ground-truth match matrix: .mat as NewCollege / CityCentre publish it, .npy, or a text/CSV grid).
Each input is evaluated on its own (slam/evaluation/loops.py); several are then pooled."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from slam.config import EvaluationConfig
from slam.errors import InputError
from slam.evaluation.loops import (
    LoopCandidates,
    LoopEvaluation,
    evaluate_detector_loops,
    evaluate_matrix_loops,
    pool_loop_evaluations,
)
from slam.evaluation.report import evaluate_run_loops
from slam.trajectory import read_tum

DETECTOR_CSV_HEADER = ["query_stamp", "match_stamp", "score"]


@dataclass(frozen=True)
class LoopInputs:
    """What `evaluate_loop_paths` found: one evaluation per run or file, the runs left out (no
    ground truth, not finished: name and why) and the pooled evaluation (None when nothing was)."""

    evaluations: list[tuple[str, LoopEvaluation]]
    skipped: list[tuple[str, str]]
    pooled: LoopEvaluation | None


def is_batch_dir(path: Path) -> bool:
    """A `slam batch --out` folder: it holds runs/ and no loops.csv of its own."""
    return path.is_dir() and (path / "runs").is_dir() and not (path / "loops.csv").exists()


def read_detector_csv(path: str | Path) -> LoopCandidates:
    """Another system's loop candidates: header `query_stamp,match_stamp,score` (more columns are
    ignored), one row per candidate; every candidate counts as accepted."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "loop candidates file does not exist")
    try:
        rows = list(csv.reader(path.read_text().splitlines()))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot be read ({exc.__class__.__name__})") from None
    if not rows or [c.strip() for c in rows[0][:3]] != DETECTOR_CSV_HEADER:
        raise InputError(path, f"header must start with {','.join(DETECTOR_CSV_HEADER)}")
    values = []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) < 3:
            raise InputError(path, f"line {lineno} has {len(row)} columns, expected at least 3")
        try:
            v = [float(c) for c in row[:3]]
        except ValueError:
            raise InputError(path, f"line {lineno} is not numeric") from None
        if not all(math.isfinite(x) for x in v):
            raise InputError(path, f"line {lineno} has a non-finite value")
        values.append(v)
    a = np.array(values, dtype=np.float64).reshape(-1, 3)
    n = len(a)
    return LoopCandidates(a[:, 0], a[:, 1], a[:, 2], np.zeros(n, dtype=int), np.ones(n, dtype=bool))


def read_match_matrix(path: str | Path) -> np.ndarray:
    """A ground-truth match matrix (square; entry i, j non-zero: image i revisits image j): a
    MATLAB .mat file holding one 2-D array (NewCollege, CityCentre), a .npy file, or text (rows
    of numbers separated by commas or white space)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "match matrix file does not exist")
    try:
        if path.suffix == ".mat":
            from scipy.io import loadmat

            arrays = {k: v for k, v in loadmat(path).items() if not k.startswith("__") and getattr(v, "ndim", 0) == 2}
            if len(arrays) != 1:
                raise InputError(path, f"a .mat match matrix must hold one 2-D array, found {sorted(arrays) or 'none'}")
            matrix = next(iter(arrays.values()))
        elif path.suffix == ".npy":
            matrix = np.load(path, allow_pickle=False)
        else:
            text = path.read_text()
            matrix = np.loadtxt(text.splitlines(), delimiter="," if "," in text else None, ndmin=2)
    except InputError:
        raise
    except (OSError, ValueError, UnicodeDecodeError, NotImplementedError) as exc:
        raise InputError(path, f"not a readable match matrix ({exc.__class__.__name__})") from None
    matrix = np.asarray(matrix)
    if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1] or matrix.shape[0] == 0:
        raise InputError(path, f"the match matrix must be square, got shape {matrix.shape}")
    if not np.issubdtype(matrix.dtype, np.number) and matrix.dtype != bool:
        raise InputError(path, "the match matrix must be numeric")
    return matrix


def _evaluate_csv(path: Path, config: EvaluationConfig, gt: Path | None, matrix: np.ndarray | None,
                  matrix_path: Path | None, one_based: bool) -> LoopEvaluation:
    cands = read_detector_csv(path)
    if matrix is not None:
        q, m = cands.query_stamps_s, cands.match_stamps_s
        if not (np.all(q == np.round(q)) and np.all(m == np.round(m))):
            raise InputError(path, "with a match matrix the query and match columns are image indices (integers)")
        base = 1 if one_based else 0
        try:
            return evaluate_matrix_loops(q.astype(int) - base, m.astype(int) - base, cands.scores, matrix, config)
        except ValueError as exc:
            raise InputError(path, f"{exc} of {matrix_path}") from None
    if gt is None:
        raise InputError(path, "another system's loop candidates need --gt GT.tum or --matrix MATRIX")
    return evaluate_detector_loops(cands, read_tum(gt), config)


def _batch_runs(batch: Path) -> tuple[list[Path], list[tuple[str, str]]]:
    """The run folders of a batch that can be scored (loops.csv, keyframes.tum and ground truth),
    and the others with why not."""
    runs, skipped = [], []
    for run in sorted(p for p in (batch / "runs").iterdir() if p.is_dir()):
        if not (run / "loops.csv").exists() or not (run / "keyframes.tum").exists():
            skipped.append((str(run), "no loops.csv / keyframes.tum (the run did not finish)"))
        elif not (run / "groundtruth.tum").exists():
            skipped.append((str(run), "no ground truth"))
        else:
            runs.append(run)
    return runs, skipped


def evaluate_loop_paths(
    paths: Sequence[Path],
    config: EvaluationConfig,
    *,
    gt: Path | None = None,
    matrix: Path | None = None,
    one_based: bool = False,
) -> LoopInputs:
    """Evaluate each input (a run folder, a batch folder's runs, a detector CSV) and pool them.
    `gt` replaces a run's groundtruth.tum and is the truth of detector CSVs; `matrix` is the truth
    of detector CSVs whose columns are image indices (`one_based`: counted from 1)."""
    grid = read_match_matrix(matrix) if matrix is not None else None
    evaluations: list[tuple[str, LoopEvaluation]] = []
    skipped: list[tuple[str, str]] = []
    for path in map(Path, paths):
        if not path.exists():
            raise InputError(path, "does not exist")
        if path.is_file():
            evaluations.append((str(path), _evaluate_csv(path, config, gt, grid, matrix, one_based)))
        elif is_batch_dir(path):
            runs, left_out = _batch_runs(path)
            skipped += left_out
            evaluations += [(str(run), evaluate_run_loops(run, config)) for run in runs]
        else:
            evaluations.append((str(path), evaluate_run_loops(path, config, gt)))
    pooled = pool_loop_evaluations([ev for _, ev in evaluations]) if evaluations else None
    return LoopInputs(evaluations, skipped, pooled)
