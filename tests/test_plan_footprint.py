import numpy as np
import pytest

from sgnav.camera import CameraModel
from sgnav.plan.footprint import (
    BlindRule,
    FootprintChecker,
    FootprintConfig,
    FootprintShape,
    PoseStatus,
    PreviousFrame,
    floor_homography,
)
from sgnav.unicycle import se2_matrix
from tests.plan_helpers import flat_scene_mask, footprint_corners, overlaps_rect, sim_camera


def test_homography_matches_projection_and_back_projection():
    camera, T_body_cam = sim_camera()
    rng = np.random.default_rng(3)
    xy = np.column_stack([rng.uniform(0.07, 1.0, 200), rng.uniform(-0.1, 0.1, 200)])
    pinhole = CameraModel(camera.width, camera.height, camera.K, np.zeros(5))
    chk = FootprintChecker(pinhole, T_body_cam)
    uv, ok = chk.project_floor(xy)
    H = floor_homography(pinhole, T_body_cam)
    h = np.column_stack([xy, np.ones(len(xy))]) @ H.T
    assert ok.all()
    assert np.abs(uv - h[:, :2] / h[:, 2:]).max() < 1e-9
    dist = FootprintChecker(camera, T_body_cam)
    uvd, okd = dist.project_floor(xy)
    back, down = dist.pixels_to_floor(uvd[okd])
    assert down.all() and np.abs(back - xy[okd]).max() < 1e-6  # metres


def test_agrees_with_geometric_test_on_thousands_of_poses():
    camera, T_body_cam = sim_camera()
    cfg = FootprintConfig(shape=FootprintShape.RECTANGLE, front_m=0.03, rear_m=0.02)
    chk = FootprintChecker(camera, T_body_cam, cfg)
    rng = np.random.default_rng(4)
    agree = total = 0
    for _ in range(4):
        rects = []
        for _ in range(4):
            x0, y0 = rng.uniform(0.1, 0.5), rng.uniform(-0.25, 0.2)
            rects.append((x0, x0 + rng.uniform(0.02, 0.08), y0, y0 + rng.uniform(0.02, 0.08)))
        mask = flat_scene_mask(rects)
        poses = np.column_stack([rng.uniform(0.06, 0.7, 3000), rng.uniform(-0.3, 0.3, 3000),
                                 rng.uniform(-0.8, 0.8, 3000)])
        _, ok = chk.project_floor(chk.footprint_points(poses))
        uv, _ = chk.project_floor(chk.footprint_points(poses))
        with np.errstate(invalid="ignore"):
            in_view = ok.all(axis=1) & np.all(
                (uv[..., 0] >= 0) & (uv[..., 0] <= camera.width - 1)
                & (uv[..., 1] >= 0) & (uv[..., 1] <= camera.height - 1), axis=1)
        poses = poses[in_view]
        status = chk.check(poses, mask)
        truth = np.zeros(len(poses), dtype=bool)
        for r in rects:
            truth |= overlaps_rect(footprint_corners(poses, cfg), r)
        assert np.all(status != PoseStatus.UNKNOWN)
        agree += int(np.sum((status == PoseStatus.BLOCKED) == truth))
        total += len(poses)
        assert 0.1 < truth.mean() < 0.9  # both outcomes are well represented
    assert total > 3000
    assert agree / total >= 0.99, agree / total


