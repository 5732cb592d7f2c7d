"""Torn bands of an analog video frame, found in the image alone and shifted back.

When the receiver of an analog link loses horizontal sync, a band of scan lines arrives
shifted sideways as a whole (the simulator's ``rf`` camera noise does the same: one band
per frame at most, up to a third of the image tall, up to 12 px at 640 wide). Keypoints
in the band then sit that many pixels off, which the tracker sees as outliers or, when
the band holds most of the tracked points, as a lost frame.

A scan line is normally most like the line above it unshifted. At the band's top and
bottom edges it is most like that line shifted by the tear's amount (opposite signs at
the two edges). So, per boundary between two lines, the mean absolute difference at
each horizontal shift; a boundary whose best shift beats no shift clearly is a tear
edge when the gain is spread over the width (a slanted straight edge, such as a wall's
foot seen obliquely, gains in one part of the line only) and is isolated (the lines
around it prefer no shift, unlike the rows of a slanted edge). The other edge is the
boundary that prefers the opposite shift; with none found, a band near the bottom runs
to the bottom of the frame (the receiver relocks at the next vertical sync). Bands
thinner than ``min_band_rows`` are left alone: they hold few keypoints, and slanted
edges mimic them.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class TearConfig:
    """Sizes are per 640x480 image and scale with it. ``edge_ratio``: a tear edge's
    no-shift cost over its best shift's (``min_shift_px`` or more); ``partner_ratio``
    the same for the band's other edge, whose best shift is within
    ``partner_shift_tolerance_px`` of the opposite; ``block_median`` /
    ``partner_block_median``: the median of that ratio over ``blocks`` column blocks;
    ``block_floor``: blocks below it (the shift makes them worse) may number at most
    ``max_worse_blocks`` (``partner_max_worse_blocks``); ``isolated_ratio``: the lines
    just above and below an edge must not gain from its shift (cost at the shift at
    least this times the cost at none); ``candidates``: the strongest boundaries tried.
    Chosen on the nine rf runs of `paper` (seeds 0-8) against clean frames of the
    simulator and the field (docs/localization.md, "Per frame")."""

    max_shift_px: int = 13
    max_band_fraction: float = 1.0 / 3.0
    min_band_rows: int = 8
    min_shift_px: int = 2
    edge_ratio: float = 1.2
    partner_ratio: float = 1.06
    blocks: int = 8
    block_median: float = 1.1
    partner_block_median: float = 1.05
    block_floor: float = 0.95
    max_worse_blocks: int = 1
    partner_max_worse_blocks: int = 2
    isolated_ratio: float = 0.95
    partner_shift_tolerance_px: int = 2
    candidates: int = 5


@dataclass(frozen=True)
class TornBand:
    """Rows ``v0`` to ``v1 - 1`` arrived shifted right by ``shift_px`` (observed[v, x] =
    sent[v, x - shift_px])."""

    v0: int
    v1: int
    shift_px: int


class _BoundaryCosts:
    """cost[i, v]: mean |row v - row v-1 shifted by s| over the columns, s = i - S."""

    def __init__(self, gray: NDArray[np.uint8], max_shift: int):
        self.gray = gray
        self.S = S = max_shift
        h, w = gray.shape
        self.cost = np.zeros((2 * S + 1, h), np.float32)
        below = gray[1:, S:w - S]
        n = below.shape[1]
        for i in range(2 * S + 1):
            s = i - S
            diff = cv2.absdiff(below, gray[:-1, S - s:w - S - s])
            self.cost[i, 1:] = cv2.reduce(diff, 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S)[:, 0] / n
        self.best = np.argmin(self.cost, axis=0) - S  # best shift per boundary
        c_best = self.cost[self.best + S, np.arange(h)]
        self.ratio = self.cost[S] / np.maximum(c_best, 1e-6)
        self.ratio[0] = 1.0

    def band_shift(self, v0: int, v1: int) -> int:
        """The shift of rows v0..v1-1 that fits both edges best (+t at the top edge, -t
        at the bottom one, which is absent when the band reaches the bottom)."""
        total = self.cost[:, v0].astype(np.float64)
        if v1 < self.gray.shape[0]:
            total = total + self.cost[::-1, v1]
        total[self.S] = np.inf
        return int(np.argmin(total)) - self.S

    def at(self, shift: int) -> NDArray[np.float32]:
        return self.cost[shift + self.S]

    def block_ratios(self, v: int, shift: int, blocks: int) -> NDArray[np.float64]:
        """No-shift over ``shift`` cost at boundary v in each of ``blocks`` column blocks."""
        S, w = self.S, self.gray.shape[1]
        below = self.gray[v, S:w - S].astype(np.int16)
        n = below.size // blocks * blocks
        plain = np.abs(below - self.gray[v - 1, S:w - S])[:n].reshape(blocks, -1).mean(1)
        moved = np.abs(below - self.gray[v - 1, S - shift:w - S - shift])[:n]
        return plain / np.maximum(moved.reshape(blocks, -1).mean(1), 1e-3)


def find_torn_band(gray: NDArray[np.uint8], config: TearConfig = TearConfig()
                   ) -> TornBand | None:
    """The torn band of a grayscale image, or None."""
    h, w = gray.shape
    c = config
    max_shift = max(1, round(c.max_shift_px * w / 640))
    min_band = max(2, round(c.min_band_rows * h / 480))
    max_band = int(c.max_band_fraction * h)
    if h < 2 * min_band or w <= 4 * max_shift:
        return None
    costs = _BoundaryCosts(gray, max_shift)
    best, ratio = costs.best, costs.ratio

    def spread(v: int, shift: int, median: float, max_worse: int) -> bool:
        r = costs.block_ratios(v, shift, c.blocks)
        return bool(np.median(r) >= median and (r < c.block_floor).sum() <= max_worse)

    def isolated(v: int, shift: int) -> bool:
        return all(costs.at(shift)[u] >= c.isolated_ratio * costs.at(0)[u]
                   for u in (v - 1, v + 1) if 1 <= u < h)

    for v in np.argsort(-ratio, kind="stable")[:c.candidates].tolist():
        if ratio[v] < c.edge_ratio:
            break
        s = int(best[v])
        if abs(s) < c.min_shift_px or not spread(v, s, c.block_median, c.max_worse_blocks) \
                or not isolated(v, s):
            continue
        # the other edge: a boundary whose best shift is near -s, judged at that shift
        tol = c.partner_shift_tolerance_px
        near = slice(max(-s - tol, -max_shift) + max_shift,
                     min(-s + tol, max_shift) + max_shift + 1)
        r = costs.at(0) / np.maximum(costs.cost[near].min(axis=0), 1e-6)
        r[np.abs(best + s) > tol] = 0.0
        r[0] = 0.0
        r[max(v - 2, 0):v + 3] = 0.0
        r[:max(v - max_band, 0)] = 0.0
        r[v + max_band + 1:] = 0.0
        order = np.argsort(-r, kind="stable")[:3].tolist()
        if r[order[0]] >= c.partner_ratio and abs(order[0] - v) < min_band:
            continue  # a thin band: left alone
        for u in order:
            if r[u] < c.partner_ratio:
                break
            if abs(u - v) < min_band:
                break
            if not spread(u, int(best[u]), c.partner_block_median,
                          c.partner_max_worse_blocks) or not isolated(u, int(best[u])):
                continue
            v0, v1 = sorted((v, u))
            return TornBand(v0, v1, costs.band_shift(v0, v1))
        if h - v <= max_band:
            return TornBand(v, h, costs.band_shift(v, h))
    return None


def repair_tearing(gray: NDArray[np.uint8], config: TearConfig = TearConfig()
                   ) -> tuple[NDArray[np.uint8], TornBand | None]:
    """The image with its torn band (if any) shifted back, and the band. The shift is
    a roll: the ``shift_px`` columns that leave at one side come in at the other, so a
    tear that wrapped around (as the simulator's does) is restored whole, and one that
    did not brings its blank edge columns to the other side."""
    band = find_torn_band(gray, config)
    if band is None:
        return gray, None
    return shift_back(gray, band), band


def shift_back(image: NDArray[np.uint8], band: TornBand) -> NDArray[np.uint8]:
    """A copy of ``image`` (grey, or colour with the channels last) with the rows of
    ``band`` rolled back by its shift, as ``repair_tearing`` does before detection (the
    picture that a viewer or the ground classifier should see with those features)."""
    out = image.copy()
    out[band.v0:band.v1] = np.roll(image[band.v0:band.v1], -band.shift_px, axis=1)
    return out
