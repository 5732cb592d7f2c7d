"""The back end's factors and the localization core on synthetic truth."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import X

from sgnav.backend.isam_policy import IsamPolicy
from sgnav.backend.odometry import (
    DIRECTION_FLOOR,
    OdometryNoise,
    Segment,
    between_covariance,
    compose_segments,
)
from sgnav.backend.smoother import BackendConfig, FactorKind, Smoother
from sgnav.geometry import planar_pose, yaw_of
from sgnav.localization.config import LocalizerConfig, OdometryConfig, PlanarConfig
from sgnav.localization.localizer import Localizer
from sgnav.metrics import Alignment, ate
from sgnav.trajectory import Trajectory, path_length
from sgnav.unicycle import integrate
from tests.core_synthetic import CAMERA, T_BODY_CAM, make_run

TOL_M = 1e-9
TOL_RAD = 1e-9
NOISE = OdometryNoise(speed_std_mps=0.0008, yaw_rate_std_rps=0.0015, speed_frac_std=0.02)


def test_compose_segments_matches_sequential_integration():
    segs = [Segment(0.02, 0.05, 2.5), Segment(0.021, -0.03, 2.5), Segment(0.019, 0.0, 1.0)]
    T, _ = compose_segments(segs, NOISE)
    x = y = yaw = 0.0
    for s in segs:
        x, y, yaw = (float(a) for a in integrate(x, y, yaw, s.v_mps, s.omega_rps, s.dt_s))
    assert abs(T[0, 3] - x) < TOL_M and abs(T[1, 3] - y) < TOL_M
    assert abs(yaw_of(T[:3, :3]) - yaw) < TOL_RAD


def test_compose_covariance_matches_monte_carlo():
    """The end-frame covariance matches sampled speed and turn-rate errors."""
    rng = np.random.default_rng(3)
    segs = [Segment(0.02, 0.04, 2.5)] * 4
    T, cov = compose_segments(segs, NOISE)
    sigma_v = np.hypot(NOISE.speed_std_mps, NOISE.speed_frac_std * 0.02)
    samples = []
    for _ in range(4000):
        x = y = yaw = 0.0
        for s in segs:
            v = s.v_mps + rng.normal(0, sigma_v)
            w = s.omega_rps + rng.normal(0, NOISE.yaw_rate_std_rps)
            x, y, yaw = (float(a) for a in integrate(x, y, yaw, v, w, s.dt_s))
        # error of the sample in the nominal end frame
        E = np.linalg.inv(T) @ planar_pose(x, y, yaw)
        samples.append((E[0, 3], E[1, 3], yaw_of(E[:3, :3])))
    mc = np.cov(np.array(samples).T)
    for i in range(3):
        assert cov[i, i] == pytest.approx(mc[i, i], rel=0.12)
    assert cov[0, 1] == pytest.approx(mc[0, 1], abs=0.15 * np.sqrt(mc[0, 0] * mc[1, 1]))


def test_a_body_ahead_of_the_non_slipping_point_slips_within_the_allowance():
    """A car's camera 0.55 m ahead of its rear axle moves sideways by 0.55 m times the
    angle turned; the allowance (sigma 1 m per radian) adds (1 m * yaw)^2 to the end
    frame's sideways variance, so that slip is within 1 sigma, and nothing else."""
    from dataclasses import replace

    from sgnav.geometry import se3_inverse

    segs = [Segment(10.0, -0.45, 0.1)]  # 1 m at -2.6 deg, as on KITTI 01's on-ramp
    T_axle, cov = compose_segments(segs, NOISE)
    T_slip, cov_slip = compose_segments(segs, replace(NOISE, lateral_slip_m_per_rad=1.0))
    assert np.array_equal(T_slip, T_axle)  # the mean motion is the unicycle's
    yaw = yaw_of(T_axle[:3, :3])
    added = cov_slip - cov
    assert added[1, 1] == pytest.approx(yaw ** 2, rel=1e-9)
    added[1, 1] = 0.0
    assert np.all(added == 0.0)
    lever = np.eye(4)
    lever[0, 3] = 0.55  # the camera, ahead of the axle
    T_cam = se3_inverse(lever) @ T_axle @ lever
    sideways = (se3_inverse(T_axle) @ T_cam)[1, 3]
    assert abs(sideways) > 10 * np.sqrt(cov[1, 1])  # far outside the no-slip sigma
    assert abs(sideways) < np.sqrt(cov_slip[1, 1])  # within the allowance


