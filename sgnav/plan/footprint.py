"""Perception-space collision checking: the head's footprint, drawn into the current
image through the floor homography, against the traversable mask (pure numerics).

Flat floor: the floor is the body frame's z = 0 plane. Candidate poses are planar poses
(x_m, y_m, yaw_rad) of the body frame relative to the body frame at the current frame.
The footprint is a capsule (the simulator's head outline) or a rectangle in the body
frame (``FootprintConfig``), sampled on its outline and an interior grid; the body
follows the head (unicycle), so the head's swept footprint stands for the whole robot.

Each footprint point is classified, in this order:
- visible: in front of the camera, inside the image and within ``max_range_m`` -> its
  traversable-mask pixel;
- not visible now but seen by the previous frame (``BlindRule.PREVIOUS_FRAME`` and a
  ``PreviousFrame`` given; static obstacles assumed) -> the previous frame's pixel;
- blind: otherwise, unseen floor near the head (closer to the camera than
  ``blind_range_m``: the strip below the image's bottom edge and the near field beside
  it) -> free when it is not ahead of the current footprint's front edge (the robot
  stands there or came from there), else the image-border pixel nearest to where it
  projects (free floor at the border continues beyond it);
- unknown: everything else (beyond the top or the sides of the image, beyond range).
Points not ahead of the current head's front edge are never blocking. A pose is BLOCKED
when any point is judged not free, else UNKNOWN when any point is unknown, else FREE.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sgnav.camera import CameraModel
from sgnav.errors import PlanError
from sgnav.geometry import se3_inverse

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class PoseStatus(enum.IntEnum):
    FREE = 0
    BLOCKED = 1
    UNKNOWN = 2


class BlindRule(enum.Enum):
    """How unseen footprint points near the head are judged: the previous frame's mask
    first where it saw them, or only the current image's border."""

    PREVIOUS_FRAME = "previous_frame"
    BORDER = "border"


@dataclass(frozen=True)
class FootprintShape(enum.Enum):
    """RECTANGLE: [-rear_m, front_m] x [-width/2, width/2]. CAPSULE: every point within
    width/2 of the spine from -rear_m to front_m (the simulator's head outline)."""

    RECTANGLE = "rectangle"
    CAPSULE = "capsule"


@dataclass(frozen=True)
class FootprintConfig:
    """The head footprint in the body frame and how it is sampled.

    width_m: across (body y), centred. front_m, rear_m: the spine (or rectangle) reaches
    this far ahead of and behind the body origin (body x). shape: FootprintShape.
    margin_m: clearance added all round (0 for the robot's true outline).
    samples_across, samples_along: interior grid (>= 2 each); the outline is sampled
    as well, every ``outline_step_m``. blind_range_m: unseen floor closer than this to
    the camera (along its heading) counts as the blind near field. max_range_m:
    footprint points further than this from the camera are unknown. blind_rule: see
    the module docstring.
    """

    width_m: float = 0.051
    front_m: float = 0.035
    rear_m: float = 0.0
    shape: FootprintShape = FootprintShape.CAPSULE
    margin_m: float = 0.0
    samples_across: int = 5
    samples_along: int = 5
    outline_step_m: float = 0.008
    max_range_m: float = 2.0
    blind_range_m: float = 0.1
    blind_rule: BlindRule = BlindRule.PREVIOUS_FRAME

    def __post_init__(self) -> None:
        if self.width_m <= 0 or self.front_m + self.rear_m < 0:
            raise PlanError("the footprint must have positive width and length")
        if self.samples_across < 2 or self.samples_along < 2 or self.outline_step_m <= 0:
            raise PlanError("footprint sampling needs at least 2 points each way")

    @property
    def half_width_m(self) -> float:
        return self.width_m / 2 + self.margin_m

    def points_body(self) -> FloatArray:
        """Footprint sample points (M, 2) in the body frame (x forward, y left), metres:
        the outline and an interior grid."""
        r = self.half_width_m
        x0, x1 = -self.rear_m, self.front_m
        if self.shape is FootprintShape.RECTANGLE:
            x0, x1 = x0 - self.margin_m, x1 + self.margin_m
            n_x = max(2, int(np.ceil((x1 - x0) / self.outline_step_m)) + 1)
            n_y = max(2, int(np.ceil(2 * r / self.outline_step_m)) + 1)
            xs, ys = np.linspace(x0, x1, n_x), np.linspace(-r, r, n_y)
            outline = np.vstack([np.column_stack([xs, np.full(n_x, -r)]),
                                 np.column_stack([xs, np.full(n_x, r)]),
                                 np.column_stack([np.full(n_y, x0), ys]),
                                 np.column_stack([np.full(n_y, x1), ys])])
            gx = np.linspace(x0, x1, self.samples_along)
            gy = np.linspace(-r, r, self.samples_across)
        else:
            n_x = max(2, int(np.ceil((x1 - x0) / self.outline_step_m)) + 1)
            xs = np.linspace(x0, x1, n_x)
            n_arc = max(3, int(np.ceil(np.pi * r / self.outline_step_m)) + 1)
            a = np.linspace(-np.pi / 2, np.pi / 2, n_arc)
            outline = np.vstack([np.column_stack([xs, np.full(n_x, -r)]),
                                 np.column_stack([xs, np.full(n_x, r)]),
                                 np.column_stack([x1 + r * np.cos(a), r * np.sin(a)]),
                                 np.column_stack([x0 - r * np.cos(a), r * np.sin(a)])])
            gx = np.linspace(x0 - r, x1 + r, self.samples_along)
            gy = np.linspace(-r, r, self.samples_across)
        X, Y = np.meshgrid(gx, gy, indexing="ij")
        grid = np.column_stack([X.ravel(), Y.ravel()])
        if self.shape is FootprintShape.CAPSULE:
            along = np.clip(grid[:, 0], x0, x1)
            grid = grid[np.hypot(grid[:, 0] - along, grid[:, 1]) <= r * (1 + 1e-9)]
        return np.vstack([outline, grid])


