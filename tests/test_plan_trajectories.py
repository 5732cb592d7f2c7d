import dataclasses

import numpy as np
import pytest

from sgnav.errors import PlanError
from sgnav.io.gait_files import default_gait
from sgnav.plan.footprint import FootprintChecker, PoseStatus
from sgnav.plan.trajectories import (
    CENTER_RESOLUTION_RAD,
    TrajectoryConfig,
    candidates_for,
    sample_candidates,
    select,
)
from tests.plan_helpers import flat_scene_mask, sim_camera


@pytest.fixture(scope="module")
def gait():
    return default_gait()


@pytest.mark.parametrize("n", [1, 3, 5, 7])
def test_n_is_honoured_and_symmetric(gait, n):
    cfg = TrajectoryConfig(n_trajectories=n, horizon_cycles=6, steps_per_cycle=3)
    c = sample_candidates(gait, cfg)
    assert c.poses.shape == (n, 6 * 3 + 1, 3)
    assert np.allclose(c.heading_ref_rad, -c.heading_ref_rad[::-1])
    mid = n // 2
    assert np.allclose(c.poses[mid, :, 1:], 0.0)  # the middle one is straight
    # Mirror pairs: the left one is the right one reflected about the body x axis.
    mirror = c.poses[::-1] * np.array([1.0, -1.0, -1.0])
    assert np.allclose(c.poses, mirror, atol=1e-12)
    # Fixed forward speed: every step covers v * dt along the arc.
    steps = np.hypot(*np.diff(c.poses[..., :2], axis=1).transpose(2, 0, 1))
    dt = gait.cycle_s / 3
    assert np.all(steps <= gait.speed_mps * dt + 1e-12)
    assert np.all(steps >= gait.speed_mps * dt * (1 - 1e-3))
    assert np.all(np.abs(c.omega_rps) <= gait.omega_max_rps + 1e-12)


def test_even_n_rejected():
    with pytest.raises(PlanError, match="odd"):
        TrajectoryConfig(n_trajectories=4)


def test_nid_tracks_heading_reference(gait):
    cfg = TrajectoryConfig(n_trajectories=5, heading_step_rad=np.deg2rad(30),
                           horizon_cycles=30)
    c = sample_candidates(gait, cfg, center_rad=0.2)
    yaw = c.poses[..., 2]
    err = np.abs(yaw - c.heading_ref_rad[:, None])
    assert np.all(err[:, -1] < 0.01), err[:, -1]  # rad, after 30 cycles
    # Heading error never grows, and the turn rate is held within a gait cycle.
    assert np.all(np.diff(err, axis=1) <= 1e-12)
    w = c.omega_rps.reshape(5, 30, cfg.steps_per_cycle)
    assert np.all(w == w[..., :1])
    # The extreme headings start at the turn-rate limit (the clamp is active).
    assert np.isclose(abs(c.omega_rps[0, 0]), gait.omega_max_rps)


def test_choice_rule_longest_then_least_curvature(gait):
    cfg = TrajectoryConfig(n_trajectories=5, horizon_cycles=4, steps_per_cycle=2)
    c = sample_candidates(gait, cfg)
    S = c.poses.shape[1] - 1
    status = np.zeros((5, S + 1), dtype=np.int8)
    status[2, 3] = PoseStatus.BLOCKED       # straight: 2 free steps
    status[0, 6] = PoseStatus.UNKNOWN       # right-most: 5 free steps
    status[4, 6] = PoseStatus.BLOCKED       # left-most: 5 free steps
    status[1, 4] = PoseStatus.BLOCKED       # 3 free steps
    sel = select(c, status)
    assert sel.free_steps.tolist() == [5, 3, 2, S, 5]
    assert sel.chosen == 3                   # the only fully free one
    assert np.isclose(sel.free_length_m[3], c.arc_length_m[-1])
    status[3, 1] = PoseStatus.BLOCKED
    sel = select(c, status)
    assert sel.free_steps[3] == 0 and sel.end_status[3] == PoseStatus.BLOCKED
    assert sel.chosen == 0                   # tie 0 vs 4 at 5 steps: same curvature, lower index
    status[0, 6] = PoseStatus.FREE
    status[0, 2] = PoseStatus.BLOCKED
    assert select(c, status).chosen == 4
    clean = np.zeros_like(status)
    assert select(c, clean).chosen == 2      # all free: the straight one


