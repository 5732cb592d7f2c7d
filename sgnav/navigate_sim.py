"""``sgnav navigate --sim``: the online loop against the simulated robot over a pty, and
``sgnav navigate --port``: against the robot (the adapters that set a run up).

In simulation the loop talks to ``SimRobot`` through a real pyserial port on the pty
and sees through ``SimCamera``; ``SimTruth`` writes the truth records (as ``sgnav sim``
does) and the ground-truth part of the report, and nothing else reads it.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sgnav.errors import ConfigError
from sgnav.geometry import planar_pose
from sgnav.io.config import read_calibration, shipped_file
from sgnav.io.gait_files import default_gait, read_gait
from sgnav.io.runlog import RunLogWriter
from sgnav.metrics import accuracy_report
from sgnav.navigate import (
    PHASE_GAIT,
    PHASE_INIT,
    NavigateConfig,
    NavResult,
    NavSetup,
    StopFlag,
    run_online,
)
from sgnav.robot.camera import Frame, VideoSource
from sgnav.robot.link import RobotLink
from sgnav.sim.camera import SimCamera
from sgnav.sim.hard_camera import WorldMode
from sgnav.sim.motion import TruthModel
from sgnav.sim.rf_noise import CameraNoise
from sgnav.sim.robot import SimFaults, SimRobot, SimRobotConfig
from sgnav.sim.run import build_sim, default_camera, effects_field, sim_meta_extra
from sgnav.sim.scenario import FieldDensity, load_scenario
from sgnav.trajectory import Trajectory

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


@dataclass
class SimTruth:
    """Truth records and report fields of a simulated run (reads the simulator)."""

    robot: SimRobot
    goal_x_m: float | None
    path_m: float = 0.0
    min_clearance_m: float = math.inf
    collisions: int = 0
    reached: bool = False
    last_T_world_cam: FloatArray | None = None
    truth_t: list[float] = field(default_factory=list)
    truth_T: list[FloatArray] = field(default_factory=list)

    def mask(self, frame: Frame) -> NDArray[np.uint8] | None:
        cap = frame.info
        return None if cap is None else cap.ground_mask.astype(np.uint8) * 255

    def record(self, log: RunLogWriter, frame: Frame, index: int, t: float, phase: str
               ) -> None:
        cap = frame.info
        sim = self.robot.sim
        with self.robot.lock:
            if phase == PHASE_INIT or len(sim.history) < 2:
                collided, clear = sim.clearance()
            else:
                collided, clear = sim.last_clearance()
            if phase == PHASE_GAIT:
                self.path_m += abs(sim.state.v_mps) * sim.gait.cycle_s
        self.min_clearance_m = min(self.min_clearance_m, clear)
        self.collisions += int(collided)
        head_x = cap.T_world_cam[0, 3]
        if self.goal_x_m is not None and head_x >= self.goal_x_m:
            self.reached = True
        self.last_T_world_cam = cap.T_world_cam
        self.truth_t.append(t)
        self.truth_T.append(cap.T_world_cam)
        log.write_truth(t, cap.T_world_cam, T_world_body=cap.T_world_body, frame=index,
                        clearance_m=round(clear, 6), collision=bool(collided),
                        corrupted=bool(cap.corrupted), **effects_field(cap))

    def report(self, est_T_world_cam: FloatArray, est_t: FloatArray) -> dict[str, Any]:
        out: dict[str, Any] = {
            "reached_goal": self.reached if self.goal_x_m is not None else None,
            "collisions": self.collisions,
            "path_length_m": self.path_m,
            "min_clearance_m": self.min_clearance_m,
            "final_pose_error_m": None,
        }
        if len(est_t) and self.last_T_world_cam is not None:
            err = est_T_world_cam[-1][:3, 3] - self.last_T_world_cam[:3, 3]
            out["final_pose_error_m"] = float(np.linalg.norm(err))
            out["final_pose_error_percent"] = 100.0 * out["final_pose_error_m"] / max(
                self.path_m, 1e-9)
        if len(est_t) >= 3:
            acc = accuracy_report(Trajectory(est_t, est_T_world_cam),
                                  Trajectory(np.array(self.truth_t), np.array(self.truth_T)))
            out["online_ate_rmse_m"] = acc["ate_rmse_m"]
            out["online_ate_rmse_sim3_m"] = acc["ate_rmse_sim3_m"]
            out["online_scale_factor"] = acc["scale_factor"]
        return out


def navigate_sim(scenario: str | Path, out: str | Path, *, seed: int = 0,
                 config: NavigateConfig | None = None, camera_noise: str = "none",
                 goal_x_m: float | None = None, faults: SimFaults | None = None,
                 robot_config: SimRobotConfig | None = None, bridge: Any = None,
                 stop: StopFlag | None = None, on_cycle: Any = None,
                 on_robot: Any = None, world: str = "clean",
                 density: str = "normal") -> NavResult:
    """Navigate ``scenario`` (a shipped name or a YAML path) in the simulator, seeded,
    through the pty link. ``goal_x_m`` overrides the scenario's goal line. ``on_robot``
    is called with the started SimRobot (tests use it to inject faults). ``world``:
    "clean" or "hard" (the hard camera's effects and the hard robot's motion).
    ``density``: a random field's, "normal" or "dense" (sgnav.sim.field)."""
    config = config or NavigateConfig()
    robot_config = robot_config or SimRobotConfig()
    gait = default_gait()
    truth_model = TruthModel()
    camera, T_head_cam = default_camera()
    noise = CameraNoise(camera_noise)
    scn, sim, draw = build_sim(load_scenario(scenario), seed, gait, truth_model, camera,
                               T_head_cam, noise, WorldMode(world), FieldDensity(density))
    start = scn.start
    sim.reset(start.x_m, start.y_m, math.radians(start.yaw_deg))
    goal = scn.goal_x_m if goal_x_m is None else goal_x_m
    setup = NavSetup(camera=camera, T_body_cam=sim.T_body_cam, gait=gait, goal_x_m=goal,
                     goal_y_m=start.y_m,
                     T_world_start=planar_pose(start.x_m, start.y_m,
                                               math.radians(start.yaw_deg)),
                     source="sim",
                     meta_extra=sim_meta_extra(scn, seed, noise, sim, truth_model, T_head_cam,
                                               None, draw))
    robot = SimRobot(sim, robot_config, faults, seed=seed)
    robot.start()
    link = None
    try:
        if on_robot is not None:
            on_robot(robot)
        link = RobotLink.open(robot.port_name, config.link)
        return run_online(link, SimCamera(robot), setup, out, config,
                          truth=SimTruth(robot, goal), bridge=bridge, stop=stop,
                          on_cycle=on_cycle)
    finally:
        if link is not None:
            link.close()
        robot.stop()


