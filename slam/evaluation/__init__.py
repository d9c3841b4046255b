"""Evaluation of runs: trajectory error (trajectory.py), loop closures (loops.py), files and
tables for `slam eval` (report.py)."""
