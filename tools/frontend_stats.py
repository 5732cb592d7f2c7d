#!/usr/bin/env python3
"""Front-end statistics of runs localized as `sgnav batch` does, one JSON line per run
(or a Markdown table of them): the figures that set a hard-world run beside real footage.

    python tools/frontend_stats.py RUN [RUN ...] [--table] [--save STATS.jsonl]
        [--out DIR] [--odometry none]

RUN: a run log directory (a simulated run from `sgnav sim`, an imported real sequence),
localized with the run's defaults (`sgnav batch RUN`); or a .jsonl file this tool
saved, read back rather than localized again (to tabulate earlier measurements).
`--out DIR` keeps each run's batch results in DIR/NAME (default: a temporary folder);
`--odometry none` localizes without odometry factors (`sgnav batch --odometry none`, the
way to localize a sequence imported without odometry monocularly).

Per run (sgnav.localization.frontend_stats): keypoints per frame (median, p5, p95); the
inlier ratio of the tracker's guided matches per tracked frame (median, p5, p95); track
length, the observations per landmark in the final graph (median, mean, p95); the
reprojection residuals of those observations at the final poses and map (median and
p95 of their length, px, and 1.4826 MAD of their u and v components, px); frames lost
(count, fraction, and the tracker's pose-refinement inliers in each lost frame); the
fraction of frames that became keyframes.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
from pathlib import Path
from typing import Any


def measure(run_dir: Path, out_dir: Path, odometry: str = "gait") -> dict[str, Any]:
    """The statistics of ``run_dir`` localized into ``out_dir`` with ``odometry``
    (``gait`` or ``none``), plus its name and the batch report's status."""
    from sgnav.batch import BatchConfig, run_batch
    from sgnav.io.runlog import read_run
    from sgnav.localization.frontend_stats import frontend_stats
    from sgnav.localization.inputs import OdometrySource

    K = read_run(run_dir).meta.camera.K
    passes: list[dict[str, Any]] = []
    report = run_batch(run_dir, out_dir, BatchConfig(odometry=OdometrySource(odometry)),
                       inspect=lambda loc: passes.append(frontend_stats(loc, K)))
    return {"name": run_dir.name, "run": str(run_dir), "odometry": odometry,
            "status": report["status"], **passes[-1]}


def _fmt(x: float | None, digits: int) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _median_range(d: dict[str, float | None], digits: int) -> str:
    """``median (p5-p95)``, or ``-`` where there were no values."""
    if d["median"] is None:
        return "-"
    return f"{_fmt(d['median'], digits)} ({_fmt(d['p5'], digits)}-{_fmt(d['p95'], digits)})"


TABLE_HEADER = (
    "| run | frames | keypoints/frame median (p5-p95) | inlier ratio median (p5-p95) "
    "| track length median / mean / p95 | residual px median / p95 / sigma "
    "| lost | keyframes |\n|---|---|---|---|---|---|---|---|")


def table_row(s: dict[str, Any]) -> str:
    """One run's statistics ``s`` (a JSON line of this tool) as a Markdown table row."""
    kp, ir, tl, rp = (s["keypoints_per_frame"], s["inlier_ratio"], s["track_length"],
                      s["reprojection"])
    lost = s["frames_lost"]
    name = s["name"] + (", --odometry none" if s.get("odometry") == "none" else "")
    cells = [
        name, str(s["frames"]),
        _median_range(kp, 0), _median_range(ir, 2),
        f"{_fmt(tl['median'], 1)} / {_fmt(tl['mean'], 2)} / {_fmt(tl['p95'], 1)}",
        f"{_fmt(rp['median_px'], 2)} / {_fmt(rp['p95_px'], 2)} / "
        f"{_fmt(rp['robust_sigma_px'], 2)}",
        f"{lost['count']} ({_fmt(lost['fraction'], 2)})",
        _fmt(s["keyframes_fraction"], 2),
    ]
    return "| " + " | ".join(cells) + " |"


def _stats_of(arg: Path, out_root: Path, odometry: str) -> list[dict[str, Any]]:
    """The statistics ``arg`` names: a saved .jsonl file's lines, or a run measured."""
    if arg.suffix == ".jsonl":
        return [json.loads(line) for line in arg.read_text().splitlines() if line.strip()]
    return [measure(arg, out_root / arg.name, odometry)]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN")
    p.add_argument("--table", action="store_true", help="a Markdown table, one row per run")
    p.add_argument("--save", type=Path, help="also write the JSON lines to this file")
    p.add_argument("--out", type=Path, help="keep the batch results in DIR/NAME")
    p.add_argument("--odometry", choices=("gait", "none"), default="gait",
                   help="odometry factors as the run has them, or none (monocular)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from sgnav.errors import SgnavError

    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        out_root = args.out or Path(tmp)
        for arg in args.runs:
            try:
                new = _stats_of(arg, out_root, args.odometry)
            except SgnavError as err:
                print(f"frontend_stats: error: {err}", file=sys.stderr)
                return 1
            rows.extend(new)
            if not args.table:
                print("".join(json.dumps(r) + "\n" for r in new), end="", flush=True)
    if args.save is not None:
        args.save.write_text("".join(json.dumps(r) + "\n" for r in rows))
    if args.table:
        print(TABLE_HEADER)
        print("\n".join(table_row(r) for r in rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
