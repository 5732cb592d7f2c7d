"""The online loop in simulation through the pty link: the paper experiment, replay by
batch, and the safety behaviours (device gone, garbage, missed acks, SIGINT)."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from sgnav.io.runlog import read_run
from sgnav.navigate import NavigateConfig, StopReason
from sgnav.navigate_sim import navigate_sim
from sgnav.robot.protocol import MsgType
from sgnav.sim.robot import SimFaults
from tests.nav_helpers import FAST_LINK

SHORT = NavigateConfig(max_cycles=7, link=FAST_LINK)


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("nav") / "paper"
    t0 = time.perf_counter()
    result = navigate_sim("paper", out, seed=0)
    return out, result, time.perf_counter() - t0


@pytest.mark.slow
def test_paper_reaches_the_exit_without_collision(paper_run):
    out, result, wall_s = paper_run
    rep = result.report
    print({k: rep[k] for k in ("cycles", "path_length_m", "final_pose_error_m",
                               "min_clearance_m", "replans", "runtime_s")}, wall_s)
    assert result.stop_reason is StopReason.GOAL and rep["reached_goal"] is True
    assert rep["collisions"] == 0 and rep["min_clearance_m"] > 0.0
    assert rep["final_pose_error_m"] <= 0.02 * rep["path_length_m"]
    assert rep["frames_lost"] == 0
    assert rep["replans"] >= rep["gait_cycles"] / 4  # every 4 cycles at least
    # The map's obstacle points are fused in (default on) and change some masks.
    assert rep["map_obstacles"]["enabled"] and rep["map_obstacles"]["frames_marked"] > 0
    assert wall_s < 300
    saved = json.loads((out / "report.json").read_text())
    assert saved["reached_goal"] is True and saved["cycles"] == rep["cycles"]
    run = read_run(out)
    kinds = {e.kind for e in run.events}
    assert {"frame", "command", "plan", "control", "init_motion", "truth", "stop"} <= kinds
    assert len(run.of_kind("command")) == rep["gait_cycles"]


@pytest.mark.slow
def test_batch_replays_the_navigate_log(paper_run, tmp_path):
    """The same estimator on the same records: the online trajectory, to rounding.
    (The batch solver on a whole run is tests/test_batch.py's, on navigation logs
    tools/eval_localization.py --solver batch --runs.)"""
    from sgnav.batch import run_batch
    from sgnav.io.trajectory_files import read_tum
    from sgnav.navigate import ONLINE_TRAJECTORY_FILE

    out, result, _ = paper_run
    rep = run_batch(out, tmp_path / "isam2")
    online = read_tum(out / ONLINE_TRAJECTORY_FILE)
    replay = read_tum(tmp_path / "isam2" / "trajectory.tum")
    assert len(replay) == len(online)
    assert np.max(np.abs(replay.positions_xyz - online.positions_xyz)) < 1e-4
    assert rep["ate_rmse_m"] == pytest.approx(result.report["online_ate_rmse_m"], abs=1e-4)


def _run(tmp_path, faults, config=SHORT, **kw):
    robots = []
    t0 = time.perf_counter()
    result = navigate_sim("straight", tmp_path / "run", seed=3, config=config, faults=faults,
                          on_robot=robots.append, **kw)
    return result, robots[0], time.perf_counter() - t0


def test_device_vanishing_mid_run_halts_flushes_and_fails_within_a_cycle(tmp_path):
    robots = []
    result = navigate_sim("straight", tmp_path / "run", seed=3, config=SHORT,
                          faults=SimFaults(vanish_at_cycle=5), on_robot=robots.append)
    t_end = time.perf_counter()
    assert result.stop_reason is StopReason.LINK_FAULT
    assert "device gone" in str(result.error) or "acknowledgement" in str(result.error)
    assert result.report["halt_acknowledged"] is False  # nothing answers any more
    assert robots[0].vanished and robots[0].vanished_at_s is not None
    assert t_end - robots[0].vanished_at_s < 2.5  # within one gait cycle (2.5 s)
    run = read_run(tmp_path / "run")  # flushed and valid
    assert len(run.frames) == 3 + 3  # manoeuvre frames and gait cycles 2, 3, 4
    assert run.of_kind("stop")[0]["reason"] == "link_fault"
    assert json.loads((tmp_path / "run" / "report.json").read_text())["stop_reason"] == \
        "link_fault"


def test_garbage_on_the_line_resyncs_and_the_run_goes_on(tmp_path):
    faults = SimFaults(garbage_before_cycle={3, 4, 6}, garbage_bytes=400)
    result, robot, _ = _run(tmp_path, faults)
    assert result.stop_reason is StopReason.MAX_CYCLES and result.error is None
    assert result.report["link"]["bad_frames_received"] >= 2
    assert result.report["gait_cycles"] == SHORT.max_cycles
    assert robot.state.name == "HALTED"  # the run's end halts the robot


def test_missed_acks_retry_then_halt(tmp_path):
    result, robot, _ = _run(tmp_path, SimFaults(drop_acks_from_cycle=4))
    assert result.stop_reason is StopReason.LINK_FAULT
    assert "no acknowledgement of GAIT after 3 attempts" in str(result.error)
    types = robot.received_types()
    gait_cycle4 = [r for r in robot.received if r.type is MsgType.GAIT and r.body.cycle == 4]
    assert len(gait_cycle4) == 1 + FAST_LINK.max_retries
    commands = [t for t in types if t is not MsgType.HEARTBEAT]
    assert commands[-1] is MsgType.HALT and result.report["halt_acknowledged"] is True
    assert robot.halted


def test_sigint_halts_the_robot_and_ends_cleanly(tmp_path):
    # what was installed before (Python's default, or SIG_IGN in a shell's background job)
    before = signal.getsignal(signal.SIGINT)

    def on_cycle(done, total):
        if done == 2:
            os.kill(os.getpid(), signal.SIGINT)

    result, robot, _ = _run(tmp_path, None, NavigateConfig(max_cycles=30, link=FAST_LINK),
                            on_cycle=on_cycle)
    assert result.stop_reason is StopReason.INTERRUPTED and result.error is None
    assert result.report["gait_cycles"] == 2
    assert MsgType.HALT in robot.received_types() and robot.halted
    assert result.report["halt_acknowledged"] is True
    assert signal.getsignal(signal.SIGINT) is before  # restored


@pytest.mark.slow
def test_cli_sigint_exits_130_with_the_robot_halted(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "sgnav", "navigate", "--sim", "straight",
                             "--out", str(out), "-q"], stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    events = out / "events.jsonl"
    while time.time() < deadline:
        if events.is_file() and events.read_text().count('"kind": "command"') >= 2:
            break
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    rep = json.loads((out / "report.json").read_text())
    assert rep["stop_reason"] == "interrupted" and rep["halt_acknowledged"] is True
    assert read_run(out).of_kind("stop")[0]["halt_acknowledged"] is True


def test_shape_mode_sends_every_joint_frame_of_each_cycle(tmp_path):
    from sgnav.navigate import CommandMode

    config = NavigateConfig(max_cycles=3, link=FAST_LINK, command_mode=CommandMode.SHAPE)
    result, robot, _ = _run(tmp_path, None, config)
    assert result.stop_reason is StopReason.MAX_CYCLES
    # gait cycles 2, 3, 4 (0 and 1 are the manoeuvre), 24 frames each in chunks of 16
    assert robot.shape_frames == {2: 24, 3: 24, 4: 24}
    shapes = [r.body for r in robot.received if r.type is MsgType.SHAPE]
    assert [s.first for s in shapes] == [0, 16] * 3 and shapes[0].joints == 11
    # the gait model's joint angles: yaw within the body's bend, pitch within the wave
    assert 0.0 < np.max(np.abs(shapes[0].pitch_rad)) < 0.6


def test_narrow_near_obstacles_are_dropped_wide_and_edge_ones_kept():
    from sgnav.navigate import suppress_narrow_obstacles

    g = np.ones((6, 8), dtype=bool)
    g[4, 3] = False          # one block, near: a floor mark
    g[5, 5:7] = False        # two blocks, near: an obstacle
    g[1, 2] = False          # one block, far: kept
    g[3, 0] = False          # at the image's side: kept
    out = suppress_narrow_obstacles(g, 2, 3)
    assert out[4, 3] and not out[5, 5:7].any() and not out[1, 2] and not out[3, 0]
    assert out.sum() == g.sum() + 1


def test_a_tall_obstacle_seen_from_an_earlier_viewpoint_still_stops_the_robot():
    """The tall stop rule also takes the tall obstacles of the last viewpoints: a wall
    2.5 cm ahead of the head that this frame labels ground (a shadowed foot) but the
    frame 5 cm back saw stops the path; a hold at the same place does not push that
    earlier view out; with no memory, or a clear earlier view, the path stays open."""
    from dataclasses import replace

    from sgnav.geometry import planar_pose
    from sgnav.io.gait_files import default_gait
    from sgnav.navigate import NavSetup
    from sgnav.navigate.perception import PerceptionFusion
    from sgnav.plan.planner import PerceptionPlanner
    from tests.plan_helpers import flat_scene_mask, sim_camera

    camera, T_body_cam = sim_camera()
    gait = default_gait()
    setup = NavSetup(camera, T_body_cam, gait, goal_x_m=None)
    free = np.ones((camera.height, camera.width), dtype=bool)
    wall = [(0.085, 0.5, -0.5, 0.5)]  # world x, y; the body now at the origin
    then_pose = (-0.05, 0.0, 0.0)
    then = flat_scene_mask(wall, pose=np.array(then_pose))
    T_now, T_then = planar_pose(0.0, 0.0, 0.0), planar_pose(*then_pose)

    def cues(config, earlier_cue):
        planner = PerceptionPlanner(camera, T_body_cam, gait, None)
        step = planner.step(None, T_now, 0, traversable=free)
        fusion = PerceptionFusion(planner, None, setup, config)
        fusion.remember_tall_cue(earlier_cue, T_then)
        fusion.remember_tall_cue(free, T_now)
        fusion.remember_tall_cue(free, T_now)  # a hold: the same viewpoint again
        fusion.tall_cue = free
        return fusion.blocking_cues(step, T_now)

    config = NavigateConfig()
    assert config.stop_when_tall_blocked and not config.stop_when_blocked
    assert cues(config, then) == ["tall"]
    assert cues(config, free) == []
    assert cues(replace(config, tall_memory_frames=0), then) == []


def test_floor_an_earlier_viewpoint_saw_hidden_behind_an_obstacle_does_not_stop_the_robot():
    """Of an earlier viewpoint's tall cue only the obstacles' feet count: a box beside the
    path, seen from 10 cm back and to the left, hides the floor the path now crosses
    (the boundary rule marks it not traversable); that floor was not seen, so the path
    stays open. Counting the whole cue (a band taller than the image) stopped it."""
    import math
    from dataclasses import replace

    from sgnav.geometry import planar_pose
    from sgnav.io.gait_files import default_gait
    from sgnav.navigate import NavSetup
    from sgnav.navigate.perception import PerceptionFusion
    from sgnav.plan.planner import PerceptionPlanner
    from tests.plan_helpers import flat_scene_mask, sim_camera

    camera, T_body_cam = sim_camera()
    gait = default_gait()
    setup = NavSetup(camera, T_body_cam, gait, goal_x_m=None)
    free = np.ones((camera.height, camera.width), dtype=bool)
    then_pose = np.array([-0.10, 0.10, math.atan2(-0.10, 0.16)])  # looking past the box
    box = flat_scene_mask([(-0.045, -0.015, 0.05, 0.07)], pose=then_pose)
    # The boundary rule's reading: per column, free only below the box's foot.
    then = np.flip(np.logical_and.accumulate(np.flip(box, axis=0), axis=0), axis=0)
    T_now = planar_pose(0.0, 0.0, 0.0)

    def cues(config):
        planner = PerceptionPlanner(camera, T_body_cam, gait, None)
        step = planner.step(None, T_now, 0, traversable=free)
        fusion = PerceptionFusion(planner, None, setup, config)
        fusion.remember_tall_cue(then, planar_pose(*then_pose))
        fusion.remember_tall_cue(free, T_now)
        fusion.tall_cue = free
        return fusion.blocking_cues(step, T_now)

    assert cues(NavigateConfig()) == []
    assert cues(replace(NavigateConfig(), tall_memory_band_px=10_000)) == ["tall"]


def test_map_points_from_a_short_baseline_or_seen_alone_mark_nothing():
    """A cluster of map points 30 cm ahead, 7 cm up, marks the image above its feet when
    its first and last observing cameras are 3 cm apart; from two keyframes of one
    standstill (4 mm apart: their small pose error moves the points far) or with the
    baseline rule's bound above 3 cm it marks nothing, whatever its parallax. The
    geometry is asked of tracked frames' keyframes alone, unless the config says not."""
    from dataclasses import replace

    from sgnav.io.gait_files import default_gait
    from sgnav.navigate import NavSetup
    from sgnav.navigate.perception import PerceptionFusion
    from sgnav.plan.map_obstacles import MapObstacleConfig
    from tests.plan_helpers import sim_camera

    camera, T_body_cam = sim_camera()
    setup = NavSetup(camera, T_body_cam, default_gait(), goal_x_m=None)
    cluster = np.array([[0.30, y, z] for y in (-0.01, 0.0, 0.01) for z in (0.06, 0.07)])

    class Localizer:
        def __init__(self, baseline_m):
            self.baseline = baseline_m

        def local_map(self):
            return (np.arange(len(cluster)), cluster, np.full(len(cluster), 3))

        def observation_geometry(self, ids, tracked_only=False):
            asked_tracked_only.append(tracked_only)
            return np.full(len(ids), 0.1), np.full(len(ids), self.baseline)

    asked_tracked_only: list[bool] = []

    def marked(baseline_m, config=None):
        fusion = PerceptionFusion(None, Localizer(baseline_m), setup,
                                  config or NavigateConfig())
        free = np.ones((camera.height, camera.width), dtype=bool)
        return int(np.sum(~fusion._mark_map_obstacles(free, 40, np.eye(4))))

    assert marked(0.03) > 0
    assert marked(0.004) == 0
    wider = replace(NavigateConfig().map_obstacles, min_baseline_m=0.035)
    assert marked(0.03, replace(NavigateConfig(), map_obstacles=wider)) == 0
    off = MapObstacleConfig(min_baseline_m=0.0)
    assert marked(0.004, replace(NavigateConfig(), map_obstacles=off)) == marked(0.03)
    # only tracked frames' keyframes count, unless told otherwise
    assert asked_tracked_only and all(asked_tracked_only)
    every = MapObstacleConfig(tracked_keyframes_only=False)
    marked(0.03, replace(NavigateConfig(), map_obstacles=every))
    assert asked_tracked_only[-1] is False


