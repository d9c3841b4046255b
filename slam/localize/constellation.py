"""Matching a constellation of local object landmarks to a map's landmarks: the rigid transform
T_map_local (metres, map frame), which landmarks match, and how sure the match is. Pure: typed
inputs and outputs, no I/O (slam/localize/landmarks.py reads and writes the files).

1. Hypotheses. With an up vector in both frames (landmarks.json `up`), local up is turned onto
   map up and each hypothesis is 2 points + up: a pair of local landmarks (horizontally at least
   `min_baseline_m` apart) and a pair of map landmarks of the same classes whose separation
   agrees (3D length and height difference within `pair_tolerance_m`) fix the yaw about up and
   the translation. Without up, each hypothesis is a triplet of local landmarks and a same-class
   map triplet of agreeing side lengths, fitted by Umeyama (Kabsch). Above `max_hypotheses`
   a seeded random subset is kept.
2. Scoring. Each local landmark joins its nearest same-class map landmark within
   `match_radius_m` of its transformed centroid; score = sum of (1 - (d / radius)^2) (MSAC).
3. Modes. The best-scoring hypotheses are refined in turn (at most `refine_modes` distinct
   modes; a hypothesis whose transform moves the local constellation's centre less than
   `distinct_m` from, and turns less than `distinct_deg` from, an already refined one belongs
   to it): one-to-one matches (nearest first), then Gauss-Newton on SE(3) over all matched
   pairs, each weighted by its two centroid covariances plus `sigma_floor_m`^2 (the offsets of
   partial views), with a soft prior (`up_sigma_deg`) that keeps the two up vectors aligned;
   repeated while the matches change.
4. Verdict. With a free-space test (`missing`, slam/localize/visibility.py) each mode also
   counts the unmatched map landmarks it puts where the robot's depth sees free space; modes
   rank by support = matches - missing. Localised when the best mode matches at least
   `min_matches` landmarks with an RMS centroid residual within `max_rms_m`, at least
   `min_matched_fraction` of the local landmarks (a right placement explains most of what the
   robot saw), leaves at most `max_missing` missing, has `min_margin` more support than the
   second best distinct mode (symmetric or repeated arrangements fit equally well and are
   refused), and its matches are unlikely by chance (a contrario): the expected number of
   placements as good in a map of the same landmarks with the local constellation dropped at
   random, NFA = hypotheses x C(n - s, k - s) x prod p_i over the k - s matches left when the s
   seed landmarks (2 with up, 3 without) are the most telling ones, where a local landmark of
   class c meets one of the n_c map landmarks of its class by chance with p = n_c x (disc of
   `match_radius_m`) / (the map's extent across up) (a ball / its box without up); log10 NFA
   must stay within `max_log10_nfa`. A picture among ten in the map tells little, a unique sofa
   much.
   The covariance is the inverse information of the refinement, scaled up by the residuals'
   variance factor when it exceeds 1.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations
from math import comb
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from slam.se3 import skew, transform_points, umeyama_alignment


@dataclass(frozen=True)
class Constellation:
    """Object landmarks in one frame: ids (N,), class names (N,), centroids (N, 3) m,
    centroid covariances (N, 3, 3) m^2, and the frame's unit up vector (None: unknown)."""

    ids: np.ndarray
    classes: tuple[str, ...]
    centroids_m: np.ndarray
    covariances_m2: np.ndarray
    up: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.ids)
        if len(self.classes) != n or self.centroids_m.shape != (n, 3) or self.covariances_m2.shape != (n, 3, 3):
            raise ValueError(f"constellation of {n} ids with {len(self.classes)} classes, centroids {self.centroids_m.shape}, covariances {self.covariances_m2.shape}")

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class MatchParams:
    """What counts as a match (localize.landmark_* keys of the configuration)."""

    match_radius_m: float = 0.4
    pair_tolerance_m: float = 0.3
    min_baseline_m: float = 0.3
    sigma_floor_m: float = 0.1
    up_sigma_deg: float = 3.0
    use_up: bool = True
    min_matches: int = 3
    max_rms_m: float = 0.2
    min_margin: int = 1
    max_hypotheses: int = 20000
    refine_modes: int = 5
    distinct_m: float = 0.5
    distinct_deg: float = 20.0
    max_log10_nfa: float = 0.0
    max_missing: int = 0
    min_matched_fraction: float = 0.6
    seed: int = 0


