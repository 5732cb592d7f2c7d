"""``sgnav batch``: localization and mapping over a logged run (the adapter that reads
the log, runs the estimator and writes trajectory.tum, map.ply and report.json). Its
settings: ``sgnav.run_settings``.

The estimator runs online (iSAM2, frame by frame, exactly as on the robot); with
``Solver.BATCH`` the whole graph is then solved again by Levenberg-Marquardt.

A run is never lost to an error: when one stops it (in the frame loop or after it), the
trajectory of the frames processed so far, the map and a report with ``"status":
"failed"`` are written before the error goes on; a batch solve that fails with a
package error leaves the online estimate, which is written (the report's
``batch_solver`` says why it failed), and the run goes on.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from sgnav.errors import RunLogError, SgnavError
from sgnav.frontend.features import OrbExtractor
from sgnav.io.frame_inputs import frame_inputs
from sgnav.io.prefetch import FramesAhead
from sgnav.io.runlog import RunLog, read_run
from sgnav.io.trajectory_files import read_tum, write_tum
from sgnav.localization.config import LocalizerConfig
from sgnav.localization.inputs import FrameInput
from sgnav.localization.localizer import FrameResult, Localizer, OdometryCalibration
from sgnav.metrics import accuracy_report, median_p95
from sgnav.run_settings import BatchConfig, RunSource, Solver, run_settings
from sgnav.trajectory import Trajectory
from sgnav.viz.rerun_bridge import RerunBridge

log = logging.getLogger(__name__)


ProgressFn = Callable[[Iterable[Any], int], Iterable[Any]]
InspectFn = Callable[[Localizer], None]


def run_batch(run_dir: str | Path, out_dir: str | Path, config: BatchConfig | None = None,
              progress: ProgressFn | None = None, inspect: InspectFn | None = None
              ) -> dict[str, Any]:
    """Localize and map a run; write RESULT files; return the report (report.json).
    ``inspect`` is called with the localizer of each pass that ended, once its results
    are written (the last call's is the run's: a run localized again without the floor
    prior has two passes).

    BLAS runs single-threaded meanwhile, whatever the process set: the estimator's
    matrices are small and OpenBLAS's workers busy-wait (see ``sgnav/__init__.py``).
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _run_batch(run_dir, out_dir, config, progress, inspect)


@dataclass
class _Timings:
    """What the frame loop measured: per frame the wall time and the latency (ms), the
    back-end update times, and the unreadable and torn frames."""

    frame_ms: list[float] = field(default_factory=list)
    latency_ms: list[float] = field(default_factory=list)
    update_ms: list[float] = field(default_factory=list)
    unreadable: int = 0
    torn: int = 0
    at_frame: int | None = None  # the index of the frame in process (None: past the frames)


