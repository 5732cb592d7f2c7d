"""Online navigation: the closed loop over the robot link and the head camera.

``run_online`` drives one run: the version handshake and heartbeat; the known-motion
initialization (frame 0 at rest, then one frame per head displacement of the
manoeuvre, each with its ``init_motion``); then per gait cycle: plan and control from
the latest smoothed pose and the image's segmentation, one GAIT command, the cycle's
end, the frame, the estimator's update. It stops at the goal (the estimated head
passing ``goal_x_m``), at ``max_cycles``, when tracking stays lost, on a stop request
(SIGINT/SIGTERM) or on a link fault; in every case it sends HALT and closes the run log.

The loop uses only what the robot has: the estimated pose (``Localizer``, the same
class ``sgnav batch`` replays logs with, fed the same ``FrameInput``, built by
``sgnav.io.frame_inputs`` from the records as written) and the image segmentation.
Ground truth, in simulation, goes through the ``TruthRecorder`` hook into the log and
the report only.

No free cycle ahead (the chosen path's part seen free is shorter than one cycle's
travel): the robot stands still and looks again, then ends the run ``blocked`` rather
than drive into what it cannot see free.

Tracking lost: the robot stops (stands still one cycle, HEAD at the nominal pose) and
takes another frame at the same place, where the motion prior is tightest, up to
``max_lost_holds`` times; then (optionally) it moves on carefully, planning from each
image with the pose from odometry, for up to ``max_blind_cycles``; then the run ends
``tracking_lost``.
"""

from __future__ import annotations

import json
import logging
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sgnav.errors import RobotLinkError
from sgnav.frontend.features import OrbExtractor
from sgnav.geometry import planar_pose, se3_inverse
from sgnav.io.ground_model import default_model
from sgnav.io.runlog import json_default
from sgnav.localization.localizer import Localizer
from sgnav.navigate.config import (
    PHASE_GAIT,
    PHASE_HOLD,
    PHASE_INIT,
    REPORT_FILE,
    NavigateConfig,
    NavSetup,
    StopReason,
)
from sgnav.navigate.driver import LinkDriver
from sgnav.navigate.perception import PerceptionFusion
from sgnav.navigate.records import NavLog
from sgnav.navigate.report import LoopStats, RunEnd, TruthRecorder, nav_report
from sgnav.plan.planner import PerceptionPlanner
from sgnav.robot.camera import FrameSource
from sgnav.robot.link import LinkAborted, RobotLink
from sgnav.run_settings import RunSource, run_settings

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]
_DEFAULT_CONFIG = NavigateConfig()


