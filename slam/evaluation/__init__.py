"""Evaluation of runs: trajectory error (trajectory.py), loop closures (loops.py), detections
(detections.py, VOC AP), landmarks and semantic maps (semantics.py), and the files and tables
for `slam eval` (report.py)."""
