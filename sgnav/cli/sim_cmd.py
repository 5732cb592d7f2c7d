"""``sgnav sim SCENARIO --out RUN``: an open-loop scripted run in the simulator."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]
             ) -> None:
    p = subparsers.add_parser(
        "sim", parents=parents, help="an open-loop scripted run in the simulator",
        description="Simulate a scenario's open-loop curvature script (after the known "
                    "head manoeuvre) and write a run log with frames, ground masks, "
                    "commands, init_motion and ground truth. Shipped scenarios: paper, "
                    "field, straight, loop, turns; or a path to a scenario YAML file.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="shipped scenario name or YAML file")
    p.add_argument("--out", required=True, metavar="RUN", help="run log directory to write")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--cycles", type=int, default=None, metavar="N",
                   help="gait cycles after the manoeuvre (default: the script's length)")
    p.add_argument("--camera-noise", choices=("none", "rf"), default="none",
                   help="clean images, or the analog radio link's corruption")
    add_world_arg(p)
    add_density_arg(p)
    p.add_argument("--overwrite", action="store_true", help="replace a run log at RUN")
    p.set_defaults(func=run)


def add_world_arg(p: argparse.ArgumentParser) -> None:
    """``--world clean|hard``, shared by ``sgnav sim`` and ``sgnav navigate --sim``."""
    p.add_argument("--world", choices=("clean", "hard"), default="clean",
                   help="the clean simulator, or the hard world: its camera (motion blur, "
                        "vignetting, lagging auto-exposure, sensor noise, JPEG) and robot "
                        "(gait drift, slip, head roll and pitch)")


def add_density_arg(p: argparse.ArgumentParser) -> None:
    """``--density normal|dense``, shared by ``sgnav sim`` and ``sgnav navigate --sim``."""
    p.add_argument("--density", choices=("normal", "dense"), default="normal",
                   help="a random field's density: as its scenario gives it, or a passage "
                        "only 10%% wider than the head's swept width and up to 3x the "
                        "boxes (default normal)")


def run(args: argparse.Namespace) -> int:

    from sgnav.errors import SimError
    from sgnav.sim.rf_noise import CameraNoise
    from sgnav.sim.run import run_scripted
    from sgnav.sim.scenario import load_scenario

    if args.cycles is not None and args.cycles < 0:
        raise SimError(f"--cycles must be >= 0, got {args.cycles}")
    scenario = load_scenario(args.scenario)
    from sgnav.cli.progress import StepProgress

    with StepProgress(quiet=args.quiet) as on_frame:
        summary = run_scripted(scenario, args.out, seed=args.seed, cycles=args.cycles,
                               camera_noise=CameraNoise(args.camera_noise),
                               overwrite=args.overwrite, world=args.world,
                               density=args.density,
                               on_frame=on_frame)
    if not args.quiet:
        goal = "" if summary.reached_goal is None else (
            f", goal {'reached' if summary.reached_goal else 'not reached'}")
        print(f"wrote {summary.run_dir}: {summary.frames} frames, {summary.cycles} gait "
              f"cycles, path {summary.path_length_m:.2f} m, min clearance "
              f"{summary.min_clearance_m * 100:.1f} cm"
              f"{', COLLIDED' if summary.collided else ''}{goal}")
    return 0
