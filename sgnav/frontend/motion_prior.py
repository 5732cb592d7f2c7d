"""The motion prior of the tracker: predicted body pose and covariance from odometry,
its projection into pixel search radii, and the gate that keeps refined poses (and so
the matches) consistent with the prediction."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sgnav.geometry import so3_log, yaw_of

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PriorConfig:
    """Search window: radius = clip(n_sigma * sigma_px + base_px, min_px, max_px)."""

    n_sigma: float = 3.0
    base_px: float = 6.0
    min_px: float = 8.0
    max_px: float = 60.0
    lost_factor: float = 3.0  # wider search after a lost frame
    gate_chi2: float = 16.27  # 3 dof, p = 0.999
    gate_floor_xy_m: float = 0.004  # the gate never gets tighter than these
    gate_floor_yaw_rad: float = np.deg2rad(1.0)
    max_out_of_plane_rad: float = np.deg2rad(3.0)
    # a measured tilt sigma widens the tilt limit to this many of it: 5, not the 3.72 of
    # p = 0.001, as the sigma (a median of recent frames) is noisy and short of the truth
    # (docs/experiments/2026-12-navigation-measurements.md, "Frames lost to the tilt gate")
    tilt_gate_sigmas: float = 5.0
    max_out_of_plane_m: float = 0.01
    # forward progress may fall short of the prediction by this fraction of the predicted
    # step (a gait that slips loses progress; it never gains it); 0: no allowance
    slip_frac: float = 0.6


def search_radii(K: FloatArray, depths_m: FloatArray, cov_xy_yaw: FloatArray,
                 config: PriorConfig, widen: float = 1.0, sigma_tilt_rad: float = 0.0
                 ) -> FloatArray:
    """Pixel search radius (N,) for landmarks at ``depths_m`` (N,) under a predicted body
    pose with planar covariance ``cov_xy_yaw`` (3,3) in m and rad, and roll and pitch
    each uncertain by ``sigma_tilt_rad`` (a pitch moves every point by f * pitch)."""
    f = 0.5 * (K[0, 0] + K[1, 1])
    sigma_yaw = float(np.sqrt(max(cov_xy_yaw[2, 2], 0.0)))
    sigma_xy = float(np.sqrt(max(cov_xy_yaw[0, 0] + cov_xy_yaw[1, 1], 0.0)))
    depth = np.maximum(depths_m, 0.05)
    sigma_px = f * np.sqrt(sigma_yaw**2 + sigma_tilt_rad**2 + (sigma_xy / depth) ** 2)
    r = config.n_sigma * sigma_px + config.base_px
    return np.clip(r * widen, config.min_px * widen, config.max_px * widen)


def planar_delta(T_pred: FloatArray, T_meas: FloatArray) -> tuple[FloatArray, float, float]:
    """(dx, dy, dyaw) of the measured body pose in the predicted one's frame, and the
    out-of-plane rotation (rad) and height (m) differences."""
    D = np.linalg.inv(T_pred) @ T_meas
    d = np.array([D[0, 3], D[1, 3], yaw_of(D[:3, :3])])
    rot = so3_log(D[:3, :3])
    return d, float(np.hypot(rot[0], rot[1])), float(abs(D[2, 3]))


def tilt_sigma(tilts_rad: list[float], floor_rad: float, min_frames: int) -> float:
    """Per-axis sigma (rad) of roll and pitch about their prediction, from the
    out-of-plane angles ``tilts_rad`` of tracked frames (refined against predicted pose):
    their median over 1.1774, the median of a Rayleigh distribution of unit sigma (the
    angle of two independent Gaussian axes); ``floor_rad`` with fewer than
    ``min_frames`` angles, and never below it."""
    if len(tilts_rad) < max(min_frames, 1):
        return floor_rad
    return max(floor_rad, float(np.median(tilts_rad)) / 1.1774)


def slip_shortfall(T_pred: FloatArray, T_meas: FloatArray, step_m: float,
                   config: PriorConfig) -> float:
    """How far (m) the measured body pose fell short of the predicted one along its
    forward axis, within the slip allowance ``slip_frac * step_m`` (``step_m`` the
    predicted forward step); 0 when it did not fall short."""
    d, _, _ = planar_delta(T_pred, T_meas)
    return float(min(max(-d[0], 0.0), config.slip_frac * max(step_m, 0.0)))


def consistent_with_prediction(T_pred: FloatArray, T_meas: FloatArray,
                               cov_xy_yaw: FloatArray, config: PriorConfig,
                               check_plane: bool = True, sigma_tilt_rad: float = 0.0,
                               step_m: float = 0.0) -> bool:
    """True when the refined body pose lies within the prediction's gate; its tilt limit
    ``max_out_of_plane_rad``, or ``tilt_gate_sigmas`` times ``sigma_tilt_rad`` when
    wider; a forward shortfall within the slip allowance of the predicted forward step
    ``step_m`` is not counted against it."""
    d, tilt, dz = planar_delta(T_pred, T_meas)
    d[0] += slip_shortfall(T_pred, T_meas, step_m, config)
    cov = cov_xy_yaw + np.diag([config.gate_floor_xy_m**2, config.gate_floor_xy_m**2,
                                config.gate_floor_yaw_rad**2])
    m2 = float(d @ np.linalg.solve(cov, d))
    if m2 > config.gate_chi2:
        return False
    max_tilt = max(config.max_out_of_plane_rad, config.tilt_gate_sigmas * sigma_tilt_rad)
    if check_plane and (tilt > max_tilt or dz > config.max_out_of_plane_m):
        return False
    return True
