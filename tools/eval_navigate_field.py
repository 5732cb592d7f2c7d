"""Closed-loop evaluation over random obstacle fields: `sgnav navigate --sim field` for
many seeds; prints JSON (success rate, collisions, pose errors, runtimes, per seed).

    python tools/eval_navigate_field.py --seeds 0-19 [--scenario field] [--out DIR]
        [--world clean|hard] [--density normal|dense] [--map-obstacles on|off] [--jobs N]

Success: the true head passed the goal line without a collision. `--jobs N` runs N seeds
at once (sgnav.fleet's worker processes, one thread each); the per-seed lines then come
in the order the seeds finish.
"""

from __future__ import annotations

import argparse
import json
import logging
import tempfile
import time
from pathlib import Path
from typing import Any


def parse_seeds(text: str) -> list[int]:
    seeds: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            seeds += list(range(int(a), int(b) + 1))
        else:
            seeds.append(int(part))
    return seeds


def navigate_seed(job: tuple[str, Path, int, Any, str, str]) -> dict[str, Any]:
    """One seed's navigation (in a worker process): its row. ``job``: (scenario, log
    directory, seed, NavigateConfig, world, density)."""
    from sgnav.navigate_sim import navigate_sim

    scenario, run_dir, seed, config, world, density = job
    t0 = time.perf_counter()
    r = navigate_sim(scenario, run_dir, seed=seed, config=config, world=world,
                     density=density).report
    return {
        "seed": seed, "stop_reason": r["stop_reason"], "reached_goal": r["reached_goal"],
        "collisions": r["collisions"], "cycles": r["cycles"],
        "path_length_m": round(r["path_length_m"], 3),
        "min_clearance_m": round(r["min_clearance_m"], 4),
        "final_pose_error_m": r["final_pose_error_m"],
        "online_ate_rmse_m": r.get("online_ate_rmse_m"),
        "frames_lost": r["frames_lost"], "wall_s": round(time.perf_counter() - t0, 1),
        "error": r.get("error"),
        "map_obstacle_frames": r.get("map_obstacles", {}).get("frames_marked"),
    }


def main() -> None:
    from sgnav.fleet import FleetConfig, run_jobs
    from sgnav.navigate import NavigateConfig
    from sgnav.plan.map_obstacles import MapObstacleConfig

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", default="0-19")
    ap.add_argument("--scenario", default="field")
    ap.add_argument("--out", default=None, help="keep the run logs here")
    ap.add_argument("--world", choices=("clean", "hard"), default="clean",
                    help="the clean simulator or the hard world (default clean)")
    ap.add_argument("--density", choices=("normal", "dense"), default="normal",
                    help="the random field's density (default normal)")
    ap.add_argument("--map-obstacles", choices=("on", "off"), default="on",
                    help="the map-point obstacle cue (default on)")
    ap.add_argument("--jobs", type=int, default=1, help="seeds at once (default 1)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    root = Path(args.out or tempfile.mkdtemp(prefix="sgnav_field_"))
    config = NavigateConfig(map_obstacles=MapObstacleConfig(
        enabled=args.map_obstacles == "on"))
    seeds = parse_seeds(args.seeds)
    jobs = [(args.scenario, root / f"seed{seed:03d}", seed, config, args.world, args.density)
            for seed in seeds]
    found: list[dict[str, Any] | None] = [None] * len(jobs)
    failed = 0
    for outcome in run_jobs(navigate_seed, jobs, FleetConfig(jobs=args.jobs)):
        row = outcome.value
        if row is None:  # the run raised, or its worker died: a failed seed
            failed += 1
            row = {"seed": seeds[outcome.index], "reached_goal": False, "collisions": 0,
                   "final_pose_error_m": None, "wall_s": None, "error": outcome.error}
        found[outcome.index] = row
        print(json.dumps(row), flush=True)
    rows = [row for row in found if row is not None]
    ok = [x for x in rows if x["reached_goal"] and x["collisions"] == 0]
    errs = sorted(x["final_pose_error_m"] / max(x["path_length_m"], 1e-9)
                  for x in rows if x["final_pose_error_m"] is not None)
    print(json.dumps({
        "scenario": args.scenario, "world": args.world, "density": args.density,
        "map_obstacles": args.map_obstacles, "runs": len(rows),
        "success": len(ok),
        "success_rate": len(ok) / max(len(rows), 1),
        "runs_with_collision": sum(1 for x in rows if x["collisions"]),
        "median_final_error_fraction_of_path": errs[len(errs) // 2] if errs else None,
        "max_final_error_fraction_of_path": errs[-1] if errs else None,
        "median_wall_s": _median([x["wall_s"] for x in rows if x["wall_s"] is not None]),
        "logs": str(root),
        **({"failed": failed} if failed else {}),
    }, indent=2))


def _median(values: list[float]) -> float | None:
    """The upper median of ``values`` (None when empty), as the summary always gave it."""
    return sorted(values)[len(values) // 2] if values else None


if __name__ == "__main__":
    main()