@dataclass
class Mode:
    """One refined hypothesis: T_map_local (4, 4), its matches (local index, map index), the
    centroid residuals (m) and the 6x6 information of the fit (about the map origin)."""

    T_map_local: np.ndarray
    pairs: list[tuple[int, int]]
    residuals_m: np.ndarray
    information: np.ndarray
    chi2: float
    log10_nfa: float = float("inf")
    missing: list[int] = field(default_factory=list)  # unmatched map indices seen as free space

    @property
    def support(self) -> int:
        """Matches less missing landmarks: what ranks placements."""
        return len(self.pairs) - len(self.missing)

    @property
    def n_matched(self) -> int:
        return len(self.pairs)

    @property
    def rms_m(self) -> float:
        return float(np.sqrt(np.mean(self.residuals_m**2))) if len(self.residuals_m) else float("inf")


@dataclass
class MatchResult:
    """The verdict: `localised`, the best mode (None when there were no hypotheses), the second
    best distinct mode's match count, the hypotheses tried, and why it was refused ('' if not)."""

    localised: bool
    best: Mode | None
    second_support: int
    hypotheses: int
    modes: list[Mode] = field(default_factory=list)
    reason: str = ""


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector `a` onto unit vector `b`."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.dot(a, b))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return Rotation.from_rotvec(np.pi * perp / np.linalg.norm(perp)).as_matrix()
    return Rotation.from_rotvec(axis / s * np.arctan2(s, c)).as_matrix()


def _same_class(local: Constellation, map_: Constellation) -> np.ndarray:
    """(N_local, N_map) bool: same class name."""
    return np.array(local.classes, dtype=object)[:, None] == np.array(map_.classes, dtype=object)[None, :]


def _map_pairs(map_: Constellation, compat: np.ndarray, a: int, b: int) -> np.ndarray:
    """(K, 2) map index pairs of the classes of local landmarks a and b (distinct landmarks)."""
    ja, jb = np.nonzero(compat[a])[0], np.nonzero(compat[b])[0]
    if not len(ja) or not len(jb):
        return np.zeros((0, 2), int)
    pa, pb = np.meshgrid(ja, jb, indexing="ij")
    pairs = np.stack([pa.ravel(), pb.ravel()], 1)
    return pairs[pairs[:, 0] != pairs[:, 1]]


def _up_hypotheses(local: Constellation, map_: Constellation, compat: np.ndarray, p: MatchParams) -> np.ndarray:
    """(H, 4, 4) T_map_local from 2 points + up."""
    up = map_.up / np.linalg.norm(map_.up)
    R_up = rotation_between(local.up, up)
    pl = local.centroids_m @ R_up.T
    pm = map_.centroids_m
    out = []
    for a, b in combinations(range(len(local)), 2):
        dl = pl[b] - pl[a]
        hl = dl - np.dot(dl, up) * up
        if np.linalg.norm(hl) < p.min_baseline_m:
            continue
        pairs = _map_pairs(map_, compat, a, b)
        if not len(pairs):
            continue
        dm = pm[pairs[:, 1]] - pm[pairs[:, 0]]
        ok = (np.abs(np.linalg.norm(dm, axis=1) - np.linalg.norm(dl)) <= p.pair_tolerance_m) & \
             (np.abs(dm @ up - np.dot(dl, up)) <= p.pair_tolerance_m)
        for ja, jb in pairs[ok]:
            hm = pm[jb] - pm[ja]
            hm = hm - np.dot(hm, up) * up
            yaw = np.arctan2(np.dot(np.cross(hl, hm), up), np.dot(hl, hm))
            R = Rotation.from_rotvec(yaw * up).as_matrix() @ R_up
            t = 0.5 * (pm[ja] + pm[jb]) - R @ (0.5 * (local.centroids_m[a] + local.centroids_m[b]))
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, t
            out.append(T)
    return np.array(out).reshape(-1, 4, 4)


