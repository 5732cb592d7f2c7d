"""A head that rolls and pitches beyond its gait map: the known manoeuvre's rotation
corrected from the images (its pan kept, its translation moved with the tilt), the
tracker's measured tilt spread, and the motion prior's slip allowance."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from sgnav.backend.odometry import OdometryNoise
from sgnav.backend.smoother import FactorKind, Smoother
from sgnav.frontend.motion_prior import (
    PriorConfig,
    consistent_with_prediction,
    slip_shortfall,
    tilt_sigma,
)
from sgnav.frontend.triangulation import project
from sgnav.frontend.two_view import rotation_for_translation
from sgnav.geometry import planar_pose, rot_x, rot_y, rotation_angle, so3_exp, so3_log
from sgnav.localization.initializers import tilted_about
from sgnav.localization.localizer import Localizer
from tests.core_synthetic import CAMERA, T_BODY_CAM, make_run

NOISE = OdometryNoise(speed_std_mps=0.0008, yaw_rate_std_rps=0.0015, speed_frac_std=0.02)
K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])


def _views(R_a_b_true: np.ndarray, t_a_b: np.ndarray, n: int = 300, noise_px: float = 0.3
           ) -> tuple[np.ndarray, np.ndarray]:
    """Matched pixels of points 0.3-2 m in front of camera a, seen from a and b (camera b
    in camera a: R_a_b_true, t_a_b), with pixel noise; 10 % outliers in b."""
    rng = np.random.default_rng(5)
    P = np.c_[rng.uniform(-0.6, 0.6, n), rng.uniform(-0.4, 0.4, n), rng.uniform(0.3, 2.0, n)]
    T_a_b = np.eye(4)
    T_a_b[:3, :3], T_a_b[:3, 3] = R_a_b_true, t_a_b
    uv_a, _ = project(K, np.eye(4), P)
    uv_b, _ = project(K, np.linalg.inv(T_a_b), P)
    uv_a = uv_a + rng.normal(0, noise_px, uv_a.shape)
    uv_b = uv_b + rng.normal(0, noise_px, uv_b.shape)
    bad = rng.choice(n, n // 10, replace=False)
    uv_b[bad] = rng.uniform([0, 0], [640, 480], (bad.size, 2))
    return uv_a, uv_b


def test_the_images_correct_roll_and_pitch_but_leave_the_pan():
    t = np.array([-0.034, 0.0, 0.0])  # a sideways head step
    R_known = rot_y(np.deg2rad(3.0))  # its commanded turn
    wobble = so3_exp(np.deg2rad([1.5, 0.0, 2.5]))  # pitch and roll about camera x and z
    uv_a, uv_b = _views(R_known @ wobble, t)
    T_known = np.eye(4)
    T_known[:3, :3], T_known[:3, 3] = R_known, t
    axes = np.eye(3)[:, [0, 2]]  # the head pitches and rolls; it does not pan
    R, inliers = rotation_for_translation(K, uv_a, uv_b, T_known, axes, 0.5, 50)
    assert inliers >= 200
    assert rotation_angle(R.T @ (R_known @ wobble)) < np.deg2rad(0.1)
    assert rotation_angle(R_known.T @ (R_known @ wobble)) > np.deg2rad(2.5)
    # A pan the known motion got wrong cannot be told from depth: it is kept as known.
    panned = R_known @ rot_y(np.deg2rad(1.0))
    uv_a, uv_b = _views(panned, t)
    R, _ = rotation_for_translation(K, uv_a, uv_b, T_known, axes, 0.5, 50)
    err = so3_log(R.T @ panned)
    assert abs(err[1]) == pytest.approx(np.deg2rad(1.0), abs=np.deg2rad(0.1))
    assert np.hypot(err[0], err[2]) < np.deg2rad(0.1)


def test_a_tilt_about_the_floor_contact_moves_the_camera_with_it():
    # A level camera 45 mm above and 20 mm ahead of the head's floor contact (camera y
    # is down, z ahead), stepping sideways; the head rolls 3 deg and pitches 1 deg about
    # that contact, which carries the camera 2.4 mm further than the commanded step.
    pivot_b = np.array([0.0, 0.045, -0.02])
    T_known = np.eye(4)
    T_known[:3, 3] = [-0.034, 0.0, 0.0]
    tilt = so3_exp(np.deg2rad([1.0, 0.0, 3.0]))
    T_true = T_known.copy()
    T_true[:3, :3] = tilt
    T_true[:3, 3] = T_known[:3, 3] + pivot_b - tilt @ pivot_b
    assert np.linalg.norm(T_true[:3, 3] - T_known[:3, 3]) > 0.002
    uv_a, uv_b = _views(T_true[:3, :3], T_true[:3, 3])
    axes = np.eye(3)[:, [0, 2]]
    R, _ = rotation_for_translation(K, uv_a, uv_b, T_known, axes, 0.5, 50)
    T = tilted_about(T_known, R, pivot_b)
    R, _ = rotation_for_translation(K, uv_a, uv_b, T, axes, 0.5, 50)
    T = tilted_about(T_known, R, pivot_b)
    assert np.linalg.norm(T[:3, 3] - T_true[:3, 3]) < 2e-4
    assert rotation_angle(T[:3, :3].T @ tilt) < np.deg2rad(0.1)
    # the pivot stays where the known motion puts it
    assert np.allclose(T[:3, :3] @ pivot_b + T[:3, 3], pivot_b + T_known[:3, 3])


def test_a_manoeuvre_whose_head_rolls_keeps_the_map_metric():
    """The head rolls 3 deg about its floor contact during the known sideways step: the
    images correct the roll, the camera moves with it (2.4 mm further than commanded),
    the map stays metric, and the pan keeps the stated sigma."""
    run = make_run(3, seed=5)
    roll = np.eye(4)
    roll[:3, :3] = rot_x(np.deg2rad(3.0))
    run.T_world_body[1] = run.T_world_body[1] @ roll
    sm = Smoother(CAMERA.K, T_BODY_CAM)
    loc = Localizer(CAMERA, T_BODY_CAM, NOISE, smoother=sm)
    rng = np.random.default_rng(0)
    for i in range(2):
        loc.process(run.inputs[i], run.features(i, rng, pixel_sigma=0.3))
    assert loc.stats().init_rotation_corrections == 1
    c_true = (run.T_world_body[1] @ T_BODY_CAM)[:3, 3]
    c_known = (run.T_world_body[1] @ np.linalg.inv(roll) @ T_BODY_CAM)[:3, 3]
    assert np.linalg.norm(c_true - c_known) > 0.002
    c_est = (sm.pose(1) @ T_BODY_CAM)[:3, 3]
    assert np.linalg.norm(c_est - c_true) < 5e-4
    (between,) = sm.factors(FactorKind.BETWEEN)
    sigmas = between.noiseModel().sigmas()
    assert sigmas[0] == pytest.approx(sigmas[1]) and sigmas[0] > np.deg2rad(2.0)
    assert sigmas[2] == pytest.approx(run.inputs[1].init_motions[0].sigma_rot_rad)


def test_too_few_matches_or_no_translation_give_none():
    T_known = np.eye(4)
    T_known[:3, 3] = [-0.034, 0.0, 0.0]
    uv_a, uv_b = _views(np.eye(3), T_known[:3, 3], n=30)
    assert rotation_for_translation(K, uv_a, uv_b, T_known, np.eye(3), 0.5, 50) is None
    uv_a, uv_b = _views(np.eye(3), T_known[:3, 3])
    assert rotation_for_translation(K, uv_a, uv_b, np.eye(4), np.eye(3), 0.5, 50) is None


def test_tilt_sigma_is_the_rayleigh_median_never_below_the_stated_one():
    rng = np.random.default_rng(3)
    angles = np.hypot(*rng.normal(0.0, 0.03, (2, 400))).tolist()
    assert tilt_sigma(angles, 0.005, 2) == pytest.approx(0.03, rel=0.1)
    assert tilt_sigma(angles[:1], 0.005, 2) == 0.005  # too few to measure
    assert tilt_sigma((np.array(angles) / 10).tolist(), 0.005, 2) == 0.005


def test_a_wobbling_head_widens_the_gates_tilt_limit():
    T_pred = planar_pose(0.05, 0.0, 0.0)
    T_meas = T_pred.copy()
    T_meas[:3, :3] = so3_exp(np.array([0.07, 0.0, 0.0]))  # 4 deg of roll
    cov = np.diag([0.002**2, 0.002**2, 0.01**2])
    cfg = PriorConfig()
    assert not consistent_with_prediction(T_pred, T_meas, cov, cfg)
    assert consistent_with_prediction(T_pred, T_meas, cov, cfg, sigma_tilt_rad=0.03)
    # The limit is tilt_gate_sigmas (5) measured sigmas: 4.8 of them pass, 5.2 do not,
    # and at the 3.72 of a known sigma the 4.8 would not.
    sigma = 0.07 / 4.8
    assert consistent_with_prediction(T_pred, T_meas, cov, cfg, sigma_tilt_rad=sigma)
    assert not consistent_with_prediction(T_pred, T_meas, cov, cfg,
                                          sigma_tilt_rad=0.07 / 5.2)
    strict = dataclasses.replace(cfg, tilt_gate_sigmas=3.72)
    assert not consistent_with_prediction(T_pred, T_meas, cov, strict, sigma_tilt_rad=sigma)


def test_a_slip_falls_short_of_the_prediction_within_its_allowance():
    T_last = planar_pose(1.0, 0.5, 0.3)
    T_pred = T_last @ planar_pose(0.055, 0.0, 0.0)
    short = T_last @ planar_pose(0.030, 0.0, 0.0)  # 25 mm of 55 lost to a slip
    ahead = T_last @ planar_pose(0.080, 0.0, 0.0)
    cov = np.diag([0.0025**2, 0.0005**2, 0.005**2])
    cfg = PriorConfig(slip_frac=0.6)
    assert consistent_with_prediction(T_pred, short, cov, cfg, step_m=0.055)
    assert slip_shortfall(T_pred, short, 0.055, cfg) == pytest.approx(0.025)
    assert not consistent_with_prediction(T_pred, ahead, cov, cfg, step_m=0.055)
    assert not consistent_with_prediction(T_pred, short, cov, PriorConfig(slip_frac=0.0),
                                          step_m=0.055)
    # a turn that slipped is still gated by its yaw
    turned = short @ planar_pose(0.0, 0.0, 0.1)
    assert not consistent_with_prediction(T_pred, turned, cov, cfg, step_m=0.055)
    # never more than the allowance: 60 % of the step
    assert slip_shortfall(T_pred, T_last, 0.055, cfg) == pytest.approx(0.033)


def test_navigation_in_the_hard_world_reaches_the_goal(run_cli, tmp_path):
    """Seed 13 of the hard field: its head wobbles degrees off the manoeuvre and it
    slips. With the known rotation as stated, the fixed tilt gate and no slip allowance
    it lost 10 frames and stopped blocked after 25 cycles, 7 % of its path off."""
    res = run_cli("navigate", "--sim", "field", "--world", "hard", "--seed", "13",
                  "--out", tmp_path / "nav", "--quiet")
    assert res.code == 0, res.err
    report = json.loads((tmp_path / "nav" / "report.json").read_text())
    assert report["stop_reason"] == "goal" and report["collisions"] == 0
    assert report["final_pose_error_percent"] < 3.0


def test_a_blocked_blind_cycle_holds_rather_than_loops(tmp_path):
    """Hard field seed 1 with blind cycles allowed: after its holds, tracking still lost,
    the blind cycle's plan was blocked; the loop neither moved nor took a frame, and span
    forever at cycle 57 (the lost streak never grew). It must end."""
    code = ("from sgnav.navigate import NavigateConfig\n"
            "from sgnav.navigate_sim import navigate_sim\n"
            f"r = navigate_sim('field', {str(tmp_path / 'nav')!r}, seed=1, world='hard',"
            " config=NavigateConfig(max_blind_cycles=3))\n"
            "print(r.stop_reason.value)\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=240, check=False)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.split()[-1] in ("blocked", "tracking_lost", "goal", "max_cycles")
