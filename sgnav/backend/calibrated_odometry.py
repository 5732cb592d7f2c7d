"""Odometry between-factor with both calibration variables: speed scale and turn-rate
bias (self-calibration of a biased unicycle odometry).

The measured relative pose of piecewise-constant controls (v_i, omega_i, dt_i) becomes
``M(s, b) = compose_i arc(s * v_i, omega_i + b, dt_i)``: the speed scale ``s`` is
linear in the translation, the bias ``b`` (rad/s) bends every arc, so M is non-linear in
b. Error (6,) in Pose3 tangent order (rotation first), as ``BetweenFactorPose3``:
``e = Logmap(M(s, b)^-1 * (X_a^-1 X_b))``. At s = 1, b = 0 it equals the built-in
factor's error.

Jacobians: with respect to X_a and X_b analytic, from GTSAM's own; with respect to s and
b, GTSAM's chain through ``between`` and ``Logmap`` times the tangent derivative of M,
``dM/dp = Logmap(M(p)^-1 M(p + h)) / h`` by central differences of the exact arc
composition (smooth in p, so the step h is taken small; the tests compare the whole
Jacobian with a numerical derivative of the error).
"""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np
from numpy.typing import NDArray

from sgnav.unicycle import relative_pose_piecewise

FloatArray = NDArray[np.float64]

_STEP_SCALE = 1e-6
_STEP_BIAS_RPS = 1e-7


def measured_pose(rows: FloatArray, scale: float, bias_rps: float) -> FloatArray:
    """``M(s, b)`` (4,4) for segment rows (n,3) of (v_mps, omega_rps, dt_s)."""
    r = np.array(rows, dtype=float).reshape(-1, 3)
    r[:, 0] *= scale
    r[:, 1] += bias_rps
    T, _ = relative_pose_piecewise(r)
    return T


def _tangent_derivative(rows: FloatArray, s: float, b: float, which: int,
                        M0: gtsam.Pose3) -> FloatArray:
    """d M / d p (6,) in M's local frame, p = s (which = 0) or b (which = 1), at
    ``M0`` = M(s, b)."""
    h = _STEP_SCALE if which == 0 else _STEP_BIAS_RPS
    ds, db = (h, 0.0) if which == 0 else (0.0, h)
    Mp = gtsam.Pose3(measured_pose(rows, s + ds, b + db))
    Mm = gtsam.Pose3(measured_pose(rows, s - ds, b - db))
    return (gtsam.Pose3.Logmap(M0.between(Mp)) - gtsam.Pose3.Logmap(M0.between(Mm))) / (2 * h)


def _error(rows: FloatArray, has_scale: bool, has_bias: bool, this: gtsam.CustomFactor,
           values: gtsam.Values, jacobians: list[FloatArray] | None) -> FloatArray:
    keys = this.keys()
    X_a = values.atPose3(keys[0])
    X_b = values.atPose3(keys[1])
    k = 2
    s, b = 1.0, 0.0
    if has_scale:
        s = float(values.atVector(keys[k])[0])
        k += 1
    if has_bias:
        b = float(values.atVector(keys[k])[0])
    M = gtsam.Pose3(measured_pose(rows, s, b))
    H_a = np.zeros((6, 6), order="F")
    H_b = np.zeros((6, 6), order="F")
    B = X_a.between(X_b, H_a, H_b)
    H_m = np.zeros((6, 6), order="F")
    H_B = np.zeros((6, 6), order="F")
    E = M.between(B, H_m, H_B)
    H_log = np.zeros((6, 6), order="F")
    e = gtsam.Pose3.Logmap(E, H_log)
    if jacobians is not None:
        jacobians[0] = H_log @ H_B @ H_a
        jacobians[1] = H_log @ H_B @ H_b
        j = 2
        if has_scale:
            jacobians[j] = (H_log @ H_m @ _tangent_derivative(rows, s, b, 0, M)).reshape(6, 1)
            j += 1
        if has_bias:
            jacobians[j] = (H_log @ H_m @ _tangent_derivative(rows, s, b, 1, M)).reshape(6, 1)
    return e


def calibrated_between_factor(key_a: int, key_b: int, key_scale: int | None,
                              key_bias: int | None, segments: FloatArray,
                              noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """Factor on (X_a, X_b[, s][, b]) for odometry ``segments`` (n,3) rows (v_mps,
    omega_rps, dt_s); ``s`` and ``b`` are 1-vector values (either may be absent)."""
    rows = np.array(segments, dtype=float).reshape(-1, 3)
    keys = [key_a, key_b] + [k for k in (key_scale, key_bias) if k is not None]
    return gtsam.CustomFactor(noise, keys, partial(_error, rows, key_scale is not None,
                                                   key_bias is not None))
