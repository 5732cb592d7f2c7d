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

``Smoother`` is the facade; its parts: the factor registry (``factors``), the iSAM2
policy (``isam_policy``), the estimate mirror (``estimate``), the outlier policy
(``outliers``), the graph's contents (``graph``), the online solve (``online``) and the
batch solve (``batch_solve``).
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, L, S, X
from numpy.typing import NDArray

from sgnav.backend.calibrated_odometry import calibrated_between_factor
from sgnav.backend.config import BackendConfig
from sgnav.backend.estimate import EstimateMirror
from sgnav.backend.factors import Factor, FactorKind, linearized
from sgnav.backend.floor_factor import BODY_UP, body_height_factor
from sgnav.backend.graph import GraphState
from sgnav.backend.isam_policy import IsamPolicy
from sgnav.backend.noise import NoiseModels
from sgnav.backend.online import OnlineSolver, UpdateStats
from sgnav.backend.outliers import OutlierPolicy
from sgnav.backend.recovery import Recovery
from sgnav.errors import LocalizationError
from sgnav.geometry import planar_pose, project_to_so3, yaw_of

__all__ = ["BackendConfig", "FactorKind", "Smoother", "SmootherStats", "UpdateStats"]

FloatArray = NDArray[np.float64]

_PARALLAX_EPS = 1e-12  # keeps the cosine finite for a landmark at a camera centre


@dataclass(frozen=True)
class SmootherStats:
    """Sizes of the graph and the state of the estimate."""

    keyframes: int
    landmarks: int  # active landmarks
    retired_landmarks: int
    active_factors: int
    estimate_partial: bool  # older variables not read back since the last update


def _orthonormal(T: FloatArray) -> FloatArray:
    """``T`` (4,4) with its rotation re-projected onto SO(3): matrix products drift."""
    T = np.array(T, dtype=float)
    T[:3, :3] = project_to_so3(T[:3, :3])
    T[3] = [0.0, 0.0, 0.0, 1.0]
    return T


