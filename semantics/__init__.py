"""Semantics: detectors, depth encodings, median-flow box tracking, per-point class distributions.

Imports slam.types / slam.config / slam.errors and libraries only (never frontend, backend,
slam.pipeline or slam.cli).
"""
