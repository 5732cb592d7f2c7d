"""Ground segmentation: block DCT features, an RBF-SVM block classifier and the paper's
boundary rule (pure numerics: arrays in, arrays out).

The image is cut into square blocks of ``block_px`` pixels (rows and columns that do not
fill a whole block at the bottom/right edge are left out of the grid and counted as not
traversable). Each block's feature vector is, per colour channel, the low-frequency
``dct_size x dct_size`` corner of its orthonormal 2-D DCT-II (DC divided by the block
side, i.e. the channel mean; AC terms as magnitudes, since the sign of a texture's AC
term only says where its phase happens to fall), then the per-channel standard deviation,
and optionally the block row's position in the image (0 at the top, 1 at the bottom).

Boundary rule: ground extends from the bottom of the image upward; in each block column
the first block (counted from the bottom) that is not ground ends the free region. The
traversable image is the union of the free blocks, at pixel resolution.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from sgnav.errors import PlanError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class ColorSpace(enum.Enum):
    """The colour space the block features are computed in (input images are BGR)."""

    BGR = "bgr"
    YCRCB = "ycrcb"
    LAB = "lab"
    HSV = "hsv"


@dataclass(frozen=True)
class FeatureConfig:
    """Block feature settings; stored with every model so prediction uses the same.

    block_px: block side (pixels). dct_size: the k x k low-frequency DCT corner kept per
    channel (1 <= k <= block_px). color_space: channels the DCT is taken of.
    channel_std: add the per-channel standard deviation. position: add the block row's
    vertical position in [0, 1].
    """

    block_px: int = 40
    dct_size: int = 4
    color_space: ColorSpace = ColorSpace.LAB
    channel_std: bool = True
    position: bool = True

    def __post_init__(self) -> None:
        if self.block_px < 2:
            raise PlanError(f"block_px must be at least 2, got {self.block_px}")
        if not 1 <= self.dct_size <= self.block_px:
            raise PlanError(f"dct_size must be in [1, block_px], got {self.dct_size}")

    @property
    def n_features(self) -> int:
        return 3 * self.dct_size**2 + (3 if self.channel_std else 0) + int(self.position)

    def to_dict(self) -> dict[str, object]:
        return {"block_px": self.block_px, "dct_size": self.dct_size,
                "color_space": self.color_space.value, "channel_std": self.channel_std,
                "position": self.position}


def dct_basis(n: int, k: int | None = None) -> FloatArray:
    """Rows 0..k-1 of the orthonormal DCT-II matrix of size n, shape (k, n).

    ``D @ x`` is ``cv2.dct`` of the column x; ``D @ B @ D.T`` the 2-D DCT of block B.
    """
    k = n if k is None else k
    i = np.arange(n)
    freq = np.arange(k)[:, None]
    D = np.cos(np.pi * (2 * i[None, :] + 1) * freq / (2 * n)) * np.sqrt(2.0 / n)
    D[0] /= np.sqrt(2.0)
    return D


def _convert_color(image_bgr: NDArray[np.uint8], space: ColorSpace) -> NDArray[np.uint8]:
    if space is ColorSpace.BGR:
        return image_bgr
    code = {ColorSpace.YCRCB: cv2.COLOR_BGR2YCrCb, ColorSpace.LAB: cv2.COLOR_BGR2LAB,
            ColorSpace.HSV: cv2.COLOR_BGR2HSV}[space]
    return np.asarray(cv2.cvtColor(image_bgr, code), dtype=np.uint8)


def _check_image(image_bgr: NDArray[np.uint8], block_px: int) -> None:
    if image_bgr.ndim != 3 or image_bgr.shape[2] != 3 or image_bgr.dtype != np.uint8:
        raise PlanError(f"expected a BGR uint8 image (H,W,3), got {image_bgr.dtype} "
                        f"{image_bgr.shape}")
    if image_bgr.shape[0] < block_px or image_bgr.shape[1] < block_px:
        raise PlanError(f"image {image_bgr.shape[1]}x{image_bgr.shape[0]} is smaller than "
                        f"one {block_px}px block")


def _crop(image: NDArray[np.uint8], block_px: int) -> NDArray[np.uint8]:
    rows, cols = image.shape[0] // block_px, image.shape[1] // block_px
    return image[: rows * block_px, : cols * block_px]


def _block_dct(image: NDArray[np.uint8], block_px: int, k: int) -> NDArray[np.float32]:
    """The k x k low-frequency corner of every block's 2-D DCT, (R, C, 3, k, k)."""
    crop = _crop(image, block_px).astype(np.float32)
    H, W = crop.shape[:2]
    R, C, b = H // block_px, W // block_px, block_px
    D = dct_basis(b, k).astype(np.float32)
    # Separable transform as two plain matrix products: along block rows, then columns.
    t = D @ crop.reshape(R, b, W * 3)                          # (R, k, W*3)
    t = t.reshape(R, k, C, b, 3).transpose(0, 2, 4, 1, 3)     # (R, C, 3, k, b)
    return np.asarray(t @ D.T, dtype=np.float32)               # (R, C, 3, k, k)