def test_between_covariance_floors_hold_in_every_direction():
    """One constant command has two noise sources for x, y and yaw: a singular
    covariance. With its diagonal above the floors (large noise fractions), the
    direction without noise must still get DIRECTION_FLOOR of the floors, or GTSAM
    inverts a singular matrix (found on a field log with 10 % speed and 20 % turn-rate
    fractions)."""
    noise = OdometryNoise(speed_std_mps=0.0, yaw_rate_std_rps=0.0, speed_frac_std=0.1,
                          yaw_rate_frac_std=0.2)
    _, cov3 = compose_segments([Segment(0.02, 0.3, 2.5)], noise)
    floor = np.array([noise.min_sigma_xy_m, noise.min_sigma_xy_m, noise.min_sigma_yaw_rad])
    assert np.all(np.diag(cov3) > floor**2)  # the diagonal floors would not bind
    assert np.linalg.eigvalsh(cov3 / np.outer(floor, floor)).min() < 1e-6  # singular
    cov6 = between_covariance(cov3, noise)
    planar = cov6[np.ix_([3, 4, 2], [3, 4, 2])]
    least = np.linalg.eigvalsh(planar / np.outer(floor, floor)).min()
    assert least == pytest.approx(DIRECTION_FLOOR**2, rel=1e-6)
    assert np.linalg.eigvalsh(planar - cov3).min() >= -1e-15  # never less than stated
    R = gtsam.noiseModel.Gaussian.Covariance(cov6).R()
    # information no larger than the direction floor allows
    assert np.linalg.svd(R, compute_uv=False).max() <= 1.0 / (DIRECTION_FLOOR * floor.min()
                                                              ) * (1 + 1e-6)
    # a well-conditioned covariance is left as it was (only its diagonal floored)
    well = np.array([[4e-6, 1e-6, 0.0], [1e-6, 4e-6, 2e-6], [0.0, 2e-6, 1e-5]])
    assert np.array_equal(between_covariance(well, noise)[np.ix_([3, 4, 2], [3, 4, 2])], well)
    # a diagonal covariance gets the plain floors, as before
    d = between_covariance(np.diag([1e-8, 4e-6, 1e-7]), noise)
    assert np.allclose(np.diag(d)[[3, 4, 2]], [noise.min_sigma_xy_m**2, 4e-6,
                                               noise.min_sigma_yaw_rad**2], rtol=1e-9)


def test_between_covariance_covers_the_capture_jitter():
    """The relative pose of two keyframes as the camera sees it (true body poses, the
    simulator's head with its capture jitter, through the fixed T_body_cam) must lie
    within the between-factor's covariance in every direction: the whitened error's
    largest variance near 1. Without the jitter term the factor is overconfident (its
    yaw and sideways variances about three times too small)."""
    from dataclasses import replace

    from sgnav.io.gait_files import default_gait
    from sgnav.sim.motion import HeadCamera, SnakeBody, TruthModel, draw_true_gait
    from sgnav.sim.run import default_camera

    gait = default_gait()
    truth = TruthModel(speed_scale_sigma=0.0, turn_scale_sigma=0.0, turn_bias_sigma_rps=0.0)
    rng = np.random.default_rng(7)
    true_gait = draw_true_gait(truth, gait, rng)
    head = HeadCamera(truth, gait, default_camera()[1], rng)
    T_cam_body = np.linalg.inv(head.T_body_cam)
    for kappa in (0.0, 2.5):
        body = SnakeBody(gait, true_gait, rng)
        seen = []
        for _ in range(1500):
            body.reset(0.0, 0.0, 0.0)
            X_a = head.T_world_cam(body.state.T_world_body) @ T_cam_body
            body.step(kappa)
            X_b = head.T_world_cam(body.state.T_world_body) @ T_cam_body
            seen.append(np.linalg.inv(X_a) @ X_b)
        noise = OdometryNoise(speed_std_mps=gait.speed_std_mps,
                              yaw_rate_std_rps=gait.residual_std_rps)
        segment = Segment(gait.speed_mps, float(gait.omega_from_kappa(kappa)), gait.cycle_s)
        T_rel, cov3 = compose_segments([segment], noise)  # the jitter is not the gait's
        odo = gtsam.Pose3(T_rel)
        errors = np.array([gtsam.Pose3.Logmap(odo.between(gtsam.Pose3(T))) for T in seen])
        largest = {}
        for jitter in (True, False):
            with_jitter = replace(
                noise, capture_jitter_rot_rad=truth.jitter_rot_rad if jitter else 0.0,
                capture_jitter_trans_m=truth.jitter_trans_m if jitter else 0.0)
            W = np.linalg.inv(np.linalg.cholesky(between_covariance(cov3, with_jitter)))
            E = errors @ W.T
            largest[jitter] = np.linalg.eigvalsh(E.T @ E / len(E)).max()
        assert 0.8 < largest[True] < 1.3, (kappa, largest)
        assert largest[False] > 2.0, (kappa, largest)