def floor_homography(camera: CameraModel, T_body_cam: FloatArray) -> FloatArray:
    """3x3 homography from floor points (x_m, y_m, 1) in the body frame (z = 0) to ideal
    (undistorted) pixels, homogeneous: ``K [r1 r2 t]`` of ``T_cam_body``."""
    T_cam_body = se3_inverse(np.asarray(T_body_cam, dtype=float))
    M = np.column_stack([T_cam_body[:3, 0], T_cam_body[:3, 1], T_cam_body[:3, 3]])
    return camera.K @ M


def _monotonic_radius(camera: CameraModel) -> float:
    """Largest undistorted radius up to which the radial distortion is monotonic; beyond
    it distorted pixels fold back, so points there count as outside the image."""
    r = np.linspace(0.0, 5.0, 5001)
    xy = np.stack([r, np.zeros_like(r)], axis=1)
    rd = camera.distort_normalized(xy)[:, 0]
    bad = np.nonzero(np.diff(rd) <= 0)[0]
    return float(r[bad[0]]) if bad.size else float(r[-1])


@dataclass(frozen=True, eq=False)
class PreviousFrame:
    """The previous frame's traversable mask (H, W) and ``T_prevbody_body`` (4x4): the
    current body frame in the previous one."""

    traversable: BoolArray
    T_prevbody_body: FloatArray