def _run_batch(run_dir: str | Path, out_dir: str | Path, config: BatchConfig | None,
               progress: ProgressFn | None, inspect: InspectFn | None) -> dict[str, Any]:
    config = config or BatchConfig()
    t_start = time.perf_counter()
    run = read_run(run_dir)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    source = RunSource.of(run)
    inputs = frame_inputs(run.events, source.gait)
    if not inputs:
        raise RunLogError("the run has no frames", run.run_dir / "events.jsonl")
    bridge = None
    if config.rerun_path is not None:
        bridge = RerunBridge.save(config.rerun_path)
    try:
        report = _localize(run, source, inputs, out, config, t_start, bridge, progress,
                           inspect)
        reason = (report["scale_sources"] or {}).get("disagreement")
        if reason is not None and config.floor_auto_off and report["floor_prior"]:
            # Two metric sources that disagree beyond their noise: one of them is wrong,
            # and the floor (its points chosen by the map itself) is the one that can be.
            log.warning("%s: localizing again without the floor prior", reason)
            first = {k: report.get(k) for k in _FIRST_PASS_FIELDS}
            report = _localize(run, source, inputs, out, replace(config, floor_prior=False),
                               t_start, bridge, progress, inspect)
            report["floor_switched_off"] = {"reason": reason, "first_pass": first}
            (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
        return report
    finally:
        if bridge is not None:
            bridge.close()


# What report.json keeps of a pass the floor was switched off after.
_FIRST_PASS_FIELDS = ("frames_tracked", "frames_lost", "scale_sources", "floor_evidence",
                      "ate_rmse_m", "ate_rmse_sim3_m", "scale_factor")


def _localize(run: RunLog, source: RunSource, inputs: list[FrameInput], out: Path,
              config: BatchConfig, t_start: float, bridge: Any,
              progress: ProgressFn | None, inspect: InspectFn | None) -> dict[str, Any]:
    """One pass of the estimator over the frames; writes and returns the results."""
    settings = run_settings(run.meta, source, config, run.run_dir / "meta.json")
    localizer = Localizer(run.meta.camera, run.meta.T_body_cam, settings.odometry_noise,
                          settings.localizer)
    extractor = OrbExtractor(run.meta.camera, settings.orb)
    timings = _Timings()
    odometry_used = settings.localizer.odometry.use_factors and any(
        inp.segments for inp in inputs)
    result = _Results(out, run, localizer, config, settings.localizer, odometry_used,
                      timings, t_start, bridge)
    try:
        _localize_frames(run, inputs, localizer, extractor, config, bridge, progress, timings)
        timings.at_frame = None
        batch_solver = None
        if config.solver is Solver.BATCH:
            batch_solver = _solve_batch(localizer)
        report = result.write(batch_solver)
    except Exception as err:
        # Whatever stopped the run (a bug too), what was processed is written.
        where = "after the frames" if timings.at_frame is None else f"at frame {timings.at_frame}"
        log.warning("the run stopped %s; writing the %d frames processed to %s", where,
                    localizer.stats().frames, out)
        result.write_failed(err, timings.at_frame)
        raise
    if inspect is not None:
        inspect(localizer)
    return report


def _solve_batch(localizer: Localizer) -> dict[str, Any]:
    """The batch solve's figures; when it fails with an SgnavError, ``{"status":
    "failed", "error": ...}``, the localizer keeping the online estimate."""
    try:
        return {"status": "ok", **localizer.optimize_batch()}
    except SgnavError as err:
        log.warning("the batch solve failed (%s); the online estimate is kept", err)
        return {"status": "failed", "error": str(err)}


def _message(err: BaseException) -> str:
    """``err`` as the report states it: a package error's message, else its type too."""
    return str(err) if isinstance(err, SgnavError) else f"{type(err).__name__}: {err}"


@dataclass
class _Results:
    """Writes a run's trajectory.tum, map.ply and report.json from the localizer."""

    out: Path
    run: RunLog
    localizer: Localizer
    config: BatchConfig
    loc_cfg: LocalizerConfig
    odometry_used: bool  # odometry factors on, and the run has odometry between frames
    timings: _Timings
    t_start: float
    bridge: Any

    def write(self, batch_solver: dict[str, Any] | None) -> dict[str, Any]:
        """The results of a run that ended: at the full estimate (the batch solve's, or
        the online one)."""
        report: dict[str, Any] = {"status": "ok"}
        report.update(self._write_outputs(refresh=True, notes=None))
        if batch_solver is not None:
            report["batch_solver"] = batch_solver
        return self._write_report(report)

    def write_failed(self, err: BaseException, frame: int | None) -> dict[str, Any]:
        """The results of a run stopped by ``err`` at ``frame`` (None: after the frames):
        the frames processed before it at the estimate as it stood. Never raises: a part
        that cannot be written is left out and ``write_errors`` says why."""
        report: dict[str, Any] = {"status": "failed", "error": _message(err),
                                  "failed_at_frame": frame}
        notes: list[str] = []
        try:
            report.update(self._write_outputs(refresh=False, notes=notes))
        except Exception as write_err:  # the error that stopped the run is the one raised
            notes.append(f"results: {_message(write_err)}")
        if notes:
            report["write_errors"] = notes
        try:
            return self._write_report(report)
        except OSError as write_err:
            log.error("report.json not written: %s", write_err)
            return report

    def _write_outputs(self, refresh: bool, notes: list[str] | None) -> dict[str, Any]:
        """Write trajectory.tum and map.ply (none without points); return the report's
        figures. ``notes`` given: a figure that cannot be had is None, its reason noted."""

        def attempt(what: str, fn: Callable[[], Any], default: Any) -> Any:
            if notes is None:
                return fn()
            try:
                return fn()
            except Exception as err:  # a failed run writes what it can
                notes.append(f"{what}: {_message(err)}")
                return default

        loc, out, timings, loc_cfg = self.localizer, self.out, self.timings, self.loc_cfg
        stats = loc.stats()
        ts, T_world_cam = attempt("trajectory", lambda: loc.trajectory_cam(refresh=refresh),
                                  (np.zeros(0), np.zeros((0, 4, 4))))
        est = Trajectory(ts, T_world_cam)
        write_tum(out / "trajectory.tum", est)
        ids, points = attempt("map", lambda: loc.map(refresh=refresh),
                              (np.zeros(0, np.int64), np.zeros((0, 3))))
        map_info = {"points": 0}
        if len(points):
            map_info = write_map(out / "map.ply", points)
        else:
            (out / "map.ply").unlink(missing_ok=True)  # not a map of an earlier run
        floor = attempt("floor_plane",
                        lambda: floor_check(points, est, self.run.meta.T_body_cam), None)
        calibration = attempt("odometry_calibration", loc.odometry_calibration,
                              OdometryCalibration(None, None))
        recoveries = loc.recoveries()
        init = stats.init_model
        report: dict[str, Any] = {
            "run": str(self.run.run_dir),
            "solver": self.config.solver.value,
            "odometry": self.config.odometry.value,
            "frames": stats.frames,
            "frames_written": len(est),
            "keyframes": stats.keyframes,
            "frames_tracked": stats.frames_tracked,
            "frames_lost": stats.frames_lost,
            "frames_rotation_only": stats.frames_rotation_only,
            "map_restarts": stats.map_restarts,
            "init_rotation_corrections": stats.init_rotation_corrections,
            "frames_unreadable": timings.unreadable,
            "frames_torn": timings.torn,
            "landmarks": int(len(ids)),
            "map_points_written": map_info["points"],
            "runtime_s": time.perf_counter() - self.t_start,
            "frame_ms": median_p95(timings.frame_ms),
            "frame_latency_ms": median_p95(timings.latency_ms),
            "update_ms": median_p95(timings.update_ms),
            "floor_plane": floor,
            "initialized": init is not None,
            "init": init,
            "odometry_used": self.odometry_used,
            "floor_prior": loc_cfg.floor.enabled,
            "floor_evidence": self.localizer.floor_evidence(),
            "scale_sources": attempt("scale_sources", loc.scale_sources, None),
            "odometry_calibration": (loc_cfg.odometry.calibrate_speed_scale
                                     or loc_cfg.odometry.calibrate_turn_bias),
            "odometry_speed_scale": calibration.speed_scale,
            "odometry_turn_bias_rps": calibration.turn_bias_rps,
            "solver_recoveries": {"count": len(recoveries),
                                  "recoveries": [r.to_dict() for r in recoveries]},
        }
        truth, truth_error = _read_truth(self.run)
        report.update(_accuracy(est, truth, truth_error))
        if self.bridge is not None:
            attempt("rerun", lambda: _log_results(self.bridge, est, truth, points), None)
        return report

    def _write_report(self, report: dict[str, Any]) -> dict[str, Any]:
        (self.out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
        return report


def _log_results(bridge: Any, est: Trajectory, truth: Trajectory | None,
                 points_world: np.ndarray) -> None:
    if truth is not None:
        bridge.log_trajectory("truth", truth.positions_xyz)
    bridge.log_trajectory("estimated", est.positions_xyz)
    bridge.log_map(points_world)


def _read_truth(run: RunLog) -> tuple[Trajectory | None, str | None]:
    """(the run's truth or None, why it could not be read or None)."""
    try:
        return _truth(run), None
    except SgnavError as err:
        return None, f"truth: {err}"


def _accuracy(est: Trajectory, truth: Trajectory | None, truth_error: str | None
              ) -> dict[str, Any]:
    """The accuracy fields against ``truth`` (none without a truth of 3 frames or more,
    but the reason it could not be read); never raises: what cannot be computed is
    None, ``accuracy_errors`` says why."""
    if truth_error is not None:
        return {"accuracy_errors": [truth_error]}
    if truth is None or len(truth) < 3:
        return {}
    acc = accuracy_report(est, truth)
    acc["ate_percent_of_path"] = _percent_of_path(acc["ate_rmse_m"], acc["path_length_m"])
    return acc


def _percent_of_path(ate_m: float | None, path_m: float | None) -> float | None:
    """``ate_m`` in percent of ``path_m``; None if either is None or the path is empty."""
    if ate_m is None or path_m is None or path_m <= 0.0:
        return None
    return 100.0 * ate_m / path_m


def _localize_frames(run: RunLog, inputs: list[FrameInput], localizer: Localizer,
                     extractor: OrbExtractor, config: BatchConfig, bridge: Any,
                     progress: ProgressFn | None, timings: _Timings) -> None:
    """Feed every frame to ``localizer``, its image decoded and its features extracted
    ahead (``config.prefetch``); log each to ``bridge`` (a RerunBridge, or None); measure
    into ``timings`` (up to the frame that raised, if one does)."""
    iterator: Iterable[Any] = inputs
    if progress is not None:
        iterator = progress(inputs, len(inputs))
    with FramesAhead(run, extractor, inputs, config.prefetch, config.prefetch_frames,
                     keep_images=bridge is not None) as ahead:
        for inp in iterator:
            timings.at_frame = inp.index
            t0 = time.perf_counter()
            frame = ahead.next(inp)
            if frame.error is not None:
                log.warning("%s; the frame counts as lost", frame.error)
                timings.unreadable += 1
            elif frame.features is not None and frame.features.torn_rows:
                timings.torn += 1
            t1 = time.perf_counter()
            res = localizer.process(inp, frame.features)
            t2 = time.perf_counter()
            timings.frame_ms.append((t2 - t0) * 1e3)
            timings.latency_ms.append(frame.extract_ms + (t2 - t1) * 1e3)
            if res.update_ms:
                timings.update_ms.append(res.update_ms)
            if bridge is not None:
                _log_frame(bridge, run, inp, frame, res, localizer)


def _log_frame(bridge: Any, run: RunLog, inp: FrameInput, frame: Any, res: FrameResult,
               localizer: Localizer) -> None:
    """The online estimate at this frame, as the robot would have seen it, to ``bridge``:
    the camera pose, the image as seen and the tracked keypoints (all if none)."""
    feats, image = frame.features, frame.image
    if image is not None and feats is not None:
        image = feats.as_seen(image)
    T_world_cam_now = localizer.T_world_body_at(-1) @ run.meta.T_body_cam
    tracked_uv = feats.uv[res.tracked_mask] if (
        feats is not None and res.tracked_mask is not None) else None
    bridge.log_camera(inp.index, inp.t, T_world_cam_now, run.meta.camera, image,
                      tracked_uv if tracked_uv is not None else (
                          feats.uv if feats is not None else None))


def _truth(run: RunLog) -> Trajectory | None:
    """The run's true camera trajectory: truth.tum, else its ``truth`` records, else None."""
    if (run.run_dir / "truth.tum").is_file():
        return read_tum(run.run_dir / "truth.tum")
    truth_events = run.of_kind("truth")
    if truth_events:
        return Trajectory(np.array([e.t for e in truth_events]),
                          np.array([e["T_world_cam"] for e in truth_events], dtype=float))
    return None


def write_map(path: Path, points_world: np.ndarray) -> dict[str, int]:
    """Write the map as PLY via Open3D after statistical outlier removal."""
    # Open3D is imported only when a map is written (slow to import, loads libusb).
    import open3d as o3d

    pcd = o3d.geometry.PointCloud()
    pts = np.asarray(points_world, dtype=float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    pcd.points = o3d.utility.Vector3dVector(pts)
    if len(pts) > 20:
        pcd, _ = pcd.remove_statistical_outlier(nb_neighbors=20, std_ratio=2.0)
    o3d.io.write_point_cloud(str(path), pcd, write_ascii=False)
    return {"points": len(pcd.points)}


def floor_check(points_world: np.ndarray, est: Trajectory, T_body_cam: np.ndarray
                ) -> dict[str, float] | None:
    """Fit the floor plane to the map (Open3D RANSAC) and compare the camera's height and
    tilt above it with ``T_body_cam``: a cheap self-check of the calibration."""
    # Open3D is imported only when a map is checked (slow to import, loads libusb).
    import open3d as o3d

    pts = np.asarray(points_world, dtype=float).reshape(-1, 3)
    cam_pos = est.positions_xyz
    if pts.shape[0] < 50 or cam_pos.shape[0] == 0:
        return None
    # Floor candidates: below the cameras.
    below = pts[pts[:, 2] < np.median(cam_pos[:, 2]) - 0.5 * T_body_cam[2, 3]]
    if below.shape[0] < 30:
        return None
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(below)
    o3d.utility.random.seed(0)
    plane, inliers = pcd.segment_plane(distance_threshold=0.005, ransac_n=3,
                                       num_iterations=500)
    n = np.asarray(plane[:3], dtype=float)
    d = float(plane[3])
    scale = np.linalg.norm(n)
    n, d = n / scale, d / scale
    if n[2] < 0:
        n, d = -n, -d
    heights = cam_pos @ n + d
    optical = est.poses_se3[:, :3, 2]
    tilt = np.degrees(np.arcsin(np.clip(-(optical @ n), -1, 1)))
    expected_tilt = float(np.degrees(np.arcsin(np.clip(-T_body_cam[2, 2], -1, 1))))
    return {
        "inliers": int(len(inliers)),
        "camera_height_m": float(np.median(heights)),
        "expected_camera_height_m": float(T_body_cam[2, 3]),
        "camera_tilt_deg": float(np.median(tilt)),
        "expected_camera_tilt_deg": expected_tilt,
    }
