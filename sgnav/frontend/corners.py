"""Corners spread over the image and over the pyramid levels, in the manner of ORB-SLAM's
extractor: each level gets a share of the keypoints that falls geometrically with its
scale, FAST runs on each level with a lower threshold in cells where the first finds
nothing, and each cell of a level keeps its strongest corners. Pure numerics (OpenCV).

Pooling every level's corners and ranking them by response, as OpenCV's ORB does, puts
nearly all keypoints on the most contrasted texture (foliage, facades) of real footage
and none on asphalt, grass or a plain floor; those are the points that tie the map to
the ground plane.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

HALF_PATCH = 15  # ORB's orientation patch radius (px at the keypoint's level)
# FAST's circle (3 px) and its 3x3 non-maximum suppression, with room to spare (px)
FAST_HALO_PX = 8

# Offsets (dy, dx) of the circular patch used for the intensity-centroid orientation.
_dy, _dx = np.mgrid[-HALF_PATCH:HALF_PATCH + 1, -HALF_PATCH:HALF_PATCH + 1]
_disk = _dy**2 + _dx**2 <= HALF_PATCH**2
_PATCH_DY = _dy[_disk].astype(np.intp)
_PATCH_DX = _dx[_disk].astype(np.intp)


def level_quotas(n_features: int, n_levels: int, scale_factor: float) -> NDArray[np.int64]:
    """(n_levels,) keypoints per level: a geometric share falling by 1/scale_factor per
    level, summing to ``n_features``."""
    f = 1.0 / scale_factor
    share = f ** np.arange(n_levels)
    q = np.floor(n_features * share / share.sum()).astype(np.int64)
    q[0] += n_features - int(q.sum())
    return q


def pyramid(gray: NDArray[np.uint8], n_levels: int, scale_factor: float
            ) -> list[NDArray[np.uint8]]:
    """Level i is the image resized by 1/scale_factor**i (each from the one above)."""
    levels = [gray]
    h, w = gray.shape
    for i in range(1, n_levels):
        s = scale_factor**i
        size = (max(1, int(round(w / s))), max(1, int(round(h / s))))
        levels.append(cv2.resize(levels[-1], size, interpolation=cv2.INTER_LINEAR))
    return levels


def ic_angles_deg(img: NDArray[np.uint8], xy: NDArray[np.intp]) -> NDArray[np.float64]:
    """(N,) orientation (deg, [0, 360)) of each corner at integer pixel ``xy`` (N,2) of
    ``img``: the direction of its patch's intensity centroid, as ORB computes it. The
    corners lie at least HALF_PATCH px inside the image."""
    if xy.shape[0] == 0:
        return np.zeros(0)
    w = img.shape[1]
    flat = (xy[:, 1] * w + xy[:, 0])[:, None] + (_PATCH_DY * w + _PATCH_DX)[None, :]
    patch = np.take(img.reshape(-1), flat).astype(np.float32)
    m01 = patch @ _PATCH_DY.astype(np.float32)
    m10 = patch @ _PATCH_DX.astype(np.float32)
    return np.degrees(np.arctan2(m01, m10)) % 360.0


def _strongest_per_cell(xy: NDArray[np.float64], resp: NDArray[np.float64],
                        cell: NDArray[np.int64], n_cells: int, quota: int) -> NDArray[np.intp]:
    """Indices of the corners kept: the best quota // cells-with-corners of each cell,
    then the strongest of the rest until ``quota``."""
    if resp.size <= quota:
        return np.arange(resp.size)
    order = np.lexsort((-resp, cell))
    sorted_cell = cell[order]
    first = np.searchsorted(sorted_cell, np.arange(n_cells))
    rank = np.arange(order.size) - first[sorted_cell]
    occupied = max(1, int(np.count_nonzero(np.bincount(cell, minlength=n_cells))))
    keep = order[rank < max(1, quota // occupied)]
    if keep.size < quota:
        rest = order[rank >= max(1, quota // occupied)]
        keep = np.concatenate([keep, rest[np.argsort(-resp[rest])][: quota - keep.size]])
    return keep[:quota]


def spread_keypoints(gray: NDArray[np.uint8], n_features: int, n_levels: int,
                     scale_factor: float, fast_threshold: int, min_fast_threshold: int,
                     cell_px: int, edge_px: int) -> list[cv2.KeyPoint]:
    """Keypoints of ``gray`` (level-0 pixel coordinates, ``octave`` = level, ``size`` =
    31 px times the level's scale, ``angle`` in degrees) spread over levels and cells."""
    quotas = level_quotas(n_features, n_levels, scale_factor)
    fast_hi = cv2.FastFeatureDetector_create(fast_threshold, True)
    fast_lo = cv2.FastFeatureDetector_create(min_fast_threshold, True)
    margin = max(edge_px, HALF_PATCH + 1)
    out: list[cv2.KeyPoint] = []
    for level, img in enumerate(pyramid(gray, n_levels, scale_factor)):
        h, w = img.shape
        if w <= 2 * margin or h <= 2 * margin or quotas[level] == 0:
            continue
        cols = max(1, (w - 2 * margin) // cell_px)
        rows = max(1, (h - 2 * margin) // cell_px)
        xy, resp, cell = _level_corners(img, fast_hi, fast_lo, margin, cols, rows)
        if resp.size == 0:
            continue
        keep = _strongest_per_cell(xy, resp, cell, cols * rows, int(quotas[level]))
        xy_i = np.rint(xy[keep]).astype(np.intp)
        angles = ic_angles_deg(img, xy_i)
        s = scale_factor**level
        # plain floats from tolist(): a float() per value took 4x the time
        u_px, v_px = (xy[keep, 0] * s).tolist(), (xy[keep, 1] * s).tolist()
        out.extend(cv2.KeyPoint(u, v, 31.0 * s, a, r, level) for u, v, a, r in zip(
            u_px, v_px, angles.tolist(), resp[keep].tolist(), strict=True))
    return out


def _level_corners(img: NDArray[np.uint8], fast_hi: cv2.FastFeatureDetector,
                   fast_lo: cv2.FastFeatureDetector, margin: int, cols: int, rows: int
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """FAST corners of one level inside the margin: (xy (N,2) px, response (N,), cell
    index (N,)); a cell without a corner at the first threshold takes the lower one's."""

    def detect(fast: cv2.FastFeatureDetector
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        kps = fast.detect(img, None)
        if not kps:
            return np.zeros((0, 2)), np.zeros(0)
        xy = cv2.KeyPoint_convert(kps).astype(np.float64)
        resp = np.fromiter((k.response for k in kps), dtype=np.float64, count=len(kps))
        h, w = img.shape
        inside = ((xy[:, 0] >= margin) & (xy[:, 0] < w - margin)
                  & (xy[:, 1] >= margin) & (xy[:, 1] < h - margin))
        return xy[inside], resp[inside]

    def cells(xy: NDArray[np.float64]) -> NDArray[np.int64]:
        h, w = img.shape
        cw = (w - 2 * margin) / cols
        ch = (h - 2 * margin) / rows
        c = np.clip(((xy[:, 0] - margin) / cw).astype(np.int64), 0, cols - 1)
        r = np.clip(((xy[:, 1] - margin) / ch).astype(np.int64), 0, rows - 1)
        return r * cols + c

    xy_hi, resp_hi = detect(fast_hi)
    cell_hi = cells(xy_hi)
    empty = np.bincount(cell_hi, minlength=cols * rows) == 0
    if not empty.any():
        return xy_hi, resp_hi, cell_hi
    # the lower threshold only where the first found nothing (a mask of the empty cells)
    h, w = img.shape
    grid = empty.reshape(rows, cols).astype(np.uint8) * 255
    mask = np.zeros((h, w), np.uint8)
    inner = cv2.resize(grid, (w - 2 * margin, h - 2 * margin), interpolation=cv2.INTER_NEAREST)
    mask[margin:h - margin, margin:w - margin] = inner
    xy_lo, resp_lo = masked_fast(img, fast_lo, mask)
    cell_lo = cells(xy_lo)
    lo = empty[cell_lo]
    return (np.concatenate([xy_hi, xy_lo[lo]]), np.concatenate([resp_hi, resp_lo[lo]]),
            np.concatenate([cell_hi, cell_lo[lo]]))


def mask_rectangles(mask: NDArray[np.uint8]) -> list[tuple[int, int, int, int]]:
    """(y0, y1, x0, x1) rectangles (px, ends exclusive) that tile the nonzero pixels of
    ``mask`` (H,W) without overlap: each run of nonzero columns of each band of equal
    rows, bands top to bottom and runs left to right."""
    h, w = mask.shape
    starts = np.flatnonzero(np.r_[True, np.any(mask[1:] != mask[:-1], axis=1)])
    ends = np.r_[starts[1:], h]
    on = np.zeros((starts.size, w + 2), np.int8)
    on[:, 1:-1] = mask[starts] != 0
    # the runs' starts and ends alternate along each band's row (row-major nonzero)
    band, x = np.nonzero(np.diff(on, axis=1))
    band, x = band[::2], x.reshape(-1, 2)
    return list(zip(starts[band].tolist(), ends[band].tolist(), x[:, 0].tolist(),
                    x[:, 1].tolist(), strict=True))


def masked_fast(img: NDArray[np.uint8], fast: cv2.FastFeatureDetector,
                mask: NDArray[np.uint8]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(xy (N,2) px, response (N,)) of ``fast.detect(img, mask)``, in its (raster) order.

    OpenCV runs FAST over the whole image and then drops what the mask hides; FAST and
    its non-maximum suppression look FAST_HALO_PX around a pixel at most, so crops of
    the mask's rectangles with that halo find the same corners at a fraction of the
    cost where few cells are empty."""
    h, w = img.shape
    xy_parts, resp_parts = [np.zeros((0, 2))], [np.zeros(0)]
    for y0, y1, x0, x1 in mask_rectangles(mask):
        cy, cx = max(0, y0 - FAST_HALO_PX), max(0, x0 - FAST_HALO_PX)
        kps = fast.detect(img[cy:min(h, y1 + FAST_HALO_PX), cx:min(w, x1 + FAST_HALO_PX)])
        if not kps:
            continue
        xy = cv2.KeyPoint_convert(kps).astype(np.float64) + (cx, cy)
        inside = ((xy[:, 0] >= x0) & (xy[:, 0] < x1) & (xy[:, 1] >= y0) & (xy[:, 1] < y1))
        xy_parts.append(xy[inside])
        resp = np.fromiter((k.response for k in kps), dtype=np.float64, count=len(kps))
        resp_parts.append(resp[inside])
    xy, resp = np.concatenate(xy_parts), np.concatenate(resp_parts)
    # raster order, as one detection over the whole image lists its corners
    order = np.argsort(xy[:, 1] * w + xy[:, 0], kind="stable")
    return xy[order], resp[order]