def test_blocked_straight_turns_toward_free_side(gait):
    camera, T_body_cam = sim_camera()
    chk = FootprintChecker(camera, T_body_cam)
    cfg = TrajectoryConfig()
    c = sample_candidates(gait, cfg)
    for side in (+1, -1):
        # A wall ahead, offset to one side: the free side is the other one.
        wall = (0.12, 0.2, min(0.0, side * 0.26), max(0.0, side * 0.26))
        status = chk.check(c.poses, flat_scene_mask([wall]))
        sel = select(c, status)
        assert sel.free_steps[cfg.n_trajectories // 2] < 8  # straight is blocked early
        turn = c.heading_ref_rad[sel.chosen]
        assert turn * side < 0, (side, turn, sel.free_steps)
    # Horizon beyond the visible floor: with a free image the straight path is chosen.
    free = np.ones((camera.height, camera.width), dtype=bool)
    assert select(c, chk.check(c.poses, free)).chosen == cfg.n_trajectories // 2


def test_dataclass_config_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        TrajectoryConfig().n_trajectories = 3  # type: ignore[misc]


def test_cached_candidates_match_and_are_read_only(gait):
    cfg = TrajectoryConfig(horizon_cycles=5)
    a = candidates_for(gait, cfg, 0.3001)
    ref = sample_candidates(gait, cfg, round(0.3001 / CENTER_RESOLUTION_RAD)
                            * CENTER_RESOLUTION_RAD)
    assert np.array_equal(a.poses, ref.poses)
    assert candidates_for(gait, cfg, 0.3002) is a
    with pytest.raises(ValueError):
        a.poses[0, 0, 0] = 1.0


def test_with_a_goal_any_long_enough_candidate_may_win_and_the_goal_decides(gait):
    cfg = TrajectoryConfig(n_trajectories=5, horizon_cycles=4, steps_per_cycle=2)
    c = sample_candidates(gait, cfg)
    S = c.poses.shape[1] - 1
    status = np.zeros((5, S + 1), dtype=np.int8)
    status[2, S] = PoseStatus.BLOCKED        # straight: S-1 free steps
    goal = c.heading_ref_rad - c.heading_ref_rad[3]  # the goal lies along candidate 3
    # Without a goal: the fully free ones of least curvature are 1 and 3; the lower index.
    assert select(c, status).chosen == 1
    assert select(c, status, goal).chosen == 3
    # The goal straight ahead, where the straight one falls one step short: 1 and 3 are
    # +-30 deg off it, and curvature, then index, decide as without a goal.
    assert select(c, status, c.heading_ref_rad).chosen == 1
    # "Enough" below the horizon: the straight one, S-1 free, now competes and is nearest.
    assert select(c, status, c.heading_ref_rad, enough_free_steps=S - 1).chosen == 2
    # Nothing long enough: the longest free wins whatever the goal says.
    status[:, 3] = PoseStatus.BLOCKED
    status[4, 3] = PoseStatus.FREE
    status[4, 5] = PoseStatus.BLOCKED
    sel = select(c, status, c.heading_ref_rad - c.heading_ref_rad[0], enough_free_steps=S)
    assert sel.free_steps.tolist() == [2, 2, 2, 2, 4] and sel.chosen == 4
    with pytest.raises(PlanError):
        select(c, status, np.zeros(3))


def test_preferred_clearance_ranks_before_the_goal(gait):
    cfg = TrajectoryConfig(n_trajectories=5, horizon_cycles=4, steps_per_cycle=2)
    c = sample_candidates(gait, cfg)
    S = c.poses.shape[1] - 1
    status = np.zeros((5, S + 1), dtype=np.int8)   # the footprint itself: all free
    clear = np.zeros_like(status)
    clear[2, 2] = PoseStatus.BLOCKED               # straight squeezes past something
    clear[1, 3] = PoseStatus.BLOCKED
    clear[3, 5] = PoseStatus.BLOCKED
    clear[0, 4] = PoseStatus.UNKNOWN               # unseen with the wider footprint: clear
    goal = c.heading_ref_rad                       # goal straight ahead
    assert select(c, status, goal).chosen == 2     # without the clearance check
    sel = select(c, status, goal, clear_status=clear)
    assert sel.clear_steps.tolist() == [S, 2, 1, 4, S]
    assert sel.free_steps.tolist() == [S] * 5      # the path is the footprint's
    assert sel.chosen == 0                         # the nearest of those keeping clearance
    # "Enough" of 4 steps: 3 keeps clearance long enough and points nearer the goal.
    assert select(c, status, goal, enough_free_steps=4, clear_status=clear).chosen == 3
    # Clear steps never exceed free steps: a footprint blocked at step 3 ends both.
    status[4, 3] = PoseStatus.BLOCKED
    assert select(c, status, goal, clear_status=clear).clear_steps[4] == 2
    # None keeps clearance: the one keeping it longest wins, before the goal.
    clear[[0, 4], 1] = PoseStatus.BLOCKED
    assert select(c, status, goal, clear_status=clear).chosen == 3
    # Without a goal the clear length is the primary key as well.
    assert select(c, status, clear_status=clear).chosen == 3
    with pytest.raises(PlanError):
        select(c, status, goal, clear_status=clear[:, :-1])


def test_goal_tolerance_lets_the_side_seen_free_further_win(gait):
    cfg = TrajectoryConfig(n_trajectories=5, horizon_cycles=4, steps_per_cycle=2)
    c = sample_candidates(gait, cfg)
    S = c.poses.shape[1] - 1
    status = np.zeros((5, S + 1), dtype=np.int8)
    status[2, 2] = PoseStatus.BLOCKED      # straight blocked early
    status[1, S - 1] = PoseStatus.BLOCKED  # right one: S-2 free, "enough" all the same
    # The goal 0.5 deg right of straight: the right candidate is nearer by 1 deg.
    goal = c.heading_ref_rad + np.deg2rad(0.5)
    enough = S - 2
    assert select(c, status, goal, enough_free_steps=enough).chosen == 1
    # Within 5 deg the two count as equally near and the left one, free to the
    # horizon, wins; the tolerance does not reach the +-60 deg ones.
    sel = select(c, status, goal, enough_free_steps=enough, goal_tolerance_rad=np.deg2rad(5))
    assert sel.chosen == 3
    status[3, S - 1] = PoseStatus.BLOCKED  # equal free length: nearest again
    assert select(c, status, goal, enough_free_steps=enough,
                  goal_tolerance_rad=np.deg2rad(5)).chosen == 1


def test_free_tolerance_lets_the_goal_decide_between_nearly_equal_lengths(gait):
    # Hard seed 202's first plan: every candidate ends 17-22 steps out (the mask's far
    # block row), the hard right turn 2 steps further than the left one beside the goal.
    cfg = TrajectoryConfig(n_trajectories=5, horizon_cycles=12, steps_per_cycle=4)
    c = sample_candidates(gait, cfg)
    S = c.poses.shape[1] - 1
    status = np.zeros((5, S + 1), dtype=np.int8)
    clear = np.zeros_like(status)
    for k, (f, cl) in enumerate(zip([22, 21, 17, 20, 20], [17, 16, 14, 17, 17], strict=True)):
        status[k, f + 1:] = PoseStatus.BLOCKED
        clear[k, cl + 1:] = PoseStatus.BLOCKED
    goal = c.heading_ref_rad  # the goal straight ahead
    kw = dict(enough_free_steps=36, clear_status=clear, goal_tolerance_rad=np.deg2rad(10))
    assert select(c, status, goal, **kw).chosen == 0  # 2 steps decide: the hard turn
    sel = select(c, status, goal, free_tolerance_steps=4, **kw)
    # 0, 3 and 4 keep the clearance longest (17); their free lengths 22, 20, 20 are
    # within 4 steps of each other, and 3 points nearest the goal.
    assert sel.chosen == 3
    assert sel.free_steps.tolist() == [22, 21, 17, 20, 20]
    assert select(c, status, goal, free_tolerance_steps=1, **kw).chosen == 0
    # The clearance is compared exactly: with one step less of it 3 is out, and of 0
    # and 4 (both 60 deg off the goal) the one free further wins.
    clear[3, 17] = PoseStatus.BLOCKED
    assert select(c, status, goal, free_tolerance_steps=4, **kw).chosen == 0
    # Beyond the tolerance the free length decides: 3 free for 17 steps, 5 short of 22.
    clear[3, 17] = PoseStatus.FREE
    status[3, 18:] = PoseStatus.BLOCKED
    assert select(c, status, goal, free_tolerance_steps=4, **kw).free_steps[3] == 17
    assert select(c, status, goal, free_tolerance_steps=4, **kw).chosen == 0
