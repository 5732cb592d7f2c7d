"""The simulated robot, stepped one gait cycle at a time: true body motion, head camera,
rendering, the radio link's noise and collision clearance (pure numerics, seeded).

Every random source is a child of ``np.random.SeedSequence(seed)``, one per purpose, so
the same seed gives the same run whatever is asked of the simulator in between.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sgnav.camera import CameraModel
from sgnav.gait.map import GaitMap
from sgnav.geometry import planar_pose, se3_inverse
from sgnav.sim.box_finish import FinishShading, draw_finishes
from sgnav.sim.collision import Footprint, collision
from sgnav.sim.hard_camera import HardCamera, HardCameraModel, WorldMode
from sgnav.sim.hard_robot import HardBody, HardRobotModel, draw_hard_gait, head_tilt
from sgnav.sim.hard_scene import HardSceneModel, SceneLighting, draw_scene_light
from sgnav.sim.motion import (
    BodyState,
    HeadCamera,
    SnakeBody,
    TrueGait,
    TruthModel,
    draw_true_gait,
    head_offset,
    perturb_pose,
)
from sgnav.sim.renderer import Renderer
from sgnav.sim.rf_noise import CameraNoise, RfNoiseModel, apply_rf_noise
from sgnav.sim.world import FLOOR, World
from sgnav.unicycle import integrate

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Capture:
    """One frame: time (s), gait cycle, the (possibly corrupted) BGR image (H,W,3)
    uint8, the exact depth (H,W) float32 m and ground mask (H,W) bool of the clean
    render, the true camera and body poses (4,4), whether the radio link wrecked the
    frame, the hard camera's effect parameters, the hard robot's truth of the cycle
    and frame and the hard scene's light figures (all None in the clean world)."""

    t_s: float
    cycle: int
    image: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    ground_mask: NDArray[np.bool_]
    T_world_cam: FloatArray
    T_world_body: FloatArray
    corrupted: bool = False
    effects: dict[str, float | int] | None = None
    robot: dict[str, object] | None = None
    scene: dict[str, float] | None = None


@dataclass(frozen=True, eq=False)
class KnownMotion:
    """The known relative pose of camera b in camera a (4,4), as measured: the truth
    perturbed with the stated sigmas (rad, m)."""

    T_a_b: FloatArray
    T_a_b_true: FloatArray
    sigma_rot_rad: float
    sigma_trans_m: float


