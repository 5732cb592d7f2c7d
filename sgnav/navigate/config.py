"""What an online run is told: its settings (``NavigateConfig``), what it is about
(``NavSetup``), and the names it uses for phases, stop reasons and files."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sgnav.camera import CameraModel
from sgnav.gait.map import GaitMap
from sgnav.plan.map_obstacles import MapObstacleConfig
from sgnav.plan.planner import PlannerConfig
from sgnav.robot.link import LinkConfig
from sgnav.run_settings import BatchConfig

FloatArray = NDArray[np.float64]

PHASE_INIT = "init"
PHASE_GAIT = "gait"
PHASE_HOLD = "hold"
REPORT_FILE = "report.json"
ONLINE_TRAJECTORY_FILE = "trajectory_online.tum"


class CommandMode(enum.Enum):
    """How a gait cycle is commanded: the gait's parameters and kappa (the robot makes
    the joint angles), or also the N-link joint-angle frames of the gait model (SHAPE
    messages before the GAIT that starts the cycle)."""

    GAIT = "gait"
    SHAPE = "shape"


class StopReason(enum.Enum):
    GOAL = "goal"
    MAX_CYCLES = "max_cycles"
    TRACKING_LOST = "tracking_lost"
    BLOCKED = "blocked"
    INTERRUPTED = "interrupted"
    LINK_FAULT = "link_fault"


@dataclass(frozen=True)
class InitManoeuvre:
    """The known head motion: ``lateral_m`` to each side, turned in towards a point
    ``converge_m`` ahead, with the sigmas (rad, m) the robot's head positioning is
    trusted to."""

    lateral_m: float = 0.035
    converge_m: float = 0.6
    sigma_rot_rad: float = 0.003
    sigma_trans_m: float = 0.001

    def offsets(self) -> list[tuple[float, float]]:
        """(lateral_m, yaw_rad) head displacements in the body frame: left, then right."""
        yaw = math.atan2(self.lateral_m, self.converge_m)
        return [(self.lateral_m, -yaw), (-self.lateral_m, yaw)]


@dataclass(frozen=True)
class NavigateConfig:
    """Settings of an online run (one line per field; distances m, angles rad).

    max_cycles: gait cycles at most (holds included).
    kappa_limit_per_m: the planner's and controller's curvature limit (within the gait's).
    goal_overshoot_m: the run stops when the estimated head is this far past the goal line.
    goal_margin_m: the planner aims this far beyond the goal line.
    max_lost_holds: stationary retries (a frame from the same place) when tracking is lost.
    max_blind_cycles: then cycles planned on odometry alone before ending ``tracking_lost``.
    max_blocked_holds: looks again this often when a stop rule blocks, then ends ``blocked``.
    stop_when_blocked: stop rule on the whole traversable mask (stops at floor marks).
    stop_when_map_blocked: stop rule on the map's obstacle points alone (needs map_obstacles).
    stop_when_tall_blocked: stop rule on the classifier's tall obstacles alone.
    tall_obstacle_rows: block rows a non-ground run needs to count as tall.
    tall_memory_frames: earlier viewpoints whose tall obstacles also block the path.
    tall_memory_band_px: of an earlier view, the rows (px) from an obstacle's foot up that count.
    min_obstacle_blocks: near-field obstacles narrower than this are dropped (0, 1: off).
    min_obstacle_width_m: narrower non-ground runs with floor beyond are floor lines (0: off).
    command_mode: how a cycle is commanded (see CommandMode).
    shape_frames_per_cycle: joint-angle frames per cycle in SHAPE mode.
    capture_phase: gait phase (0..1) at which the robot takes the frame.
    time_scale: the robot's wall seconds per robot second (1 on the robot).
    cycle_wall_s: wall-clock wait (s) for a cycle's end beyond its scaled duration.
    init: the known head manoeuvre of the initialization.
    map_obstacles: the estimator's local-map points as an obstacle cue (sgnav.plan.map_obstacles).
    planner: the perception-space planner's settings.
    link: the serial link's settings.
    localization: the estimator's settings, as `sgnav batch` takes them (orb, localizer).
    """

    max_cycles: int = 150
    kappa_limit_per_m: float = 3.0
    goal_overshoot_m: float = 0.15
    goal_margin_m: float = 0.3
    max_lost_holds: int = 3
    max_blind_cycles: int = 0
    max_blocked_holds: int = 2
    stop_when_blocked: bool = False
    stop_when_map_blocked: bool = True
    stop_when_tall_blocked: bool = True
    tall_obstacle_rows: int = 3
    tall_memory_frames: int = 2
    tall_memory_band_px: int = 80
    min_obstacle_blocks: int = 1
    min_obstacle_width_m: float = 0.05
    command_mode: CommandMode = CommandMode.GAIT
    shape_frames_per_cycle: int = 24
    capture_phase: float = 1.0
    time_scale: float = 0.0
    cycle_wall_s: float = 2.0
    init: InitManoeuvre = field(default_factory=InitManoeuvre)
    map_obstacles: MapObstacleConfig = field(default_factory=MapObstacleConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    localization: BatchConfig = field(default_factory=BatchConfig)


@dataclass(frozen=True, eq=False)
class NavSetup:
    """What the run is about: the camera model and its mount ``T_body_cam`` (4,4), the
    gait map, the goal line ``goal_x_m`` (world x; None: run to ``max_cycles``), the goal
    point's y, and ``T_world_start`` (4,4): where the body starts in the world, which is
    where the estimator's frame (the body at frame 0) sits."""

    camera: CameraModel
    T_body_cam: FloatArray
    gait: GaitMap
    goal_x_m: float | None
    goal_y_m: float = 0.0
    T_world_start: FloatArray = field(default_factory=lambda: np.eye(4))
    source: str = "robot"
    meta_extra: dict[str, Any] = field(default_factory=dict)
