"""The simulated world: the floor (z = 0), boxes and walls (as boxes), and the textures
on every surface, packed into one mip-mapped atlas (pure numerics, seeded).

Surfaces are planar rectangles: surface 0 is the floor, surface ``1 + 5 b + f`` is face
``f`` of box ``b`` (f: 0 +x, 1 -x, 2 +y, 3 -y, 4 top, in the box's own frame). A surface
point ``p = origin + a * u_axis + b * v_axis`` (a, b in metres) has texel
``atlas_xy + (a, b) / texel_m`` in the atlas's level 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from sgnav.sim.floors import FLOOR_DETAIL_GAINS, FloorKind, floor_texture
from sgnav.sim.scenario import BoxSpec, Scenario
from sgnav.sim.textures import (
    FacePattern,
    add_floor_mark,
    detail_texture,
    face_texture,
    wall_texture,
)

FloatArray = NDArray[np.float64]

FLOOR = 0
# Texels of reflected border around each surface in the atlas, so that the coarsest
# mip level used still samples its own surface.
ATLAS_MARGIN = 32
MIP_LEVELS = 6
ATLAS_WIDTH = 4096
# Directional light (world frame, towards the light) and the shading it gives:
# shade = AMBIENT + DIFFUSE * max(0, n . light); the floor gets 1.0.
LIGHT_DIR = np.array([0.45, 0.3, 1.0]) / np.linalg.norm([0.45, 0.3, 1.0])
AMBIENT = 0.42
SKY_BGR = np.array([205.0, 195.0, 185.0], np.float32)
# The tiled detail texture: texels per side, and how strongly it modulates each kind of
# surface (fraction of the colour at full contrast).
DETAIL_SIZE = 1024
BOX_DETAIL_GAIN = 0.25
WALL_DETAIL_GAIN = 0.4


def lambert_shade(normals: FloatArray, light_dir: FloatArray) -> FloatArray:
    """(S,) shade of surfaces with unit ``normals`` (S,3) under the directional light
    ``light_dir`` (3,) (unit, towards the light): ambient plus diffuse, scaled so that
    the floor (normal +z) gets 1."""
    L = np.asarray(light_dir, dtype=float)
    cos = np.maximum(0.0, np.asarray(normals, dtype=float).reshape(-1, 3) @ L)
    return AMBIENT + (1.0 - AMBIENT) / float(L[2]) * cos


@dataclass(frozen=True)
class TexelSizes:
    """Metres per texel of each kind of surface."""

    floor_m: float = 1.0e-3
    box_m: float = 0.8e-3
    wall_m: float = 1.2e-3
    detail_m: float = 0.25e-3


@dataclass(frozen=True, eq=False)
class Boxes:
    """B boxes standing on the floor: centres (B,2) m, yaws (B,) rad, half sizes (B,2)
    m along their own x and y, heights (B,) m, and which are walls (B,) bool."""

    center_xy: FloatArray
    yaw_rad: FloatArray
    half_xy: FloatArray
    height_m: FloatArray
    is_wall: NDArray[np.bool_]

    def __len__(self) -> int:
        return int(self.yaw_rad.shape[0])

    def corners_world(self, b: int) -> FloatArray:
        """The 8 corners (8,3) of box ``b`` in the world (bottom four, then top four)."""
        hx, hy = self.half_xy[b]
        local = np.array([[sx * hx, sy * hy] for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))])
        c, s = math.cos(self.yaw_rad[b]), math.sin(self.yaw_rad[b])
        xy = local @ np.array([[c, s], [-s, c]]) + self.center_xy[b]
        bottom = np.column_stack([xy, np.zeros(4)])
        top = np.column_stack([xy, np.full(4, self.height_m[b])])
        return np.vstack([bottom, top])


def boxes_from_specs(obstacles: tuple[BoxSpec, ...], walls: tuple[BoxSpec, ...]) -> Boxes:
    specs = list(obstacles) + list(walls)
    return Boxes(
        center_xy=np.array([[s.x_m, s.y_m] for s in specs], float).reshape(-1, 2),
        yaw_rad=np.deg2rad(np.array([s.yaw_deg for s in specs], float)),
        half_xy=np.array([[s.length_m / 2, s.width_m / 2] for s in specs], float).reshape(-1, 2),
        height_m=np.array([s.height_m for s in specs], float),
        is_wall=np.array([False] * len(obstacles) + [True] * len(walls), bool),
    )


@dataclass(frozen=True, eq=False)
class Surfaces:
    """S textured rectangles; see the module docstring. Shapes: (S,3) for the vectors,
    (S,2) for ``size_m``, ``atlas_xy`` and ``detail_offset_m``, (S,) for ``texel_m``,
    ``shade`` and ``detail_gain`` (how strongly the tiled detail texture modulates the
    surface; it is sampled at surface coordinates plus ``detail_offset_m``)."""

    origin: FloatArray
    u_axis: FloatArray
    v_axis: FloatArray
    normal: FloatArray
    size_m: FloatArray
    texel_m: FloatArray
    atlas_xy: FloatArray
    shade: FloatArray
    detail_gain: FloatArray
    detail_offset_m: FloatArray


@dataclass(frozen=True, eq=False)
class World:
    """Geometry and appearance. ``floor_origin_xy``/``floor_size_m``: the floor's
    textured rectangle (the floor plane itself is unbounded; outside it the floor's
    edge texel repeats). ``atlas``: mip levels, level l at 1/2**l resolution, BGR.
    ``detail``: mip levels of the tileable grey detail texture, ``detail_texel_m``
    metres per texel at level 0. ``floor``: the floor's material."""

    boxes: Boxes
    surfaces: Surfaces
    atlas: tuple[NDArray[np.uint8], ...]
    detail: tuple[NDArray[np.uint8], ...]
    detail_texel_m: float
    floor: FloorKind = FloorKind.CARPET