class SnakeSim:
    """The snake in its world. ``reset`` places the body, ``step(kappa)`` runs one gait
    cycle and returns the true state, ``hold`` lets one cycle pass without moving,
    ``capture`` takes the frame at the current pose (``offset``: a body-frame head
    displacement for the manoeuvre)."""

    def __init__(self, world: World, camera: CameraModel, T_head_cam: FloatArray,
                 gait: GaitMap, *, seed: int = 0, truth: TruthModel | None = None,
                 camera_noise: CameraNoise = CameraNoise.NONE,
                 rf_model: RfNoiseModel | None = None,
                 footprint: Footprint | None = None,
                 world_mode: WorldMode = WorldMode.CLEAN,
                 hard_camera: HardCameraModel | None = None,
                 hard_robot: HardRobotModel | None = None,
                 hard_scene: HardSceneModel | None = None):
        truth = truth or TruthModel()
        streams = np.random.SeedSequence(seed).spawn(5)
        rng_truth, rng_cycle, rng_jitter, rng_init, rng_rf = (
            np.random.default_rng(s) for s in streams)
        self.world = world
        self.camera = camera
        self.gait = gait
        self.truth = truth
        self.true_gait: TrueGait = draw_true_gait(truth, gait, rng_truth)
        self.hard_robot: HardRobotModel | None = None
        if world_mode is WorldMode.HARD:
            self.hard_robot = hard_robot or HardRobotModel()
            self.true_gait = draw_hard_gait(self.hard_robot, self.true_gait, seed)
            self.body: SnakeBody = HardBody(gait, self.true_gait, rng_cycle,
                                            self.hard_robot, seed)
        else:
            self.body = SnakeBody(gait, self.true_gait, rng_cycle)
        self.head = HeadCamera(truth, gait, T_head_cam, rng_jitter)
        self.lighting: SceneLighting | None = None
        self.finish: FinishShading | None = None
        light_dir = None
        if world_mode is WorldMode.HARD:
            model = hard_scene or HardSceneModel()
            sf = world.surfaces  # the floor's rectangle: origin at its (min x, max y)
            lo = (float(sf.origin[FLOOR, 0]), float(sf.origin[FLOOR, 1] - sf.size_m[FLOOR, 1]))
            hi = (float(sf.origin[FLOOR, 0] + sf.size_m[FLOOR, 0]), float(sf.origin[FLOOR, 1]))
            light = draw_scene_light(model, seed, lo, hi)
            self.lighting = SceneLighting(world.boxes, light, model)
            self.finish = FinishShading(world.surfaces, world.boxes,
                                        draw_finishes(model.finish, world.boxes, seed),
                                        light.direction, model.finish)
            light_dir = light.direction
        self.renderer = Renderer(camera, world, light_dir)
        self.camera_noise = camera_noise
        self.rf_model = rf_model or RfNoiseModel()
        self.footprint = footprint or Footprint(sway_m=truth.head_lateral_m)
        self._rng_init = rng_init
        self._rng_rf = rng_rf
        self.history: list[BodyState] = []
        self._tail = (0.0, 0.0, 0.0)
        self.world_mode = world_mode
        self.hard_camera: HardCamera | None = None
        if world_mode is WorldMode.HARD:
            self.hard_camera = HardCamera(camera, hard_camera or HardCameraModel())
        # The hard camera's per-frame streams: children of the run's seed beside the
        # five above, one per capture, so a frame's draws do not depend on earlier ones.
        self._seed = seed
        self._captures = 0

    @property
    def T_body_cam(self) -> FloatArray:
        """The camera in the body frame at the capture phase (meta.json's T_body_cam)."""
        return self.head.T_body_cam

    @property
    def state(self) -> BodyState:
        return self.body.state

    def reset(self, x_m: float, y_m: float, yaw_rad: float) -> BodyState:
        """Place the body with its head at (x_m, y_m) heading ``yaw_rad``; the body lies
        straight behind the head, ``gait.length_m`` long."""
        self.history = [self.body.reset(x_m, y_m, yaw_rad)]
        L = self.gait.length_m
        self._tail = (x_m - L * math.cos(yaw_rad), y_m - L * math.sin(yaw_rad), yaw_rad)
        return self.body.state

    def hold(self) -> BodyState:
        self.history.append(self.body.hold())
        return self.body.state

    def step(self, kappa_per_m: float) -> BodyState:
        self.history.append(self.body.step(kappa_per_m))
        return self.body.state

    def last_clearance(self) -> tuple[bool, float]:
        """(collided, clearance_m) of the head's sweep over the last cycle."""
        poses = np.array([[s.x_m, s.y_m, s.yaw_rad] for s in self.history[-2:]])
        return collision(self.world.boxes, poses, self.footprint)

    def clearance(self) -> tuple[bool, float]:
        """(collided, clearance_m) over the whole pose history, from the tail of the
        body as it lay at the start."""
        poses = np.array([self._tail] + [(s.x_m, s.y_m, s.yaw_rad) for s in self.history])
        return collision(self.world.boxes, poses, self.footprint)

    def capture(self, offset: FloatArray | None = None) -> Capture:
        s = self.body.state
        T_world_body = s.T_world_body
        robot = None
        tilted = offset
        if self.hard_robot is not None:
            assert isinstance(self.body, HardBody)
            tilt, roll, pitch = head_tilt(self.hard_robot, self._seed, self._captures)
            # The tilt sits between the gait's head oscillation H and the camera mount:
            # D H tilt mount = (D H tilt H^-1) H mount.
            H = head_offset(self.truth, self.head.phase)
            tilted = (np.eye(4) if offset is None else offset) @ H @ tilt @ se3_inverse(H)
            robot = {**self.body.last, "head_roll_rad": round(roll, 6),
                     "head_pitch_rad": round(pitch, 6)}
        T_world_cam = self.head.T_world_cam(T_world_body, tilted)
        geom = self.renderer.geometry(T_world_cam)
        light, scene, glare = None, None, None
        if self.lighting is not None:
            points = geom.points_world.reshape(-1, 3)
            light, scene = self.lighting.factor(points, geom.ground_mask.reshape(-1),
                                                T_world_body, geom.origin_world)
            if self.finish is not None:
                albedo, glare, finish = self.finish.apply(geom.surface.reshape(-1), points,
                                                          geom.origin_world)
                light = light * albedo
                scene = {**scene, **finish}
        image = self.renderer.shade(geom, T_world_cam, light, glare)
        depth, mask = geom.depth_m, geom.ground_mask
        effects = None
        if self.hard_camera is not None:
            rng = np.random.default_rng(np.random.SeedSequence(
                self._seed, spawn_key=(5, self._captures)))
            # The tilt is held through the exposure, so the start's pose needs only the
            # manoeuvre offset (the tilt cancels in _exposure_start's swap).
            T_start_end = se3_inverse(self._exposure_start(T_world_cam, offset)) @ T_world_cam
            image, effects = self.hard_camera.apply(image, depth, T_start_end, s.t_s, rng)
        self._captures += 1
        corrupted = False
        if self.camera_noise is CameraNoise.RF:
            image, corrupted = apply_rf_noise(image, self._rng_rf, self.rf_model)
        return Capture(s.t_s, s.cycle, image, depth, mask, T_world_cam, T_world_body,
                       corrupted, effects, robot, scene)

    def _exposure_start(self, T_world_cam: FloatArray, offset: FloatArray | None
                        ) -> FloatArray:
        """The true camera pose (4,4) at the start of the exposure that ends at the
        current state with the camera at ``T_world_cam``: the body moved back along the
        cycle's (v, omega) and the head back along its gait oscillation, with the same
        jitter and manoeuvre offset. A body at rest (reset, hold) has a still head."""
        s = self.body.state
        if s.v_mps == 0.0 and s.omega_rps == 0.0:
            return T_world_cam
        assert self.hard_camera is not None
        dt = -self.hard_camera.model.exposure_s
        x, y, yaw = integrate(s.x_m, s.y_m, s.yaw_rad, s.v_mps, s.omega_rps, dt)
        T_world_body_start = planar_pose(float(x), float(y), float(yaw))
        phase = self.head.phase
        H_end = head_offset(self.truth, phase)
        H_start = head_offset(self.truth, phase + dt * self.gait.frequency_hz)
        D = np.eye(4) if offset is None else offset
        # T_world_cam = T_world_body D H B J (B the mount, J the jitter): swap body and H.
        return (T_world_body_start @ D @ H_start @ se3_inverse(D @ H_end)
                @ se3_inverse(s.T_world_body) @ T_world_cam)

    def known_motion(self, a: Capture, b: Capture) -> KnownMotion:
        """The manoeuvre's known relative pose between two captures, as measured."""
        m = self.truth
        T_true = se3_inverse(a.T_world_cam) @ b.T_world_cam
        T_meas = perturb_pose(T_true, m.init_sigma_rot_rad, m.init_sigma_trans_m,
                              self._rng_init)
        return KnownMotion(T_meas, T_true, m.init_sigma_rot_rad, m.init_sigma_trans_m)
