"""Ray-cast rendering of the world through the distorted pinhole camera (pure numerics).

Each pixel centre is undistorted once into a ray ``(x, y, 1)`` in the camera frame, so
the ray parameter at a hit is the camera-frame depth z. Rays are intersected with the
floor plane and with every box face seen from the front, each within the face's
projected bounding rectangle only (a ray enters a convex box through exactly one front
face). Colours are sampled from the world's mip-mapped atlas at the hit's surface
coordinates with a per-pixel level of detail (trilinear), times a tiled detail texture,
so a world point looks the same from every view and distant texture does not alias.
The distortion must be monotonic over the image (true of any sane calibration).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from sgnav.camera import CameraModel
from sgnav.geometry import se3_inverse
from sgnav.sim.world import FLOOR, LIGHT_DIR, MIP_LEVELS, SKY_BGR, World, lambert_shade

NO_HIT = -1
# remap's maps must stay below SHRT_MAX rows/cols: gather in rows of this many pixels.
_REMAP_ROW = 1024
# Points per side of a box's bounding rectangle (normalized coordinates) projected to
# bound its image, because distortion bends that rectangle's sides.
_EDGE_SAMPLES = 17
_BBOX_MARGIN_PX = 3
_NEAR_M = 0.005
# Texture footprint for the level of detail: the larger of the across-ray footprint and
# this fraction of the along-slant one (a full slant footprint over-blurs grazing floor).
_SLANT_WEIGHT = 0.7
# The two samplings of the detail tile: rotations (cos, sin) and scales.
_DETAIL_ROTATIONS = ((1.0, 0.0), (float(np.cos(0.6435)), float(np.sin(0.6435))))
_DETAIL_SCALES = (1.0, 0.5 * (np.sqrt(5.0) - 1.0) + 0.2)


@dataclass(frozen=True, eq=False)
class RenderGeometry:
    """What each pixel sees: ``surface`` (H,W) int32 surface index or -1 (nothing),
    ``depth_m`` (H,W) float32 camera-frame z (inf where nothing), the hit's surface
    coordinates ``surf_a_m``, ``surf_b_m`` (H,W) float32 (metres along the surface's u
    and v axes from its origin), ``cos_incidence`` (H,W) float32 (|cosine| between the
    ray and the surface normal), the camera centre ``origin_world`` (3,) and the rays'
    world directions ``rays_world`` (x, y, z arrays (H,W), scaled so that camera z is 1).
    """

    surface: NDArray[np.int32]
    depth_m: NDArray[np.float32]
    surf_a_m: NDArray[np.float32]
    surf_b_m: NDArray[np.float32]
    cos_incidence: NDArray[np.float32]
    origin_world: NDArray[np.float64]
    rays_world: tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]

    @property
    def ground_mask(self) -> NDArray[np.bool_]:
        """Floor visible and not occluded (H,W)."""
        return self.surface == FLOOR

    @property
    def points_world(self) -> NDArray[np.float32]:
        """Hit points (H,W,3) float32 in the world (NaN where nothing)."""
        o = self.origin_world.astype(np.float32)
        with np.errstate(invalid="ignore"):  # 0 * inf where nothing is hit: set NaN below
            pts = np.stack([o[k] + self.rays_world[k] * self.depth_m for k in range(3)],
                           axis=2)
        pts[self.surface == NO_HIT] = np.nan
        return pts


def undistort_exact(camera: CameraModel, uv: NDArray[np.float64], iterations: int = 12
                    ) -> NDArray[np.float64]:
    """Normalized undistorted coordinates (N,2) of distorted pixels (N,2), by Newton's
    method on ``camera.distort_normalized`` (re-projection error < 1e-4 px).

    (Also a stand-in for ``CameraModel.undistort_pixels``, whose cv2.undistortPointsIter
    is gone from OpenCV 5.)"""
    K = camera.K
    target = np.column_stack([(uv[:, 0] - K[0, 2] - K[0, 1] * (uv[:, 1] - K[1, 2]) / K[1, 1])
                              / K[0, 0], (uv[:, 1] - K[1, 2]) / K[1, 1]])
    xy = target.copy()
    eps = 1e-7
    for _ in range(iterations):
        f0 = camera.distort_normalized(xy) - target
        fx = camera.distort_normalized(xy + [eps, 0.0]) - target
        fy = camera.distort_normalized(xy + [0.0, eps]) - target
        a, c = (fx - f0).T / eps
        b, d = (fy - f0).T / eps
        det = a * d - b * c
        xy = xy - np.column_stack([d * f0[:, 0] - b * f0[:, 1],
                                   -c * f0[:, 0] + a * f0[:, 1]]) / det[:, None]
    return xy


class Renderer:
    """Renders ``world`` through ``camera``; ``render(T_world_cam)`` gives the image,
    depth and ground mask. Builds the per-pixel rays once. ``light_dir`` (3,): another
    light than the world's (its faces' shades were made for ``LIGHT_DIR``)."""

    def __init__(self, camera: CameraModel, world: World,
                 light_dir: NDArray[np.float64] | None = None):
        self.camera = camera
        self.world = world
        h, w = camera.height, camera.width
        vv, uu = np.mgrid[0:h, 0:w]
        uv = np.column_stack([uu.ravel(), vv.ravel()]).astype(np.float64)
        xy = undistort_exact(camera, uv)
        rays = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
        self.rays_cam = rays.reshape(h, w, 3).astype(np.float32)
        self._ray_norm = np.linalg.norm(self.rays_cam, axis=2).astype(np.float32)
        # Focal length per pixel along the ray (px per radian), for the level of detail.
        self._focal_px = 0.5 * (camera.fx + camera.fy)
        self._rx = np.ascontiguousarray(self.rays_cam[..., 0])
        self._ry = np.ascontiguousarray(self.rays_cam[..., 1])
        self._ray_norm_over_f = (self._ray_norm / self._focal_px).astype(np.float32)
        sf = world.surfaces
        f32 = np.float32
        # Per-surface constants, gathered per pixel by surface index when shading.
        # Texel centres: atlas texel (i, j) of a surface covers [i, i+1) * texel_m.
        self._tables = {
            "inv_tex": (1.0 / sf.texel_m).astype(f32),
            "log2_inv_tex": (-np.log2(sf.texel_m)).astype(f32),
            "atlas_x": (sf.atlas_xy[:, 0] - 0.5).astype(f32),
            "atlas_y": (sf.atlas_xy[:, 1] - 0.5).astype(f32),
            "detail_a": sf.detail_offset_m[:, 0].astype(f32),
            "detail_b": sf.detail_offset_m[:, 1].astype(f32),
            "shade": (sf.shade if light_dir is None else sf.shade * (
                lambert_shade(sf.normal, light_dir) / lambert_shade(sf.normal, LIGHT_DIR))
            ).astype(f32),
            "gain": (sf.detail_gain / 128.0).astype(f32),
        }
        # Bounds of the undistorted normalized coordinates the image covers.
        self._fov_lo = self.rays_cam[..., :2].reshape(-1, 2).min(axis=0).astype(float)
        self._fov_hi = self.rays_cam[..., :2].reshape(-1, 2).max(axis=0).astype(float)

    # -- geometry --------------------------------------------------------------------
    def _face_rects(self, T_cam_world: NDArray[np.float64], faces: NDArray[np.int64]
                    ) -> list[tuple[int, int, int, int, int]]:
        """(face, v0, v1, u0, u1): image rectangles that contain each face (surface
        indices ``faces``) seen from the front, in front of the camera and in view.

        In undistorted normalized coordinates a face lies in the bounding rectangle of
        its corners (or, if it crosses the near plane, of its clipped polygon); that
        rectangle is clipped to the field of view and its sides are sampled and
        distorted into pixels, because distortion bends them.
        """
        cam = self.camera
        sf = self.world.surfaces
        o, u, v = sf.origin[faces], sf.u_axis[faces], sf.v_axis[faces]
        sa, sb = sf.size_m[faces, 0:1], sf.size_m[faces, 1:2]
        corners = np.stack([o, o + u * sa, o + u * sa + v * sb, o + v * sb], axis=1)
        pc = corners @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]  # (F,4,3)
        lo = np.full((len(faces), 2), np.inf)
        hi = np.full((len(faces), 2), -np.inf)
        for i in range(len(faces)):
            z = pc[i, :, 2]
            if np.all(z > _NEAR_M):
                xy = pc[i, :, :2] / z[:, None]
            elif np.any(z > _NEAR_M):
                xy = _clip_near(pc[i], _NEAR_M)
            else:
                continue
            lo[i] = xy.min(axis=0)
            hi[i] = xy.max(axis=0)
        lo = np.maximum(lo, self._fov_lo)
        hi = np.minimum(hi, self._fov_hi)
        seen = np.flatnonzero(np.all(lo <= hi, axis=1))
        if seen.size == 0:
            return []
        t = np.linspace(0.0, 1.0, _EDGE_SAMPLES)
        lo, hi = lo[seen], hi[seen]
        xs = lo[:, :1] + t * (hi[:, :1] - lo[:, :1])  # (F,E)
        ys = lo[:, 1:] + t * (hi[:, 1:] - lo[:, 1:])
        one = np.ones_like(xs)
        bx = np.concatenate([xs, xs, lo[:, :1] * one, hi[:, :1] * one], axis=1)
        by = np.concatenate([lo[:, 1:] * one, hi[:, 1:] * one, ys, ys], axis=1)
        pts = np.stack([bx.ravel(), by.ravel(), np.ones(bx.size)], axis=1)
        uv = cam.project(pts)[0].reshape(len(seen), -1, 2)
        u0 = np.maximum(0, np.floor(uv[..., 0].min(axis=1)).astype(int) - _BBOX_MARGIN_PX)
        u1 = np.minimum(cam.width, np.ceil(uv[..., 0].max(axis=1)).astype(int)
                        + _BBOX_MARGIN_PX + 1)
        v0 = np.maximum(0, np.floor(uv[..., 1].min(axis=1)).astype(int) - _BBOX_MARGIN_PX)
        v1 = np.minimum(cam.height, np.ceil(uv[..., 1].max(axis=1)).astype(int)
                        + _BBOX_MARGIN_PX + 1)
        return [(int(faces[seen[i]]), int(v0[i]), int(v1[i]), int(u0[i]), int(u1[i]))
                for i in range(len(seen)) if u0[i] < u1[i] and v0[i] < v1[i]]

    def geometry(self, T_world_cam: NDArray[np.float64]) -> RenderGeometry:
        """Per-pixel surface, depth and surface coordinates for camera pose
        ``T_world_cam`` (4,4)."""
        T = np.asarray(T_world_cam, dtype=np.float64)
        R = T[:3, :3].astype(np.float32)
        o = T[:3, 3]
        rx, ry = self._rx, self._ry
        d = tuple(R[k, 0] * rx + R[k, 1] * ry + R[k, 2] for k in range(3))  # |d_cam z| = 1
        h, w = rx.shape
        depth = np.full((h, w), np.inf, np.float32)
        surface = np.full((h, w), NO_HIT, np.int32)
        sa = np.zeros((h, w), np.float32)
        sb = np.zeros((h, w), np.float32)
        dn = np.ones((h, w), np.float32)
        sf = self.world.surfaces
        if o[2] > 0:
            # The floor plane, unbounded: surface coordinates from its origin, u = +x,
            # v = -y (see world.py).
            with np.errstate(divide="ignore", invalid="ignore"):
                t_floor = np.float32(-o[2]) / d[2]
            hit = d[2] < 0
            depth[hit] = t_floor[hit]
            surface[hit] = FLOOR
            x0, y0 = sf.origin[FLOOR, 0], sf.origin[FLOOR, 1]
            # Beyond the carpet's rectangle its edge texel repeats.
            size_a, size_b = (np.float32(x) for x in sf.size_m[FLOOR])
            sa[hit] = np.clip(np.float32(o[0] - x0) + t_floor * d[0], 0, size_a)[hit]
            sb[hit] = np.clip(np.float32(y0 - o[1]) - t_floor * d[1], 0, size_b)[hit]
            dn[hit] = d[2][hit]
        # Faces seen from the front (the camera is outside every box): a ray enters a
        # convex box through exactly one of them.
        faces = np.arange(1, sf.origin.shape[0])
        front = np.einsum("ij,ij->i", o - sf.origin[faces], sf.normal[faces]) > 0
        for k, v0, v1, u0, u1 in self._face_rects(se3_inverse(T), faces[front]):
            self._face(k, o, [c[v0:v1, u0:u1] for c in d], depth[v0:v1, u0:u1],
                       surface[v0:v1, u0:u1], sa[v0:v1, u0:u1], sb[v0:v1, u0:u1],
                       dn[v0:v1, u0:u1])
        cos_inc = np.abs(dn) / self._ray_norm
        return RenderGeometry(surface, depth, sa, sb, cos_inc, o.copy(), d)

    def _face(self, k: int, o: NDArray[np.float64], d: list[NDArray[np.float32]],
              depth: NDArray[np.float32], surface: NDArray[np.int32],
              sa: NDArray[np.float32], sb: NDArray[np.float32], dn: NDArray[np.float32]
              ) -> None:
        """Intersect rays ``d`` (3 arrays (h,w)) from ``o`` with face ``k``; where it is
        nearer, write depth, surface, surface coordinates and d.n (views into the full
        images)."""
        sf = self.world.surfaces
        n, u, v = sf.normal[k], sf.u_axis[k], sf.v_axis[k]
        rel = o - sf.origin[k]

        def dot(vec: NDArray[np.float64]) -> NDArray[np.float32]:
            acc = None
            for c in range(3):
                if abs(vec[c]) > 1e-12:
                    term = d[c] * np.float32(vec[c])
                    acc = term if acc is None else acc + term
            return acc if acc is not None else np.zeros_like(d[0])

        d_n = dot(n)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.float32(-(rel @ n)) / d_n
        a = np.float32(rel @ u) + t * dot(u)
        b = np.float32(rel @ v) + t * dot(v)
        size_a, size_b = sf.size_m[k]
        hit = ((t > _NEAR_M) & (t < depth) & (a >= 0) & (a <= np.float32(size_a))
               & (b >= 0) & (b <= np.float32(size_b)))
        np.copyto(depth, t, where=hit)
        surface[hit] = k
        np.copyto(sa, a, where=hit)
        np.copyto(sb, b, where=hit)
        np.copyto(dn, d_n, where=hit)

    # -- appearance ------------------------------------------------------------------
    def shade(self, geom: RenderGeometry, T_world_cam: NDArray[np.float64],
              light: NDArray[np.float32] | None = None,
              glare: NDArray[np.float32] | None = None) -> NDArray[np.uint8]:
        """The BGR image (H,W,3) uint8 of what ``geom`` sees; ``light`` (H*W,) multiplies
        each pixel's shade (shadows, uneven light, dark finishes), ``glare`` (H*W,) grey
        levels are added to it (glossy highlights, white)."""
        t = self._tables
        # Every pixel is shaded as if it saw a surface (the sky as the floor's corner,
        # at the coarsest level) and the sky is painted over at the end: cheaper than
        # gathering the hits.
        hit = geom.surface.ravel() >= 0
        s = np.maximum(geom.surface.ravel(), 0)
        a = geom.surf_a_m.ravel()
        b = geom.surf_b_m.ravel()
        inv_tex = t["inv_tex"][s]
        U = t["atlas_x"][s] + a * inv_tex
        V = t["atlas_y"][s] + b * inv_tex
        # Level of detail from the pixel's footprint on the surface (m): range / f
        # across the ray, widened along the slant by 1 / cos(incidence).
        depth = np.where(hit, geom.depth_m.ravel(), np.float32(1e6))
        across = depth * self._ray_norm_over_f.ravel()
        cos_inc = geom.cos_incidence.ravel()
        foot = np.maximum(across, np.float32(_SLANT_WEIGHT) * across / np.maximum(cos_inc, 1e-3))
        log_foot = np.log2(foot)
        lod = np.clip(log_foot + t["log2_inv_tex"][s], 0.0, MIP_LEVELS - 1e-3)
        colour = self._sample_trilinear(self.world.atlas, [(U, V)], lod)
        # The tiled detail, at its own level of detail (it fades to 1 with distance),
        # sampled twice, the second time rotated and scaled by an irrational factor, so
        # that the sum never repeats.
        size = np.float32(self.world.detail[0].shape[0])
        inv_d = np.float32(1.0 / self.world.detail_texel_m)
        a = a + t["detail_a"][s]
        b = b + t["detail_b"][s]
        top = len(self.world.detail) - 1 - 1e-3
        coords = []
        for (c, sn), k in zip(_DETAIL_ROTATIONS, _DETAIL_SCALES, strict=True):
            Du = (np.float32(c) * a - np.float32(sn) * b) * (inv_d * np.float32(k))
            Dv = (np.float32(sn) * a + np.float32(c) * b) * (inv_d * np.float32(k))
            # Wrapped into the tile (np.mod is several times slower than this).
            Du -= np.floor(Du * (1 / size)) * size
            Dv -= np.floor(Dv * (1 / size)) * size
            coords.append((Du, Dv))
        # One level of detail for both samplings (the second's scale, < 1, only
        # sharpens it by a fraction of a level).
        dlod = np.clip(log_foot + np.float32(np.log2(inv_d)), 0.0, top)
        detail = self._sample_trilinear(self.world.detail, coords, dlod, wrap=True)[:, 0]
        detail *= np.float32(1.0 / len(coords))
        factor = t["shade"][s] * (1.0 + t["gain"][s] * (detail - np.float32(128.0)))
        if light is not None:
            factor *= light
        colour *= factor[:, None]
        if glare is not None:
            colour += glare[:, None]
        colour += np.float32(0.5)
        np.clip(colour, 0, 255, out=colour)
        image = colour.astype(np.uint8)
        image[~hit] = SKY_BGR.astype(np.uint8)  # nothing there: a featureless background
        return image.reshape(geom.surface.shape + (3,))

    @staticmethod
    def _sample_trilinear(pyramid: tuple[NDArray[np.uint8], ...],
                          coords: list[tuple[NDArray[np.float32], NDArray[np.float32]]],
                          lod: NDArray[np.float32], wrap: bool = False) -> NDArray[np.float32]:
        """Colours (N,C) float32 of a mip pyramid at fractional levels ``lod`` (N,),
        summed over the level-0 texel coordinates (U, V) (N,) each of ``coords``;
        ``wrap`` for tileable textures."""
        level = lod.astype(np.int8)  # lod >= 0: truncation is floor
        # Sorted by level, each level's samples are one contiguous run.
        order = np.argsort(level, kind="stable")
        bounds = np.searchsorted(level[order], np.arange(len(pyramid)))
        sorted_coords = [(U[order], V[order]) for U, V in coords]
        frac = lod[order] - level[order]
        channels = 1 if pyramid[0].ndim == 2 else pyramid[0].shape[2]
        out_sorted = np.zeros((lod.shape[0], channels), np.float32)
        for lv in range(len(pyramid) - 1):
            i0, i1 = bounds[lv], bounds[lv + 1]
            if i0 == i1:
                continue
            f = frac[i0:i1, None]
            for Us, Vs in sorted_coords:
                c0 = _remap(pyramid[lv], lv, Us[i0:i1], Vs[i0:i1], wrap)
                c1 = _remap(pyramid[lv + 1], lv + 1, Us[i0:i1], Vs[i0:i1], wrap)
                out_sorted[i0:i1] += c0 + (c1 - c0) * f
        out = np.empty_like(out_sorted)
        out[order] = out_sorted
        return out

    def render(self, T_world_cam: NDArray[np.float64]
               ) -> tuple[NDArray[np.uint8], NDArray[np.float32], NDArray[np.bool_]]:
        """(BGR image (H,W,3) uint8, depth (H,W) float32 m (camera z; inf = nothing),
        ground mask (H,W) bool: floor visible and not occluded) at ``T_world_cam``."""
        geom = self.geometry(T_world_cam)
        return self.shade(geom, T_world_cam), geom.depth_m, geom.ground_mask


def _remap(src: NDArray[np.uint8], level: int, U: NDArray[np.float32], V: NDArray[np.float32],
           wrap: bool) -> NDArray[np.float32]:
    """Bilinear samples (N,C) float32 of mip level ``level`` at level-0 coordinates.

    The atlas's levels come from cv2.pyrDown, whose texel j is centred on texel 2j of
    the level below (u_l = u_0 / 2**l); the tileable detail's from 2x2 box averages,
    centred between texels 2j and 2j+1 (u_l = (u_0 + 0.5) / 2**l - 0.5).
    """
    scale = np.float32(0.5**level)
    n = U.shape[0]
    rows = -(-n // _REMAP_ROW)
    mx = np.zeros(rows * _REMAP_ROW, np.float32)
    my = np.zeros(rows * _REMAP_ROW, np.float32)
    if wrap:
        mx[:n] = (U + np.float32(0.5)) * scale - np.float32(0.5)
        my[:n] = (V + np.float32(0.5)) * scale - np.float32(0.5)
    else:
        mx[:n] = U * scale
        my[:n] = V * scale
    border = cv2.BORDER_WRAP if wrap else cv2.BORDER_REPLICATE
    out = cv2.remap(src, mx.reshape(rows, _REMAP_ROW), my.reshape(rows, _REMAP_ROW),
                    cv2.INTER_LINEAR, borderMode=border)
    channels = 1 if src.ndim == 2 else src.shape[2]
    return out.reshape(-1, channels)[:n].astype(np.float32)


def _clip_near(pc: NDArray[np.float64], near: float) -> NDArray[np.float64]:
    """Normalized coordinates (M,2) of the part of the polygon ``pc`` (4,3, camera
    frame) in front of the plane z = near (Sutherland-Hodgman against one plane)."""
    out = []
    n = pc.shape[0]
    for i in range(n):
        p, q = pc[i], pc[(i + 1) % n]
        if p[2] > near:
            out.append(p)
        if (p[2] > near) != (q[2] > near):
            s = (near - p[2]) / (q[2] - p[2])
            out.append(p + s * (q - p))
    P = np.array(out)
    return P[:, :2] / P[:, 2:3]