class Smoother:
    """Keyframe poses and landmarks in an iSAM2 graph.

    K: (3,3) pinhole matrix of the undistorted pixels. T_body_cam: (4,4).
    """

    def __init__(self, K: FloatArray, T_body_cam: FloatArray,
                 config: BackendConfig | None = None):
        self.config = config or BackendConfig()
        self._calibration = gtsam.Cal3_S2(K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2])
        self._body_P_cam = gtsam.Pose3(T_body_cam)
        self.T_body_cam = np.asarray(T_body_cam, dtype=float)
        self._noise = NoiseModels(self.config)
        self._estimate = EstimateMirror()
        self._graph = GraphState(self._estimate, self._noise.retired)
        self._registry = self._graph.registry
        self._isam = IsamPolicy(self.config)
        self._outliers = OutlierPolicy(self.config, self._calibration, self.T_body_cam,
                                       self._registry, self._estimate)
        self._online = OnlineSolver(self.config, self._graph, self._estimate, self._isam,
                                    self._outliers)
        # the graph's keyframe ids in order, landmark ids, retired landmark ids
        self.keyframes = self._graph.keyframes
        self.landmarks = self._graph.landmarks
        self.retired = self._graph.retired

    def _add(self, f: Factor) -> int:
        return self._graph.add(f)

    # -- building the graph --------------------------------------------------------------
    def add_keyframe(self, kf: int, T_world_body_guess: FloatArray, prior: bool = False,
                     prior_level_sigmas: tuple[float, float] | None = None) -> None:
        """A new pose variable X(kf) initialised at ``T_world_body_guess`` (4,4).

        ``prior``: held at the guess (the gauge). ``prior_level_sigmas`` (tilt rad,
        height m): only its x, y and yaw are held; roll, pitch and height only this
        loosely (a body standing on the floor that defines the world's z = 0: the planar
        prior's sigmas), so that the other factors measure them.
        """
        pose = gtsam.Pose3(_orthonormal(T_world_body_guess))
        self._graph.add_keyframe(kf, pose)
        if prior:
            noise = self._noise.prior
            if prior_level_sigmas is not None:
                noise = self._noise.level_free_prior(*prior_level_sigmas)
            self._add(Factor(FactorKind.PRIOR, gtsam.PriorFactorPose3(X(kf), pose, noise),
                             (X(kf),), kf=kf))

    def add_between(self, kf_a: int, kf_b: int, T_a_b: FloatArray, cov6: FloatArray) -> None:
        """Relative body pose X(a)^-1 X(b) = T_a_b with covariance (6,6), rotation first."""
        noise = gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov6, dtype=float))
        factor = gtsam.BetweenFactorPose3(X(kf_a), X(kf_b), gtsam.Pose3(_orthonormal(T_a_b)),
                                          noise)
        self._add(Factor(FactorKind.BETWEEN, factor, (X(kf_a), X(kf_b))))

    def add_scale_variable(self, k: int, prior_sigma: float, prev: int | None = None,
                           random_walk_sigma: float = 0.0, guess: float = 1.0) -> None:
        """Odometry speed-scale variable S(k) (a 1-vector): a weak prior at 1 for the
        first, a random walk from S(prev) for later ones (the scale varies slowly)."""
        self._add_calibration_variable(S, k, guess, 1.0, prior_sigma, prev, random_walk_sigma,
                                       (FactorKind.SCALE_PRIOR, FactorKind.SCALE_WALK))

    def add_bias_variable(self, k: int, prior_sigma_rps: float, prev: int | None = None,
                          random_walk_sigma_rps: float = 0.0, guess_rps: float = 0.0) -> None:
        """Odometry turn-rate bias variable B(k) (a 1-vector, rad/s): a weak prior at 0
        for the first, a random walk from B(prev) for later ones."""
        self._add_calibration_variable(B, k, guess_rps, 0.0, prior_sigma_rps, prev,
                                       random_walk_sigma_rps,
                                       (FactorKind.BIAS_PRIOR, FactorKind.BIAS_WALK))

    def _add_calibration_variable(self, symbol: Callable[[int], int], k: int, guess: float,
                                  prior_mean: float, prior_sigma: float, prev: int | None,
                                  walk_sigma: float, kinds: tuple[FactorKind, FactorKind]) -> None:
        key = symbol(k)
        self._isam.add_calibration_block(k)
        self._graph.pending.values.insert(key, np.array([guess]))
        if prev is None:
            f = gtsam.PriorFactorVector(key, np.array([prior_mean]),
                                        gtsam.noiseModel.Isotropic.Sigma(1, prior_sigma))
            self._add(Factor(kinds[0], f, (key,)))
        else:
            f = gtsam.BetweenFactorVector(symbol(prev), key, np.array([0.0]),
                                          gtsam.noiseModel.Isotropic.Sigma(1, walk_sigma))
            self._add(Factor(kinds[1], f, (symbol(prev), key)))

    def add_calibrated_between(self, kf_a: int, kf_b: int, scale: int | None,
                               bias: int | None, segments: FloatArray,
                               cov6: FloatArray) -> None:
        """Odometry over ``segments`` (n,3) rows (v_mps, omega_rps, dt_s), its speeds
        multiplied by S(scale) and its turn rates offset by B(bias) (either optional)."""
        noise = gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov6, dtype=float))
        ks = S(scale) if scale is not None else None
        kb = B(bias) if bias is not None else None
        factor = calibrated_between_factor(X(kf_a), X(kf_b), ks, kb, segments, noise)
        keys = (X(kf_a), X(kf_b)) + tuple(k for k in (ks, kb) if k is not None)
        if self.config.linearized_odometry:
            # at the pending guesses of new variables, the estimate of the others
            at = linearized(factor, keys, [self._graph.pending.values, self._estimate.values])
            self._add(Factor(FactorKind.BETWEEN, at, keys, exact=factor))
        else:
            self._add(Factor(FactorKind.BETWEEN, factor, keys))

    def add_planar_prior(self, kf: int, T_world_body_guess: FloatArray, sigma_z_m: float,
                         sigma_tilt_rad: float) -> None:
        """The body stands on the floor plane z = 0: its height, roll and pitch are known.

        A PriorFactorPose3 centred on the guess's own x, y and yaw (loose there), so its
        error does not depend on the heading.
        """
        T = np.asarray(T_world_body_guess, dtype=float)
        mean = planar_pose(T[0, 3], T[1, 3], yaw_of(T[:3, :3]))
        noise = self._noise.planar(sigma_tilt_rad, sigma_z_m)
        self._add(Factor(FactorKind.PLANAR,
                         gtsam.PriorFactorPose3(X(kf), gtsam.Pose3(mean), noise), (X(kf),),
                         kf=kf))

    def add_floor_prior(self, lm: int, p_world: FloatArray, sigma_z_m: float,
                        tukey_c: float | None = None) -> None:
        """The landmark lies on the floor (z = 0, within ``sigma_z_m``); x and y free.

        With the camera height fixed by T_body_cam and the planar odometry, floor points
        carry metric scale into the graph at every keyframe, as in monocular road VO.
        ``tukey_c``: a redescending Tukey kernel (cut off at c sigma) instead of Huber,
        so that points that only seemed to lie on the floor stop pulling.
        """
        p = np.array([p_world[0], p_world[1], 0.0])
        noise = self._noise.floor_world(sigma_z_m, tukey_c)
        self._add(Factor(FactorKind.FLOOR, gtsam.PriorFactorPoint3(L(lm), p, noise), (L(lm),),
                         lm=lm))

    def add_floor_prior_in_keyframe(self, lm: int, kf: int, sigma_z_m: float,
                                    tukey_c: float | None = None,
                                    normal_body: FloatArray = BODY_UP,
                                    offset_m: float = 0.0) -> None:
        """The landmark lies on the floor under keyframe ``kf``: its height in the body
        frame X(kf) is zero (within ``sigma_z_m``), or its height along ``normal_body``
        is ``offset_m`` for a floor plane fitted in that keyframe. Unlike
        ``add_floor_prior`` this holds on a road that climbs or banks: the floor is the
        one the body stands on."""
        factor = body_height_factor(X(kf), L(lm), self._noise.floor_body(sigma_z_m, tukey_c),
                                    normal_body, offset_m)
        # The batch solve takes it linearized at each round's start, as the odometry: a
        # Python factor inside GTSAM's LM holds the GIL against its threads (16x slower).
        self._add(Factor(FactorKind.FLOOR, factor, (X(kf), L(lm)), lm=lm, exact=factor))

    def add_landmark(self, lm: int, p_world: FloatArray,
                     observations: list[tuple[int, FloatArray]] | list[
                         tuple[int, FloatArray, int]]) -> None:
        """A landmark with its first (two or more) observations (kf, undistorted uv (2,)
        [, pyramid level])."""
        if len(observations) < 2:
            raise LocalizationError("a landmark enters the graph with two observations")
        self._graph.add_landmark(lm, p_world)
        for obs in observations:
            self.add_observation(lm, *obs)

    def add_observation(self, lm: int, kf: int, uv: FloatArray, level: int = 0) -> None:
        """Landmark ``lm`` seen at undistorted ``uv`` (2,) in keyframe ``kf``, by a
        keypoint of pyramid level ``level``."""
        uv = np.asarray(uv, dtype=float).reshape(2)
        factor = gtsam.GenericProjectionFactorCal3_S2(
            uv, self._noise.pixel(level), X(kf), L(lm), self._calibration, self._body_P_cam)
        self._add(Factor(FactorKind.PROJECTION, factor, (X(kf), L(lm)), lm=lm, kf=kf, uv=uv,
                         level=int(level)))

    def merge_landmark(self, keep: int, gone: int) -> int:
        """Landmark ``gone`` is landmark ``keep`` seen again: its observations move to
        ``keep`` (but in keyframes that already observe ``keep``) and ``gone`` is
        retired. Returns how many observations moved."""
        if keep == gone or keep not in self.landmarks or gone not in self.landmarks:
            raise LocalizationError(f"landmarks {keep} and {gone} cannot be merged")
        have = {f.kf for f in self._registry.active_projections(keep)}
        moved = [f for f in self._registry.active_projections(gone) if f.kf not in have]
        for f in moved:
            assert f.uv is not None
            self.add_observation(keep, f.kf, f.uv, f.level)
        self._graph.retire(gone)
        return len(moved)

    # -- solving -------------------------------------------------------------------------
    def update(self) -> UpdateStats:
        """Push what is new into iSAM2, then check recent factors and queue outliers for
        removal in the next update."""
        return self._online.update()

    def refresh(self, force: bool = False) -> None:
        """Bring every variable of the estimate up to date (iSAM2's full solution)."""
        self._online.refresh(force)

    def flush(self) -> None:
        """Push whatever is pending into iSAM2 and bring the whole estimate up to date."""
        self._online.flush()

    def optimize_batch(self, max_iterations: int = 100, rounds: int = 2) -> dict[str, float]:
        """Levenberg-Marquardt over the whole active graph, from the current estimate;
        between rounds, projection factors above ``outlier_px`` are dropped (and
        landmarks left with fewer than two retired), as in a final bundle adjustment.
        Each round linearizes the odometry factors (kept linearized online) afresh at
        its starting estimate.

        Returns the graph's error at the start (the online estimate) and at the end of
        each round (``error_start``, ``error_round1``, ...) and ``factors_dropped``;
        LocalizationError if GTSAM fails."""
        return self._online.optimize_batch(max_iterations, rounds)

    # -- queries -------------------------------------------------------------------------
    def pose(self, kf: int) -> FloatArray:
        """Smoothed ``T_world_body`` (4,4) of keyframe ``kf``."""
        return self._estimate.pose(kf)

    def has_pose(self, kf: int) -> bool:
        """Whether the estimate has a pose of keyframe ``kf``."""
        return self._estimate.values.exists(X(kf))

    def has_bias(self, k: int) -> bool:
        return self._estimate.values.exists(B(k))

    def bias(self, k: int) -> float:
        """Estimated odometry turn-rate bias B(k) (rad/s; true = odometry + bias)."""
        return float(self._estimate.values.atVector(B(k))[0])

    def has_scale(self, k: int) -> bool:
        return self._estimate.values.exists(S(k))

    def scale(self, k: int) -> float:
        """Estimated odometry speed scale S(k) (true speed / odometry speed)."""
        return float(self._estimate.values.atVector(S(k))[0])

    def landmark_positions(self, ids: list[int] | NDArray[np.int64]) -> FloatArray:
        """(N,3) estimated positions (world, m) of landmarks ``ids`` (N,)."""
        return self._estimate.landmark_positions(ids)

    def have_landmarks(self, ids: NDArray[np.int64]) -> NDArray[np.bool_]:
        """(N,) whether each of ``ids`` (N,) is a landmark of the graph (not retired)
        with a position in the estimate."""
        return self._estimate.have_landmarks(ids)

    def observations(self) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray]:
        """(landmark ids (N,), keyframe ids (N,), undistorted uv (N,2) px) of the active
        projection factors."""
        kfs, lms, uv, _ = self._registry.projection_rows(self._registry.active_projection_ids())
        return lms.copy(), kfs.copy(), uv.copy()

    def observation_counts(self, ids: list[int]) -> NDArray[np.int64]:
        """(N,) how many keyframes observe each landmark (its active projection
        factors)."""
        return np.array([len(self._registry.active_projections(i)) for i in ids],
                        dtype=np.int64)

    def observation_geometry(self, ids: list[int], skip_kfs: Collection[int] = ()
                             ) -> tuple[FloatArray, FloatArray]:
        """Per landmark, from the first and the last keyframe not in ``skip_kfs`` that
        observe it (0 and 0 if fewer than two): the angle (N,) rad their camera centres
        subtend at it (how well its depth is determined), and their distance (N,) m, the
        baseline, which unlike the angle does not depend on where the point was put."""
        parallax, baseline = np.zeros(len(ids)), np.zeros(len(ids))
        t_bc = self.T_body_cam[:, 3]
        for n, lm in enumerate(ids):
            kfs = [f.kf for f in self._registry.active_projections(lm)
                   if f.kf not in skip_kfs]
            p = self._estimate.landmark_position(lm)
            if len(kfs) < 2 or p is None:
                continue
            c0, c1 = (self.pose(min(kfs)) @ t_bc)[:3], (self.pose(max(kfs)) @ t_bc)[:3]
            a, b = c0 - p, c1 - p
            c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b) + _PARALLAX_EPS))
            parallax[n] = float(np.arccos(np.clip(c, -1.0, 1.0)))
            baseline[n] = float(np.linalg.norm(c1 - c0))
        return parallax, baseline

    def projection_factor_ids(self, kf: int | None = None) -> list[int]:
        """Ids of the active projection factors (of keyframe ``kf`` only, if given)."""
        if kf is None:
            return self._registry.active_projection_ids()
        return self._registry.active_projection_ids_of([kf])

    def reprojection_errors(self, fids: list[int]) -> FloatArray:
        """Pixel error of each projection factor at the current estimate (inf: behind)."""
        return self._outliers.reprojection_errors(fids)

    def factors(self, kind: FactorKind) -> list[gtsam.NonlinearFactor]:
        """The active gtsam factors of ``kind``, in their order of insertion."""
        return self._registry.active_of_kind(kind)

    def trajectory(self) -> tuple[list[int], FloatArray]:
        """Keyframe ids and their smoothed ``T_world_body`` (N,4,4)."""
        self.refresh()
        kfs = [k for k in self.keyframes if self._estimate.values.exists(X(k))]
        return kfs, np.array([self.pose(k) for k in kfs]).reshape(-1, 4, 4)

    def recoveries(self) -> list[Recovery]:
        """The indeterminate variables constrained so far (recovery.py), in order."""
        return list(self._online.recoveries)

    def stats(self) -> SmootherStats:
        """Sizes of the graph and whether the estimate is partial."""
        return SmootherStats(keyframes=len(self.keyframes), landmarks=len(self.landmarks),
                             retired_landmarks=len(self.retired),
                             active_factors=self._registry.active_count(),
                             estimate_partial=self._estimate.partial)