DEAD_END = """
name: dead_end
description: a corridor too narrow to turn in, closed 0.7 m ahead
texture_seed: 5
start: {x_m: 0.0, y_m: 0.0, yaw_deg: 0.0}
goal_x_m: 2.0
walls:
  - {x0_m: -0.9, y0_m: 0.22, x1_m: 0.7, y1_m: 0.22, height_m: 0.5}
  - {x0_m: -0.9, y0_m: -0.22, x1_m: 0.7, y1_m: -0.22, height_m: 0.5}
  - {x0_m: -0.9, y0_m: -0.22, x1_m: -0.9, y1_m: 0.22, height_m: 0.5}
  - {x0_m: 0.7, y0_m: -0.22, x1_m: 0.7, y1_m: 0.22, height_m: 0.5}
boxes: []
script:
  - {length_m: 2.2}
"""


@pytest.mark.slow
def test_a_dead_end_seen_in_the_map_stops_the_robot_before_the_wall(tmp_path):
    """With nowhere to turn, the map's points on the closing wall stop the robot
    (``blocked``) before it touches the wall, the tall-obstacle rule off so that the map
    cue stops it alone; without the stop it drives into it."""
    from dataclasses import replace

    scenario = tmp_path / "dead_end.yaml"
    scenario.write_text(DEAD_END)
    config = NavigateConfig(max_cycles=40, stop_when_map_blocked=True,
                            stop_when_tall_blocked=False)
    stopped = navigate_sim(scenario, tmp_path / "stop", seed=1, config=config).report
    assert stopped["stop_reason"] == StopReason.BLOCKED.value, stopped
    assert stopped["collisions"] == 0 and stopped["min_clearance_m"] > 0
    holds = [e for e in read_run(tmp_path / "stop").events
             if e.kind == "hold" and e["reason"] == "blocked"]
    assert holds and all(e["cues"] == ["map"] for e in holds), [e.data for e in holds]
    driven = navigate_sim(scenario, tmp_path / "drive", seed=1, config=replace(
        config, stop_when_map_blocked=False)).report
    assert driven["collisions"] > 0, driven


