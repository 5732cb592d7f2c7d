"""The map's growth: keyframes with their odometry and planar factors, new landmarks
triangulated against the previous keyframes (with floor priors near the floor), the
local map, and culling of landmarks rarely found where predicted."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from sgnav.backend.odometry import Segment, between_covariance, compose_segments
from sgnav.backend.smoother import Smoother
from sgnav.errors import LocalizationError
from sgnav.frontend.features import Features
from sgnav.frontend.matching import epipolar_pairs, guided_match, mutual_matches_among
from sgnav.frontend.motion_prior import tilt_sigma
from sgnav.frontend.triangulation import project, triangulate
from sgnav.geometry import hat
from sgnav.localization.calibration_blocks import CalibrationBlocks
from sgnav.localization.config import LocalizerConfig
from sgnav.localization.floor_priors import FloorPriors
from sgnav.localization.state import FloatArray, Keyframe, LandmarkTable, Rig, TrackState


def fundamental(K: FloatArray, T_world_cam_a: FloatArray, T_world_cam_b: FloatArray
                ) -> FloatArray:
    """F (3,3) with x_b^T F x_a = 0 for ideal pixels of cameras a and b."""
    T_b_a = np.linalg.inv(T_world_cam_b) @ T_world_cam_a
    R, t = T_b_a[:3, :3], T_b_a[:3, 3]
    Kinv = np.linalg.inv(K)
    return Kinv.T @ hat(t) @ R @ Kinv


class Mapper:
    """Keyframes (by id 0, 1, ... in order), the landmark table, and the odometry
    segments and frames since the last keyframe."""

    def __init__(self, rig: Rig, config: LocalizerConfig, smoother: Smoother,
                 blocks: CalibrationBlocks, state: TrackState):
        self._rig, self._config, self._smoother = rig, config, smoother
        self._blocks, self._state = blocks, state
        self.floor = FloorPriors(rig, config, smoother)
        self.keyframes: dict[int, Keyframe] = {}
        self.order: list[int] = []
        self.landmarks = LandmarkTable()
        self.kf_of_frame: dict[int, int] = {}
        self.last_kf: int | None = None
        self.segments_since_kf: list[Segment] = []
        self.frames_since_kf = 0
        # the tracked frames' forward shortfall since the last keyframe (m): a slip the
        # odometry did not see, which the next odometry factor must allow
        self.slip_since_kf_m = 0.0
        # keyframe -> (the keyframe before it, the odometry's step between them (m))
        self.odometry_steps: dict[int, tuple[int, float]] = {}

    def new_keyframe(self, frame: int, feats: Features, T_world_body: FloatArray,
                     is_init: bool, prior: bool = False) -> int:
        """A keyframe at ``T_world_body`` in the graph, with the gauge prior (``prior``)
        or the planar prior (nominal keyframes); returns its id."""
        kf = len(self.order)
        self.keyframes[kf] = Keyframe(kf, frame, feats, np.full(len(feats), -1, np.int64),
                                      is_init)
        self.order.append(kf)
        cfg = self._config
        level = None  # the gauge prior's tilt and height sigmas (see gauge_level_free)
        if prior and cfg.planar.gauge_level_free and cfg.planar.sigma_z_m is not None:
            level = (cfg.planar.sigma_tilt_rad, cfg.planar.sigma_z_m)
        self._smoother.add_keyframe(kf, T_world_body, prior=prior, prior_level_sigmas=level)
        if not prior and not is_init and cfg.planar.sigma_z_m is not None:
            # the measured spread is of a frame against the one before: each frame's own
            # tilt about level is 1/sqrt(2) of it
            sigma_tilt = max(cfg.planar.sigma_tilt_rad, self.tilt_excess() / np.sqrt(2.0))
            self._smoother.add_planar_prior(kf, T_world_body, cfg.planar.sigma_z_m,
                                            sigma_tilt)
        return kf

    def record_tilt(self, angle_rad: float) -> None:
        """One sample of the camera's frame-to-frame roll and pitch (the out-of-plane
        angle, rad), kept among the latest ``tracking.tilt_window``."""
        window = self._config.tracking.tilt_window
        if window <= 0:
            return
        self._state.tilts_rad.append(angle_rad)
        del self._state.tilts_rad[:-window]

    def tilt_excess(self) -> float:
        """Per-axis sigma (rad) of the camera's roll and pitch from one frame to the next
        as measured on the latest frames, when wider than the odometry's stated one (a
        head that rolls and pitches beyond its gait map: it must widen the tracker's
        search and gate and the graph's tilt priors, or its frames are refused and its
        poses pulled level); 0 when not (the settings already cover the stated one)."""
        cfg = self._config.tracking
        stated = self._rig.noise.sigma_roll_pitch_rad
        if cfg.tilt_window <= 0:
            return 0.0
        sigma = tilt_sigma(self._state.tilts_rad, stated, cfg.tilt_min_frames)
        return sigma if sigma > stated else 0.0

    def make_keyframe(self, frame: int, feats: Features, T_est: FloatArray,
                      inlier_kp: NDArray[np.int64], inlier_lm: NDArray[np.int64],
                      allow_unlinked: bool = False, tracked: bool = True) -> int:
        """A nominal keyframe of ``frame`` at ``T_est``: tied to the last keyframe by the
        odometry since then, observing ``inlier_lm`` at keypoints ``inlier_kp``, with new
        landmarks against the previous keyframes; then culling. ``tracked``: False for a
        lost frame's (``T_est`` is odometry's guess). Raises LocalizationError for a
        keyframe with neither landmarks nor odometry (unless ``allow_unlinked``)."""
        cfg, sm, noise = self._config, self._smoother, self._rig.noise
        prev = self.last_kf
        assert prev is not None
        kf = self.new_keyframe(frame, feats, T_est, False)
        self.keyframes[kf].tracked = tracked
        self.kf_of_frame[frame] = kf
        odo = cfg.odometry
        if odo.use_factors:
            T_rel, cov = compose_segments(self.segments_since_kf, noise)
            self.odometry_steps[kf] = (prev, float(np.linalg.norm(T_rel[:3, 3])))
            sigma_tilt = self.tilt_excess()
            if sigma_tilt > noise.sigma_roll_pitch_rad:
                noise = replace(noise, sigma_roll_pitch_rad=sigma_tilt)
            if self.slip_since_kf_m > 0.0:
                cov = cov.copy()
                cov[0, 0] += self.slip_since_kf_m**2
            cov6 = between_covariance(cov, noise)
            if odo.calibrate_turn_bias or odo.calibrate_speed_scale:
                rows = np.array([(s.v_mps, s.omega_rps, s.dt_s)
                                 for s in self.segments_since_kf]).reshape(-1, 3)
                scale_block = self._blocks.scale_block(kf) if odo.calibrate_speed_scale else None
                bias_block = self._blocks.bias_block(kf) if odo.calibrate_turn_bias else None
                sm.add_calibrated_between(prev, kf, scale_block, bias_block, rows, cov6)
            else:
                sm.add_between(prev, kf, T_rel, cov6)
        elif not inlier_lm.size and not allow_unlinked:
            raise LocalizationError("keyframe without landmarks and without odometry")
        self.segments_since_kf = []
        self.frames_since_kf = 0
        self.slip_since_kf_m = 0.0
        rec = self.keyframes[kf]
        for kp, lm in zip(inlier_kp, inlier_lm, strict=True):
            rec.lm_of_kp[kp] = lm
            sm.add_observation(int(lm), kf, feats.uv_ideal[kp], feats.octave[kp])
        # new landmarks against the previous keyframes
        for other in reversed(self.order[-1 - cfg.mapping.triangulate_with:-1]):
            o = self.keyframes[other]
            self.triangulate_pair(o, sm.pose(other), rec, T_est, known_pose=False)
        self.last_kf = kf
        self._cull()
        return kf

    def odometry_map_ratio(self) -> float | None:
        """The map's path over the odometry's (uncalibrated) between the keyframes the
        odometry ties: the map's scale as the odometry sees it; None without odometry."""
        sm = self._smoother
        # keyframes with a solved pose only (a failed update leaves the last one without)
        steps = [(kf, prev, step) for kf, (prev, step) in self.odometry_steps.items()
                 if sm.has_pose(kf) and sm.has_pose(prev)]
        odo = sum(step for _, _, step in steps)
        if odo < 1e-9:
            return None
        path = sum(float(np.linalg.norm(sm.pose(kf)[:3, 3] - sm.pose(prev)[:3, 3]))
                   for kf, prev, _ in steps)
        return path / odo

    def local_map(self) -> NDArray[np.int64]:
        """Ids (N,) of the landmarks the last ``local_map_keyframes`` keyframes observe
        that are in the graph and not culled."""
        recent = self.order[-self._config.tracking.local_map_keyframes:]
        ids: set[int] = set()
        for kf in recent:
            lm = self.keyframes[kf].lm_of_kp
            ids.update(lm[lm >= 0].tolist())
        # The set's own order is kept: the matcher breaks ties by position.
        order = np.fromiter(ids, dtype=np.int64, count=len(ids))
        order = order[self._smoother.have_landmarks(order)]
        return order[~self.landmarks.culled[order]]

    def _cull(self) -> None:
        cfg, lms = self._config, self.landmarks
        ids = self.local_map()
        visible, found = lms.visible[ids], lms.found[ids]
        rarely_found = found < cfg.mapping.cull_min_found_ratio * visible
        lms.culled[ids[(visible >= cfg.mapping.cull_min_visible) & rarely_found]] = True

    def triangulate_pair(self, a: Keyframe, T_a: FloatArray, b: Keyframe, T_b: FloatArray,
                         known_pose: bool) -> int:
        """Match keypoints of a and b that have no landmark yet, gated by the epipolar
        geometry of the two body poses, and triangulate them into new landmarks;
        returns how many."""
        cfg, rig = self._config, self._rig
        ia = np.nonzero(a.lm_of_kp < 0)[0]
        ib = np.nonzero(b.lm_of_kp < 0)[0]
        if ia.size == 0 or ib.size == 0:
            return 0
        T_wc_a = T_a @ rig.T_body_cam
        T_wc_b = T_b @ rig.T_body_cam
        F = fundamental(rig.K, T_wc_a, T_wc_b)
        ua = a.features.uv_ideal[ia]
        ub = b.features.uv_ideal[ib]
        # the epipolar line in b of each a point, scaled to pixel distances (float32:
        # the N x M gate is the costly part)
        la = (np.c_[ua, np.ones(ia.size)] @ F.T).astype(np.float32)  # (N,3)
        la /= np.linalg.norm(la[:, :2], axis=1, keepdims=True) + 1e-12
        # Wider gates where the poses are less certain: the known init motion has a
        # stated sigma, and odometry-only poses after a loss drift.
        gate_px = cfg.mapping.epipolar_px * (2.0 if known_pose else 1.0)
        if self._state.lost_streak:
            gate_px *= cfg.tracking.prior.lost_factor
        pairs = epipolar_pairs(la, ub, gate_px)
        qa, qb = mutual_matches_among(a.features.descriptors[ia], b.features.descriptors[ib],
                                      pairs, cfg.mapping.new_landmark_distance, 0.8)
        if qa.size == 0:
            return 0
        ka, kb = ia[qa], ib[qb]
        pts, ok = triangulate(rig.K, T_wc_a, T_wc_b, a.features.uv_ideal[ka],
                              b.features.uv_ideal[kb], cfg.mapping.triangulation)
        good = np.nonzero(ok)[0]
        ka, kb, pts = ka[good], kb[good], pts[good]
        first = self.landmarks.add(b.features.descriptors[kb])
        lms = np.arange(first, first + good.size, dtype=np.int64)
        a.lm_of_kp[ka] = lms
        b.lm_of_kp[kb] = lms
        self._add_landmarks(a, b, lms, ka, kb, pts, T_b)
        return int(good.size)

    def _add_landmarks(self, a: Keyframe, b: Keyframe, lms: NDArray[np.int64],
                       ka: NDArray[np.int64], kb: NDArray[np.int64], pts: FloatArray,
                       T_b: FloatArray) -> None:
        """Landmarks ``lms`` at ``pts`` (N,3) seen at keypoints ``ka`` of a and ``kb`` of
        b into the graph, with floor priors for those on the floor."""
        sm, floor = self._smoother, self._config.floor
        fa, fb = a.features, b.features
        plan = None
        if floor.enabled:
            map_world = (sm.landmark_positions(self.local_map()) if floor.fit_plane
                         else np.zeros((0, 3)))
            plan = self.floor.plan(b.kf, pts, T_b, map_world)
        for i, (lm, x, y) in enumerate(zip(lms.tolist(), ka.tolist(), kb.tolist(),
                                           strict=True)):
            sm.add_landmark(lm, pts[i], [(a.kf, fa.uv_ideal[x], fa.octave[x]),
                                         (b.kf, fb.uv_ideal[y], fb.octave[y])])
            if plan is not None:
                self.floor.add(plan, i, lm, pts[i])

    def match_existing_into(self, kf: int, T_world_body: FloatArray) -> int:
        """Observe already-mapped landmarks in keyframe ``kf`` (pose known); returns how
        many."""
        rig, sm = self._rig, self._smoother
        rec = self.keyframes[kf]
        seen = set(rec.lm_of_kp[rec.lm_of_kp >= 0].tolist())
        ids = [i for i in sm.landmarks if i not in seen]
        if not ids:
            return 0
        P = sm.landmark_positions(ids)
        T_cam_world = rig.T_cam_body @ np.linalg.inv(T_world_body)
        uv, z = project(rig.K, T_cam_world, P)
        ok = z > 0.02
        idx = np.nonzero(ok)[0]
        if idx.size == 0:
            return 0
        free = rec.lm_of_kp < 0
        kp_idx = np.nonzero(free)[0]
        desc = self.landmarks.descriptor[np.asarray(ids, dtype=np.int64)[idx]]
        q, k = guided_match(uv[idx], np.full(idx.size, 6.0), desc, rec.features.uv_ideal[kp_idx],
                            rec.features.descriptors[kp_idx], 50)
        for qi, ki in zip(q, k, strict=True):
            lm = ids[idx[qi]]
            kp = kp_idx[ki]
            rec.lm_of_kp[kp] = lm
            sm.add_observation(lm, kf, rec.features.uv_ideal[kp], rec.features.octave[kp])
        return int(q.size)