def block_features(image_bgr: NDArray[np.uint8], config: FeatureConfig) -> NDArray[np.float32]:
    """Feature vectors of all blocks: (R, C, config.n_features) float32."""
    _check_image(image_bgr, config.block_px)
    b, k = config.block_px, config.dct_size
    image = _convert_color(image_bgr, config.color_space)
    coeffs = np.abs(_block_dct(image, b, k)) / b
    R, C = coeffs.shape[:2]
    parts = [coeffs.reshape(R, C, 3 * k * k)]
    if config.channel_std:
        # Block means of x and x^2 by area averaging: var = E[x^2] - E[x]^2.
        crop = _crop(image, b).astype(np.float32)
        mean = cv2.resize(crop, (C, R), interpolation=cv2.INTER_AREA)
        mean_sq = cv2.resize(crop * crop, (C, R), interpolation=cv2.INTER_AREA)
        parts.append(np.sqrt(np.maximum(mean_sq - mean * mean, 0.0)).reshape(R, C, 3))
    if config.position:
        row_pos = (np.arange(R, dtype=np.float32) + 0.5) / R
        parts.append(np.broadcast_to(row_pos[:, None, None], (R, C, 1)))
    return np.concatenate(parts, axis=2).astype(np.float32, copy=False)


def full_block_dct(image_bgr: NDArray[np.uint8], block_px: int = 40) -> NDArray[np.float32]:
    """The complete 2-D DCT of every block of every channel, (R, C, 3, b, b) (the
    benchmark's baseline: what computing all coefficients costs)."""
    _check_image(image_bgr, block_px)
    return _block_dct(image_bgr, block_px, block_px)


def block_labels(mask_free: BoolArray, block_px: int, min_free_fraction: float = 0.5
                 ) -> BoolArray:
    """Block-level truth from a pixel mask (H, W) of free floor: a block is ground when
    at least ``min_free_fraction`` of its pixels are free. Returns (R, C) bool."""
    m = np.asarray(mask_free, dtype=bool)
    rows, cols = m.shape[0] // block_px, m.shape[1] // block_px
    frac = m[: rows * block_px, : cols * block_px].reshape(rows, block_px, cols, block_px)
    return frac.mean(axis=(1, 3)) >= min_free_fraction


def boundary_rule(block_ground: BoolArray) -> BoolArray:
    """Free blocks (R, C): per column, the ground blocks below the lowest non-ground one
    (scanning up from the bottom row)."""
    g = np.asarray(block_ground, dtype=bool)
    # A block is free iff it and every block below it in its column are ground.
    return np.flip(np.logical_and.accumulate(np.flip(g, axis=0), axis=0), axis=0)


def foot_band(traversable: BoolArray, band_px: int) -> BoolArray:
    """The traversable mask (H, W) reduced to what it saw blocked: per pixel column, only
    the ``band_px`` rows from the lowest non-traversable pixel up stay non-traversable
    (the obstacle's foot, seen); everything above it, hidden behind the obstacle by the
    boundary rule, becomes free, and so does a column with no obstacle."""
    m = np.asarray(traversable, dtype=bool)
    if band_px < 1:
        raise PlanError(f"band_px must be positive, got {band_px}")
    H = m.shape[0]
    blocked = ~m[::-1]  # rows counted up from the bottom
    has = blocked.any(axis=0)
    foot = H - 1 - np.argmax(blocked, axis=0)  # the lowest blocked row per column
    rows = np.arange(H)[:, None]
    band = has & (rows <= foot) & (rows > foot - band_px)
    return ~band


