"""Floor priors on new landmarks: which of them are floor, the factor that holds each to
the floor, and the evidence the floor gave (report.json ``floor_evidence``).

Two ways to decide floor membership (``FloorConfig.fit_plane``): a band around the
nominal floor (z = 0 of the world or of the keyframe's body), which suits a level
camera over a flat floor; or the inliers of a plane fitted robustly to the local map in
the keyframe's camera frame (``fit_floor``), for a mount whose pitch and height are
not exactly known and a road that climbs and banks. A fitted plane's normal is kept in
the prior, and its distance below the camera in map units against the mount's height
in metres is the floor's own measure of the map's scale.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sgnav.backend.smoother import Smoother
from sgnav.geometry import transform_points
from sgnav.localization.config import FloorConfig, FloorFrame, LocalizerConfig
from sgnav.localization.floor_plane import FloorFit, fit_floor
from sgnav.localization.state import FloatArray, Rig


@dataclass(frozen=True)
class FloorSample:
    """A floor fitted at keyframe ``kf`` (one per new-landmark batch, a few a keyframe):
    how many map points were inliers, the normal's angle to the mount's (deg), and the
    floor's distance below the camera over the mount's camera height (1 for a metric
    map)."""

    kf: int
    inliers: int
    tilt_deg: float
    scale_ratio: float


@dataclass
class FloorEvidence:
    """The floors found (one sample per fit that found one) and the fits tried."""

    tried: int = 0
    samples: list[FloorSample] = field(default_factory=list)

    def summary(self) -> dict[str, object]:
        """report.json's ``floor_evidence``: counts and the spread of tilt and scale ratio."""
        out: dict[str, object] = {"fits_tried": self.tried,
                                  "floors_found": len(self.samples)}
        if self.samples:
            inl = np.array([s.inliers for s in self.samples], dtype=float)
            tilt = np.array([s.tilt_deg for s in self.samples])
            ratio = np.array([s.scale_ratio for s in self.samples])
            out.update({
                "inliers_median": float(np.median(inl)),
                "tilt_deg_median": float(np.median(tilt)),
                "scale_ratio_median": float(np.median(ratio)),
                "scale_ratio_p16_p84": [float(np.percentile(ratio, 16)),
                                        float(np.percentile(ratio, 84))],
            })
        return out


@dataclass(frozen=True)
class FloorPlan:
    """The floor priors of a keyframe's new landmarks: each one's sigma (m; 0 for none),
    and the fitted plane in the keyframe's body frame (None: the nominal floor)."""

    kf: int
    sigma_m: FloatArray
    normal_body: FloatArray | None = None
    offset_m: float = 0.0