def test_odometry_factor_zero_at_truth_and_jacobians_numerical():
    segs = [Segment(0.02, 0.05, 2.5), Segment(0.02, -0.02, 2.5)]
    T_rel, cov = compose_segments(segs, NOISE)
    T_a = planar_pose(0.3, -0.2, 0.7)
    T_b = T_a @ T_rel
    noise = gtsam.noiseModel.Gaussian.Covariance(between_covariance(cov, NOISE))
    f = gtsam.BetweenFactorPose3(X(0), X(1), gtsam.Pose3(T_rel), noise)
    v = gtsam.Values()
    v.insert(X(0), gtsam.Pose3(T_a))
    v.insert(X(1), gtsam.Pose3(T_b))
    assert f.error(v) < 1e-18
    # Perturb, then compare the linearized Jacobians with central differences.
    rng = np.random.default_rng(1)
    v2 = gtsam.Values()
    v2.insert(X(0), gtsam.Pose3(T_a).retract(rng.normal(0, 0.01, 6)))
    v2.insert(X(1), gtsam.Pose3(T_b).retract(rng.normal(0, 0.01, 6)))
    lin = f.linearize(v2)
    A, b = lin.jacobian()
    eps = 1e-6
    for j, key in enumerate([X(0), X(1)]):
        for k in range(6):
            d = np.zeros(6)
            d[k] = eps
            vp, vm = gtsam.Values(v2), gtsam.Values(v2)
            vp.update(key, v2.atPose3(key).retract(d))
            vm.update(key, v2.atPose3(key).retract(-d))
            ep = f.whitenedError(vp)
            em = f.whitenedError(vm)
            num = (ep - em) / (2 * eps)
            assert np.allclose(A[:, 6 * j + k], num, atol=1e-4 * max(1, np.abs(num).max()))


def test_known_motion_initialization_is_metric():
    """Landmarks triangulated from the known head motion have metric depths (2 %)."""
    run = make_run(3, seed=5)
    rng = np.random.default_rng(0)
    loc = Localizer(CAMERA, T_BODY_CAM, NOISE)
    for i in range(2):
        loc.process(run.inputs[i], run.features(i, rng, pixel_sigma=0.3))
    ids, pts = loc.map()
    assert ids.size > 150
    # Each landmark's true point: nearest synthetic point (features are exact points).
    T_cw = np.linalg.inv(T_BODY_CAM)
    depth_est = (pts @ T_cw[:3, :3].T + T_cw[:3, 3])[:, 2]
    from scipy.spatial import cKDTree

    tree = cKDTree(run.points)
    _, nn = tree.query(pts)
    depth_true = (run.points[nn] @ T_cw[:3, :3].T + T_cw[:3, 3])[:, 2]
    rel = np.abs(depth_est - depth_true) / depth_true
    assert np.median(rel) < 0.02


def _run_localizer(n: int, seed: int, use_odometry: bool = True):
    run = make_run(n, seed=seed)
    rng = np.random.default_rng(seed + 100)
    loc = Localizer(CAMERA, T_BODY_CAM, NOISE,
                    LocalizerConfig(odometry=OdometryConfig(use_factors=use_odometry)))
    for i, inp in enumerate(run.inputs):
        loc.process(inp, run.features(i, rng))
    ts, T_wc = loc.trajectory_cam()
    truth = np.array([T @ T_BODY_CAM for T in run.T_world_body])
    return loc, Trajectory(ts, T_wc), Trajectory(ts, truth)


def test_localizer_synthetic_run_is_accurate_with_biased_odometry():
    loc, est, ref = _run_localizer(40, seed=2)
    length = path_length(ref.positions_xyz)
    lost = loc.stats().frames_lost
    assert lost == 0
    a = ate(est, ref, Alignment.SE3)
    s = ate(est, ref, Alignment.SIM3)
    assert a.rmse_m < 0.01 * length, (a.rmse_m, length)
    assert abs(s.scale - 1.0) < 0.02
    # odometry alone (5 % fast truth, a yaw-rate bias) would be far off
    assert loc.stats().keyframes >= 35


