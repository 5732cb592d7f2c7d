"""What every dataset importer produces (a ``Sequence``) and the one writer that turns
it into a run log: frames linked or copied unchanged, odometry reduced onto the frames,
ground truth in the world frame of docs/conventions.md.

Frame change (the same for every source): the body is at the world origin at the first
frame, so the world is ``T_world_cam_0 = T_body_cam``, and every source pose (camera in
the source's own frame) becomes ``T_world_cam_i = T_body_cam @ inv(T_src_cam_0) @
T_src_cam_i``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from sgnav.camera import CameraModel
from sgnav.errors import DatasetError
from sgnav.geometry import R_BODY_CAMFORWARD, make_se3, rotation_from_quat_xyzw, se3_inverse
from sgnav.io.datasets.odometry_csv import onto_frames
from sgnav.io.runlog import RunLogWriter, RunMeta

log = logging.getLogger(__name__)
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FrameFile:
    """One image of a sequence: its time (s), its file, and where it is listed."""

    t_s: float
    path: Path
    listed_in: Path
    line: int | None = None


@dataclass(frozen=True, eq=False)
class Sequence:
    """A dataset sequence, read and checked: ``source`` name, the (distorted) camera,
    ``T_body_cam`` (4,4), the frames in time order, the source's camera poses at the
    frames (N,4,4) or None, settings for ``batch`` (meta.json ``localization``), and
    other meta.json entries."""

    source: str
    camera: CameraModel
    T_body_cam: FloatArray
    frames: list[FrameFile]
    T_src_cam: FloatArray | None = None
    localization: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ImportSummary:
    run_dir: str
    frames: int
    truth: bool
    odometry_records: int
    linked: int


def forward_camera(height_m: float) -> FloatArray:
    """``T_body_cam`` (4,4) of a camera looking straight ahead at ``height_m``."""
    return make_se3(R_BODY_CAMFORWARD, np.array([0.0, 0.0, float(height_m)]))


def gravity_aligned_body_cam(T_src_cam0: FloatArray, height_m: float,
                             up_src: FloatArray | None = None) -> FloatArray:
    """``T_body_cam`` (4,4) for a source whose frame has ``up_src`` (3,) as up (default
    +z): the body's z is up, its x the camera's optical axis projected on the horizontal,
    the camera ``height_m`` above the body origin; the camera keeps its real pitch and
    roll."""
    up = np.array([0.0, 0.0, 1.0]) if up_src is None else np.asarray(up_src, float)
    up = up / np.linalg.norm(up)
    z_cam = T_src_cam0[:3, 2]
    x = z_cam - (z_cam @ up) * up
    if np.linalg.norm(x) < 1e-6:
        raise DatasetError("the first camera looks straight up or down; pass a calibration "
                           "with T_body_cam")
    x /= np.linalg.norm(x)
    R_src_body = np.c_[x, np.cross(up, x), up]
    return make_se3(R_src_body.T @ T_src_cam0[:3, :3], np.array([0.0, 0.0, float(height_m)]))


def camera_height_from_truth(T_src_cam: FloatArray | None) -> float:
    """The first camera's height (m): its z in the source frame (a motion-capture floor
    at z = 0) where ground truth ``T_src_cam`` (N,4,4) gives one above 0, else 1 m."""
    if T_src_cam is not None and np.isfinite(T_src_cam[0, 2, 3]) and T_src_cam[0, 2, 3] > 0:
        return float(T_src_cam[0, 2, 3])
    return 1.0


def body_cam_from_truth(T_src_cam: FloatArray | None, height_m: float) -> FloatArray:
    """``T_body_cam`` (4,4): gravity-aligned under the first ground-truth camera of
    ``T_src_cam`` (N,4,4) where it is known, else a camera looking ahead; ``height_m``
    above the body origin."""
    if T_src_cam is not None and np.all(np.isfinite(T_src_cam[0])):
        return gravity_aligned_body_cam(T_src_cam[0], height_m)
    return forward_camera(height_m)


def world_truth(T_body_cam: FloatArray, T_src_cam: FloatArray) -> FloatArray:
    """The documented frame change: (N,4,4) ``T_world_cam``."""
    T_world_src = np.asarray(T_body_cam, float) @ se3_inverse(T_src_cam[0])
    return np.einsum("ij,njk->nik", T_world_src, T_src_cam)


def check_increasing(times: FloatArray, path: Path, lines: list[int] | None = None) -> None:
    """DatasetError naming the file and line where a time does not increase."""
    for i in range(1, len(times)):
        if not times[i] > times[i - 1]:
            line = lines[i] if lines is not None else i + 1
            raise DatasetError(f"time {times[i]} goes backwards (previous {times[i - 1]})",
                               path, line)


def read_index(path: Path, columns: int) -> list[tuple[int, list[str]]]:
    """Non-comment lines (line number, fields) with at least ``columns`` fields."""
    if not path.is_file():
        raise DatasetError(f"{path.name} not found", path)
    out = []
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        fields = s.replace(",", " ").split()
        if len(fields) < columns:
            raise DatasetError(f"expected {columns} columns, got {len(fields)}", path, lineno)
        out.append((lineno, fields))
    return out


def parse_floats(fields: list[str], path: Path, line: int) -> list[float]:
    """``fields`` as numbers; a DatasetError naming ``path`` and ``line`` otherwise."""
    try:
        return [float(f) for f in fields]
    except ValueError:
        raise DatasetError(f"expected numbers, got {' '.join(fields)!r}", path, line) from None


def read_timed_poses(path: Path, seconds_per_unit: float = 1.0,
                     w_first: bool = False) -> tuple[FloatArray, FloatArray]:
    """(t s (N,), poses (N,4,4)) of a text index whose lines start with ``t x y z`` and a
    unit quaternion (``qx qy qz qw``; with ``w_first``, ``qw qx qy qz``), times (in
    ``seconds_per_unit``) increasing; a DatasetError naming the file and line otherwise."""
    rows = read_index(path, 8)
    t, poses = [], []
    for lineno, fields in rows:
        v = parse_floats(fields[:8], path, lineno)
        t.append(v[0] * seconds_per_unit)
        q = np.array(v[4:8])
        n = np.linalg.norm(q)
        if not 0.5 < n < 1.5:
            raise DatasetError("quaternion is not unit length", path, lineno)
        q_xyzw = np.roll(q / n, -1) if w_first else q / n
        poses.append(make_se3(rotation_from_quat_xyzw(q_xyzw), np.array(v[1:4])))
    ta = np.array(t)
    check_increasing(ta, path, [r[0] for r in rows])
    return ta, np.array(poses).reshape(-1, 4, 4)


def _check_image(frame: FrameFile, camera: CameraModel) -> None:
    if not frame.path.is_file():
        raise DatasetError(f"image {frame.path} not found", frame.listed_in, frame.line)
    if frame.path.suffix.lower() != ".png":
        raise DatasetError(f"image {frame.path} is not a PNG", frame.listed_in, frame.line)
    image = cv2.imread(str(frame.path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DatasetError(f"image {frame.path} does not decode", frame.listed_in, frame.line)
    if image.shape[:2] != (camera.height, camera.width):
        raise DatasetError(f"image {frame.path} is {image.shape[1]}x{image.shape[0]}, the "
                           f"camera {camera.width}x{camera.height}", frame.listed_in,
                           frame.line)


def image_size(path: Path, listed_in: Path, line: int | None = None) -> tuple[int, int]:
    """(width, height) of an image file, or a DatasetError naming it."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED) if path.is_file() else None
    if image is None:
        raise DatasetError(f"image {path} not found or does not decode", listed_in, line)
    return int(image.shape[1]), int(image.shape[0])


