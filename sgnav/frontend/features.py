"""ORB features spread evenly over the image, undistorted with the camera model.

Detection asks OpenCV's ORB for more corners than needed, then keeps the strongest few of
each grid cell (over all pyramid levels together), in the spirit of ORB-SLAM's
distribution; descriptors are computed for the kept corners only. Cell size, the number
of features and the FAST thresholds scale with the image size.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from enum import Enum

import cv2
import numpy as np
from numpy.typing import NDArray

from sgnav.camera import CameraModel
from sgnav.frontend.corners import spread_keypoints
from sgnav.frontend.tearing import TornBand, repair_tearing, shift_back

FloatArray = NDArray[np.float64]


class Detector(Enum):
    """How corners are chosen before the descriptors."""

    POOLED = "pooled"  # OpenCV ORB over all levels, then bucketed per image cell
    PER_LEVEL = "per_level"  # FAST per pyramid level and cell, each level its own quota


@dataclass(frozen=True)
class OrbConfig:
    """ORB extraction settings. Pixel sizes are for the level-0 image."""

    n_features: int = 1000  # keypoints per 640x480 image, scaled by the image area
    scale_factor: float = 1.2  # pyramid scale between levels
    n_levels: int = 8  # pyramid levels
    fast_threshold: int = 12  # FAST threshold (grey levels)
    min_fast_threshold: int = 5  # FAST threshold where the first finds too little
    grid_cols: int = 16  # POOLED: bucketing grid columns over the image
    grid_rows: int = 12  # POOLED: bucketing grid rows over the image
    oversample: float = 2.5  # POOLED: corners detected per keypoint kept
    edge_px: int = 16  # border without keypoints (px, per 640x480, scaled by the area)
    level_offset: bool = False  # add OpenCV's half-level-pixel offset (level_offset_px)
    repair_tearing: bool = True  # shift a torn band (sgnav.frontend.tearing) back first
    # how corners are chosen (Detector): per level, since on a blurred frame the pooled
    # pick of the strongest corners drifts to the coarse levels, which locate coarsely
    detector: Detector = Detector.PER_LEVEL
    cell_px: int = 32  # PER_LEVEL: cell size in each level's own pixels

    def to_dict(self) -> dict[str, object]:
        """Plain JSON values (the detector by its name)."""
        out = asdict(self)
        out["detector"] = self.detector.value
        return out

    @staticmethod
    def from_dict(data: dict[str, object]) -> OrbConfig:
        """The inverse of ``to_dict``."""
        return OrbConfig(**{**data, "detector": Detector(data["detector"])})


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
    """ORB spread over the image (and, per level, over the pyramid) for one camera."""

    def __init__(self, camera: CameraModel, config: OrbConfig | None = None):
        self.camera = camera
        self.config = c = config or OrbConfig()
        area_scale = camera.width * camera.height / (640.0 * 480.0)
        self.n_features = max(100, int(round(c.n_features * area_scale)))
        self._edge = edge = max(8, int(round(c.edge_px * np.sqrt(area_scale))))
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
        kps = self._detect(gray)
        if not kps:
            return Features.empty()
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

    def _detect(self, gray: NDArray[np.uint8]) -> list[cv2.KeyPoint]:
        c = self.config
        if c.detector is Detector.PER_LEVEL:
            return spread_keypoints(gray, self.n_features, c.n_levels, c.scale_factor,
                                    c.fast_threshold, c.min_fast_threshold, c.cell_px,
                                    self._edge)
        kps = self._orb.detect(gray, None)
        if len(kps) < self.n_features:
            kps = self._orb_low.detect(gray, None)
        return self._bucket(kps) if kps else []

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