def test_smoother_removes_outlier_observations():
    """Corrupted observations are removed and do not pull the poses."""
    run = make_run(12, seed=4)
    rng = np.random.default_rng(9)
    sm = Smoother(CAMERA.K, T_BODY_CAM)
    loc = Localizer(CAMERA, T_BODY_CAM, NOISE, smoother=sm)
    for i, inp in enumerate(run.inputs):
        f = run.features(i, rng)
        if i >= 2:
            # 5 % of keypoints get a random pixel position (wrong association)
            bad = rng.random(len(f)) < 0.05
            f.uv_ideal[bad] = rng.uniform([0, 0], [640, 480], (int(bad.sum()), 2))
        loc.process(inp, f)
    ts, T_wc = loc.trajectory_cam()
    truth = Trajectory(ts, np.array([T @ T_BODY_CAM for T in run.T_world_body]))
    a = ate(Trajectory(ts, T_wc), truth, Alignment.SE3)
    assert a.rmse_m < 0.005
    errs = sm.reprojection_errors(sm.projection_factor_ids())
    assert np.percentile(errs, 99) < sm.config.outlier_px


def test_level_free_gauge_takes_height_and_tilt_from_the_floor():
    """With ``prior_level_sigmas`` the first keyframe's prior holds x, y and yaw tight
    and its tilt and height loosely: a level keyframe 1 (planar prior) and the relative
    pose from a keyframe 0 pitched by 0.02 rad and 2 mm low put keyframe 0 there; the
    full prior holds it at the guess."""
    T0_true = np.eye(4)
    T0_true[:3, :3] = gtsam.Rot3.Ry(0.02).matrix()
    T0_true[2, 3] = -0.002
    T1 = planar_pose(0.05, 0.0, 0.0)
    T_01 = np.linalg.inv(T0_true) @ T1
    poses = {}
    for free in (True, False):
        sm = Smoother(CAMERA.K, T_BODY_CAM)
        sm.add_keyframe(0, np.eye(4), prior=True,
                        prior_level_sigmas=(0.5, 0.1) if free else None)
        sm.add_keyframe(1, T1)
        sm.add_between(0, 1, T_01, np.diag([1e-6] * 6))
        sm.add_planar_prior(1, T1, 1e-3, 1e-3)
        sm.update()
        poses[free] = sm.pose(0)
    # The free axes are the body's own: its z tilts with it (x moves by 2 mm * 0.02).
    np.testing.assert_allclose(poses[True], T0_true, atol=5e-5)
    np.testing.assert_allclose(poses[False], np.eye(4), atol=5e-4)  # prior 1e-4, the rest 1e-3


def test_localizer_frees_the_gauge_level_only_with_planar_priors():
    run = make_run(3, seed=1)
    rng = np.random.default_rng(0)
    for planar, free, expect_free in ((0.001, True, True), (None, True, False),
                                      (0.001, False, False)):
        cfg = LocalizerConfig(planar=PlanarConfig(sigma_z_m=planar, gauge_level_free=free))
        sm = Smoother(CAMERA.K, T_BODY_CAM, cfg.backend)
        loc = Localizer(CAMERA, T_BODY_CAM, NOISE, cfg, smoother=sm)
        loc.process(run.inputs[0], run.features(0, rng))
        (prior,) = sm.factors(FactorKind.PRIOR)
        sigmas = prior.noiseModel().sigmas()
        level = [cfg.planar.sigma_tilt_rad] * 2 + [cfg.planar.sigma_z_m or 0.0]
        assert np.allclose(sigmas[[0, 1, 5]], level) == expect_free, (planar, free)
        assert (sigmas[[2, 3, 4]] <= 1e-4).all()
        if not expect_free:
            assert (sigmas <= 1e-4).all()


def test_smoother_rebuilds_instead_of_crashing():
    """A landmark placed behind the camera would make iSAM2 throw; the smoother survives."""
    sm = Smoother(CAMERA.K, T_BODY_CAM)
    sm.add_keyframe(0, np.eye(4), prior=True)
    sm.add_keyframe(1, planar_pose(0.05, 0, 0))
    cov = np.diag([1e-6] * 3 + [1e-6] * 3)
    sm.add_between(0, 1, planar_pose(0.05, 0, 0), cov)
    # a point behind both cameras, observed twice
    sm.add_landmark(0, np.array([-1.0, 0.0, 0.05]), [(0, np.array([320.0, 240.0])),
                                                    (1, np.array([321.0, 240.0]))])
    sm.update()
    assert np.allclose(sm.pose(1)[:3, 3], [0.05, 0, 0], atol=1e-3)


