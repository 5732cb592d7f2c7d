"""Simulator scenarios: the world's walls, boxes and floor marks, the start pose, the
goal and the open-loop curvature script, loaded strictly from YAML.

Shipped scenarios live in ``sgnav/scenarios/<name>.yaml``; a path to any YAML file in
the same format works too. Units: metres, degrees for yaw (``*_deg``), 1/m for
curvature. World frame: z up, floor z = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from importlib import resources
from pathlib import Path

from sgnav.errors import SimError
from sgnav.gait.map import GaitMap
from sgnav.io.config import dataclass_from_mapping, load_yaml_mapping


@dataclass(frozen=True)
class BoxSpec:
    """A box obstacle standing on the floor: centre (x_m, y_m), sizes along its own x
    (``length_m``) and y (``width_m``), ``height_m``, heading ``yaw_deg``."""

    x_m: float
    y_m: float
    length_m: float
    width_m: float
    height_m: float
    yaw_deg: float = 0.0

    def __post_init__(self) -> None:
        if min(self.length_m, self.width_m, self.height_m) <= 0:
            raise ValueError("box sizes must be positive")


@dataclass(frozen=True)
class WallSpec:
    """A straight wall from (x0_m, y0_m) to (x1_m, y1_m) on the floor."""

    x0_m: float
    y0_m: float
    x1_m: float
    y1_m: float
    height_m: float = 0.5
    thickness_m: float = 0.04

    def __post_init__(self) -> None:
        if math.hypot(self.x1_m - self.x0_m, self.y1_m - self.y0_m) <= 0:
            raise ValueError("a wall needs two distinct end points")
        if self.height_m <= 0 or self.thickness_m <= 0:
            raise ValueError("wall height and thickness must be positive")

    def as_box(self) -> BoxSpec:
        dx, dy = self.x1_m - self.x0_m, self.y1_m - self.y0_m
        return BoxSpec((self.x0_m + self.x1_m) / 2, (self.y0_m + self.y1_m) / 2,
                       math.hypot(dx, dy) + self.thickness_m, self.thickness_m, self.height_m,
                       math.degrees(math.atan2(dy, dx)))


@dataclass(frozen=True)
class StartSpec:
    """The body's start pose on the floor."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class ScriptSegment:
    """One piece of the open-loop script, in gait terms or in path terms.

    Gait terms: ``cycles`` gait cycles at commanded curvature ``kappa_per_m`` (1/m,
    + = left). Path terms (independent of the gait's numbers): ``length_m`` of path
    turning by ``turn_deg`` (+ = left) in all, resolved through the gait map into whole
    cycles and the curvature that turns that much.
    """

    cycles: int | None = None
    kappa_per_m: float | None = None
    length_m: float | None = None
    turn_deg: float | None = None

    def __post_init__(self) -> None:
        if (self.cycles is None) == (self.length_m is None):
            raise ValueError("a script segment needs exactly one of cycles and length_m")
        if self.kappa_per_m is not None and self.turn_deg is not None:
            raise ValueError("a script segment takes kappa_per_m or turn_deg, not both")
        if self.cycles is not None and self.cycles <= 0:
            raise ValueError("a script segment needs cycles >= 1")
        if self.length_m is not None and self.length_m <= 0:
            raise ValueError("a script segment needs length_m > 0")

    def resolve(self, gait: GaitMap) -> tuple[int, float]:
        """(cycles, kappa_per_m) under ``gait``; SimError if the turn needs more
        curvature than the gait allows."""
        step_m = gait.speed_mps * gait.cycle_s
        cycles = self.cycles if self.cycles is not None else max(
            1, round(float(self.length_m) / step_m))  # type: ignore[arg-type]
        if self.turn_deg is not None:
            omega = math.radians(self.turn_deg) / (cycles * gait.cycle_s)
            kappa = float((omega - gait.omega_offset_rps) / gait.omega_per_kappa)
        else:
            kappa = 0.0 if self.kappa_per_m is None else self.kappa_per_m
        if abs(kappa) > gait.kappa_max_per_m + 1e-9:
            raise SimError(f"script segment {self}: curvature {kappa:.2f} 1/m exceeds the "
                           f"gait's limit {gait.kappa_max_per_m:g} 1/m")
        return cycles, kappa