def min_obstacle_blocks_by_row(K: FloatArray, T_body_cam: FloatArray, height_px: int,
                               block_px: int, min_width_m: float) -> NDArray[np.int64]:
    """(R,) per block row the blocks an obstacle ``min_width_m`` wide spans at least when
    its foot stands on the floor (body z = 0) at the row's far edge, seen by a camera
    with intrinsics ``K`` (3,3) mounted at ``T_body_cam`` (4,4); 0 for rows that do not
    see the floor (the horizon and above)."""
    R = height_px // block_px
    v = np.arange(R, dtype=float) * block_px  # each row's top pixel row: its far edge
    rays_cam = np.linalg.solve(K, np.vstack([np.full(R, K[0, 2]), v, np.ones(R)]))
    down = (T_body_cam[:3, :3] @ rays_cam)[2]  # body z of each ray (camera z = 1)
    height_m = float(T_body_cam[2, 3])
    out = np.zeros(R, dtype=np.int64)
    sees = down < -1e-9
    depth_m = height_m / -down[sees]  # the floor point's camera z
    out[sees] = np.floor(K[0, 0] * min_width_m / depth_m / block_px).astype(np.int64)
    return out


def enclosed_runs(row: BoolArray) -> list[tuple[int, int]]:
    """(start, stop) of each non-ground run of a block row (C,) with ground on both sides
    (a run touching the image's side may be an obstacle partly out of view)."""
    runs, c, C = [], 0, len(row)
    while c < C:
        if row[c]:
            c += 1
            continue
        start = c
        while c < C and not row[c]:
            c += 1
        if start > 0 and c < C:
            runs.append((start, c))
    return runs


def drop_floor_lines(block_ground: BoolArray, min_blocks_by_row: NDArray[np.int64]
                     ) -> BoolArray:
    """Block labels (R, C) with floor lines relabelled ground: a non-ground run in row r
    narrower than ``min_blocks_by_row[r]`` (what the narrowest obstacle spans there),
    with ground on both sides in the row and floor seen above it in each of its
    columns, is a line on the floor (a tile's grout seen along it, a crack, a shadow's
    edge), not an obstacle; runs touching the image's sides and runs that rise to the
    top without floor above them (a pole) are kept."""
    g = np.array(block_ground, dtype=bool)
    # floor above: some ground block higher up in the same column
    floor_above = np.zeros_like(g)
    floor_above[1:] = np.logical_or.accumulate(g[:-1], axis=0)
    out = g.copy()
    for r in np.nonzero(np.asarray(min_blocks_by_row) >= 2)[0]:
        for start, stop in enclosed_runs(g[r]):
            if stop - start < min_blocks_by_row[r] and np.all(floor_above[r, start:stop]):
                out[r, start:stop] = True
    return out


def tall_obstacles_only(block_ground: BoolArray, min_rows: int) -> BoolArray:
    """Block labels (R, C) with the short non-ground runs relabelled ground: per column,
    a vertical run of non-ground blocks stays only when it spans at least ``min_rows``
    rows or reaches the top row. A box or a wall rises in the image from its foot to
    beyond the horizon; a floor mark seen from a camera a few centimetres above the
    floor is a thin band with floor beyond it."""
    g = np.array(block_ground, dtype=bool)
    R = g.shape[0]
    for c in range(g.shape[1]):
        r = R - 1
        while r >= 0:
            if g[r, c]:
                r -= 1
                continue
            bottom = r
            while r >= 0 and not g[r, c]:
                r -= 1
            if r >= 0 and bottom - r < min_rows:  # ground above it, and short
                g[r + 1: bottom + 1, c] = True
    return g


def blocks_to_mask(free_blocks: BoolArray, height: int, width: int, block_px: int
                   ) -> BoolArray:
    """Pixel mask (height, width) of the free blocks; the uncovered edge strips at the
    bottom/right inherit the free state of the nearest block row/column below the free
    region's boundary (they are floor whenever their neighbour block is)."""
    R, C = free_blocks.shape
    mask = np.zeros((height, width), dtype=bool)
    mask[: R * block_px, : C * block_px] = np.repeat(
        np.repeat(free_blocks, block_px, axis=0), block_px, axis=1)
    if height > R * block_px:
        mask[R * block_px:, : C * block_px] = mask[R * block_px - 1, : C * block_px]
    if width > C * block_px:
        mask[:, C * block_px:] = mask[:, C * block_px - 1: C * block_px]
    return mask
