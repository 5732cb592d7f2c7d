"""The localizer's settings: one frozen dataclass per component, one line per field.

``LocalizerConfig`` holds the sections; ``nested_from_flat`` reads the flat field names
run logs' meta.json states (``localization.localizer``, as importers write it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from sgnav.backend.smoother import BackendConfig
from sgnav.frontend.motion_prior import PriorConfig
from sgnav.frontend.pose_refine import RefineConfig
from sgnav.frontend.triangulation import TriangulationChecks
from sgnav.frontend.two_view import TwoViewConfig
from sgnav.localization.floor_plane import FloorFitConfig


class FloorFrame(Enum):
    WORLD = "world"  # the floor is the world's z = 0 (a flat floor: the simulator, rooms)
    KEYFRAME = "keyframe"  # the floor is z = 0 of the body that sees it (roads that climb)


@dataclass(frozen=True)
class OdometryConfig:
    """The odometry in the graph: between-factors and their self-calibration."""

    use_factors: bool = True  # odometry between-factors from keyframe to keyframe
    calibrate_speed_scale: bool = True  # estimate the speed scale (true / commanded)
    calibrate_turn_bias: bool = True  # estimate the turn-rate bias (rad/s)
    block_keyframes: int = 20  # keyframes sharing one scale and one bias variable
    scale_prior_sigma: float = 0.2  # prior sigma of each block's scale, around 1
    scale_walk_sigma: float = 0.01  # random-walk sigma of the scale between blocks
    bias_prior_sigma_rps: float = 0.01  # prior sigma of each block's bias, around 0 (rad/s)
    bias_walk_sigma_rps: float = 0.0005  # random-walk sigma of the bias between blocks


@dataclass(frozen=True)
class TrackingConfig:
    """Tracking a frame against the local map."""

    min_inliers: int = 10  # pose-refinement inliers for a tracked frame (imports: 15)
    local_map_keyframes: int = 8  # the local map: landmarks of this many latest keyframes
    max_match_distance: int = 64  # descriptor (Hamming) limit of the guided matching
    prior: PriorConfig = field(default_factory=PriorConfig)  # windows for 640 px wide images
    refine: RefineConfig = field(default_factory=RefineConfig)  # the pose refinement
    # the camera's roll and pitch spread is measured over this many latest tracked frames
    # (a head that wobbles beyond the odometry's stated noise); 0: the stated noise only
    tilt_window: int = 20
    tilt_min_frames: int = 2  # measured frames (manoeuvre or tracked) before the spread is used


@dataclass(frozen=True)
class KeyframeConfig:
    """When a tracked frame becomes a keyframe (any of these)."""

    min_translation_m: float = 0.01  # moved this far from the last keyframe
    min_rotation_rad: float = float(np.deg2rad(2.0))  # or turned this far
    tracked_ratio: float = 0.8  # or tracked fewer than this fraction of the local map
    max_gap: int = 3  # or this many frames since the last keyframe


@dataclass(frozen=True)
class MappingConfig:
    """New landmarks and culling."""

    triangulate_with: int = 3  # previous keyframes searched for new landmarks
    new_landmark_distance: int = 50  # descriptor (Hamming) limit for new landmarks
    epipolar_px: float = 2.0  # epipolar gate of new landmarks' matches (px)
    cull_min_found_ratio: float = 0.25  # culled when found in fewer of its predicted views
    cull_min_visible: int = 4  # predicted views before a landmark may be culled
    triangulation: TriangulationChecks = field(default_factory=TriangulationChecks)


@dataclass(frozen=True)
class PlanarConfig:
    """The body on a planar floor: height and tilt priors per keyframe."""

    sigma_z_m: float | None = 0.001  # height prior sigma (m); None: no planar priors
    sigma_tilt_rad: float = 0.005  # roll and pitch prior sigma (rad)
    gauge_level_free: bool = True  # first keyframe's height and tilt from the planar priors


@dataclass(frozen=True)
class FloorConfig:
    """The floor prior: a height prior on new landmarks near the floor."""

    enabled: bool = True  # floor priors on new landmarks in the floor band
    band_m: float = 0.004  # landmarks within this height of the floor get a prior (m)
    sigma_m: float = 0.003  # the prior's height sigma (m)
    frame: FloorFrame = FloorFrame.WORLD  # whose z = 0 the floor is
    max_distance_m: float | None = 0.3  # no prior beyond this horizontal distance (m)
    angle_sigma_rad: float = 0.0  # sigma growth with distance: hypot(sigma_m, d * this)
    fit_plane: bool = False  # floor = inliers of a plane fitted to the local map, not the band
    fit: FloorFitConfig = field(default_factory=FloorFitConfig)  # that plane fit
    plane_sigma_frac: float = 0.0  # a fitted plane's own distance error (of the height; 0: none)
    max_scale_disagreement: float = 0.15  # floor and odometry scales may differ this much
    min_fits: int = 10  # fitted floors needed before the two scales are compared


@dataclass(frozen=True)
class InitConfig:
    """The map's start: the known head manoeuvre, else the two-view initialization."""

    # the images correct the manoeuvre's known rotation when they disagree with it by
    # more than this many of its stated sigmas (0: the known motion as stated)
    known_rotation_check_sigmas: float = 3.0
    known_rotation_max_rad: float = 0.2  # a larger disagreement is a bad fit: not taken

    two_view: TwoViewConfig = field(default_factory=TwoViewConfig)  # two-view geometry
    two_view_max_frames: int = 10  # frames tried before odometry-only keyframes start
    restart_after_lost: int = 3  # no odometry: frames lost in a row before a new two-view start