@dataclass(frozen=True)
class FloorMark:
    """A fiducial on the carpet (black disc in a white ring) centred at (x_m, y_m)."""

    x_m: float
    y_m: float
    radius_m: float = 0.005


class FieldDensity(Enum):
    """``normal``: the random field as its scenario file gives it; ``dense``: a passage
    only a little wider than the head and more boxes (``RandomField.dense``)."""

    NORMAL = "normal"
    DENSE = "dense"


@dataclass(frozen=True)
class DenseField:
    """What ``--density dense`` makes of a random field.

    passage_over_head: the passage's width (twice the clearance from its centre line,
    the head's swept spine) over the head's swept width (head width plus its sway both
    sides, as the simulator's collision check counts it). boxes: boxes to place (the
    rejection sampler places fewer once the field is full). box_gap_m: the smallest
    gap between two boxes (m)."""

    passage_over_head: float = 1.1
    boxes: int = 54
    box_gap_m: float = 0.01

    def __post_init__(self) -> None:
        if self.passage_over_head <= 1.0 or self.boxes < 0 or self.box_gap_m < 0:
            raise ValueError("dense needs passage_over_head > 1, boxes >= 0, box_gap_m >= 0")


@dataclass(frozen=True)
class RandomField:
    """A random obstacle field drawn from the run's seed, between ``x0_m`` and ``x1_m``
    and within ``|y| <= half_width_m``, with a free passage (the open-loop script)
    kept ``clearance_m`` away from every box edge and the boxes ``box_gap_m`` apart;
    ``dense``: the field at ``FieldDensity.DENSE``."""

    x0_m: float = 0.5
    x1_m: float = 2.3
    half_width_m: float = 0.6
    boxes: int = 18
    clearance_m: float = 0.16
    exit_x_m: float = 2.8
    box_gap_m: float = 0.04
    dense: DenseField = DenseField()

    def __post_init__(self) -> None:
        if (self.x1_m <= self.x0_m or self.half_width_m <= 0 or self.boxes < 0
                or self.box_gap_m < 0):
            raise ValueError("random_field needs x1_m > x0_m, half_width_m > 0, boxes >= 0, "
                             "box_gap_m >= 0")


@dataclass(frozen=True)
class Scenario:
    """One scenario file. ``goal_x_m``: reached when the head passes this x."""

    name: str
    description: str = ""
    walls: tuple[WallSpec, ...] = ()
    boxes: tuple[BoxSpec, ...] = ()
    floor_marks: tuple[FloorMark, ...] = ()
    start: StartSpec = StartSpec()
    goal_x_m: float | None = None
    script: tuple[ScriptSegment, ...] = ()
    random_field: RandomField | None = None
    texture_seed: int = 0

    def kappa_schedule(self, gait: GaitMap, cycles: int | None = None) -> list[float]:
        """Commanded curvature (1/m) per gait cycle under ``gait``; ``cycles`` truncates
        the script or holds its last curvature beyond its end (straight on if there is
        no script)."""
        kappas = [k for seg in self.script for n, k in [seg.resolve(gait)] for _ in range(n)]
        if cycles is None:
            return kappas
        if cycles <= len(kappas):
            return kappas[:cycles]
        last = kappas[-1] if kappas else 0.0
        return kappas + [last] * (cycles - len(kappas))


SHIPPED = ("paper", "field", "straight", "loop", "turns")


def shipped_scenario_path(name: str) -> Path:
    ref = resources.files("sgnav").joinpath("scenarios", f"{name}.yaml")
    return Path(str(ref))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A shipped scenario by name, or a scenario YAML file by path.

    Raises ConfigError (unknown keys, bad values; names the file) or SimError (no such
    scenario).
    """
    text = str(name_or_path)
    path = Path(text)
    if not (path.suffix in (".yaml", ".yml") or path.exists()):
        if text not in SHIPPED:
            raise SimError(f"unknown scenario {text!r} (shipped: {', '.join(SHIPPED)}; "
                           "or give a path to a YAML file)")
        path = shipped_scenario_path(text)
    data = load_yaml_mapping(path)
    if "name" not in data:
        data = {**data, "name": path.stem}
    return dataclass_from_mapping(Scenario, data, path)
