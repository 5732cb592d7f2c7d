"""The hard world's light: shadows cast by boxes and the head, uneven light, the drawn
light stated in meta.json and the frame's figures in its truth record."""

import json
import math

import numpy as np
import pytest

from sgnav.geometry import planar_pose
from sgnav.io.gait_files import default_gait
from sgnav.sim.hard_camera import WorldMode
from sgnav.sim.hard_scene import (
    HardSceneModel,
    SceneLight,
    SceneLighting,
    draw_scene_light,
    head_caster,
    light_directions,
    pool_light,
    shadow_fraction,
)
from sgnav.sim.motion import TruthModel
from sgnav.sim.run import default_camera
from sgnav.sim.snake import SnakeSim
from sgnav.sim.world import Boxes
from tests import sim_helpers


def _box(x, y, half_x, half_y, height, yaw=0.0) -> Boxes:
    return Boxes(center_xy=np.array([[x, y]]), yaw_rad=np.array([yaw]),
                 half_xy=np.array([[half_x, half_y]]), height_m=np.array([height]),
                 is_wall=np.array([False]))


def _light(az_deg: float, el_deg: float) -> SceneLight:
    az, el = math.radians(az_deg), math.radians(el_deg)
    d = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    return SceneLight(d, np.zeros((0, 2)), np.zeros(0))


