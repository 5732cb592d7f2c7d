"""The map's start: the first frame, the known head manoeuvre (metric from the start),
the two-view initialization against the first frame (scale from the odometry), and,
when that fails for too long, odometry-only keyframes.

Frames of the initial head manoeuvre are given a "virtual body" pose such that their
camera is ``T_world_body @ T_body_cam``.
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from sgnav.backend.odometry import Segment, compose_segments
from sgnav.backend.smoother import Smoother
from sgnav.errors import LocalizationError
from sgnav.frontend.features import Features
from sgnav.frontend.matching import mutual_matches
from sgnav.frontend.two_view import rotation_for_translation, scale_to_odometry, two_view_pose
from sgnav.geometry import per_frame_motion, rotation_angle
from sgnav.localization.calibration_blocks import CalibrationBlocks
from sgnav.localization.config import LocalizerConfig
from sgnav.localization.inputs import FrameInput, InitMotion
from sgnav.localization.mapper import Mapper, fundamental
from sgnav.localization.state import FloatArray, FrameRef, FrameResult, Keyframe, Rig, TrackState
from sgnav.localization.tracker import Tracker, turn_from_matches

log = logging.getLogger(__name__)


class KnownMotionInitializer:
    """The first frame (the world's origin) and the frames of the known head manoeuvre,
    each a keyframe tied to its frame a by the known relative pose."""

    def __init__(self, rig: Rig, config: LocalizerConfig, smoother: Smoother, mapper: Mapper,
                 state: TrackState):
        self._rig, self._config, self._smoother = rig, config, smoother
        self._mapper, self._state = mapper, state

    def first_frame(self, inp: FrameInput, feats: Features) -> FrameResult:
        """Keyframe 0 at the identity, with the gauge prior."""
        st, mapper = self._state, self._mapper
        kf = mapper.new_keyframe(inp.index, feats, np.eye(4), inp.is_init, prior=True)
        st.initialized = inp.is_init
        st.last_body = np.eye(4)
        mapper.last_kf = kf
        st.frame_refs.append(FrameRef(inp.index, inp.t, kf, np.eye(4)))
        mapper.kf_of_frame[inp.index] = kf
        self._smoother.update()
        return FrameResult(inp.index, inp.t, True, kf, 0, 0, 0.0, 0.0)

    def init_frame(self, inp: FrameInput, feats: Features) -> FrameResult:
        """A frame of the known head manoeuvre: a keyframe tied to frame a by the known
        relative pose; landmarks triangulated with it (metric from the start). Raises
        LocalizationError when frame a is not a keyframe."""
        st, mapper, sm, rig = self._state, self._mapper, self._smoother, self._rig
        if not inp.init_motions:
            # A manoeuvre frame without its known pose: nothing to anchor it; skip.
            assert mapper.last_kf is not None and st.last_body is not None
            st.frame_refs.append(FrameRef(inp.index, inp.t, mapper.last_kf, np.eye(4)))
            return FrameResult(inp.index, inp.t, False, None, 0, 0, 0.0, 0.0)
        im: InitMotion = inp.init_motions[0]
        kf_a = mapper.kf_of_frame.get(im.frame_a)
        if kf_a is None:
            raise LocalizationError(f"init_motion refers to frame {im.frame_a}, not a keyframe")
        T_a = sm.pose(kf_a)
        T_a_b, sigma_tilt = self._checked_rotation(mapper.keyframes[kf_a].features, feats, im)
        T_ab_body = rig.T_body_cam @ T_a_b @ rig.T_cam_body
        T_b = T_a @ T_ab_body
        kf_b = mapper.new_keyframe(inp.index, feats, T_b, True)
        st.initialized = True
        st.init_model = "known_motion"
        mapper.kf_of_frame[inp.index] = kf_b
        # Roll and pitch as uncertain as the images' correction of them; the pan as
        # stated, since the images cannot give it (a free pan set the map's scale).
        cov = np.diag([sigma_tilt**2] * 2 + [im.sigma_rot_rad**2]
                      + [im.sigma_trans_m**2] * 3)
        sm.add_between(kf_a, kf_b, T_ab_body, cov)
        created = mapper.triangulate_pair(mapper.keyframes[kf_a], T_a, mapper.keyframes[kf_b],
                                          T_b, known_pose=True)
        if created < self._config.tracking.min_inliers:
            # Frame a gave (almost) nothing (a corrupted first frame, say): the earlier
            # manoeuvre frames are tied to this one by known motion as well.
            for kf in mapper.order:
                k = mapper.keyframes[kf]
                if k.is_init and kf not in (kf_a, kf_b):
                    created += mapper.triangulate_pair(k, sm.pose(kf), mapper.keyframes[kf_b],
                                                       T_b, known_pose=True)
        # Observe existing landmarks from this frame too (several manoeuvre frames).
        matched = mapper.match_existing_into(kf_b, T_b)
        stats = sm.update()
        st.frame_refs.append(FrameRef(inp.index, inp.t, kf_b, np.eye(4)))
        log.info("init frame %d: %d landmarks from known motion, %d re-observed",
                 inp.index, created, matched)
        return FrameResult(inp.index, inp.t, created + matched > 0, kf_b, created + matched,
                           created + matched, 0.0, stats.update_ms)

    def _checked_rotation(self, feats_a: Features, feats_b: Features, im: InitMotion
                          ) -> tuple[FloatArray, float]:
        """The manoeuvre's camera motion ``T_a_b`` (4,4) and its roll and pitch sigma
        (rad): as stated, or, when the images put the rotation more than
        ``known_rotation_check_sigmas`` of its sigma away (a head that rolls and pitches
        beyond its gait map), the images' rotation, the translation moved with the tilt
        about the head's floor contact, the roll and pitch sigma widened to the
        disagreement. Its epipolar gate would refuse the true matches."""
        cfg, rig = self._config.initialization, self._rig
        if cfg.known_rotation_check_sigmas <= 0:
            return im.T_a_b, im.sigma_rot_rad
        qa, qb = mutual_matches(feats_a.descriptors, feats_b.descriptors,
                                self._config.tracking.max_match_distance, 0.8, None)
        sigma_px = cfg.two_view.sigma_px * rig.pixel_noise_scale()
        # the head rolls and pitches (about the body's x and y), it does not turn
        axes_cam = rig.T_cam_body[:3, :3] @ np.eye(3)[:, :2]
        fit = rotation_for_translation(rig.K, feats_a.uv_ideal[qa], feats_b.uv_ideal[qb],
                                       im.T_a_b, axes_cam, sigma_px, cfg.two_view.min_inliers)
        if fit is None:
            return im.T_a_b, im.sigma_rot_rad
        R_a_b, inliers = fit
        off = rotation_angle(im.T_a_b[:3, :3].T @ R_a_b)
        # how far the head is off its commanded pose, frame to frame: the tracker's first
        # measure of the camera's roll and pitch spread
        self._mapper.record_tilt(off)
        if off <= cfg.known_rotation_check_sigmas * im.sigma_rot_rad \
                or off > cfg.known_rotation_max_rad:
            return im.T_a_b, im.sigma_rot_rad
        log.info("init frame %d: the images turn the known motion by %.2f deg (%d inliers)",
                 im.frame_b, np.degrees(off), inliers)
        self._state.init_rotation_corrections += 1
        # The head tilts about its floor contact (the body origin), not about the
        # camera: the camera moves with the tilt, by the camera's height times its angle
        # (2 mm of a 34 mm step for 3 deg of roll, 6 % of the map's scale).
        pivot_cam = rig.T_cam_body[:3, 3]
        T_a_b = tilted_about(im.T_a_b, R_a_b, pivot_cam)
        refit = rotation_for_translation(rig.K, feats_a.uv_ideal[qa], feats_b.uv_ideal[qb],
                                         T_a_b, axes_cam, sigma_px, cfg.two_view.min_inliers)
        if refit is not None:  # the rotation again, for the moved translation's epipoles
            T_a_b = tilted_about(im.T_a_b, refit[0], pivot_cam)
        return T_a_b, max(im.sigma_rot_rad, off)


def tilted_about(T_a_b: FloatArray, R_a_b: FloatArray, pivot_b: FloatArray) -> FloatArray:
    """The motion ``T_a_b`` (4,4; camera b in camera a) with camera b's rotation ``R_a_b``
    (3,3) instead, camera b turned about the point ``pivot_b`` (3,; in camera b's frame,
    m) rather than about its own centre: the pivot stays where ``T_a_b`` puts it."""
    R0, t0 = T_a_b[:3, :3], T_a_b[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R_a_b
    out[:3, 3] = t0 + R0 @ pivot_b - R_a_b @ pivot_b
    return out


class OdometryInitializer:
    """The fallback start: no two-view initialization in time, so the map starts from
    odometry-only keyframes (the frame is handled as lost)."""

    def __init__(self, mapper: Mapper, tracker: Tracker, state: TrackState):
        self._mapper, self._tracker, self._state = mapper, tracker, state

    def start(self, inp: FrameInput, feats: Features, T_pred: FloatArray,
              cov_pred: FloatArray) -> FrameResult:
        """Start the map at the odometry's pose ``T_pred`` (4,4), covariance (3,3)."""
        st = self._state
        log.info("no two-view init after %d frames; starting from odometry", st.init_attempts)
        st.initialized = True
        st.init_model = "odometry"
        # lost() extends nothing: the segments since the keyframe are queued already.
        st.lost_streak = 0
        self._mapper.frames_since_kf -= 1
        return self._tracker.lost(inp, feats, T_pred, cov_pred, 0, 0)


class TwoViewInitializer:
    """No known initial motion: the two-view geometry of a frame against the first
    keyframe, scaled by the odometry since then."""

    def __init__(self, rig: Rig, config: LocalizerConfig, smoother: Smoother, mapper: Mapper,
                 blocks: CalibrationBlocks, state: TrackState, fallback: OdometryInitializer):
        self._rig, self._config, self._smoother = rig, config, smoother
        self._mapper, self._blocks, self._state = mapper, blocks, state
        self._fallback = fallback

    def frame(self, inp: FrameInput, feats: Features) -> FrameResult:
        """Try the two-view initialization of this frame against the first keyframe.
        Until it succeeds the frame is lost, its pose from odometry; after
        ``two_view_max_frames`` failures, odometry-only keyframes start the map."""
        cfg, st, mapper, sm = self._config, self._state, self._mapper, self._smoother
        assert mapper.last_kf is not None
        mapper.segments_since_kf.extend(inp.segments)
        mapper.frames_since_kf += 1
        st.init_attempts += 1
        ref = mapper.keyframes[mapper.last_kf]
        T_a = sm.pose(mapper.last_kf)
        scale = self._blocks.speed_scale() or 1.0
        segs = [Segment(s.v_mps * scale, s.omega_rps, s.dt_s) for s in mapper.segments_since_kf]
        if not cfg.odometry.use_factors:
            segs = []  # odometry off: none of its records either (a monocular run)
        T_odo, cov_odo = compose_segments(segs, self._rig.noise)
        T_ab = self._motion(ref, feats, T_odo)
        if T_ab is not None:
            return self._start(inp, feats, ref, T_a, T_ab)
        moved = float(np.linalg.norm(T_odo[:3, 3])) > 1e-9
        if st.init_attempts >= cfg.initialization.two_view_max_frames and moved:
            # (without a motion to start from, two-view initialization goes on trying)
            return self._fallback.start(inp, feats, T_a @ T_odo, cov_odo)
        turned = None
        if not moved:
            # No odometry, or none that moved: the camera may be turning in place; its
            # orientation is tracked while the translation waits for parallax.
            turned = turn_from_matches(self._rig, cfg, ref.features, feats)
        if turned is not None:
            st.frames_rotation_only += 1
            st.frame_refs.append(FrameRef(inp.index, inp.t, mapper.last_kf, turned))
            return FrameResult(inp.index, inp.t, True, None, 0, 0, 0.0, 0.0)
        coasting = st.restarts and not cfg.odometry.use_factors
        st.frame_refs.append(FrameRef(inp.index, inp.t, mapper.last_kf,
                                      self._coasting() if coasting else T_odo))
        return FrameResult(inp.index, inp.t, False, None, 0, 0, 0.0, 0.0)

    def _coasting(self) -> FloatArray:
        """Body motion (4,4) since the reference keyframe of a frame after a restart
        that no turn explains: the motion per frame before the loss, once per frame."""
        return np.linalg.matrix_power(self._state.velocity_T,
                                      max(self._mapper.frames_since_kf, 1))

    def _start(self, inp: FrameInput, feats: Features, ref: Keyframe, T_a: FloatArray,
               T_ab: FloatArray) -> FrameResult:
        """The map's start at this frame: a keyframe at ``T_a @ T_ab``."""
        st, mapper, sm = self._state, self._mapper, self._smoother
        frames = max(mapper.frames_since_kf, 1)  # since the reference keyframe
        T_ab = self._in_old_unit(T_ab, frames)
        T_b = T_a @ T_ab
        empty = np.zeros(0, np.int64)
        st.lost_streak = 0
        kf = mapper.make_keyframe(inp.index, feats, T_b, empty, empty, allow_unlinked=True)
        if not self._config.odometry.use_factors:
            # No odometry: the two-view translation's length is the map's unit.
            step = max(float(np.linalg.norm(T_ab[:3, 3])), 1e-6)
            cov6 = np.diag([0.05**2] * 3 + [(0.05 * step) ** 2] * 3)
            sm.add_between(ref.kf, kf, T_ab, cov6)
        update_ms = sm.update().update_ms
        st.initialized = True
        st.init_model = "two_view"
        st.last_body = sm.pose(kf)
        st.last_body_cov = np.zeros((3, 3))
        st.velocity_T = per_frame_motion(np.linalg.inv(T_a) @ st.last_body, frames)
        st.frame_refs.append(FrameRef(inp.index, inp.t, kf, np.eye(4)))
        n = int(np.sum(mapper.keyframes[kf].lm_of_kp >= 0))
        log.info("two-view init at frame %d: %d landmarks", inp.index, n)
        return FrameResult(inp.index, inp.t, True, kf, n, n, 0.0, update_ms)

    def _in_old_unit(self, T_ab: FloatArray, frames: int) -> FloatArray:
        """``T_ab`` of a new start without odometry after a restart, its translation
        scaled to the motion per frame before tracking was lost times the ``frames``
        since the restart (the old map's unit carried on); otherwise ``T_ab`` as it is."""
        st = self._state
        step = float(np.linalg.norm(T_ab[:3, 3]))
        if self._config.odometry.use_factors or not st.restarts or st.restart_step_m <= 0.0 \
                or step < 1e-9:
            return T_ab
        out = T_ab.copy()
        out[:3, 3] *= st.restart_step_m * frames / step
        return out

    def _motion(self, ref: Keyframe, feats: Features, T_odo: FloatArray) -> FloatArray | None:
        """Body motion (4,4) from keyframe ``ref`` to this frame by the two-view
        geometry, scaled by the odometry ``T_odo``; None when not well determined."""
        cfg, rig = self._config, self._rig
        two_view = cfg.initialization.two_view
        if len(feats) < two_view.min_inliers or len(ref.features) < two_view.min_inliers:
            return None
        allowed = None
        if cfg.odometry.use_factors and np.linalg.norm(T_odo[:3, 3]) > 1e-9:
            # The odometry's motion gates the candidates by a wide epipolar band (its
            # rotation may be off by a degree or two): far more correct matches on
            # repetitive texture than an ungated ratio test keeps.
            T_a = self._smoother.pose(ref.kf)
            F = fundamental(rig.K, T_a @ rig.T_body_cam, T_a @ T_odo @ rig.T_body_cam)
            la = np.c_[ref.features.uv_ideal, np.ones(len(ref.features))] @ F.T
            la /= np.linalg.norm(la[:, :2], axis=1, keepdims=True) + 1e-12
            d = np.abs(la @ np.c_[feats.uv_ideal, np.ones(len(feats))].T)
            allowed = d <= two_view.odometry_gate_frac * rig.camera.width
        qa, qb = mutual_matches(ref.features.descriptors, feats.descriptors,
                                cfg.tracking.max_match_distance, 0.8, allowed)
        if qa.size < two_view.min_inliers:
            return None
        sigma = two_view.sigma_px * rig.pixel_noise_scale()
        prior = rig.T_cam_body @ T_odo @ rig.T_body_cam if cfg.odometry.use_factors else None
        res = two_view_pose(rig.K, ref.features.uv_ideal[qa], feats.uv_ideal[qb],
                            replace(two_view, sigma_px=sigma), T_a_b_prior=prior)
        if res is None:
            return None
        if not cfg.odometry.use_factors:
            return rig.T_body_cam @ res.T_a_b @ rig.T_cam_body
        odo_step = float(np.linalg.norm(T_odo[:3, 3]))
        if odo_step < 1e-6:
            return None
        T_ab, s = scale_to_odometry(res.T_a_b, rig.T_body_cam, T_odo)
        # The visual direction of travel must agree with the odometry's.
        t_vis = T_ab[:3, 3]
        cos = float(t_vis @ T_odo[:3, 3]) / max(np.linalg.norm(t_vis) * odo_step, 1e-12)
        if s <= 0 or cos < np.cos(np.deg2rad(30.0)):
            log.info("two-view motion disagrees with odometry (cos %.2f)", cos)
            return None
        log.info("two-view %s: R_H %.2f, parallax %.2f deg, scale %.3f m", res.model.value,
                 res.ratio_h, np.degrees(res.parallax_rad), s)
        return T_ab
