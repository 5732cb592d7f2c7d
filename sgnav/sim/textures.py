"""Procedural textures for the simulated world (pure numerics, seeded).

Every texture is an image in *surface* coordinates (texel (col, row) <-> metres on the
surface), so a world point has one colour however it is seen: features come from the
world, never from the image grid. The patterns imitate what the robot meets: carpet
(multi-scale noise with pile structure, lint and specks) on the floor, printed boxes
(shapes, stripes, labels, camouflage) and painted walls with posters.
"""

from __future__ import annotations

from enum import Enum

import cv2
import numpy as np
from numpy.typing import NDArray

UInt8Image = NDArray[np.uint8]

_LETTERS = "ABCDEFGHJKLMNPRSTUVWXYZ0123456789"


class FacePattern(Enum):
    """Families of printed patterns a box face or a poster may carry."""

    PRINT = "print"
    CAMO = "camo"
    STRIPES = "stripes"
    MOSAIC = "mosaic"


def value_noise(rng: np.random.Generator, shape: tuple[int, int], cell_texels: float
                ) -> NDArray[np.float32]:
    """Smooth value noise in [-1, 1]-ish, feature size ``cell_texels`` (texels)."""
    h, w = shape
    gh = max(2, int(np.ceil(h / cell_texels)) + 2)
    gw = max(2, int(np.ceil(w / cell_texels)) + 2)
    grid = rng.uniform(-1.0, 1.0, size=(gh, gw)).astype(np.float32)
    big = cv2.resize(grid, (int(round(gw * cell_texels)), int(round(gh * cell_texels))),
                     interpolation=cv2.INTER_CUBIC)
    return big[:h, :w]


def fbm(rng: np.random.Generator, shape: tuple[int, int], cells: tuple[float, ...],
        weights: tuple[float, ...]) -> NDArray[np.float32]:
    out = np.zeros(shape, np.float32)
    for c, wgt in zip(cells, weights, strict=True):
        out += wgt * value_noise(rng, shape, c)
    return out


def to_u8(img: NDArray[np.float32]) -> UInt8Image:
    return np.clip(img, 0.0, 255.0).astype(np.uint8)


def carpet(rng: np.random.Generator, shape: tuple[int, int], texel_m: float) -> UInt8Image:
    """A carpet texture (rows, cols) -> (rows, cols, 3) BGR, ``texel_m`` metres per texel.

    Two-colour fibre mix modulated at 30 cm, 5 cm and 1 cm, a pile of 3-4 mm tufts,
    short oriented fibres, and sparse light and dark specks of 1-4 mm.
    """
    h, w = shape
    mm = 1e-3 / texel_m  # texels per millimetre
    palette = np.array([[70, 90, 120], [110, 120, 130], [60, 70, 60], [120, 100, 80],
                        [90, 80, 110]], np.float32)
    i, j = rng.choice(len(palette), size=2, replace=False)
    c1, c2 = palette[i], palette[j] * 1.25
    mix = np.clip(0.5 + 0.6 * fbm(rng, shape, (300 * mm, 50 * mm), (0.7, 0.5)), 0, 1)
    img = c1[None, None, :] * (1 - mix[..., None]) + c2[None, None, :] * mix[..., None]
    bright = 1.0 + fbm(rng, shape, (120 * mm, 12 * mm), (0.12, 0.10))
    # Pile: band-passed noise at the tuft scale, squashed into blobs.
    tuft = value_noise(rng, shape, 3.5 * mm) - 0.6 * value_noise(rng, shape, 9 * mm)
    tuft = np.tanh(2.5 * tuft)
    # Fibres: white noise smeared along a direction that wanders slowly.
    fib = rng.normal(0.0, 1.0, size=shape).astype(np.float32)
    k = max(3, int(round(2.5 * mm)) | 1)
    fib = 0.5 * cv2.GaussianBlur(fib, (k, 1), 0) + 0.5 * cv2.GaussianBlur(fib, (1, k), 0)
    fib /= max(float(fib.std()), 1e-6)
    shade = bright * (1.0 + 0.22 * tuft + 0.10 * fib)
    img = img * shade[..., None]
    # Specks (lint, crumbs, pattern dots).
    n_specks = int(h * w / (900 * mm * mm))
    ys = rng.integers(0, h, n_specks)
    xs = rng.integers(0, w, n_specks)
    rs = rng.uniform(0.6 * mm, 2.0 * mm, n_specks)
    light = rng.random(n_specks) < 0.5
    img8 = to_u8(img)
    for y, x, r, lt in zip(ys, xs, rs, light, strict=True):
        col = (215, 215, 205) if lt else (25, 25, 30)
        cv2.circle(img8, (int(x), int(y)), max(1, int(round(r))), col, -1, cv2.LINE_AA)
    _carpet_pattern(rng, img8, mm, c1, c2)
    return img8


