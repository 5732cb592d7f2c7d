"""Odometry between keyframes from gait commands or external odometry (pure numerics).

A ``Segment`` is a piece of constant (v, omega) control. The relative body motion over a
list of segments is the composition of exact unicycle arcs; its planar covariance
(x, y, yaw) comes from per-segment speed and turn-rate noise, propagated to first order.
The 6x6 covariance of the between-factor adds the out-of-plane sigmas (the floor is a
plane: z, roll, pitch tight), in GTSAM's Pose3 tangent order (rx, ry, rz, tx, ty, tz).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sgnav.unicycle import covariance_in_end_frame, relative_pose_piecewise

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Segment:
    """Constant control over ``dt_s``: forward speed ``v_mps``, yaw rate ``omega_rps``."""

    v_mps: float
    omega_rps: float
    dt_s: float


@dataclass(frozen=True)
class OdometryNoise:
    """Noise of the odometry: per-segment spreads of speed (m/s, plus a fraction of the
    speed) and turn rate (rad/s), as GAIT.yaml's speed_std_mps and residual_std_rps;
    out-of-plane sigmas per constraint (m, rad); floors on the planar sigmas (m, rad);
    the scatter of the camera's pose in the body frame from one capture to the next
    (rad, m, per axis; see between_covariance); the sideways slip allowed per radian
    turned (m/rad; see compose_segments)."""

    speed_std_mps: float
    yaw_rate_std_rps: float
    speed_frac_std: float = 0.0
    yaw_rate_frac_std: float = 0.0
    sigma_z_m: float = 0.002
    sigma_roll_pitch_rad: float = 0.005
    min_sigma_xy_m: float = 5e-4
    min_sigma_yaw_rad: float = 2e-3
    capture_jitter_rot_rad: float = 0.0
    capture_jitter_trans_m: float = 0.0
    lateral_slip_m_per_rad: float = 0.0


# The least sigma of a planar odometry covariance in any direction, as a fraction of
# the per-axis floors (see between_covariance).
DIRECTION_FLOOR = 0.1


def compose_segments(segments: list[Segment], noise: OdometryNoise
                     ) -> tuple[FloatArray, FloatArray]:
    """(T_b0_b1 (4,4), cov (3,3) of (x, y, yaw) in the *end* frame, GTSAM's local
    convention) of the body motion over ``segments``.

    Each segment's speed and turn rate err independently with std ``speed_std_mps``
    (plus ``speed_frac_std`` of the mean speed) and ``yaw_rate_std_rps`` (plus
    ``yaw_rate_frac_std`` of the mean turn rate).

    A unicycle does not slip sideways, but only its axle's midpoint (a car's rear axle)
    moves so: a body origin ``d`` ahead of it moves sideways by ``d`` times the angle
    turned, and the odometry's reference point is rarely where the body frame is (a
    roof camera, a head). With ``d`` unknown, of sigma ``lateral_slip_m_per_rad``, the
    end frame's sideways variance grows by ``(sigma_d * yaw)^2``.
    """
    if not segments:
        return np.eye(4), np.zeros((3, 3))
    rows = np.array([(s.v_mps, s.omega_rps, s.dt_s) for s in segments], dtype=float)
    mean_speed = float(np.abs(rows[:, 0]).mean())
    mean_rate = float(np.abs(rows[:, 1]).mean())
    speed_std = float(np.hypot(noise.speed_std_mps, noise.speed_frac_std * mean_speed))
    rate_std = float(np.hypot(noise.yaw_rate_std_rps, noise.yaw_rate_frac_std * mean_rate))
    T, cov_start = relative_pose_piecewise(rows, speed_std, rate_std)
    cov = covariance_in_end_frame(T, cov_start)
    if noise.lateral_slip_m_per_rad > 0.0:
        yaw = float(np.arctan2(T[1, 0], T[0, 0]))
        cov[1, 1] += (noise.lateral_slip_m_per_rad * yaw) ** 2
    return T, cov


def between_covariance(cov_xy_yaw: FloatArray, noise: OdometryNoise) -> FloatArray:
    """6x6 covariance in Pose3 tangent order (rx, ry, rz, tx, ty, tz) of a planar motion
with covariance ``cov_xy_yaw`` (3,3) of (x, y, yaw) (m, rad).

The planar floors (``min_sigma_xy_m``, ``min_sigma_yaw_rad``) bound the diagonal, and
every direction of (x, y, yaw) gets at least ``DIRECTION_FLOOR`` of them: one constant
command has two noise sources (speed, turn rate) for three coordinates, so its
covariance is singular (the no-sideways-slip constraint), which GTSAM would invert into
an unbounded information; a fraction of the floors keeps that real constraint tight.

The keyframe poses are the camera's through a fixed ``T_body_cam``, so the relative
pose that vision sees between two keyframes also carries the capture jitter of both
frames (``capture_jitter_rot_rad``, ``capture_jitter_trans_m``): twice its variance
is added on every axis (isotropic in the body frame; the lever arm's mixing of
rotation into translation is left out, and consecutive factors, which share a frame's
jitter, are treated as independent)."""
    cov = np.zeros((6, 6))
    idx = [3, 4, 2]  # x, y, yaw -> tx, ty, rz
    floor = np.array([noise.min_sigma_xy_m, noise.min_sigma_xy_m, noise.min_sigma_yaw_rad])
    c = cov_xy_yaw.copy()
    for i in range(3):
        c[i, i] = max(c[i, i], floor[i] ** 2)
    scale = np.outer(floor, floor)
    w, V = np.linalg.eigh(c / scale)  # variances in units of the floors'
    if w.min() < DIRECTION_FLOOR**2:
        c = (V * np.maximum(w, DIRECTION_FLOOR**2)) @ V.T * scale
    for i, a in enumerate(idx):
        for j, b in enumerate(idx):
            cov[a, b] = c[i, j]
    cov[0, 0] = cov[1, 1] = noise.sigma_roll_pitch_rad**2
    cov[5, 5] = noise.sigma_z_m**2
    jitter = np.repeat([noise.capture_jitter_rot_rad, noise.capture_jitter_trans_m], 3)
    cov[np.diag_indices(6)] += 2.0 * jitter**2
    return cov
