"""How well session K of a synthetic house overlaps session 1: poses, views, and localisation.

Usage: python benchmarks/session_overlap.py [--seed N] [--session K] [--frames N] [--moved M]
       [--removed R] [--kf-every N] [--keep DIR] [--set synth.KEY=VALUE ...]
Writes session 1 and session K of the default house (640x480 unless --set says otherwise) with
`write_sequence` and prints, for the frames of session K:
* poses: the fraction with a session-1 frame within 0.5 m (camera centres) and 30 deg (optical
  axes), from the two groundtruth.tum files;
* views: the largest share of the frame's exact depth points (every 8th pixel) that a session-1
  frame within 1.5 m and 60 deg sees at the same depth (slam.synth.revisits.shared_fraction),
  median and fraction >= 0.5;
* localisation: every `--kf-every`-th session-1 frame is a keyframe of a LoopDetector (default
  `loops` section, as the pipeline builds it); each session-K frame, read back from its folder,
  is relocalised against them (bag of words + PnP verification, `LoopDetector.relocalise` with
  the `relocalisation` section, no plausibility bound), and the pose it implies with the
  keyframe's ground-truth pose is compared with the frame's ground truth.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from slam.config import load_config, load_tools_config  # noqa: E402
from slam.sources import open_dataset  # noqa: E402
from slam.synth import write_sequence  # noqa: E402
from slam.synth.render import Renderer  # noqa: E402
from slam.synth.revisits import _points_world, shared_fraction  # noqa: E402
from slam.synth.writer import make_world, synth_camera  # noqa: E402
from slam.trajectory import read_tum  # noqa: E402


def pose_overlap(T1: np.ndarray, T2: np.ndarray, dist_m: float = 0.5, angle_deg: float = 30.0) -> np.ndarray:
    """Per frame of T2: whether a pose of T1 is within dist_m and angle_deg (optical axes)."""
    d = np.linalg.norm(T2[:, None, :3, 3] - T1[None, :, :3, 3], axis=2)
    cosang = T2[:, :3, 2] @ T1[:, :3, 2].T
    return ((d <= dist_m) & (cosang >= np.cos(np.deg2rad(angle_deg)))).any(axis=1)


def view_overlap(cfg1, cfg2, T1: np.ndarray, T2: np.ndarray, stride: int = 8) -> np.ndarray:
    """Per frame of T2: the best shared fraction of its depth points seen by a session-1 frame."""
    cam = synth_camera(cfg1)
    r1 = Renderer(make_world(cfg1)[0], cam, cfg1)
    r2 = Renderer(make_world(cfg2)[0], cam, cfg2)
    g1 = [r1.depth_grid(T, stride) for T in T1]
    best = np.zeros(len(T2))
    d = np.linalg.norm(T2[:, None, :3, 3] - T1[None, :, :3, 3], axis=2)
    cosang = T2[:, :3, 2] @ T1[:, :3, 2].T
    for k, T in enumerate(T2):
        P = _points_world(r2.depth_grid(T, stride), T, cam, stride)
        for j in np.flatnonzero((d[k] <= 1.5) & (cosang[k] >= np.cos(np.deg2rad(60)))):
            best[k] = max(best[k], shared_fraction(P, g1[j], T1[j], cam, stride, cfg1.revisit_depth_tolerance_m))
    return best


def localisation(seq1: Path, seq2: Path, config, kf_every: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(localised (N,) bool, translation errors m, rotation errors deg) of session 2's frames."""
    from frontend.features import FeatureExtractor, colour_camera
    from frontend.loops import LoopDetector
    from frontend.odometry import Keyframe

    src1, src2 = open_dataset(seq1, config), open_dataset(seq2, config)
    gt1, gt2 = src1.ground_truth.T_world_cam, src2.ground_truth.T_world_cam
    colour = colour_camera(src1.camera, config.features)
    extractor = FeatureExtractor(config.features, src1.camera)
    detector = LoopDetector(config.loops, colour, src1.depth_registered)
    kf_frame = {}
    for f in src1:
        if f.index % kf_every == 0:
            kf_id = len(kf_frame)
            kf_frame[kf_id] = f.index
            detector.process(Keyframe(kf_id, f.index, f.stamp_s, extractor.extract(f.rgb, f.depth_m)))
    ok, dt, dr = [], [], []
    for f in src2:
        v = detector.relocalise(f.index, f.stamp_s, extractor.extract(f.rgb, f.depth_m), config.relocalisation)
        ok.append(v is not None)
        if v is None:
            continue
        c = v.constraint
        T_est = gt1[kf_frame[c.match_kf]] @ c.T_match_query
        E = np.linalg.inv(gt2[f.index]) @ T_est
        dt.append(np.linalg.norm(E[:3, 3]))
        dr.append(np.degrees(np.arccos(np.clip((np.trace(E[:3, :3]) - 1) / 2, -1, 1))))
    return np.array(ok), np.array(dt), np.array(dr)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--session", type=int, default=2)
    ap.add_argument("--frames", type=int, default=360)
    ap.add_argument("--moved", type=int, default=0)
    ap.add_argument("--removed", type=int, default=0)
    ap.add_argument("--kf-every", type=int, default=10, help="every N-th session-1 frame is a keyframe")
    ap.add_argument("--keep", type=Path, help="write the two sequences here (default: a temporary folder)")
    ap.add_argument("--set", dest="sets", action="append", default=[], help="synth.KEY=VALUE")
    args = ap.parse_args()
    overrides = [f"synth.seed={args.seed}", f"synth.frames={args.frames}", *args.sets]
    config, cfg1 = load_config(overrides=overrides), load_tools_config(overrides=overrides).synth
    cfg2 = load_tools_config(overrides=[*(f"synth.{k}={getattr(args, k)}" for k in ("seed", "frames", "session", "moved", "removed")), *args.sets]).synth
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        t0 = time.perf_counter()
        write_sequence(root / "session1", cfg1, overwrite=True)
        summary = write_sequence(root / f"session{args.session}", cfg2, overwrite=True)
        t_write = time.perf_counter() - t0
        T1 = read_tum(root / "session1" / "groundtruth.tum").T_world_cam
        T2 = read_tum(root / f"session{args.session}" / "groundtruth.tum").T_world_cam
        near = pose_overlap(T1, T2)
        same_index = np.linalg.norm(T1[:, :3, 3] - T2[:, :3, 3], axis=1)
        t0 = time.perf_counter()
        views = view_overlap(cfg1, cfg2, T1, T2)
        ok, dt, dr = localisation(root / "session1", root / f"session{args.session}", config, args.kf_every)
        t_eval = time.perf_counter() - t0
    n = len(T2)
    print(f"seed {args.seed}, session {args.session} vs session 1, {n} frames each, {cfg1.width_px}x{cfg1.height_px}")
    print(summary.text())
    print(f"poses: {near.mean():.1%} of session-{args.session} frames have a session-1 frame within 0.5 m and 30 deg; "
          f"same frame index apart by {np.median(same_index):.2f} m (median)")  # fmt: skip
    print(f"views: best shared fraction with a session-1 frame median {np.median(views):.2f}, >= 0.5 for {np.mean(views >= 0.5):.1%}")
    good = (dt < 0.1) & (dr < 5.0) if len(dt) else np.zeros(0, bool)
    print(f"localisation against {int(np.ceil(args.frames / args.kf_every))} session-1 keyframes (every {args.kf_every}th frame): "
          f"{ok.mean():.1%} of frames localised, {good.sum() / n:.1%} within 10 cm and 5 deg"
          + (f"; error median {np.median(dt) * 100:.1f} cm / {np.median(dr):.2f} deg, max {dt.max() * 100:.1f} cm" if len(dt) else ""))  # fmt: skip
    print(f"time: writing {t_write:.0f} s, evaluating {t_eval:.0f} s")


if __name__ == "__main__":
    main()
