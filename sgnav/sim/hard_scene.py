"""The hard world's light (pure numerics, seeded): one directional light whose direction
is drawn per run, the soft shadows it casts on the floor from the boxes, the walls and
the robot's own head, and uneven light (brighter pools across the room).

The clean world's light comes from one fixed direction and casts no shadow: a box's
foot looks like any other floor. Here each floor point is lit by the light's disc (a
few directions over its angular radius) unless a box, a wall or the head stands in the
way; a full shadow takes ``shadow_strength`` of the light away (the rest is the room's
ambient and fill light). The pools multiply the light of every surface by where it
stands in the room: ``base_light`` between them, more under them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from sgnav.sim.box_finish import FinishModel
from sgnav.sim.floors import FloorKind
from sgnav.sim.world import Boxes

FloatArray = NDArray[np.float64]

# Floor points the shadow test skips: beyond this from the camera the image has no floor
# detail worth the time (the renderer's floor is unbounded).
_MAX_SHADOW_RANGE_M = 6.0


@dataclass(frozen=True)
class HardSceneModel:
    """How the hard world's light is drawn and how strong its effects are.

    elevation_min_rad, elevation_max_rad: the light's elevation above the floor (its
    azimuth is uniform). shadow_strength: the fraction of the light a full shadow takes
    away. light_radius_rad: the light's angular radius (the shadows' penumbra).
    shadow_samples: directions sampled over the light's disc (the centre, the rest on
    its rim). pools: how many pools of brighter light; pool_sigma_m: their size (Gaussian
    sigma), their centres drawn anywhere on the floor's rectangle; pool_gain_min,
    pool_gain_max: a pool's added light at its centre. base_light: the light between
    pools (1: the clean world's). head_length_m, head_width_m, head_height_m: the head
    as a shadow caster, a box from ``head_rear_m`` behind to ``head_length_m -
    head_rear_m`` ahead of the body origin. floors: the materials a run's floor is
    drawn from. finish: the boxes' dark and glossy finishes.
    """

    elevation_min_rad: float = math.radians(35.0)
    elevation_max_rad: float = math.radians(70.0)
    shadow_strength: float = 0.55
    light_radius_rad: float = 0.05
    shadow_samples: int = 5
    pools: int = 6
    pool_sigma_m: float = 0.35
    pool_gain_min: float = 0.15
    pool_gain_max: float = 0.45
    base_light: float = 0.85
    head_length_m: float = 0.07
    head_rear_m: float = 0.035
    head_width_m: float = 0.051
    head_height_m: float = 0.055
    floors: tuple[str, ...] = tuple(k.value for k in FloorKind)
    finish: FinishModel = field(default_factory=FinishModel)

    def __post_init__(self) -> None:
        if not 0.0 < self.elevation_min_rad <= self.elevation_max_rad < 0.5 * math.pi:
            raise ValueError("the light's elevation range must lie in (0, 90) degrees")
        if not 0.0 <= self.shadow_strength <= 1.0 or self.shadow_samples < 1:
            raise ValueError("shadow_strength must be in [0, 1] and shadow_samples >= 1")
        if self.pools < 0 or self.pool_sigma_m <= 0 or self.base_light <= 0:
            raise ValueError("pools >= 0, pool_sigma_m > 0 and base_light > 0 are needed")
        if not self.floors or any(f not in {k.value for k in FloorKind} for f in self.floors):
            raise ValueError(f"floors must name some of {[k.value for k in FloorKind]}")


@dataclass(frozen=True)
class SceneLight:
    """One run's light: ``direction`` (3,) unit, world frame, towards the light;
    ``pools_xy`` (P,2) m and ``pools_gain`` (P,) of the pools."""

    direction: FloatArray
    pools_xy: FloatArray
    pools_gain: FloatArray

    @property
    def azimuth_rad(self) -> float:
        return math.atan2(float(self.direction[1]), float(self.direction[0]))

    @property
    def elevation_rad(self) -> float:
        return math.asin(float(self.direction[2]))

    def to_meta(self) -> dict[str, object]:
        return {"light_dir": np.round(self.direction, 6).tolist(),
                "light_azimuth_deg": round(math.degrees(self.azimuth_rad), 4),
                "light_elevation_deg": round(math.degrees(self.elevation_rad), 4),
                "pools_xy_m": np.round(self.pools_xy, 4).tolist(),
                "pools_gain": np.round(self.pools_gain, 4).tolist()}


def draw_scene_light(model: HardSceneModel, seed: int, lo_xy: tuple[float, float],
                     hi_xy: tuple[float, float]) -> SceneLight:
    """The light of run ``seed`` (its own stream of the seed, key 6), the pools on the
    floor's rectangle from ``lo_xy`` to ``hi_xy`` (m)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(6,)))
    az = float(rng.uniform(-math.pi, math.pi))
    el = float(rng.uniform(model.elevation_min_rad, model.elevation_max_rad))
    direction = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az),
                          math.sin(el)])
    x = rng.uniform(lo_xy[0], hi_xy[0], model.pools)
    y = rng.uniform(lo_xy[1], hi_xy[1], model.pools)
    gain = rng.uniform(model.pool_gain_min, model.pool_gain_max, model.pools)
    return SceneLight(direction, np.column_stack([x, y]).reshape(-1, 2), gain)


