"""The plan-and-control step the online loop calls once per frame (pure numerics).

Per frame: segment the image (or take a given traversable mask); re-check the current
path against it; re-plan when there is no path, every ``replan_cycles`` cycles, when
less than ``min_remaining_cycles`` of travel is left on the path (PATH_DONE), or at once
when a remaining waypoint is BLOCKED; then one tracking command. Poses come in as
``T_world_body`` (4x4, the back end's smoothed pose) and are used as their floor
projection (x, y, yaw).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sgnav.camera import CameraModel
from sgnav.errors import PlanError
from sgnav.gait.map import GaitMap
from sgnav.plan.classifier import GroundClassifier, Segmentation
from sgnav.plan.controller import (
    ControllerConfig,
    ControlState,
    TrackingController,
    WaypointPath,
    compose,
    planar_from_T,
    planar_in_frame,
    wrap_angle,
)
from sgnav.plan.footprint import (
    FootprintChecker,
    FootprintConfig,
    PoseStatus,
    PreviousFrame,
)
from sgnav.plan.trajectories import (
    Candidates,
    Selection,
    TrajectoryConfig,
    candidates_for,
    select,
)
from sgnav.unicycle import se2_matrix

FloatArray = NDArray[np.float64]


class ReplanReason(enum.Enum):
    INITIAL = "initial"
    PERIODIC = "periodic"
    BLOCKED = "blocked"
    PATH_DONE = "path_done"


@dataclass(frozen=True)
class PlannerConfig:
    """footprint: the checked outline, by default the 51 mm head with a 1 cm clearance
    (the tracking error and the pose estimate's). min_remaining_cycles: re-plan when
    less free path than this many cycles' travel is left (the robot cannot stop, and
    one command moves it a whole cycle). max_goal_offset_rad: with a goal, the
    candidates' centre heading points at it, limited to this much either side of the
    current heading (at most one heading step, so the fan always holds turns to both
    sides). goal_free_fraction: with a goal, every candidate seen free for at least this
    fraction of the horizon is good enough and the one heading nearest to the goal is
    chosen (the longest free one wins only when none is; choosing by curvature alone
    sent the robot along the first free side, away from the goal). clearance_m: the
    preferred clearance beyond the footprint's margin: the candidates are checked again
    with a footprint this much wider, and keeping that clearance long enough ranks
    before the goal (see ``select``; 0: off). On field seeds the robot otherwise took
    gaps it could just pass and drove into pockets behind them. goal_tolerance_rad:
    candidates pointing within this of the goal-nearest one count as equally near; the
    one seen free further wins (the two candidates either side of a goal straight ahead
    differ only by the robot's heading noise). free_tolerance_m: with a goal, among the
    candidates keeping the clearance longest, free lengths this much short of the
    longest count as the longest (``select``'s free_tolerance_steps): the mask does not
    resolve less, and such differences sent the robot into hard turns away from the
    goal."""

    trajectories: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    footprint: FootprintConfig = field(default_factory=lambda: FootprintConfig(margin_m=0.01))
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    min_remaining_cycles: float = 1.5
    max_goal_offset_rad: float = float(np.deg2rad(30.0))
    goal_free_fraction: float = 0.75
    clearance_m: float = 0.04
    goal_tolerance_rad: float = float(np.deg2rad(10.0))
    free_tolerance_m: float = 0.05


def _r(a: Any, nd: int = 5) -> Any:
    return np.round(np.asarray(a, dtype=float), nd).tolist()


@dataclass(frozen=True, eq=False)
class PlanState:
    """One replan: the candidates (relative and in the world), their checks and the
    choice, and the path handed to the controller."""

    cycle: int
    reason: ReplanReason
    pose_world: FloatArray  # (3,) planar body pose at planning time
    candidates: Candidates
    selection: Selection
    candidates_world: FloatArray  # (n, S+1, 3)
    path: WaypointPath

    def candidates_xyz(self) -> list[FloatArray]:
        """Each candidate's positions (S+1, 3) on the floor (z = 0), world frame, m (for
        ``RerunBridge.log_plan``)."""
        xy = self.candidates_world[..., :2]
        return [np.column_stack([c, np.zeros(len(c))]) for c in xy]

    def candidate_free(self) -> NDArray[np.bool_]:
        """(n,) whether each candidate is free over its whole horizon."""
        return self.selection.free_steps == self.candidates.poses.shape[1] - 1

    def candidate_pieces(self) -> tuple[list[FloatArray], NDArray[np.bool_]]:
        """Each candidate cut at its first non-free pose: the free piece (True) and the
        rest (False), as floor strips (N_i, 3); for a free/blocked colouring."""
        strips, free = [], []
        for xyz, k in zip(self.candidates_xyz(), self.selection.free_steps, strict=True):
            strips.append(xyz[: k + 1])
            free.append(True)
            if k + 1 < len(xyz):
                strips.append(xyz[k:])
                free.append(False)
        return strips, np.array(free, dtype=bool)

    def waypoints_xyz(self) -> FloatArray:
        """The chosen path's waypoints (K, 3) on the floor, world frame, m."""
        w = self.path.waypoints
        return np.column_stack([w[:, :2], np.zeros(len(w))])

    def to_record(self) -> dict[str, Any]:
        """Fields of the ``plan`` run-log record (world-frame poses, metres/radians)."""
        sel = self.selection
        return {
            "cycle": self.cycle, "reason": self.reason.value,
            "pose": _r(self.pose_world), "chosen": sel.chosen,
            "heading_ref_rad": _r(self.candidates.heading_ref_rad),
            "free_steps": sel.free_steps.tolist(), "clear_steps": sel.clear_steps.tolist(),
            "lengths_m": _r(sel.free_length_m),
            "end_status": [PoseStatus(int(s)).name.lower() for s in sel.end_status],
            "candidates": _r(self.candidates_world[..., :2], 4),
            "status": sel.status.tolist(),
            "waypoints": _r(self.path.waypoints, 4),
        }


@dataclass(frozen=True, eq=False)
class StepResult:
    """What one frame produced: the command, the segmentation (None when a mask was
    given), the replan (None when the path was kept), the control state, and the
    status (K,) of the current path's waypoints in this frame."""

    kappa_per_m: float
    segmentation: Segmentation | None
    traversable: NDArray[np.bool_]
    plan: PlanState | None
    control: ControlState
    path_status: NDArray[np.int8]

    def control_record(self, cycle: int) -> dict[str, Any]:
        return {"cycle": cycle, **self.control.to_record()}


class PerceptionPlanner:
    """Plans in the current image and tracks the chosen path.

    camera, T_body_cam: the head camera and its (4,4) pose in the body frame. gait: the
    gait map (speed, turn-rate limits, Phi). classifier: the ground model (may be None
    when every step is given a traversable mask).
    """

    def __init__(self, camera: CameraModel, T_body_cam: FloatArray, gait: GaitMap,
                 classifier: GroundClassifier | None,
                 config: PlannerConfig = PlannerConfig()):
        self.camera = camera
        self.gait = gait
        self.classifier = classifier
        self.config = config
        self.checker = FootprintChecker(camera, T_body_cam, config.footprint)
        self.clear_checker = None
        if config.clearance_m > 0:
            wide = replace(config.footprint,
                           margin_m=config.footprint.margin_m + config.clearance_m)
            self.clear_checker = FootprintChecker(camera, T_body_cam, wide)
        self.controller = TrackingController(gait, config.controller)
        self._plan: PlanState | None = None
        self._previous: tuple[NDArray[np.bool_], FloatArray] | None = None
        self.replans = 0

    @property
    def plan(self) -> PlanState | None:
        return self._plan

    def reset(self) -> None:
        """Forget the path and the previous frame: the next step plans afresh."""
        self._plan = None
        self._previous = None

    def _previous_frame(self, pose: FloatArray) -> PreviousFrame | None:
        if self._previous is None:
            return None
        mask, prev_pose = self._previous
        rel = planar_in_frame(prev_pose, pose)
        return PreviousFrame(mask, se2_matrix(rel[0], rel[1], rel[2]))

    def step(self, image_bgr: NDArray[np.uint8] | None, T_world_body: FloatArray,
             cycle: int, goal_xy_world: FloatArray | None = None,
             traversable: NDArray[np.bool_] | None = None) -> StepResult:
        """One frame: segment, re-check, maybe re-plan, command. ``traversable`` (H, W)
        replaces the segmentation when given (simulation ablations, tests)."""
        seg = None
        if traversable is None:
            if image_bgr is None or self.classifier is None:
                raise PlanError("the planner needs an image and a classifier, or a mask")
            seg = self.classifier.segment(image_bgr)
            traversable = seg.traversable
        pose = planar_from_T(T_world_body)
        previous = self._previous_frame(pose)
        reason = None
        path_status = np.zeros(0, dtype=np.int8)
        if self._plan is None:
            reason = ReplanReason.INITIAL
        else:
            w = self._plan.path.waypoints
            near = self.controller.progress(pose)
            remaining = planar_in_frame(pose, w[near:])
            path_status = self.checker.check(remaining, traversable, previous)
            if np.any(path_status == PoseStatus.BLOCKED):
                reason = ReplanReason.BLOCKED
            elif self._remaining_m(near) < (self.config.min_remaining_cycles
                                            * self.gait.speed_mps * self.gait.cycle_s):
                reason = ReplanReason.PATH_DONE
            elif cycle - self._plan.cycle >= self.config.controller.replan_cycles:
                reason = ReplanReason.PERIODIC
        new_plan = None
        if reason is not None:
            new_plan = self._replan(pose, traversable, previous, cycle, reason, goal_xy_world)
            self._plan = new_plan
            self.controller.set_path(new_plan.path)
            self.replans += 1
        control = self.controller.command(pose)
        self._previous = (np.asarray(traversable, dtype=bool), pose)
        return StepResult(control.kappa_per_m, seg, traversable, new_plan, control,
                          path_status)

    def _free_tolerance_steps(self, cands: Candidates) -> int:
        """``free_tolerance_m`` in candidate steps (the arc length of one step)."""
        step_m = float(cands.arc_length_m[1]) if len(cands.arc_length_m) > 1 else 0.0
        return int(round(self.config.free_tolerance_m / step_m)) if step_m > 0 else 0

    def _remaining_m(self, near: int) -> float:
        """Path length (m) from waypoint ``near`` to the path's end."""
        assert self._plan is not None
        w = self._plan.path.waypoints[near:, :2]
        return float(np.sum(np.hypot(*np.diff(w, axis=0).T))) if len(w) > 1 else 0.0

    def _replan(self, pose: FloatArray, traversable: NDArray[np.bool_],
                previous: PreviousFrame | None, cycle: int, reason: ReplanReason,
                goal_xy_world: FloatArray | None) -> PlanState:
        center = 0.0
        goal_rel = None
        if goal_xy_world is not None:
            g = np.asarray(goal_xy_world, dtype=float)
            goal_rel = float(wrap_angle(np.arctan2(g[1] - pose[1], g[0] - pose[0]) - pose[2]))
            lim = self.config.max_goal_offset_rad
            center = float(np.clip(goal_rel, -lim, lim))
        cands = candidates_for(self.gait, self.config.trajectories, center)
        status = self.checker.check(cands.poses, traversable, previous)
        clear = None
        if self.clear_checker is not None:
            clear = self.clear_checker.check(cands.poses, traversable, previous)
        if goal_rel is None:
            sel = select(cands, status, clear_status=clear)
        else:
            S = cands.poses.shape[1] - 1
            sel = select(cands, status, wrap_angle(cands.heading_ref_rad - goal_rel),
                         enough_free_steps=int(np.ceil(self.config.goal_free_fraction * S)),
                         clear_status=clear,
                         goal_tolerance_rad=self.config.goal_tolerance_rad,
                         free_tolerance_steps=self._free_tolerance_steps(cands))
        world = compose(pose, cands.poses)
        k = sel.chosen
        last = max(int(sel.free_steps[k]), 1)
        omega = np.append(cands.omega_rps[k], cands.omega_rps[k, -1])
        path = WaypointPath(world[k, : last + 1], omega[: last + 1])
        return PlanState(cycle, reason, pose, cands, sel, world, path)
