"""The estimator's face: frames in (``Localizer.process``), poses, map and odometry
calibration out. Inside: the initializers (known motion, two-view, odometry), the
tracker, the mapper, the calibration blocks, the re-association, and the iSAM2 back end.

Pose convention: every pose is ``T_world_body`` (4,4) unless named ``T_world_cam``;
the camera is ``T_world_body @ T_body_cam``. The world frame is the body frame at the
first frame (on the floor, x forward). Pixels handed to the back end are undistorted
(ideal pinhole, same K).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sgnav.backend.odometry import OdometryNoise
from sgnav.backend.smoother import Smoother
from sgnav.camera import CameraModel
from sgnav.errors import SgnavError
from sgnav.frontend.features import Features
from sgnav.localization.calibration_blocks import CalibrationBlocks
from sgnav.localization.config import LocalizerConfig
from sgnav.localization.floor_priors import scale_disagreement
from sgnav.localization.initializers import (
    KnownMotionInitializer,
    OdometryInitializer,
    TwoViewInitializer,
)
from sgnav.localization.inputs import FrameInput
from sgnav.localization.mapper import Mapper
from sgnav.localization.reassociation import Reassociator
from sgnav.localization.state import FloatArray, FrameResult, Rig, TrackState
from sgnav.localization.tracker import Tracker

__all__ = ["FrameResult", "Localizer", "LocalizerStats", "Observations",
           "OdometryCalibration", "SolverRecovery"]


@dataclass(frozen=True)
class OdometryCalibration:
    """The latest odometry self-calibration: speed scale (true / commanded) and turn-rate
    bias (rad/s; true = odometry + bias); None where not calibrated."""

    speed_scale: float | None
    turn_bias_rps: float | None


@dataclass(frozen=True)
class LocalizerStats:
    """Counts over the processed frames, and how the map was started (``known_motion``,
    ``two_view``, ``odometry``; None: not yet)."""

    frames: int
    frames_tracked: int
    frames_lost: int
    keyframes: int
    init_model: str | None
    frames_rotation_only: int = 0  # tracked frames (before the map) whose turn alone was found
    map_restarts: int = 0  # new two-view starts after tracking was lost (no odometry)
    init_rotation_corrections: int = 0  # manoeuvre frames whose known rotation the images corrected


@dataclass(frozen=True)
class Observations:
    """The graph's landmark observations (its active projection factors), one row each:
    the landmark's id (N,), the index of the observing keyframe's frame (N,), and the
    undistorted pixel measured there (N,2)."""

    landmark_ids: NDArray[np.int64]
    frames: NDArray[np.int64]
    uv_ideal_px: FloatArray


@dataclass(frozen=True)
class SolverRecovery:
    """One recovery of the back end from an indeterminate system
    (``sgnav.backend.recovery``): the variable (GTSAM symbol, e.g. ``s6``), what was done
    (``prior`` or ``retired``), in which solve (``isam2`` or ``batch``), and the index of
    the frame being processed then (None: after the frames, in the batch solve)."""

    symbol: str
    action: str
    solve: str
    frame: int | None

    def to_dict(self) -> dict[str, Any]:
        return {"symbol": self.symbol, "action": self.action, "solve": self.solve,
                "frame": self.frame}


class Localizer:
    """Monocular localization and mapping with a unicycle motion prior.

    camera: the camera model (distorted). T_body_cam: (4,4). noise: odometry noise.
    config: the settings as they are used (``sgnav.run_settings.run_settings`` derives a
    run's).
    smoother: the back end to build the graph in (default: a new one of
    ``config.backend``), given by tests that inspect the graph.
    """

    def __init__(self, camera: CameraModel, T_body_cam: FloatArray, noise: OdometryNoise,
                 config: LocalizerConfig | None = None, smoother: Smoother | None = None):
        config = config or LocalizerConfig()
        rig = Rig.of(camera, T_body_cam, noise)
        self._rig, self._floor_config = rig, config.floor
        self._smoother = smoother or Smoother(rig.K, rig.T_body_cam, config.backend)
        self._state = TrackState()
        self._results: list[FrameResult] = []
        blocks = CalibrationBlocks(self._smoother, config.odometry)
        self._blocks = blocks
        self._mapper = Mapper(rig, config, self._smoother, blocks, self._state)
        self._tracker = Tracker(rig, config, self._smoother, self._mapper, blocks, self._state)
        self._known_motion = KnownMotionInitializer(rig, config, self._smoother, self._mapper,
                                                    self._state)
        self._two_view = TwoViewInitializer(
            rig, config, self._smoother, self._mapper, blocks, self._state,
            OdometryInitializer(self._mapper, self._tracker, self._state))
        self._reassociator = Reassociator(rig, config, self._smoother, self._mapper)
        self._recoveries: list[SolverRecovery] = []

    def process(self, inp: FrameInput, features: Features | None) -> FrameResult:
        """Track one frame (``features`` None: the image was unusable). Raises
        LocalizationError when the inputs cannot be used (an init motion from a frame
        that is not a keyframe, a keyframe with neither landmarks nor odometry); a frame
        whose processing raised is not counted as processed."""
        t0 = time.perf_counter()
        feats = features if features is not None else Features.empty()
        try:
            if not self._mapper.keyframes:
                res = self._known_motion.first_frame(inp, feats)
            elif inp.is_init:
                res = self._known_motion.init_frame(inp, feats)
            elif not self._state.initialized:
                res = self._two_view.frame(inp, feats)
            else:
                res = self._tracker.track(inp, feats)
        finally:
            self._note_recoveries(inp.index)
        res.frame_ms = (time.perf_counter() - t0) * 1e3
        res.keypoints_uv = feats.uv
        self._results.append(res)
        return res

    # -- queries -------------------------------------------------------------------------
    def T_world_body_at(self, i: int) -> FloatArray:
        """``T_world_body`` (4,4) of the i-th processed frame (negative: from the latest;
        -1 for planner and controller), from its keyframe's current estimate. Raises
        IndexError when no such frame was processed."""
        ref = self._state.frame_refs[i]
        return self._smoother.pose(ref.kf) @ ref.T_kf_body

    def trajectory_cam(self, refresh: bool = True) -> tuple[FloatArray, FloatArray]:
        """(timestamps (N,), T_world_cam (N,4,4)) of every processed frame, from the
        smoothed keyframes and each frame's pose relative to its keyframe.

        ``refresh`` False: at the estimate as it stands, without reading the back end's
        full solution (after a failed update that solution may be incomplete): older
        keyframes as last read back. Frames from the first whose keyframe has no
        estimate on are left out, so the trajectory ends at the last good frame."""
        if refresh:
            self._smoother.refresh()
        ts, poses = [], []
        for _frame, t, kf, T_kf_body in self._state.frame_refs[:len(self._results)]:
            if not refresh and not self._smoother.has_pose(kf):
                break
            T_world_body = self._smoother.pose(kf) @ T_kf_body
            ts.append(t)
            poses.append(T_world_body @ self._rig.T_body_cam)
        return np.array(ts), np.array(poses).reshape(-1, 4, 4)

    def map(self, refresh: bool = True) -> tuple[NDArray[np.int64], FloatArray]:
        """The whole map: (ids (N,) ascending, positions (N,3) in the world frame (m)) of
        the graph's landmarks, at the full (refreshed) estimate. ``refresh`` False: at
        the estimate as it stands (see ``trajectory_cam``), of the landmarks it has."""
        if refresh:
            self._smoother.refresh()
        ids = np.array(sorted(self._smoother.landmarks), dtype=np.int64)
        if not refresh:
            ids = ids[self._smoother.have_landmarks(ids)]
        return ids, self._smoother.landmark_positions(ids)

    def local_map(self) -> tuple[NDArray[np.int64], FloatArray, NDArray[np.int64]]:
        """The local map: (ids (N,), positions (N,3) in the world frame (m), observation
        counts (N,)) of the landmarks the last ``local_map_keyframes`` keyframes observe
        (not culled). Cheap, unlike ``map``: it forces no full estimate refresh; these
        landmarks are within the window the back end refreshes after every update."""
        ids = np.sort(self._mapper.local_map())
        return (ids, self._smoother.landmark_positions(ids),
                self._smoother.observation_counts(ids.tolist()))

    def observation_geometry(self, ids: list[int], tracked_only: bool = False
                             ) -> tuple[FloatArray, FloatArray]:
        """(parallax (N,) rad, baseline (N,) m) of each landmark's first and last
        observing cameras (``Smoother.observation_geometry``); with ``tracked_only``,
        of the keyframes of tracked frames alone (a lost frame's is posed by odometry)."""
        skip = ({kf for kf, rec in self._mapper.keyframes.items() if not rec.tracked}
                if tracked_only else set())
        return self._smoother.observation_geometry(ids, skip)

    def keyframe_landmark_ids(self) -> list[tuple[int, NDArray[np.int64]]]:
        """Per keyframe in order: its frame's index and each of its keypoints' landmark
        id (-1: none), a copy."""
        return [(rec.frame, rec.lm_of_kp.copy()) for rec in self._mapper.keyframes.values()]

    def observations(self) -> Observations:
        """Every landmark observation in the graph now (a keyframe's pose is its frame's
        in ``trajectory_cam``)."""
        lms, kfs, uv = self._smoother.observations()
        frame_of_kf = {kf: rec.frame for kf, rec in self._mapper.keyframes.items()}
        frames = np.array([frame_of_kf[int(k)] for k in kfs], dtype=np.int64)
        return Observations(lms, frames, uv)

    def frame_results(self) -> list[FrameResult]:
        """What each processed frame gave, in order (the records themselves)."""
        return list(self._results)

    def odometry_calibration(self) -> OdometryCalibration:
        """The latest speed scale and turn-rate bias estimates."""
        return OdometryCalibration(self._blocks.speed_scale(), self._blocks.turn_bias())

    def floor_evidence(self) -> dict[str, object]:
        """What the fitted floors said: keyframes tried and with a floor, the inliers',
        tilts' and scale ratios' spread (``FloorEvidence.summary``)."""
        return self._mapper.floor.evidence.summary()

    def scale_sources(self) -> dict[str, object]:
        """The map's scale as each source sees it: the fitted floors (``floor_map_scale``,
        1 = metric), the odometry (``odometry_map_scale``, the map's path over the
        uncalibrated odometry's), and why they disagree (``disagreement``, or None)."""
        floor = self.floor_evidence()
        odometry = self._mapper.odometry_map_ratio()
        return {"floor_map_scale": floor.get("scale_ratio_median"),
                "odometry_map_scale": odometry,
                "disagreement": scale_disagreement(floor, odometry, self._floor_config)}

    def stats(self) -> LocalizerStats:
        """Frame and keyframe counts so far."""
        tracked = sum(1 for r in self._results if r.tracked)
        return LocalizerStats(len(self._results), tracked, len(self._results) - tracked,
                              len(self._mapper.order), self._state.init_model,
                              self._state.frames_rotation_only, self._state.restarts,
                              self._state.init_rotation_corrections)

    def recoveries(self) -> list[SolverRecovery]:
        """What the back end did so far to solve an indeterminate system, in order."""
        self._note_recoveries(None)
        return list(self._recoveries)

    def _note_recoveries(self, frame: int | None) -> None:
        """Record the back end's new recoveries as made while processing ``frame``."""
        for r in self._smoother.recoveries()[len(self._recoveries):]:
            self._recoveries.append(SolverRecovery(r.symbol, r.action, r.solve, frame))

    # -- the batch solve -----------------------------------------------------------------
    def optimize_batch(self) -> dict[str, Any]:
        """The batch solve of the whole run after the online pass, with re-association
        (``Reassociator.optimize_batch``); returns its figures. On an SgnavError the
        estimate is the online one again (iSAM2's, which the batch solve does not
        change; the landmarks it merged or retired stay so), and the error is raised."""
        try:
            return self._reassociator.optimize_batch()
        except SgnavError:
            self._smoother.refresh(force=True)
            raise
        finally:
            self._note_recoveries(None)

    def reassociate(self) -> dict[str, float]:
        """One re-association pass at the current estimate (of a flushed back end), without
        a solve (``Reassociator.reassociate``); returns its counts."""
        return self._reassociator.reassociate()
