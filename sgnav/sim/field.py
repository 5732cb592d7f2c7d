"""Random obstacle fields with a guaranteed free passage (pure numerics, seeded).

The passage is drawn first, as an open-loop curvature script that wanders through the
field and leaves it heading along +x; boxes are then drawn anywhere in the field and
kept only if they stand ``clearance_m`` away from the passage's centre line and apart
from each other.

Density (``FieldDensity``): ``normal`` draws the field as its scenario file gives it,
the centre line being the body origin's nominal path. ``dense`` draws up to
``RandomField.dense.boxes`` boxes, ``dense.box_gap_m`` apart, and keeps them
``clearance_m = dense.passage_over_head / 2 * w`` from the points the collision check
samples on the head's spine (body origin to nose) swept along that path, where ``w``
is the head's swept width as that check counts it (head width plus its sway on both
sides): the gap between the boxes on either side of the passage is then at least
``passage_over_head * w``, and the nominal path clears every box by at least
``(passage_over_head - 1) * w / 2``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from sgnav.gait.map import GaitMap
from sgnav.sim.collision import Footprint, signed_distance, swept_points
from sgnav.sim.motion import TruthModel
from sgnav.sim.scenario import BoxSpec, FieldDensity, RandomField, Scenario, ScriptSegment
from sgnav.sim.world import Boxes, boxes_from_specs
from sgnav.unicycle import integrate

_MAX_YAW_RAD = 0.6


def nominal_path(scenario: Scenario, gait: GaitMap, kappas: list[float]) -> np.ndarray:
    """Planar body poses (N+1,3) x, y, yaw of the script under the commanded map."""
    x, y, yaw = scenario.start.x_m, scenario.start.y_m, math.radians(scenario.start.yaw_deg)
    out = [(x, y, yaw)]
    for k in kappas:
        x, y, yaw = (float(v) for v in integrate(x, y, yaw, gait.speed_mps,
                                                   gait.omega_from_kappa(k), gait.cycle_s))
        out.append((x, y, yaw))
    return np.array(out)


def _draw_script(spec: RandomField, scenario: Scenario, gait: GaitMap,
                 rng: np.random.Generator) -> tuple[ScriptSegment, ...]:
    segments: list[ScriptSegment] = []
    x, y, yaw = scenario.start.x_m, scenario.start.y_m, math.radians(scenario.start.yaw_deg)
    kmax = 0.7 * gait.kappa_max_per_m
    margin = spec.half_width_m - 0.15
    while x < spec.exit_x_m:
        for _ in range(50):
            cycles = int(rng.integers(3, 8))
            kappa = float(np.round(rng.uniform(-kmax, kmax), 2)) if x > spec.x0_m - 0.2 else 0.0
            if x > spec.x1_m:  # straighten out towards the exit
                kappa = float(np.clip(-yaw / (gait.omega_per_kappa * gait.cycle_s * cycles),
                                      -kmax, kmax))
            xs, ys, yaws = x, y, yaw
            for _ in range(cycles):
                xs, ys, yaws = (float(v) for v in integrate(
                    xs, ys, yaws, gait.speed_mps, gait.omega_from_kappa(kappa), gait.cycle_s))
            if abs(ys) < margin and abs(yaws) < _MAX_YAW_RAD:
                break
        segments.append(ScriptSegment(cycles, kappa))
        x, y, yaw = xs, ys, yaws
    return tuple(segments)


@dataclass(frozen=True)
class FieldDraw:
    """What a random field became: its density, the clearance (m) its boxes keep from
    the passage's centre line, the boxes asked for and placed, and the nearest placed
    box's distance (m) to that line (None without boxes)."""

    density: FieldDensity
    clearance_m: float
    boxes_requested: int
    boxes_placed: int
    nearest_box_m: float | None

    def to_dict(self) -> dict[str, object]:
        return {"density": self.density.value, "clearance_m": self.clearance_m,
                "boxes_requested": self.boxes_requested, "boxes_placed": self.boxes_placed,
                "nearest_box_m": self.nearest_box_m}


def at_density(spec: RandomField, density: FieldDensity, footprint: Footprint
               ) -> RandomField:
    """``spec`` at ``density`` for a head of ``footprint`` (see the module docstring)."""
    if density is FieldDensity.NORMAL:
        return spec
    swept_width_m = 2.0 * footprint.half_width_m
    return dataclasses.replace(spec, boxes=spec.dense.boxes, box_gap_m=spec.dense.box_gap_m,
                               clearance_m=0.5 * spec.dense.passage_over_head * swept_width_m)


