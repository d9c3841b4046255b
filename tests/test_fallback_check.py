"""The plausibility checks on a fallback pose (frontend/fallback_check.py), on real rendered
frames of the default synthetic walk: the true relative pose of two nearby frames passes with
margin, also with the frame blurred, noisy or darker; the same pose between frames 60 apart (what
ICP returns after a kidnap: a pose near the motion prior, in a place the camera has left) fails;
and the kidnap whose look-alike floor and walls pass against the keyframe fails against the
previous frame. Also the ICP fallback's degeneracy handling (frontend/icp.py), which makes the
poses these checks judge."""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest

from frontend.fallback_check import FallbackChecker
from slam.se3 import invert
from slam.config import load_config
from slam.sources import open_dataset


@pytest.fixture(scope="module")
def walk(small_synth):
    cfg = load_config()
    src = open_dataset(small_synth, cfg)
    frames = list(itertools.islice(iter(src), 0, 151))
    gt = src.ground_truth
    return cfg, src.camera, frames, gt


def _relative(gt, a: int, b: int) -> np.ndarray:
    return invert(gt.T_world_cam[a]) @ gt.T_world_cam[b]  # T_kfa_camb


def _check(cfg, camera, kf, frame, T_kf_cam, rgb=None):
    checker = FallbackChecker(cfg.odometry, camera)
    return checker.check(kf.index, kf.rgb, kf.depth_m, frame.rgb if rgb is None else rgb, frame.depth_m, T_kf_cam)


def test_true_pose_passes_with_margin(walk):
    cfg, camera, frames, gt = walk
    c = cfg.odometry
    for a, b in [(10, 13), (40, 44), (80, 82)]:
        r = _check(cfg, camera, frames[a], frames[b], _relative(gt, a, b))
        assert r.passed, (a, b, r)
        assert r.fitness > c.fallback_min_fitness + 0.2 and r.ncc > c.fallback_min_ncc + 0.2, (a, b, r)


def test_true_pose_passes_on_damaged_frames(walk):
    cfg, camera, frames, gt = walk
    kf, frame = frames[40], frames[43]
    rng = np.random.default_rng(0)
    blurred = cv2.blur(frame.rgb, (15, 15))
    noisy = np.clip(frame.rgb + rng.normal(0, 0.05 * 255, frame.rgb.shape), 0, 255).astype(np.uint8)
    darker = (frame.rgb * 0.6).astype(np.uint8)
    for name, rgb in [("blur", blurred), ("noise", noisy), ("dark", darker)]:
        r = _check(cfg, camera, kf, frame, _relative(gt, 40, 43), rgb)
        assert r.passed, (name, r)


def test_pose_after_a_kidnap_fails(walk):
    """After a kidnap ICP starts from the motion prior (about the last pose) and stays near it:
    the frame 60 later at the pose of the frame 2 after the keyframe is not believed."""
    cfg, camera, frames, gt = walk
    for a in (10, 30, 45):
        r = _check(cfg, camera, frames[a], frames[a + 62], _relative(gt, a, a + 2))
        assert not r.passed, (a, r)
        assert r.ncc < cfg.odometry.fallback_min_ncc - 0.2, (a, r)


def test_right_pose_passes_against_the_previous_frame(walk):
    cfg, camera, frames, gt = walk
    c = cfg.odometry
    for kf, a in [(7, 10), (36, 40), (80, 82)]:
        b = a + 1
        checker = FallbackChecker(c, camera)
        r = checker.check(kf, frames[kf].rgb, frames[kf].depth_m, frames[b].rgb, frames[b].depth_m, _relative(gt, kf, b),
                          (frames[a].depth_m, _relative(gt, kf, a)))
        assert r.passed, (a, r)
        # right poses of the synthetic walks repeat 0.92 and more of the previous frame's depth (benchmarks/fallback_checks.py)
        assert r.depth_previous > c.fallback_min_depth_previous + 0.2, (a, r)


def test_kidnap_onto_look_alike_floor_and_walls_fails_against_the_previous_frame(walk):
    """`kidnap:30@120` on the default walk: the frame after frame 119 shows frame 150, 0.69 m and
    79 deg away. PnP fails; depth ICP from the motion prior settles 80 deg off, where periodic floor
    tiles and papered walls fit the keyframe (frame 119) in depth and correlate with it at about
    0.68: the keyframe checks believe it (that pose went on 41 cm off). Against the previous frame
    (here the keyframe itself) only the floor's depth is repeated, about half of the pixels."""
    from frontend.icp import DepthICP

    cfg, camera, frames, gt = walk
    c = cfg.odometry
    kf, frame = frames[119], frames[150]
    T = DepthICP(c, camera).register(119, kf.depth_m, frame.depth_m, np.eye(4), _relative(gt, 118, 119))
    assert T is not None
    err = invert(_relative(gt, 119, 150)) @ T
    assert np.linalg.norm(err[:3, 3]) > 0.3  # m: a wrong pose
    checker = FallbackChecker(c, camera)
    alone = checker.check(119, kf.rgb, kf.depth_m, frame.rgb, frame.depth_m, T)
    assert alone.passed, alone  # the keyframe checks alone believe it
    r = checker.check(119, kf.rgb, kf.depth_m, frame.rgb, frame.depth_m, T, (kf.depth_m, np.eye(4)))
    assert not r.passed and r.depth_previous < c.fallback_min_depth_previous - 0.05, r


def test_icp_keeps_the_prior_where_a_wall_leaves_it_free(walk):
    """Frame 67 of the default walk sees one wall and the floor: from keyframe 65, the previous
    frame at its true pose and the true motion as the prior, depth ICP alone slides 6.9 cm along
    them; with the prior's translation kept along the two directions the normals leave free
    (odometry.icp_degenerate_ratio) it is within 1 cm. Frame 140, with corners in view, has no
    free direction and keeps ICP's pose."""
    from frontend.icp import DepthICP

    cfg, camera, frames, gt = walk
    errors = {}
    for ratio in (0.0, cfg.odometry.icp_degenerate_ratio):
        c = cfg.odometry.model_copy(update={"icp_degenerate_ratio": ratio})
        for i in (67, 140):
            kf, T_prev = i - 2, _relative(gt, i - 2, i - 1)
            T_prior = T_prev @ invert(_relative(gt, i - 2, i - 2)) @ T_prev
            icp = DepthICP(c, camera)
            T = icp.register(kf, frames[kf].depth_m, frames[i].depth_m, T_prev, T_prior)
            assert T is not None
            errors[ratio, i] = (100 * np.linalg.norm((invert(_relative(gt, kf, i)) @ T)[:3, 3]), icp.degenerate_directions)
    ratio = cfg.odometry.icp_degenerate_ratio
    assert errors[0.0, 67][0] > 5.0 and errors[ratio, 67][0] < 1.0 and errors[ratio, 67][1] == 2, errors
    assert errors[ratio, 140][1] == 0 and errors[ratio, 140][0] == errors[0.0, 140][0], errors
