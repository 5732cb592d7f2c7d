"""``sgnav demo``: the paper's experiment end to end on defaults. Navigate the ``paper``
scenario in simulation (with a Rerun recording), batch-optimise the recorded log, and
draw the overhead view and the curvature commands."""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sgnav.batch import BatchConfig, Solver, run_batch
from sgnav.io.gait_files import default_gait
from sgnav.io.runlog import read_run
from sgnav.io.trajectory_files import read_tum
from sgnav.navigate import ONLINE_TRAJECTORY_FILE
from sgnav.navigate_sim import navigate_sim
from sgnav.sim.collision import Footprint
from sgnav.sim.field import realize
from sgnav.sim.scenario import FieldDensity, load_scenario
from sgnav.viz.nav_plots import plot_curvature, plot_overhead
from sgnav.viz.rerun_bridge import RerunBridge

SCENARIO = "paper"


@dataclass(frozen=True)
class DemoResult:
    run_dir: Path
    batch_dir: Path
    rrd_path: Path
    overhead_png: Path
    curvature_png: Path
    summary: dict[str, Any]


def run_demo(out: str | Path, *, seed: int = 0, on_cycle: Any = None,
             progress: Any = None) -> DemoResult:
    """Write DIR/run (the run log), DIR/batch (batch results), DIR/demo.rrd,
    DIR/overhead.png and DIR/curvature.png; return the summary (also DIR/summary.json).
    A previous demo's outputs in DIR are replaced."""
    out = Path(out)
    run_dir, batch_dir, rrd = out / "run", out / "batch", out / "demo.rrd"
    for d in (run_dir, batch_dir):
        if (d / "meta.json").is_file() or (d / "report.json").is_file():
            shutil.rmtree(d)
    out.mkdir(parents=True, exist_ok=True)
    with RerunBridge.save(rrd) as bridge:
        nav = navigate_sim(SCENARIO, run_dir, seed=seed, bridge=bridge, on_cycle=on_cycle)
        if nav.error is not None:
            raise nav.error
        batch = run_batch(run_dir, batch_dir, BatchConfig(solver=Solver.BATCH),
                          progress=progress)
        truth = read_tum(run_dir / "truth.tum")
        bridge.log_trajectory("truth", truth.positions_xyz)
        T_ws = np.asarray(read_run(run_dir).meta.extra.get("T_world_start", np.eye(4)))
        est = read_tum(batch_dir / "trajectory.tum")
        bridge.log_trajectory("batch", (T_ws @ est.poses_se3)[:, :3, 3])
    rep = nav.report
    summary = {
        "reached_goal": rep["reached_goal"],
        "collisions": rep["collisions"],
        "cycles": rep["cycles"],
        "path_length_m": rep["path_length_m"],
        "min_clearance_m": rep["min_clearance_m"],
        "final_pose_error_m": rep["final_pose_error_m"],
        "online_ate_rmse_m": rep.get("online_ate_rmse_m"),
        "batch_ate_rmse_m": batch.get("ate_rmse_m"),
        "navigate_runtime_s": rep["runtime_s"],
        "rrd": str(rrd),
    }
    overhead, curvature = out / "overhead.png", out / "curvature.png"
    draw_run(run_dir, batch_dir, overhead, curvature)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return DemoResult(run_dir, batch_dir, rrd, overhead, curvature, summary)


def draw_run(run_dir: Path, batch_dir: Path | None, overhead: Path, curvature: Path) -> None:
    """The two PNGs of a simulated navigate run (and its batch result, if given)."""
    run = read_run(run_dir)
    meta = run.meta.extra
    # The field as the run drew it: its density and the head it was drawn for.
    footprint = meta.get("sim", {}).get("footprint")
    scenario = realize(load_scenario(meta.get("scenario", SCENARIO)), default_gait(),
                       int(meta.get("seed", 0)),
                       FieldDensity(meta.get("field", {}).get("density", "normal")),
                       None if footprint is None else Footprint(**footprint))
    specs = list(scenario.boxes) + [w.as_box() for w in scenario.walls]
    boxes = [(b.x_m, b.y_m, b.length_m, b.width_m, math.radians(b.yaw_deg)) for b in specs]
    T_ws = np.asarray(meta.get("T_world_start", np.eye(4)), dtype=float)
    trajs: dict[str, np.ndarray] = {}
    if (run_dir / "truth.tum").is_file():
        trajs["truth"] = read_tum(run_dir / "truth.tum").positions_xyz[:, :2]
    if (run_dir / ONLINE_TRAJECTORY_FILE).is_file():
        trajs["online"] = read_tum(run_dir / ONLINE_TRAJECTORY_FILE).positions_xyz[:, :2]
    if batch_dir is not None and (batch_dir / "trajectory.tum").is_file():
        est = read_tum(batch_dir / "trajectory.tum")
        trajs["batch"] = (T_ws @ est.poses_se3)[:, :2, 3]
    plot_overhead(overhead, boxes, trajs, meta.get("goal_x_m"),
                  f"{scenario.name}: camera trajectories (m)")
    ctrl = run.of_kind("control")
    t = np.array([e.t for e in ctrl])
    plot_curvature(curvature, t, np.array([e["kappa_ff"] for e in ctrl], dtype=float),
                   np.array([e["kappa"] for e in ctrl], dtype=float),
                   f"{scenario.name}: curvature commands per gait cycle")
