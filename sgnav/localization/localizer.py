"""The estimator: motion-prior tracking of each frame against the local map, keyframes,
landmark triangulation, known-motion initialization, and the iSAM2 back end.

Pose convention: every pose is ``T_world_body`` (4,4) unless named ``T_world_cam``;
the camera is ``T_world_body @ T_body_cam``. The world frame is the body frame at the
first frame (on the floor, x forward). Frames of the initial head manoeuvre are given a
"virtual body" pose such that their camera is ``T_world_body @ T_body_cam``.
Pixels handed to the back end are undistorted (ideal pinhole, same K).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sgnav.arrays import grown
from sgnav.backend.odometry import OdometryNoise, Segment, between_covariance, compose_segments
from sgnav.backend.smoother import BackendConfig, Smoother
from sgnav.camera import CameraModel
from sgnav.errors import LocalizationError
from sgnav.frontend.features import Features
from sgnav.frontend.matching import (
    epipolar_pairs,
    guided_match,
    mutual_matches,
    mutual_matches_among,
)
from sgnav.frontend.motion_prior import PriorConfig, consistent_with_prediction, search_radii
from sgnav.frontend.pose_refine import RefineConfig, prior_information, refine_body_pose
from sgnav.frontend.triangulation import TriangulationChecks, project, triangulate
from sgnav.frontend.two_view import TwoViewConfig, scale_to_odometry, two_view_pose
from sgnav.localization.inputs import FrameInput, InitMotion

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


class FloorFrame(Enum):
    WORLD = "world"  # the floor is the world's z = 0 (a flat floor: the simulator, rooms)
    KEYFRAME = "keyframe"  # the floor is z = 0 of the body that sees it (roads that climb)


@dataclass(frozen=True)
class LocalizerConfig:
    use_odometry_factors: bool = True
    # Self-calibration of the odometry's speed scale: one variable per block of
    # keyframes, a weak prior at 1 and a random walk between blocks.
    calibrate_speed_scale: bool = True
    scale_block_keyframes: int = 20
    scale_prior_sigma: float = 0.2
    scale_walk_sigma: float = 0.01
    # Self-calibration of the odometry's turn-rate bias (rad/s), blocks as the scale.
    calibrate_turn_bias: bool = True
    bias_prior_sigma_rps: float = 0.01
    bias_walk_sigma_rps: float = 0.0005
    min_inliers: int = 15
    local_map_keyframes: int = 8
    triangulate_with: int = 3  # previous keyframes searched for new landmarks
    max_match_distance: int = 64
    new_landmark_distance: int = 50
    epipolar_px: float = 2.0
    keyframe_min_translation_m: float = 0.01
    keyframe_min_rotation_rad: float = np.deg2rad(2.0)
    keyframe_tracked_ratio: float = 0.8
    keyframe_max_gap: int = 3
    cull_min_found_ratio: float = 0.25
    cull_min_visible: int = 4
    # The body on a planar floor: height and tilt priors per keyframe (None: off).
    planar_sigma_z_m: float | None = 0.001
    planar_sigma_tilt_rad: float = 0.005
    # With the planar priors on, the world frame is the floor's, and the first keyframe
    # fixes only x, y and yaw (the gauge); its height and tilt get the planar prior's
    # sigmas like every other keyframe's. Holding them at the level guess (False; always
    # so with the planar
    # priors off) holds the whole map in a frame tilted by the body's actual tilt at the
    # first frame (a few mrad), and the floor factors turn a tilt into a scale error.
    # Measured (`python tools/eval_localization.py --rf-seeds 0-2 --runs <8 field
    # navigation logs>`, 23 runs): ATE summed 192.8 mm with the old settings (this off,
    # no floor_max_distance_m), Sim(3) scale up to 2.5 % off; 75.3 mm and 1.0 % with
    # both; either alone is worse than neither (210.8 with this off, 230.4 mm without
    # the distance limit): the two biases had cancelled in part.
    gauge_level_free: bool = True
    # Floor prior: new landmarks within floor_band_m of z = 0 get a z-prior.
    floor_prior: bool = True
    floor_band_m: float = 0.004  # narrow: points just above the floor bias the scale
    floor_sigma_m: float = 0.003
    floor_frame: FloorFrame = FloorFrame.WORLD
    floor_tukey_c: float | None = None  # None: Huber kernel
    # Landmarks farther than this (horizontally, from the keyframe's body) get no floor
    # prior (None: no limit). Far points in the floor band are often not floor (the
    # bottom rows of boxes: a point above the floor pulled down along its ray moves
    # away, so the map grows), and a far floor point's height is poorly triangulated.
    floor_max_distance_m: float | None = 0.3
    # The floor prior's sigma grows with the point's distance d: hypot(floor_sigma_m,
    # d * floor_angle_sigma_rad). Near the horizon a height is an angle, and depth is
    # convex in it (h / tan(angle)): angular errors push far floor points outwards on
    # average and the map's scale up (measured: 1226x370 forward camera, scale 0.936
    # with equal sigmas, no distance limit). 0: equal sigmas.
    floor_angle_sigma_rad: float = 0.0
    # Runs without a known initial motion: two-view initialization against the first
    # frame, scale from the odometry, tried for up to two_view_max_frames frames.
    two_view: TwoViewConfig = field(default_factory=TwoViewConfig)
    two_view_max_frames: int = 10
    # Pixel windows of the motion prior are stated for 640 px wide images and scaled
    # with the image width.
    scale_pixels_with_image: bool = True
    # The batch solve's re-association (``Localizer.optimize_batch``): every keyframe is
    # searched for the map's landmarks at the smoothed poses, within this radius (px),
    # under this descriptor distance, seen within this angle and this distance ratio of
    # the view that created the landmark. Each pass is followed by a solve, and the
    # passes go on (up to reassociate_passes; 0: none) while one finds at least
    # reassociate_min_fraction of the graph's observations.
    reassociate_passes: int = 5
    reassociate_min_fraction: float = 0.01
    reassociate_px: float = 3.0
    reassociate_distance: int = 40
    reassociate_max_angle_rad: float = np.deg2rad(30.0)
    reassociate_max_distance_ratio: float = 1.6
    reassociate_merge_fraction: float = 0.05  # of the distance: how near merged ones lie
    backend: BackendConfig = field(default_factory=BackendConfig)
    prior: PriorConfig = field(default_factory=PriorConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    triangulation: TriangulationChecks = field(default_factory=TriangulationChecks)


@dataclass
class _Keyframe:
    kf: int
    frame: int
    features: Features
    lm_of_kp: NDArray[np.int64]
    is_init: bool


class _LandmarkTable:
    """The front end's record of each landmark, by landmark id (0, 1, ...): its
    descriptor (32 bytes, from the keyframe that created it), how often it was
    predicted in view and how often found there, whether it is culled. Arrays, so
    that a frame's bookkeeping over its local map is a few vectorised calls."""

    def __init__(self) -> None:
        self.size = 0
        self.descriptor = np.zeros((0, 32), np.uint8)
        self.visible = np.zeros(0, np.int64)
        self.found = np.zeros(0, np.int64)
        self.culled = np.zeros(0, bool)

    def add(self, descriptors: NDArray[np.uint8]) -> int:
        """New landmarks with these descriptors (N,32); returns the first one's id (the
        others follow in order)."""
        first, n = self.size, self.size + descriptors.shape[0]
        self.descriptor = grown(self.descriptor, n - 1, 1024)
        self.visible = grown(self.visible, n - 1, 1024)
        self.found = grown(self.found, n - 1, 1024)
        self.culled = grown(self.culled, n - 1, 1024)
        self.descriptor[first:n] = descriptors
        self.size = n
        return first


