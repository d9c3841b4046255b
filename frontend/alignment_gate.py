"""How far a dense alignment may move the sparse estimate it started from (frontend/dense.py,
frontend/direct.py).

Where the estimate comes with sigmas (a keyframe's odometry edge, a tracked frame's pose: the PnP
covariance x `odometry.sigma_scale`, as the pose graph weighs it), the correction must lie within
`correction_sigmas` of them (Mahalanobis distance over the 6 axes) and move it at most
`correction_sigmas_max_m`. Otherwise (loops, which have their own bounds; estimates without
sigmas) it must stay within the fixed `max_correction_m` / `max_correction_deg`.

Why sigmas, not a fixed 8 cm / 3 deg, measured on the synthetic walks (2026-12-25):
- A fixed bound is too tight for an uncertain estimate. In motion blur PnP on 21-93 blurred
  matches errs by 8-15 cm with translation sigmas of 6-17 cm, and the fixed bound kept those
  poses (seed-1 house `blur:15@120-150`: keyframes 8-15 cm off carried the rest of the walk, ATE
  2.39 cm; default walk `blur:15@180-210`: a frame 9 cm off, 0.49 cm). At 0.5-1.3 of their sigmas
  the alignments are believed and correct them (0.11 and 0.11 cm).
- And too loose for a well-matched one. With depth one frame ahead of its colour on walls too
  plain for the desync check to see (default walk `desync:1@60-120`, frames 63-74), the dense
  alignment on that depth moved well-matched keyframes (PnP 0.4-0.6 cm off) by 4.8 and 5.7 cm, at
  2.4 and 5.2 of their sigmas; the fixed bound believed them (ATE 1.16 cm).
- On the clean default walk and seed-1 house every keyframe alignment lies within 1.15 of its
  edge's sigmas and every frame alignment within 1.51 of the frame's.
"""

from __future__ import annotations

import numpy as np

from slam.config import DenseConfig
from slam.se3 import mahalanobis, rotation_angle_rad


def correction_believed(
    correction: np.ndarray, max_m: float, max_deg: float, config: DenseConfig, sigmas: np.ndarray | None = None
) -> bool:
    """Whether the alignment's `correction` (guess^-1 @ result) is believable (module docstring);
    `sigmas`: the sparse estimate's (rotation rad x3, translation m x3), None: the fixed bounds
    `max_m` / `max_deg`."""
    corr_m = float(np.linalg.norm(correction[:3, 3]))
    if sigmas is None or config.correction_sigmas <= 0.0:
        return corr_m <= max_m and float(np.degrees(rotation_angle_rad(correction))) <= max_deg
    return corr_m <= config.correction_sigmas_max_m and mahalanobis(correction, sigmas) <= config.correction_sigmas