WALL_AHEAD = """
name: wall_ahead
description: a wall across the way, too close to turn away from (turn radius 0.33 m)
texture_seed: 5
start: {x_m: 0.0, y_m: 0.0, yaw_deg: 0.0}
goal_x_m: 2.0
walls:
  - {x0_m: 0.37, y0_m: -1.5, x1_m: 0.37, y1_m: 1.5, height_m: 0.5}
boxes: []
script:
  - {length_m: 1.0}
"""


@pytest.mark.slow
def test_a_wall_the_map_does_not_see_stops_the_robot_by_its_tall_obstacles(tmp_path):
    """With the map cue off, the classifier's tall obstacles (the wall rises to the
    image's top) stop the robot in front of a wall it cannot turn away from; without
    that stop it drives into it (measured, seed 1: blocked after 7 cycles at 6.4 cm
    clearance; without, 4 collisions). Close up the classifier labels the wall's
    shadowed foot ground: without the earlier viewpoints' tall cues the stop came at
    2.8 cm, or never when tracking held better (a 10-inlier threshold: 4 collision
    frames). The wall was at 0.45 m until 2026-12-17: the
    head's outer corner sweeps about 0.36 m ahead in a quarter turn, so the robot could
    turn away there, and with the odometry's capture-jitter term it did (no collision,
    40 cycles along the wall)."""
    from dataclasses import replace

    from sgnav.plan.map_obstacles import MapObstacleConfig

    scenario = tmp_path / "wall_ahead.yaml"
    scenario.write_text(WALL_AHEAD)
    config = NavigateConfig(max_cycles=40, map_obstacles=MapObstacleConfig(enabled=False),
                            stop_when_map_blocked=False, stop_when_tall_blocked=True)
    stopped = navigate_sim(scenario, tmp_path / "stop", seed=1, config=config).report
    assert stopped["stop_reason"] == StopReason.BLOCKED.value, stopped
    assert stopped["collisions"] == 0 and stopped["min_clearance_m"] > 0
    holds = [e for e in read_run(tmp_path / "stop").events
             if e.kind == "hold" and e["reason"] == "blocked"]
    assert holds and all(e["cues"] == ["tall"] for e in holds)
    driven = navigate_sim(scenario, tmp_path / "drive", seed=1,
                          config=replace(config, stop_when_tall_blocked=False)).report
    assert driven["collisions"] > 0, driven