def import_sequence(seq: Sequence, out: str | Path, *, odometry: FloatArray | None = None,
                    odometry_path: Path | None = None, link: bool = True,
                    overwrite: bool = False, check_images: bool = True,
                    on_frame: Callable[[int, int], None] | None = None) -> ImportSummary:
    """Write ``seq`` as a run log at ``out``: one ``frame`` per image (linked or copied,
    each checked to decode), an ``odometry`` record per frame interval from ``odometry``
    rows (M,3) of (t, v, omega), ``truth`` records and truth.tum from the source poses.
    ``check_images=False``: the caller has decoded and checked every image already.

    Memory stays constant in the sequence length (one image at a time).
    """
    if not seq.frames:
        raise DatasetError("the sequence has no frames")
    times = np.array([f.t_s for f in seq.frames])
    truth = None
    if seq.T_src_cam is not None:
        if len(seq.T_src_cam) != len(seq.frames):
            raise DatasetError(f"{len(seq.T_src_cam)} poses for {len(seq.frames)} frames")
        if not np.all(np.isfinite(seq.T_src_cam[0])):
            raise DatasetError("the ground truth does not cover the first frame",
                               seq.frames[0].listed_in, seq.frames[0].line)
        truth = world_truth(seq.T_body_cam, seq.T_src_cam)
    per_frame = None
    if odometry is not None:
        if odometry[-1, 0] < times[0] or odometry[0, 0] > times[-1]:
            raise DatasetError(f"odometry covers {odometry[0, 0]:.3f}-{odometry[-1, 0]:.3f} s, "
                               f"the frames {times[0]:.3f}-{times[-1]:.3f} s", odometry_path)
        per_frame = onto_frames(odometry, times)
    extra: dict[str, Any] = dict(seq.extra)
    if seq.localization:
        extra["localization"] = seq.localization
    if odometry is not None:
        extra["odometry_file"] = str(odometry_path) if odometry_path else "given"
    meta = RunMeta(camera=seq.camera, T_body_cam=seq.T_body_cam, source=seq.source,
                   extra=extra)
    linked = 0
    n = len(seq.frames)
    with RunLogWriter(out, meta, overwrite=overwrite) as writer:
        for i, frame in enumerate(seq.frames):
            if check_images:
                _check_image(frame, seq.camera)
            if per_frame is not None and i < n - 1:
                writer.append("odometry", frame.t_s, v=float(per_frame[i, 0]),
                              omega=float(per_frame[i, 1]))
            index = writer.add_frame_file(frame.t_s, frame.path, i, link=link)
            dst = Path(out) / "frames" / f"{index:06d}.png"
            linked += int(link and _same_file(frame.path, dst))
            if truth is not None and np.all(np.isfinite(truth[i])):
                writer.write_truth(frame.t_s, truth[i], frame=index)
                writer.flush()
            if on_frame is not None:
                on_frame(i + 1, n)
    return ImportSummary(str(out), n, truth is not None,
                         0 if per_frame is None else n - 1, linked)


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.stat().st_ino == b.stat().st_ino and a.stat().st_dev == b.stat().st_dev
    except OSError:
        return False