def _box_faces(center_xy: FloatArray, yaw: float, half_xy: FloatArray, height: float
               ) -> list[tuple[FloatArray, FloatArray, FloatArray, FloatArray,
                               tuple[float, float]]]:
    """(origin, u, v, normal, size) of the five visible faces, in the world."""
    hx, hy = half_xy
    hz = height / 2
    ex, ey, ez = np.eye(3)
    faces_local = [
        (np.array([hx, -hy, hz]), ey, -ez, ex, (2 * hy, height)),
        (np.array([-hx, hy, hz]), -ey, -ez, -ex, (2 * hy, height)),
        (np.array([hx, hy, hz]), -ex, -ez, ey, (2 * hx, height)),
        (np.array([-hx, -hy, hz]), ex, -ez, -ey, (2 * hx, height)),
        (np.array([-hx, hy, hz]), ex, -ey, ez, (2 * hx, 2 * hy)),
    ]
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    centre = np.array([center_xy[0], center_xy[1], hz])
    return [(R @ o + centre, R @ u, R @ v, R @ n, size) for o, u, v, n, size in faces_local]


def _pack(shapes: list[tuple[int, int]], width: int) -> tuple[list[tuple[int, int]], int]:
    """Shelf packing: top-left (x, y) of each (rows, cols) rectangle, and the height."""
    order = sorted(range(len(shapes)), key=lambda i: (-shapes[i][0], i))
    pos: list[tuple[int, int]] = [(0, 0)] * len(shapes)
    x = y = shelf = 0
    for i in order:
        h, w = shapes[i]
        if x + w > width:
            x, y, shelf = 0, y + shelf, 0
        pos[i] = (x, y)
        x += w
        shelf = max(shelf, h)
    return pos, y + shelf


def _atlas(textures: list[NDArray[np.uint8]]
           ) -> tuple[list[NDArray[np.uint8]], list[tuple[int, int]]]:
    """The textures packed into one atlas with reflected margins of ``ATLAS_MARGIN``, and
    its ``MIP_LEVELS`` mipmaps; also each texture's padded (x, y) position in it."""
    m = ATLAS_MARGIN
    padded_shapes = [(t.shape[0] + 2 * m, t.shape[1] + 2 * m) for t in textures]
    width = max(ATLAS_WIDTH, max(s[1] for s in padded_shapes))
    width = int(math.ceil(width / 2**MIP_LEVELS) * 2**MIP_LEVELS)
    pos, height = _pack(padded_shapes, width)
    height = int(math.ceil(height / 2**MIP_LEVELS) * 2**MIP_LEVELS)
    atlas0 = np.zeros((height, width, 3), np.uint8)
    for tex, (x, y) in zip(textures, pos, strict=True):
        padded = cv2.copyMakeBorder(tex, m, m, m, m, cv2.BORDER_REFLECT_101)
        atlas0[y:y + padded.shape[0], x:x + padded.shape[1]] = padded
    levels = [atlas0]
    for _ in range(MIP_LEVELS):
        levels.append(cv2.pyrDown(levels[-1]))
    return levels, pos