def test_partial_estimate_refresh_matches_full_solution():
    """Between full refreshes, the variables of the recent keyframes hold exactly
    iSAM2's current solution; older ones may lag; any whole-graph query refreshes all."""
    run = make_run(24, seed=3)
    rng = np.random.default_rng(7)
    backend = BackendConfig(full_estimate_every=1000, estimate_window_keyframes=4)
    sm = Smoother(CAMERA.K, T_BODY_CAM, backend)
    loc = Localizer(CAMERA, T_BODY_CAM, NOISE, LocalizerConfig(backend=backend), smoother=sm)
    for i, inp in enumerate(run.inputs):
        loc.process(inp, run.features(i, rng))
    assert sm.stats().estimate_partial
    before = {kf: sm.pose(kf) for kf in sm.keyframes}
    ids = sorted(sm.landmarks | sm.retired)
    assert len(ids) > 50 and sm.has_scale(0) and sm.has_bias(0)  # 1-vectors in the graph
    P_before = sm.landmark_positions(ids)
    kfs, poses = sm.trajectory()  # the whole solution
    assert not sm.stats().estimate_partial
    full = dict(zip(kfs, poses, strict=True))
    assert kfs == sm.keyframes
    for kf in sm.keyframes[-4:]:
        np.testing.assert_allclose(before[kf], full[kf], atol=1e-12)
    lag = max(np.abs(before[kf] - full[kf]).max() for kf in sm.keyframes[:-4])
    assert lag > 0.0  # the old poses were not refreshed (else the test shows nothing)
    # ... and the landmarks' bulk read (numpy mirror) with them, retired ones included
    P_full = sm.landmark_positions(ids)
    assert np.abs(P_before - P_full).max() > 0.0
    sm.refresh(force=True)
    np.testing.assert_array_equal(sm.landmark_positions(ids), P_full)
    for kf in sm.keyframes:
        np.testing.assert_array_equal(sm.pose(kf), full[kf])


def test_recent_map_points_are_current_without_a_full_refresh():
    """The local map's points (what the planner's map cue reads) hold iSAM2's current
    solution, without forcing the whole estimate to be recomputed."""
    run = make_run(16, seed=3)
    rng = np.random.default_rng(7)
    backend = BackendConfig(full_estimate_every=1000)
    sm = Smoother(CAMERA.K, T_BODY_CAM, backend)
    loc = Localizer(CAMERA, T_BODY_CAM, NOISE, LocalizerConfig(backend=backend), smoother=sm)
    for i, inp in enumerate(run.inputs):
        loc.process(inp, run.features(i, rng))
    ids, P, n_obs = loc.local_map()
    assert sm.stats().estimate_partial  # no full refresh was forced
    assert ids.size > 50 and P.shape == (ids.size, 3)
    assert set(ids.tolist()) < sm.landmarks  # older keyframes' points are left out
    sm.refresh(force=True)
    np.testing.assert_allclose(P, sm.landmark_positions(ids), atol=1e-9)  # metres
    obs_lm, _, _ = sm.observations()
    assert n_obs.tolist() == np.bincount(obs_lm, minlength=ids.max() + 1)[ids].tolist()
    assert n_obs.min() >= 2


def test_ordering_keeps_recent_poses_and_calibration_at_the_top():
    """The elimination-order groups of an update: new poses last (2), the recent
    keyframes' poses and the current odometry calibration variables before them (1)."""
    from gtsam.symbol_shorthand import B, S

    policy = IsamPolicy(BackendConfig(ordering_window_keyframes=3))
    for blk in range(3):
        policy.add_calibration_block(blk)
    new = gtsam.Values()
    new.insert(X(6), gtsam.Pose3(planar_pose(0.3, 0.0, 0.0)))
    calibration = policy.calibration_keys(lambda key: True)
    assert calibration == [S(1), B(1), S(2), B(2)]
    groups = policy.ordering_groups(new, gtsam.NonlinearFactorGraph(), list(range(7)),
                                    calibration)
    expected = {X(6): 2, X(3): 1, X(4): 1, X(5): 1,
                S(1): 1, S(2): 1, B(1): 1, B(2): 1}
    assert groups.size() == len(expected)
    for key, group in expected.items():
        assert groups.at(key) == group
    # calibration keys that do not exist are left out
    assert policy.calibration_keys(lambda key: key != S(2)) == [S(1), B(1), B(2)]