def draw_floor(model: HardSceneModel, seed: int) -> FloorKind:
    """The floor material of run ``seed`` (its own stream of the seed, key 7)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7,)))
    return FloorKind(model.floors[int(rng.integers(0, len(model.floors)))])


def light_directions(light: SceneLight, model: HardSceneModel) -> FloatArray:
    """(K,3) unit directions over the light's disc: its centre, then the rim."""
    d = light.direction
    a = np.cross(d, [0.0, 0.0, 1.0])
    a = a / np.linalg.norm(a) if np.linalg.norm(a) > 1e-9 else np.array([1.0, 0.0, 0.0])
    b = np.cross(d, a)
    out = [d]
    r = math.tan(model.light_radius_rad)
    for k in range(model.shadow_samples - 1):
        phi = 2.0 * math.pi * k / (model.shadow_samples - 1)
        v = d + r * (math.cos(phi) * a + math.sin(phi) * b)
        out.append(v / np.linalg.norm(v))
    return np.array(out)


def head_caster(T_world_body: FloatArray, model: HardSceneModel) -> Boxes:
    """The head as a box (one entry) at the body pose ``T_world_body`` (4,4)."""
    yaw = math.atan2(float(T_world_body[1, 0]), float(T_world_body[0, 0]))
    centre_x = 0.5 * model.head_length_m - model.head_rear_m  # along the body's x
    c, s = math.cos(yaw), math.sin(yaw)
    xy = np.asarray(T_world_body, dtype=float)[:2, 3] + centre_x * np.array([c, s])
    return Boxes(center_xy=xy[None, :], yaw_rad=np.array([yaw]),
                 half_xy=np.array([[0.5 * model.head_length_m, 0.5 * model.head_width_m]]),
                 height_m=np.array([model.head_height_m]), is_wall=np.array([False]))


