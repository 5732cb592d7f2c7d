"""The settings of a localization run, in one place: the user's (``BatchConfig``, from a
YAML file and ``--set`` assignments), what the run's meta.json states for its source,
and what follows from both (``run_settings``).

The YAML layout: a section ``batch`` (BatchConfig's own fields), ``orb`` (OrbConfig),
and one section per localizer component (LocalizerConfig's fields: ``odometry``,
``tracking``, ``keyframes``, ``mapping``, ``planar``, ``floor``, ``initialization``,
``reassociation``, ``backend``). ``sgnav config show`` prints the same layout with the
derived values and the ``odometry_noise`` the run's odometry factors use.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, fields, replace
from enum import Enum
from pathlib import Path
from typing import Any

import yaml

from sgnav.backend.odometry import OdometryNoise
from sgnav.camera import CameraModel
from sgnav.errors import ConfigError, RunLogError
from sgnav.frontend.features import OrbConfig
from sgnav.gait.map import GaitMap, gait_from_dict
from sgnav.io.config import dataclass_from_mapping, merged_mappings, plain_mapping
from sgnav.io.prefetch import PrefetchWorker
from sgnav.io.runlog import RunLog, RunMeta
from sgnav.localization.config import LocalizerConfig, nested_from_flat
from sgnav.localization.inputs import OdometrySource

log = logging.getLogger(__name__)


class Solver(Enum):
    ISAM2 = "isam2"  # the online solution
    BATCH = "batch"  # then Levenberg-Marquardt over the whole graph


@dataclass(frozen=True)
class BatchConfig:
    """The user's settings of a localization run (``sgnav batch``, and the estimator of
    ``sgnav navigate``)."""

    odometry: OdometrySource = OdometrySource.GAIT  # odometry factors, or none (ablation)
    solver: Solver = Solver.ISAM2  # the online solution, or a batch solve after it
    rerun_path: Path | None = None  # write a Rerun recording here
    orb: OrbConfig = field(default_factory=OrbConfig)  # the ORB front end
    localizer: LocalizerConfig = field(default_factory=LocalizerConfig)  # the estimator
    odometry_speed_frac_std: float = 0.05  # external odometry's speed noise (fraction)
    odometry_yaw_rate_frac_std: float = 0.1  # external odometry's turn-rate noise (fraction)
    odometry_yaw_rate_std_rps: float = 0.01  # external odometry's turn-rate noise (rad/s)
    capture_jitter_rot_rad: float = 0.002  # camera-on-body scatter per capture (rad, per axis)
    capture_jitter_trans_m: float = 0.0005  # camera-on-body scatter per capture (m, per axis)
    floor_prior: bool = True  # off: no floor prior, whatever the run states (ablation)
    floor_auto_off: bool = True  # floor and odometry disagree on the scale: again without floor
    odometry_calibration: bool = True  # off: no odometry self-calibration (ablation)
    prefetch: PrefetchWorker = PrefetchWorker.PROCESS  # where frames are decoded ahead
    prefetch_frames: int = 2  # frames decoded ahead at most
    # The ORB and localizer keys the user stated (config_from_mapping): they win over
    # what a run's meta.json states, which wins over ``orb`` and ``localizer``.
    stated: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)


@dataclass(frozen=True)
class RunSource:
    """What a run's records give the estimator: its gait map (None: none), whether its
    odometry comes from ``odometry`` records, whether it has a known initial motion."""

    gait: GaitMap | None
    odometry_records: bool
    init_motion: bool

    @classmethod
    def of(cls, run: RunLog) -> RunSource:
        gait = gait_from_dict(run.meta.gait) if run.meta.gait else None
        return cls(gait, bool(run.of_kind("odometry")), bool(run.of_kind("init_motion")))


@dataclass(frozen=True)
class RunSettings:
    """The settings a run is localized with: the ORB extractor's, the localizer's and
    the odometry factors' noise."""

    orb: OrbConfig
    localizer: LocalizerConfig
    odometry_noise: OdometryNoise