def test_outlier_limit_grows_with_the_pyramid_level():
    """A 5-8.6 px reprojection error is an outlier for a level-0 keypoint (limit 5 px)
    but not for a level-3 one (5 * 1.2**3 = 8.6 px)."""
    from sgnav.frontend.triangulation import project

    sm = Smoother(CAMERA.K, T_BODY_CAM)
    poses = [np.eye(4), planar_pose(0.05, 0.0, 0.0), planar_pose(0.1, 0.0, 0.0)]
    for kf, T in enumerate(poses):
        sm.add_keyframe(kf, T, prior=True)
    p = np.array([0.6, 0.05, 0.0])
    for lm, level in enumerate((0, 3)):
        obs = []
        for kf, T in enumerate(poses):
            uv, _ = project(CAMERA.K, np.linalg.inv(T @ T_BODY_CAM), p[None])
            obs.append((kf, uv[0] + (np.array([8.0, 0.0]) if kf == 1 else 0.0), level))
        sm.add_landmark(lm, p, obs)
    fids = sm.projection_factor_ids(kf=1)
    sm.update()  # checks the recent factors and drops the outliers
    # the poses are held by priors; the landmark keeps most of the error on keyframe 1
    errs = sm.reprojection_errors(fids)
    assert np.all((errs > 5.0) & (errs < 8.6)), errs
    assert sm.projection_factor_ids(kf=1) == fids[1:]  # the level-0 one is gone
    assert sm.observation_counts([0, 1]).tolist() == [2, 3]


def test_parallax_is_the_angle_the_observing_cameras_subtend():
    """A point 1 m ahead seen from cameras 0.1 m apart sideways subtends 2 atan(0.05),
    and their baseline is 0.1 m; a retired point (no observations left) has neither."""
    sm = Smoother(CAMERA.K, T_BODY_CAM)
    poses = [planar_pose(0.0, 0.05, 0.0), planar_pose(0.0, -0.05, 0.0)]
    for kf, T in enumerate(poses):
        sm.add_keyframe(kf, T, prior=True)
    cam0 = (poses[0] @ T_BODY_CAM)[:3, 3]
    p = np.array([cam0[0] + 1.0, 0.0, cam0[2]])
    from sgnav.frontend.triangulation import project

    obs = [(kf, project(CAMERA.K, np.linalg.inv(T @ T_BODY_CAM), p[None])[0][0])
           for kf, T in enumerate(poses)]
    sm.add_landmark(0, p, obs)
    sm.add_landmark(1, p, obs)
    sm.update()
    parallax, baseline = sm.observation_geometry([0, 1])
    assert parallax == pytest.approx([2 * np.arctan(0.05)] * 2, rel=1e-6)
    assert baseline == pytest.approx([0.1, 0.1], abs=1e-6)
    assert sm.merge_landmark(0, 1) == 0  # 1 is retired: it has no observations left
    parallax, baseline = sm.observation_geometry([0, 1])
    assert parallax.tolist() == [pytest.approx(2 * np.arctan(0.05)), 0.0]
    assert baseline.tolist() == [pytest.approx(0.1, abs=1e-6), 0.0]


def test_a_lost_frames_keyframe_does_not_count_for_a_points_parallax():
    """A frame that cannot be tracked (its 400 keypoints mostly points the map does
    not hold) still becomes a keyframe, posed by odometry, with new landmarks; asked for
    tracked keyframes only, a landmark's parallax and baseline come from the first and
    last tracked keyframes that observe it (by the observations and the trajectory), so
    one seen by the lost keyframe and one other has none."""
    run = make_run(14, seed=3)
    loc = Localizer(CAMERA, T_BODY_CAM, NOISE)
    rng = np.random.default_rng(0)
    lost_frame = 7
    for i in range(14):
        if i == lost_frame:
            strength = run.strength.copy()
            run.strength[:] = np.random.default_rng(1).random(len(strength))
            feats = run.features(i, rng, n=400, pixel_sigma=0.3)
            run.strength[:] = strength
        else:
            feats = run.features(i, rng, pixel_sigma=0.3)
        assert loc.process(run.inputs[i], feats).tracked == (i != lost_frame)
    (lms,) = [lm[lm >= 0] for frame, lm in loc.keyframe_landmark_ids() if frame == lost_frame]
    assert lms.size >= 2
    _, T_wc = loc.trajectory_cam()
    obs = loc.observations()
    ids = [int(lm) for lm in lms]
    parallax, baseline = loc.observation_geometry(ids, tracked_only=True)
    every_parallax, _ = loc.observation_geometry(ids)
    positions = dict(zip(*loc.map(), strict=True))
    for n, lm in enumerate(ids):
        frames = sorted(int(f) for f in obs.frames[obs.landmark_ids == lm] if f != lost_frame)
        if len(frames) < 2:
            assert parallax[n] == 0.0 and baseline[n] == 0.0
            continue
        c0, c1 = T_wc[frames[0], :3, 3], T_wc[frames[-1], :3, 3]
        a, b = c0 - positions[lm], c1 - positions[lm]
        angle = np.arccos(a @ b / np.linalg.norm(a) / np.linalg.norm(b))
        assert parallax[n] == pytest.approx(angle, rel=1e-6)
        assert baseline[n] == pytest.approx(np.linalg.norm(c1 - c0), rel=1e-6)
    assert np.any(parallax != every_parallax)