class Terrain:
    """How the ground under the sequence is modelled by ``batch`` (meta.json
    ``localization``): ``flat`` a floor plane (the simulator, indoor robots: tight planar
    priors, world-frame floor prior); ``road`` a surface that climbs and banks (KITTI:
    no planar prior, a floor prior relative to the keyframe that sees the point, loose
    out-of-plane odometry); ``free`` a camera carried in 6 DoF (TUM, EuRoC: no planar or
    floor prior, out-of-plane odometry nearly free)."""

    FLAT = "flat"
    ROAD = "road"
    FREE = "free"
    ALL = (FLAT, ROAD, FREE)


# The back end's pixel sigma for imported sequences, tighter than the robot's
# (sgnav.backend.config.BackendConfig.pixel_sigma_px): without a known head manoeuvre
# and planar priors the map's metric scale comes from the floor points' rays (or the
# odometry alone), that is from the projections, and a looser sigma lets a biased
# odometry take over the scale (`python tools/eval_batch.py --checks kitti` runs the
# KITTI-size road run that shows it).
IMPORT_PIXEL_SIGMA_PX = 1.0
# The farthest a new landmark may be triangulated, in camera heights (120 m on KITTI).
IMPORT_MAX_DEPTH_H = 75.0
# The two-view initialization's least median parallax on imported sequences (rad).
IMPORT_TWO_VIEW_PARALLAX_RAD = 0.008
# The pose-refinement inliers a frame of an imported sequence needs to count as tracked.
IMPORT_MIN_INLIERS = 15


