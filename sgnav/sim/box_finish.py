"""The hard world's obstacle finishes (pure numerics, seeded): dark boxes and glossy ones.

The clean world's boxes are all matte and of middling brightness. Here some boxes are
dark (their albedo a fraction of the drawn texture's, so that little of the texture
survives the camera's noise and compression) and some glossy: they reflect the run's
light as a specular highlight (Blinn-Phong) that moves over the face as the camera
moves, the kind of view-dependent patch a matcher takes for a feature and a ground
classifier for floor. Walls stay matte.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sgnav.sim.world import FLOOR, Boxes, Surfaces

FloatArray = NDArray[np.float64]

_FACES_PER_BOX = 5  # the world's visible faces of a box (four sides and the top)
_GLARE_PX_GREY = 10.0  # a pixel counts as glared when its highlight adds this much


@dataclass(frozen=True)
class FinishModel:
    """How the boxes' finishes are drawn.

    dark_fraction: the chance a box (not a wall) is dark; dark_albedo_min,
    dark_albedo_max: a dark box's light as a fraction of its texture's (uniform).
    glossy_fraction: the chance a box that is not dark is glossy; gloss_grey: the grey
    levels (of 255) a highlight adds at its centre; gloss_exponent: the Blinn-Phong
    exponent (larger: a smaller, sharper highlight).
    """

    dark_fraction: float = 0.2
    dark_albedo_min: float = 0.15
    dark_albedo_max: float = 0.35
    glossy_fraction: float = 0.25
    gloss_grey: float = 140.0
    gloss_exponent: float = 12.0

    def __post_init__(self) -> None:
        if not (0.0 <= self.dark_fraction <= 1.0 and 0.0 <= self.glossy_fraction <= 1.0):
            raise ValueError("dark_fraction and glossy_fraction must lie in [0, 1]")
        if not 0.0 < self.dark_albedo_min <= self.dark_albedo_max <= 1.0:
            raise ValueError("0 < dark_albedo_min <= dark_albedo_max <= 1 is needed")
        if self.gloss_grey < 0.0 or self.gloss_exponent < 1.0:
            raise ValueError("gloss_grey >= 0 and gloss_exponent >= 1 are needed")


@dataclass(frozen=True)
class BoxFinishes:
    """One run's finishes: per box, ``albedo`` (B,) (1: as textured) and ``glossy``
    (B,) bool."""

    albedo: FloatArray
    glossy: NDArray[np.bool_]

    def to_meta(self) -> dict[str, object]:
        dark = np.flatnonzero(self.albedo < 1.0)
        return {"dark_boxes": dark.tolist(),
                "dark_albedo": np.round(self.albedo[dark], 4).tolist(),
                "glossy_boxes": np.flatnonzero(self.glossy).tolist()}


def draw_finishes(model: FinishModel, boxes: Boxes, seed: int) -> BoxFinishes:
    """The finishes of run ``seed``'s boxes (its own stream of the seed, key 8): walls
    matte; a box dark with ``dark_fraction``, else glossy with ``glossy_fraction``."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(8,)))
    n = len(boxes)
    u_dark, u_gloss, u_albedo = rng.random(n), rng.random(n), rng.random(n)
    wall = np.asarray(boxes.is_wall, dtype=bool)
    dark = ~wall & (u_dark < model.dark_fraction)
    albedo = np.where(dark, model.dark_albedo_min
                      + (model.dark_albedo_max - model.dark_albedo_min) * u_albedo, 1.0)
    glossy = ~wall & ~dark & (u_gloss < model.glossy_fraction)
    return BoxFinishes(albedo.astype(float), glossy)


def box_of_surface(surfaces: Surfaces, boxes: Boxes) -> NDArray[np.int64]:
    """(S,) the box of each surface (-1 for the floor): the world lists the floor, then
    each box's faces in the boxes' order. Raises ValueError for another layout."""
    n = len(surfaces.shade)
    if n != 1 + _FACES_PER_BOX * len(boxes):
        raise ValueError(f"{n} surfaces for {len(boxes)} boxes: not the world's layout")
    out = np.full(n, -1, dtype=np.int64)  # the floor, surface FLOOR (0), stays -1
    out[FLOOR + 1:] = np.arange(n - 1) // _FACES_PER_BOX
    return out


def specular(normals: FloatArray, to_light: FloatArray, to_camera: FloatArray,
             exponent: float) -> NDArray[np.float32]:
    """(N,) Blinn-Phong highlight in [0, 1] of surfaces with unit ``normals`` (N,3) lit
    from the unit direction ``to_light`` (3,) and seen along the unit directions
    ``to_camera`` (N,3); 0 where the light or the camera is behind the surface."""
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    v = np.asarray(to_camera, dtype=np.float64).reshape(-1, 3)
    half = v + np.asarray(to_light, dtype=np.float64)
    half /= np.maximum(np.linalg.norm(half, axis=1, keepdims=True), 1e-12)
    lit = (n @ to_light > 0.0) & (np.sum(n * v, axis=1) > 0.0)
    cos_h = np.clip(np.sum(n * half, axis=1), 0.0, 1.0)
    return np.where(lit, cos_h ** exponent, 0.0).astype(np.float32)


class FinishShading:
    """The finishes of one run's boxes on each rendered frame: what multiplies each
    pixel's light (a dark box's albedo) and the grey levels its highlight adds."""

    def __init__(self, surfaces: Surfaces, boxes: Boxes, finishes: BoxFinishes,
                 to_light: FloatArray, model: FinishModel = FinishModel()):
        self.finishes, self.model = finishes, model
        self.to_light = np.asarray(to_light, dtype=np.float64)
        box = box_of_surface(surfaces, boxes)
        on_box = box >= 0
        self._albedo = np.ones(len(box), dtype=np.float32)
        self._albedo[on_box] = finishes.albedo[box[on_box]]
        self._glossy = np.zeros(len(box), dtype=bool)
        self._glossy[on_box] = finishes.glossy[box[on_box]]
        self._normals = np.asarray(surfaces.normal, dtype=np.float64)

    def apply(self, surface: NDArray[np.int32], points_world: FloatArray,
              origin_world: FloatArray
              ) -> tuple[NDArray[np.float32], NDArray[np.float32] | None, dict[str, float]]:
        """(albedo factor (N,), added grey (N,) or None where no glossy face is seen, the
        frame's figures) of pixels that see ``surface`` (N,) (-1: nothing) at
        ``points_world`` (N,3), the camera at ``origin_world`` (3,)."""
        s = np.asarray(surface).reshape(-1)
        # Nothing hit looks up the floor's entry: albedo 1, not glossy, as it should.
        idx = np.maximum(s, 0)
        albedo = self._albedo[idx]
        gloss = self._glossy[idx]
        glare = None
        glared = 0
        if np.any(gloss):
            p = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)[gloss]
            v = np.asarray(origin_world, dtype=np.float64) - p
            v /= np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
            spec = specular(self._normals[idx[gloss]], self.to_light, v,
                            self.model.gloss_exponent)
            glare = np.zeros(s.size, dtype=np.float32)
            glare[gloss] = np.float32(self.model.gloss_grey) * spec
            glared = int(np.count_nonzero(glare > _GLARE_PX_GREY))
        figures = {"dark_fraction": round(float(np.mean(albedo < 1.0)), 4),
                   "glare_fraction": round(glared / max(s.size, 1), 4),
                   "glare_max": round(float(glare.max()) if glare is not None else 0.0, 2)}
        return albedo, glare, figures
