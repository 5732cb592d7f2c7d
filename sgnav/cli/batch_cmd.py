"""``sgnav batch RUN --out RESULT``: localization and mapping over a logged run; ``sgnav
batch RUN... --out DIR [--jobs N] [--cluster ray[://ADDRESS]] [--resume]``: over many,
each into ``DIR/<run name>/``, with ``DIR/summary.json``."""

from __future__ import annotations

import argparse

from sgnav.cli.config_args import add_config_args, config_from_args


def register(subparsers: argparse._SubParsersAction, parents: list[argparse.ArgumentParser]
             ) -> None:
    p = subparsers.add_parser(
        "batch", parents=parents, help="localize and map a logged run",
        description="Run the localization core (ORB front end with the gait motion prior, "
                    "iSAM2 back end) over a run log; write RESULT/trajectory.tum, "
                    "RESULT/map.ply and RESULT/report.json. With several runs (or --jobs, "
                    "--cluster, --resume): each run into DIR/<run name>/, a summary table "
                    "and DIR/summary.json; exit 0 only when every run succeeded.",
    )
    p.add_argument("run", metavar="RUN", nargs="+", help="run log directory")
    p.add_argument("--out", required=True, metavar="RESULT|DIR", help="output directory")
    p.add_argument("--jobs", type=_positive_int, default=None, metavar="N",
                   help="runs at once (worker processes, or Ray tasks); default: the cores")
    p.add_argument("--cluster", metavar="ray[://ADDRESS]", default=None,
                   help="run on Ray (needs sgnav[cluster]): ray (a local Ray), ray://auto "
                        "(the cluster this machine joined) or ray://HEAD:10001 (Ray "
                        "Client); RUNs and DIR must be paths every node sees")
    p.add_argument("--resume", action="store_true",
                   help="skip runs whose DIR/<run>/report.json is complete (status ok) and "
                        "newer than the run")
    p.add_argument("--odometry", choices=["gait", "none"], default=None,
                   help="odometry between-factors from the gait commands (or the log's "
                        "odometry records), or none (monocular ablation); default gait")
    p.add_argument("--solver", choices=["isam2", "batch"], default=None,
                   help="isam2: the online solution (default); batch: then "
                        "Levenberg-Marquardt over the whole graph")
    p.add_argument("--floor-prior", choices=["on", "off"], default=None,
                   help="floor prior on landmarks near the floor (metric scale from the "
                        "camera height); off: ablation; default on")
    p.add_argument("--odometry-calibration", choices=["on", "off"], default=None,
                   help="estimate the odometry's speed scale and turn-rate bias in the "
                        "graph; off: fuse the odometry as if it were true (ablation); "
                        "default on")
    p.add_argument("--rerun", metavar="FILE.rrd", help="write a Rerun recording")
    p.add_argument("--export-rosbag", metavar="OUT.bag|OUT.mcap",
                   help="also write the trajectory (nav_msgs/Path, PoseStamped, tf) and the "
                        "map (PointCloud2) as a ROS 1 .bag or ROS 2 .mcap (needs "
                        "sgnav[rosbag])")
    add_config_args(p)
    p.set_defaults(func=run)


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be 1 or more, not {value}")
    return value


def run(args: argparse.Namespace) -> int:
    if len(args.run) > 1 or args.jobs is not None or args.cluster or args.resume:
        from sgnav.cli.batch_fleet import run_many

        return run_many(args, config_from_args(args, batch_options(args)))
    return _run_one(args, args.run[0])


def _run_one(args: argparse.Namespace, run_dir: str) -> int:
    import json

    from sgnav.batch import run_batch
    from sgnav.cli.progress import progress

    config = config_from_args(args, batch_options(args))
    if args.export_rosbag:
        from sgnav.io.rosbag_export import check_export_path

        check_export_path(args.export_rosbag)
    report = run_batch(run_dir, args.out, config,
                       progress=lambda it, n: progress(it, total=n, desc="frames",
                                                       quiet=args.quiet))
    if args.export_rosbag:
        from sgnav.io.rosbag_export import export_result
        from sgnav.io.runlog import read_run

        export_result(args.out, args.export_rosbag, read_run(run_dir).meta.T_body_cam)
    if not args.quiet:
        keys = ["frames", "keyframes", "frames_tracked", "frames_lost", "landmarks",
                "ate_rmse_m", "ate_rmse_sim3_m", "scale_factor", "path_length_m",
                "odometry_speed_scale", "odometry_turn_bias_rps", "scale_sources",
                "floor_switched_off", "runtime_s"]
        print(json.dumps({k: report[k] for k in keys if k in report}, indent=2))
        print(scale_verdict(report))
    return 0


def scale_verdict(report: dict[str, object]) -> str:
    """One line on where the map's metric scale came from and whether its sources agree
    (and, after a monocular restart, that the parts' scales are tied only loosely)."""
    line = _scale_sources_line(report)
    restarts = report.get("map_restarts")
    if isinstance(restarts, int) and restarts > 0:
        line += (f"; the map started over {restarts} time(s) after tracking was lost, each "
                 f"part's scale carried on from the motion before the loss")
    return line


def _scale_sources_line(report: dict[str, object]) -> str:
    sources = []
    if report.get("init") == "known_motion":
        sources.append("the known initial motion")
    if report.get("odometry_used"):
        sources.append("the odometry" + (" (speed scale estimated)"
                                         if report.get("odometry_speed_scale") is not None
                                         else ""))
    if report.get("floor_prior"):
        sources.append("the floor")
    if not sources:
        return "scale: arbitrary (no metric source: no known motion, odometry or floor)"
    line = "scale from " + ", ".join(sources)
    switched = report.get("floor_switched_off")
    if isinstance(switched, dict):
        return f"{line}; the floor was switched off: {switched['reason']}"
    scale = report.get("scale_sources")
    if isinstance(scale, dict) and scale.get("disagreement"):
        return f"{line}; doubtful: {scale['disagreement']}"
    return line


def batch_options(args: argparse.Namespace) -> dict[str, object]:
    """The ``batch`` settings the options given on the command line set."""
    options: dict[str, object] = {}
    if args.odometry is not None:
        options["odometry"] = args.odometry
    if args.solver is not None:
        options["solver"] = args.solver
    if args.rerun:
        options["rerun_path"] = args.rerun
    for name in ("floor_prior", "odometry_calibration"):
        if getattr(args, name) is not None:
            options[name] = getattr(args, name) == "on"
    return options
