"""Rigid-body helpers: property tests (round trips, q == -q, inverses) and known values."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sgnav.geometry import (
    R_BODY_CAMFORWARD,
    make_se3,
    planar_pose,
    project_to_so3,
    quat_xyzw_from_rotation,
    rot_x,
    rot_y,
    rot_z,
    rotation_angle,
    rotation_from_quat_xyzw,
    se3_inverse,
    so3_exp,
    so3_log,
    transform_points,
    yaw_of,
)

TOL_RAD = 1e-12

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
quat_components = arrays(np.float64, 4, elements=st.floats(-1.0, 1.0, allow_nan=False))
rotation_vectors = arrays(np.float64, 3, elements=st.floats(-3.0, 3.0, allow_nan=False))
translations = arrays(np.float64, 3, elements=finite)


def _is_rotation(R: np.ndarray) -> bool:
    return bool(np.abs(R @ R.T - np.eye(3)).max() < 1e-12 and np.linalg.det(R) > 0)


@settings(max_examples=200)
@given(quat_components)
def test_quaternion_round_trip_and_sign(q):
    if np.linalg.norm(q) < 1e-3:
        return
    R = rotation_from_quat_xyzw(q)
    assert _is_rotation(R)
    assert np.abs(rotation_from_quat_xyzw(-q) - R).max() < 1e-15  # q and -q: same rotation
    q_back = quat_xyzw_from_rotation(R)
    assert q_back[3] >= 0.0 and abs(np.linalg.norm(q_back) - 1.0) < 1e-15
    q_unit = q / np.linalg.norm(q)
    assert min(np.abs(q_back - q_unit).max(), np.abs(q_back + q_unit).max()) < 1e-12
    assert np.abs(rotation_from_quat_xyzw(q_back) - R).max() < 1e-12


@settings(max_examples=200)
@given(rotation_vectors)
def test_so3_log_inverts_exp(w):
    angle = np.linalg.norm(w)
    if angle >= np.pi - 1e-9:
        return
    R = so3_exp(w)
    assert _is_rotation(R)
    assert np.abs(so3_log(R) - w).max() < 1e-10
    assert abs(rotation_angle(R) - angle) < 1e-12


@pytest.mark.parametrize("angle", [1e-12, 1e-9, 1e-6, 1e-4, 0.3, np.pi - 1e-3,
                                   np.pi - 1e-6, np.pi - 1e-9])
def test_so3_log_at_small_and_near_pi_angles(angle):
    axis = np.array([0.48, -0.6, 0.64])  # unit
    for sign in (1.0, -1.0):
        w = sign * angle * axis
        w_back = so3_log(so3_exp(w))
        # near pi, theta and -theta about the axis differ by 2 (pi - theta)
        assert np.abs(w_back - w).max() < 1e-9 * max(1.0, angle), (angle, sign, w_back)
        assert abs(rotation_angle(so3_exp(w)) - angle) < 1e-9 * angle + 1e-15


def test_so3_log_at_exactly_pi():
    R = rot_x(np.pi)
    w = so3_log(R)
    assert abs(np.linalg.norm(w) - np.pi) < 1e-12
    assert np.abs(so3_exp(w) - R).max() < 1e-12


@settings(max_examples=100)
@given(rotation_vectors, translations, arrays(np.float64, (5, 3), elements=finite))
def test_se3_inverse_and_transform_points(w, t, points):
    T = make_se3(so3_exp(w), t)
    T_inv = se3_inverse(T)
    assert np.abs(T @ T_inv - np.eye(4)).max() < 1e-12
    assert np.abs(T_inv @ T - np.eye(4)).max() < 1e-12
    back = transform_points(T_inv, transform_points(T, points))
    assert np.abs(back - points).max() < 1e-12
    homogeneous = (T @ np.c_[points, np.ones(5)].T).T[:, :3]
    assert np.abs(transform_points(T, points) - homogeneous).max() < 1e-12


def test_se3_inverse_of_a_stack(rng):
    Ts = np.array([make_se3(so3_exp(rng.normal(size=3)), rng.normal(size=3)) for _ in range(7)])
    inv = se3_inverse(Ts)
    assert inv.shape == (7, 4, 4)
    for T, Ti in zip(Ts, inv, strict=True):
        assert np.abs(T @ Ti - np.eye(4)).max() < 1e-12


def test_known_rotations_and_frames():
    assert np.abs(rot_z(np.pi / 2) @ [1, 0, 0] - [0, 1, 0]).max() < 1e-15
    assert np.abs(rot_y(np.pi / 2) @ [0, 0, 1] - [1, 0, 0]).max() < 1e-15
    assert np.abs(rot_x(np.pi / 2) @ [0, 1, 0] - [0, 0, 1]).max() < 1e-15
    # the forward-looking camera: optical axis (z) = body x, image right (x) = body -y
    assert np.array_equal(R_BODY_CAMFORWARD @ [0, 0, 1], [1, 0, 0])
    assert np.array_equal(R_BODY_CAMFORWARD @ [1, 0, 0], [0, -1, 0])
    assert np.array_equal(R_BODY_CAMFORWARD @ [0, 1, 0], [0, 0, -1])
    assert _is_rotation(R_BODY_CAMFORWARD)
    T = planar_pose(1.0, 2.0, 0.7, z_m=0.1)
    assert abs(yaw_of(T[:3, :3]) - 0.7) < TOL_RAD
    assert np.array_equal(T[:3, 3], [1.0, 2.0, 0.1])
    assert abs(yaw_of(rot_z(-3.0)) + 3.0) < TOL_RAD


def test_project_to_so3_repairs_a_perturbed_rotation(rng):
    R = so3_exp(np.array([0.3, 0.2, -0.1]))
    noisy = R + rng.normal(0.0, 1e-6, (3, 3))
    repaired = project_to_so3(noisy)
    assert _is_rotation(repaired)
    assert np.abs(repaired - R).max() < 1e-5


def test_per_frame_motion_repeated_gives_back_the_rotation_and_the_translation():
    from sgnav.geometry import per_frame_motion, rot_z

    T = make_se3(rot_z(0.09), np.array([2.0, -0.3, 0.1]))
    step = per_frame_motion(T, 3)
    assert np.allclose(step[:3, :3] @ step[:3, :3] @ step[:3, :3], T[:3, :3])
    assert np.allclose(3 * step[:3, 3], T[:3, 3])
    assert np.allclose(per_frame_motion(T, 1), T)
