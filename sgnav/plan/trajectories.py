"""Candidate trajectories: near-identity diffeomorphism (NID) control of the unicycle
toward headings spread symmetrically about a centre heading, at the gait's fixed forward
speed and within its turn-rate limit; and the choice of the longest free one (pure
numerics).

NID: the point p = (x, y) + lambda (cos yaw, sin yaw) a distance lambda ahead of the
unicycle is fully actuated; asking it to move at speed v along heading psi gives the
turn rate omega = (v / lambda) sin(psi - yaw), clamped to the gait's limit. The turn
rate is held over each gait cycle (the robot takes one curvature command per cycle);
poses are emitted ``steps_per_cycle`` times per cycle. All poses are planar
(x_m, y_m, yaw_rad) of the body frame relative to the body frame at planning time.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sgnav.errors import PlanError
from sgnav.gait.map import GaitMap
from sgnav.plan.footprint import PoseStatus
from sgnav.unicycle import integrate

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TrajectoryConfig:
    """n_trajectories: odd (straight plus as many left as right). heading_step_rad:
    between neighbouring heading references. horizon_cycles: length in gait cycles.
    steps_per_cycle: poses per cycle (collision-check resolution). nid_lookahead_m: the
    NID point's distance lambda ahead of the body origin."""

    n_trajectories: int = 5
    heading_step_rad: float = float(np.deg2rad(30.0))
    horizon_cycles: int = 12
    steps_per_cycle: int = 4
    nid_lookahead_m: float = 0.1

    def __post_init__(self) -> None:
        if self.n_trajectories < 1 or self.n_trajectories % 2 == 0:
            raise PlanError(f"n_trajectories must be odd and positive, got "
                            f"{self.n_trajectories}")
        if self.horizon_cycles < 1 or self.steps_per_cycle < 1:
            raise PlanError("horizon_cycles and steps_per_cycle must be at least 1")
        if self.nid_lookahead_m <= 0:
            raise PlanError("nid_lookahead_m must be positive")


@dataclass(frozen=True, eq=False)
class Candidates:
    """n candidate trajectories of S steps.

    heading_ref_rad: (n,) heading references, relative to the planning-time body frame.
    poses: (n, S+1, 3) planar poses (pose 0 is the identity). omega_rps: (n, S) turn
    rate over each step (the feedforward). times_s: (S+1,). arc_length_m: (S+1,) (the
    same for all: fixed forward speed).
    """

    heading_ref_rad: FloatArray
    poses: FloatArray
    omega_rps: FloatArray
    times_s: FloatArray
    arc_length_m: FloatArray

    @property
    def n(self) -> int:
        return int(self.poses.shape[0])

    @property
    def curvature_cost(self) -> FloatArray:
        """(n,) mean |omega| over each trajectory (rad/s): what ties are broken by."""
        return np.mean(np.abs(self.omega_rps), axis=1)


def heading_references(config: TrajectoryConfig, center_rad: float = 0.0) -> FloatArray:
    """(n,) headings: centre, then symmetric pairs; ordered right to left."""
    half = config.n_trajectories // 2
    return center_rad + config.heading_step_rad * np.arange(-half, half + 1, dtype=float)


def nid_turn_rate(yaw_rad: FloatArray, heading_ref_rad: FloatArray, speed_mps: float,
                  lookahead_m: float, omega_max_rps: float) -> FloatArray:
    """NID turn rate (rad/s) toward ``heading_ref_rad``, clamped to +-omega_max_rps."""
    omega = speed_mps / lookahead_m * np.sin(np.asarray(heading_ref_rad) - yaw_rad)
    return np.clip(omega, -omega_max_rps, omega_max_rps)


def sample_candidates(gait: GaitMap, config: TrajectoryConfig = TrajectoryConfig(),
                      center_rad: float = 0.0) -> Candidates:
    """The candidate set for one replan, starting at the identity pose."""
    psi = heading_references(config, center_rad)
    n, spc = config.n_trajectories, config.steps_per_cycle
    S = config.horizon_cycles * spc
    dt = gait.cycle_s / spc
    v = gait.speed_mps
    poses = np.zeros((n, S + 1, 3))
    omega = np.zeros((n, S))
    x, y, yaw = np.zeros(n), np.zeros(n), np.zeros(n)
    for k in range(S):
        if k % spc == 0:  # a new gait cycle: a new command
            w = nid_turn_rate(yaw, psi, v, config.nid_lookahead_m, gait.omega_max_rps)
        omega[:, k] = w
        x, y, yaw = integrate(x, y, yaw, v, w, dt)
        poses[:, k + 1] = np.stack([x, y, yaw], axis=1)
    times = np.asarray(dt * np.arange(S + 1), dtype=np.float64)
    return Candidates(psi, poses, omega, times, np.asarray(v * times, dtype=np.float64))


# Centre headings are rounded to this before caching (the fan's own step is 30 deg).
CENTER_RESOLUTION_RAD = float(np.deg2rad(0.5))


@functools.lru_cache(maxsize=256)
def _cached_candidates(gait: GaitMap, config: TrajectoryConfig, center_steps: int
                       ) -> Candidates:
    c = sample_candidates(gait, config, center_steps * CENTER_RESOLUTION_RAD)
    for arr in (c.heading_ref_rad, c.poses, c.omega_rps, c.times_s, c.arc_length_m):
        arr.setflags(write=False)
    return c


