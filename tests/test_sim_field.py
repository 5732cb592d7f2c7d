"""Random fields' density: normal is the field as before, dense keeps its narrow passage
(checked against the drawn path with the collision check's own geometry), is seeded,
and reaches the run; the CLI rejects what it cannot do in one line (the dense field's
meta.json: test_hard_world.test_navigate_sim_takes_the_world)."""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np
import pytest

from sgnav.io.gait_files import default_gait
from sgnav.plan.footprint import FootprintConfig
from sgnav.sim.collision import Footprint, collision, signed_distance, swept_points
from sgnav.sim.field import at_density, nominal_path, realize, realize_field, sim_footprint
from sgnav.sim.scenario import FieldDensity, load_scenario
from sgnav.sim.world import boxes_from_specs

GAIT = default_gait()
FIELD = load_scenario("field")
# sha256 (first 16 hex digits) of json.dumps of the drawn boxes' and script segments'
# dataclasses.astuple, as the code before the density setting drew them (560b3d5).
NORMAL_DIGESTS = {0: "8954613a2ff8d1fa", 1: "f2eab31a9204a3f6", 2: "cc1fb872daec6030"}


def _digest(sc) -> str:
    text = json.dumps([dataclasses.astuple(b) for b in sc.boxes]
                      + [dataclasses.astuple(s) for s in sc.script])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@pytest.fixture(scope="module")
def dense():
    """Seeds 0 and 1 drawn dense: {seed: (scenario, FieldDraw)}."""
    return {seed: realize_field(FIELD, GAIT, seed, FieldDensity.DENSE) for seed in (0, 1)}


@pytest.mark.parametrize("seed", sorted(NORMAL_DIGESTS))
def test_normal_is_the_field_as_before(seed):
    sc, draw = realize_field(FIELD, GAIT, seed, FieldDensity.NORMAL)
    assert _digest(sc) == NORMAL_DIGESTS[seed]
    assert sc == realize(FIELD, GAIT, seed)
    assert at_density(FIELD.random_field, FieldDensity.NORMAL, sim_footprint()) is \
        FIELD.random_field
    assert (draw.clearance_m, draw.boxes_requested, draw.boxes_placed) == (0.15, 18, 18)
    assert draw.nearest_box_m >= 0.15


def test_dense_clearance_is_a_tenth_wider_than_the_swept_head():
    head = sim_footprint()
    # The planner's footprint and the simulator's head are one outline.
    assert head.head_width_m == FootprintConfig().width_m == 0.051
    swept_width_m = head.head_width_m + 2 * head.sway_m
    assert swept_width_m == pytest.approx(0.063)
    spec = at_density(FIELD.random_field, FieldDensity.DENSE, head)
    assert 2 * spec.clearance_m == pytest.approx(1.1 * swept_width_m, abs=1e-12)
    assert spec.boxes == 3 * FIELD.random_field.boxes
    # A head without sway gets a passage 10 % wider than its bare width.
    bare = at_density(FIELD.random_field, FieldDensity.DENSE, Footprint())
    assert 2 * bare.clearance_m == pytest.approx(1.1 * 0.051, abs=1e-12)


@pytest.mark.parametrize("seed", [0, 1])
def test_dense_boxes_keep_the_passage(dense, seed):
    sc, draw = dense[seed]
    head = sim_footprint()
    drawn = sc.boxes[len(FIELD.boxes):]
    assert draw.boxes_placed == len(drawn) >= 1.5 * FIELD.random_field.boxes
    boxes = boxes_from_specs(drawn, ())
    path = nominal_path(sc, GAIT, sc.kappa_schedule(GAIT))
    assert path[-1, 0] >= FIELD.random_field.exit_x_m
    spine = swept_points(path, head)
    assert signed_distance(spine, boxes).min() >= draw.clearance_m - 1e-12
    # Followed exactly, the passage clears the swept head by a twentieth of its width.
    collided, clear_m = collision(boxes, path, head)
    assert not collided and clear_m >= 0.05 * 2 * head.half_width_m - 1e-12
    # The passage is narrow where it counts: a box stands within 1.5 clearances of it.
    assert draw.nearest_box_m == pytest.approx(signed_distance(spine, boxes).min())
    assert draw.nearest_box_m < 1.5 * draw.clearance_m < 0.15


def test_dense_is_seeded(dense):
    again, draw = realize_field(FIELD, GAIT, 0, FieldDensity.DENSE)
    assert again == dense[0][0] and _digest(again) == _digest(dense[0][0])
    assert draw == dense[0][1]
    assert dense[1][0].boxes != dense[0][0].boxes
    # The same passage as normal's for the seed, narrowed by boxes of its own.
    normal, normal_draw = realize_field(FIELD, GAIT, 0)
    assert dense[0][0].script == normal.script
    assert dense[0][0].boxes[:18] != normal.boxes
    assert dense[0][1].nearest_box_m < normal_draw.nearest_box_m / 2


def test_dense_boxes_stand_apart(dense):
    sc, _ = dense[0]
    boxes = boxes_from_specs(sc.boxes, ())
    gap_m = FIELD.random_field.dense.box_gap_m
    for b in range(len(boxes)):
        corners = np.vstack([boxes.corners_world(b)[:4, :2], boxes.center_xy[b:b + 1]])
        others = np.delete(signed_distance(corners, boxes), b, axis=1)
        assert others.min() >= gap_m - 1e-12


def test_sim_takes_the_density_and_the_cli_rejects_what_it_cannot_do(run_cli, tmp_path,
                                                                      monkeypatch):
    import sgnav.sim.run

    taken = {}

    def fake_run(scenario, out, **kwargs):
        taken.update(kwargs)
        raise sgnav.sim.run.SimError("stopped here")

    monkeypatch.setattr(sgnav.sim.run, "run_scripted", fake_run)
    assert run_cli("sim", "field", "--density", "dense", "--out", tmp_path / "d").code == 2
    assert taken["density"] == "dense"
    assert run_cli("sim", "field", "--out", tmp_path / "n").code == 2
    assert taken["density"] == "normal"
    bad = run_cli("sim", "field", "--density", "thick", "--out", tmp_path / "x")
    errors = [ln for ln in bad.err.splitlines() if ln.startswith("sgnav: error:")]
    assert bad.code == 2 and len(errors) == 1 and "--density" in errors[0]
    assert "Traceback" not in bad.err
    none = run_cli("navigate", "--sim", "paper", "--density", "dense", "--out",
                   tmp_path / "y", "--quiet")
    assert none.code == 2
    assert none.err == ("sgnav: error: density dense needs a scenario with a random field "
                        "(paper has none)\n")
    robot = run_cli("navigate", "--port", "loop://", "--camera", "0", "--density", "dense",
                    "--out", tmp_path / "z", "--quiet")
    assert robot.code == 2
    assert robot.err == "sgnav: error: --density is a simulation option (--sim)\n"