def run_settings(meta: RunMeta, source: RunSource, config: BatchConfig,
                 where: Path | None = None) -> RunSettings:
    """The settings for a run with ``meta`` (its meta.json at ``where``) and ``source``:
    ``config``'s, with what meta.json states under ``localization`` (``orb``,
    ``localizer``, ``odometry_noise``), then ``config``'s ablation switches, then what
    follows: no speed-scale calibration where it is not observable, the back end's
    per-level pixel sigma from the ORB pyramid, the motion prior's pixel windows
    scaled to the image width. Raises RunLogError naming a bad meta.json key."""
    stated = _stated_localization(meta, where)
    orb = _updated(config.orb, stated.get("orb"), where, "localization.orb.")
    cfg = _updated(config.localizer, stated.get("localizer"), where,
                   "localization.localizer.", nested_from_flat)
    if "orb" in config.stated:
        orb = dataclass_from_mapping(OrbConfig, config.stated["orb"], None, "orb.", base=orb)
    user = {k: v for k, v in config.stated.items() if k in _COMPONENTS}
    if user:
        cfg = dataclass_from_mapping(LocalizerConfig, user, None, "", base=cfg)
    if not config.floor_prior:
        cfg = replace(cfg, floor=replace(cfg.floor, enabled=False))
    if not config.odometry_calibration:
        cfg = replace(cfg, odometry=replace(cfg.odometry, calibrate_speed_scale=False,
                                            calibrate_turn_bias=False))
    if config.odometry is OdometrySource.NONE or (source.gait is None
                                                  and not source.odometry_records):
        # (a run with neither a gait map nor odometry records is monocular footage: the
        # two-view start must not wait for an odometry that never comes)
        cfg = replace(cfg, odometry=replace(cfg.odometry, use_factors=False))
    if cfg.odometry.calibrate_speed_scale and not cfg.floor.enabled and not source.init_motion:
        # Nothing metric but the odometry itself: its speed scale is not observable (a
        # free scale variable lets the map shrink), so it is fused as stated. The turn
        # bias stays calibrated: rotation is observed by the camera at any scale.
        log.warning("no floor prior and no known initial motion: the odometry's speed "
                    "scale is not observable and is not calibrated")
        cfg = replace(cfg, odometry=replace(cfg.odometry, calibrate_speed_scale=False))
    if cfg.backend.level_sigma_factor is not None:
        cfg = replace(cfg, backend=replace(cfg.backend, level_sigma_factor=orb.scale_factor))
    cfg = _scaled_to_image(cfg, meta.camera)
    noise = odometry_noise(source, config, stated.get("odometry_noise"), where)
    return RunSettings(orb, cfg, noise)


def _scaled_to_image(cfg: LocalizerConfig, camera: CameraModel) -> LocalizerConfig:
    """``cfg`` with the motion prior's pixel windows (stated for 640 px wide images)
    scaled to ``camera``'s width."""
    if camera.width == 640:
        return cfg
    k = camera.width / 640.0
    p = cfg.tracking.prior
    prior = replace(p, base_px=p.base_px * k, min_px=p.min_px * k, max_px=p.max_px * k)
    return replace(cfg, tracking=replace(cfg.tracking, prior=prior))


def odometry_noise(source: RunSource, config: BatchConfig,
                   stated: dict[str, Any] | None = None, where: Path | None = None
                   ) -> OdometryNoise:
    """Odometry noise: for gait odometry, the gait map's per-cycle spreads plus
    fractional terms for what a linear gait map does not model (surface-dependent
    speed, turn-rate gain) and the camera's capture jitter; for external odometry
    records, the configured fractions. What the run states (``localization.
    odometry_noise`` in meta.json at ``where``, OdometryNoise's fields) replaces those
    fields; a bad one is a RunLogError naming it."""
    base = OdometryNoise(speed_std_mps=0.0, yaw_rate_std_rps=config.odometry_yaw_rate_std_rps,
                         speed_frac_std=config.odometry_speed_frac_std,
                         yaw_rate_frac_std=config.odometry_yaw_rate_frac_std)
    gait = source.gait
    if gait is not None and not source.odometry_records:
        base = replace(base, speed_std_mps=gait.speed_std_mps,
                       yaw_rate_std_rps=max(gait.residual_std_rps, 1e-4),
                       capture_jitter_rot_rad=config.capture_jitter_rot_rad,
                       capture_jitter_trans_m=config.capture_jitter_trans_m)
    return _updated(base, stated, where, "localization.odometry_noise.")