def candidates_for(gait: GaitMap, config: TrajectoryConfig, center_rad: float = 0.0
                   ) -> Candidates:
    """``sample_candidates`` with the centre heading rounded to CENTER_RESOLUTION_RAD,
    cached (the candidate set depends on nothing else); its arrays are read-only."""
    return _cached_candidates(gait, config, int(round(center_rad / CENTER_RESOLUTION_RAD)))


@dataclass(frozen=True, eq=False)
class Selection:
    """The outcome of checking and choosing.

    status: (n, S+1) PoseStatus per pose. free_steps: (n,) steps before the first
    non-free pose (pose 0, the current pose, is not checked). free_length_m: (n,).
    end_status: (n,) status of the first non-free pose (FREE when none is).
    chosen: index of the chosen trajectory. clear_steps: (n,) steps of the free part
    that keep the preferred clearance (``free_steps`` when none was checked).
    """

    status: NDArray[np.int8]
    free_steps: NDArray[np.int64]
    free_length_m: FloatArray
    end_status: NDArray[np.int8]
    chosen: int
    clear_steps: NDArray[np.int64]


def _steps_before(stop: NDArray[np.bool_]) -> NDArray[np.int64]:
    """Per row of ``stop`` (n, S+1): steps before the first stopping pose (pose 0, the
    current pose, is not checked)."""
    S = stop.shape[1] - 1
    s = stop[:, 1:]
    return np.where(s.any(axis=1), np.argmax(s, axis=1), S)


def select(candidates: Candidates, status: NDArray[np.int8],
           goal_offset_rad: FloatArray | None = None,
           enough_free_steps: int | None = None,
           clear_status: NDArray[np.int8] | None = None,
           goal_tolerance_rad: float = 0.0,
           free_tolerance_steps: int = 0) -> Selection:
    """Check each trajectory up to its first non-free pose and choose one.

    Without a goal: the longest free one, ties (equal free steps) going to the least
    mean |omega| (then the lower index). With ``goal_offset_rad`` (n,) (each
    candidate's angle away from the goal, rad; sign ignored): every candidate free for
    at least ``enough_free_steps`` steps (default: the whole horizon) is acceptable, and
    the one pointing nearest to the goal wins; when none is, the longest free ones
    compete the same way. Candidates pointing within ``goal_tolerance_rad`` of the
    nearest one count as equally near (one each side of the goal, say) and the one
    seen free further wins among them. Without a goal, ``enough_free_steps`` and
    ``free_tolerance_steps`` are ignored.

    ``free_tolerance_steps``: with a goal, among the candidates keeping the clearance
    longest (capped as above), free lengths (capped) this many steps short of the
    longest count as the longest. A few steps are below what the mask resolves (its
    40 px blocks span centimetres of floor), and without the tolerance they alone
    decided between a hard turn and the turn towards the goal. The clearance kept is
    compared exactly: it is the preference for passing wide, not a length seen.

    ``clear_status`` (n, S+1): the same poses checked with a wider footprint (the
    preferred clearance); only its blocked poses count (its footprint leaves the image
    sooner, and unseen is not close). The steps it keeps clear, capped as above, rank
    before everything else: a candidate that keeps the wider clearance long enough beats
    one that only squeezes by, and among squeezing ones the one keeping clearance longest
    wins; its uncapped length also breaks the remaining ties, before the free length.
    The path still ends at ``status``'s first non-free pose.
    """
    status = np.asarray(status, dtype=np.int8)
    if status.shape != candidates.poses.shape[:2]:
        raise PlanError(f"status must have shape {candidates.poses.shape[:2]}")
    S = status.shape[1] - 1
    first = _steps_before(status != PoseStatus.FREE)
    end_status = np.where(first < S, status[np.arange(len(first)), np.minimum(first + 1, S)],
                          PoseStatus.FREE).astype(np.int8)
    length = candidates.arc_length_m[first]
    index = np.arange(len(first))
    clear = first
    if clear_status is not None:
        clear_status = np.asarray(clear_status, dtype=np.int8)
        if clear_status.shape != status.shape:
            raise PlanError(f"clear_status must have shape {status.shape}")
        clear = np.minimum(_steps_before(clear_status == PoseStatus.BLOCKED), first)
    # lexsort: the last key is the primary one.
    if goal_offset_rad is None:
        keys = [index, candidates.curvature_cost, -first, -clear]
    else:
        goal = np.abs(np.asarray(goal_offset_rad, dtype=float))
        if goal.shape != first.shape:
            raise PlanError(f"goal_offset_rad must have shape {first.shape}")
        enough = S if enough_free_steps is None else min(int(enough_free_steps), S)
        # Free steps beyond "enough" do not count: the goal decides among those.
        clear_cap, first_cap = np.minimum(clear, enough), np.minimum(first, enough)
        best = clear_cap == clear_cap.max()
        best &= first_cap >= first_cap[best].max() - max(int(free_tolerance_steps), 0)
        near = best & (goal <= goal[best].min() + goal_tolerance_rad)
        keys = [index, candidates.curvature_cost, goal, -first, -clear, ~near]
    order = np.lexsort(tuple(keys))
    return Selection(status, first.astype(np.int64), length, end_status, int(order[0]),
                     clear.astype(np.int64))
