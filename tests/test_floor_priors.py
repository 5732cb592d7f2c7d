"""Floor priors on a fitted plane: which new landmarks get one, on which plane, and what
the prior holds them to."""

from dataclasses import replace

import gtsam
import numpy as np
import pytest

from sgnav.backend.floor_factor import body_height_factor
from sgnav.backend.odometry import OdometryNoise
from sgnav.backend.smoother import Smoother
from sgnav.camera import CameraModel
from sgnav.geometry import make_se3, rot_y
from sgnav.io.datasets.common import forward_camera
from sgnav.localization.config import FloorConfig, FloorFrame, LocalizerConfig
from sgnav.localization.floor_priors import FloorPriors, scale_disagreement
from sgnav.localization.state import Rig

HEIGHT_M = 1.65
PITCH_RAD = np.deg2rad(1.5)  # the road rises ahead of the body's level: the mount pitched


def _rig() -> Rig:
    camera = CameraModel(640, 480, np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]]),
                         np.zeros(5))
    return Rig.of(camera, forward_camera(HEIGHT_M), OdometryNoise(0.05, 0.01))


def _road_and_clutter(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """World points (body at the origin, level): a road plane pitched up by PITCH_RAD
    ahead, 0.3 m boxes on it and a wall; and which are road."""
    n = 240
    x = rng.uniform(3.0, 18.0, n)
    y = rng.uniform(-2.5, 2.5, n)
    road = np.c_[x, y, x * np.tan(PITCH_RAD)]
    boxes = np.c_[rng.uniform(3.0, 18.0, 60), rng.uniform(-2.5, 2.5, 60), np.full(60, 0.3)]
    boxes[:, 2] += boxes[:, 0] * np.tan(PITCH_RAD)
    wall = np.c_[rng.uniform(3.0, 20.0, 80), np.full(80, 5.0), rng.uniform(0.0, 3.0, 80)]
    pts = np.vstack([road, boxes, wall]) + rng.normal(0.0, 0.005, (n + 140, 3))
    return pts, np.r_[np.ones(n, bool), np.zeros(140, bool)]


def _config(fit_plane: bool) -> LocalizerConfig:
    floor = FloorConfig(frame=FloorFrame.KEYFRAME, band_m=0.165, sigma_m=0.05,
                        max_distance_m=20.0, fit_plane=fit_plane)
    return LocalizerConfig(floor=floor)


def test_fitted_plane_priors_go_to_road_points_and_hold_them_to_the_tilted_road():
    rng = np.random.default_rng(11)
    pts, is_road = _road_and_clutter(rng)
    new = rng.permutation(len(pts))[:120]
    old = np.setdiff1d(np.arange(len(pts)), new)
    rig = _rig()
    floor = FloorPriors(rig, _config(True), Smoother(rig.K, rig.T_body_cam))
    plan = floor.plan(0, pts[new], np.eye(4), pts[old])
    with_prior = plan.sigma_m > 0
    assert np.all(is_road[new][with_prior])  # no box top, no wall
    assert np.count_nonzero(with_prior) > 0.7 * np.count_nonzero(is_road[new])
    # the plane found is the pitched road, its offset the mount's height below the camera
    assert plan.normal_body is not None
    tilt = np.degrees(np.arccos(plan.normal_body @ np.array([0.0, 0.0, 1.0])))
    assert tilt == pytest.approx(np.degrees(PITCH_RAD), abs=0.3)
    road_new = pts[new][is_road[new]]
    assert np.abs(road_new @ plan.normal_body - plan.offset_m).max() < 0.05
    ev = floor.evidence.summary()
    assert ev["fits_tried"] == 1 and ev["floors_found"] == 1
    assert ev["scale_ratio_median"] == pytest.approx(1.0, abs=0.02)


def test_the_nominal_band_takes_the_far_road_for_not_floor_and_the_fit_does_not():
    rng = np.random.default_rng(12)
    pts, is_road = _road_and_clutter(rng)
    rig = _rig()
    far_road = is_road & (pts[:, 0] > 10.0)  # over 0.26 m above the body's level there
    band = FloorPriors(rig, _config(False), Smoother(rig.K, rig.T_body_cam))
    fitted = FloorPriors(rig, _config(True), Smoother(rig.K, rig.T_body_cam))
    by_band = band.plan(0, pts, np.eye(4), np.zeros((0, 3))).sigma_m > 0
    by_fit = fitted.plan(0, pts, np.eye(4), np.zeros((0, 3))).sigma_m > 0
    assert not by_band[far_road].any()
    assert by_fit[far_road].mean() > 0.7


def test_points_of_one_fitted_plane_share_its_error_and_weigh_as_one_measurement():
    rng = np.random.default_rng(13)
    pts, _ = _road_and_clutter(rng)
    rig = _rig()
    plain = FloorPriors(rig, _config(True), Smoother(rig.K, rig.T_body_cam))
    cfg = _config(True)
    shared = FloorPriors(rig, LocalizerConfig(floor=replace(cfg.floor, plane_sigma_frac=0.03)),
                         Smoother(rig.K, rig.T_body_cam))
    a = plain.plan(0, pts, np.eye(4), np.zeros((0, 3))).sigma_m
    b = shared.plan(0, pts, np.eye(4), np.zeros((0, 3))).sigma_m
    on = a > 0
    assert np.array_equal(on, b > 0) and on.sum() > 100  # the same points, other weights
    # the plane's points together carry at most the information of one height
    # measurement of 3 % of the mount's height: sum(1 / sigma^2) <= 1 / sigma_plane^2
    info = np.sum(1.0 / b[on] ** 2)
    assert info <= 1.0 / (0.03 * HEIGHT_M) ** 2
    assert info > 0.8 / (0.03 * HEIGHT_M) ** 2  # and nearly that: the points' own are small
    assert np.sum(1.0 / a[on] ** 2) > 50 * info  # as independent points, far more


def test_plane_factor_error_and_jacobians():
    n = rot_y(-0.05) @ np.array([0.0, 0.0, 1.0])
    factor = body_height_factor(0, 1, gtsam.noiseModel.Isotropic.Sigma(1, 1.0), n, 0.2)
    pose = make_se3(rot_y(0.1), np.array([1.0, 2.0, 0.5]))
    p_world = pose[:3, :3] @ np.array([4.0, -1.0, 0.7]) + pose[:3, 3]
    values = gtsam.Values()
    values.insert(0, gtsam.Pose3(pose))
    values.insert(1, gtsam.Point3(p_world))
    assert factor.unwhitenedError(values)[0] == pytest.approx(n @ [4.0, -1.0, 0.7] - 0.2)
    lin = factor.linearize(values)
    A, _ = lin.jacobian()
    eps = 1e-6
    for j in range(3):  # the point's columns against central differences
        d = np.zeros(3)
        d[j] = eps
        v1, v2 = gtsam.Values(values), gtsam.Values(values)
        v1.update(1, gtsam.Point3(p_world + d))
        v2.update(1, gtsam.Point3(p_world - d))
        num = (factor.unwhitenedError(v1)[0] - factor.unwhitenedError(v2)[0]) / (2 * eps)
        assert A[0, 6 + j] == pytest.approx(num, abs=1e-6)
    for j in range(6):  # the pose's columns, in GTSAM's local coordinates (rotation first)
        d = np.zeros(6)
        d[j] = eps
        v1, v2 = gtsam.Values(values), gtsam.Values(values)
        v1.update(0, gtsam.Pose3(pose).retract(d))
        v2.update(0, gtsam.Pose3(pose).retract(-d))
        num = (factor.unwhitenedError(v1)[0] - factor.unwhitenedError(v2)[0]) / (2 * eps)
        assert A[0, j] == pytest.approx(num, abs=1e-6)


def _floor(fits: int, ratio: float) -> dict:
    return {"fits_tried": fits, "floors_found": fits, "scale_ratio_median": ratio}


def test_floor_and_odometry_scales_are_compared_once_there_are_enough_fits():
    cfg = FloorConfig(max_scale_disagreement=0.15, min_fits=10)
    assert scale_disagreement(_floor(40, 0.98), 1.05, cfg) is None  # a 5 % odometry bias
    reason = scale_disagreement(_floor(40, 0.065), 0.113, cfg)  # a map shrunk by a bad floor
    assert reason is not None and "0.065" in reason and "0.113" in reason
    assert scale_disagreement(_floor(9, 0.065), 0.113, cfg) is None  # too few fits
    assert scale_disagreement(_floor(40, 0.5), None, cfg) is None  # no odometry to compare
    assert scale_disagreement({"fits_tried": 3, "floors_found": 0}, 1.0,
                              cfg) is None