def _stated_localization(meta: RunMeta, where: Path | None) -> dict[str, Any]:
    """meta.json's ``localization`` object (empty if none), its keys checked."""
    loc = meta.extra.get("localization")
    if loc is None:
        return {}
    if not isinstance(loc, dict):
        raise RunLogError("localization must be a JSON object", where)
    unknown = sorted(k for k in loc if k not in ("localizer", "odometry_noise", "orb", "note"))
    if unknown:
        raise RunLogError(f"unknown key localization.{unknown[0]}", where)
    for key in ("localizer", "odometry_noise", "orb"):
        if key in loc and not isinstance(loc[key], dict):
            raise RunLogError(f"localization.{key} must be a JSON object", where)
    return loc


def _updated(instance: Any, stated: dict[str, Any] | None, where: Path | None, prefix: str,
             translate: Any = None) -> Any:
    """``instance`` with what meta.json states (``stated``, a mapping or None) applied;
    a bad key or value is a RunLogError naming it."""
    if stated is None:
        return instance
    try:
        return dataclass_from_mapping(type(instance), translate(stated) if translate else stated,
                                      where, prefix, base=instance)
    except ConfigError as err:
        raise RunLogError(err.message, where) from None


# -- the YAML layout ---------------------------------------------------------------------
_COMPONENTS = tuple(f.name for f in fields(LocalizerConfig))
_OWN = tuple(f.name for f in fields(BatchConfig)
             if f.name not in ("orb", "localizer", "stated"))


def config_from_mapping(mapping: dict[str, Any], base: BatchConfig | None = None,
                        path: str | Path | None = None) -> BatchConfig:
    """``base`` (default: the defaults) with the settings of ``mapping`` (the YAML
    layout: sections ``batch``, ``orb`` and the localizer's components). Raises
    ConfigError naming an unknown or bad key (dotted) and ``path``."""
    base = base or BatchConfig()
    known = ("batch", "orb", *_COMPONENTS)
    unknown = sorted(str(k) for k in mapping if k not in known)
    if unknown:
        raise ConfigError(f"unknown key {unknown[0]} (known: {', '.join(sorted(known))})", path)
    own = mapping.get("batch") or {}
    if not isinstance(own, dict):
        raise ConfigError("batch: expected a mapping", path)
    wrong = sorted(str(k) for k in own if k not in _OWN)
    if wrong:
        raise ConfigError(f"unknown key batch.{wrong[0]} (known: {', '.join(sorted(_OWN))})",
                          path)
    config = dataclass_from_mapping(BatchConfig, own, path, "batch.", base=base)
    if "orb" in mapping:
        config = replace(config, orb=dataclass_from_mapping(OrbConfig, mapping["orb"], path,
                                                            "orb.", base=config.orb))
    components = {k: v for k, v in mapping.items() if k in _COMPONENTS}
    if components:
        config = replace(config, localizer=dataclass_from_mapping(
            LocalizerConfig, components, path, "", base=config.localizer))
    user = {k: v for k, v in mapping.items() if k == "orb" or k in _COMPONENTS}
    return replace(config, stated=merged_mappings(config.stated, user))


def settings_mapping(config: BatchConfig, settings: RunSettings) -> dict[str, Any]:
    """The YAML layout of a run's settings: ``config``'s own fields under ``batch``,
    the derived ORB and localizer settings, and the odometry noise."""
    own = {name: plain_mapping(getattr(config, name)) for name in _OWN}
    localizer = plain_mapping(settings.localizer)
    return {"batch": own, "orb": plain_mapping(settings.orb), **localizer,
            "odometry_noise": plain_mapping(settings.odometry_noise)}


def show_settings(run: RunLog, config: BatchConfig) -> str:
    """The settings (YAML text, the layout of ``settings_mapping``) a batch of ``run``
    with ``config`` would use."""
    settings = run_settings(run.meta, RunSource.of(run), config, run.run_dir / "meta.json")
    return yaml.safe_dump(settings_mapping(config, settings), sort_keys=False)
