"""KITTI's image size and road settings: a 1226x370 rectified render (KITTI's K) of the
simulator in the KITTI layout, with a biased, noisy ODOM.csv, imported with the default
`road` terrain (no planar prior, floor prior in the keyframe's frame). `batch` tracks
and beats both odometry dead reckoning and odometry-scaled essential-matrix VO."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from sgnav.batch import BatchConfig, run_batch
from tests import dataset_layouts as layouts
from tests.conftest import REPO_ROOT
from tests.import_helpers import STEADY_HEAD, make_odometry

KITTI_K = np.array([[718.856, 0.0, 607.1928], [0.0, 718.856, 185.2157], [0.0, 0.0, 1.0]])


def _tool(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO_ROOT / "tools" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def kitti_res_run(tmp_path_factory) -> Path:
    from sgnav.camera import CameraModel
    from sgnav.cli.main import main
    from sgnav.geometry import R_BODY_CAMFORWARD, make_se3
    from sgnav.sim.motion import TruthModel
    from sgnav.sim.run import run_scripted
    from sgnav.sim.scenario import load_scenario

    root = tmp_path_factory.mktemp("kitti_res")
    run_scripted(load_scenario("paper"), root / "sim", seed=1, cycles=60,
                 camera=CameraModel(1226, 370, KITTI_K, np.zeros(5)),
                 T_head_cam=make_se3(R_BODY_CAMFORWARD, np.array([0.02, 0.0, 0.045])),
                 truth=TruthModel(**STEADY_HEAD))
    poses = layouts.write_kitti(root / "sim", root / "seq")
    base = ["import", "kitti", str(root / "seq"), "--poses", str(poses),
            "--camera-height", "0.045", "-q"]
    assert main([*base, "--out", str(root / "plain")]) == 0
    odom = make_odometry(root / "plain", root / "odom.csv", speed_bias=0.04, turn_bias=0.001,
                         speed_noise=0.02, turn_noise=0.001)
    assert main([*base, "--out", str(root / "run"), "--odometry", str(odom)]) == 0
    return root / "run"


def test_kitti_size_road_run_beats_dead_reckoning_and_essential_vo(kitti_res_run, tmp_path):
    from sgnav.io.runlog import read_run
    from sgnav.io.trajectory_files import read_tum
    from sgnav.metrics import accuracy_report
    from sgnav.trajectory import Trajectory

    run = read_run(kitti_res_run)
    assert (run.meta.camera.width, run.meta.camera.height) == (1226, 370)
    assert run.meta.extra["localization"]["localizer"]["floor_frame"] == "keyframe"
    # imports keep the 1 px pixel sigma (sgnav.io.datasets.common.IMPORT_PIXEL_SIGMA_PX)
    assert run.meta.extra["localization"]["localizer"]["backend"] == {"pixel_sigma_px": 1.0}
    r = run_batch(kitti_res_run, tmp_path / "res", BatchConfig())
    assert r["init"] == "two_view"
    assert r["frames_tracked"] >= 0.95 * r["frames"], r
    truth = read_tum(kitti_res_run / "truth.tum")
    bench = _tool("bench_kitti_baselines")
    base = {}
    for name, fn in (("dead_reckoning", bench.dead_reckoning),
                     ("essential_vo", bench.essential_vo)):
        t, T = fn(run)
        base[name] = accuracy_report(Trajectory(t, T), truth)
    # Measured over 3 m (60 frames, 2026-12-15): batch 13.1 mm (Sim(3) 2.7 mm), dead
    # reckoning 39.4 mm (18.8), E-VO 24.5 mm (15.2). Shorter runs are no test of the metric
    # gain: over 20 frames the map's scale still carries most of the odometry's 4 % bias
    # (batch 10.3 mm against 11.2 and 10.3); before the per-level pixel sigmas, 30 and
    # 40 frames collapsed the map's scale (ATE 0.43 and 0.54 m).
    for name, b in base.items():
        assert r["ate_rmse_m"] < 0.9 * b["ate_rmse_m"], (name, r, b)
        assert r["ate_rmse_sim3_m"] < 0.5 * b["ate_rmse_sim3_m"], (name, r, b)
    # The 0.001 rad/s turn-rate bias is estimated (true = odometry + bias).
    assert r["odometry_turn_bias_rps"] == pytest.approx(-0.001, abs=3e-4)