# The odometry noise stated for external odometry unless the user states it: fractional
# speed noise and turn-rate noise (rad/s), plus 5 % of the rate.
ODOMETRY_SPEED_FRAC_STD = 0.03
ODOMETRY_YAW_RATE_STD_RPS = 0.005


def stated_odometry_noise(speed_frac_std: float | None = None,
                          yaw_rate_std_rps: float | None = None) -> dict[str, float]:
    """meta.json ``localization.odometry_noise`` entries (OdometryNoise fields) for an
    external odometry: ``speed_frac_std`` (fraction of the speed) and
    ``yaw_rate_std_rps`` (rad/s), the defaults where None."""
    return {"speed_std_mps": 0.0,
            "speed_frac_std": ODOMETRY_SPEED_FRAC_STD if speed_frac_std is None
            else float(speed_frac_std),
            "yaw_rate_std_rps": ODOMETRY_YAW_RATE_STD_RPS if yaw_rate_std_rps is None
            else float(yaw_rate_std_rps),
            "yaw_rate_frac_std": 0.05}


def localization_settings(terrain: str, camera_height_m: float) -> dict[str, Any]:
    """meta.json ``localization`` for a terrain, lengths scaled by the camera height
    (so a snake-sized copy of a road gets the same settings in body heights)."""
    if terrain not in Terrain.ALL:
        raise DatasetError(f"unknown terrain {terrain!r} (known: {', '.join(Terrain.ALL)})")
    h = float(camera_height_m)
    settings = _terrain_settings(terrain, h)
    # A dataset's camera sees hundreds of corners a frame: fewer than 15 pose inliers
    # there is a bad fit, not a hard frame (10 took KITTI 01's Sim(3) from 0.11 to 0.14 m).
    settings["localizer"]["min_inliers"] = IMPORT_MIN_INLIERS
    settings["localizer"]["backend"] = {"pixel_sigma_px": IMPORT_PIXEL_SIGMA_PX,
                                        "max_depth_m": IMPORT_MAX_DEPTH_H * 1.2 * h}
    # Far points (facades, trees) stay in view for many frames and hold the rotation: the
    # simulator's 30 m depth limit would drop most of a street's.
    settings["localizer"]["mapping"] = {"triangulation": {"max_depth_m": IMPORT_MAX_DEPTH_H * h}}
    # Driving forward a metre a frame, most of a street's points move under 1 deg between
    # the first two frames: with half that the map starts at the second frame, not the
    # fifth (the essential-matrix and homography checks still decide).
    settings["localizer"]["two_view"] = {"min_parallax_rad": IMPORT_TWO_VIEW_PARALLAX_RAD}
    # A dataset's digital camera does not tear as the robot's analog link does: no search
    # for a torn band (1.7 ms a frame, and a rare false one at a strong horizontal edge).
    # Real images: corners on every pyramid level and in every cell, not only on the
    # strongest texture (trees, facades), so that the road ahead is mapped too.
    settings["orb"] = {"repair_tearing": False, "detector": "per_level"}
    return settings