def shadow_fraction(points_xy: FloatArray, casters: list[Boxes], directions: FloatArray
                    ) -> NDArray[np.float32]:
    """(N,) the fraction of ``directions`` (K,3, towards the light) in which floor points
    (N,2) (m, z = 0) see a caster: a ray from the point meets a box (slab test in the
    box's frame). Per box only the points within its shadow's reach are tested."""
    p = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
    blocked = np.zeros((len(directions), p.shape[0]), dtype=bool)
    for boxes in casters:
        for b in range(len(boxes)):
            cx, cy = boxes.center_xy[b]
            hx, hy = boxes.half_xy[b]
            h = float(boxes.height_m[b])
            c, s = math.cos(boxes.yaw_rad[b]), math.sin(boxes.yaw_rad[b])
            # The shadow lies within the footprint swept back along the light by h / dz.
            reach = max(h / max(float(d[2]), 1e-6) * float(np.hypot(d[0], d[1]))
                        for d in directions)
            dx, dy = p[:, 0] - cx, p[:, 1] - cy
            lx, ly = c * dx + s * dy, -s * dx + c * dy  # the points in the box's frame
            near = np.nonzero((np.abs(lx) <= hx + reach) & (np.abs(ly) <= hy + reach))[0]
            if near.size == 0:
                continue
            lx, ly = lx[near], ly[near]
            for k, d in enumerate(directions):
                ux, uy = c * d[0] + s * d[1], -s * d[0] + c * d[1]
                t_lo = np.zeros(near.size)
                t_hi = np.full(near.size, h / max(float(d[2]), 1e-6))
                for q, u, half in ((lx, ux, hx), (ly, uy, hy)):
                    if abs(u) < 1e-12:
                        inside = np.abs(q) <= half
                        t_hi = np.where(inside, t_hi, -1.0)
                        continue
                    t1, t2 = (-half - q) / u, (half - q) / u
                    t_lo = np.maximum(t_lo, np.minimum(t1, t2))
                    t_hi = np.minimum(t_hi, np.maximum(t1, t2))
                blocked[k, near] |= t_lo < t_hi
    return blocked.mean(axis=0).astype(np.float32)


def pool_light(points_xy: FloatArray, light: SceneLight, model: HardSceneModel
               ) -> NDArray[np.float32]:
    """(N,) the room's light level at points (N,2) m: ``base_light`` plus the pools."""
    p = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
    out = np.full(p.shape[0], model.base_light)
    inv = 1.0 / (2.0 * model.pool_sigma_m ** 2)
    for (x, y), g in zip(light.pools_xy, light.pools_gain, strict=True):
        out += g * np.exp(-((p[:, 0] - x) ** 2 + (p[:, 1] - y) ** 2) * inv)
    return out.astype(np.float32)


class SceneLighting:
    """The hard world's light of one run: per rendered frame, the light factor of every
    pixel (what multiplies its shade) and the frame's figures for the truth record."""

    def __init__(self, boxes: Boxes, light: SceneLight, model: HardSceneModel = HardSceneModel()):
        self.boxes, self.light, self.model = boxes, light, model
        self.directions = light_directions(light, model)

    def factor(self, points_world: FloatArray, is_floor: NDArray[np.bool_],
               T_world_body: FloatArray, origin_world: FloatArray
               ) -> tuple[NDArray[np.float32], dict[str, float]]:
        """(light factor (N,) float32 of the pixels' hit points (N,3) (world, m; NaN or
        anything where nothing is hit), their figures) with ``is_floor`` (N,) the floor
        hits, the head at ``T_world_body`` (4,4), the camera at ``origin_world`` (3,)."""
        m = self.model
        pts = np.nan_to_num(np.asarray(points_world, dtype=np.float64).reshape(-1, 3))
        out = pool_light(pts[:, :2], self.light, m)
        is_floor = np.asarray(is_floor, dtype=bool).reshape(-1)
        # A new array: the caller's ground mask must stay as rendered.
        floor = is_floor & (np.hypot(pts[:, 0] - origin_world[0], pts[:, 1] - origin_world[1]
                                     ) < _MAX_SHADOW_RANGE_M)
        shade = np.zeros(0, np.float32)
        if np.any(floor):
            shade = shadow_fraction(pts[floor, :2], [self.boxes, head_caster(T_world_body, m)],
                                    self.directions)
            out[floor] *= (1.0 - m.shadow_strength * shade).astype(np.float32)
        seen = out[is_floor] if np.any(is_floor) else out
        shadowed = float(np.mean(shade > 0)) if shade.size else 0.0
        figures = {"shadow_floor_fraction": round(shadowed, 4),
                   "light_min": round(float(seen.min()), 4) if seen.size else 0.0,
                   "light_max": round(float(seen.max()), 4) if seen.size else 0.0}
        return out, figures
