"""The floors a room may have (pure numerics, seeded): carpet, polished concrete, tiles,
lino. Each is a texture in floor coordinates (texel (col, row) <-> metres) and a gain
for the tiled close-up detail.

Carpet (``textures.carpet``) is rich in corners at every scale: the clean world's floor.
The others are what makes a real floor hard for a feature tracker and a block
classifier: polished concrete is low in texture (broad mottling, sparse small aggregate),
tiles repeat one grout corner every 20-40 cm, lino is a near-uniform sheet whose fleck
print repeats exactly.
"""

from __future__ import annotations

from enum import Enum

import cv2
import numpy as np
from numpy.typing import NDArray

from sgnav.sim.textures import carpet, fbm, to_u8, value_noise

UInt8Image = NDArray[np.uint8]


class FloorKind(Enum):
    """The floor's material."""

    CARPET = "carpet"
    CONCRETE = "concrete"
    TILES = "tiles"
    LINO = "lino"


# How strongly the detail texture (pile and grain at 0.5-3 mm) modulates each floor:
# a carpet's pile is deep, polished and sealed floors have next to none.
FLOOR_DETAIL_GAINS = {FloorKind.CARPET: 0.52, FloorKind.CONCRETE: 0.10,
                      FloorKind.TILES: 0.08, FloorKind.LINO: 0.06}


def floor_texture(rng: np.random.Generator, shape: tuple[int, int], texel_m: float,
                  kind: FloorKind) -> UInt8Image:
    """The floor's texture (rows, cols) -> (rows, cols, 3) BGR, ``texel_m`` m a texel."""
    if kind is FloorKind.CARPET:
        return carpet(rng, shape, texel_m)
    if kind is FloorKind.CONCRETE:
        return concrete(rng, shape, texel_m)
    if kind is FloorKind.TILES:
        return tiles(rng, shape, texel_m)
    return lino(rng, shape, texel_m)


def concrete(rng: np.random.Generator, shape: tuple[int, int], texel_m: float) -> UInt8Image:
    """Polished concrete: a grey (warm or cool) mottled at 40 and 8 cm by a few per cent,
    a faint grain, sparse aggregate flecks of 1-4 mm a few grey levels off, and rare
    darker stains."""
    h, w = shape
    mm = 1e-3 / texel_m
    grey = float(rng.uniform(135.0, 180.0))
    tint = np.array([1.0, 1.0, 1.0]) + rng.uniform(-0.04, 0.04) * np.array([1.0, 0.0, -1.0])
    mottle = 1.0 + fbm(rng, shape, (400 * mm, 80 * mm), (0.05, 0.03))
    grain = 1.0 + 0.015 * rng.standard_normal(shape).astype(np.float32)
    img = (grey * mottle * grain)[..., None] * tint[None, None, :].astype(np.float32)
    img8 = to_u8(img)
    n = int(h * w / (60 * mm) ** 2)  # about one fleck per 6 x 6 cm
    for _ in range(n):
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        r = max(1, int(round(rng.uniform(0.5, 2.0) * mm)))
        g = int(np.clip(grey * rng.uniform(0.82, 1.12), 0, 255))
        cv2.circle(img8, (x, y), r, (g, g, g), -1, cv2.LINE_AA)
    for _ in range(int(h * w / (1500 * mm) ** 2)):  # a stain per 1.5 x 1.5 m
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        axes = (int(rng.uniform(30, 150) * mm), int(rng.uniform(20, 100) * mm))
        stain = img8.copy()
        cv2.ellipse(stain, (x, y), axes, float(rng.uniform(0, 180)), 0, 360,
                    (int(0.9 * grey),) * 3, -1, cv2.LINE_AA)
        cv2.addWeighted(stain, 0.5, img8, 0.5, 0.0, dst=img8)
    return cv2.GaussianBlur(img8, (3, 3), 0)


def tiles(rng: np.random.Generator, shape: tuple[int, int], texel_m: float) -> UInt8Image:
    """Square ceramic tiles of 20, 30 or 40 cm on the floor's axes in 3-6 mm grout; each
    tile's colour a little off the others', a faint marbling inside."""
    h, w = shape
    mm = 1e-3 / texel_m
    palette = np.array([[200, 205, 210], [150, 160, 170], [120, 135, 160], [90, 95, 100],
                        [170, 185, 200]], np.float32)
    base = palette[int(rng.integers(0, len(palette)))]
    pitch = float(rng.choice([200.0, 300.0, 400.0])) * mm
    grout_w = float(rng.uniform(3.0, 6.0)) * mm
    grout = base * float(rng.choice([0.55, 1.25]))
    rows_i = (np.arange(h)[:, None] / pitch).astype(int)
    cols_i = (np.arange(w)[None, :] / pitch).astype(int)
    n_r, n_c = int(rows_i.max()) + 1, int(cols_i.max()) + 1
    tile_gain = rng.uniform(0.96, 1.04, size=(n_r, n_c)).astype(np.float32)
    marble = 1.0 + fbm(rng, shape, (60 * mm, 15 * mm), (0.025, 0.015))
    img = base[None, None, :] * (tile_gain[rows_i, cols_i] * marble)[..., None]
    # Grout: within grout_w / 2 of a tile edge along either axis.
    dr = np.abs((np.arange(h) + 0.5) % pitch - 0.5 * pitch)[:, None] > 0.5 * (pitch - grout_w)
    dc = np.abs((np.arange(w) + 0.5) % pitch - 0.5 * pitch)[None, :] > 0.5 * (pitch - grout_w)
    img[dr | dc] = grout
    return cv2.GaussianBlur(to_u8(img), (3, 3), 0)


def lino(rng: np.random.Generator, shape: tuple[int, int], texel_m: float) -> UInt8Image:
    """Lino: a sheet colour, faint broad shading, and a print of small flecks in a 10 cm
    square that repeats exactly across the floor."""
    h, w = shape
    mm = 1e-3 / texel_m
    palette = np.array([[150, 170, 180], [110, 140, 150], [170, 160, 140], [120, 120, 125],
                        [140, 150, 120]], np.float32)
    base = palette[int(rng.integers(0, len(palette)))]
    period = max(8, int(round(100 * mm)))
    cell = np.full((period, period, 3), base, np.float32)
    cell8 = to_u8(cell)
    for _ in range(int(rng.integers(12, 25))):
        x, y = int(rng.integers(0, period)), int(rng.integers(0, period))
        r = max(1, int(round(rng.uniform(0.5, 1.5) * mm)))
        col = tuple(int(c) for c in np.clip(base * rng.uniform(0.7, 1.25), 0, 255))
        for dx in (-period, 0, period):  # wrap so that the cell tiles seamlessly
            for dy in (-period, 0, period):
                cv2.circle(cell8, (x + dx, y + dy), r, col, -1, cv2.LINE_AA)
    reps = (h // period + 1, w // period + 1, 1)
    img = np.tile(cell8, reps)[:h, :w].astype(np.float32)
    img *= (1.0 + 0.03 * value_noise(rng, shape, 500 * mm))[..., None]
    return to_u8(img)