class FootprintChecker:
    """Collision checks of candidate poses against one frame's traversable mask.

    camera: the (distorted) camera of the masks. T_body_cam: (4,4) camera in the body
    frame. The camera must look at the floor (its centre ray pointing down).
    """

    def __init__(self, camera: CameraModel, T_body_cam: FloatArray,
                 config: FootprintConfig = FootprintConfig()):
        self.camera = camera
        self.config = config
        self.T_body_cam = np.asarray(T_body_cam, dtype=float)
        if self.T_body_cam.shape != (4, 4):
            raise PlanError("T_body_cam must be 4x4")
        T_cam_body = se3_inverse(self.T_body_cam)
        self._R_cam_body = T_cam_body[:3, :3]
        self._t_cam_body = T_cam_body[:3, 3]
        self._cam_xy = self.T_body_cam[:2, 3]
        forward = self.T_body_cam[:3, 2]  # optical axis in the body frame
        self._cam_yaw = float(np.arctan2(forward[1], forward[0]))
        self._r_mono2 = _monotonic_radius(camera) ** 2
        self._points = config.points_body()
        self._bottom_m = self._bottom_distance()
        self._front_extent = config.front_m + config.width_m / 2 if (
            config.shape is FootprintShape.CAPSULE) else config.front_m

    @property
    def bottom_distance_m(self) -> float:
        """Floor distance (m, ahead of the camera) where the image's bottom edge meets the
        floor, on the image's centre column: nearer than this the floor is out of view."""
        return self._bottom_m

    # -- projection --------------------------------------------------------------------
    def project_floor(self, xy_body: FloatArray) -> tuple[FloatArray, BoolArray]:
        """Distorted pixels (..., 2) of floor points (..., 2) in the body frame, and a mask
        of the ones that are in front of the camera within the distortion's monotonic
        range (others have NaN pixels)."""
        xy = np.asarray(xy_body, dtype=float)
        P = (xy[..., 0, None] * self._R_cam_body[:, 0] + xy[..., 1, None]
             * self._R_cam_body[:, 1] + self._t_cam_body)
        z = P[..., 2]
        front = z > 1e-4
        zs = np.where(front, z, np.nan)
        n = np.stack([P[..., 0] / zs, P[..., 1] / zs], axis=-1)
        ok = front & (np.sum(n * n, axis=-1) < self._r_mono2)
        flat = n.reshape(-1, 2)
        d = self.camera.distort_normalized(np.nan_to_num(flat)).reshape(n.shape)
        K = self.camera.K
        u = K[0, 0] * d[..., 0] + K[0, 1] * d[..., 1] + K[0, 2]
        v = K[1, 1] * d[..., 1] + K[1, 2]
        uv = np.stack([u, v], axis=-1)
        uv[~ok] = np.nan
        return uv, ok

    def pixels_to_floor(self, uv: FloatArray) -> tuple[FloatArray, BoolArray]:
        """Floor points (N, 2) in the body frame seen at distorted pixels (N, 2), and a
        mask of the pixels whose ray meets the floor (below the horizon)."""
        xy = self.camera.undistort_pixels(np.asarray(uv, dtype=float).reshape(-1, 2))
        rays = np.column_stack([xy, np.ones(len(xy))]) @ self.T_body_cam[:3, :3].T
        down = rays[:, 2] < -1e-9
        lam = np.where(down, -self.T_body_cam[2, 3] / np.where(down, rays[:, 2], -1.0),
                       np.nan)
        return self.T_body_cam[:2, 3] + lam[:, None] * rays[:, :2], down

    def footprint_points(self, poses: FloatArray) -> FloatArray:
        """Footprint sample points (..., M, 2) in the current body frame of poses (..., 3)
        (x_m, y_m, yaw_rad relative to the current body frame)."""
        poses = np.asarray(poses, dtype=float)
        c = np.cos(poses[..., 2])[..., None]
        s = np.sin(poses[..., 2])[..., None]
        px, py = self._points[:, 0], self._points[:, 1]
        x = poses[..., 0, None] + c * px - s * py
        y = poses[..., 1, None] + s * px + c * py
        return np.stack([x, y], axis=-1)

    def _lookup(self, mask: BoolArray, uv: FloatArray, visible: BoolArray) -> BoolArray:
        ui = np.where(visible, np.rint(uv[..., 0]), 0).astype(np.int64)
        vi = np.where(visible, np.rint(uv[..., 1]), 0).astype(np.int64)
        return mask[vi, ui] & visible

    def _in_image(self, uv: FloatArray, ok: BoolArray) -> BoolArray:
        W, H = self.camera.width, self.camera.height
        with np.errstate(invalid="ignore"):
            return (ok & (uv[..., 0] >= -0.5) & (uv[..., 0] < W - 0.5)
                    & (uv[..., 1] >= -0.5) & (uv[..., 1] < H - 0.5))

    def _edge_free(self, mask: BoolArray, xy: FloatArray, uv: FloatArray, ok: BoolArray
                   ) -> BoolArray:
        """Free state of the image-border pixel nearest to where unseen floor points
        (..., 2) project (their pixels uv, projectable where ok); points that do not
        project (behind the image plane) take the bottom row in their direction."""
        W, H = self.camera.width, self.camera.height
        dx = xy[..., 0] - self._cam_xy[0]
        dy = xy[..., 1] - self._cam_xy[1]
        c, s = np.cos(self._cam_yaw), np.sin(self._cam_yaw)
        fwd = c * dx + s * dy
        left = -s * dx + c * dy
        # Bearing to pixel column of the ideal camera; behind the camera: the side edge.
        with np.errstate(divide="ignore", invalid="ignore"):
            u_dir = self.camera.cx - self.camera.fx * left / np.maximum(fwd, 1e-6)
        u_dir = np.where(fwd > 1e-6, u_dir, np.where(left > 0, -np.inf, np.inf))
        u = np.where(ok, uv[..., 0], np.nan_to_num(u_dir, posinf=1e9, neginf=-1e9))
        v = np.where(ok, uv[..., 1], H - 1.0)
        ui = np.rint(np.clip(np.nan_to_num(u), 0, W - 1)).astype(np.int64)
        vi = np.rint(np.clip(np.nan_to_num(v, nan=H - 1.0), 0, H - 1)).astype(np.int64)
        return mask[vi, ui]

    # -- checks --------------------------------------------------------------------------
    def check(self, poses: FloatArray, traversable: BoolArray,
              previous: PreviousFrame | None = None) -> NDArray[np.int8]:
        """PoseStatus (...,) of poses (..., 3) (x_m, y_m, yaw_rad in the current body
        frame) against the current frame's traversable mask (H, W) bool."""
        mask = self._checked_mask(traversable)
        xy = self.footprint_points(poses)  # (..., M, 2)
        uv, ok, visible = self._in_view(xy)
        free_visible = self._lookup(mask, uv, visible)
        # Unseen here: the previous frame's verdict where it saw the point; else, in the
        # blind strip, the robot's own floor or the bottom row's; else unknown.
        seen_prev, free_prev = self._previous_verdict(xy, previous)
        seen_prev &= ~visible
        on_robot = xy[..., 0] <= self._front_extent
        blind = (~visible & ~seen_prev
                 & (self._forward_of_camera(xy) < max(self._bottom_m, self.config.blind_range_m)))
        blind_free = on_robot | self._edge_free(mask, xy, uv, ok)
        blocked = ~on_robot & ((visible & ~free_visible) | (seen_prev & ~free_prev)
                               | (blind & ~blind_free))
        unknown = ~visible & ~seen_prev & ~blind
        status = np.full(blocked.shape[:-1], PoseStatus.FREE, dtype=np.int8)
        status[np.any(unknown, axis=-1)] = PoseStatus.UNKNOWN
        status[np.any(blocked, axis=-1)] = PoseStatus.BLOCKED
        return status

    def blocked_in_view(self, poses: FloatArray, traversable: BoolArray) -> BoolArray:
        """Per pose (...,) (x_m, y_m, yaw_rad in this mask's body frame): whether a
        footprint point off the robot's own floor falls on a non-traversable pixel of
        ``traversable`` (H, W). Unseen points count as free: this is the check of an
        earlier frame's mask, whose blind strip the current frame judges."""
        mask = self._checked_mask(traversable)
        xy = self.footprint_points(poses)
        uv, _, visible = self._in_view(xy)
        off_robot = xy[..., 0] > self._front_extent
        return np.any(visible & off_robot & ~self._lookup(mask, uv, visible), axis=-1)

    def _checked_mask(self, traversable: BoolArray) -> BoolArray:
        mask = np.asarray(traversable, dtype=bool)
        if mask.shape != (self.camera.height, self.camera.width):
            raise PlanError(f"traversable mask is {mask.shape[1]}x{mask.shape[0]}, the "
                            f"camera {self.camera.width}x{self.camera.height}")
        return mask

    def _in_view(self, xy: FloatArray) -> tuple[FloatArray, BoolArray, BoolArray]:
        """Pixels and projectable mask of floor points (..., 2) (``project_floor``), and
        which of them this frame sees: inside the image, within ``max_range_m``."""
        uv, ok = self.project_floor(xy)
        visible = self._in_image(uv, ok)
        visible &= (np.hypot(xy[..., 0] - self._cam_xy[0], xy[..., 1] - self._cam_xy[1])
                    <= self.config.max_range_m)
        return uv, ok, visible

    def _forward_of_camera(self, xy: FloatArray) -> FloatArray:
        c, s = np.cos(self._cam_yaw), np.sin(self._cam_yaw)
        return c * (xy[..., 0] - self._cam_xy[0]) + s * (xy[..., 1] - self._cam_xy[1])

    def _bottom_distance(self) -> float:
        """Floor distance (m, ahead of the camera) where the image's bottom edge meets
        the floor, on the image's centre column."""
        v = self.camera.height - 0.5
        xy = self.camera.undistort_pixels(np.array([[self.camera.cx, v]]))[0]
        ray_body = self.T_body_cam[:3, :3] @ np.array([xy[0], xy[1], 1.0])
        if ray_body[2] >= 0:
            raise PlanError("the camera's bottom edge does not see the floor")
        lam = -self.T_body_cam[2, 3] / ray_body[2]
        return float(lam * np.hypot(ray_body[0], ray_body[1]))

    def _previous_verdict(self, xy: FloatArray, previous: PreviousFrame | None
                          ) -> tuple[BoolArray, BoolArray]:
        """(seen, free) of floor points (..., 2) in the previous frame's mask."""
        none = np.zeros(xy.shape[:-1], dtype=bool)
        if previous is None or self.config.blind_rule is not BlindRule.PREVIOUS_FRAME:
            return none, none
        T = np.asarray(previous.T_prevbody_body, dtype=float)
        xp = T[0, 0] * xy[..., 0] + T[0, 1] * xy[..., 1] + T[0, 3]
        yp = T[1, 0] * xy[..., 0] + T[1, 1] * xy[..., 1] + T[1, 3]
        uvp, okp = self.project_floor(np.stack([xp, yp], axis=-1))
        seen = self._in_image(uvp, okp)
        return seen, self._lookup(np.asarray(previous.traversable, dtype=bool), uvp, seen)