def _terrain_settings(terrain: str, h: float) -> dict[str, Any]:
    if terrain == Terrain.FLAT:
        # No floor_max_distance_m: without a known head manoeuvre the floor is the run's
        # only metric scale besides the odometry, and every floor point counts (the
        # simulator's 0.3 m, 6.7 camera heights, took the sequences of
        # tests/test_import_datasets.py from 5.1 to 6.4 mm (KITTI layout) and 1.2 to 3.4
        # mm (TUM)).
        return {"note": "flat floor: planar priors and the world-frame floor prior",
                "localizer": {"floor_frame": "world", "floor_band_m": 0.09 * h,
                              "floor_sigma_m": 0.067 * h, "floor_max_distance_m": None,
                              # wheels and hands do not slip as a gait does
                              "prior": {"slip_frac": 0.0}}}
    if terrain == Terrain.ROAD:
        # A street climbs up to ~1 m per 100 m and banks by a degree or two: per
        # constraint (one frame, ~1 m on KITTI) z is free to ~2 % of the camera height
        # per metre travelled, roll and pitch to ~1 degree.
        return {"note": "road: no planar prior; floor prior in the keyframe's body frame; "
                        "loose out-of-plane odometry",
                "localizer": {"planar_sigma_z_m": None, "floor_frame": "keyframe",
                              "floor_band_m": 0.1 * h, "floor_sigma_m": 0.03 * h,
                              "floor_max_distance_m": 12.0 * h,
                              "floor_angle_sigma_rad": 0.005,
                              # each keyframe's fitted road is off by a few percent
                              # (camber, kerbs, the load on the springs), all its
                              # points together: they weigh as one plane, so the floor
                              # sets the odometry's one speed scale (nearly constant
                              # along the run) rather than the map's scale frame by frame
                              "floor": {"fit_plane": True, "plane_sigma_frac": 0.03},
                              "calibrate_speed_scale": True,
                              "scale_walk_sigma": 0.002,
                              # the batch solve's search for landmarks seen again: far
                              # ones (hillsides, foliage, a guard rail) came back as
                              # look-alikes and bent KITTI 01 (Sim(3) 0.11 -> 0.19 m)
                              "reassociation": {"max_distance_m": 12.0 * h},
                              "prior": {"max_out_of_plane_m": 0.1 * h,
                                        "max_out_of_plane_rad": 0.05,
                                        "gate_floor_xy_m": 0.05 * h, "slip_frac": 0.0}},
                # the odometry's non-slipping point (a rear axle) lies up to a metre or
                # so from the camera: on KITTI 01's on-ramp 0.55 m, 2.5 cm sideways a
                # frame at 2.6 deg a frame, which a no-slip factor forced into the yaw
                "odometry_noise": {"sigma_z_m": 0.02 * h, "sigma_roll_pitch_rad": 0.015,
                                   "lateral_slip_m_per_rad": 0.6 * h}}
    return {"note": "free 6-DoF camera: no planar or floor prior",
            "localizer": {"planar_sigma_z_m": None, "floor_prior": False,
                          "prior": {"max_out_of_plane_m": 10.0 * h,
                                    "max_out_of_plane_rad": 0.5,
                                    "gate_floor_xy_m": 0.1 * h, "slip_frac": 0.0}},
            "odometry_noise": {"sigma_z_m": 0.2 * h, "sigma_roll_pitch_rad": 0.2}}


def interpolate_poses(t_src: FloatArray, T_src: FloatArray, t_query: FloatArray,
                      max_gap_s: float) -> FloatArray:
    """Poses (M,4,4) at ``t_query`` (M,) from timed poses (N,) and (N,4,4): linear in
    position, slerp in rotation, between the two bracketing samples; NaN where the
    query lies outside the samples or the bracket is longer than ``max_gap_s``. A query
    within 1 us of a sample takes that sample unchanged."""
    # scipy is imported only when converting rotations (slow to import).
    from scipy.spatial.transform import Rotation

    out = np.full((len(t_query), 4, 4), np.nan)
    j = np.searchsorted(t_src, t_query, side="right")
    rots = Rotation.from_matrix(T_src[:, :3, :3])
    for m, (t, k) in enumerate(zip(t_query, j, strict=True)):
        if k > 0 and abs(t - t_src[k - 1]) <= 1e-6:  # a sample at the query: exact
            out[m] = T_src[k - 1]
            continue
        if k == 0 or (k == len(t_src) and t > t_src[-1]):
            continue
        a = k - 1
        b = min(k, len(t_src) - 1)
        if t_src[b] - t_src[a] > max_gap_s:
            continue
        w = 0.0 if b == a else (t - t_src[a]) / (t_src[b] - t_src[a])
        r = rots[a] * Rotation.from_rotvec(w * (rots[a].inv() * rots[b]).as_rotvec())
        T = np.eye(4)
        T[:3, :3] = r.as_matrix()
        T[:3, 3] = (1 - w) * T_src[a, :3, 3] + w * T_src[b, :3, 3]
        out[m] = T
    return out