def passage_line(path: np.ndarray, density: FieldDensity, footprint: Footprint
                 ) -> np.ndarray:
    """Points (M,2) of the passage's centre line along planar poses ``path`` (N,3):
    normal, the body origins, 8 points per step; dense, the points the collision check
    samples along the head's spine (``swept_points``), whose nose cuts the bends."""
    if density is FieldDensity.DENSE:
        return swept_points(path, footprint)
    return np.vstack([np.linspace(path[i, :2], path[i + 1, :2], 8)
                      for i in range(len(path) - 1)])


def sim_footprint() -> Footprint:
    """The head's footprint as the simulator's collision check counts it by default
    (its sway from the default TruthModel)."""
    return Footprint(sway_m=TruthModel().head_lateral_m)


def realize(scenario: Scenario, gait: GaitMap, seed: int,
            density: FieldDensity = FieldDensity.NORMAL,
            footprint: Footprint | None = None) -> Scenario:
    """The scenario with its random field drawn from ``seed`` at ``density`` for a head
    of ``footprint`` (default ``sim_footprint()``; unchanged if it has no field)."""
    return realize_field(scenario, gait, seed, density, footprint)[0]


def realize_field(scenario: Scenario, gait: GaitMap, seed: int,
                  density: FieldDensity = FieldDensity.NORMAL,
                  footprint: Footprint | None = None) -> tuple[Scenario, FieldDraw | None]:
    """``realize``, and what the field became (None without a random field)."""
    if scenario.random_field is None:
        return scenario, None
    footprint = footprint or sim_footprint()
    spec = at_density(scenario.random_field, density, footprint)
    rng_script, rng_boxes = (np.random.default_rng(s)
                             for s in np.random.SeedSequence([seed, 0x5F1E]).spawn(2))
    script = _draw_script(spec, scenario, gait, rng_script)
    with_script = dataclasses.replace(scenario, script=script)
    path = nominal_path(with_script, gait, with_script.kappa_schedule(gait))
    line = passage_line(path, density, footprint)
    boxes = _draw_boxes(spec, line, rng_boxes)
    nearest = (float(signed_distance(line, boxes_from_specs(boxes, ())).min())
               if boxes else None)
    draw = FieldDraw(density, spec.clearance_m, spec.boxes, len(boxes), nearest)
    return dataclasses.replace(with_script, boxes=scenario.boxes + boxes), draw


def _draw_boxes(spec: RandomField, line: np.ndarray, rng: np.random.Generator
                ) -> tuple[BoxSpec, ...]:
    """Up to ``spec.boxes`` boxes, each ``spec.clearance_m`` off ``line`` (M,2) and
    ``spec.box_gap_m`` off the others, from at most 40 candidates per box asked for."""
    boxes: list[BoxSpec] = []
    others: Boxes | None = None
    theirs = np.empty((0, 2))  # corners and centres of the boxes kept so far
    for _ in range(40 * spec.boxes):
        if len(boxes) >= spec.boxes:
            break
        cand = BoxSpec(float(rng.uniform(spec.x0_m, spec.x1_m)),
                       float(rng.uniform(-spec.half_width_m, spec.half_width_m)),
                       float(rng.uniform(0.1, 0.3)), float(rng.uniform(0.1, 0.3)),
                       float(rng.uniform(0.1, 0.3)), float(rng.uniform(-90, 90)))
        one = boxes_from_specs((cand,), ())
        # Only line points within the box's circumcircle plus the clearance can be closer.
        reach_m = math.hypot(cand.length_m, cand.width_m) / 2 + spec.clearance_m
        near = line[np.hypot(line[:, 0] - cand.x_m, line[:, 1] - cand.y_m) < reach_m]
        if near.size and signed_distance(near, one).min() < spec.clearance_m:
            continue
        mine = np.vstack([one.corners_world(0)[:4, :2], [[cand.x_m, cand.y_m]]])
        # Corners and centres of both against the other: for boxes no more than 3:1
        # in proportion this catches every overlap but a rare crossing at a corner.
        if others is not None and (signed_distance(mine, others).min() < spec.box_gap_m
                                   or signed_distance(theirs, one).min() < spec.box_gap_m):
            continue
        boxes.append(cand)
        others = boxes_from_specs(tuple(boxes), ())
        theirs = np.vstack([theirs, mine])
    return tuple(boxes)