@dataclass
class FrameResult:
    index: int
    t: float
    tracked: bool
    keyframe: int | None
    inliers: int
    matches: int
    frame_ms: float
    update_ms: float
    keypoints_uv: FloatArray | None = None
    tracked_mask: NDArray[np.bool_] | None = None


class Localizer:
    """Monocular localization and mapping with a unicycle motion prior.

    camera: the camera model (distorted). T_body_cam: (4,4). noise: odometry noise.
    """

    def __init__(self, camera: CameraModel, T_body_cam: FloatArray, noise: OdometryNoise,
                 config: LocalizerConfig | None = None):
        self.camera = camera
        self.K = camera.K.copy()
        self.T_body_cam = np.asarray(T_body_cam, dtype=float)
        self.T_cam_body = np.linalg.inv(self.T_body_cam)
        self.noise = noise
        config = config or LocalizerConfig()
        if config.scale_pixels_with_image and camera.width != 640:
            k = camera.width / 640.0
            p = config.prior
            config = replace(config, prior=replace(p, base_px=p.base_px * k,
                                                   min_px=p.min_px * k, max_px=p.max_px * k))
        self.config = config
        self.smoother = Smoother(self.K, self.T_body_cam, self.config.backend)
        self._kfs: dict[int, _Keyframe] = {}
        self._kf_order: list[int] = []
        self._lms = _LandmarkTable()
        # The last nominal (non-manoeuvre) body pose estimate and its keyframe.
        self._last_body: FloatArray | None = None
        self._last_body_cov = np.zeros((3, 3))
        self._last_kf: int | None = None
        self._segments_since_kf: list[Segment] = []
        self._lost_streak = 0
        self._frames_since_kf = 0
        self._velocity_T: FloatArray = np.eye(4)  # last inter-frame motion, for no-odometry
        # Each frame's pose relative to its reference keyframe (for trajectory output).
        self.frame_refs: list[tuple[int, float, int, FloatArray]] = []
        self.results: list[FrameResult] = []
        self._frame_kf: dict[int, int] = {}
        self._scale_blocks: set[int] = set()
        self._bias_blocks: set[int] = set()
        # False until the map has a metric start: a known-motion init or a two-view init.
        self._initialized = False
        self._init_attempts = 0
        self.init_model: str | None = None  # how the run was initialized

    # -- public --------------------------------------------------------------------------
    def process(self, inp: FrameInput, features: Features | None) -> FrameResult:
        """Track one frame (``features`` None: the image was unusable)."""
        t0 = time.perf_counter()
        feats = features if features is not None else Features.empty()
        if not self._kfs:
            res = self._first_frame(inp, feats)
        elif inp.is_init:
            res = self._init_frame(inp, feats)
        elif not self._initialized:
            res = self._two_view_frame(inp, feats)
        else:
            res = self._track(inp, feats)
        res.frame_ms = (time.perf_counter() - t0) * 1e3
        res.keypoints_uv = feats.uv
        self.results.append(res)
        return res

    def trajectory_cam(self) -> tuple[FloatArray, FloatArray]:
        """(timestamps (N,), T_world_cam (N,4,4)) of every processed frame, from the
        smoothed keyframes and each frame's pose relative to its keyframe."""
        self.smoother.refresh()
        ts, poses = [], []
        for _frame, t, kf, T_kf_body in self.frame_refs:
            T_world_body = self.smoother.pose(kf) @ T_kf_body
            ts.append(t)
            poses.append(T_world_body @ self.T_body_cam)
        return np.array(ts), np.array(poses).reshape(-1, 4, 4)

    def map_points(self) -> tuple[NDArray[np.int64], FloatArray]:
        self.smoother.refresh()
        ids = sorted(self.smoother.landmarks)
        return np.array(ids, dtype=np.int64), self.smoother.landmark_positions(ids)

    def recent_map_points(self) -> tuple[NDArray[np.int64], FloatArray, NDArray[np.int64]]:
        """The local map: (ids (N,), positions (N,3) in the world frame (m), observation
        counts (N,)) of the landmarks the last ``local_map_keyframes`` keyframes observe
        (not culled). Cheap, unlike ``map_points``: it forces no full estimate refresh;
        these landmarks are within the window the back end refreshes after every update."""
        ids = np.sort(self._local_map())
        return (ids, self.smoother.landmark_positions(ids),
                self.smoother.observation_counts(ids.tolist()))

    @property
    def keyframe_count(self) -> int:
        return len(self._kf_order)

    def latest_body_pose(self) -> FloatArray:
        """Smoothed ``T_world_body`` of the latest frame (for planner and controller)."""
        _, t, kf, T_kf_body = self.frame_refs[-1]
        return self.smoother.pose(kf) @ T_kf_body

    def optimize_batch(self) -> dict[str, Any]:
        """The batch solve of a whole run (``--solver batch``): Levenberg-Marquardt over
        the whole graph (``Smoother.optimize_batch``), after each pass of
        ``reassociate``, which completes the graph with what the online pass could not
        see; a pass that finds little ends the passes.

        Returns ``passes``, per pass its re-association's counts and the solve's figures
        (``error_start``, ``error_round1``, ...), and over the passes the graph's error
        at the online estimate (the first pass's ``error_start``) and at the end
        (``error_end``), and the summed ``factors_dropped``, ``reassociated_observations``
        and ``merged_landmarks``, and ``reassociation_passes``."""
        cfg, sm = self.config, self.smoother
        sm.flush()
        passes: list[dict[str, float]] = []
        for _ in range(max(cfg.reassociate_passes, 1)):
            found = self.reassociate() if cfg.reassociate_passes else {}
            solved = sm.optimize_batch()
            passes.append({**found, **solved})
            if sum(found.values()) < cfg.reassociate_min_fraction * sm.observations()[0].size:
                break
        last_round = max(k for k in passes[-1] if k.startswith("error_round"))
        summed = ("factors_dropped", "reassociated_observations", "merged_landmarks")
        return {"error_start": passes[0]["error_start"], "error_end": passes[-1][last_round],
                **{key: sum(p.get(key, 0) for p in passes) for key in summed},
                "reassociation_passes": len(passes) if cfg.reassociate_passes else 0,
                "passes": passes}

    def reassociate(self) -> dict[str, float]:
        """Search every keyframe for the landmarks the online pass did not match there,
        at the smoothed estimate. Online, a frame is matched against the local map of the
        last keyframes only: a point seen again after a gap (a loss, an occlusion, a loop)
        becomes a new landmark, and a keypoint it was not matched to stays unused. A
        landmark found at a keypoint that has none gains that observation; found at a
        keypoint of another landmark, the two are merged (the younger into the older).

        Returns ``reassociated_observations`` and ``merged_landmarks``."""
        cfg, sm = self.config, self.smoother
        ids = np.array(sorted(sm.landmarks), dtype=np.int64)
        ids = ids[~self._lms.culled[ids]] if ids.size else ids
        if ids.size == 0:
            return {"reassociated_observations": 0, "merged_landmarks": 0}
        P = sm.landmark_positions(ids)
        row = np.full(self._lms.size, -1, np.int64)
        row[ids] = np.arange(ids.size)
        obs_lm, obs_kf = sm.observations()
        keep = row[obs_lm] >= 0
        obs_lm, obs_kf = obs_lm[keep], obs_kf[keep]
        # the view that created each landmark: its first observing keyframe
        first_kf = np.full(ids.size, np.iinfo(np.int64).max)
        np.minimum.at(first_kf, row[obs_lm], obs_kf)
        T_world_cam = {kf: sm.pose(kf) @ self.T_body_cam for kf in self._kf_order}
        ref_ray = P - np.array([T_world_cam[int(kf)][:3, 3] for kf in first_kf])
        ref_len = np.linalg.norm(ref_ray, axis=1)
        seen = np.zeros(ids.size, dtype=bool)
        by_kf = np.argsort(obs_kf, kind="stable")
        starts = np.searchsorted(obs_kf[by_kf], self._kf_order)
        ends = np.searchsorted(obs_kf[by_kf], self._kf_order, side="right")
        added = 0
        same = _Sets()
        cos_max = np.cos(cfg.reassociate_max_angle_rad)
        for kf, a, b in zip(self._kf_order, starts, ends, strict=True):
            rec = self._kfs[kf]
            feats = rec.features
            if not len(feats):
                continue
            uv, z = project(self.K, np.linalg.inv(T_world_cam[kf]), P)
            ray = P - T_world_cam[kf][:3, 3]
            length = np.linalg.norm(ray, axis=1)
            seen[:] = False
            seen[row[obs_lm[by_kf[a:b]]]] = True
            cand = np.nonzero(
                ~seen & (z > sm.config.min_depth_m) & (z < sm.config.max_depth_m)
                & (uv[:, 0] >= 0) & (uv[:, 0] < self.camera.width)
                & (uv[:, 1] >= 0) & (uv[:, 1] < self.camera.height)
                & (np.sum(ray * ref_ray, axis=1) >= cos_max * length * ref_len)
                & (length <= cfg.reassociate_max_distance_ratio * ref_len)
                & (ref_len <= cfg.reassociate_max_distance_ratio * length))[0]
            if cand.size == 0:
                continue
            q, k = guided_match(uv[cand], np.full(cand.size, cfg.reassociate_px),
                                self._lms.descriptor[ids[cand]], feats.uv_ideal,
                                feats.descriptors, cfg.reassociate_distance, 0.8)
            for i, kp in zip(cand[q].tolist(), k.tolist(), strict=True):
                lm, other = int(ids[i]), int(rec.lm_of_kp[kp])
                if other < 0:
                    rec.lm_of_kp[kp] = lm
                    sm.add_observation(lm, kf, feats.uv_ideal[kp], feats.octave[kp])
                    added += 1
                elif row[other] >= 0 and other in sm.landmarks and np.linalg.norm(
                        P[i] - P[row[other]]) <= cfg.reassociate_merge_fraction * length[i]:
                    same.join(lm, other)
        merged = self._merge(same.parent)
        log.info("re-association: %d observations added, %d landmarks merged", added, merged)
        return {"reassociated_observations": added, "merged_landmarks": merged}

    def _merge(self, parent: dict[int, int]) -> int:
        """Merge each landmark of ``parent`` (a forest: younger -> older) into its root,
        in the graph and in the keyframes' keypoint records."""
        into = {lm: _root(parent, lm) for lm in parent}
        for gone in sorted(into):
            self.smoother.merge_landmark(into[gone], gone)
        gones = np.array(sorted(into), dtype=np.int64)
        for rec in self._kfs.values():
            lm = rec.lm_of_kp
            # in the order the graph merged them: a keyframe that saw two of one set
            # keeps the first one's observation (merge_landmark), as its record does
            for gone in np.intersect1d(lm[lm >= 0], gones).tolist():
                lm[lm == gone] = -1 if np.any(lm == into[gone]) else into[gone]
        return len(into)

    # -- frames --------------------------------------------------------------------------
    def _new_kf(self, frame: int, feats: Features, T_world_body: FloatArray, is_init: bool,
                prior: bool = False) -> int:
        kf = len(self._kf_order)
        self._kfs[kf] = _Keyframe(kf, frame, feats, np.full(len(feats), -1, np.int64), is_init)
        self._kf_order.append(kf)
        cfg = self.config
        level = None  # the gauge prior's tilt and height sigmas (see gauge_level_free)
        if prior and cfg.gauge_level_free and cfg.planar_sigma_z_m is not None:
            level = (cfg.planar_sigma_tilt_rad, cfg.planar_sigma_z_m)
        self.smoother.add_keyframe(kf, T_world_body, prior=prior, prior_level_sigmas=level)
        if not prior and not is_init and self.config.planar_sigma_z_m is not None:
            self.smoother.add_planar_prior(kf, T_world_body, self.config.planar_sigma_z_m,
                                           self.config.planar_sigma_tilt_rad)
        return kf

    def _first_frame(self, inp: FrameInput, feats: Features) -> FrameResult:
        kf = self._new_kf(inp.index, feats, np.eye(4), inp.is_init, prior=True)
        self._initialized = inp.is_init
        self._last_body = np.eye(4)
        self._last_kf = kf
        self.frame_refs.append((inp.index, inp.t, kf, np.eye(4)))
        self._frame_kf[inp.index] = kf
        self.smoother.update()
        return FrameResult(inp.index, inp.t, True, kf, 0, 0, 0.0, 0.0)

    def _init_frame(self, inp: FrameInput, feats: Features) -> FrameResult:
        """A frame of the known head manoeuvre: a keyframe tied to frame a by the known
        relative pose; landmarks triangulated with it (metric from the start)."""
        if not inp.init_motions:
            # A manoeuvre frame without its known pose: nothing to anchor it; skip.
            assert self._last_kf is not None and self._last_body is not None
            self.frame_refs.append((inp.index, inp.t, self._last_kf, np.eye(4)))
            return FrameResult(inp.index, inp.t, False, None, 0, 0, 0.0, 0.0)
        im: InitMotion = inp.init_motions[0]
        kf_a = self._frame_kf.get(im.frame_a)
        if kf_a is None:
            raise LocalizationError(f"init_motion refers to frame {im.frame_a}, not a keyframe")
        T_a = self.smoother.pose(kf_a)
        T_ab_body = self.T_body_cam @ im.T_a_b @ self.T_cam_body
        T_b = T_a @ T_ab_body
        kf_b = self._new_kf(inp.index, feats, T_b, True)
        self._initialized = True
        self.init_model = "known_motion"
        self._frame_kf[inp.index] = kf_b
        cov = np.diag([im.sigma_rot_rad**2] * 3 + [im.sigma_trans_m**2] * 3)
        self.smoother.add_between(kf_a, kf_b, T_ab_body, cov)
        created = self._triangulate_pair(self._kfs[kf_a], T_a, self._kfs[kf_b], T_b,
                                         known_pose=True)
        if created < self.config.min_inliers:
            # Frame a gave (almost) nothing (a corrupted first frame, say): the earlier
            # manoeuvre frames are tied to this one by known motion as well.
            for kf in self._kf_order:
                k = self._kfs[kf]
                if k.is_init and kf not in (kf_a, kf_b):
                    created += self._triangulate_pair(k, self.smoother.pose(kf), self._kfs[kf_b],
                                                      T_b, known_pose=True)
        # Observe existing landmarks from this frame too (several manoeuvre frames).
        matched = self._match_existing_into(kf_b, T_b)
        stats = self.smoother.update()
        self.frame_refs.append((inp.index, inp.t, kf_b, np.eye(4)))
        log.info("init frame %d: %d landmarks from known motion, %d re-observed",
                 inp.index, created, matched)
        return FrameResult(inp.index, inp.t, created + matched > 0, kf_b, created + matched,
                           created + matched, 0.0, stats.update_ms)

    def _two_view_frame(self, inp: FrameInput, feats: Features) -> FrameResult:
        """No known initial motion: try the two-view initialization of this frame
        against the first keyframe (the odometry since then gives the scale). Until it
        succeeds the frame is lost, its pose from odometry; after
        ``two_view_max_frames`` failures, odometry-only keyframes start the map."""
        cfg = self.config
        assert self._last_kf is not None
        self._segments_since_kf.extend(inp.segments)
        self._frames_since_kf += 1
        self._init_attempts += 1
        ref = self._kfs[self._last_kf]
        T_a = self.smoother.pose(self._last_kf)
        scale = self.speed_scale() or 1.0
        segs = [Segment(s.v_mps * scale, s.omega_rps, s.dt_s) for s in self._segments_since_kf]
        T_odo, cov_odo = compose_segments(segs, self.noise)
        T_ab = self._two_view_motion(ref, feats, T_odo)
        if T_ab is not None:
            T_b = T_a @ T_ab
            empty = np.zeros(0, np.int64)
            self._lost_streak = 0
            kf = self._make_keyframe(inp, feats, T_b, empty, empty, allow_unlinked=True)
            if not cfg.use_odometry_factors:
                # No odometry: the two-view translation's length is the map's unit.
                step = max(float(np.linalg.norm(T_ab[:3, 3])), 1e-6)
                cov6 = np.diag([0.05**2] * 3 + [(0.05 * step) ** 2] * 3)
                self.smoother.add_between(ref.kf, kf, T_ab, cov6)
            update_ms = self._update_backend()
            self._initialized = True
            self.init_model = "two_view"
            self._last_body = self.smoother.pose(kf)
            self._last_body_cov = np.zeros((3, 3))
            self._velocity_T = np.linalg.inv(T_a) @ self._last_body
            self.frame_refs.append((inp.index, inp.t, kf, np.eye(4)))
            n = int(np.sum(self._kfs[kf].lm_of_kp >= 0))
            log.info("two-view init at frame %d: %d landmarks", inp.index, n)
            return FrameResult(inp.index, inp.t, True, kf, n, n, 0.0, update_ms)
        if self._init_attempts >= cfg.two_view_max_frames:
            log.info("no two-view init after %d frames; starting from odometry",
                     self._init_attempts)
            self._initialized = True
            self.init_model = "odometry"
            # _lost extends nothing: the segments since the keyframe are queued already.
            self._lost_streak = 0
            self._frames_since_kf -= 1
            return self._lost(inp, feats, T_a @ T_odo, cov_odo, 0, 0)
        self.frame_refs.append((inp.index, inp.t, self._last_kf, T_odo))
        return FrameResult(inp.index, inp.t, False, None, 0, 0, 0.0, 0.0)

    def _two_view_motion(self, ref: _Keyframe, feats: Features, T_odo: FloatArray
                         ) -> FloatArray | None:
        """Body motion (4,4) from keyframe ``ref`` to this frame by the two-view
        geometry, scaled by the odometry ``T_odo``; None when not well determined."""
        cfg = self.config
        if len(feats) < cfg.two_view.min_inliers or len(ref.features) < cfg.two_view.min_inliers:
            return None
        allowed = None
        if cfg.use_odometry_factors and np.linalg.norm(T_odo[:3, 3]) > 1e-9:
            # The odometry's motion gates the candidates by a wide epipolar band (its
            # rotation may be off by a degree or two): far more correct matches on
            # repetitive texture than an ungated ratio test keeps.
            T_a = self.smoother.pose(ref.kf)
            F = _fundamental(self.K, T_a @ self.T_body_cam, T_a @ T_odo @ self.T_body_cam)
            la = np.c_[ref.features.uv_ideal, np.ones(len(ref.features))] @ F.T
            la /= np.linalg.norm(la[:, :2], axis=1, keepdims=True) + 1e-12
            d = np.abs(la @ np.c_[feats.uv_ideal, np.ones(len(feats))].T)
            allowed = d <= cfg.two_view.odometry_gate_frac * self.camera.width
        qa, qb = mutual_matches(ref.features.descriptors, feats.descriptors,
                                cfg.max_match_distance, 0.8, allowed)
        if qa.size < cfg.two_view.min_inliers:
            return None
        sigma = cfg.two_view.sigma_px * max(1.0, self.camera.width / 640.0) ** 0.5
        prior = self.T_cam_body @ T_odo @ self.T_body_cam if cfg.use_odometry_factors else None
        res = two_view_pose(self.K, ref.features.uv_ideal[qa], feats.uv_ideal[qb],
                            replace(cfg.two_view, sigma_px=sigma), T_a_b_prior=prior)
        if res is None:
            return None
        if not cfg.use_odometry_factors:
            T_c = res.T_a_b
            return self.T_body_cam @ T_c @ self.T_cam_body
        odo_step = float(np.linalg.norm(T_odo[:3, 3]))
        if odo_step < 1e-6:
            return None
        T_ab, s = scale_to_odometry(res.T_a_b, self.T_body_cam, T_odo)
        # The visual direction of travel must agree with the odometry's.
        t_vis = T_ab[:3, 3]
        cos = float(t_vis @ T_odo[:3, 3]) / max(np.linalg.norm(t_vis) * odo_step, 1e-12)
        if s <= 0 or cos < np.cos(np.deg2rad(30.0)):
            log.info("two-view motion disagrees with odometry (cos %.2f)", cos)
            return None
        log.info("two-view %s: R_H %.2f, parallax %.2f deg, scale %.3f m", res.model.value,
                 res.ratio_h, np.degrees(res.parallax_rad), s)
        return T_ab

    def _predict(self, inp: FrameInput) -> tuple[FloatArray, FloatArray]:
        assert self._last_body is not None
        if self.config.use_odometry_factors:
            scale = self.speed_scale() or 1.0
            bias = self.turn_bias() or 0.0
            segs = [Segment(s.v_mps * scale, s.omega_rps + bias, s.dt_s) for s in inp.segments]
            T_rel, cov = compose_segments(segs, self.noise)
        else:
            # No odometry: constant velocity of the estimate, loose.
            T_rel = self._velocity_T
            step = np.linalg.norm(T_rel[:3, 3])
            cov = np.diag([(0.5 * step + 0.005) ** 2] * 2 + [np.deg2rad(3.0) ** 2])
        return self._last_body @ T_rel, cov + self._last_body_cov

    def _local_map(self) -> NDArray[np.int64]:
        """Ids (N,) of the landmarks the last ``local_map_keyframes`` keyframes observe
        that are in the graph and not culled."""
        recent = self._kf_order[-self.config.local_map_keyframes:]
        ids: set[int] = set()
        for kf in recent:
            lm = self._kfs[kf].lm_of_kp
            ids.update(lm[lm >= 0].tolist())
        # The set's own order is kept: the matcher breaks ties by position.
        order = np.fromiter(ids, dtype=np.int64, count=len(ids))
        order = order[self.smoother.have_landmarks(order)]
        return order[~self._lms.culled[order]]

    def _track(self, inp: FrameInput, feats: Features) -> FrameResult:
        cfg = self.config
        T_pred, cov_pred = self._predict(inp)
        self._segments_since_kf.extend(inp.segments)
        widen = cfg.prior.lost_factor if self._lost_streak else 1.0
        if self._lost_streak:
            cov_pred = cov_pred * cfg.prior.lost_factor**2
        ids = self._local_map()
        tracked = False
        inliers = 0
        n_matches = 0
        T_est = T_pred
        inlier_kp = np.zeros(0, np.int64)
        inlier_lm = np.zeros(0, np.int64)
        if ids.size and len(feats):
            P = self.smoother.landmark_positions(ids)
            T_cam_world = self.T_cam_body @ np.linalg.inv(T_pred)
            uv_pred, z = project(self.K, T_cam_world, P)
            vis = (z > 0.02) & (uv_pred[:, 0] > -20) & (uv_pred[:, 0] < self.camera.width + 20) \
                & (uv_pred[:, 1] > -20) & (uv_pred[:, 1] < self.camera.height + 20)
            vis_idx = np.nonzero(vis)[0]
            self._lms.visible[ids[vis_idx]] += 1  # the local map's ids are distinct
            radii = search_radii(self.K, z[vis_idx], cov_pred, cfg.prior, widen)
            desc = self._lms.descriptor[ids[vis_idx]]
            q, k = guided_match(uv_pred[vis_idx], radii, desc, feats.uv_ideal,
                                feats.descriptors, cfg.max_match_distance)
            n_matches = int(q.size)
            if q.size >= cfg.min_inliers // 2:
                lm_sel = vis_idx[q]
                info = prior_information(cov_pred, self.noise.sigma_z_m * 2,
                                         self.noise.sigma_roll_pitch_rad * 2)
                T_ref, inl, _err = refine_body_pose(self.K, self.T_body_cam, T_pred, info,
                                                    P[lm_sel], feats.uv_ideal[k], cfg.refine)
                inliers = int(inl.sum())
                if inliers >= cfg.min_inliers and consistent_with_prediction(
                        T_pred, T_ref, cov_pred, cfg.prior):
                    tracked = True
                    T_est = T_ref
                    inlier_kp = k[inl]
                    inlier_lm = ids[lm_sel[inl]]
        if not tracked:
            return self._lost(inp, feats, T_est, cov_pred, n_matches, inliers)
        np.add.at(self._lms.found, inlier_lm, 1)
        self._lost_streak = 0
        self._velocity_T = np.linalg.inv(self._last_body) @ T_est
        self._last_body = T_est
        self._last_body_cov = np.zeros((3, 3))
        self._frames_since_kf += 1
        # keyframe decision
        assert self._last_kf is not None
        T_kf = self.smoother.pose(self._last_kf)
        D = np.linalg.inv(T_kf) @ T_est
        moved = np.linalg.norm(D[:3, 3]) >= cfg.keyframe_min_translation_m or np.arccos(
            np.clip((np.trace(D[:3, :3]) - 1) / 2, -1, 1)) >= cfg.keyframe_min_rotation_rad
        n_local = max(len(ids), 1)
        need_kf = (moved or inliers < cfg.keyframe_tracked_ratio * min(n_local, len(feats))
                   or self._frames_since_kf >= cfg.keyframe_max_gap)
        update_ms = 0.0
        kf_id = None
        if need_kf:
            kf_id = self._make_keyframe(inp, feats, T_est, inlier_kp, inlier_lm)
            update_ms = self._update_backend()
            self._last_body = self.smoother.pose(kf_id)
            self.frame_refs.append((inp.index, inp.t, kf_id, np.eye(4)))
        else:
            T_kf_body = np.linalg.inv(T_kf) @ T_est
            self.frame_refs.append((inp.index, inp.t, self._last_kf, T_kf_body))
        mask = np.zeros(len(feats), dtype=bool)
        mask[inlier_kp] = True
        return FrameResult(inp.index, inp.t, True, kf_id, inliers, n_matches, 0.0, update_ms,
                           tracked_mask=mask)

    def _lost(self, inp: FrameInput, feats: Features, T_pred: FloatArray,
              cov_pred: FloatArray, n_matches: int, inliers: int) -> FrameResult:
        """Tracking failed: the pose carries on from odometry. With odometry factors the
        frame still becomes a keyframe (odometry-only pose) whose new landmarks keep the
        local map alive, so that the next frames can be tracked again."""
        assert self._last_body is not None and self._last_kf is not None
        self._lost_streak += 1
        self._last_body = T_pred
        self._last_body_cov = cov_pred
        self._frames_since_kf += 1
        log.info("frame %d lost (%d matches, %d inliers)", inp.index, n_matches, inliers)
        update_ms = 0.0
        kf_id = None
        if self.config.use_odometry_factors and len(feats):
            empty = np.zeros(0, np.int64)
            kf_id = self._make_keyframe(inp, feats, T_pred, empty, empty)
            update_ms = self._update_backend()
            self._last_body = self.smoother.pose(kf_id)
            self.frame_refs.append((inp.index, inp.t, kf_id, np.eye(4)))
        else:
            T_kf_body = np.linalg.inv(self.smoother.pose(self._last_kf)) @ T_pred
            self.frame_refs.append((inp.index, inp.t, self._last_kf, T_kf_body))
        return FrameResult(inp.index, inp.t, False, kf_id, inliers, n_matches, 0.0, update_ms)

    def _make_keyframe(self, inp: FrameInput, feats: Features, T_est: FloatArray,
                       inlier_kp: NDArray[np.int64], inlier_lm: NDArray[np.int64],
                       allow_unlinked: bool = False) -> int:
        cfg = self.config
        prev = self._last_kf
        assert prev is not None
        kf = self._new_kf(inp.index, feats, T_est, False)
        self._frame_kf[inp.index] = kf
        if cfg.use_odometry_factors:
            T_rel, cov = compose_segments(self._segments_since_kf, self.noise)
            cov6 = between_covariance(cov, self.noise)
            if cfg.calibrate_turn_bias or cfg.calibrate_speed_scale:
                rows = np.array([(s.v_mps, s.omega_rps, s.dt_s)
                                 for s in self._segments_since_kf]).reshape(-1, 3)
                scale_block = self._scale_block(kf) if cfg.calibrate_speed_scale else None
                bias_block = self._bias_block(kf) if cfg.calibrate_turn_bias else None
                self.smoother.add_calibrated_between(prev, kf, scale_block, bias_block,
                                                     rows, cov6)
            else:
                self.smoother.add_between(prev, kf, T_rel, cov6)
        elif not inlier_lm.size and not allow_unlinked:
            raise LocalizationError("keyframe without landmarks and without odometry")
        self._segments_since_kf = []
        self._frames_since_kf = 0
        rec = self._kfs[kf]
        for kp, lm in zip(inlier_kp, inlier_lm, strict=True):
            rec.lm_of_kp[kp] = lm
            self.smoother.add_observation(int(lm), kf, feats.uv_ideal[kp], feats.octave[kp])
        # new landmarks against the previous keyframes
        for other in reversed(self._kf_order[-1 - cfg.triangulate_with:-1]):
            o = self._kfs[other]
            self._triangulate_pair(o, self.smoother.pose(other), rec, T_est, known_pose=False)
        self._last_kf = kf
        self._cull()
        return kf

    def _scale_block(self, kf: int) -> int:
        """The speed-scale variable for keyframe ``kf``, created when its block starts."""
        cfg = self.config
        block = kf // cfg.scale_block_keyframes
        if block not in self._scale_blocks:
            prev = max(self._scale_blocks) if self._scale_blocks else None
            guess = self.smoother.scale(prev) if prev is not None and self.smoother.has_scale(
                prev) else 1.0
            self.smoother.add_scale_variable(block, cfg.scale_prior_sigma, prev,
                                             cfg.scale_walk_sigma, guess)
            self._scale_blocks.add(block)
        return block

    def _bias_block(self, kf: int) -> int:
        """The turn-rate-bias variable for keyframe ``kf``, created when its block starts."""
        cfg = self.config
        block = kf // cfg.scale_block_keyframes
        if block not in self._bias_blocks:
            prev = max(self._bias_blocks) if self._bias_blocks else None
            guess = self.smoother.bias(prev) if prev is not None and self.smoother.has_bias(
                prev) else 0.0
            self.smoother.add_bias_variable(block, cfg.bias_prior_sigma_rps, prev,
                                            cfg.bias_walk_sigma_rps, guess)
            self._bias_blocks.add(block)
        return block

    def turn_bias(self) -> float | None:
        """Latest estimated odometry turn-rate bias (rad/s; true = odometry + bias), if
        calibrated."""
        if not self._bias_blocks:
            return None
        block = max(self._bias_blocks)
        return self.smoother.bias(block) if self.smoother.has_bias(block) else None

    def speed_scale(self) -> float | None:
        """Latest estimated odometry speed scale (true / commanded), if calibrated."""
        if not self._scale_blocks:
            return None
        return self.smoother.scale(max(self._scale_blocks))

    def _update_backend(self) -> float:
        stats = self.smoother.update()
        return stats.update_ms

    def _cull(self) -> None:
        cfg = self.config
        ids = self._local_map()
        visible, found = self._lms.visible[ids], self._lms.found[ids]
        rarely_found = found < cfg.cull_min_found_ratio * visible
        self._lms.culled[ids[(visible >= cfg.cull_min_visible) & rarely_found]] = True

    # -- landmarks -----------------------------------------------------------------------
    def _triangulate_pair(self, a: _Keyframe, T_a: FloatArray, b: _Keyframe, T_b: FloatArray,
                          known_pose: bool) -> int:
        """Match keypoints of a and b that have no landmark yet, gated by the epipolar
        geometry of the two body poses, and triangulate them into new landmarks."""
        cfg = self.config
        ia = np.nonzero(a.lm_of_kp < 0)[0]
        ib = np.nonzero(b.lm_of_kp < 0)[0]
        if ia.size == 0 or ib.size == 0:
            return 0
        T_wc_a = T_a @ self.T_body_cam
        T_wc_b = T_b @ self.T_body_cam
        F = _fundamental(self.K, T_wc_a, T_wc_b)
        ua = a.features.uv_ideal[ia]
        ub = b.features.uv_ideal[ib]
        # the epipolar line in b of each a point, scaled to pixel distances (float32:
        # the N x M gate is the costly part)
        la = (np.c_[ua, np.ones(ia.size)] @ F.T).astype(np.float32)  # (N,3)
        la /= np.linalg.norm(la[:, :2], axis=1, keepdims=True) + 1e-12
        # Wider gates where the poses are less certain: the known init motion has a
        # stated sigma, and odometry-only poses after a loss drift.
        gate_px = cfg.epipolar_px * (2.0 if known_pose else 1.0)
        if self._lost_streak:
            gate_px *= cfg.prior.lost_factor
        pairs = epipolar_pairs(la, ub, gate_px)
        qa, qb = mutual_matches_among(a.features.descriptors[ia], b.features.descriptors[ib],
                                      pairs, cfg.new_landmark_distance, 0.8)
        if qa.size == 0:
            return 0
        ka, kb = ia[qa], ib[qb]
        pts, ok = triangulate(self.K, T_wc_a, T_wc_b, a.features.uv_ideal[ka],
                              b.features.uv_ideal[kb], cfg.triangulation)
        good = np.nonzero(ok)[0]
        ka, kb, pts = ka[good], kb[good], pts[good]
        fa, fb = a.features, b.features
        first = self._lms.add(fb.descriptors[kb])
        lms = np.arange(first, first + good.size, dtype=np.int64)
        a.lm_of_kp[ka] = lms
        b.lm_of_kp[kb] = lms
        floor_sigma = self._floor_sigmas(pts, T_b) if cfg.floor_prior else None
        for i, (lm, x, y) in enumerate(zip(lms.tolist(), ka.tolist(), kb.tolist(),
                                           strict=True)):
            self.smoother.add_landmark(lm, pts[i], [(a.kf, fa.uv_ideal[x], fa.octave[x]),
                                                    (b.kf, fb.uv_ideal[y], fb.octave[y])])
            if floor_sigma is not None and floor_sigma[i] > 0:
                if cfg.floor_frame is FloorFrame.WORLD:
                    self.smoother.add_floor_prior(lm, pts[i], float(floor_sigma[i]),
                                                  cfg.floor_tukey_c)
                else:
                    self.smoother.add_floor_prior_in_keyframe(lm, b.kf, float(floor_sigma[i]),
                                                              cfg.floor_tukey_c)
        return int(good.size)

    def _floor_sigmas(self, p_world: FloatArray, T_world_body: FloatArray) -> FloatArray:
        """(N,) floor-prior sigma (m) of new landmarks at ``p_world`` (N,3), seen from a
        keyframe at ``T_world_body``; 0 for those outside the floor band (no prior)."""
        cfg = self.config
        T_body_world = np.linalg.inv(T_world_body)
        p_body = p_world @ T_body_world[:3, :3].T + T_body_world[:3, 3]
        if cfg.floor_frame is FloorFrame.WORLD:
            sel = np.abs(p_world[:, 2]) < cfg.floor_band_m
        else:
            sel = np.abs(p_body[:, 2]) < cfg.floor_band_m
        if cfg.floor_max_distance_m is not None:
            sel &= np.hypot(p_body[:, 0], p_body[:, 1]) <= cfg.floor_max_distance_m
        sigma = np.hypot(cfg.floor_sigma_m, cfg.floor_angle_sigma_rad * np.linalg.norm(
            p_body - self.T_body_cam[:3, 3], axis=1))
        return np.where(sel, sigma, 0.0)

    def _match_existing_into(self, kf: int, T_world_body: FloatArray) -> int:
        """Observe already-mapped landmarks in keyframe ``kf`` (pose known)."""
        rec = self._kfs[kf]
        seen = set(rec.lm_of_kp[rec.lm_of_kp >= 0].tolist())
        ids = [i for i in self.smoother.landmarks if i not in seen]
        if not ids:
            return 0
        P = self.smoother.landmark_positions(ids)
        T_cam_world = self.T_cam_body @ np.linalg.inv(T_world_body)
        uv, z = project(self.K, T_cam_world, P)
        ok = z > 0.02
        idx = np.nonzero(ok)[0]
        if idx.size == 0:
            return 0
        free = rec.lm_of_kp < 0
        kp_idx = np.nonzero(free)[0]
        desc = self._lms.descriptor[np.asarray(ids, dtype=np.int64)[idx]]
        q, k = guided_match(uv[idx], np.full(idx.size, 6.0), desc, rec.features.uv_ideal[kp_idx],
                            rec.features.descriptors[kp_idx], 50)
        for qi, ki in zip(q, k, strict=True):
            lm = ids[idx[qi]]
            kp = kp_idx[ki]
            rec.lm_of_kp[kp] = lm
            self.smoother.add_observation(lm, kf, rec.features.uv_ideal[kp],
                                          rec.features.octave[kp])
        return int(q.size)


class _Sets:
    """Landmarks found to be one: ``parent`` links each younger landmark to the older
    one it was found to be. One found to be two different older ones is ambiguous and
    merged into neither."""

    def __init__(self) -> None:
        self.parent: dict[int, int] = {}
        self._ambiguous: set[int] = set()

    def join(self, a: int, b: int) -> None:
        young, old = max(a, b), min(a, b)
        if young in self._ambiguous or self.parent.setdefault(young, old) == old:
            return
        del self.parent[young]
        self._ambiguous.add(young)


def _root(parent: dict[int, int], lm: int) -> int:
    while lm in parent:
        lm = parent[lm]
    return lm


def _fundamental(K: FloatArray, T_world_cam_a: FloatArray, T_world_cam_b: FloatArray
                 ) -> FloatArray:
    """F with x_b^T F x_a = 0 for ideal pixels of cameras a and b."""
    T_b_a = np.linalg.inv(T_world_cam_b) @ T_world_cam_a
    R, t = T_b_a[:3, :3], T_b_a[:3, 3]
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    Kinv = np.linalg.inv(K)
    return Kinv.T @ tx @ R @ Kinv
