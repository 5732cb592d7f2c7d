"""A geometric obstacle cue for the perception-space mask: the estimator's own map points
that stand above the floor block the image columns above their feet (pure numerics).

The ground model judges each block by its look alone and takes some box faces and the
lower band of walls for floor at close range. A landmark the back end has triangulated
clearly above the floor (world z > ``min_height_m``; the floor is the world's z = 0)
is on something solid, but its own pixel is no help: its ray, continued, meets the floor
beyond the obstacle. Its vertical foot (x, y, 0) is where the obstacle stands, so the
rule is: project the foot and the point into the current image; in the block columns
their pixels fall in, everything from the foot's pixel row up to the image's top is not
traversable (the boundary rule's reading of an obstacle: what lies beyond it is hidden).
A foot below the image's bottom edge (the obstacle is in the blind strip at the head)
marks the whole column band; a foot above the image's top, behind the camera or out
of range marks nothing.

Which points: with the foot in front of the camera, horizontally within ``max_range_m`` of it,
between ``min_height_m`` and ``max_height_m`` above the floor, observed in at least
``min_observations`` keyframes. Floor texture points carry depth noise that shows as
height: on `paper` (seed 0) and `field` (seed 200) runs, local-map points whose pixel is
free floor in the true mask lay below 3.8 cm (none above 4 cm, within 1 m of the
camera), so the default threshold is 5 cm; the obstacles of the scenarios are 10-50 cm
tall, and points on a face's lowest 5 cm share their foot with the points above them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sgnav.camera import CameraModel
from sgnav.errors import PlanError
from sgnav.geometry import se3_inverse
from sgnav.plan.footprint import _monotonic_radius

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class MapObstacleConfig:
    """enabled: fuse the cue into the mask. min_height_m, max_height_m: a point is an
    obstacle when its world z (m, floor z = 0) lies strictly between the two.
    max_range_m: horizontal distance (m) from the camera within which points count.
    min_observations: keyframes a point must have been observed in (>= 2: every
    triangulated point has two). min_depth_m: depth (m, camera z) a point's foot needs
    to count as in front of the camera. min_parallax_rad: the angle its observing
    cameras subtend at it (first to last keyframe) must reach this (1 deg): near the
    focus of expansion the forward-moving camera sees a point with almost no parallax,
    its depth, and so its height, is ill-determined, and floor points there came out
    over 5 cm high on `paper` (the caller applies it, see ``Smoother.observation_geometry``).
    min_baseline_m: the first and last observing cameras must be this far apart (m; the
    caller applies it, see ``Smoother.observation_geometry``): two keyframes of one standstill,
    4 mm apart, put far points 3-17 cm ahead with a parallax that passed at the misplaced
    point (hard field seed 65); a few mm of relative pose error is a small part of 1.5 cm.
    tracked_keyframes_only: only the keyframes of tracked frames count for the parallax
    and the baseline (the caller applies it): a lost frame's keyframe is posed by
    odometry alone, its roll and pitch off by the head's (3 deg on hard field seed 65),
    and box corners 0.6-1 m ahead that it triangulated came out 7-15 cm ahead of the head.
    min_neighbours: other obstacle points a point needs within ``neighbour_radius_m`` to
    count (the caller applies it last, see ``supported``): a solid thing shows several
    corners, a mismatched point stands alone (hard field seed 41: one point 26 cm from
    any box, 7 cm ahead, stopped the run)."""

    enabled: bool = True
    min_height_m: float = 0.05
    max_height_m: float = 1.0
    max_range_m: float = 1.0
    min_observations: int = 2
    min_depth_m: float = 0.02
    min_parallax_rad: float = 0.0175
    min_baseline_m: float = 0.015
    tracked_keyframes_only: bool = True
    min_neighbours: int = 1
    neighbour_radius_m: float = 0.03

    def __post_init__(self) -> None:
        if not 0.0 < self.min_height_m < self.max_height_m:
            raise PlanError("map obstacles need 0 < min_height_m < max_height_m")
        if self.max_range_m <= 0 or self.min_depth_m <= 0:
            raise PlanError("map obstacles need a positive max_range_m and min_depth_m")
        if self.min_parallax_rad < 0 or self.min_baseline_m < 0:
            raise PlanError("map obstacles need min_parallax_rad >= 0 and min_baseline_m >= 0")
        if self.min_neighbours < 0 or self.neighbour_radius_m <= 0:
            raise PlanError("map obstacles need min_neighbours >= 0 and a positive "
                            "neighbour_radius_m")


def obstacle_points(points_world: FloatArray, observations: NDArray[np.int64],
                    T_world_cam: FloatArray, config: MapObstacleConfig) -> BoolArray:
    """Which map points (N,3) (world frame, m; observed ``observations`` (N,) times) count
    as obstacles for a camera at ``T_world_cam`` (4,4): see the module docstring."""
    P = np.asarray(points_world, dtype=float).reshape(-1, 3)
    n_obs = np.asarray(observations).reshape(-1)
    if n_obs.shape[0] != P.shape[0]:
        raise PlanError("one observation count per map point is needed")
    T_wc = np.asarray(T_world_cam, dtype=float)
    feet = np.column_stack([P[:, :2], np.zeros(len(P))])
    z_cam = (feet - T_wc[:3, 3]) @ T_wc[:3, 2]  # the foot's depth along the optical axis
    rng = np.hypot(P[:, 0] - T_wc[0, 3], P[:, 1] - T_wc[1, 3])
    return ((P[:, 2] > config.min_height_m) & (P[:, 2] < config.max_height_m)
            & (rng <= config.max_range_m) & (z_cam > config.min_depth_m)
            & (n_obs >= config.min_observations))


def supported(points_world: FloatArray, radius_m: float, min_neighbours: int) -> BoolArray:
    """Which points (N,3) (m) have at least ``min_neighbours`` others within ``radius_m``
    (3-D distance): radius outlier removal."""
    P = np.asarray(points_world, dtype=float).reshape(-1, 3)
    if min_neighbours <= 0:
        return np.ones(len(P), dtype=bool)
    d2 = np.sum((P[:, None, :] - P[None, :, :]) ** 2, axis=-1)
    return np.sum(d2 <= radius_m * radius_m, axis=1) - 1 >= min_neighbours


def mark_map_obstacles(traversable: BoolArray, camera: CameraModel, T_world_cam: FloatArray,
                       points_world: FloatArray, block_px: int,
                       min_depth_m: float = 0.02) -> BoolArray:
    """The traversable mask (H,W) with the region above each obstacle point's foot
    cleared (a copy). ``points_world`` (N,3): the obstacle points (world frame, m; see
    ``obstacle_points``), ``T_world_cam`` (4,4): the current camera, ``camera``: its
    (distorted) model, ``block_px``: the segmentation's block side (px), which sets the
    column bands."""
    mask = np.array(traversable, dtype=bool)
    H, W = mask.shape
    if (H, W) != (camera.height, camera.width):
        raise PlanError(f"traversable mask is {W}x{H}, the camera "
                        f"{camera.width}x{camera.height}")
    if block_px < 1:
        raise PlanError(f"block_px must be positive, got {block_px}")
    P = np.asarray(points_world, dtype=float).reshape(-1, 3)
    if P.shape[0] == 0:
        return mask
    T_cam_world = se3_inverse(np.asarray(T_world_cam, dtype=float))
    feet = np.column_stack([P[:, :2], np.zeros(len(P))])

    def to_cam(X: FloatArray) -> FloatArray:
        return X @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]

    pc, fc = to_cam(P), to_cam(feet)
    # Beyond the distortion's monotonic range pixels fold back into the image.
    r_mono2 = _monotonic_radius(camera) ** 2

    def projectable(X: FloatArray) -> BoolArray:
        with np.errstate(invalid="ignore", divide="ignore"):
            r2 = np.sum((X[:, :2] / X[:, 2:]) ** 2, axis=1)
        return (X[:, 2] > min_depth_m) & (r2 < r_mono2)

    ok = projectable(fc)
    if not np.any(ok):
        return mask
    uv_f, _ = camera.project(fc[ok])
    # The point's own pixel widens the band where it is seen (a point right above the
    # camera may be out of view while its foot is still ahead).
    pt_ok = projectable(pc[ok])
    uv_p = uv_f.copy()
    if np.any(pt_ok):
        uv_p[pt_ok], _ = camera.project(pc[ok][pt_ok])
    foot_row = np.rint(uv_f[:, 1])
    keep = foot_row >= 0  # a foot above the image's top: nothing of it is seen
    if not np.any(keep):
        return mask
    u_lo = np.minimum(uv_p[keep, 0], uv_f[keep, 0])
    u_hi = np.maximum(uv_p[keep, 0], uv_f[keep, 0])
    n_cols = -(-W // block_px)
    c_lo = np.floor(np.clip(u_lo, 0, W - 1) / block_px).astype(np.int64)
    c_hi = np.floor(np.clip(u_hi, 0, W - 1) / block_px).astype(np.int64)
    inside = (u_hi >= -0.5) & (u_lo < W - 0.5)  # the column band meets the image
    rows = np.minimum(foot_row[keep], H - 1).astype(np.int64)
    # Per block column, the lowest foot row (largest v) of any point whose band covers it.
    lowest = np.full(n_cols, -1, dtype=np.int64)
    for lo, hi, r in zip(c_lo[inside], c_hi[inside], rows[inside], strict=True):
        np.maximum(lowest[lo:hi + 1], r, out=lowest[lo:hi + 1])
    for c in np.nonzero(lowest >= 0)[0]:
        mask[: lowest[c] + 1, c * block_px: min((c + 1) * block_px, W)] = False
    return mask
