"""Procedural surface textures (tiles, parquet, wood grain, fabric, wallpaper, posters) drawn from a seed.

Every texture is an S x S x 3 uint8 RGB image that tiles seamlessly where it is meant to repeat
(floors, walls, fabric, wood). They carry real corners (grout crossings, plank ends, checks,
motifs, printed shapes) so that feature detectors behave as in a furnished room. All randomness
comes from the `numpy.random.Generator` passed in, so a seed fixes every texel.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Material:
    """One texture of the atlas and how large one repeat of it is in the world."""

    name: str
    repeat_m: float  # side of one texture repeat on a surface, m
    kind: str  # texture family, for documentation and tests


def _wrap_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Seamless value noise in [0, 1]: a random periodic grid upsampled with cubic interpolation."""
    grid = rng.random((cells, cells)).astype(np.float32)
    tiled = np.tile(grid, (3, 3))
    big = cv2.resize(tiled, (3 * size, 3 * size), interpolation=cv2.INTER_CUBIC)
    return np.clip(big[size : 2 * size, size : 2 * size], 0.0, 1.0)


def _fbm(rng: np.random.Generator, size: int, base_cells: int = 4, octaves: int = 4) -> np.ndarray:
    out = np.zeros((size, size), np.float32)
    amp, total = 1.0, 0.0
    for o in range(octaves):
        cells = min(base_cells * 2**o, size)
        out += amp * _wrap_noise(rng, size, cells)
        total += amp
        amp *= 0.5
    return out / total


def _colour(rng: np.random.Generator, lo: float = 0.15, hi: float = 0.95) -> np.ndarray:
    return rng.uniform(lo, hi, 3).astype(np.float32)


def _to_u8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)


