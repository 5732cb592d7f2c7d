"""Closed-loop evaluation over random obstacle fields: `sgnav navigate --sim field` for
many seeds; prints JSON (success rate, collisions, pose errors, runtimes, per seed).

    python tools/eval_navigate_field.py --seeds 0-19 [--scenario field] [--out DIR]
        [--map-obstacles on|off]

Success: the true head passed the goal line without a collision.
"""

from __future__ import annotations

import argparse
import json
import logging
import tempfile
import time
from pathlib import Path


def parse_seeds(text: str) -> list[int]:
    seeds: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            seeds += list(range(int(a), int(b) + 1))
        else:
            seeds.append(int(part))
    return seeds


def main() -> None:
    from sgnav.navigate import NavigateConfig
    from sgnav.navigate_sim import navigate_sim
    from sgnav.plan.map_obstacles import MapObstacleConfig

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", default="0-19")
    ap.add_argument("--scenario", default="field")
    ap.add_argument("--out", default=None, help="keep the run logs here")
    ap.add_argument("--map-obstacles", choices=("on", "off"), default="on",
                    help="the map-point obstacle cue (default on)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    root = Path(args.out or tempfile.mkdtemp(prefix="sgnav_field_"))
    config = NavigateConfig(map_obstacles=MapObstacleConfig(
        enabled=args.map_obstacles == "on"))
    rows = []
    for seed in parse_seeds(args.seeds):
        t0 = time.perf_counter()
        res = navigate_sim(args.scenario, root / f"seed{seed:03d}", seed=seed,
                           config=config)
        r = res.report
        rows.append({
            "seed": seed, "stop_reason": r["stop_reason"], "reached_goal": r["reached_goal"],
            "collisions": r["collisions"], "cycles": r["cycles"],
            "path_length_m": round(r["path_length_m"], 3),
            "min_clearance_m": round(r["min_clearance_m"], 4),
            "final_pose_error_m": r["final_pose_error_m"],
            "online_ate_rmse_m": r.get("online_ate_rmse_m"),
            "frames_lost": r["frames_lost"], "wall_s": round(time.perf_counter() - t0, 1),
            "error": r.get("error"),
            "map_obstacle_frames": r.get("map_obstacles", {}).get("frames_marked"),
        })
        print(json.dumps(rows[-1]), flush=True)
    ok = [x for x in rows if x["reached_goal"] and x["collisions"] == 0]
    errs = sorted(x["final_pose_error_m"] / max(x["path_length_m"], 1e-9)
                  for x in rows if x["final_pose_error_m"] is not None)
    print(json.dumps({
        "scenario": args.scenario, "map_obstacles": args.map_obstacles, "runs": len(rows),
        "success": len(ok),
        "success_rate": len(ok) / max(len(rows), 1),
        "runs_with_collision": sum(1 for x in rows if x["collisions"]),
        "median_final_error_fraction_of_path": errs[len(errs) // 2] if errs else None,
        "max_final_error_fraction_of_path": errs[-1] if errs else None,
        "median_wall_s": sorted(x["wall_s"] for x in rows)[len(rows) // 2] if rows else None,
        "logs": str(root),
    }, indent=2))


if __name__ == "__main__":
    main()
