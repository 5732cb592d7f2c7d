"""Tracking of one frame against the local map: the motion-prior prediction, guided
matching, pose refinement, the keyframe decision, and carrying on from odometry when
tracking fails."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sgnav.backend.odometry import Segment, compose_segments
from sgnav.backend.smoother import Smoother
from sgnav.frontend.features import Features
from sgnav.frontend.matching import guided_match, mutual_matches
from sgnav.frontend.motion_prior import (
    consistent_with_prediction,
    planar_delta,
    search_radii,
    slip_shortfall,
)
from sgnav.frontend.pose_refine import prior_information, refine_body_pose
from sgnav.frontend.triangulation import project
from sgnav.frontend.two_view import rotation_only
from sgnav.localization.calibration_blocks import CalibrationBlocks
from sgnav.localization.config import LocalizerConfig
from sgnav.localization.inputs import FrameInput
from sgnav.localization.mapper import Mapper
from sgnav.localization.state import FloatArray, FrameRef, FrameResult, Rig, TrackState

log = logging.getLogger(__name__)


@dataclass
class _Match:
    """A frame matched against the local map: tracked or not, the (refined or
    predicted) body pose, and the inlier keypoints with their landmarks."""

    tracked: bool
    T_est: FloatArray
    inliers: int
    n_matches: int
    inlier_kp: NDArray[np.int64]
    inlier_lm: NDArray[np.int64]
    slip_m: float = 0.0  # forward shortfall against the prediction, within the slip allowance


def turn_from_matches(rig: Rig, config: LocalizerConfig, ref: Features,
                      feats: Features) -> FloatArray | None:
    """Body motion (4,4) from the frame of ``ref`` to that of ``feats``: a turn about the
    camera centre found from their descriptor matches alone (``rotation_only``), or
    None when the matches are not explained by a turn."""
    qa, qb = mutual_matches(ref.descriptors, feats.descriptors,
                            config.tracking.max_match_distance, 0.8, None)
    R_a_b = rotation_only(rig.K, ref.uv_ideal[qa], feats.uv_ideal[qb],
                          config.tracking.min_inliers,
                          2.0 * rig.pixel_noise_scale())
    if R_a_b is None:
        return None
    T_cam = np.eye(4)
    T_cam[:3, :3] = R_a_b
    return rig.T_body_cam @ T_cam @ rig.T_cam_body


class Tracker:
    """Tracks each nominal frame after the initialization."""

    def __init__(self, rig: Rig, config: LocalizerConfig, smoother: Smoother, mapper: Mapper,
                 blocks: CalibrationBlocks, state: TrackState):
        self._rig, self._config, self._smoother = rig, config, smoother
        self._mapper, self._blocks, self._state = mapper, blocks, state

    def track(self, inp: FrameInput, feats: Features) -> FrameResult:
        """Track frame ``inp`` (keypoints ``feats``); a keyframe when it moved enough,
        lost few landmarks or waited long enough; lost when matching fails."""
        cfg, st, mapper = self._config, self._state, self._mapper
        T_pred, cov_pred = self._predict(inp)
        mapper.segments_since_kf.extend(inp.segments)
        widen = cfg.tracking.prior.lost_factor if st.lost_streak else 1.0
        if st.lost_streak:
            cov_pred = cov_pred * cfg.tracking.prior.lost_factor**2
        ids = mapper.local_map()
        m = self._match(feats, ids, T_pred, cov_pred, widen)
        if not m.tracked:
            res = self.lost(inp, feats, m.T_est, cov_pred, m.n_matches, m.inliers)
            res.guided = True
            return res
        np.add.at(mapper.landmarks.found, m.inlier_lm, 1)
        mapper.slip_since_kf_m += m.slip_m
        mapper.record_tilt(planar_delta(T_pred, m.T_est)[1])
        assert st.last_body is not None
        st.lost_streak = 0
        st.velocity_T = np.linalg.inv(st.last_body) @ m.T_est
        st.last_body = m.T_est
        st.last_body_cov = np.zeros((3, 3))
        mapper.frames_since_kf += 1
        assert mapper.last_kf is not None
        T_kf = self._smoother.pose(mapper.last_kf)
        update_ms = 0.0
        kf_id = None
        if self._needs_keyframe(T_kf, m.T_est, m.inliers, len(ids), len(feats)):
            kf_id = mapper.make_keyframe(inp.index, feats, m.T_est, m.inlier_kp, m.inlier_lm)
            update_ms = self._smoother.update().update_ms
            st.last_body = self._smoother.pose(kf_id)
            st.frame_refs.append(FrameRef(inp.index, inp.t, kf_id, np.eye(4)))
        else:
            T_kf_body = np.linalg.inv(T_kf) @ m.T_est
            st.frame_refs.append(FrameRef(inp.index, inp.t, mapper.last_kf, T_kf_body))
        mask = np.zeros(len(feats), dtype=bool)
        mask[m.inlier_kp] = True
        return FrameResult(inp.index, inp.t, True, kf_id, m.inliers, m.n_matches, 0.0,
                           update_ms, tracked_mask=mask, guided=True)

    def _match(self, feats: Features, ids: NDArray[np.int64], T_pred: FloatArray,
               cov_pred: FloatArray, widen: float) -> _Match:
        """Guided matching of the local map ``ids`` projected at ``T_pred`` (search radii
        from ``cov_pred``, widened by ``widen``), then pose refinement; tracked when
        enough inliers agree with the prediction."""
        cfg, rig, lms = self._config, self._rig, self._mapper.landmarks
        empty = np.zeros(0, np.int64)
        out = _Match(False, T_pred, 0, 0, empty, empty)
        if not (ids.size and len(feats)):
            return out
        P = self._smoother.landmark_positions(ids)
        T_cam_world = rig.T_cam_body @ np.linalg.inv(T_pred)
        uv_pred, z = project(rig.K, T_cam_world, P)
        width, height = rig.camera.width, rig.camera.height
        vis = (z > 0.02) & (uv_pred[:, 0] > -20) & (uv_pred[:, 0] < width + 20) \
            & (uv_pred[:, 1] > -20) & (uv_pred[:, 1] < height + 20)
        vis_idx = np.nonzero(vis)[0]
        lms.visible[ids[vis_idx]] += 1  # the local map's ids are distinct
        excess = self._mapper.tilt_excess()  # 0: the stated tilt, in the windows' base_px
        radii = search_radii(rig.K, z[vis_idx], cov_pred, cfg.tracking.prior, widen, excess)
        desc = lms.descriptor[ids[vis_idx]]
        q, k = guided_match(uv_pred[vis_idx], radii, desc, feats.uv_ideal,
                            feats.descriptors, cfg.tracking.max_match_distance)
        out.n_matches = int(q.size)
        if q.size < cfg.tracking.min_inliers // 2:
            return out
        lm_sel = vis_idx[q]
        info = prior_information(cov_pred, rig.noise.sigma_z_m * 2,
                                 max(rig.noise.sigma_roll_pitch_rad, excess) * 2)
        T_ref, inl, _err = refine_body_pose(rig.K, rig.T_body_cam, T_pred, info,
                                            P[lm_sel], feats.uv_ideal[k], cfg.tracking.refine)
        out.inliers = int(inl.sum())
        assert self._state.last_body is not None
        step_m = float((np.linalg.inv(self._state.last_body) @ T_pred)[0, 3])
        if out.inliers >= cfg.tracking.min_inliers and consistent_with_prediction(
                T_pred, T_ref, cov_pred, cfg.tracking.prior, sigma_tilt_rad=excess,
                step_m=step_m):
            out.tracked = True
            out.slip_m = slip_shortfall(T_pred, T_ref, step_m, cfg.tracking.prior)
            out.T_est = T_ref
            out.inlier_kp = k[inl]
            out.inlier_lm = ids[lm_sel[inl]]
        return out

    def _needs_keyframe(self, T_kf: FloatArray, T_est: FloatArray, inliers: int,
                        n_local: int, n_keypoints: int) -> bool:
        """Whether a tracked frame at ``T_est`` becomes a keyframe: it moved enough from
        the last keyframe ``T_kf``, tracked too few of the local map's ``n_local``
        landmarks, or the keyframe gap is full."""
        cfg = self._config
        D = np.linalg.inv(T_kf) @ T_est
        moved = np.linalg.norm(D[:3, 3]) >= cfg.keyframes.min_translation_m or np.arccos(
            np.clip((np.trace(D[:3, :3]) - 1) / 2, -1, 1)) >= cfg.keyframes.min_rotation_rad
        n_local = max(n_local, 1)
        return bool(moved or inliers < cfg.keyframes.tracked_ratio * min(n_local, n_keypoints)
                    or self._mapper.frames_since_kf >= cfg.keyframes.max_gap)

    def lost(self, inp: FrameInput, feats: Features, T_pred: FloatArray,
             cov_pred: FloatArray, n_matches: int, inliers: int) -> FrameResult:
        """Tracking failed: the pose carries on from odometry. With odometry factors the
        frame still becomes a keyframe (odometry-only pose) whose new landmarks keep the
        local map alive, so that the next frames can be tracked again."""
        st, mapper = self._state, self._mapper
        assert st.last_body is not None and mapper.last_kf is not None
        st.lost_streak += 1
        if not self._config.odometry.use_factors:
            T_pred = self._turned_in_place(feats, T_pred)
        st.last_body = T_pred
        st.last_body_cov = cov_pred
        mapper.frames_since_kf += 1
        log.info("frame %d lost (%d matches, %d inliers)", inp.index, n_matches, inliers)
        update_ms = 0.0
        kf_id = None
        if self._config.odometry.use_factors and len(feats):
            empty = np.zeros(0, np.int64)
            kf_id = mapper.make_keyframe(inp.index, feats, T_pred, empty, empty, tracked=False)
            update_ms = self._smoother.update().update_ms
            st.last_body = self._smoother.pose(kf_id)
            st.frame_refs.append(FrameRef(inp.index, inp.t, kf_id, np.eye(4)))
        elif self._restarts_now(feats):
            kf_id = self._restart(inp, feats, T_pred)
        else:
            T_kf_body = np.linalg.inv(self._smoother.pose(mapper.last_kf)) @ T_pred
            st.frame_refs.append(FrameRef(inp.index, inp.t, mapper.last_kf, T_kf_body))
        return FrameResult(inp.index, inp.t, False, kf_id, inliers, n_matches, 0.0, update_ms)

    def _turned_in_place(self, feats: Features, T_pred: FloatArray) -> FloatArray:
        """``T_pred`` (4,4) of a lost frame without odometry, its camera's orientation
        replaced by the turn from the last keyframe found from the matches alone, when
        one is (a fast turn is what loses a hand-held camera; far points still give it);
        the position stays the constant-velocity guess."""
        kf = self._mapper.last_kf
        assert kf is not None
        turned = turn_from_matches(self._rig, self._config,
                                   self._mapper.keyframes[kf].features, feats)
        if turned is None:
            return T_pred
        T_bc, T_cb = self._rig.T_body_cam, self._rig.T_cam_body
        T_world_cam = T_pred @ T_bc
        T_world_cam[:3, :3] = (self._smoother.pose(kf) @ turned @ T_bc)[:3, :3]
        return T_world_cam @ T_cb

    def _typical_step_m(self) -> float:
        """The median distance between consecutive keyframes of the map so far (its
        units); 0 with fewer than two keyframes."""
        order = self._mapper.order
        if len(order) < 2:
            return 0.0
        P = np.array([self._smoother.pose(kf)[:3, 3] for kf in order])
        return float(np.median(np.linalg.norm(np.diff(P, axis=0), axis=1)))

    def _restarts_now(self, feats: Features) -> bool:
        """Whether a run without odometry, lost ``restart_after_lost`` frames in a row,
        starts over here: nothing else would bring the pose back once the camera has
        left the local map."""
        after = self._config.initialization.restart_after_lost
        return (after > 0 and self._state.lost_streak >= after
                and len(feats) >= self._config.initialization.two_view.min_inliers)

    def _restart(self, inp: FrameInput, feats: Features, T_pred: FloatArray) -> int:
        """This frame becomes the reference of a new two-view start: a keyframe held at
        its predicted pose ``T_pred`` by a prior (no landmark and no odometry tie it to
        the old map), the new start's unit the last tracked motion per frame."""
        st, mapper = self._state, self._mapper
        step_m = self._typical_step_m()
        kf = mapper.new_keyframe(inp.index, feats, T_pred, False, prior=True)
        mapper.kf_of_frame[inp.index] = kf
        mapper.last_kf = kf
        mapper.segments_since_kf = []
        mapper.frames_since_kf = 0
        self._smoother.update()
        st.initialized = False
        st.init_attempts = 0
        st.restarts += 1
        # a camera that stood still or turned in place before the loss moved next to
        # nothing: the new start's unit is then half the old map's typical step
        st.restart_step_m = max(float(np.linalg.norm(st.velocity_T[:3, 3])), 0.5 * step_m)
        st.frame_refs.append(FrameRef(inp.index, inp.t, kf, np.eye(4)))
        log.info("frame %d: lost %d frames, the map starts over from here", inp.index,
                 st.lost_streak)
        return kf

    def _predict(self, inp: FrameInput) -> tuple[FloatArray, FloatArray]:
        """The body pose (4,4) at frame ``inp`` predicted from the last one, and its
        planar covariance (3,3)."""
        st = self._state
        assert st.last_body is not None
        if self._config.odometry.use_factors:
            scale = self._blocks.speed_scale() or 1.0
            bias = self._blocks.turn_bias() or 0.0
            segs = [Segment(s.v_mps * scale, s.omega_rps + bias, s.dt_s) for s in inp.segments]
            T_rel, cov = compose_segments(segs, self._rig.noise)
        else:
            # No odometry: constant velocity of the estimate, loose.
            T_rel = st.velocity_T
            step = np.linalg.norm(T_rel[:3, 3])
            cov = np.diag([(0.5 * step + 0.005) ** 2] * 2 + [np.deg2rad(3.0) ** 2])
        return st.last_body @ T_rel, cov + st.last_body_cov