def test_unknown_beyond_view_and_range():
    camera, T_body_cam = sim_camera()
    chk = FootprintChecker(camera, T_body_cam, FootprintConfig(max_range_m=2.0))
    free = np.ones((camera.height, camera.width), dtype=bool)
    poses = np.array([[0.3, 0.0, 0.0],     # in view
                      [2.5, 0.0, 0.0],     # beyond max range
                      [0.3, 0.6, 0.0],     # off the left edge of the image
                      [0.3, -0.5, 1.0]])   # off the right edge
    assert chk.check(poses, free).tolist() == [PoseStatus.FREE, PoseStatus.UNKNOWN,
                                               PoseStatus.UNKNOWN, PoseStatus.UNKNOWN]
    blocked = np.zeros_like(free)
    assert chk.check(poses, blocked).tolist()[:2] == [PoseStatus.BLOCKED, PoseStatus.UNKNOWN]
    # The current pose stands on its own footprint: free whatever the image shows.
    assert chk.check(np.zeros(3), blocked) == PoseStatus.FREE
    # Shapes broadcast: (2, 4, 3) poses give (2, 4) statuses.
    assert chk.check(np.stack([poses, poses]), free).shape == (2, 4)


@pytest.mark.parametrize("rule", [BlindRule.PREVIOUS_FRAME, BlindRule.BORDER])
def test_blind_strip_rule(rule):
    camera, T_body_cam = sim_camera()
    chk = FootprintChecker(camera, T_body_cam, FootprintConfig(
        shape=FootprintShape.RECTANGLE, front_m=0.03, rear_m=0.02, blind_rule=rule))
    assert 0.033 < chk.bottom_distance_m < 0.042  # 4.5 cm high, 20 + 29.7 deg down: ~3.8 cm
    pose = np.array([[0.02, 0.0, 0.0]])  # reaches 0.05 m: blind strip, past the head
    free = np.ones((camera.height, camera.width), dtype=bool)
    bottom_blocked = free.copy()
    bottom_blocked[-40:] = False
    assert chk.check(pose, free)[0] == PoseStatus.FREE
    assert chk.check(pose, bottom_blocked)[0] == PoseStatus.BLOCKED
    # The previous frame, 5 cm back, saw the strip: its verdict wins where it saw it.
    prev_free = PreviousFrame(free, se2_matrix(0.05, 0.0, 0.0))
    prev_blocked = PreviousFrame(~free, se2_matrix(0.05, 0.0, 0.0))
    expect = PoseStatus.FREE if rule is BlindRule.PREVIOUS_FRAME else PoseStatus.BLOCKED
    assert chk.check(pose, bottom_blocked, prev_free)[0] == expect
    expect = PoseStatus.BLOCKED if rule is BlindRule.PREVIOUS_FRAME else PoseStatus.FREE
    assert chk.check(pose, free, prev_blocked)[0] == expect


def test_an_earlier_frame_blocks_only_where_it_saw_an_obstacle():
    """``blocked_in_view`` judges poses against an earlier frame's mask: blocked where a
    footprint point it saw is not traversable, never for what it did not see (its blind
    strip, beyond its range) nor for its own floor."""
    camera, T_body_cam = sim_camera()
    cfg = FootprintConfig(shape=FootprintShape.RECTANGLE, front_m=0.03, rear_m=0.02)
    chk = FootprintChecker(camera, T_body_cam, cfg)
    rect = (0.20, 0.26, -0.03, 0.05)  # in the earlier frame's body frame
    then = flat_scene_mask([rect])
    rng = np.random.default_rng(5)
    poses = np.column_stack([rng.uniform(0.12, 0.4, 2000), rng.uniform(-0.12, 0.12, 2000),
                             rng.uniform(-0.6, 0.6, 2000)])
    truth = overlaps_rect(footprint_corners(poses, cfg), rect)
    assert 0.1 < truth.mean() < 0.9
    hit = chk.blocked_in_view(poses, then)
    assert np.mean(hit == truth) >= 0.99, np.mean(hit == truth)
    # All blocked then, but unseen by that frame: its blind strip, its own floor, and
    # beyond its range count free (the current frame's check judges those).
    blocked = np.zeros_like(then)
    unseen = np.array([[0.02, 0.0, 0.0], [0.0, 0.0, 0.0], [2.6, 0.0, 0.0]])
    assert not chk.blocked_in_view(unseen, blocked).any()
    assert chk.blocked_in_view(np.array([0.3, 0.0, 0.0]), blocked)