def _carpet_pattern(rng: np.random.Generator, img: UInt8Image, mm: float,
                    c1: NDArray[np.float32], c2: NDArray[np.float32]) -> None:
    """A woven-in pattern, in place: scattered motifs of 5-30 mm (threads, lozenges,
    rings, flecks) in shades of the carpet's colours, half-blended, so that mid-range
    views have unique corners."""
    h, w = img.shape[:2]
    overlay = img.copy()
    n = int(h * w / (45 * mm) ** 2)
    for _ in range(n):
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        size = rng.uniform(5, 30) * mm
        base = c1 if rng.random() < 0.5 else c2
        col = tuple(int(c) for c in np.clip(base * rng.uniform(0.35, 1.7) + rng.uniform(-30, 30, 3),
                                            0, 255))
        kind = int(rng.integers(0, 4))
        if kind == 0:
            ang = rng.uniform(0, np.pi)
            dx, dy = int(size * np.cos(ang)), int(size * np.sin(ang))
            cv2.line(overlay, (x - dx, y - dy), (x + dx, y + dy), col,
                     max(1, int(rng.uniform(1, 3) * mm)), cv2.LINE_AA)
        elif kind == 1:
            r = int(size / 2)
            pts = np.array([[x, y - r], [x + r // 2, y], [x, y + r], [x - r // 2, y]], np.int32)
            cv2.fillPoly(overlay, [pts], col, cv2.LINE_AA)
        elif kind == 2:
            cv2.circle(overlay, (x, y), max(2, int(size / 2)), col, max(1, int(1.5 * mm)),
                       cv2.LINE_AA)
        else:
            pts = (rng.uniform(-size / 2, size / 2, size=(4, 2)) + [x, y]).astype(np.int32)
            cv2.fillPoly(overlay, [pts], col, cv2.LINE_AA)
    cv2.addWeighted(overlay, 0.6, img, 0.4, 0.0, dst=img)


def _random_colour(rng: np.random.Generator) -> tuple[int, int, int]:
    c = rng.integers(20, 236, size=3)
    return int(c[0]), int(c[1]), int(c[2])


def _random_text(rng: np.random.Generator, n: int) -> str:
    return "".join(_LETTERS[k] for k in rng.integers(0, len(_LETTERS), n))


def _draw_print(rng: np.random.Generator, img: UInt8Image) -> None:
    h, w = img.shape[:2]
    s = min(h, w)
    for _ in range(int(rng.integers(12, 30))):
        kind = rng.integers(0, 4)
        col = _random_colour(rng)
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        size = int(rng.uniform(0.04, 0.3) * s) + 2
        if kind == 0:
            cv2.rectangle(img, (x, y), (x + size, y + int(size * rng.uniform(0.3, 1.5))), col,
                          -1 if rng.random() < 0.7 else max(1, size // 10))
        elif kind == 1:
            cv2.circle(img, (x, y), size // 2, col, -1 if rng.random() < 0.7 else 2,
                       cv2.LINE_AA)
        elif kind == 2:
            x2, y2 = int(rng.integers(0, w)), int(rng.integers(0, h))
            cv2.line(img, (x, y), (x2, y2), col, max(1, size // 12), cv2.LINE_AA)
        else:
            pts = rng.integers(-size, size, size=(int(rng.integers(3, 6)), 2)) + [x, y]
            cv2.fillPoly(img, [pts.astype(np.int32)], col, cv2.LINE_AA)
    _draw_labels(rng, img, int(rng.integers(2, 6)))


def _draw_labels(rng: np.random.Generator, img: UInt8Image, n: int) -> None:
    h, w = img.shape[:2]
    fonts = (cv2.FONT_HERSHEY_SIMPLEX, cv2.FONT_HERSHEY_DUPLEX, cv2.FONT_HERSHEY_TRIPLEX)
    for _ in range(n):
        # Hershey glyphs are ~22 px tall at scale 1: labels of 3-12 % of the face.
        scale = max(0.25, rng.uniform(0.03, 0.12) * min(h, w) / 22.0)
        thick = max(1, int(round(scale * 2.2)))
        col = (0, 0, 0) if rng.random() < 0.6 else _random_colour(rng)
        text = _random_text(rng, int(rng.integers(3, 9)))
        org = (int(rng.integers(0, max(1, w - 20))), int(rng.integers(10, max(11, h))))
        cv2.putText(img, text, org, fonts[int(rng.integers(0, 3))], scale, col, thick,
                    cv2.LINE_AA)


def face_texture(rng: np.random.Generator, shape: tuple[int, int], pattern: FacePattern
                 ) -> UInt8Image:
    """A printed face (rows, cols) -> (rows, cols, 3) BGR with the given pattern family."""
    h, w = shape
    base = np.array(_random_colour(rng), np.float32)
    img = np.empty((h, w, 3), np.float32)
    img[:] = base
    if pattern is FacePattern.CAMO:
        for _ in range(3):
            blob = value_noise(rng, shape, rng.uniform(0.05, 0.15) * min(h, w) + 3)
            img[blob > rng.uniform(0.0, 0.3)] = _random_colour(rng)
        out = to_u8(img)
        _draw_labels(rng, out, int(rng.integers(0, 3)))
    elif pattern is FacePattern.STRIPES:
        period = rng.uniform(0.06, 0.2) * min(h, w) + 4
        angle = rng.uniform(0, np.pi)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        phase = (np.cos(angle) * xx + np.sin(angle) * yy) / period
        img[(phase % 1.0) < 0.45] = _random_colour(rng)
        out = to_u8(img)
        _draw_labels(rng, out, int(rng.integers(3, 8)))
        _draw_print(rng, out[: h // 2 + 1, : w // 2 + 1])
    elif pattern is FacePattern.MOSAIC:
        out = to_u8(img)
        y = 0
        while y < h:
            rh = int(rng.uniform(0.08, 0.25) * h) + 3
            x = 0
            while x < w:
                rw = int(rng.uniform(0.08, 0.25) * w) + 3
                cv2.rectangle(out, (x, y), (x + rw - 2, y + rh - 2), _random_colour(rng), -1)
                x += rw
            y += rh
        _draw_labels(rng, out, int(rng.integers(1, 4)))
    else:
        out = to_u8(img)
        _draw_print(rng, out)
    _scatter_small(rng, out, density=1.0 / 500.0)
    grain = 1.0 + 0.06 * value_noise(rng, shape, 2.0) + 0.05 * value_noise(rng, shape, 12.0)
    return to_u8(out.astype(np.float32) * grain[..., None])


def _scatter_small(rng: np.random.Generator, img: UInt8Image, density: float) -> None:
    """Small marks in place, ``density`` per texel: dots, squares, ticks and glyphs of
    3-16 texels, so every part of a face has corners to find."""
    h, w = img.shape[:2]
    for _ in range(int(h * w * density)):
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        r = int(rng.integers(2, 9))
        col = _random_colour(rng) if rng.random() < 0.6 else (
            (10, 10, 10) if rng.random() < 0.5 else (245, 245, 245))
        kind = int(rng.integers(0, 4))
        if kind == 0:
            cv2.circle(img, (x, y), r, col, -1, cv2.LINE_AA)
        elif kind == 1:
            cv2.rectangle(img, (x, y), (x + r, y + int(rng.integers(2, 9))), col, -1)
        elif kind == 2:
            cv2.line(img, (x, y), (x + int(rng.integers(-9, 10)), y + int(rng.integers(-9, 10))),
                     col, 1 + int(rng.integers(0, 2)), cv2.LINE_AA)
        else:
            cv2.putText(img, _LETTERS[int(rng.integers(0, len(_LETTERS)))], (x, y),
                        cv2.FONT_HERSHEY_SIMPLEX, r / 14.0, col, 1, cv2.LINE_AA)


def wall_texture(rng: np.random.Generator, shape: tuple[int, int], texel_m: float
                 ) -> UInt8Image:
    """A painted wall (rows, cols) -> BGR: mottled paint, a skirting board, posters."""
    h, w = shape
    mm = 1e-3 / texel_m
    base = np.array([rng.uniform(150, 215)] * 3, np.float32) + rng.uniform(-25, 25, 3)
    paint = 1.0 + fbm(rng, shape, (250 * mm, 40 * mm, 6 * mm), (0.08, 0.06, 0.05))
    img = base[None, None, :] * paint[..., None]
    out = to_u8(img)
    # Wallpaper: a jittered grid of small motifs, each its own shape, size and shade of
    # a second colour (identical motifs would make features ambiguous).
    pitch = rng.uniform(25, 50) * mm
    motif = np.clip(base * rng.uniform(0.35, 0.7) + rng.uniform(-40, 40, 3), 0, 255)
    centres = [(gx, gy) for gy in np.arange(pitch / 2, h, pitch)
               for gx in np.arange(pitch / 2 + (gy // pitch % 2) * pitch / 2, w, pitch)]
    n = len(centres)
    jitter = rng.uniform(-0.3, 0.3, size=(n, 2)) * pitch
    radii = np.maximum(2, (rng.uniform(0.1, 0.3, n) * pitch).astype(int))
    colours = np.clip(motif * rng.uniform(0.6, 1.3, size=(n, 3)), 0, 255).astype(int).tolist()
    kinds = rng.integers(0, 4, n)
    angles = rng.uniform(0, np.pi, n)
    corners = rng.uniform(-1, 1, size=(n, 3, 2))
    for i, (gx, gy) in enumerate(centres):
        x, y = int(gx + jitter[i, 0]), int(gy + jitter[i, 1])
        r = int(radii[i])
        col = tuple(colours[i])
        if kinds[i] == 0:
            pts = np.array([[x, y - r], [x + r, y], [x, y + r], [x - r, y]], np.int32)
            cv2.fillPoly(out, [pts], col, cv2.LINE_AA)
        elif kinds[i] == 1:
            cv2.circle(out, (x, y), r, col, max(1, r // 3), cv2.LINE_AA)
        elif kinds[i] == 2:
            dx, dy = int(r * np.cos(angles[i])), int(r * np.sin(angles[i]))
            cv2.line(out, (x - dx, y - dy), (x + dx, y + dy), col, max(1, r // 3),
                     cv2.LINE_AA)
        else:
            pts = (corners[i] * r + [x, y]).astype(np.int32)
            cv2.fillPoly(out, [pts], col, cv2.LINE_AA)
    _scatter_small(rng, out, density=1.0 / 1200.0)
    skirting = max(2, int(round(40 * mm)))
    out[h - skirting:] = to_u8(out[h - skirting:].astype(np.float32) * 0.45)
    x = int(rng.integers(0, int(150 * mm) + 1))
    while x < w:
        pw = int(rng.uniform(120, 320) * mm)
        ph = int(rng.uniform(100, 0.8 * h / mm) * mm)
        y = int(rng.uniform(0.05, 0.35) * h)
        ph = min(ph, h - skirting - y - 2)
        if ph > 10 and x + pw < w:
            pattern = list(FacePattern)[int(rng.integers(0, len(FacePattern)))]
            out[y:y + ph, x:x + pw] = face_texture(rng, (ph, pw), pattern)
        x += pw + int(rng.uniform(10, 80) * mm)
    return out


def add_floor_mark(img: UInt8Image, col: float, row: float, radius_texels: float) -> None:
    """Draw a fiducial floor mark in place: a black disc in a white ring, centred at texel
    (col, row) (sub-texel accurate through cv2's fixed-point shift)."""
    shift = 4
    c = (int(round(col * (1 << shift))), int(round(row * (1 << shift))))
    cv2.circle(img, c, int(round(2.0 * radius_texels * (1 << shift))), (255, 255, 255), -1,
               cv2.LINE_AA, shift)
    cv2.circle(img, c, int(round(radius_texels * (1 << shift))), (0, 0, 0), -1, cv2.LINE_AA,
               shift)


def detail_texture(rng: np.random.Generator, size: int, texel_m: float) -> UInt8Image:
    """A tileable grey detail texture (size, size) uint8, 128 = no change, that
    multiplies every surface's colour: pile and grain at 0.5-3 mm with sharp specks, for
    the close views where the base textures are magnified. Periodic in both axes (the
    noise is filtered in the Fourier domain; specks wrap around)."""
    mm = 1e-3 / texel_m
    f = np.fft.fftfreq(size)[:, None] ** 2 + np.fft.rfftfreq(size)[None, :] ** 2
    f = np.sqrt(f) * mm  # cycles per millimetre
    out = np.zeros((size, size), np.float32)
    for centre, width, weight in ((0.6, 0.25, 1.0), (1.4, 0.5, 0.8), (0.25, 0.1, 0.7)):
        band = np.exp(-0.5 * ((f - centre) / width) ** 2)
        white = rng.standard_normal((size, size))
        layer = np.fft.irfft2(np.fft.rfft2(white) * band, s=(size, size)).astype(np.float32)
        out += weight * layer / max(float(layer.std()), 1e-9)
    out = np.tanh(0.6 * out)  # squash into tufts with edges
    img = 128.0 + 70.0 * out / max(float(np.abs(out).max()), 1e-6)
    img8 = to_u8(img)
    n_specks = int(size * size / (30 * mm * mm))
    for _ in range(n_specks):
        x, y = int(rng.integers(0, size)), int(rng.integers(0, size))
        r = max(1, int(round(rng.uniform(0.3, 0.9) * mm)))
        col = int(rng.choice([20, 235]))
        for dx in (-size, 0, size):
            for dy in (-size, 0, size):
                cv2.circle(img8, (x + dx, y + dy), r, col, -1, cv2.LINE_AA)
    return img8