def tiles(rng: np.random.Generator, size: int, n: int = 4) -> np.ndarray:
    """Square ceramic tiles with dark grout, each tile a slightly different shade, speckled."""
    base = _colour(rng, 0.45, 0.95)
    grout = base * rng.uniform(0.25, 0.45)
    cell = size // n
    img = np.zeros((size, size, 3), np.float32)  # every texel defined (a size not divisible by the rows leaves some)
    for i in range(n):
        for j in range(n):
            shade = base * rng.uniform(0.82, 1.12) + rng.normal(0, 0.03, 3).astype(np.float32)
            img[i * cell : (i + 1) * cell, j * cell : (j + 1) * cell] = shade
    speck = _fbm(rng, size, 16, 3)[..., None]
    img *= 0.85 + 0.3 * speck
    g = max(2, size // 64)
    yy, xx = np.mgrid[0:size, 0:size]
    line = ((yy % cell) < g) | ((xx % cell) < g)
    img[line] = grout
    # a few decorated tiles: a diamond in contrasting colour
    accent = _colour(rng)
    for _ in range(rng.integers(2, 5)):
        i, j = rng.integers(0, n, 2)
        cy, cx = i * cell + cell / 2, j * cell + cell / 2
        diamond = (np.abs(yy - cy) + np.abs(xx - cx)) < cell * 0.3
        img[diamond] = accent
    return _to_u8(img)


def parquet(rng: np.random.Generator, size: int, planks: int = 6) -> np.ndarray:
    """Wooden floor planks with staggered ends, grain and darker joints."""
    base = np.array([0.62, 0.42, 0.24], np.float32) * rng.uniform(0.6, 1.25)
    img = np.zeros((size, size, 3), np.float32)  # every texel defined (a size not divisible by the rows leaves some)
    ph = size // planks
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    warp = _fbm(rng, size, 4, 3)
    for p in range(planks):
        rows = slice(p * ph, (p + 1) * ph)
        offset = int(rng.integers(0, size))
        length = size // int(rng.integers(1, 3))
        x_local = (xx[rows] + offset) % size
        seg = (x_local // length).astype(int)
        shade = rng.uniform(0.75, 1.2, 8)[seg % 8][..., None]
        freq = rng.uniform(0.25, 0.6)
        grain = 0.5 + 0.5 * np.sin((yy[rows] * freq + 18.0 * warp[rows] + x_local * 0.01) * 1.3)
        img[rows] = base * shade * (0.78 + 0.3 * grain[..., None])
        joint = (x_local % length) < 2
        img[rows][joint] = base * 0.3
    img[(yy.astype(int) % ph) < 2] = base * 0.3
    return _to_u8(img)


def wood(rng: np.random.Generator, size: int) -> np.ndarray:
    """Furniture wood: long grain lines with a few knots (tiles along the grain)."""
    base = np.array([0.55, 0.36, 0.2], np.float32) * rng.uniform(0.5, 1.4)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    warp = _fbm(rng, size, 3, 3)
    k = 2 * np.pi * int(rng.integers(10, 22)) / size
    grain = 0.5 + 0.5 * np.sin(yy * k + 9.0 * warp)
    fine = _fbm(rng, size, 32, 2)
    img = base * (0.7 + 0.35 * grain[..., None] + 0.15 * fine[..., None])
    for _ in range(int(rng.integers(1, 4))):
        cy, cx = rng.uniform(0, size, 2)
        r = rng.uniform(4, 10) * size / 256
        d = np.hypot(yy - cy, (xx - cx) * 0.5)
        img[d < r] *= 0.45
        ring = np.abs(d - 1.6 * r) < 1.2
        img[ring] *= 0.7
    return _to_u8(img)


def fabric(rng: np.random.Generator, size: int) -> np.ndarray:
    """Patterned fabric: tartan, checks, dots or houndstooth-like blocks, with a weave texture."""
    kind = int(rng.integers(0, 3))
    a, b, c = _colour(rng, 0.1, 0.9), _colour(rng, 0.1, 0.9), _colour(rng, 0.1, 0.9)
    yy, xx = np.mgrid[0:size, 0:size]
    period = size // int(rng.choice([4, 8]))
    if kind == 0:  # tartan
        sx = ((xx % period) < period * 0.35).astype(np.float32)
        sy = ((yy % period) < period * 0.35).astype(np.float32)
        thin = (((xx % period) - period * 0.65) ** 2 < 4) | (((yy % period) - period * 0.65) ** 2 < 4)
        img = a * (1 - 0.5 * (sx + sy))[..., None] + b * (0.5 * (sx + sy))[..., None]
        img[thin] = c
    elif kind == 1:  # checks
        chk = ((xx // (period // 2)) + (yy // (period // 2))) % 2
        img = np.where(chk[..., None] == 1, a, b)
        img = img.astype(np.float32)
    else:  # dots on a grid
        img = np.broadcast_to(a, (size, size, 3)).copy()
        cy = (yy % period) - period / 2
        cx = (xx % period) - period / 2
        img[(cy**2 + cx**2) < (period * 0.28) ** 2] = b
        img[(np.abs(cy) < 1.5) | (np.abs(cx) < 1.5)] = c * 0.8 + a * 0.2
    weave = 0.88 + 0.12 * (((xx + yy) % 4) < 2)
    return _to_u8(img * weave[..., None])


def wallpaper(rng: np.random.Generator, size: int) -> np.ndarray:
    """Wallpaper: stripes plus a repeated motif (diamonds, squares, crosses), seamless."""
    base = _colour(rng, 0.55, 0.92)
    ink = base * rng.uniform(0.35, 0.65) + rng.normal(0, 0.05, 3).astype(np.float32)
    yy, xx = np.mgrid[0:size, 0:size]
    period = size // int(rng.choice([4, 8]))
    img = np.broadcast_to(base, (size, size, 3)).astype(np.float32).copy()
    stripes = (xx % period) < max(2, period // 10)
    img[stripes] = ink * 1.1
    cy = (yy % period) - period / 2
    cx = (xx % period) - period / 2
    motif = int(rng.integers(0, 3))
    if motif == 0:
        m = (np.abs(cy) + np.abs(cx)) < period * 0.25
    elif motif == 1:
        m = (np.abs(cy) < period * 0.16) & (np.abs(cx) < period * 0.16)
    else:
        m = ((np.abs(cy) < period * 0.05) & (np.abs(cx) < period * 0.25)) | (
            (np.abs(cx) < period * 0.05) & (np.abs(cy) < period * 0.25)
        )
    img[m] = ink
    img *= (0.92 + 0.16 * _fbm(rng, size, 8, 2))[..., None]
    return _to_u8(img)


def bricks(rng: np.random.Generator, size: int) -> np.ndarray:
    """Painted brick wall: staggered courses with mortar lines."""
    base = _colour(rng, 0.4, 0.85)
    mortar = np.float32(0.85) * np.ones(3, np.float32)
    rows = 8
    bh = size // rows
    bw = size // 4
    img = np.zeros((size, size, 3), np.float32)  # every texel defined (a size not divisible by the rows leaves some)
    yy, xx = np.mgrid[0:size, 0:size]
    for r in range(rows):
        sl = slice(r * bh, (r + 1) * bh)
        shift = (bw // 2) * (r % 2)
        xi = (xx[sl] + shift) % size
        seg = xi // bw
        shade = rng.uniform(0.8, 1.15, 4)[seg][..., None]
        img[sl] = base * shade
        img[sl][(xi % bw) < 3] = mortar
    img[(yy % bh) < 3] = mortar
    img *= (0.85 + 0.3 * _fbm(rng, size, 16, 2))[..., None]
    return _to_u8(img)


def plain(rng: np.random.Generator, size: int, contrast: float = 0.08) -> np.ndarray:
    """Nearly uniform paint or plastic with faint mottling (ceilings, bare walls, metal)."""
    base = _colour(rng, 0.6, 0.95)
    img = base * (1 - contrast + 2 * contrast * _fbm(rng, size, 4, 3))[..., None]
    return _to_u8(img)


def poster(rng: np.random.Generator, size: int) -> np.ndarray:
    """A printed poster or picture: coloured panels, discs, bars and lines of 'text'."""
    bg = _colour(rng, 0.6, 1.0)
    img = np.broadcast_to(bg, (size, size, 3)).astype(np.float32).copy()
    yy, xx = np.mgrid[0:size, 0:size]
    for _ in range(int(rng.integers(4, 9))):
        col = _colour(rng, 0.0, 1.0)
        if rng.random() < 0.5:
            x0, y0 = rng.integers(0, size - 16, 2)
            w, h = rng.integers(16, size // 2, 2)
            img[y0 : y0 + h, x0 : x0 + w] = col
        else:
            cx, cy = rng.uniform(0, size, 2)
            r = rng.uniform(size * 0.05, size * 0.22)
            img[(yy - cy) ** 2 + (xx - cx) ** 2 < r * r] = col
    # text-like lines of small blocks
    ink = _colour(rng, 0.0, 0.3)
    y = int(rng.integers(size // 2, size * 3 // 4))
    while y < size - 12:
        x = 10
        while x < size - 20:
            w = int(rng.integers(6, 22))
            img[y : y + 7, x : x + w] = ink
            x += w + int(rng.integers(4, 8))
        y += 14
    frame = max(3, size // 40)
    img[:frame], img[-frame:], img[:, :frame], img[:, -frame:] = 0.1, 0.1, 0.1, 0.1
    return _to_u8(img)


def screen(rng: np.random.Generator, size: int) -> np.ndarray:
    """A lit screen (tv, monitor) showing a dim picture inside a dark bezel."""
    img = poster(rng, size).astype(np.float32) * 0.55
    bezel = size // 16
    img[:bezel], img[-bezel:], img[:, :bezel], img[:, -bezel:] = 12.0, 12.0, 12.0, 12.0
    return np.clip(img, 0, 255).astype(np.uint8)


def book_spines(rng: np.random.Generator, size: int) -> np.ndarray:
    """Rows of book spines (the front of a filled bookshelf)."""
    img = np.zeros((size, size, 3), np.float32)
    x = 0
    while x < size:
        w = int(rng.integers(size // 40, size // 12))
        col = _colour(rng, 0.05, 0.9)
        img[:, x : x + w] = col
        band = int(rng.integers(size // 10, size // 2))
        img[band : band + size // 30, x : x + w] = 1.0 - col
        img[:, x : x + 1] = 0.05
        x += w
    return _to_u8(img)


def cardboard(rng: np.random.Generator, size: int) -> np.ndarray:
    """Brown cardboard with a tape strip and printed labels."""
    base = np.array([0.68, 0.52, 0.33], np.float32) * rng.uniform(0.85, 1.15)
    img = base * (0.9 + 0.2 * _fbm(rng, size, 8, 3))[..., None]
    tape = slice(size // 2 - size // 16, size // 2 + size // 16)
    img[tape] = base * 1.2
    for _ in range(3):
        x0, y0 = rng.integers(size // 8, size * 5 // 8, 2)
        img[y0 : y0 + size // 10, x0 : x0 + size // 5] = (0.1, 0.1, 0.1)
        img[y0 + 3 : y0 + size // 10 - 3, x0 + 3 : x0 + size // 5 - 3] = (0.95, 0.95, 0.9)
    return _to_u8(np.clip(img, 0, 1))


# name -> (generator, repeat size in metres). The atlas is built in this order.
FAMILIES = {
    "tiles": (tiles, 1.2),
    "parquet": (parquet, 1.6),
    "wood": (wood, 0.9),
    "fabric": (fabric, 0.5),
    "wallpaper": (wallpaper, 0.9),
    "bricks": (bricks, 1.2),
    "plain": (plain, 2.0),
    "poster": (poster, 1.0),
    "screen": (screen, 1.0),
    "books": (book_spines, 0.8),
    "cardboard": (cardboard, 0.5),
}


class TextureAtlas:
    """All textures of one house, stacked into one (M, S, S, 3) uint8 array for vectorised lookup."""

    def __init__(self, rng: np.random.Generator, size: int) -> None:
        self.size = size
        self.materials: list[Material] = []
        self._images: list[np.ndarray] = []
        self._rng = rng

    def add(self, kind: str, repeat_m: float | None = None, **kwargs) -> int:
        """Draw a new texture of family `kind`; returns its material index."""
        fn, default_repeat = FAMILIES[kind]
        img = fn(self._rng, self.size, **kwargs)
        self._images.append(img)
        self.materials.append(Material(f"{kind}{len(self.materials)}", repeat_m or default_repeat, kind))
        return len(self.materials) - 1

    def array(self) -> np.ndarray:
        return np.stack(self._images, axis=0)
