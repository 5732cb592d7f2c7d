import numpy as np
import pytest

from sgnav.errors import PlanError
from sgnav.geometry import planar_pose
from sgnav.plan.footprint import FootprintChecker, FootprintConfig, PoseStatus
from sgnav.plan.map_obstacles import (
    MapObstacleConfig,
    mark_map_obstacles,
    obstacle_points,
    supported,
)
from tests.plan_helpers import sim_camera

BLOCK_PX = 40
DEFAULT = MapObstacleConfig()
# Straight-ahead body poses (x_m, 0, 0): the head's front edge reaches x + 6 cm.
AHEAD_X_M = np.array([0.25, 0.40, 0.55])


def _fused(points_body: np.ndarray, n_obs: int = 3, T_world_body: np.ndarray | None = None,
           config: MapObstacleConfig = DEFAULT) -> np.ndarray:
    """An all-free mask with the map cue of points (N,3) given in the body frame, the
    body at ``T_world_body`` in the world."""
    camera, T_body_cam = sim_camera()
    T_wb = np.eye(4) if T_world_body is None else T_world_body
    P = points_body @ T_wb[:3, :3].T + T_wb[:3, 3]
    T_wc = T_wb @ T_body_cam
    sel = obstacle_points(P, np.full(len(P), n_obs), T_wc, config)
    free = np.ones((camera.height, camera.width), dtype=bool)
    return mark_map_obstacles(free, camera, T_wc, P[sel], BLOCK_PX, config.min_depth_m)


def _ahead_status(mask: np.ndarray, y_m: float = 0.0) -> np.ndarray:
    camera, T_body_cam = sim_camera()
    chk = FootprintChecker(camera, T_body_cam, FootprintConfig(margin_m=0.0))
    poses = np.column_stack([AHEAD_X_M, np.full(len(AHEAD_X_M), y_m), np.zeros(len(AHEAD_X_M))])
    return chk.check(poses, mask)


def test_a_point_above_the_floor_blocks_the_footprint_at_and_behind_its_foot():
    # A box face point 12 cm up, 0.4 m ahead: above the 4.5 cm high camera, so its own
    # ray never meets the floor; only its foot says where the box stands.
    mask = _fused(np.array([[0.40, 0.0, 0.12]]))
    status = _ahead_status(mask)
    assert status[0] == PoseStatus.FREE  # the head stops 9 cm short of the foot
    assert status[1] == PoseStatus.BLOCKED and status[2] == PoseStatus.BLOCKED
    # Only the point's column band is taken: a path 0.15 m to the side is not blocked.
    assert not np.any(_ahead_status(mask, y_m=0.15) == PoseStatus.BLOCKED)
    assert mask.mean() > 0.85


def test_floor_points_and_noisy_floor_heights_block_nothing():
    pts = np.array([[0.40, 0.0, 0.0], [0.35, 0.02, 0.03], [0.50, -0.03, -0.04]])
    mask = _fused(pts)
    assert mask.all()
    assert np.all(_ahead_status(mask) == PoseStatus.FREE)


def test_points_out_of_range_too_high_behind_or_seen_once_are_ignored():
    camera, T_body_cam = sim_camera()
    P = np.array([[1.5, 0.0, 0.12], [0.4, 0.0, 1.5], [-0.3, 0.0, 0.12], [0.4, 0.0, 0.12]])
    n_obs = np.array([3, 3, 3, 1])
    assert not obstacle_points(P, n_obs, T_body_cam, MapObstacleConfig()).any()
    assert obstacle_points(P, np.full(4, 3), T_body_cam, MapObstacleConfig())[3]


def test_the_cue_moves_with_the_estimated_pose():
    pts = np.array([[0.40, 0.0, 0.12], [0.30, 0.10, 0.2]])
    here = _fused(pts)
    there = _fused(pts, T_world_body=planar_pose(1.3, -0.4, 0.8))
    assert not here.all()
    assert np.array_equal(here, there)


def test_a_foot_below_the_image_blocks_its_whole_column_band():
    # 2.5 cm ahead of the camera: the foot is in the blind strip below the bottom edge,
    # the point itself above the camera and out of view.
    camera, _ = sim_camera()
    mask = _fused(np.array([[0.045, 0.0, 0.10]]))
    cols = ~mask.any(axis=0)
    centre = camera.width // 2
    assert 0 < cols.sum() <= 2 * BLOCK_PX and cols[centre - 20: centre + 20].any()
    assert not mask[:, cols].any()


def test_the_config_and_the_mask_are_checked():
    with pytest.raises(PlanError):
        MapObstacleConfig(min_height_m=0.2, max_height_m=0.1)
    camera, T_body_cam = sim_camera()
    with pytest.raises(PlanError):
        mark_map_obstacles(np.ones((10, 10), bool), camera, T_body_cam, np.zeros((0, 3)), 40)


def test_a_lone_point_is_no_obstacle_a_cluster_is():
    """Radius outlier removal: the corners of a box face (within 3 cm of each other)
    support each other; a point 26 cm from them (a mismatch) has no neighbour."""
    rng = np.random.default_rng(6)
    face = np.column_stack([np.full(6, 0.6), rng.uniform(-0.26, -0.24, 6),
                            rng.uniform(0.06, 0.08, 6)])
    lone = np.array([[0.54, 0.004, 0.051]])
    pts = np.vstack([face, lone])
    assert supported(pts, 0.03, 1).tolist() == [True] * 6 + [False]
    assert supported(pts, 0.03, 0).all()
    assert not supported(pts[[0, 6]], 0.03, 1).any()  # two far-apart points: neither
    assert supported(pts, 0.3, 1).all()  # a radius that reaches the face
    assert supported(np.zeros((0, 3)), 0.03, 1).shape == (0,)
    with pytest.raises(PlanError):
        MapObstacleConfig(min_neighbours=-1)
