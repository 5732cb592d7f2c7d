"""Perception fusion for the online loop: the traversable mask the planner follows (the
ground classifier and boundary rule, narrow near-field obstacles dropped, the
estimator's local-map obstacle points marked) and the stop rules' cues (the map's
obstacles alone, the classifier's tall obstacles alone) checked along the chosen path."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sgnav.localization.localizer import Localizer
from sgnav.navigate.config import NavigateConfig, NavSetup
from sgnav.plan.controller import planar_from_T, planar_in_frame, wrap_angle
from sgnav.plan.footprint import PoseStatus
from sgnav.plan.map_obstacles import mark_map_obstacles, obstacle_points, supported
from sgnav.plan.planner import PerceptionPlanner, StepResult
from sgnav.plan.segmentation import (
    blocks_to_mask,
    boundary_rule,
    drop_floor_lines,
    enclosed_runs,
    foot_band,
    min_obstacle_blocks_by_row,
    tall_obstacles_only,
)

FloatArray = NDArray[np.float64]
_SAME_VIEW_M, _SAME_VIEW_RAD = 0.005, 0.02  # closer viewpoints than this are one


def suppress_narrow_obstacles(block_ground: NDArray[np.bool_], min_width_blocks: int,
                              near_rows_from: int) -> NDArray[np.bool_]:
    """Block labels (R, C) with narrow non-ground runs in the near rows relabelled ground.

    In rows ``near_rows_from`` and below (the floor within ~0.4 m of the head camera) an
    obstacle the robot must respect (>= 10 cm wide) spans at least ``min_width_blocks``
    blocks, so a run of fewer non-ground blocks with ground on both sides is a floor
    mark or a misclassified block. Left as an obstacle it would block its whole column
    (the boundary rule) and stop the robot in front of a phantom. Runs touching the
    image's side are kept (an obstacle may be partly out of view).
    """
    g = np.array(block_ground, dtype=bool)
    for r in range(max(near_rows_from, 0), g.shape[0]):
        for start, stop in enclosed_runs(g[r]):
            if stop - start < min_width_blocks:
                g[r, start:stop] = True
    return g


class PerceptionFusion:
    """The traversable mask of each image and the stop rules' cues (see the module
    docstring). Keeps per planned frame how many map points it marked
    (``map_obstacle_points``) and how many free pixels that took away
    (``map_obstacle_pixels``)."""

    def __init__(self, planner: PerceptionPlanner, localizer: Localizer, setup: NavSetup,
                 config: NavigateConfig):
        self.planner, self.localizer = planner, localizer
        self.setup, self.config = setup, config
        self.map_obstacle_points: list[int] = []
        self.map_obstacle_pixels: list[int] = []
        self.map_cue: NDArray[np.bool_] | None = None  # the last frame's map cue alone
        self.tall_cue: NDArray[np.bool_] | None = None  # its tall obstacles alone
        # Tall cues of earlier viewpoints (cue, planar body pose x_m, y_m, yaw_rad),
        # oldest first, the last one the current frame's: one place seen from a
        # standstill keeps one entry.
        self._tall_seen: list[tuple[NDArray[np.bool_], FloatArray]] = []
        self._min_blocks_by_row: NDArray[np.int64] | None = None  # set by traversable

    def traversable(self, image: NDArray[np.uint8], T_world_body: FloatArray
                    ) -> NDArray[np.bool_]:
        """The image's traversable mask (H, W), seen from the estimated body pose
        ``T_world_body`` (4,4): the planner's classifier and boundary rule, with floor
        lines (``drop_floor_lines``: narrower than ``min_obstacle_width_m`` where they
        stand, floor beyond them) and narrow near-field non-ground runs
        (``suppress_narrow_obstacles``) dropped, then the map's
        obstacle points marked (``map_obstacles``). Keeps the cues of the stop rules:
        ``map_cue`` and ``tall_cue``, the same classification with only its tall
        obstacles (``tall_obstacles_only``)."""
        clf = self.planner.classifier
        assert clf is not None
        block_px = clf.features.block_px
        ground = clf.predict_blocks(image)
        if self.config.min_obstacle_width_m > 0:
            if self._min_blocks_by_row is None:
                self._min_blocks_by_row = min_obstacle_blocks_by_row(
                    self.setup.camera.K, np.asarray(self.setup.T_body_cam, dtype=float),
                    image.shape[0], block_px, self.config.min_obstacle_width_m)
            ground = drop_floor_lines(ground, self._min_blocks_by_row)
        if self.config.min_obstacle_blocks > 1:
            ground = suppress_narrow_obstacles(ground, self.config.min_obstacle_blocks,
                                               ground.shape[0] // 2)
        h, w = image.shape[:2]
        mask = blocks_to_mask(boundary_rule(ground), h, w, block_px)
        if self.config.stop_when_tall_blocked:
            tall = tall_obstacles_only(ground, self.config.tall_obstacle_rows)
            self.tall_cue = blocks_to_mask(boundary_rule(tall), h, w, block_px)
            self.remember_tall_cue(self.tall_cue, T_world_body)
        if self.config.map_obstacles.enabled:
            mask = self._mark_map_obstacles(mask, block_px, T_world_body)
        return mask

    def remember_tall_cue(self, cue: NDArray[np.bool_], T_world_body: FloatArray) -> None:
        """Keep ``cue`` (H, W), seen from ``T_world_body`` (4,4), as the newest tall cue,
        in place of the last one when the robot has not moved since (one viewpoint, one
        entry), with ``tall_memory_frames`` earlier viewpoints before it. Only the
        obstacles' feet are kept (``foot_band``): the floor the boundary rule hid behind
        an obstacle was not seen, and a later viewpoint beside the obstacle sees it free
        (hard seed 107 stopped for good beside a box)."""
        pose = planar_from_T(np.asarray(T_world_body, dtype=float))
        if self._tall_seen:
            last = self._tall_seen[-1][1]
            moved_m = float(np.hypot(*(pose[:2] - last[:2])))
            if moved_m < _SAME_VIEW_M and abs(wrap_angle(pose[2] - last[2])) < _SAME_VIEW_RAD:
                self._tall_seen.pop()
        self._tall_seen.append((foot_band(cue, self.config.tall_memory_band_px), pose))
        del self._tall_seen[: -(self.config.tall_memory_frames + 1)]

    def _mark_map_obstacles(self, mask: NDArray[np.bool_], block_px: int,
                            T_world_body: FloatArray) -> NDArray[np.bool_]:
        """``mask`` with the local map's obstacle points marked, seen from the estimated
        camera pose (the estimate's world is the body at frame 0 on the floor;
        ``T_world_start`` is planar, so heights are the same in both)."""
        cfg = self.config.map_obstacles
        ids, P_est, n_obs = self.localizer.local_map()
        T0 = np.asarray(self.setup.T_world_start, dtype=float)
        P = P_est @ T0[:3, :3].T + T0[:3, 3]
        T_wc = T_world_body @ self.setup.T_body_cam
        sel = obstacle_points(P, n_obs, T_wc, cfg)
        if (cfg.min_parallax_rad > 0 or cfg.min_baseline_m > 0) and np.any(sel):
            cand = np.nonzero(sel)[0]
            parallax, baseline = self.localizer.observation_geometry(
                [int(ids[i]) for i in cand], tracked_only=cfg.tracked_keyframes_only)
            sel[cand[(parallax < cfg.min_parallax_rad) | (baseline < cfg.min_baseline_m)]] = False
        if cfg.min_neighbours > 0 and np.any(sel):
            cand = np.nonzero(sel)[0]
            sel[cand[~supported(P[cand], cfg.neighbour_radius_m, cfg.min_neighbours)]] = False
        # The cue alone (it only clears pixels: marking ``mask`` is ``mask & cue``).
        self.map_cue = mark_map_obstacles(np.ones_like(mask, dtype=bool), self.setup.camera,
                                          T_wc, P[sel], block_px, cfg.min_depth_m)
        out = mask & self.map_cue
        self.map_obstacle_points.append(int(sel.sum()))
        self.map_obstacle_pixels.append(int(np.sum(mask & ~out)))
        return out

    def blocking_cues(self, step: StepResult, T_world_body: FloatArray) -> list[str]:
        """The stop rules that block the followed path within one cycle's travel (the
        robot cannot stop within a cycle): ``mask`` (the whole traversable mask,
        ``stop_when_blocked``), ``map`` (``stop_when_map_blocked``), ``tall``
        (``stop_when_tall_blocked``)."""
        cfg = self.config
        one_cycle_m = self.setup.gait.speed_mps * self.setup.gait.cycle_s
        cues = []
        if cfg.stop_when_blocked and self.free_ahead_m(step, T_world_body) < one_cycle_m:
            cues.append("mask")
        for name, on, cue, earlier in (
                ("map", cfg.stop_when_map_blocked, self.map_cue, []),
                ("tall", cfg.stop_when_tall_blocked, self.tall_cue, self._tall_seen[:-1])):
            if on and cue is not None and (self.free_ahead_m(step, T_world_body, cue,
                                                             earlier) < one_cycle_m):
                cues.append(name)
        return cues

    def free_ahead_m(self, step: StepResult, T_world_body: FloatArray,
                     mask: NDArray[np.bool_] | None = None,
                     earlier: list[tuple[NDArray[np.bool_], FloatArray]] | None = None
                     ) -> float:
        """Length (m) of the followed path from the robot's nearest waypoint on: the
        part of the chosen candidate that was seen free; with ``mask``, the whole chosen
        candidate up to its first pose that ``mask`` alone blocks (checked from the
        estimated body pose ``T_world_body``), or that one of the ``earlier`` masks
        (mask, planar body pose of its frame) saw blocked where it saw the floor."""
        plan = self.planner.plan
        if plan is None:
            return 0.0
        near = step.control.nearest_index
        if mask is None:
            w = plan.path.waypoints[near:]
        else:
            w = plan.candidates_world[plan.selection.chosen][near:]
            rel = planar_in_frame(planar_from_T(T_world_body), w)
            hit = self.planner.checker.check(rel, mask) == PoseStatus.BLOCKED
            for m_then, pose_then in earlier or []:
                # A block mislabelled ground from near (a wall's shadowed foot) is not
                # freed by the one frame that sees it so.
                hit |= self.planner.checker.blocked_in_view(planar_in_frame(pose_then, w),
                                                            m_then)
            blocked = np.nonzero(hit)[0]
            if blocked.size:
                w = w[: blocked[0]]
        xy = w[:, :2]
        return float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0