class StopFlag:
    """Set by a signal handler (or a test); the loop and the link's waits poll it."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._event = threading.Event()

    def set(self, signum: int = signal.SIGINT) -> None:
        self.signum = signum
        self._event.set()

    def __call__(self) -> bool:
        return self._event.is_set()


class _Signals:
    """SIGINT/SIGTERM set the stop flag while the run lasts (main thread only)."""

    def __init__(self, flag: StopFlag):
        self.flag = flag
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, lambda s, _f: self.flag.set(s))
        return self

    def __exit__(self, *_exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


class _NavLoop:
    """The state machine of one online run (see ``run_online``): initialization, then
    per cycle a gait step, a hold (tracking lost, path blocked) or the end."""

    def __init__(self, link: RobotLink, camera: FrameSource, setup: NavSetup, out: Path,
                 config: NavigateConfig, truth: TruthRecorder | None, bridge: Any,
                 stop: StopFlag, on_cycle: Callable[[int, int], None] | None):
        self.camera, self.setup, self.out = camera, setup, out
        self.config, self.truth, self.bridge, self.stop = config, truth, bridge, stop
        self.on_cycle = on_cycle
        gait = setup.gait
        self.log = NavLog(out, setup)
        self.driver = LinkDriver(link, gait, config)
        # The settings `sgnav batch` derives for this log (gait commands, known init motion).
        settings = run_settings(self.log.meta, RunSource(gait, odometry_records=False,
                                                         init_motion=True),
                                config.localization)
        self.localizer = Localizer(setup.camera, setup.T_body_cam, settings.odometry_noise,
                                   settings.localizer)
        self.extractor = OrbExtractor(setup.camera, settings.orb)
        plan_gait = replace(gait, kappa_max_per_m=min(gait.kappa_max_per_m,
                                                      config.kappa_limit_per_m))
        self.planner = PerceptionPlanner(setup.camera, setup.T_body_cam, plan_gait,
                                         default_model(), config.planner)
        self.fusion = PerceptionFusion(self.planner, self.localizer, setup, config)
        self.stats = LoopStats()
        self.cycle = 0
        self.cycle_start = 0
        self.lost_streak = 0
        self.blocked_streak = 0
        self.blocked_by: list[str] = []  # the stop rules that blocked the last step
        self.last_image: NDArray[np.uint8] | None = None
        self.t = 0.0

    def T_world_body_est(self) -> FloatArray:
        """The smoothed body pose of the latest frame in the world. Right after the
        manoeuvre the latest frame's "body" is the displaced head's virtual body; the
        body itself still stands where frame 0 was taken."""
        loc = self.localizer
        if self.cycle == self.cycle_start or self.stats.gait_cycles + self.stats.holds == 0:
            return self.setup.T_world_start @ loc.T_world_body_at(0)
        return self.setup.T_world_start @ loc.T_world_body_at(-1)

    # -- steps ------------------------------------------------------------------------
    def take_frame(self, t: float, phase: str,
                   init_offset: tuple[float, float] | None = None) -> int:
        """Capture, log, and feed the estimator one frame at robot time ``t``; with
        ``init_offset`` (the head's lateral_m, yaw_rad) also its ``init_motion`` record
        relative to frame 0 (after the frame, as ``sgnav sim`` writes it)."""
        t0 = time.perf_counter()
        frame = self.camera.grab()
        cam = self.setup.camera
        image = frame.image if frame.ok and frame.image is not None else np.zeros(
            (cam.height, cam.width, 3), np.uint8)
        extra: dict[str, Any] = {} if frame.ok else {"ok": False, "reason": frame.reason}
        mask = self.truth.mask(frame) if self.truth is not None else None
        index = self.log.write_frame(t, image, self.cycle, mask, phase=phase, **extra)
        if self.truth is not None:
            self.truth.record(self.log.writer, frame, index, t, phase)
        if init_offset is not None:
            # Camera b in camera a from the commanded head displacement (body still).
            T_bc = self.setup.T_body_cam
            T_a_b = se3_inverse(T_bc) @ planar_pose(0.0, *init_offset) @ T_bc
            im = self.config.init
            self.log.append("init_motion", t, frame_a=0, frame_b=index, T_a_b=T_a_b,
                            sigma_rot_rad=im.sigma_rot_rad, sigma_trans_m=im.sigma_trans_m)
        self.log.flush()
        feats = None
        if frame.ok:
            # Exactly the pixels `sgnav batch` will read back from the log.
            feats = self.extractor.extract(self.log.gray_frame(index))
            image = feats.as_seen(image)  # shown and classified as the features saw it
            self.last_image = image
        else:
            self.stats.frames_bad += 1
            self.last_image = None
            log.warning("frame %d unusable: %s", index, frame.reason)
        res = self.localizer.process(self.log.latest_input(), feats)
        if not res.tracked and phase != PHASE_INIT:
            self.stats.frames_lost += 1
            self.lost_streak += 1
        elif res.tracked:
            self.lost_streak = 0
        T_wc = self.T_world_body_est() @ self.setup.T_body_cam
        self.stats.frame_ms.append((time.perf_counter() - t0) * 1e3)
        if self.bridge is not None:
            self.bridge.log_camera(index, t, T_wc, cam, image,
                                   feats.uv if feats is not None else None)
        self.t = t
        return index

    def head_cycle(self, lateral_m: float, yaw_rad: float, phase: str) -> int:
        end_s = self.driver.head_cycle(self.cycle, lateral_m, yaw_rad)
        self.cycle += 1
        init = (lateral_m, yaw_rad) if phase == PHASE_INIT else None
        return self.take_frame(end_s, phase, init)

    def initialize(self) -> None:
        self.take_frame(self.driver.start(), PHASE_INIT)
        for lateral, yaw in self.config.init.offsets():
            self.head_cycle(lateral, yaw, PHASE_INIT)
        self.cycle_start = self.cycle

    def reached_goal(self) -> bool:
        if self.setup.goal_x_m is None:
            return False
        head_x = (self.T_world_body_est() @ self.setup.T_body_cam)[0, 3]
        return bool(head_x >= self.setup.goal_x_m + self.config.goal_overshoot_m)

    def goal_xy(self) -> FloatArray | None:
        if self.setup.goal_x_m is None:
            return None
        return np.array([self.setup.goal_x_m + self.config.goal_margin_m, self.setup.goal_y_m])

    def gait_step(self) -> None:
        if self.last_image is None:  # an unusable frame (e.g. the last manoeuvre frame)
            self.lost_streak = max(self.lost_streak, 1)
            return
        t_plan = time.perf_counter()
        T_world_body = self.T_world_body_est()
        step = self.planner.step(None, T_world_body, self.cycle,
                                 goal_xy_world=self.goal_xy(),
                                 traversable=self.fusion.traversable(self.last_image,
                                                                     T_world_body))
        self.stats.plan_ms.append((time.perf_counter() - t_plan) * 1e3)
        if step.plan is not None:
            self.log.append("plan", self.t, **step.plan.to_record())
            if self.bridge is not None:
                self.bridge.log_plan(step.plan.candidates_xyz(), step.plan.candidate_free(),
                                     step.plan.selection.chosen)
        if self.bridge is not None:
            self.bridge.log_traversable(step.traversable)
        self.log.append("control", self.t, **step.control_record(self.cycle))
        self.blocked_by = self.fusion.blocking_cues(step, T_world_body)
        if self.blocked_by:
            self.blocked_streak += 1
            return
        self.blocked_streak = 0
        kappa = float(step.kappa_per_m)
        c = self.cycle
        ack_s = self.driver.send_gait(c, kappa)
        self.log.append("command", max(ack_s, self.t), kappa=kappa, cycle=c)
        end_s = self.driver.wait_cycle(c)
        self.cycle += 1
        self.stats.gait_cycles += 1
        self.take_frame(end_s, PHASE_GAIT)

    def hold_step(self, reason: str, **fields: Any) -> None:
        self.stats.holds += 1
        self.log.append("hold", self.t, cycle=self.cycle, reason=reason, **fields)
        self.head_cycle(0.0, 0.0, PHASE_HOLD)

    def lost_step(self) -> StopReason | None:
        """Tracking is lost: hold, then (``max_blind_cycles``) move on blind, then end."""
        cfg = self.config
        if self.lost_streak > cfg.max_lost_holds + cfg.max_blind_cycles:
            return StopReason.TRACKING_LOST
        if self.lost_streak <= cfg.max_lost_holds or self.last_image is None:
            self.hold_step("tracking_lost")
        else:
            self.stats.blind_cycles += 1
            self.gait_step()
            if self.blocked_streak:
                # blocked while blind: it neither moved nor took a frame, and the lost
                # streak would never grow; the blocked rule holds and looks again
                return self.blocked_step()
        return None

    def blocked_step(self) -> StopReason | None:
        """The path is blocked: hold and plan again, up to ``max_blocked_holds``, then end."""
        if self.blocked_streak > self.config.max_blocked_holds:
            return StopReason.BLOCKED
        self.hold_step("blocked", cues=self.blocked_by)
        if not self.lost_streak:
            self.gait_step()  # plan again from the new frame
        return None

    def run(self) -> StopReason:
        self.initialize()
        while True:
            if self.stop():
                return StopReason.INTERRUPTED
            if self.reached_goal():
                return StopReason.GOAL
            if self.cycle - self.cycle_start >= self.config.max_cycles:
                return StopReason.MAX_CYCLES
            if self.lost_streak:
                reason = self.lost_step()
            elif self.blocked_streak:
                reason = self.blocked_step()
            else:
                reason = None
                self.gait_step()
            if reason is not None:
                return reason
            if self.on_cycle is not None:
                self.on_cycle(self.cycle - self.cycle_start, self.config.max_cycles)


@dataclass
class NavResult:
    """How the run ended and its report (report.json)."""

    stop_reason: StopReason
    report: dict[str, Any]
    error: RobotLinkError | None = None


def run_online(link: RobotLink, camera: FrameSource, setup: NavSetup, out: str | Path,
               config: NavigateConfig = _DEFAULT_CONFIG, *,
               truth: TruthRecorder | None = None, bridge: Any = None,
               stop: StopFlag | None = None,
               on_cycle: Callable[[int, int], None] | None = None) -> NavResult:
    """Navigate once (see the module docstring); writes the run log and report.json at
    ``out``. Returns how it ended; a link fault is returned in ``error`` (after HALT was
    tried and the log closed), not raised. SIGINT/SIGTERM during the run end it with
    ``INTERRUPTED`` (in the main thread)."""
    stop = stop or StopFlag()
    out = Path(out)
    t_start = time.perf_counter()
    link.abort = stop
    run = _NavLoop(link, camera, setup, out, config, truth, bridge, stop, on_cycle)
    error: RobotLinkError | None = None
    halt_acked: bool | None = None
    with _Signals(stop):
        try:
            reason = run.run()
        except LinkAborted:
            reason = StopReason.INTERRUPTED
        except RobotLinkError as err:
            reason, error = StopReason.LINK_FAULT, err
            log.error("link fault: %s", err)
        finally:
            halt_acked = run.driver.halt()
            run.log.flush()
    run.log.append("stop", run.t, reason=reason.value, halt_acknowledged=halt_acked,
                   **({"error": str(error)} if error is not None else {}))
    run.log.close()
    end = RunEnd(reason, time.perf_counter() - t_start, error, halt_acked, stop.signum,
                 run.reached_goal() if run.localizer.stats().frames else None)
    report = nav_report(end, run.stats, frames=run.log.frame_count,
                        replans=run.planner.replans, fusion=run.fusion,
                        link=run.driver.report(), localizer=run.localizer, setup=setup,
                        config=config, out=out, truth=truth)
    (out / REPORT_FILE).write_text(json.dumps(report, indent=2, default=json_default) + "\n")
    if bridge is not None and run.localizer.stats().frames:
        _ts, T_wc = run.localizer.trajectory_cam()
        bridge.log_trajectory("estimated", (setup.T_world_start @ T_wc)[:, :3, 3])
    return NavResult(reason, report, error)
