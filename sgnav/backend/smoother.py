"""The factor graph over keyframes and landmarks, solved by iSAM2 (online) or
Levenberg-Marquardt (batch).

Conventions: variable ``X(k)`` is ``T_world_body`` of keyframe k (GTSAM Pose3); ``L(j)``
is landmark j in the world frame (m). Projection factors use ``body_P_sensor =
T_body_cam`` and the *undistorted* pixel measurements of the front end with a
``Cal3_S2`` of the same K, so any OpenCV distortion model is handled once, at the front
end. Pose3 sigmas are rotation first (rad, rad, rad, m, m, m).

Bookkeeping follows GTSAM's idiom: each ``update`` passes only the new factors and
values; factor indices are tracked from ``getNewFactorsIndices()`` so that outlier
factors can be removed with ``removeFactorIndices``; a landmark left with fewer than two
good observations is retired (all its factors removed, a weak prior keeps the variable
determined). If iSAM2 still throws, the smoother rebuilds itself from the last good
estimate instead of crashing.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, L, S, X
from numpy.typing import NDArray

from sgnav.arrays import grown
from sgnav.errors import LocalizationError

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class BackendConfig:
    """Back-end settings. Pixels are undistorted pixels of the front end."""

    # 2 px: a weighting of vision against the odometry and the floor, not the
    # keypoints' scatter (0.5 px RMS per axis about a landmark refitted at the true
    # poses in the simulator). At 1 px the graph's optimum lay further from the truth
    # than iSAM2's partial solution (LM worse on 18 of 22 field logs; iSAM2
    # relinearizing every variable at every update worse too; docs/localization.md).
    # The observations of a track are counted as independent and are nearly so: lag-1
    # correlation of those residuals -0.11 to -0.13 against -0.18 to -0.21 for
    # independent noise on the same tracks (paper and turns seed 0, field seed 102), too
    # little to account for the factor of two. Summed ATE of
    # tools/eval_localization.py, 1 px -> 2 px: 156.6 -> 148.2 mm over 52 runs (the 23
    # of earlier sessions and 29 others), 84.1 -> 78.9 over 33 runs not used to choose
    # it (simulator seeds 6-8, 18 field logs); --solver batch 143.4 over the 52, now
    # below iSAM2's. The Huber threshold (huber_k sigmas) widens with it.
    pixel_sigma_px: float = 2.0
    # A keypoint found at pyramid level o is located to pixel_sigma_px * f**o (ORB's
    # scale factor f): coarser levels carry less information, as in ORB-SLAM.
    # None: every observation gets pixel_sigma_px.
    level_sigma_factor: float | None = 1.2
    huber_k: float = 1.345
    # reprojection error above which a factor is removed (level 0; scaled as the sigma)
    outlier_px: float = 5.0
    min_depth_m: float = 0.01
    max_depth_m: float = 50.0
    relinearize_threshold: float = 0.01  # m and rad (0.1 is far too coarse at 5 cm a cycle)
    relinearize_skip: int = 10
    # Check for relinearization only from the root down, through cliques that need it
    # (iSAM2's enablePartialRelinearizationCheck). The full check every
    # relinearize_skip updates relinearized 400-900 variables at once on
    # tools/bench_slam.py's run: those updates took 69 ms (median; 13 ms for the others)
    # and set the update p95 (90 ms); with the partial check 18 ms, p95 28 ms. Off: the
    # ATE changed by more than the noise of small perturbations on the noisy camera
    # (seed 0, mm: paper 2.38 -> 2.05, loop 7.62 -> 7.66, turns 1.97 -> 2.35, straight
    # 8.72 -> 7.79, paper with --camera-noise rf 4.26 -> 5.54).
    partial_relinearization_check: bool = False
    # Every full_relinearization_every-th relinearization step considers all variables;
    # the others only those of the last relinearize_window_keyframes keyframes (the older
    # ones are held at their linearization point: iSAM2's noRelinKeys). 1: always all.
    # Relinearizing old variables re-eliminates their long paths to the root: on
    # tools/bench_slam.py's run those steps took 69 ms (median; the others 13 ms) and
    # set the update p95; with 5 and 10, 29 ms (one step in five still 200 ms), update
    # p95 90 -> 49 ms. ATE (mm) seed 0: paper 2.38 -> 2.33, loop 7.62 -> 7.61, turns
    # 1.97 -> 1.92, straight 8.72 -> 8.58, paper rf 4.26 -> 3.94; seed 1: paper 5.51 ->
    # 5.99, turns 7.96 -> 8.23, loop 5.46 -> 5.47; the bench run 17.62 -> 17.72.
    full_relinearization_every: int = 5
    relinearize_window_keyframes: int = 10
    prior_sigma_rot_rad: float = 1e-4
    prior_sigma_trans_m: float = 1e-4
    retired_landmark_sigma_m: float = 10.0
    check_window_keyframes: int = 8  # keyframes whose factors are checked after update
    # recent poses kept at the top of the Bayes tree (see Smoother._ordering_groups)
    ordering_window_keyframes: int = 12
    # After an update, the estimate is refreshed for the variables of the last
    # estimate_window_keyframes keyframes only (their poses, landmarks, odometry
    # calibration), and in full every full_estimate_every updates and before any
    # whole-graph query. The front end's local map must lie within the window.
    estimate_window_keyframes: int = 10
    # 50: with the full relinearization steps (every relinearize_skip *
    # full_relinearization_every updates), so that the two costly updates coincide
    # (a full refresh is 25-30 ms at 14k landmarks). Every 10 or every 50 gave the same
    # results on the eight simulator runs checked and the bench run.
    full_estimate_every: int = 50
    # The calibrated odometry factor (a Python CustomFactor: speed scale and turn bias)
    # enters the graph linearized at its variables' current values, as a
    # LinearContainerFactor (first order about that point; the variables move by
    # millimetres and tenths of a degree from there). The CustomFactor itself is
    # evaluated through a copy of every value in the graph, each time iSAM2
    # linearizes it: on tools/bench_slam.py's run that copy was half the update time
    # and grew with the map (iSAM2's update call alone, one thread: median 14.2 -> 6.3
    # ms, 3.6 -> 6.7 ms from the first 50 updates to the last 50 against 4.3 -> 16.2
    # before; p95 30.7 -> 22.2; the run's ATE 8.41 -> 8.58 mm). Summed ATE of
    # tools/eval_localization.py over 85 runs 221.6 -> 219.5 mm (better on 42, worse
    # on 40), Sim(3) 132.9 -> 132.4.
    linearized_odometry: bool = True


@dataclass
class _Factor:
    kind: str  # "proj", "between", "prior", "lm_prior"
    factor: object
    keys: tuple[int, ...]
    lm: int = -1
    kf: int = -1
    uv: FloatArray | None = None
    level: int = 0  # pyramid level of a projection factor's keypoint
    isam_index: int = -1
    active: bool = True
    # the exact factor that ``factor`` linearizes (a calibrated odometry factor as a
    # LinearContainerFactor), which the batch solve linearizes afresh each round
    exact: object = None


@dataclass
class UpdateStats:
    update_ms: float = 0.0
    removed_factors: int = 0
    retired_landmarks: int = 0
    rebuilt: bool = False


@dataclass
class _Pending:
    graph: gtsam.NonlinearFactorGraph = field(default_factory=gtsam.NonlinearFactorGraph)
    values: gtsam.Values = field(default_factory=gtsam.Values)
    factor_ids: list[int] = field(default_factory=list)
    remove: list[int] = field(default_factory=list)


class Smoother:
    """Keyframe poses and landmarks in an iSAM2 graph.

    K: (3,3) pinhole matrix of the undistorted pixels. T_body_cam: (4,4).
    """

    def __init__(self, K: FloatArray, T_body_cam: FloatArray,
                 config: BackendConfig | None = None):
        self.config = config or BackendConfig()
        self.calibration = gtsam.Cal3_S2(K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2])
        self.body_P_cam = gtsam.Pose3(T_body_cam)
        self.T_body_cam = np.asarray(T_body_cam, dtype=float)
        self.T_cam_body = np.linalg.inv(self.T_body_cam)
        c = self.config
        self._pixel_noise: dict[int, gtsam.noiseModel.Base] = {}
        self._prior_noise = gtsam.noiseModel.Diagonal.Sigmas(
            np.array([c.prior_sigma_rot_rad] * 3 + [c.prior_sigma_trans_m] * 3)
        )
        self._retired_noise = gtsam.noiseModel.Isotropic.Sigma(3, c.retired_landmark_sigma_m)
        self._isam = self._new_isam()
        self._factors: list[_Factor] = []
        self._by_isam_index: dict[int, int] = {}
        self._pending = _Pending()
        self._estimate = gtsam.Values()
        # Landmark positions of the estimate, mirrored in numpy for bulk reads (the
        # front end reads hundreds a frame): row j is L(j), valid where _lm_known.
        self._lm_xyz = np.zeros((0, 3))
        self._lm_known = np.zeros(0, dtype=bool)
        self._lm_active = np.zeros(0, dtype=bool)  # in self.landmarks (not retired)
        self.keyframes: list[int] = []
        self._kf_set: set[int] = set()
        self.landmarks: set[int] = set()
        self.retired: set[int] = set()
        self._lm_factors: dict[int, list[int]] = {}
        self._kf_factors: dict[int, list[int]] = {}
        self._kf_keys: dict[int, set[int]] = {}  # keys of the factors on each X(kf)
        self._kf_proj: dict[int, list[int]] = {}  # projection factors of each keyframe
        # Per factor id, for bulk reads of projection factors (the outlier check reads
        # over a thousand an update): keyframe, landmark, measured uv, pyramid level.
        self._f_kf = np.zeros(0, dtype=np.int64)
        self._f_lm = np.zeros(0, dtype=np.int64)
        self._f_uv = np.zeros((0, 2))
        self._f_level = np.zeros(0, dtype=np.int64)
        self._calibration_blocks: list[int] = []  # blocks with S or B variables
        self._updates = 0
        self._isam_updates = 0  # update calls on the current ISAM2 (its relinearize count)
        self._estimate_stale = False  # older variables not refreshed since an update

    def _new_isam(self) -> gtsam.ISAM2:
        c = self.config
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(c.relinearize_threshold)
        params.relinearizeSkip = c.relinearize_skip
        params.enablePartialRelinearizationCheck = c.partial_relinearization_check
        params.setFactorization("CHOLESKY")
        self._isam_updates = 0
        return gtsam.ISAM2(params)

    def _no_relin_keys(self) -> gtsam.KeyList | None:
        """Keys iSAM2 must not relinearize in the coming update: None but on the
        relinearization steps that leave the old variables alone (see
        ``full_relinearization_every``)."""
        c = self.config
        step = self._isam_updates + 1  # iSAM2 counts this update before deciding
        if c.full_relinearization_every <= 1 or step % c.relinearize_skip:
            return None
        if (step // c.relinearize_skip) % c.full_relinearization_every == 0:
            return None
        recent_kfs = self.keyframes[-c.relinearize_window_keyframes:]
        recent: set[int] = set()
        for kf in recent_kfs:
            recent.update(self._kf_keys.get(kf, ()))
        recent_lms = np.array([k & _INDEX_MASK for k in recent if k >> _CHR_SHIFT == _L_CHR],
                              dtype=np.int64)
        old_lms = np.setdiff1d(np.nonzero(self._lm_known)[0], recent_lms)
        keys = gtsam.utilities.createKeyList("l", old_lms.astype(float))
        first_recent = recent_kfs[0] if recent_kfs else 0
        older = [X(kf) for kf in self.keyframes if kf < first_recent]
        older += [key for block in self._calibration_blocks[:-2] for key in (S(block), B(block))]
        for key in older:
            if key not in recent:  # e.g. the pose an odometry factor ties to the window
                keys.push_back(key)
        return keys

    # -- building the graph --------------------------------------------------------------
    def _add(self, f: _Factor) -> int:
        fid = len(self._factors)
        self._factors.append(f)
        self._pending.graph.add(f.factor)
        self._pending.factor_ids.append(fid)
        if f.kind == "proj":
            self._store_projection(fid, f)
        if f.lm >= 0:
            self._lm_factors.setdefault(f.lm, []).append(fid)
        for k in f.keys:
            if k >> _CHR_SHIFT == _X_CHR:
                kf = k & _INDEX_MASK
                self._kf_factors.setdefault(kf, []).append(fid)
                self._kf_keys.setdefault(kf, set()).update(f.keys)
        return fid

    def _store_projection(self, fid: int, f: _Factor) -> None:
        self._f_kf = grown(self._f_kf, fid, 4096, -1)
        self._f_lm = grown(self._f_lm, fid, 4096, -1)
        self._f_uv = grown(self._f_uv, fid, 4096)
        self._f_level = grown(self._f_level, fid, 4096)
        self._f_kf[fid] = f.kf
        self._f_lm[fid] = f.lm
        self._f_uv[fid] = f.uv
        self._f_level[fid] = f.level
        self._kf_proj.setdefault(f.kf, []).append(fid)

    def add_keyframe(self, kf: int, T_world_body_guess: FloatArray, prior: bool = False,
                     prior_level_sigmas: tuple[float, float] | None = None) -> None:
        """A new pose variable X(kf) initialised at ``T_world_body_guess`` (4,4).

        ``prior``: held at the guess (the gauge). ``prior_level_sigmas`` (tilt rad,
        height m): only its x, y and yaw are held; roll, pitch and height only this
        loosely (a body standing on the floor that defines the world's z = 0: the planar
        prior's sigmas), so that the other factors measure them.
        """
        if kf in self._kf_set:
            raise LocalizationError(f"keyframe {kf} exists already")
        pose = gtsam.Pose3(_orthonormal(T_world_body_guess))
        self._pending.values.insert(X(kf), pose)
        self.keyframes.append(kf)
        self._kf_set.add(kf)
        if prior:
            noise = self._prior_noise
            if prior_level_sigmas is not None:
                tilt, height = prior_level_sigmas
                c = self.config
                noise = gtsam.noiseModel.Diagonal.Sigmas(np.array(
                    [tilt, tilt, c.prior_sigma_rot_rad] + [c.prior_sigma_trans_m] * 2 + [height]))
            self._add(_Factor("prior", gtsam.PriorFactorPose3(X(kf), pose, noise),
                              (X(kf),), kf=kf))

    def add_between(self, kf_a: int, kf_b: int, T_a_b: FloatArray, cov6: FloatArray) -> None:
        """Relative body pose X(a)^-1 X(b) = T_a_b with covariance (6,6), rotation first."""
        noise = gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov6, dtype=float))
        factor = gtsam.BetweenFactorPose3(X(kf_a), X(kf_b), gtsam.Pose3(_orthonormal(T_a_b)),
                                          noise)
        self._add(_Factor("between", factor, (X(kf_a), X(kf_b))))

    def add_scale_variable(self, k: int, prior_sigma: float, prev: int | None = None,
                           random_walk_sigma: float = 0.0, guess: float = 1.0) -> None:
        """Odometry speed-scale variable S(k) (a 1-vector): a weak prior at 1 for the
        first, a random walk from S(prev) for later ones (the scale varies slowly)."""
        key = S(k)
        if k not in self._calibration_blocks:
            self._calibration_blocks.append(k)
        self._pending.values.insert(key, np.array([guess]))
        if prev is None:
            f = gtsam.PriorFactorVector(key, np.array([1.0]),
                                        gtsam.noiseModel.Isotropic.Sigma(1, prior_sigma))
            self._add(_Factor("scale_prior", f, (key,)))
        else:
            f = gtsam.BetweenFactorVector(S(prev), key, np.array([0.0]),
                                          gtsam.noiseModel.Isotropic.Sigma(1, random_walk_sigma))
            self._add(_Factor("scale_walk", f, (S(prev), key)))

    def add_bias_variable(self, k: int, prior_sigma_rps: float, prev: int | None = None,
                          random_walk_sigma_rps: float = 0.0, guess_rps: float = 0.0) -> None:
        """Odometry turn-rate bias variable B(k) (a 1-vector, rad/s): a weak prior at 0
        for the first, a random walk from B(prev) for later ones."""
        key = B(k)
        if k not in self._calibration_blocks:
            self._calibration_blocks.append(k)
        self._pending.values.insert(key, np.array([guess_rps]))
        if prev is None:
            f = gtsam.PriorFactorVector(key, np.array([0.0]),
                                        gtsam.noiseModel.Isotropic.Sigma(1, prior_sigma_rps))
            self._add(_Factor("bias_prior", f, (key,)))
        else:
            f = gtsam.BetweenFactorVector(B(prev), key, np.array([0.0]),
                                          gtsam.noiseModel.Isotropic.Sigma(
                                              1, random_walk_sigma_rps))
            self._add(_Factor("bias_walk", f, (B(prev), key)))

    def add_calibrated_between(self, kf_a: int, kf_b: int, scale: int | None,
                               bias: int | None, segments: FloatArray,
                               cov6: FloatArray) -> None:
        """Odometry over ``segments`` (n,3) rows (v_mps, omega_rps, dt_s), its speeds
        multiplied by S(scale) and its turn rates offset by B(bias) (either optional)."""
        from sgnav.backend.calibrated_odometry import calibrated_between_factor

        noise = gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov6, dtype=float))
        ks = S(scale) if scale is not None else None
        kb = B(bias) if bias is not None else None
        factor = calibrated_between_factor(X(kf_a), X(kf_b), ks, kb, segments, noise)
        keys = (X(kf_a), X(kf_b)) + tuple(k for k in (ks, kb) if k is not None)
        if self.config.linearized_odometry:
            self._add(_Factor("between", self._linearized(factor, keys), keys, exact=factor))
        else:
            self._add(_Factor("between", factor, keys))

    def _linearized(self, factor: gtsam.NonlinearFactor, keys: tuple[int, ...],
                    values: gtsam.Values | None = None) -> gtsam.LinearContainerFactor:
        """``factor`` linearized at the current values of its ``keys`` (the pending
        guesses of new variables, the estimate of the others; or ``values``), as a factor
        iSAM2 relinearizes to first order about that point without calling back into
        Python (see ``BackendConfig.linearized_odometry``)."""
        at = gtsam.Values()
        for key in keys:
            if values is not None:
                source = values
            elif self._pending.values.exists(key):
                source = self._pending.values
            else:
                source = self._estimate
            if not source.exists(key):
                raise LocalizationError(f"no value for {gtsam.DefaultKeyFormatter(key)} "
                                        "to linearize the odometry at")
            _copy_value(source, at, key)
        return gtsam.LinearContainerFactor(factor.linearize(at), at)

    def has_bias(self, k: int) -> bool:
        return self._estimate.exists(B(k))

    def bias(self, k: int) -> float:
        """Estimated odometry turn-rate bias B(k) (rad/s; true = odometry + bias)."""
        return float(self._estimate.atVector(B(k))[0])

    def has_scale(self, k: int) -> bool:
        return self._estimate.exists(S(k))

    def scale(self, k: int) -> float:
        """Estimated odometry speed scale S(k) (true speed / odometry speed)."""
        return float(self._estimate.atVector(S(k))[0])

    def add_planar_prior(self, kf: int, T_world_body_guess: FloatArray, sigma_z_m: float,
                         sigma_tilt_rad: float) -> None:
        """The body stands on the floor plane z = 0: its height, roll and pitch are known.

        A PriorFactorPose3 centred on the guess's own x, y and yaw (loose there), so its
        error does not depend on the heading.
        """
        from sgnav.geometry import planar_pose, yaw_of

        T = np.asarray(T_world_body_guess, dtype=float)
        mean = planar_pose(T[0, 3], T[1, 3], yaw_of(T[:3, :3]))
        noise = gtsam.noiseModel.Diagonal.Sigmas(
            np.array([sigma_tilt_rad, sigma_tilt_rad, 1e3, 1e3, 1e3, sigma_z_m]))
        self._add(_Factor("planar", gtsam.PriorFactorPose3(X(kf), gtsam.Pose3(mean), noise),
                          (X(kf),), kf=kf))

    def add_floor_prior(self, lm: int, p_world: FloatArray, sigma_z_m: float,
                        tukey_c: float | None = None) -> None:
        """The landmark lies on the floor (z = 0, within ``sigma_z_m``); x and y free.

        With the camera height fixed by T_body_cam and the planar odometry, floor points
        carry metric scale into the graph at every keyframe, as in monocular road VO.
        ``tukey_c``: a redescending Tukey kernel (cut off at c sigma) instead of Huber,
        so that points that only seemed to lie on the floor stop pulling.
        """
        p = np.array([p_world[0], p_world[1], 0.0])
        noise = gtsam.noiseModel.Robust.Create(
            _floor_kernel(tukey_c),
            gtsam.noiseModel.Diagonal.Sigmas(np.array([1e3, 1e3, sigma_z_m])))
        self._add(_Factor("floor", gtsam.PriorFactorPoint3(L(lm), p, noise), (L(lm),), lm=lm))

    def add_floor_prior_in_keyframe(self, lm: int, kf: int, sigma_z_m: float,
                                    tukey_c: float | None = None) -> None:
        """The landmark lies on the floor under keyframe ``kf``: its height in the body
        frame X(kf) is zero (within ``sigma_z_m``). Unlike ``add_floor_prior`` this holds
        on a road that climbs or banks: the floor is the one the body stands on."""
        from functools import partial

        noise = gtsam.noiseModel.Robust.Create(
            _floor_kernel(tukey_c), gtsam.noiseModel.Isotropic.Sigma(1, sigma_z_m))
        factor = gtsam.CustomFactor(noise, [X(kf), L(lm)], partial(_body_height_error))
        self._add(_Factor("floor", factor, (X(kf), L(lm)), lm=lm))

    def add_landmark(self, lm: int, p_world: FloatArray,
                     observations: list[tuple[int, FloatArray]] | list[
                         tuple[int, FloatArray, int]]) -> None:
        """A landmark with its first (two or more) observations (kf, undistorted uv (2,)
        [, pyramid level])."""
        if len(observations) < 2:
            raise LocalizationError("a landmark enters the graph with two observations")
        self._pending.values.insert(L(lm), np.asarray(p_world, dtype=float))
        self.landmarks.add(lm)
        self._grow_landmark_arrays(lm)
        self._lm_active[lm] = True
        for obs in observations:
            self.add_observation(lm, *obs)

    def _level_ratio(self, level: int | FloatArray) -> float | FloatArray:
        """How many times a level-``level`` keypoint's sigma is the level-0 one (1 when
        level weighting is off)."""
        return (self.config.level_sigma_factor or 1.0) ** np.asarray(level, dtype=float)

    def pixel_noise(self, level: int = 0) -> gtsam.noiseModel.Base:
        """Robust pixel noise of a keypoint from pyramid level ``level``."""
        c = self.config
        level = int(level) if c.level_sigma_factor is not None else 0
        if level not in self._pixel_noise:
            sigma = c.pixel_sigma_px * float(self._level_ratio(level))
            self._pixel_noise[level] = gtsam.noiseModel.Robust.Create(
                gtsam.noiseModel.mEstimator.Huber.Create(c.huber_k),
                gtsam.noiseModel.Isotropic.Sigma(2, sigma))
        return self._pixel_noise[level]

    def add_observation(self, lm: int, kf: int, uv: FloatArray, level: int = 0) -> None:
        """Landmark ``lm`` seen at undistorted ``uv`` (2,) in keyframe ``kf``, by a
        keypoint of pyramid level ``level``."""
        uv = np.asarray(uv, dtype=float).reshape(2)
        factor = gtsam.GenericProjectionFactorCal3_S2(
            uv, self.pixel_noise(level), X(kf), L(lm), self.calibration, self.body_P_cam)
        self._add(_Factor("proj", factor, (X(kf), L(lm)), lm=lm, kf=kf, uv=uv,
                          level=int(level)))

    # -- solving -------------------------------------------------------------------------
    def update(self) -> UpdateStats:
        """Push what is new into iSAM2, then check recent factors and queue outliers for
        removal in the next update."""
        import time

        stats = UpdateStats()
        t0 = time.perf_counter()
        p = self._pending
        self._pending = _Pending()
        try:
            result = self._isam.update(p.graph, p.values, p.remove, self._ordering_groups(p),
                                       self._no_relin_keys())
            self._isam_updates += 1
            for fid, idx in zip(p.factor_ids, result.getNewFactorsIndices(), strict=True):
                self._factors[fid].isam_index = int(idx)
                self._by_isam_index[int(idx)] = fid
            self._updates += 1
            if self._updates % self.config.full_estimate_every == 0:
                self.refresh(force=True)
            else:
                self._refresh_recent(p.values)
        except RuntimeError as err:
            log.warning("iSAM2 update failed (%s); rebuilding from the last estimate",
                        str(err).splitlines()[0])
            self._rebuild(p.values)
            stats.rebuilt = True
        stats.update_ms = (time.perf_counter() - t0) * 1e3
        removed, retired = self._check_recent()
        stats.removed_factors = removed
        stats.retired_landmarks = retired
        return stats

    def _ordering_groups(self, p: _Pending) -> gtsam.KeyGroupMap:
        """Elimination-order constraints for an update: the new poses last (group 2),
        the poses of the recent keyframes just before them (group 1), everything else
        (landmarks, older poses) first.

        iSAM2's default puts every key of the new factors last; a new keyframe's
        projection factors touch hundreds of landmarks, which then all land in one dense
        root clique (300 ms per update at 600 landmarks, measured). Constraining only the
        new poses keeps the root small but lets the ordering of the re-eliminated top
        wander: the update time grew with the run (15 ms at 50 keyframes, 145 ms at 250
        on `tools/bench_slam.py`'s run; 14 -> 173 ms in a synthetic 300-keyframe test).
        Keeping the recent poses at the top, below the new ones, held the synthetic test
        at 6-14 ms. The odometry speed-scale and turn-bias variables of the current and
        the previous block join the recent poses: each ties a block's 20 poses together,
        and left free they dragged old poses into every update (on that run: update
        median 128 -> 45 ms, p95 503 -> 202 ms, ATE 20.9 -> 17.0 mm, same machine load).
        The window should hold a landmark's whole track: on that run a track spans 4
        keyframes (median), 12 at the 95th percentile and at most 14; with 8 keyframes
        14 % of the tracks reached below the top, and the update median was 26-32 ms
        against 18-22 with 12 (three alternating runs of the benchmark each; ATE of the
        runs of tools/eval_localization.py unchanged: 46.5 against 47.0 mm summed).
        """
        new = {key for key in p.values.keys() if key >> _CHR_SHIFT == _X_CHR}
        recent = [kf for kf in self.keyframes[-(self.config.ordering_window_keyframes
                                                + len(new)):] if X(kf) not in new]
        wanted = {key: 2 for key in new}
        wanted.update({X(kf): 1 for kf in recent})
        wanted.update({key: 1 for key in self._current_calibration_keys(p.values)})
        groups = gtsam.KeyGroupMap()
        # CCOLAMD takes group numbers below the number of variables it orders: two poses
        # alone (a manoeuvre frame without landmarks) fail with group 2. Only a tiny
        # update needs the new factors' keys counted.
        if len(wanted) < 3 and len(set(wanted).union(
                *(p.graph.at(i).keys() for i in range(p.graph.size())))) < 3:
            return groups
        for key, group in wanted.items():
            groups.insert2(key, group)
        return groups

    def _current_calibration_keys(self, new_values: gtsam.Values) -> list[int]:
        """The speed-scale and turn-bias keys of the current and the previous block
        that exist (in the estimate or among ``new_values``; either may be off)."""
        return [key for block in self._calibration_blocks[-2:] for key in (S(block), B(block))
                if self._estimate.exists(key) or new_values.exists(key)]

    def refresh(self, force: bool = False) -> None:
        """Bring every variable of the estimate up to date (iSAM2's full solution)."""
        if force or self._estimate_stale:
            self._estimate = self._isam.calculateEstimate()
            self._mirror_landmarks(self._estimate)
            self._estimate_stale = False

    def _grow_landmark_arrays(self, lm: int) -> None:
        self._lm_xyz = grown(self._lm_xyz, lm, 1024)
        self._lm_known = grown(self._lm_known, lm, 1024)
        self._lm_active = grown(self._lm_active, lm, 1024)

    def _store_landmarks(self, ids: NDArray[np.int64], xyz: FloatArray) -> None:
        """Mirror estimated landmark positions (N,3) of landmarks ``ids`` (N,)."""
        if ids.size == 0:
            return
        self._grow_landmark_arrays(int(ids.max()))
        self._lm_xyz[ids] = xyz
        self._lm_known[ids] = True

    def _mirror_landmarks(self, values: gtsam.Values) -> None:
        """Mirror every landmark of ``values``.

        Landmarks are the only Point3 variables, and Values and extractPoint3 both go in
        key order. GTSAM 4.3's extractPoint3 appends a row of garbage per 1-vector value
        (the S and B variables) after the points: only the first rows are read, and the
        last of them is checked against the Values.
        """
        keys = np.array(values.keys(), dtype=np.uint64)
        lm_keys = keys[(keys >> np.uint64(_CHR_SHIFT)) == np.uint64(_L_CHR)]
        if lm_keys.size == 0:
            return
        xyz = gtsam.utilities.extractPoint3(values).reshape(-1, 3)[:lm_keys.size]
        if xyz.shape[0] != lm_keys.size or not np.array_equal(
                xyz[-1], values.atPoint3(int(lm_keys[-1]))):
            raise LocalizationError("extractPoint3 does not list the landmarks in key order")
        self._store_landmarks((lm_keys & np.uint64(_INDEX_MASK)).astype(np.int64), xyz)

    def _refresh_recent(self, new_values: gtsam.Values) -> None:
        """Refresh the estimate of the new variables and of those of the recent
        keyframes only. ``calculateEstimate()`` copies every variable, 14k landmarks at
        300 keyframes (30 ms a call on `tools/bench_slam.py`'s run); the front end reads
        only the local map."""
        keys = set(new_values.keys())
        for kf in self.keyframes[-self.config.estimate_window_keyframes:]:
            keys.update(self._kf_keys.get(kf, ()))
        keys.update(self._current_calibration_keys(new_values))
        fresh = gtsam.Values()
        isam = self._isam
        lm_ids, lm_xyz = [], []
        for key in keys:
            kind = key >> _CHR_SHIFT
            if kind == _L_CHR:  # into the mirror only (see _landmark_position)
                lm_ids.append(key & _INDEX_MASK)
                lm_xyz.append(isam.calculateEstimatePoint3(key))
            elif kind == _X_CHR:
                fresh.insert(key, isam.calculateEstimatePose3(key))
            else:
                fresh.insert(key, isam.calculateEstimateVector(key))
        self._estimate.insert_or_assign(fresh)
        self._store_landmarks(np.array(lm_ids, dtype=np.int64),
                              np.array(lm_xyz, dtype=float).reshape(-1, 3))
        self._estimate_stale = True

    def _active_graph(self, relinearize_at: gtsam.Values | None = None
                      ) -> tuple[gtsam.NonlinearFactorGraph, list[int]]:
        """The active factors and their ids; with ``relinearize_at``, the factors kept
        linearized (``_Factor.exact``) linearized again at those values."""
        graph = gtsam.NonlinearFactorGraph()
        ids = []
        for fid, f in enumerate(self._factors):
            if f.active:
                if relinearize_at is not None and f.exact is not None:
                    graph.add(self._linearized(f.exact, f.keys, relinearize_at))
                else:
                    graph.add(f.factor)
                ids.append(fid)
        return graph, ids

    def _rebuild(self, new_values: gtsam.Values) -> None:
        values = gtsam.Values(self._estimate)
        for lm in np.nonzero(self._lm_known)[0].tolist():
            if values.exists(L(lm)):
                values.update(L(lm), self._lm_xyz[lm])
            else:
                values.insert(L(lm), self._lm_xyz[lm])
        for key in new_values.keys():
            if not values.exists(key):
                _copy_value(new_values, values, key)
        # Drop landmarks that are behind any camera observing them before retrying.
        self._isam = self._new_isam()
        self._by_isam_index.clear()
        for lm in list(self.landmarks):
            p = values.atPoint3(L(lm)) if values.exists(L(lm)) else None
            if not self._landmark_ok(lm, p, values):
                self._retire(lm, queue=False)
        graph, ids = self._active_graph()
        try:
            result = self._isam.update(graph, values)
        except RuntimeError as err:
            raise LocalizationError(f"the factor graph cannot be solved: {err}") from None
        for fid, idx in zip(ids, result.getNewFactorsIndices(), strict=True):
            self._factors[fid].isam_index = int(idx)
            self._by_isam_index[int(idx)] = fid
        self.refresh(force=True)

    def _landmark_position(self, lm: int) -> FloatArray | None:
        """Landmark ``lm``'s estimated position (3,), None if it has none yet. The
        numpy mirror is the estimate of the landmarks: after an update the recent ones
        are read back into it alone, not into the estimate's gtsam.Values (550 inserts
        an update, which only a full refresh or a rebuild would read)."""
        if lm < self._lm_known.size and self._lm_known[lm]:
            return self._lm_xyz[lm].copy()
        return None

    def _landmark_ok(self, lm: int, p: FloatArray | None, poses: gtsam.Values) -> bool:
        """Whether landmark ``lm`` at ``p`` (3,) lies within the depth range of every
        keyframe pose in ``poses`` that observes it (False if ``p`` is None)."""
        if p is None:
            return False
        for fid in self._lm_factors.get(lm, []):
            f = self._factors[fid]
            if f.kind != "proj" or not f.active or not poses.exists(X(f.kf)):
                continue
            T_world_cam = poses.atPose3(X(f.kf)).matrix() @ self.T_body_cam
            pc = np.linalg.inv(T_world_cam) @ np.append(p, 1.0)
            if not (self.config.min_depth_m < pc[2] < self.config.max_depth_m):
                return False
        return True

    def _retire(self, lm: int, queue: bool = True) -> None:
        """Remove all factors of landmark ``lm``; a weak prior keeps it determined."""
        for fid in self._lm_factors.get(lm, []):
            f = self._factors[fid]
            if f.active:
                f.active = False
                if queue and f.isam_index >= 0:
                    self._pending.remove.append(f.isam_index)
        self.landmarks.discard(lm)
        if lm < self._lm_active.size:
            self._lm_active[lm] = False
        self.retired.add(lm)
        p = self._landmark_position(lm)
        if p is None:
            pending = self._pending.values
            p = pending.atPoint3(L(lm)) if pending.exists(L(lm)) else np.zeros(3)
        self._add(_Factor("lm_prior", gtsam.PriorFactorPoint3(L(lm), p, self._retired_noise),
                          (L(lm),), lm=lm))

    def _check_recent(self) -> tuple[int, int]:
        """Reprojection and depth check of the projection factors of recent keyframes."""
        window = set(self.keyframes[-self.config.check_window_keyframes:])
        fids = [fid for kf in window for fid in self._kf_proj.get(kf, ())
                if self._factors[fid].active]
        if not fids:
            return 0, 0
        bad_lms: dict[int, int] = {}
        removed = 0
        for fid, bad in zip(fids, self._outliers(fids), strict=True):
            if bad:
                f = self._factors[fid]
                f.active = False
                if f.isam_index >= 0:
                    self._pending.remove.append(f.isam_index)
                removed += 1
                bad_lms[f.lm] = bad_lms.get(f.lm, 0) + 1
        retired = 0
        for lm in bad_lms:
            if len(self._active_projections(lm)) < 2 or not self._landmark_ok(
                    lm, self._landmark_position(lm), self._estimate):
                self._retire(lm)
                retired += 1
        return removed, retired

    def _outliers(self, fids: list[int]) -> NDArray[np.bool_]:
        """Projection factors whose error exceeds ``outlier_px`` times their level's
        sigma ratio (a keypoint from a coarse level may be off by more pixels)."""
        levels = self._f_level[np.asarray(fids, dtype=np.int64)].astype(float)
        limit = self.config.outlier_px * self._level_ratio(levels)
        return self.reprojection_errors(fids) > limit

    def reprojection_errors(self, fids: list[int]) -> FloatArray:
        """Pixel error of each projection factor at the current estimate (inf: behind)."""
        idx = np.asarray(fids, dtype=np.int64)
        kfs = self._f_kf[idx]
        uv = self._f_uv[idx]
        P = self.landmark_positions(self._f_lm[idx])
        out = np.empty(len(fids))
        K = self.calibration.K()
        for kf in np.unique(kfs):
            sel = kfs == kf
            T_cam_world = self.T_cam_body @ _inv_se3(self.pose(int(kf)))
            pc = P[sel] @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
            z = pc[:, 2]
            proj = pc[:, :2] / np.where(z > 0, z, 1.0)[:, None] * [K[0, 0], K[1, 1]] + [
                K[0, 2], K[1, 2]]
            err = np.linalg.norm(proj - uv[sel], axis=1)
            err[z <= self.config.min_depth_m] = np.inf
            out[sel] = err
        return out

    def optimize_batch(self, max_iterations: int = 100, rounds: int = 2) -> dict[str, float]:
        """Levenberg-Marquardt over the whole active graph, from the current estimate;
        between rounds, projection factors above ``outlier_px`` are dropped (and
        landmarks left with fewer than two retired), as in a final bundle adjustment.
        Each round linearizes the odometry factors (kept linearized online) afresh at
        its starting estimate.

        Returns the graph's error at the start (the online estimate) and at the end of
        each round (``error_start``, ``error_round1``, ...) and ``factors_dropped``."""
        if self._pending.values.size():
            self.update()
        # Factors added since the last update on variables already estimated (a batch
        # re-association's observations and merges) enter the batch graph from
        # self._factors, and iSAM2 is not run on them.
        self._pending = _Pending()
        self.refresh()
        info: dict[str, float] = {"factors_dropped": 0}
        for rnd in range(rounds):
            # The odometry factors linearized online (at each keyframe's first guess) are
            # linearized again here, at this round's starting estimate.
            graph, _ = self._active_graph(relinearize_at=self._estimate)
            values = gtsam.Values()
            graph_keys = set(graph.keyVector())
            for key in self._estimate.keys():
                if key in graph_keys:
                    _copy_value(self._estimate, values, key)
            params = gtsam.LevenbergMarquardtParams()
            params.setMaxIterations(max_iterations)
            try:
                optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
                if rnd == 0:
                    info["error_start"] = optimizer.error()  # evaluated by the constructor
                result = optimizer.optimize()
            except RuntimeError as err:
                raise LocalizationError(f"batch optimization failed: {err}") from None
            info[f"error_round{rnd + 1}"] = optimizer.error()  # at the result
            estimate = gtsam.Values(self._estimate)
            estimate.update(result)
            self._estimate = estimate
            self._mirror_landmarks(result)
            self._estimate_stale = False  # LM's solution now stands for the whole graph
            if rnd + 1 == rounds:
                break
            fids = self._active_projection_ids()
            bad = self._outliers(fids)
            touched: set[int] = set()
            for fid, is_bad in zip(fids, bad, strict=True):
                if is_bad:
                    self._factors[fid].active = False
                    touched.add(self._factors[fid].lm)
            for lm in touched:
                if len(self._active_projections(lm)) < 2:
                    self._retire(lm, queue=False)
            self._pending = _Pending()  # the retire priors live in _factors already
            dropped = int(np.sum(bad))
            info["factors_dropped"] += dropped
            log.info("batch round %d: %d factors dropped", rnd + 1, dropped)
        return info

    def flush(self) -> None:
        """Push whatever is pending into iSAM2 and bring the whole estimate up to date."""
        if self._pending.graph.size() or self._pending.values.size():
            self.update()
        self.refresh()

    def merge_landmark(self, keep: int, gone: int) -> int:
        """Landmark ``gone`` is landmark ``keep`` seen again: its observations move to
        ``keep`` (but in keyframes that already observe ``keep``) and ``gone`` is
        retired. Returns how many observations moved."""
        if keep == gone or keep not in self.landmarks or gone not in self.landmarks:
            raise LocalizationError(f"landmarks {keep} and {gone} cannot be merged")
        have = {f.kf for f in self._active_projections(keep)}
        moved = [f for f in self._active_projections(gone) if f.kf not in have]
        for f in moved:
            assert f.uv is not None
            self.add_observation(keep, f.kf, f.uv, f.level)
        self._retire(gone)
        return len(moved)

    def observations(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(landmark ids (N,), keyframe ids (N,)) of the active projection factors."""
        fids = np.array(self._active_projection_ids(), dtype=np.int64)
        return self._f_lm[fids].copy(), self._f_kf[fids].copy()

    # -- queries -------------------------------------------------------------------------
    def has_pose(self, kf: int) -> bool:
        return self._estimate.exists(X(kf))

    def pose(self, kf: int) -> FloatArray:
        """Smoothed ``T_world_body`` (4,4) of keyframe ``kf``."""
        return self._estimate.atPose3(X(kf)).matrix()

    def latest_pose(self) -> FloatArray:
        if not self.keyframes:
            raise LocalizationError("no keyframe yet")
        return self.pose(self.keyframes[-1])

    def covariance(self, kf: int) -> FloatArray:
        """Marginal covariance (6,6) of X(kf), rotation first (rad, m)."""
        return np.asarray(self._isam.marginalCovariance(X(kf)))

    def landmark(self, lm: int) -> FloatArray:
        return self.landmark_positions([lm])[0]

    def landmark_positions(self, ids: list[int] | NDArray[np.int64]) -> FloatArray:
        """(N,3) estimated positions (world, m) of landmarks ``ids`` (N,)."""
        idx = np.asarray(ids, dtype=np.int64).reshape(-1)
        if idx.size and (idx.max() >= self._lm_known.size or not self._lm_known[idx].all()):
            raise LocalizationError("a landmark asked for is not in the estimate")
        return self._lm_xyz[idx].copy()

    def _active_projection_ids(self) -> list[int]:
        """Factor ids of every projection factor still in the graph."""
        return [fid for fid, f in enumerate(self._factors) if f.kind == "proj" and f.active]

    def _active_projections(self, lm: int) -> list[_Factor]:
        """Landmark ``lm``'s projection factors still in the graph."""
        return [f for f in (self._factors[fid] for fid in self._lm_factors.get(lm, []))
                if f.kind == "proj" and f.active]

    def observation_counts(self, ids: list[int]) -> NDArray[np.int64]:
        """(N,) how many keyframes observe each landmark (its active projection
        factors)."""
        return np.array([len(self._active_projections(i)) for i in ids], dtype=np.int64)

    def parallax_rad(self, ids: list[int]) -> FloatArray:
        """(N,) the angle (rad) at each landmark between the camera centres of the first
        and the last keyframe that observe it (active projection factors; 0 if fewer
        than two): how well its depth is determined."""
        out = np.zeros(len(ids))
        t_bc = self.T_body_cam[:, 3]
        for n, lm in enumerate(ids):
            kfs = [f.kf for f in self._active_projections(lm)]
            p = self._landmark_position(lm)
            if len(kfs) < 2 or p is None:
                continue
            a = (self.pose(min(kfs)) @ t_bc)[:3] - p
            b = (self.pose(max(kfs)) @ t_bc)[:3] - p
            c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-12))
            out[n] = float(np.arccos(np.clip(c, -1.0, 1.0)))
        return out

    def have_landmarks(self, ids: NDArray[np.int64]) -> NDArray[np.bool_]:
        """(N,) whether each of ``ids`` (N,) is a landmark of the graph (not retired)
        with a position in the estimate."""
        idx = np.asarray(ids, dtype=np.int64).reshape(-1)
        ok = np.zeros(idx.size, dtype=bool)
        inside = idx < self._lm_known.size
        ok[inside] = self._lm_known[idx[inside]] & self._lm_active[idx[inside]]
        return ok

    def trajectory(self) -> tuple[list[int], FloatArray]:
        """Keyframe ids and their smoothed ``T_world_body`` (N,4,4)."""
        self.refresh()
        kfs = [k for k in self.keyframes if self._estimate.exists(X(k))]
        return kfs, np.array([self.pose(k) for k in kfs]).reshape(-1, 4, 4)

    @property
    def factor_count(self) -> int:
        return sum(1 for f in self._factors if f.active)


# gtsam.Symbol keys: the character in the top byte, the index below it (read with bit
# operations: constructing a gtsam.Symbol per key costs a wrapper call).
_CHR_SHIFT = 56
_INDEX_MASK = (1 << _CHR_SHIFT) - 1
_X_CHR = ord("x")
_L_CHR = ord("l")


def _floor_kernel(tukey_c: float | None) -> gtsam.noiseModel.mEstimator.Base:
    if tukey_c is None:
        return gtsam.noiseModel.mEstimator.Huber.Create(1.345)
    return gtsam.noiseModel.mEstimator.Tukey.Create(tukey_c)


def _body_height_error(this: gtsam.CustomFactor, values: gtsam.Values,
                       jacobians: list[FloatArray] | None) -> FloatArray:
    """(1,): z of landmark L in body frame X, with GTSAM's Jacobians of transformTo."""
    keys = this.keys()
    pose = values.atPose3(keys[0])
    point = values.atPoint3(keys[1])
    H_pose = np.zeros((3, 6), order="F")
    H_point = np.zeros((3, 3), order="F")
    p_body = pose.transformTo(point, H_pose, H_point)
    if jacobians is not None:
        jacobians[0] = H_pose[2:3, :]
        jacobians[1] = H_point[2:3, :]
    return np.array([p_body[2]])


def _orthonormal(T: FloatArray) -> FloatArray:
    """Re-project the rotation part onto SO(3): repeated matrix products drift."""
    T = np.array(T, dtype=float)
    U, _, Vt = np.linalg.svd(T[:3, :3])
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    T[:3, :3] = R
    T[3] = [0.0, 0.0, 0.0, 1.0]
    return T


def _inv_se3(T: FloatArray) -> FloatArray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def _copy_value(src: gtsam.Values, dst: gtsam.Values, key: int) -> None:
    kind = chr(gtsam.Symbol(key).chr())
    if kind == "x":
        dst.insert(key, src.atPose3(key))
    elif kind == "l":
        dst.insert(key, src.atPoint3(key))
    else:
        dst.insert(key, src.atVector(key))
