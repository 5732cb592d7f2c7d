"""The hard world's head camera, as image effects on the clean render (pure numerics,
seeded): a rolling shutter and motion blur along the head's true image motion,
vignetting, an auto-exposure gain that follows the scene's brightness with a lag,
sensor noise and JPEG compression. Each frame's parameters are returned for its truth
record.

The pipeline follows the light: each row is read out at its own time (rolling shutter),
the scene is smeared over the exposure (blur), the lens
darkens the corners (vignetting), the sensor adds shot and read noise, the auto-exposure
gain scales signal and noise, and the encoder compresses (JPEG).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import cv2
import numpy as np
from numpy.typing import NDArray

from sgnav.camera import CameraModel

FloatArray = NDArray[np.float64]

# Depth (m) given to pixels that see nothing (sky): far enough that only rotation moves them.
_FAR_M = 1000.0
# At most this many samples along a pixel's motion during the exposure.
_MAX_BLUR_SAMPLES = 33


class WorldMode(Enum):
    """``clean``: today's simulator; ``hard``: the camera effects of the robot's world."""

    CLEAN = "clean"
    HARD = "hard"


@dataclass(frozen=True)
class HardCameraModel:
    """Strengths of the hard camera's effects.

    ``exposure_s``: exposure time (s), ending at the frame's capture instant (the truth
    pose is the pose at the end of the middle row's exposure). ``readout_s``: the rolling shutter's
    readout time (s), top row to bottom row; the middle row's exposure ends at the
    capture instant, the others up to half of it before or after (0: a global shutter).
    ``vignette_corner``: brightness at the
    image corners relative to the centre (falls off with the squared radius).
    ``ae_target_grey``: the mean grey level (0-255) the auto-exposure aims for;
    ``ae_tau_s``: its first-order time constant (s); ``ae_gain_min``/``ae_gain_max``:
    the gain's range. ``read_sigma``: read noise (grey levels); ``shot_coeff``: shot
    noise variance per grey level of signal (grey levels). ``jpeg_quality``: the
    encoder's quality (1-100).
    """

    exposure_s: float = 0.04
    readout_s: float = 0.03
    vignette_corner: float = 0.65
    ae_target_grey: float = 110.0
    ae_tau_s: float = 1.5
    ae_gain_min: float = 0.3
    ae_gain_max: float = 4.0
    read_sigma: float = 2.0
    shot_coeff: float = 0.15
    jpeg_quality: int = 60


def vignette_map(width: int, height: int, corner: float) -> NDArray[np.float32]:
    """Relative brightness (H,W) float32: 1 at the image centre, ``corner`` at the
    corners, falling off with the squared distance from the centre."""
    u = (np.arange(width, dtype=np.float64) - 0.5 * (width - 1)) / (0.5 * (width - 1))
    v = (np.arange(height, dtype=np.float64) - 0.5 * (height - 1)) / (0.5 * (height - 1))
    r2 = (u[None, :] ** 2 + v[:, None] ** 2) / 2.0  # 1 at the corners
    return (1.0 - (1.0 - corner) * r2).astype(np.float32)


def exposure_motion(camera: CameraModel, rays_xy: FloatArray, depth_m: NDArray[np.float32],
                    T_start_end: FloatArray) -> NDArray[np.float32]:
    """Each pixel's image motion (H,W,2) float32 px during the exposure: where the scene
    point it sees at the exposure's end is at the end minus where it was at the start.

    ``rays_xy``: undistorted normalized coordinates (H*W,2) of the pixel centres (row
    major); ``depth_m``: camera-frame z (H,W) at the end (inf: nothing, taken as far);
    ``T_start_end`` (4,4): the camera at the exposure's end in the camera at its start.
    """
    h, w = depth_m.shape
    z = np.where(np.isfinite(depth_m), depth_m, _FAR_M).reshape(-1, 1).astype(np.float64)
    p_end = np.hstack([rays_xy * z, z])
    p_start = p_end @ T_start_end[:3, :3].T + T_start_end[:3, 3]
    uv_start, front = camera.project(p_start)
    uv_end = camera.normalized_to_pixels(camera.distort_normalized(rays_xy))
    motion = np.where(front[:, None], uv_end - uv_start, 0.0)
    return motion.reshape(h, w, 2).astype(np.float32)


def rolling_shutter(image: NDArray[np.float32], motion_px: NDArray[np.float32],
                    readout_over_exposure: float) -> NDArray[np.float32]:
    """``image`` (H,W,C) float32 (the scene at the capture instant) as a rolling shutter
    reads it: row v is read ``(v / (H-1) - 1/2) * readout`` after that instant, so it
    shows each pixel's point where the image motion (H,W,2) px over one exposure,
    scaled by ``readout_over_exposure``, has carried it by then (the middle row as it
    is; the motion taken as constant over the readout)."""
    h, w = image.shape[:2]
    if readout_over_exposure == 0.0 or h < 2:
        return image
    frac = (np.arange(h, dtype=np.float32) / (h - 1) - 0.5) * np.float32(readout_over_exposure)
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    # The point seen at p when row v is read was at p - motion * frac(v) at the capture.
    return cv2.remap(image, gx - frac[:, None] * motion_px[..., 0],
                     gy - frac[:, None] * motion_px[..., 1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REFLECT_101)


def motion_blur(image: NDArray[np.float32], motion_px: NDArray[np.float32]
                ) -> NDArray[np.float32]:
    """``image`` (H,W,C) float32 averaged over the exposure: each pixel the mean of the
    end image along its motion (H,W,2) px back to where its point was at the start."""
    h, w = image.shape[:2]
    length = float(np.max(np.linalg.norm(motion_px, axis=2), initial=0.0))
    n = int(min(_MAX_BLUR_SAMPLES, math.ceil(length) + 1))
    if n <= 1:
        return image
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    acc = np.zeros_like(image)
    for tau in np.linspace(0.0, 1.0, n, dtype=np.float32):
        acc += cv2.remap(image, gx - tau * motion_px[..., 0], gy - tau * motion_px[..., 1],
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
    return acc / n


def jpeg_roundtrip(image: NDArray[np.uint8], quality: int) -> NDArray[np.uint8]:
    """``image`` (H,W,3) uint8 encoded as JPEG at ``quality`` and decoded."""
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


def ae_step(gain: float | None, mean_grey: float, dt_s: float, model: HardCameraModel
            ) -> tuple[float, float]:
    """(gain, target gain) after ``dt_s`` s of the auto-exposure following a scene of
    mean grey level ``mean_grey`` (before gain) from ``gain`` (None: settled)."""
    target = float(np.clip(model.ae_target_grey / max(mean_grey, 1.0), model.ae_gain_min,
                           model.ae_gain_max))
    if gain is None:
        return target, target
    alpha = 1.0 - math.exp(-max(dt_s, 0.0) / model.ae_tau_s)
    return gain + alpha * (target - gain), target


class HardCamera:
    """The hard camera of one run: applies the effects frame by frame and keeps the
    auto-exposure's state (its gain and the last frame's time)."""

    def __init__(self, camera: CameraModel, model: HardCameraModel = HardCameraModel()):
        self.camera = camera
        self.model = model
        w, h = camera.width, camera.height
        gu, gv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        self._rays_xy = camera.undistort_pixels(np.stack([gu.ravel(), gv.ravel()], axis=1))
        self._vignette = vignette_map(w, h, model.vignette_corner)
        self._gain: float | None = None
        self._t_s = 0.0

    def apply(self, image: NDArray[np.uint8], depth_m: NDArray[np.float32],
              T_start_end: FloatArray, t_s: float, rng: np.random.Generator
              ) -> tuple[NDArray[np.uint8], dict[str, float | int]]:
        """The camera's output (H,W,3) uint8 for the clean render ``image`` taken at
        ``t_s`` (s), with its depth (H,W) m and the exposure's motion ``T_start_end``
        (4,4, see ``exposure_motion``); and the frame's effect parameters."""
        m = self.model
        motion = exposure_motion(self.camera, self._rays_xy, depth_m, T_start_end)
        lengths = np.linalg.norm(motion, axis=2)
        mean_motion = motion.reshape(-1, 2).mean(axis=0)
        ratio = m.readout_s / m.exposure_s if m.exposure_s > 0 else 0.0
        x = rolling_shutter(image.astype(np.float32), motion, ratio)
        x = motion_blur(x, motion)
        x *= self._vignette[..., None]
        self._gain, target = ae_step(self._gain, float(x.mean()), t_s - self._t_s, m)
        self._t_s = t_s
        sigma = np.sqrt(m.read_sigma ** 2 + m.shot_coeff * x)
        x = self._gain * (x + sigma * rng.standard_normal(x.shape, dtype=np.float32))
        out = jpeg_roundtrip(np.clip(np.rint(x), 0, 255).astype(np.uint8), m.jpeg_quality)
        effects: dict[str, float | int] = {
            "exposure_s": m.exposure_s,
            "blur_px": round(float(np.median(lengths)), 4),
            "blur_max_px": round(float(lengths.max()), 4),
            "blur_dir_deg": round(math.degrees(math.atan2(mean_motion[1], mean_motion[0])), 3),
            "readout_s": m.readout_s,
            # The top and bottom rows' shift against the middle one: half the readout.
            "shutter_shift_max_px": round(0.5 * ratio * float(lengths.max()), 4),
            "vignette_corner": m.vignette_corner,
            "gain": round(self._gain, 6),
            "gain_target": round(target, 6),
            "read_sigma": m.read_sigma,
            "shot_coeff": m.shot_coeff,
            "jpeg_quality": m.jpeg_quality,
        }
        return out, effects
