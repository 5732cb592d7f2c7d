"""``sgnav navigate``: online navigation in simulation (``--sim``) or on the robot
(``--port`` and ``--camera``)."""

from __future__ import annotations

import argparse

from sgnav.cli.config_args import add_config_args, config_from_args
from sgnav.cli.rerun_args import add_rerun_args
from sgnav.cli.sim_cmd import add_density_arg, add_world_arg

# Exit statuses beyond the package's 0 / 2: the run ended without reaching the goal,
# and the conventional 128 + signal number for SIGINT / SIGTERM.
EXIT_NOT_REACHED = 1


def register(subparsers: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]
             ) -> None:
    p = subparsers.add_parser(
        "navigate", parents=parents, help="online navigation (simulation or robot)",
        description="Closed-loop navigation: the known-motion initialization, then per gait "
                    "cycle command, capture, localization update, re-plan (every 4 cycles "
                    "or when blocked) and control, until the goal or --max-cycles. Writes "
                    "a run log at RUN (replayable by `sgnav batch`) and RUN/report.json. "
                    "Exit status: 0 goal reached, 1 ended elsewhere, 2 error or link "
                    "fault (robot halted), 130/143 SIGINT/SIGTERM (robot halted).",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--sim", metavar="SCENARIO", help="simulate a scenario (name or YAML)")
    src.add_argument("--port", metavar="DEV", help="the robot's serial port (device or "
                                                   "pyserial URL)")
    p.add_argument("--camera", metavar="SRC", help="with --port: camera index, video file "
                                                   "or stream URL")
    p.add_argument("--calib", metavar="CAMERA.yaml", help="with --port: camera calibration "
                                                          "with T_body_cam")
    p.add_argument("--gait", metavar="GAIT.yaml", help="with --port: gait map")
    p.add_argument("--seed", type=int, default=0, help="simulation seed (default 0)")
    p.add_argument("--camera-noise", choices=("none", "rf"), default="none",
                   help="simulation: clean images or the radio link's corruption")
    add_world_arg(p)
    add_density_arg(p)
    p.add_argument("--out", required=True, metavar="RUN", help="run log directory to write")
    p.add_argument("--goal-x", type=float, default=None, metavar="X_M",
                   help="goal line x (m, world frame; default: the scenario's exit)")
    p.add_argument("--command", choices=("gait", "shape"), default="gait",
                   help="command each cycle by the gait's parameters and kappa, or also "
                        "send the N-link joint-angle frames")
    p.add_argument("--max-cycles", type=int, default=150, metavar="N",
                   help="gait cycles at most (default 150)")
    p.add_argument("--map-obstacles", choices=("on", "off"), default="on",
                   help="mark the map's points above the floor as obstacles in the "
                        "segmentation mask (default on; off: the ground model alone)")
    p.add_argument("--stop-when-map-blocked", choices=("on", "off"), default="on",
                   help="stand still (then end 'blocked') when the map's obstacle points "
                        "alone block the chosen path within one cycle (default on)")
    p.add_argument("--stop-when-tall-blocked", choices=("on", "off"), default="on",
                   help="the same stop when the segmentation's tall obstacles (non-ground "
                        "runs 3 or more blocks high, or up to the image's top) block it "
                        "(default on)")
    add_rerun_args(p)
    add_config_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json
    import signal
    import sys

    from sgnav.cli.rerun_args import bridge_from_args
    from sgnav.errors import ConfigError
    from sgnav.navigate import CommandMode, NavigateConfig, StopReason
    from sgnav.plan.map_obstacles import MapObstacleConfig

    if args.max_cycles < 1:
        raise ConfigError(f"--max-cycles must be at least 1, got {args.max_cycles}")
    if args.port is not None and not args.camera:
        raise ConfigError("--port needs --camera SRC")
    if args.port is not None and args.world != "clean":
        raise ConfigError("--world is a simulation option (--sim)")
    if args.port is not None and args.density != "normal":
        raise ConfigError("--density is a simulation option (--sim)")
    # What both the simulated and the real robot take from the command line.
    common = {"max_cycles": args.max_cycles, "command_mode": CommandMode(args.command),
              "map_obstacles": MapObstacleConfig(enabled=args.map_obstacles == "on"),
              "stop_when_map_blocked": args.stop_when_map_blocked == "on",
              "stop_when_tall_blocked": args.stop_when_tall_blocked == "on",
              "localization": config_from_args(args)}
    bridge = bridge_from_args(args)
    show = not args.quiet and sys.stderr.isatty()
    bar = None

    def on_cycle(done: int, total: int) -> None:
        nonlocal bar
        if not show:
            return
        if bar is None:
            from tqdm import tqdm

            bar = tqdm(total=total, desc="cycles", unit="cycle", leave=False, file=sys.stderr)
        bar.n = done
        bar.refresh()

    try:
        if args.sim is not None:
            from sgnav.navigate_sim import navigate_sim

            config = NavigateConfig(**common)
            result = navigate_sim(args.sim, args.out, seed=args.seed, config=config,
                                  camera_noise=args.camera_noise, world=args.world,
                                  density=args.density,
                                  goal_x_m=args.goal_x,
                                  bridge=bridge, on_cycle=on_cycle)
        else:
            from sgnav.navigate_sim import navigate_robot

            config = NavigateConfig(time_scale=1.0, **common)
            result = navigate_robot(args.port, args.camera, args.out, calibration=args.calib,
                                    gait_file=args.gait, goal_x_m=args.goal_x, config=config,
                                    bridge=bridge, on_cycle=on_cycle)
    finally:
        if bar is not None:
            bar.close()
        if bridge is not None:
            bridge.close()
    rep = result.report
    if not args.quiet:
        keys = ["stop_reason", "reached_goal", "collisions", "cycles", "path_length_m",
                "min_clearance_m", "replans", "final_pose_error_m", "halt_acknowledged",
                "runtime_s"]
        print(json.dumps({k: rep.get(k) for k in keys}, indent=2))
    if result.error is not None:
        sys.stderr.write(f"sgnav: error: {result.error} (robot halt "
                         f"{'acknowledged' if rep.get('halt_acknowledged') else 'NOT acknowledged'}"
                         f"; log flushed at {args.out})\n")
        return 2
    if result.stop_reason is StopReason.INTERRUPTED:
        return 143 if rep.get("signal") == int(signal.SIGTERM) else 130
    return 0 if rep.get("reached_goal") else EXIT_NOT_REACHED