def _triplet_hypotheses(local: Constellation, map_: Constellation, compat: np.ndarray, p: MatchParams) -> np.ndarray:
    """(H, 4, 4) T_map_local from triplets (Umeyama), side lengths within pair_tolerance_m."""
    pl, pm = local.centroids_m, map_.centroids_m
    out = []
    for a, b, c in combinations(range(len(local)), 3):
        tri = pl[[a, b, c]]
        sides = np.linalg.norm(tri - tri[[1, 2, 0]], axis=1)
        if np.linalg.norm(np.cross(tri[1] - tri[0], tri[2] - tri[0])) < p.min_baseline_m**2:
            continue  # nearly collinear: the rotation about the line is free
        cand = [np.nonzero(compat[i])[0] for i in (a, b, c)]
        if not all(len(x) for x in cand):
            continue
        g = np.stack(np.meshgrid(*cand, indexing="ij"), -1).reshape(-1, 3)
        g = g[(g[:, 0] != g[:, 1]) & (g[:, 1] != g[:, 2]) & (g[:, 0] != g[:, 2])]
        msides = np.linalg.norm(pm[g] - pm[g[:, [1, 2, 0]]], axis=2)
        for trip in g[np.all(np.abs(msides - sides) <= p.pair_tolerance_m, axis=1)]:
            try:
                R, t, _ = umeyama_alignment(tri, pm[trip])
            except ValueError:
                continue
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, t
            out.append(T)
    return np.array(out).reshape(-1, 4, 4)


def hypotheses(local: Constellation, map_: Constellation, p: MatchParams) -> np.ndarray:
    """(H, 4, 4) candidate T_map_local: 2 points + up when both frames know up (and
    `use_up`), else triplets; at most `max_hypotheses` (a seeded random subset)."""
    compat = _same_class(local, map_)
    if _with_up(local, map_, p):
        H = _up_hypotheses(local, map_, compat, p)
    else:
        H = _triplet_hypotheses(local, map_, compat, p)
    if len(H) > p.max_hypotheses:
        H = H[np.sort(np.random.default_rng(p.seed).choice(len(H), p.max_hypotheses, replace=False))]
    return H


def score(H: np.ndarray, local: Constellation, map_: Constellation, p: MatchParams) -> tuple[np.ndarray, np.ndarray]:
    """MSAC scores (H,) and inlier counts (H,) of hypotheses H (H, 4, 4)."""
    compat = _same_class(local, map_)
    out_s, out_n = np.zeros(len(H)), np.zeros(len(H), int)
    for lo in range(0, len(H), 2000):  # bounded memory: 2000 x N_local x N_map distances
        T = H[lo:lo + 2000]
        q = np.einsum("hij,nj->hni", T[:, :3, :3], local.centroids_m) + T[:, None, :3, 3]
        d2 = ((q[:, :, None, :] - map_.centroids_m[None, None]) ** 2).sum(-1)
        d2 = np.where(compat[None], d2, np.inf).min(axis=2)
        inl = d2 <= p.match_radius_m**2
        out_s[lo:lo + 2000] = np.where(inl, 1.0 - d2 / p.match_radius_m**2, 0.0).sum(1)
        out_n[lo:lo + 2000] = inl.sum(1)
    return out_s, out_n


def _pairs(T: np.ndarray, local: Constellation, map_: Constellation, p: MatchParams) -> list[tuple[int, int]]:
    """One-to-one same-class matches within match_radius_m under T, nearest first."""
    q = transform_points(T, local.centroids_m)
    d = np.linalg.norm(q[:, None] - map_.centroids_m[None], axis=2)
    d[~_same_class(local, map_)] = np.inf
    pairs, used_l, used_m = [], set(), set()
    for i, j in zip(*np.unravel_index(np.argsort(d, axis=None), d.shape)):
        if d[i, j] > p.match_radius_m:
            break
        if i not in used_l and j not in used_m:
            pairs.append((int(i), int(j)))
            used_l.add(i)
            used_m.add(j)
    return sorted(pairs)