def test_an_update_of_two_poses_alone_is_solved():
    """A manoeuvre frame that brings no landmark (its partner frame was snow) adds one
    pose tied to the first by known motion: the ordering groups must not ask CCOLAMD
    for more groups than it has variables (it failed with "given ordering contains
    variables that are not involved in the factor graph")."""
    sm = Smoother(CAMERA.K, T_BODY_CAM)
    sm.add_keyframe(0, np.eye(4), prior=True)
    sm.update()
    T_01 = planar_pose(0.0, 0.03, 0.05)
    sm.add_keyframe(1, T_01)
    sm.add_between(0, 1, T_01, np.diag([1e-4] * 3 + [1e-6] * 3))
    sm.update()
    assert np.allclose(sm.pose(1), T_01, atol=1e-6)


def test_windowed_relinearization_holds_only_old_variables():
    """On relinearization steps that are not full ones, the keys held at their
    linearization point are exactly the old ones: the landmarks, poses and calibration
    blocks outside the window of recent keyframes' factors."""
    from gtsam.symbol_shorthand import B, L, S

    policy = IsamPolicy(BackendConfig(relinearize_skip=2, full_relinearization_every=3,
                                      relinearize_window_keyframes=4))
    for blk in range(3):
        policy.add_calibration_block(blk)
    keyframes = list(range(10))
    # keyframe k: odometry to k - 1, landmarks 3k .. 3k + 5 (each seen by two keyframes)
    keys = {kf: {X(kf), X(max(kf - 1, 0))} | {L(j) for j in range(3 * kf, 3 * kf + 6)}
            for kf in keyframes}
    known = np.arange(3 * 9 + 6, dtype=np.int64)
    held = {}
    for step in range(1, 7):
        out = policy.no_relin_keys(step, keyframes, lambda kf: keys[kf], known)
        held[step] = None if out is None else set(_key_list(out))
    assert held[1] is None and held[3] is None and held[5] is None  # no relinearization
    assert held[6] is None  # the full step (third relinearization)
    # window: keyframes 6-9, whose factors reach X(5) and L(18) .. L(32)
    expected = ({L(j) for j in range(18)} | {X(kf) for kf in range(5)} | {S(0), B(0)})
    assert held[2] == held[4] == expected


def _key_list(keys: gtsam.KeyList) -> list[int]:
    out = []
    copy = gtsam.KeyList(keys)
    while not copy.empty():
        out.append(copy.front())
        copy.pop_front()
    return out


def _three_keyframes(sm: Smoother) -> list[np.ndarray]:
    poses = [planar_pose(0.04 * k, 0.01 * k, 0.05 * k) for k in range(3)]
    for kf, T in enumerate(poses):
        sm.add_keyframe(kf, T, prior=True)
    return poses


def _pixel(T_world_body: np.ndarray, p: np.ndarray) -> np.ndarray:
    from sgnav.frontend.triangulation import project

    uv, _ = project(CAMERA.K, np.linalg.inv(T_world_body @ T_BODY_CAM), p[None])
    return uv[0]


def test_a_merged_duplicate_landmark_solves_as_one():
    """Landmark 1 is landmark 0 seen again (keyframes 1 and 2; 0 was seen in 0 and 1):
    merged, landmark 0 gets keyframe 2's observation (keyframe 1's is one it has), 1 is
    retired, and the batch solution is that of the graph with one landmark seen in all
    three keyframes."""
    from sgnav.errors import LocalizationError

    rng = np.random.default_rng(5)
    points = np.c_[rng.uniform(0.3, 0.6, 6), rng.uniform(-0.1, 0.1, 6), rng.uniform(0, 0.1, 6)]
    merged, ref = Smoother(CAMERA.K, T_BODY_CAM), Smoother(CAMERA.K, T_BODY_CAM)
    poses = _three_keyframes(merged)
    _three_keyframes(ref)
    for j, p in enumerate(points):
        uv = [_pixel(T, p) + rng.normal(0, 0.5, 2) for T in poses]
        guess = p + rng.normal(0, 0.01, 3)
        ref.add_landmark(j, guess, [(0, uv[0]), (1, uv[1]), (2, uv[2])])
        merged.add_landmark(2 * j, guess, [(0, uv[0]), (1, uv[1])])
        merged.add_landmark(2 * j + 1, guess + 0.005, [(1, uv[1]), (2, uv[2])])
    for sm in (merged, ref):
        sm.update()
    for j in range(len(points)):
        assert merged.merge_landmark(2 * j, 2 * j + 1) == 1
    with pytest.raises(LocalizationError):
        merged.merge_landmark(0, 1)
    assert merged.landmarks == {2 * j for j in range(len(points))}
    assert list(merged.observation_counts(sorted(merged.landmarks))) == [3] * len(points)
    merged.optimize_batch()
    ref.optimize_batch()
    assert np.allclose(merged.landmark_positions(sorted(merged.landmarks)),
                       ref.landmark_positions(list(range(len(points)))), atol=1e-7)