def build_world(scenario: Scenario, texels: TexelSizes = TexelSizes(),
                texture_seed: int | None = None, floor: FloorKind = FloorKind.CARPET
                ) -> World:
    """The world of a (realised) scenario, with textures drawn from ``texture_seed``
    (default: the scenario's ``texture_seed``) and a floor of ``floor``'s material."""
    seed = scenario.texture_seed if texture_seed is None else texture_seed
    rng_floor, rng_faces, rng_detail = (np.random.default_rng(s)
                                        for s in np.random.SeedSequence(seed).spawn(3))
    boxes = boxes_from_specs(scenario.boxes, tuple(w.as_box() for w in scenario.walls))

    # The floor's texture covers every box and wall and the start's surroundings.
    pts = [np.array([[scenario.start.x_m - 0.3, scenario.start.y_m - 0.3],
                     [scenario.start.x_m + 0.3, scenario.start.y_m + 0.3]])]
    pts += [boxes.corners_world(b)[:4, :2] for b in range(len(boxes))]
    allp = np.vstack(pts)
    lo = np.floor(allp.min(axis=0) * 10) / 10 - 0.1
    hi = np.ceil(allp.max(axis=0) * 10) / 10 + 0.1
    size = hi - lo
    floor_shape = (int(round(size[1] / texels.floor_m)), int(round(size[0] / texels.floor_m)))

    textures: list[NDArray[np.uint8]] = []
    rows: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray, tuple[float, float],
                     float, float, float]] = []
    floor_img = floor_texture(rng_floor, floor_shape, texels.floor_m, floor)
    for mark in scenario.floor_marks:
        col = (mark.x_m - lo[0]) / texels.floor_m - 0.5
        row = (hi[1] - mark.y_m) / texels.floor_m - 0.5
        add_floor_mark(floor_img, col, row, mark.radius_m / texels.floor_m)
    textures.append(floor_img)
    ez = np.array([0.0, 0.0, 1.0])
    rows.append((np.array([lo[0], hi[1], 0.0]), np.array([1.0, 0, 0]), np.array([0, -1.0, 0]),
                 ez, (float(size[0]), float(size[1])), texels.floor_m, 1.0,
                 FLOOR_DETAIL_GAINS[floor]))
    patterns = list(FacePattern)
    for b in range(len(boxes)):
        faces = _box_faces(boxes.center_xy[b], float(boxes.yaw_rad[b]), boxes.half_xy[b],
                           float(boxes.height_m[b]))
        wall = bool(boxes.is_wall[b])
        tex_m = texels.wall_m if wall else texels.box_m
        for f, (o, u, v, n, sz) in enumerate(faces):
            shape = (max(2, int(math.ceil(sz[1] / tex_m))), max(2, int(math.ceil(sz[0] / tex_m))))
            if wall and f in (2, 3):  # the long sides of a wall (its own +-y faces)
                tex = wall_texture(rng_faces, shape, tex_m)
            else:
                pattern = patterns[int(rng_faces.integers(0, len(patterns)))]
                tex = face_texture(rng_faces, shape, pattern)
            textures.append(tex)
            shade = float(lambert_shade(n[None, :], LIGHT_DIR)[0])
            shade *= float(rng_faces.uniform(0.93, 1.05))
            gain = WALL_DETAIL_GAIN if wall else BOX_DETAIL_GAIN
            rows.append((o, u, v, n, sz, tex_m, shade, gain))

    levels, pos = _atlas(textures)
    m = ATLAS_MARGIN
    surfaces = Surfaces(
        origin=np.array([r[0] for r in rows]),
        u_axis=np.array([r[1] for r in rows]),
        v_axis=np.array([r[2] for r in rows]),
        normal=np.array([r[3] for r in rows]),
        size_m=np.array([r[4] for r in rows], float),
        texel_m=np.array([r[5] for r in rows], float),
        atlas_xy=np.array([[x + m, y + m] for x, y in pos], float),
        shade=np.array([r[6] for r in rows], float),
        detail_gain=np.array([r[7] for r in rows], float),
        detail_offset_m=rng_detail.uniform(0.0, DETAIL_SIZE * texels.detail_m,
                                           size=(len(rows), 2)),
    )
    detail = [detail_texture(rng_detail, DETAIL_SIZE, texels.detail_m)]
    while detail[-1].shape[0] > 8:
        detail.append(_pyr_down_wrap(detail[-1]))
    return World(boxes, surfaces, tuple(levels), tuple(detail), texels.detail_m, floor)


def _pyr_down_wrap(img: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """Halve a tileable image keeping it tileable (2x2 box filter)."""
    f = img.astype(np.float32)
    f = 0.25 * (f[0::2, 0::2] + f[1::2, 0::2] + f[0::2, 1::2] + f[1::2, 1::2])
    return np.clip(f + 0.5, 0, 255).astype(np.uint8)
