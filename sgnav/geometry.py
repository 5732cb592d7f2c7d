"""Rigid-body helpers on 4x4 homogeneous matrices and quaternions (pure numpy).

Convention: ``T_a_b`` maps points in frame b to frame a, ``p_a = T_a_b @ p_b``.
Quaternions are stored ``quat_xyzw`` (TUM order); conversions happen here, once.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# OpenCV camera (x right, y down, z forward) expressed in a body frame (x forward, y left,
# z up) when the camera looks straight ahead: columns are the camera axes in body axes.
R_BODY_CAMFORWARD: FloatArray = np.array(
    [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
)


def make_se3(rotation: FloatArray, translation: FloatArray) -> FloatArray:
    """4x4 pose from a 3x3 rotation and a (3,) translation."""
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = np.asarray(translation, dtype=float).reshape(3)
    return T


def se3_inverse(T: FloatArray) -> FloatArray:
    """Inverse of one pose (4,4) or a stack of poses (N,4,4)."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def transform_points(T: FloatArray, points: FloatArray) -> FloatArray:
    """Apply pose ``T`` (4,4) to points (N,3); returns (N,3)."""
    points = np.asarray(points, dtype=float)
    return points @ T[:3, :3].T + T[:3, 3]


def hat(w: FloatArray) -> FloatArray:
    """Skew-symmetric matrix (3,3) of a (3,) vector."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def so3_exp(w: FloatArray) -> FloatArray:
    """Rotation matrix of the rotation vector ``w`` (3,) in rad (Rodrigues)."""
    w = np.asarray(w, dtype=float)
    theta = float(np.linalg.norm(w))
    W = hat(w)
    if theta < 1e-8:
        return np.eye(3) + W + 0.5 * W @ W
    return (
        np.eye(3) + np.sin(theta) / theta * W + (1.0 - np.cos(theta)) / theta**2 * W @ W
    )


def _vee_antisym(R: FloatArray) -> FloatArray:
    """(R - R^T) as a vector: 2 sin(theta) times the rotation axis."""
    return np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])


def so3_log(R: FloatArray) -> FloatArray:
    """Rotation vector (3,) in rad of a rotation matrix; angle in [0, pi]."""
    R = np.asarray(R, dtype=float)
    v = _vee_antisym(R)
    sin_theta = 0.5 * float(np.linalg.norm(v))
    cos_theta = 0.5 * (float(np.trace(R)) - 1.0)
    # atan2 keeps full precision at small angles, where arccos(cos) loses half the digits.
    theta = float(np.arctan2(sin_theta, cos_theta))
    if theta < 1e-4:
        # theta / sin(theta) = 1 + theta^2 / 6 + O(theta^4)
        return 0.5 * (1.0 + theta * theta / 6.0) * v
    if np.pi - theta < 1e-3:
        # Near pi the antisymmetric part vanishes: the axis comes from the symmetric part
        # (R + R^T)/2 = cos I + (1 - cos) n n^T, its sign from the antisymmetric part.
        nnT = (0.5 * (R + R.T) - cos_theta * np.eye(3)) / (1.0 - cos_theta)
        k = int(np.argmax(np.diag(nnT)))
        axis = nnT[k] / np.sqrt(max(nnT[k, k], 1e-300))
        axis /= np.linalg.norm(axis)
        if float(axis @ v) < 0.0:
            axis = -axis
        return theta * axis
    return theta / (2.0 * sin_theta) * v


def rotation_angle(R: FloatArray) -> float:
    """Angle (rad) of the rotation ``R``, in [0, pi]."""
    R = np.asarray(R, dtype=float)
    sin_theta = 0.5 * float(np.linalg.norm(_vee_antisym(R)))
    return float(np.arctan2(sin_theta, 0.5 * (float(np.trace(R)) - 1.0)))


def rot_x(angle_rad: float) -> FloatArray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> FloatArray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> FloatArray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def project_to_so3(R: FloatArray) -> FloatArray:
    """Closest rotation (Frobenius) to a nearly orthonormal 3x3 matrix."""
    U, _, Vt = np.linalg.svd(R)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def quat_xyzw_from_rotation(R: FloatArray) -> FloatArray:
    """Unit quaternion (x, y, z, w) with w >= 0 of a rotation matrix (3,3) or (N,3,3)."""
    R = np.asarray(R, dtype=float)
    single = R.ndim == 2
    Rs = R.reshape(-1, 3, 3)
    q = np.empty((Rs.shape[0], 4))
    for i, M in enumerate(Rs):
        tr = np.trace(M)
        if tr > 0.0:
            s = 2.0 * np.sqrt(tr + 1.0)
            q[i] = [(M[2, 1] - M[1, 2]) / s, (M[0, 2] - M[2, 0]) / s, (M[1, 0] - M[0, 1]) / s,
                    0.25 * s]
        elif M[0, 0] > M[1, 1] and M[0, 0] > M[2, 2]:
            s = 2.0 * np.sqrt(1.0 + M[0, 0] - M[1, 1] - M[2, 2])
            q[i] = [0.25 * s, (M[0, 1] + M[1, 0]) / s, (M[0, 2] + M[2, 0]) / s,
                    (M[2, 1] - M[1, 2]) / s]
        elif M[1, 1] > M[2, 2]:
            s = 2.0 * np.sqrt(1.0 + M[1, 1] - M[0, 0] - M[2, 2])
            q[i] = [(M[0, 1] + M[1, 0]) / s, 0.25 * s, (M[1, 2] + M[2, 1]) / s,
                    (M[0, 2] - M[2, 0]) / s]
        else:
            s = 2.0 * np.sqrt(1.0 + M[2, 2] - M[0, 0] - M[1, 1])
            q[i] = [(M[0, 2] + M[2, 0]) / s, (M[1, 2] + M[2, 1]) / s, 0.25 * s,
                    (M[1, 0] - M[0, 1]) / s]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1.0
    return q[0] if single else q


def rotation_from_quat_xyzw(q: FloatArray) -> FloatArray:
    """Rotation matrix (3,3) or (N,3,3) of quaternion(s) (x, y, z, w); need not be unit."""
    q = np.asarray(q, dtype=float)
    single = q.ndim == 1
    qs = q.reshape(-1, 4)
    norms = np.linalg.norm(qs, axis=1)
    if np.any(norms < 1e-12):
        raise ValueError("zero quaternion")
    x, y, z, w = (qs / norms[:, None]).T
    R = np.empty((qs.shape[0], 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - z * w)
    R[:, 0, 2] = 2 * (x * z + y * w)
    R[:, 1, 0] = 2 * (x * y + z * w)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - x * w)
    R[:, 2, 0] = 2 * (x * z - y * w)
    R[:, 2, 1] = 2 * (y * z + x * w)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R[0] if single else R


def yaw_of(R: FloatArray) -> float:
    """Yaw (rad) about world z of the x axis of rotation ``R``."""
    return float(np.arctan2(R[1, 0], R[0, 0]))


def planar_pose(x_m: float, y_m: float, yaw_rad: float, z_m: float = 0.0) -> FloatArray:
    """4x4 pose of a frame on the floor at (x, y, z) with heading ``yaw_rad`` about z."""
    return make_se3(rot_z(yaw_rad), np.array([x_m, y_m, z_m]))


def per_frame_motion(T_ab: FloatArray, frames: int) -> FloatArray:
    """The constant motion per frame (4,4) of ``T_ab`` (4,4) made over ``frames``
    frames: its rotation's angle and its translation divided by ``frames`` (a
    constant-velocity guess: the rotation and the translation split apart, not the
    exact screw's n-th root)."""
    if frames <= 1:
        return np.array(T_ab, dtype=float)
    return make_se3(so3_exp(so3_log(T_ab[:3, :3]) / frames), T_ab[:3, 3] / frames)