class FloorPriors:
    """Decides which new landmarks are floor and adds their priors to the smoother."""

    def __init__(self, rig: Rig, config: LocalizerConfig, smoother: Smoother):
        self._rig, self._config, self._smoother = rig, config, smoother
        self.evidence = FloorEvidence()
        R_cam_body = rig.T_cam_body[:3, :3]
        # the mount's floor normal (camera to floor) and the direction of travel, in the
        # camera frame: body z is up, body x is ahead
        self._down_cam = R_cam_body @ np.array([0.0, 0.0, -1.0])
        self._ahead_cam = R_cam_body @ np.array([1.0, 0.0, 0.0])
        self._height_m = float(rig.T_body_cam[2, 3])

    def plan(self, kf: int, pts_world: FloatArray, T_world_body: FloatArray,
             map_world: FloatArray) -> FloorPlan:
        """Which new landmarks at ``pts_world`` (N,3), made at keyframe ``kf`` (pose
        ``T_world_body``), are floor and on which plane; ``map_world`` (M,3): the local
        map's other points, which the plane fit also uses."""
        sigma = self._sigmas(pts_world, T_world_body)
        if not self._config.floor.fit_plane:
            return FloorPlan(kf, sigma)
        fit = self._fit(kf, np.vstack([map_world, pts_world]), T_world_body)
        if fit is None:
            return FloorPlan(kf, np.zeros_like(sigma))
        normal_body, offset_m = self._plane_in_body(fit)
        on_plane = fit.inliers[len(map_world):]
        return FloorPlan(kf, np.where(on_plane, self._shared_error(sigma, on_plane), 0.0),
                         normal_body, offset_m)

    def add(self, plan: FloorPlan, i: int, lm: int, p_world: FloatArray) -> None:
        """The floor prior of the plan's ``i``-th landmark ``lm`` at ``p_world`` (3,), if
        it has one."""
        sigma = float(plan.sigma_m[i])
        if sigma <= 0:
            return
        if plan.normal_body is not None:
            self._smoother.add_floor_prior_in_keyframe(lm, plan.kf, sigma,
                                                       normal_body=plan.normal_body,
                                                       offset_m=plan.offset_m)
        elif self._config.floor.frame is FloorFrame.WORLD:
            self._smoother.add_floor_prior(lm, p_world, sigma)
        else:
            self._smoother.add_floor_prior_in_keyframe(lm, plan.kf, sigma)

    def _shared_error(self, sigma: FloatArray, on_plane: FloatArray) -> FloatArray:
        """``sigma`` (N,) of the points on one fitted plane widened by the plane's own
        error, which they all share: n points then weigh as one height measurement of
        sigma ``plane_sigma_frac`` of the height, not n independent ones (a road's
        camber and the car's pitch move the whole plane, not a point)."""
        shared_m = self._config.floor.plane_sigma_frac * self._height_m
        if shared_m <= 0.0:
            return sigma
        return np.sqrt(sigma ** 2 + np.count_nonzero(on_plane) * shared_m ** 2)

    def _sigmas(self, p_world: FloatArray, T_world_body: FloatArray) -> FloatArray:
        """(N,) floor-prior sigma (m) of new landmarks at ``p_world`` (N,3), seen from a
        keyframe at ``T_world_body``; 0 for those out of reach (no prior), and with the
        nominal floor, for those outside its band."""
        cfg = self._config.floor
        p_body = transform_points(np.linalg.inv(T_world_body), p_world)
        if cfg.fit_plane:
            sel = np.ones(len(p_world), dtype=bool)
        elif cfg.frame is FloorFrame.WORLD:
            sel = np.abs(p_world[:, 2]) < cfg.band_m
        else:
            sel = np.abs(p_body[:, 2]) < cfg.band_m
        if cfg.max_distance_m is not None:
            sel &= np.hypot(p_body[:, 0], p_body[:, 1]) <= cfg.max_distance_m
        sigma = np.hypot(cfg.sigma_m, cfg.angle_sigma_rad * np.linalg.norm(
            p_body - self._rig.T_body_cam[:3, 3], axis=1))
        return np.where(sel, sigma, 0.0)

    def _fit(self, kf: int, p_world: FloatArray, T_world_body: FloatArray) -> FloorFit | None:
        """The floor fitted to ``p_world`` (N,3) in keyframe ``kf``'s camera frame, kept
        as evidence."""
        T_cam_world = self._rig.T_cam_body @ np.linalg.inv(T_world_body)
        self.evidence.tried += 1
        fit = fit_floor(transform_points(T_cam_world, p_world), self._down_cam,
                        self._ahead_cam, self._config.floor.fit, seed=kf)
        if fit is not None:
            self.evidence.samples.append(FloorSample(
                kf, int(np.count_nonzero(fit.inliers)),
                float(np.degrees(fit.tilt_rad(self._down_cam))),
                fit.distance / self._height_m))
        return fit

    def _plane_in_body(self, fit: FloorFit) -> tuple[FloatArray, float]:
        """The fitted floor in the keyframe's body frame at metric scale: unit normal up
        and offset (m) with n . p_body = offset, the camera the mount's height above it
        (the fitted distance says only the map's scale, not the floor's)."""
        R_body_cam, t_body_cam = self._rig.T_body_cam[:3, :3], self._rig.T_body_cam[:3, 3]
        up_body = -(R_body_cam @ fit.normal_cam)
        return up_body, float(up_body @ t_body_cam - self._height_m)


def scale_disagreement(floor: dict[str, object], odometry_map_ratio: float | None,
                       config: FloorConfig) -> str | None:
    """Why the floor's and the odometry's measures of the map's scale disagree (the
    fitted floors' median distance over the mount's height against the map's path over
    the odometry's), or None when they agree within ``max_scale_disagreement`` or there
    is too little of either to compare."""
    fits = floor.get("floors_found", 0)
    if odometry_map_ratio is None or not isinstance(fits, int) or fits < config.min_fits:
        return None
    ratio = floor["scale_ratio_median"]
    assert isinstance(ratio, float)
    if abs(ratio / odometry_map_ratio - 1.0) <= config.max_scale_disagreement:
        return None
    return (f"the floor puts the map at {ratio:.3f} of metric and the odometry at "
            f"{odometry_map_ratio:.3f} (over {fits} fitted floors)")
