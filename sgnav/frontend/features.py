"""ORB features spread evenly over the image, undistorted with the camera model.

Detection asks OpenCV's ORB for more corners than needed, then keeps the strongest few of
each grid cell (over all pyramid levels together), in the spirit of ORB-SLAM's
distribution; descriptors are computed for the kept corners only. Cell size, the number
of features and the FAST thresholds scale with the image size.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from sgnav.camera import CameraModel
from sgnav.frontend.tearing import TornBand, repair_tearing, shift_back

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class OrbConfig:
    """n_features: per 640x480 image (scaled by area). grid_cols/rows: bucketing grid.
    level_offset: correct OpenCV's half-level-pixel offset of coarse-level keypoints
    (``level_offset_px``). repair_tearing: find a torn band (an analog link's lost
    horizontal sync) and shift it back before detection (``sgnav.frontend.tearing``).
    level_offset is off by default. Measured 2026-12-15 with `sgnav batch` (throwaway
    script over the runs of tools/eval_localization.py plus `paper` seeds 3-9 clean and
    with rf): summed ATE over 37 runs 116.7 -> 108.2 mm, better on 26; on clean `paper`
    seeds 0-9 20.1 against 26.7 mm (better on 9 of 10). But the rf runs do not gain
    (seeds 0-9: 31.6 against 28.0 mm), and on seeds 0-2 the rf runs come out 3.8 times
    the clean ones summed (1.7 times with it off), against issue 5's "rf <= 2x clean"."""

    n_features: int = 1000
    scale_factor: float = 1.2
    n_levels: int = 8
    fast_threshold: int = 12
    min_fast_threshold: int = 5
    grid_cols: int = 16
    grid_rows: int = 12
    oversample: float = 2.5
    edge_px: int = 16
    level_offset: bool = False
    repair_tearing: bool = True


@dataclass(frozen=True, eq=False)
class Features:
    """Keypoints of one image.

    uv: (N,2) distorted pixels as detected; uv_ideal: (N,2) undistorted pixels (same K,
    no distortion); descriptors: (N,32) uint8; octave: (N,) pyramid level; size: (N,);
    torn_band: the torn band shifted back before detection, if any.
    """

    uv: FloatArray
    uv_ideal: FloatArray
    descriptors: NDArray[np.uint8]
    octave: NDArray[np.int32]
    response: FloatArray
    torn_band: TornBand | None = None

    def __len__(self) -> int:
        return int(self.uv.shape[0])

    @property
    def torn_rows(self) -> int:
        """Rows of the torn band shifted back before detection (0: none)."""
        return 0 if self.torn_band is None else self.torn_band.v1 - self.torn_band.v0

    def as_seen(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """``image`` (grey or colour) as these features saw it: with their torn band
        shifted back (what a viewer shows under them and the ground classifier reads)."""
        return image if self.torn_band is None else shift_back(image, self.torn_band)

    @staticmethod
    def empty() -> Features:
        return Features(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 32), np.uint8),
                        np.zeros(0, np.int32), np.zeros(0))


def level_offset_px(octave: NDArray[np.int32], scale_factor: float) -> FloatArray:
    """What to add to OpenCV ORB's keypoint coordinates (both u and v, px) at pyramid
    level ``octave`` to get image coordinates.

    OpenCV reports a level's keypoint at ``pt_level * s`` (s = scale_factor**octave)
    while its pyramid (``cv2.resize``) puts level pixel x at image coordinate
    ``(x + 0.5) * s - 0.5``: without this the keypoints of level o sit
    ``0.5 * (s - 1)`` px up and left of where they are (0.36 px at level 3, 1.3 px at
    level 7); measured by detecting on an image and its mirror image.
    """
    return 0.5 * (np.power(float(scale_factor), np.asarray(octave, dtype=float)) - 1.0)


class OrbExtractor:
    """Grid-bucketed ORB for one camera."""

    def __init__(self, camera: CameraModel, config: OrbConfig | None = None):
        self.camera = camera
        self.config = c = config or OrbConfig()
        area_scale = camera.width * camera.height / (640.0 * 480.0)
        self.n_features = max(100, int(round(c.n_features * area_scale)))
        edge = max(8, int(round(c.edge_px * np.sqrt(area_scale))))
        self._orb = cv2.ORB_create(
            nfeatures=int(self.n_features * c.oversample), scaleFactor=c.scale_factor,
            nlevels=c.n_levels, edgeThreshold=edge, patchSize=31,
            fastThreshold=c.fast_threshold,
        )
        self._orb_low = cv2.ORB_create(
            nfeatures=int(self.n_features * c.oversample), scaleFactor=c.scale_factor,
            nlevels=c.n_levels, edgeThreshold=edge, patchSize=31,
            fastThreshold=c.min_fast_threshold,
        )
        self._cell_w = camera.width / c.grid_cols
        self._cell_h = camera.height / c.grid_rows

    def extract(self, image: NDArray[np.uint8]) -> Features:
        """Features of a grayscale or BGR image of the camera's size."""
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        band = None
        if self.config.repair_tearing:
            gray, band = repair_tearing(gray)
        kps = self._orb.detect(gray, None)
        if len(kps) < self.n_features:
            kps = self._orb_low.detect(gray, None)
        if not kps:
            return Features.empty()
        kps = self._bucket(kps)
        kps, desc = self._orb.compute(gray, kps)
        if desc is None or not kps:
            return Features.empty()
        uv = cv2.KeyPoint_convert(kps).astype(float)  # float32 like KeyPoint.pt
        octave = np.fromiter((k.octave for k in kps), dtype=np.int32, count=len(kps))
        response = np.fromiter((k.response for k in kps), dtype=float, count=len(kps))
        if self.config.level_offset:
            uv += level_offset_px(octave, self.config.scale_factor)[:, None]
        return Features(uv, self.camera.undistort_to_pixels(uv), desc, octave, response,
                        band)

    def _bucket(self, kps: list[cv2.KeyPoint]) -> list[cv2.KeyPoint]:
        """Keep the strongest corners of each cell, with a fair share per cell; the
        leftover quota goes to the strongest remaining corners anywhere."""
        c = self.config
        n_cells = c.grid_cols * c.grid_rows
        pts = cv2.KeyPoint_convert(kps).astype(float)
        resp = np.fromiter((k.response for k in kps), dtype=float, count=len(kps))
        col = np.clip((pts[:, 0] / self._cell_w).astype(int), 0, c.grid_cols - 1)
        row = np.clip((pts[:, 1] / self._cell_h).astype(int), 0, c.grid_rows - 1)
        cell = row * c.grid_cols + col
        order = np.lexsort((-resp, cell))
        sorted_cell = cell[order]
        first = np.searchsorted(sorted_cell, np.arange(n_cells))
        rank = np.arange(order.size) - first[sorted_cell]
        per_cell = max(1, self.n_features // n_cells)
        keep = order[rank < per_cell]
        if keep.size < self.n_features:
            rest = order[rank >= per_cell]
            rest = rest[np.argsort(-resp[rest])][: self.n_features - keep.size]
            keep = np.concatenate([keep, rest])
        return [kps[i] for i in np.sort(keep)]