def navigate_robot(port: str, camera_source: str, out: str | Path, *,
                   calibration: str | Path | None = None, gait_file: str | Path | None = None,
                   goal_x_m: float | None = None, config: NavigateConfig | None = None,
                   bridge: Any = None, on_cycle: Any = None) -> NavResult:
    """Navigate the robot on serial ``port`` (device or pyserial URL) seeing through
    ``camera_source`` (device index, video file or stream URL). The world frame is the
    body frame at the start; ``goal_x_m`` is the goal line in it."""
    config = config or NavigateConfig(time_scale=1.0)
    cal = read_calibration(calibration or shipped_file("robot_camera_nominal.yaml"))
    if cal.T_body_cam is None:
        raise ConfigError("the calibration has no T_body_cam (the camera's mount)",
                          calibration)
    gait = read_gait(gait_file) if gait_file else default_gait()
    setup = NavSetup(camera=cal.camera, T_body_cam=cal.T_body_cam, gait=gait,
                     goal_x_m=goal_x_m, source="robot",
                     meta_extra={"port": port, "camera_source": str(camera_source)})
    camera = VideoSource(camera_source, cal.camera.width, cal.camera.height)
    link = RobotLink.open(port, config.link)
    try:
        return run_online(link, camera, setup, out, config, bridge=bridge, on_cycle=on_cycle)
    finally:
        link.close()
        camera.close()