def test_reassociation_finds_points_again_and_keeps_them_apart():
    """On the synthetic run (where each keypoint's point is known), the online pass
    leaves points mapped twice and keypoints of mapped points unused. Re-association
    adds observations and merges duplicates, and mixes no points: every descriptor is
    given to two points (a repeated texture), so that only the geometry tells them apart."""
    import collections

    run = make_run(40, seed=2)
    half = len(run.descriptors) // 2
    run.descriptors[half:2 * half] = run.descriptors[:half]
    rng = np.random.default_rng(102)
    sm = Smoother(CAMERA.K, T_BODY_CAM)
    loc = Localizer(CAMERA, T_BODY_CAM, NOISE, smoother=sm)
    point_of = {}
    for i, inp in enumerate(run.inputs):
        feats, idx = run.features_of_points(i, rng)
        loc.process(inp, feats)
        point_of[inp.index] = idx

    def census() -> tuple[int, int, int]:
        """(observations, landmarks of more than one point, landmarks beyond one per
        point) over the graph's landmarks."""
        points: dict[int, set[int]] = collections.defaultdict(set)
        n_obs = 0
        for frame, lm_of_kp in loc.keyframe_landmark_ids():
            for kp in np.nonzero(lm_of_kp >= 0)[0]:
                lm = int(lm_of_kp[kp])
                if lm in sm.landmarks:
                    points[lm].add(int(point_of[frame][kp]))
                    n_obs += 1
        mixed = sum(len(p) > 1 for p in points.values())
        return n_obs, mixed, len(points) - len(set().union(*points.values()))

    sm.flush()
    obs0, mixed0, extra0 = census()
    found = loc.reassociate()
    obs1, mixed1, extra1 = census()
    assert mixed1 <= mixed0 <= 2, (mixed0, mixed1)
    assert extra0 > 100, extra0
    # each merge leaves one landmark fewer for the same points
    assert found["merged_landmarks"] == extra0 - extra1 > 0.3 * extra0, found
    # a merge drops the observation in a keyframe that sees both
    assert 0.2 * obs0 < obs1 - obs0 <= found["reassociated_observations"], (obs0, obs1)


def test_an_indeterminate_keyframe_is_held_near_its_guess_and_reported():
    """Two keyframes seen only monocularly (no odometry): the second one's distance from
    the first is unobservable. The update recovers instead of raising: the variable
    GTSAM names gets a weak prior, the solve goes on, and the recovery is listed."""
    rng = np.random.default_rng(0)
    sm = Smoother(CAMERA.K, T_BODY_CAM, BackendConfig())
    T_world_body = [np.eye(4), planar_pose(0.05, 0.0, 0.0)]
    sm.add_keyframe(0, T_world_body[0], prior=True)
    sm.add_keyframe(1, T_world_body[1])
    for lm in range(30):
        p = np.array([rng.uniform(0.3, 1.0), rng.uniform(-0.2, 0.2), rng.uniform(0.0, 0.2)])
        obs = []
        for kf, T in enumerate(T_world_body):
            pc = np.linalg.inv(T @ T_BODY_CAM) @ np.r_[p, 1.0]
            obs.append((kf, CAMERA.K[:2, :2] @ (pc[:2] / pc[2]) + CAMERA.K[:2, 2]))
        sm.add_landmark(lm, p, obs)
    stats = sm.update()
    assert stats.rebuilt
    assert [(r.symbol, r.action, r.solve) for r in sm.recoveries()] == [("x1", "prior", "isam2")]
    assert np.abs(sm.pose(1) - T_world_body[1]).max() < 1e-6
    info = sm.optimize_batch()
    assert info["error_round1"] <= info["error_start"] + 1e-9
