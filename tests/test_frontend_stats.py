"""Front-end statistics (sgnav.localization.frontend_stats, tools/frontend_stats.py): each
figure on a hand-made case whose answer is known, and on a short simulated run against
an independent computation from the localizer's public queries."""

from __future__ import annotations

import json
from pathlib import Path

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import L, X

from sgnav.batch import run_batch
from sgnav.geometry import make_se3, rot_y
from sgnav.io.runlog import read_run
from sgnav.localization.frontend_stats import (
    MAD_TO_SIGMA,
    frame_stats,
    frontend_stats,
    map_stats,
    reprojection_residuals_px,
)
from sgnav.localization.localizer import FrameResult, Localizer, Observations
from sgnav.sim.run import run_scripted
from tests import sim_helpers
from tools.frontend_stats import TABLE_HEADER, main, table_row

K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
PX_TOL = 1e-9  # pixels: exact arithmetic up to rounding
CYCLES = 6


def _result(index: int, tracked: bool, inliers: int, matches: int, keypoints: int,
            guided: bool = True, keyframe: int | None = None) -> FrameResult:
    return FrameResult(index, 0.1 * index, tracked, keyframe, inliers, matches, 0.0, 0.0,
                       keypoints_uv=np.zeros((keypoints, 2)), guided=guided)


def test_frame_figures_count_only_the_trackers_tracked_frames():
    results = [
        _result(0, True, 0, 0, 100, guided=False, keyframe=0),  # the first keyframe
        _result(1, True, 40, 40, 200, guided=False, keyframe=1),  # an initializer's 1.0
        _result(2, True, 30, 60, 300),  # 0.5
        _result(3, False, 5, 50, 400),  # lost: its 0.1 is not a tracked frame's
        _result(4, True, 45, 50, 500, keyframe=2),  # 0.9
    ]
    s = frame_stats(results)
    assert s["frames"] == 5
    assert s["keypoints_per_frame"] == {"median": 300.0, "p5": 120.0, "p95": 480.0}
    assert s["inlier_ratio"]["frames"] == 2
    assert s["inlier_ratio"]["median"] == pytest.approx(0.7)
    assert s["inlier_ratio"]["p5"] == pytest.approx(0.52)
    assert s["frames_lost"] == {"count": 1, "fraction": 0.2, "guided_inliers": [5]}
    assert s["keyframes_fraction"] == pytest.approx(0.6)


def test_residuals_and_track_lengths_of_a_hand_made_map():
    # Camera 0 at the origin looking along z; camera 1 (frame 7) 1 m to the right,
    # turned 10 deg: each measurement is the true projection plus a known offset.
    T_world_cam = np.stack([np.eye(4), make_se3(rot_y(np.deg2rad(10.0)), [1.0, 0.0, 0.0])])
    frames = np.array([3, 7])
    ids = np.array([2, 5, 9])
    p_world = np.array([[0.0, 0.0, 5.0], [1.0, -0.5, 4.0], [-0.5, 0.3, 6.0]])
    obs_lm = np.array([2, 5, 2, 5, 9])
    obs_frame = np.array([3, 3, 7, 7, 7])
    offsets = np.array([[3.0, 4.0], [0.0, 0.0], [-1.0, 0.0], [0.0, 2.0], [6.0, -8.0]])
    uv_true = np.zeros((5, 2))
    for n, (lm, f) in enumerate(zip(obs_lm, obs_frame, strict=True)):
        T_cam_world = np.linalg.inv(T_world_cam[list(frames).index(f)])
        p_cam = T_cam_world[:3, :3] @ p_world[list(ids).index(lm)] + T_cam_world[:3, 3]
        uv_true[n] = (K @ p_cam)[:2] / p_cam[2]
    obs = Observations(obs_lm, obs_frame, uv_true - offsets)
    s = map_stats(K, frames, T_world_cam, ids, p_world, obs)
    # lengths 5, 0, 1, 2, 10
    assert s["reprojection"]["median_px"] == pytest.approx(2.0, abs=PX_TOL)
    assert s["reprojection"]["p95_px"] == pytest.approx(9.0, abs=PX_TOL)
    components = offsets.ravel()  # 3 4 0 0 -1 0 0 2 6 -8: median 0, |dev| median 1.5
    assert np.median(np.abs(components - np.median(components))) == 1.5
    assert s["reprojection"]["robust_sigma_px"] == pytest.approx(MAD_TO_SIGMA * 1.5)
    assert s["reprojection"]["observations"] == 5
    # landmark 2 twice, 5 twice, 9 once
    assert s["track_length"] == {"median": 2.0, "p95": 2.0, "mean": pytest.approx(5 / 3),
                                 "landmarks": 3}