def test_a_box_shadows_the_floor_away_from_the_light_as_far_as_its_height_reaches():
    """A 20 cm box at the origin, a point light source (no penumbra) from +x at 45 deg:
    the shadow reaches 20 cm beyond the box's -x face and no further; the floor on the
    light's side and beside the shadow is lit. Turned by 90 deg about the box's centre,
    the same holds along y."""
    box = _box(0.0, 0.0, 0.05, 0.05, 0.2)
    d = light_directions(_light(0.0, 45.0), HardSceneModel(shadow_samples=1))
    pts = np.array([[-0.06, 0.0], [-0.24, 0.0], [-0.26, 0.0], [0.06, 0.0], [-0.1, 0.06],
                    [-0.1, 0.04]])
    assert shadow_fraction(pts, [box], d).tolist() == [1.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    d90 = light_directions(_light(90.0, 45.0), HardSceneModel(shadow_samples=1))
    turned = np.column_stack([pts[:, 1], pts[:, 0]])  # x and y swapped
    assert shadow_fraction(turned, [box], d90).tolist() == [1.0, 1.0, 0.0, 0.0, 0.0, 1.0]


def test_the_penumbra_is_a_partial_shadow_at_the_shadows_tip_only():
    """With the light's disc sampled, the tip of the shadow (where rays to some of the
    disc clear the box's top edge) is partly lit, deep inside it is dark."""
    box = _box(0.0, 0.0, 0.05, 0.05, 0.2)
    model = HardSceneModel(light_radius_rad=0.1, shadow_samples=9)
    d = light_directions(_light(0.0, 45.0), model)
    assert len(d) == 9 and np.allclose(np.linalg.norm(d, axis=1), 1.0)
    frac = shadow_fraction(np.array([[-0.1, 0.0], [-0.25, 0.0]]), [box], d)
    assert frac[0] == 1.0 and 0.0 < frac[1] < 1.0


def test_the_head_casts_a_shadow_ahead_when_the_light_is_behind_it():
    """Light from behind (-x) at 35 deg: the 5.5 cm tall head's shadow falls ahead of
    its nose, 5.5 / tan 35 = 7.9 cm beyond it; beside the head it is lit."""
    model = HardSceneModel(shadow_samples=1)
    head = head_caster(planar_pose(0.0, 0.0, 0.0), model)
    d = light_directions(_light(180.0, 35.0), model)
    nose = model.head_length_m - model.head_rear_m
    reach = model.head_height_m / math.tan(math.radians(35.0))
    pts = np.array([[nose + 0.5 * reach, 0.0], [nose + reach - 0.003, 0.0],
                    [nose + reach + 0.003, 0.0], [nose + 0.02, 0.05]])
    assert shadow_fraction(pts, [head], d).tolist() == [1.0, 1.0, 0.0, 0.0]


def test_pools_add_light_where_they_stand():
    model = HardSceneModel()
    light = SceneLight(np.array([0.0, 0.0, 1.0]), np.array([[1.0, 0.0]]), np.array([0.4]))
    lv = pool_light(np.array([[1.0, 0.0], [1.0 + model.pool_sigma_m, 0.0], [5.0, 0.0]]),
                    light, model)
    assert lv[0] == pytest.approx(model.base_light + 0.4, rel=1e-6)
    assert lv[1] == pytest.approx(model.base_light + 0.4 * math.exp(-0.5), rel=1e-6)
    assert lv[2] == pytest.approx(model.base_light, rel=1e-6)


def test_the_draw_is_seeded_and_within_its_ranges():
    model = HardSceneModel()
    a = draw_scene_light(model, 5, (-1.0, -1.0), (3.0, 1.0))
    b = draw_scene_light(model, 5, (-1.0, -1.0), (3.0, 1.0))
    c = draw_scene_light(model, 6, (-1.0, -1.0), (3.0, 1.0))
    assert a.to_meta() == b.to_meta() and a.to_meta() != c.to_meta()
    assert model.elevation_min_rad <= a.elevation_rad <= model.elevation_max_rad
    assert np.all((a.pools_xy >= [-1.0, -1.0]) & (a.pools_xy <= [3.0, 1.0]))
    with pytest.raises(ValueError):
        HardSceneModel(shadow_strength=1.5)


def test_rendered_shadow_darkens_exactly_the_shadowed_floor():
    """A hard-world frame of the paper world: the floor pixels the lighting puts in a
    full shadow are 1 - shadow_strength as bright as the same render with no caster in
    the way, the lit floor pixels as bright."""
    camera, T_head_cam = default_camera()
    world = sim_helpers.paper_world()
    sim = SnakeSim(world, camera, T_head_cam, default_gait(), seed=2, truth=TruthModel(),
                   world_mode=WorldMode.HARD)
    sim.reset(0.0, 0.0, 0.0)
    assert sim.lighting is not None
    light = sim.lighting.light
    # The light low and behind-left of the boxes, so that their shadows come towards us.
    sim.lighting = SceneLighting(world.boxes, SceneLight(
        _light(60.0, 55.0).direction, light.pools_xy, light.pools_gain), sim.lighting.model)
    T_world_body = planar_pose(0.0, 0.0, 0.0)
    T = sim.head.T_world_cam(T_world_body, None)
    geom = sim.renderer.geometry(T)
    pts, floor = geom.points_world.reshape(-1, 3), geom.ground_mask.reshape(-1)
    rendered_floor = floor.copy()
    f, figures = sim.lighting.factor(pts, floor, T_world_body, geom.origin_world)
    assert np.array_equal(floor, rendered_floor)  # the ground truth stays as rendered
    unshadowed = SceneLighting(_box(50.0, 50.0, 0.01, 0.01, 0.01), sim.lighting.light,
                               sim.lighting.model)
    unshadowed.directions = sim.lighting.directions
    f0, _ = unshadowed.factor(pts, floor, planar_pose(40.0, 40.0, 0.0), geom.origin_world)
    shade = np.where(floor, f / f0, 1.0)
    dark = floor & np.isclose(shade, 1.0 - sim.lighting.model.shadow_strength)
    lit = floor & np.isclose(shade, 1.0)
    assert dark.sum() > 2000 and lit.sum() > 2000
    assert 0.0 < figures["shadow_floor_fraction"] < 0.5
    img = sim.renderer.shade(geom, T, f).astype(float).mean(axis=2).reshape(-1)
    img0 = sim.renderer.shade(geom, T, f0).astype(float).mean(axis=2).reshape(-1)
    bright = dark & (img0 > 60)  # away from the 8-bit floor
    ratio = img[bright] / img0[bright]
    assert np.median(ratio) == pytest.approx(1.0 - sim.lighting.model.shadow_strength,
                                             abs=0.02)
    assert np.array_equal(img[lit], img0[lit])


def test_the_light_is_stated_in_meta_and_each_frame(tmp_path):
    run, = sim_helpers.paper_runs(tmp_path, (("hard", "hard", 3),), 1).values()
    meta = json.loads((run / "meta.json").read_text())
    scene = meta["hard_scene"]
    assert scene["shadow_strength"] == HardSceneModel().shadow_strength
    assert len(scene["light_dir"]) == 3 and len(scene["pools_gain"]) == HardSceneModel().pools
    truths = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]
    truths = [e for e in truths if e["kind"] == "truth"]
    assert truths and all(set(e["scene"]) == {"shadow_floor_fraction", "light_min",
                                              "light_max", "dark_fraction",
                                              "glare_fraction", "glare_max"} for e in truths)
    assert {"dark_boxes", "dark_albedo", "glossy_boxes", "finish"} <= set(scene)
