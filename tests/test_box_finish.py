"""The hard world's obstacle finishes: dark boxes scale their light by their albedo,
glossy ones add a highlight of the run's light that moves with the viewpoint, walls
stay matte, and the draw is seeded."""

import math

import numpy as np
import pytest

from sgnav.io.gait_files import default_gait
from sgnav.sim.box_finish import (
    BoxFinishes,
    FinishModel,
    FinishShading,
    box_of_surface,
    draw_finishes,
    specular,
)
from sgnav.sim.hard_camera import WorldMode
from sgnav.sim.motion import TruthModel
from sgnav.sim.run import default_camera
from sgnav.sim.snake import SnakeSim
from sgnav.sim.world import FLOOR, Boxes
from tests import sim_helpers


def _boxes(n: int, walls: int = 0) -> Boxes:
    return Boxes(center_xy=np.zeros((n, 2)), yaw_rad=np.zeros(n),
                 half_xy=np.full((n, 2), 0.05), height_m=np.full(n, 0.1),
                 is_wall=np.arange(n) < walls)


def test_the_draw_is_seeded_walls_stay_matte_and_the_fractions_hold():
    boxes = _boxes(2000, walls=200)
    model = FinishModel()
    a, b = draw_finishes(model, boxes, 5), draw_finishes(model, boxes, 5)
    assert np.array_equal(a.albedo, b.albedo) and np.array_equal(a.glossy, b.glossy)
    assert not np.array_equal(a.albedo, draw_finishes(model, boxes, 6).albedo)
    wall = boxes.is_wall
    assert np.all(a.albedo[wall] == 1.0) and not np.any(a.glossy[wall])
    dark = a.albedo < 1.0
    assert not np.any(dark & a.glossy)  # a box is dark or glossy, not both
    assert np.mean(dark[~wall]) == pytest.approx(model.dark_fraction, abs=0.03)
    assert np.mean(a.glossy[~wall & ~dark]) == pytest.approx(model.glossy_fraction, abs=0.03)
    assert np.all((a.albedo[dark] >= model.dark_albedo_min)
                  & (a.albedo[dark] <= model.dark_albedo_max))
    with pytest.raises(ValueError):
        FinishModel(dark_albedo_min=0.0)


def test_the_highlight_peaks_in_the_mirror_direction_and_needs_light_and_view_in_front():
    n = np.array([[1.0, 0.0, 0.0]])
    el = math.radians(40.0)
    to_light = np.array([math.cos(el), 0.0, math.sin(el)])
    mirror = np.array([[math.cos(el), 0.0, -math.sin(el)]])  # the light's reflection
    assert specular(n, to_light, mirror, 12.0)[0] == pytest.approx(1.0)
    off = np.array([[math.cos(0.3), math.sin(0.3), 0.0]])
    half = off[0] + to_light
    expect = (half[0] / np.linalg.norm(half)) ** 12.0
    assert specular(n, to_light, off, 12.0)[0] == pytest.approx(expect, rel=1e-5)
    assert specular(n, -to_light, mirror, 12.0)[0] == 0.0  # lit from behind
    assert specular(n, to_light, -mirror, 12.0)[0] == 0.0  # seen from behind


def test_surfaces_map_to_their_boxes():
    world = sim_helpers.paper_world()
    box = box_of_surface(world.surfaces, world.boxes)
    assert box[FLOOR] == -1
    assert np.array_equal(np.bincount(box[1:]), np.full(len(world.boxes), 5))
    with pytest.raises(ValueError, match="layout"):
        box_of_surface(world.surfaces, _boxes(len(world.boxes) + 1))


def test_a_rendered_dark_box_is_its_albedo_as_bright_and_a_glossy_one_changes_with_the_view():
    camera, T_head_cam = default_camera()
    world = sim_helpers.paper_world()
    sim = SnakeSim(world, camera, T_head_cam, default_gait(), seed=2, truth=TruthModel(),
                   world_mode=WorldMode.HARD)
    sim.reset(0.0, 0.0, 0.0)
    assert sim.finish is not None and sim.lighting is not None
    n = len(world.boxes)
    box = box_of_surface(world.surfaces, world.boxes)
    # every box dark (albedo 0.3), then every box glossy, the light from ahead-above
    to_light = np.array([-0.6, 0.0, 0.8])
    dark = FinishShading(world.surfaces, world.boxes,
                         BoxFinishes(np.full(n, 0.3), np.zeros(n, bool)), to_light)
    glossy = FinishShading(world.surfaces, world.boxes,
                           BoxFinishes(np.ones(n), np.ones(n, bool)), to_light)
    T = sim.head.T_world_cam(np.eye(4), None)
    geom = sim.renderer.geometry(T)
    s, pts = geom.surface.reshape(-1), geom.points_world.reshape(-1, 3)
    on_box = (s >= 0) & (box[np.maximum(s, 0)] >= 0)
    assert on_box.sum() > 5000
    albedo, glare, figures = dark.apply(s, pts, geom.origin_world)
    assert glare is None and figures["glare_max"] == 0.0
    assert np.all(albedo[on_box] == np.float32(0.3)) and np.all(albedo[~on_box] == 1.0)
    assert figures["dark_fraction"] == pytest.approx(on_box.mean(), abs=1e-4)
    img = sim.renderer.shade(geom, T, albedo).astype(float).mean(axis=2).reshape(-1)
    img0 = sim.renderer.shade(geom, T).astype(float).mean(axis=2).reshape(-1)
    bright = on_box & (img0 > 100)
    assert np.median(img[bright] / img0[bright]) == pytest.approx(0.3, abs=0.02)
    assert np.array_equal(img[~on_box], img0[~on_box])
    _, glare, figures = glossy.apply(s, pts, geom.origin_world)
    assert glare is not None and np.all(glare[~on_box] == 0.0)
    assert figures["glare_max"] > 20.0 and figures["glare_fraction"] > 0.0
    # the same points seen from 10 cm to the side: their highlight moves
    _, glare2, _ = glossy.apply(s, pts, geom.origin_world + np.array([0.0, 0.1, 0.0]))
    assert glare2 is not None
    assert np.max(np.abs(glare2[on_box] - glare[on_box])) > 5.0