def test_a_point_behind_the_camera_has_no_residual():
    T = np.eye(4)[None]
    res = reprojection_residuals_px(K, np.repeat(T, 2, 0), np.array([[0, 0, 2.0], [0, 0, -2.0]]),
                                    np.array([[320.0, 240.0], [320.0, 240.0]]))
    assert np.allclose(res[0], 0.0, atol=PX_TOL) and np.all(np.isnan(res[1]))


@pytest.fixture(scope="module")
def short_run(tmp_path_factory) -> Path:
    return sim_helpers.written_once(
        tmp_path_factory, f"paper_fstats_{CYCLES}",
        lambda out: run_scripted("paper", out, seed=2, cycles=CYCLES))


@pytest.fixture(scope="module")
def localized(short_run, tmp_path_factory) -> tuple[Localizer, dict, dict]:
    """The short run localized as `sgnav batch` does: its localizer, report, statistics."""
    kept: list[Localizer] = []
    report = run_batch(short_run, tmp_path_factory.mktemp("res"), inspect=kept.append)
    stats = frontend_stats(kept[-1], read_run(short_run).meta.camera.K)
    return kept[-1], report, stats


def _gtsam_residual_lengths(loc: Localizer, K: np.ndarray) -> np.ndarray:
    """|residual| (px) of every observation, by GTSAM's projection factor at the frames'
    camera poses."""
    _ts, T_world_cam = loc.trajectory_cam()
    pose_of = {r.index: T for r, T in zip(loc.frame_results(), T_world_cam, strict=True)}
    ids, p_world = loc.map()
    point_of = dict(zip(ids.tolist(), p_world, strict=True))
    cal = gtsam.Cal3_S2(K[0, 0], K[1, 1], 0.0, K[0, 2], K[1, 2])
    noise = gtsam.noiseModel.Isotropic.Sigma(2, 1.0)
    obs = loc.observations()
    out = []
    for lm, f, uv in zip(obs.landmark_ids, obs.frames, obs.uv_ideal_px, strict=True):
        factor = gtsam.GenericProjectionFactorCal3_S2(uv, noise, X(0), L(0), cal)
        values = gtsam.Values()
        values.insert(X(0), gtsam.Pose3(pose_of[int(f)]))
        values.insert(L(0), gtsam.Point3(point_of[int(lm)]))
        out.append(np.linalg.norm(factor.unwhitenedError(values)))
    return np.array(out)


def test_a_simulated_runs_figures_match_an_independent_computation(localized, short_run):
    loc, report, s = localized
    assert s["frames"] == report["frames"] == CYCLES + 3
    assert s["frames_lost"]["count"] == report["frames_lost"]
    assert s["keyframes_fraction"] == pytest.approx(report["keyframes"] / report["frames"])
    lengths = _gtsam_residual_lengths(loc, read_run(short_run).meta.camera.K)
    assert s["reprojection"]["observations"] == lengths.size > 500
    assert s["reprojection"]["median_px"] == pytest.approx(np.median(lengths), abs=1e-6)
    assert s["reprojection"]["p95_px"] == pytest.approx(np.percentile(lengths, 95), abs=1e-6)
    # the clean simulator's pixels: sub-pixel at the estimate (distorted pixels or a
    # keyframe's wrong pose would be pixels off)
    assert s["reprojection"]["robust_sigma_px"] < 1.0
    # every observation of the recent landmarks, as the back end counts them
    local_ids, _p, counts = loc.local_map()
    lms, per_lm = np.unique(loc.observations().landmark_ids, return_counts=True)
    assert per_lm[np.searchsorted(lms, local_ids)].tolist() == counts.tolist()
    assert s["track_length"]["landmarks"] == report["landmarks"]
    assert s["track_length"]["mean"] == pytest.approx(lengths.size / report["landmarks"])
    assert s["inlier_ratio"]["frames"] > 0 and 0.3 < s["inlier_ratio"]["median"] <= 1.0


def test_the_tool_prints_a_json_line_per_run_and_a_table(localized, tmp_path, capsys):
    _loc, _report, s = localized
    saved = tmp_path / "stats.jsonl"
    saved.write_text(json.dumps({"name": "short", **s}) + "\n")
    assert main([str(saved), str(saved)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [json.loads(line)["reprojection"] for line in lines] == [s["reprojection"]] * 2
    assert main([str(saved), "--table"]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[:2] == TABLE_HEADER.splitlines() and len(table) == 3
    row = table_row({"name": "short", **s})
    assert table[2] == row and row.startswith(f"| short | {CYCLES + 3} |")
    assert f"{s['reprojection']['median_px']:.2f} / " in row
