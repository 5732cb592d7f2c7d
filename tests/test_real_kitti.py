"""`sgnav batch` on real KITTI footage (the stretches under ../shared/data, read in place):
imported as users import them, with odometry made from the truth with a stated bias and
noise, it finishes, tracks, and beats dead reckoning with a metric scale."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from sgnav.batch import run_batch
from sgnav.io.frame_inputs import dead_reckoning
from sgnav.io.runlog import read_run
from sgnav.io.trajectory_files import read_tum
from sgnav.metrics import accuracy_report
from sgnav.run_settings import BatchConfig, config_from_mapping
from sgnav.trajectory import Trajectory

REPO = Path(__file__).resolve().parents[1]
# beside the repository (as CI has it), or where SGNAV_REAL_DATA says
DATA = Path(os.environ.get("SGNAV_REAL_DATA", REPO.parent / "shared" / "data"))

pytestmark = pytest.mark.skipif(
    not (DATA / "kitti06_000-050").is_dir(),
    reason="the real KITTI stretches are not here (../shared/data/kitti06_000-050)")


def _imported(tmp_path: Path, seq: str, speed_bias: float) -> Path:
    """``seq`` imported with odometry from its truth: ``speed_bias``, a 0.003 rad/s turn
    bias, 2 % speed and 0.01 rad/s turn noise, seed 7 (tools/make_odometry.py)."""
    src = DATA / seq

    def sgnav(*argv: object) -> None:
        subprocess.run([sys.executable, "-m", "sgnav", *map(str, argv)], check=True,
                       capture_output=True, cwd=REPO)

    sgnav("import", "kitti", src, "--poses", src / "poses.txt", "--out", tmp_path / "plain")
    subprocess.run([sys.executable, str(REPO / "tools" / "make_odometry.py"), "--run",
                    str(tmp_path / "plain"), "--out", str(tmp_path / "odom.csv"),
                    "--speed-bias", str(speed_bias), "--turn-bias", "0.003",
                    "--speed-noise", "0.02", "--turn-noise", "0.01", "--seed", "7"],
                   check=True, capture_output=True)
    sgnav("import", "kitti", src, "--poses", src / "poses.txt", "--odometry",
          tmp_path / "odom.csv", "--out", tmp_path / "run")
    return tmp_path / "run"


def _dead_reckoning_ate_m(run_dir: Path) -> float:
    run = read_run(run_dir)
    ts, T_world_cam = dead_reckoning(run.events, run.meta.T_body_cam)
    truth = read_tum(run_dir / "truth.tum")
    return accuracy_report(Trajectory(ts, T_world_cam), truth)["ate_rmse_m"]


@pytest.mark.parametrize("seq, speed_bias, max_fraction_of_dr, speed_scale_rel", [
    # measured: 0.35 m against 1.03 m, none lost; speed scale 1.079 against 1.053 (the
    # fitted road lies 1.57-1.61 m below the camera here, not the stated 1.65 m)
    ("kitti06_000-050", -0.05, 0.5, 0.03),
    # the on-ramp: 0.13 m against 0.32 m, 1 lost; speed scale 0.974 against 0.971
    ("kitti01_000-050", 0.03, 0.5, 0.01),
])
def test_batch_on_real_footage_is_metric_and_ahead_of_dead_reckoning(
        tmp_path, seq, speed_bias, max_fraction_of_dr, speed_scale_rel):
    run_dir = _imported(tmp_path, seq, speed_bias)
    report = run_batch(run_dir, tmp_path / "res")
    assert report["status"] == "ok" and report["frames"] == 51
    assert report["frames_tracked"] >= 0.95 * report["frames"]  # started at frame 1 or 2
    assert abs(report["scale_factor"] - 1.0) < 0.03  # the odometry's bias is not the map's
    assert report["ate_rmse_m"] < max_fraction_of_dr * _dead_reckoning_ate_m(run_dir)
    # the speed scale is estimated, the floor its metric source: true / odometry is
    # 1 / (1 + bias)
    assert report["odometry_speed_scale"] == pytest.approx(1.0 / (1.0 + speed_bias),
                                                           rel=speed_scale_rel)
    floor = report["floor_evidence"]
    assert floor["floors_found"] > 0.8 * floor["fits_tried"]
    assert report["scale_sources"]["disagreement"] is None


def _plain_import_with(tmp_path: Path, black: tuple[int, ...],
                       still_after: int | None = None) -> Path:
    """KITTI 06 imported without odometry, frames ``black`` replaced by black images and,
    with ``still_after``, the three frames after that one by copies of it (a camera
    that stops)."""
    import shutil

    import cv2
    import numpy as np

    src = DATA / "kitti06_000-050"
    run_dir = tmp_path / "run"
    subprocess.run([sys.executable, "-m", "sgnav", "import", "kitti", str(src), "--poses",
                    str(src / "poses.txt"), "--out", str(run_dir)], check=True,
                   capture_output=True, cwd=REPO)
    frames = run_dir / "frames"
    for i in range(still_after + 1, still_after + 4) if still_after is not None else ():
        (frames / f"{i:06d}.png").unlink()  # a hard link to the dataset's image
        shutil.copyfile(src / "image_0" / f"{still_after:06d}.png", frames / f"{i:06d}.png")
    for i in black:
        (frames / f"{i:06d}.png").unlink()
        cv2.imwrite(str(frames / f"{i:06d}.png"), np.zeros((370, 1226), np.uint8))
    return run_dir


def test_a_monocular_run_that_stopped_before_it_was_lost_starts_over_at_a_usable_unit(
        tmp_path):
    """The camera stands still for three frames, then three black frames lose it: the
    motion per frame before the loss is nil, so the new start takes half the old map's
    typical keyframe step as its unit (a unit of nil made a start of 8 landmarks, lost
    again at once: 3 restarts, 41 frames tracked)."""
    run_dir = _plain_import_with(tmp_path, (20, 21, 22), still_after=16)
    report = run_batch(run_dir, tmp_path / "res", BatchConfig())
    assert report["status"] == "ok"
    assert report["map_restarts"] <= 2 and report["frames_tracked"] >= 43  # measured 2, 44


def test_a_monocular_run_lost_for_frames_starts_over_and_tracks_on(tmp_path):
    """Three black frames mid-run lose a monocular run (no odometry to bridge them):
    the map starts over with a new two-view start after them, held where the motion
    before the loss leads, and the run tracks on; without the restart it is lost for
    good."""
    run_dir = _plain_import_with(tmp_path, (20, 21, 22))
    mono = BatchConfig()  # the defaults: a run without odometry records is monocular
    report = run_batch(run_dir, tmp_path / "res", mono)
    assert report["status"] == "ok" and report["map_restarts"] == 1
    assert report["init"] == "two_view" and report["odometry_used"] is False
    assert report["frames_tracked"] >= 46  # measured 47: the black frames and one more lost
    assert report["orientation_rmse_deg"] < 1.0  # measured 0.36
    assert report["ate_rmse_sim3_m"] < 0.15  # measured 0.079 m over 60 m
    never = run_batch(run_dir, tmp_path / "never", config_from_mapping(
        {"initialization": {"restart_after_lost": 0}}, mono))
    assert never["map_restarts"] == 0 and never["frames_tracked"] <= 21


def test_the_batch_solve_on_the_on_ramp_keeps_the_online_shape(tmp_path):
    """`--solver batch` on KITTI 01 (+3 % odometry): its re-association searches only
    near landmarks (road imports: 12 camera heights); the far ones came back as
    look-alikes and bent the shape (Sim(3) 0.189 m against 0.111 m online)."""
    from dataclasses import replace

    from sgnav.run_settings import Solver

    run_dir = _imported(tmp_path, "kitti01_000-050", 0.03)
    report = run_batch(run_dir, tmp_path / "res", replace(BatchConfig(), solver=Solver.BATCH))
    assert report["status"] == "ok" and report["batch_solver"]["status"] == "ok"
    assert report["batch_solver"]["reassociated_observations"] < 600  # measured 198
    assert report["ate_rmse_sim3_m"] < 0.14  # measured 0.116 (online 0.111)
    assert report["ate_rmse_m"] < 0.5 * _dead_reckoning_ate_m(run_dir)  # 0.136 against 0.322