def _normal_equations(T: np.ndarray, pairs, local: Constellation, map_: Constellation, p: MatchParams,
                      pivot: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Information H (6, 6), gradient g (6,), chi2 and residuals (m) of the fit at T, for the
    perturbation p' = c + exp(w) (p - c) + tau about `pivot` c (x = (tau, w), map frame)."""
    i, j = np.array([a for a, _ in pairs]), np.array([b for _, b in pairs])
    R, t = T[:3, :3], T[:3, 3]
    q = local.centroids_m[i] @ R.T + t
    r = q - map_.centroids_m[j]
    S = map_.covariances_m2[j] + R @ local.covariances_m2[i] @ R.T + p.sigma_floor_m**2 * np.eye(3)
    W = np.linalg.inv(S)
    J = np.concatenate([np.broadcast_to(np.eye(3), (len(i), 3, 3)), -skew(q - pivot)], axis=2)  # (n, 3, 6)
    H = np.einsum("nki,nkl,nlj->ij", J, W, J)
    g = np.einsum("nki,nkl,nl->i", J, W, r)
    chi2 = float(np.einsum("ni,nij,nj->", r, W, r))
    if _with_up(local, map_, p):
        um = map_.up / np.linalg.norm(map_.up)
        u = R @ (local.up / np.linalg.norm(local.up))
        ru = np.cross(um, u)
        Ju = np.zeros((3, 6))
        Ju[:, 3:] = -skew(um) @ skew(u)
        w = 1.0 / np.deg2rad(p.up_sigma_deg) ** 2
        H += w * Ju.T @ Ju
        g += w * Ju.T @ ru
        chi2 += w * float(ru @ ru)
    return H, g, chi2, np.linalg.norm(r, axis=1)


def _apply(T: np.ndarray, x: np.ndarray, pivot: np.ndarray) -> np.ndarray:
    dR = Rotation.from_rotvec(x[3:]).as_matrix()
    out = np.eye(4)
    out[:3, :3] = dR @ T[:3, :3]
    out[:3, 3] = pivot + dR @ (T[:3, 3] - pivot) + x[:3]
    return out


def refine(T: np.ndarray, local: Constellation, map_: Constellation, p: MatchParams, rounds: int = 4) -> Mode | None:
    """Gauss-Newton refinement of T over its one-to-one matches, re-matched while they change;
    None when fewer than 2 pairs match."""
    pairs = _pairs(T, local, map_, p)
    for _ in range(rounds):
        if len(pairs) < 2:
            return None
        for _ in range(5):
            pivot = map_.centroids_m[[b for _, b in pairs]].mean(axis=0)
            H, g, _, _ = _normal_equations(T, pairs, local, map_, p, pivot)
            x = -np.linalg.lstsq(H, g, rcond=1e-10)[0]
            T = _apply(T, x, pivot)
            if np.linalg.norm(x) < 1e-7:
                break
        new = _pairs(T, local, map_, p)
        if new == pairs:
            break
        pairs = new
    if len(pairs) < 2:
        return None
    H, _, chi2, res = _normal_equations(T, pairs, local, map_, p, np.zeros(3))
    return Mode(T, pairs, res, H, chi2)


def _distinct(T: np.ndarray, modes: list[Mode], centre_local: np.ndarray, p: MatchParams) -> bool:
    """Whether T is none of `modes`: it moves the local centre >= distinct_m from each mode's
    placement of it, or turns >= distinct_deg from it."""
    c = T[:3, :3] @ centre_local + T[:3, 3]
    for m in modes:
        cm = m.T_map_local[:3, :3] @ centre_local + m.T_map_local[:3, 3]
        ang = np.rad2deg(np.linalg.norm(Rotation.from_matrix(T[:3, :3] @ m.T_map_local[:3, :3].T).as_rotvec()))
        if np.linalg.norm(c - cm) < p.distinct_m and ang < p.distinct_deg:
            return False
    return True


def _with_up(local: Constellation, map_: Constellation, p: MatchParams) -> bool:
    return p.use_up and local.up is not None and map_.up is not None


def chance_probabilities(map_: Constellation, p: MatchParams, with_up: bool) -> dict[str, float]:
    """Per class: the chance that a local landmark dropped at random into the map's extent lies
    within match_radius_m of one of the map's landmarks of its class."""
    r = p.match_radius_m
    c = map_.centroids_m
    if with_up:
        up = map_.up / np.linalg.norm(map_.up)
        e1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        xy = np.stack([c @ e1, c @ np.cross(up, e1)], 1)
        extent, unit = float(np.prod(np.ptp(xy, axis=0) + 2 * r)), np.pi * r**2
    else:
        extent, unit = float(np.prod(np.ptp(c, axis=0) + 2 * r)), 4.0 / 3.0 * np.pi * r**3
    names, counts = np.unique(np.array(map_.classes, dtype=object), return_counts=True)
    return {str(n): min(1.0, k * unit / extent) for n, k in zip(names, counts)}


def log10_nfa(mode: Mode, local: Constellation, map_: Constellation, p: MatchParams, n_hypotheses: int) -> float:
    """log10 of the number of false alarms of `mode` (module docstring, step 4)."""
    with_up = _with_up(local, map_, p)
    seeds = 2 if with_up else 3
    chance = chance_probabilities(map_, p, with_up)
    probs = sorted(chance[map_.classes[j]] for _, j in mode.pairs)
    k, n = len(probs), len(local)
    if k < seeds:
        return float("inf")
    return float(np.log10(max(n_hypotheses, 1)) + np.log10(comb(n - seeds, k - seeds)) + np.sum(np.log10(probs[seeds:])))


def match_constellation(local: Constellation, map_: Constellation, p: MatchParams = MatchParams(),
                        missing: Callable[[np.ndarray], np.ndarray] | None = None) -> MatchResult:
    """T_map_local and its verdict (module docstring). `missing(T_map_local)`, when given, says
    which map landmarks (N_map,) bool the robot's depth shows free space at under a placement
    (slam/localize/visibility.py)."""
    if len(local) < 2 or len(map_) < 2:
        return MatchResult(False, None, 0, 0, reason=f"too few landmarks ({len(local)} local, {len(map_)} in the map)")
    H = hypotheses(local, map_, p)
    if not len(H):
        return MatchResult(False, None, 0, 0, reason="no pair of local landmarks agrees with a same-class pair of the map")
    s, _ = score(H, local, map_, p)
    centre = local.centroids_m.mean(axis=0)
    modes: list[Mode] = []
    tried: list[Mode] = []
    for h in np.argsort(-s, kind="stable"):
        if len(modes) >= p.refine_modes:
            break
        if not _distinct(H[h], tried, centre, p):
            continue
        m = refine(H[h], local, map_, p)
        if m is None:
            continue
        tried.append(m)
        if _distinct(m.T_map_local, modes, centre, p):
            modes.append(m)
    if not modes:
        return MatchResult(False, None, 0, len(H), reason="no hypothesis keeps two matches")
    for m in modes:
        m.log10_nfa = log10_nfa(m, local, map_, p, len(H))
        if missing is not None:
            matched = {j for _, j in m.pairs}
            m.missing = [int(j) for j in np.nonzero(missing(m.T_map_local))[0] if j not in matched]
    modes.sort(key=lambda m: (-m.support, -m.n_matched, m.rms_m))
    best = modes[0]
    second = modes[1].support if len(modes) > 1 else 0
    reason = ""
    if best.n_matched < p.min_matches:
        reason = f"{best.n_matched} landmarks matched, {p.min_matches} needed"
    elif best.rms_m > p.max_rms_m:
        reason = f"residual RMS {best.rms_m:.3f} m above {p.max_rms_m} m"
    elif best.n_matched < p.min_matched_fraction * len(local):
        reason = f"{best.n_matched} of {len(local)} local landmarks matched, below {p.min_matched_fraction:.0%}"
    elif len(best.missing) > p.max_missing:
        reason = f"{len(best.missing)} map landmarks missing where the placement puts them (the depth sees free space)"
    elif best.support - second < p.min_margin:
        reason = f"ambiguous: the second best placement has support {second}, the best {best.support} (matches less missing landmarks)"
    elif best.log10_nfa > p.max_log10_nfa:
        reason = f"{best.n_matched} matches could be chance (log10 NFA {best.log10_nfa:.2f} above {p.max_log10_nfa})"
    return MatchResult(not reason, best, second, len(H), modes, reason)


def pose_covariance(mode: Mode, local: Constellation, map_: Constellation, p: MatchParams,
                    T_map_cam: np.ndarray) -> np.ndarray:
    """6x6 covariance (position x, y, z m; rotation vector rad, map frame) of the camera pose
    T_map_cam = T_map_local @ T_local_cam that the fit gives, scaled by the variance factor
    chi2 / dof when above 1."""
    H, _, chi2, _ = _normal_equations(mode.T_map_local, mode.pairs, local, map_, p, T_map_cam[:3, 3])
    dof = max(3 * mode.n_matched + (2 if _with_up(local, map_, p) else 0) - 6, 1)
    return np.linalg.pinv(H) * max(1.0, chi2 / dof)