@dataclass(frozen=True)
class ReassociationConfig:
    """The batch solve's re-association of every keyframe with the map's landmarks."""

    passes: int = 5  # passes at most (each followed by a solve); 0: none
    min_fraction: float = 0.01  # passes go on while one finds this fraction of observations
    px: float = 3.0  # search radius around the projected landmark (px)
    distance: int = 40  # descriptor (Hamming) limit
    max_angle_rad: float = float(np.deg2rad(30.0))  # view angle limit from the creating view
    max_distance_ratio: float = 1.6  # view distance ratio limit to the creating view
    merge_fraction: float = 0.05  # merged landmarks lie within this fraction of the distance
    max_distance_m: float | None = None  # only landmarks this near the keyframe (m; None: all)


@dataclass(frozen=True)
class LocalizerConfig:
    """The localizer's components' settings."""

    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    keyframes: KeyframeConfig = field(default_factory=KeyframeConfig)
    mapping: MappingConfig = field(default_factory=MappingConfig)
    planar: PlanarConfig = field(default_factory=PlanarConfig)
    floor: FloorConfig = field(default_factory=FloorConfig)
    initialization: InitConfig = field(default_factory=InitConfig)
    reassociation: ReassociationConfig = field(default_factory=ReassociationConfig)
    backend: BackendConfig = field(default_factory=BackendConfig)


# meta.json's flat names (``localization.localizer``) -> (section, field).
_FLAT_NAMES: dict[str, tuple[str, ...]] = {
    "use_odometry_factors": ("odometry", "use_factors"),
    "calibrate_speed_scale": ("odometry", "calibrate_speed_scale"),
    "scale_block_keyframes": ("odometry", "block_keyframes"),
    "scale_prior_sigma": ("odometry", "scale_prior_sigma"),
    "scale_walk_sigma": ("odometry", "scale_walk_sigma"),
    "calibrate_turn_bias": ("odometry", "calibrate_turn_bias"),
    "bias_prior_sigma_rps": ("odometry", "bias_prior_sigma_rps"),
    "bias_walk_sigma_rps": ("odometry", "bias_walk_sigma_rps"),
    "min_inliers": ("tracking", "min_inliers"),
    "local_map_keyframes": ("tracking", "local_map_keyframes"),
    "max_match_distance": ("tracking", "max_match_distance"),
    "prior": ("tracking", "prior"),
    "refine": ("tracking", "refine"),
    "keyframe_min_translation_m": ("keyframes", "min_translation_m"),
    "keyframe_min_rotation_rad": ("keyframes", "min_rotation_rad"),
    "keyframe_tracked_ratio": ("keyframes", "tracked_ratio"),
    "keyframe_max_gap": ("keyframes", "max_gap"),
    "triangulate_with": ("mapping", "triangulate_with"),
    "new_landmark_distance": ("mapping", "new_landmark_distance"),
    "epipolar_px": ("mapping", "epipolar_px"),
    "cull_min_found_ratio": ("mapping", "cull_min_found_ratio"),
    "cull_min_visible": ("mapping", "cull_min_visible"),
    "triangulation": ("mapping", "triangulation"),
    "planar_sigma_z_m": ("planar", "sigma_z_m"),
    "planar_sigma_tilt_rad": ("planar", "sigma_tilt_rad"),
    "gauge_level_free": ("planar", "gauge_level_free"),
    "floor_prior": ("floor", "enabled"),
    "floor_band_m": ("floor", "band_m"),
    "floor_sigma_m": ("floor", "sigma_m"),
    "floor_frame": ("floor", "frame"),
    "floor_max_distance_m": ("floor", "max_distance_m"),
    "floor_angle_sigma_rad": ("floor", "angle_sigma_rad"),
    "two_view": ("initialization", "two_view"),
    "two_view_max_frames": ("initialization", "two_view_max_frames"),
    "reassociate_passes": ("reassociation", "passes"),
    "reassociate_min_fraction": ("reassociation", "min_fraction"),
    "reassociate_px": ("reassociation", "px"),
    "reassociate_distance": ("reassociation", "distance"),
    "reassociate_max_angle_rad": ("reassociation", "max_angle_rad"),
    "reassociate_max_distance_ratio": ("reassociation", "max_distance_ratio"),
    "reassociate_merge_fraction": ("reassociation", "merge_fraction"),
}


def nested_from_flat(mapping: dict[str, Any]) -> dict[str, Any]:
    """``mapping`` of LocalizerConfig settings with meta.json's flat names (``floor_band_m``,
    ``prior``, ...) moved to their sections (``floor.band_m``, ``tracking.prior``); other
    keys (sections, unknown names) are kept as they are."""
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        if key not in _FLAT_NAMES:
            both = isinstance(out.get(key), dict) and isinstance(value, dict)
            out[key] = {**out[key], **value} if both else value
            continue
        section, name = _FLAT_NAMES[key]
        node = out.setdefault(section, {})
        if isinstance(node, dict):
            node[name] = value
    return out
