"""A run's settings: `--config FILE.yaml` and `--set KEY=VALUE` (dotted keys, YAML
values), what the run's meta.json states, what follows from the run (image width, the
ORB pyramid, its odometry source), and `sgnav config show`."""

from __future__ import annotations

import json

import pytest
import yaml

from sgnav.errors import ConfigError
from sgnav.io.config import dataclass_from_mapping, mapping_from_assignments
from sgnav.localization.config import FloorFrame, LocalizerConfig
from sgnav.run_settings import BatchConfig, Solver, config_from_mapping

SECTIONS = ["batch", "orb", "odometry", "tracking", "keyframes", "mapping", "planar", "floor",
            "initialization", "reassociation", "backend", "odometry_noise"]


def _without_gait(run_dir):
    """The run without its (partial) gait map: its odometry is its odometry records."""
    meta_path = run_dir / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta.pop("gait", None)
    meta_path.write_text(json.dumps(meta))
    return run_dir


@pytest.fixture
def run_dir(tmp_path, make_run_log):
    """A 64x48 run with odometry records and a known initial motion."""
    return _without_gait(make_run_log(tmp_path / "run", frames=3).run_dir)


def _show(run_cli, *argv) -> dict:
    r = run_cli("config", "show", *argv)
    assert r.code == 0, r.err
    return yaml.safe_load(r.out)


def test_config_show_prints_the_derived_settings(run_cli, run_dir):
    shown = _show(run_cli, run_dir)
    assert list(shown) == SECTIONS
    default = LocalizerConfig()
    # the motion prior's pixel windows, stated for 640 px, scaled to the 64 px image
    assert shown["tracking"]["prior"]["base_px"] == pytest.approx(
        default.tracking.prior.base_px * 64 / 640, rel=1e-12)
    assert shown["backend"]["level_sigma_factor"] == shown["orb"]["scale_factor"] == 1.2
    # odometry records: the configured fractions, no gait-map spread or capture jitter
    assert shown["odometry_noise"]["speed_std_mps"] == 0.0
    assert shown["odometry_noise"]["capture_jitter_trans_m"] == 0.0
    assert shown["batch"]["solver"] == "isam2" and shown["floor"]["frame"] == "world"


def test_set_takes_dotted_keys_enum_values_and_changes_what_is_derived(run_cli, run_dir):
    shown = _show(run_cli, run_dir, "--set", "floor.frame=keyframe", "--set",
                  "orb.scale_factor=1.5", "--set", "tracking.prior.base_px=10",
                  "--set", "batch.solver=batch")
    assert shown["floor"]["frame"] == "keyframe"
    assert shown["orb"]["scale_factor"] == 1.5
    assert shown["backend"]["level_sigma_factor"] == 1.5  # follows the ORB pyramid
    assert shown["tracking"]["prior"]["base_px"] == pytest.approx(1.0, rel=1e-12)
    assert shown["batch"]["solver"] == "batch"


def test_config_file_then_set(run_cli, run_dir, tmp_path):
    path = tmp_path / "settings.yaml"
    path.write_text("batch:\n  odometry_calibration: false\nfloor:\n  band_m: 0.01\n"
                    "  sigma_m: 0.002\n")
    shown = _show(run_cli, run_dir, "--config", path, "--set", "floor.band_m=0.02")
    assert shown["floor"]["band_m"] == 0.02 and shown["floor"]["sigma_m"] == 0.002
    assert not shown["odometry"]["calibrate_speed_scale"]
    assert not shown["odometry"]["calibrate_turn_bias"]
    assert shown["floor"]["max_distance_m"] == LocalizerConfig().floor.max_distance_m


def test_no_floor_prior_without_init_motion_turns_scale_calibration_off(
        run_cli, tmp_path, make_run_log):
    with_init = _without_gait(make_run_log(tmp_path / "a", frames=3).run_dir)
    assert _show(run_cli, with_init, "--set", "floor.enabled=false")["odometry"][
        "calibrate_speed_scale"]
    no_init = _without_gait(make_run_log(tmp_path / "b", frames=1).run_dir)  # no init motion
    shown = _show(run_cli, no_init, "--set", "batch.floor_prior=false")
    assert not shown["floor"]["enabled"]
    assert not shown["odometry"]["calibrate_speed_scale"]
    assert shown["odometry"]["calibrate_turn_bias"]


def test_a_run_with_neither_gait_nor_odometry_records_is_monocular(run_cli, run_dir):
    """Footage without odometry (a TUM or EuRoC import, a phone): no odometry factors,
    or the two-view start would wait for an odometry that never comes."""
    assert _show(run_cli, run_dir)["odometry"]["use_factors"]  # odometry records: on
    events = run_dir / "events.jsonl"
    lines = [ln for ln in events.read_text().splitlines()
             if json.loads(ln).get("kind") not in ("odometry", "command")]
    events.write_text("\n".join(lines) + "\n")
    assert not _show(run_cli, run_dir)["odometry"]["use_factors"]


@pytest.mark.parametrize("argv, named", [
    (["--set", "floor.bnd_m=0.01"], "unknown key floor.bnd_m"),
    (["--set", "flor.band_m=0.01"], "unknown key flor"),
    (["--set", "batch.solvr=batch"], "unknown key batch.solvr"),
    (["--set", "batch.orb=1"], "unknown key batch.orb"),
    (["--set", "floor.frame=ceiling"], "floor.frame: 'ceiling' is not one of world, keyframe"),
    (["--set", "tracking.min_inliers=many"], "tracking.min_inliers: expected an integer"),
    (["--set", "floor"], "expected KEY=VALUE"),
])
def test_bad_settings_are_errors_naming_the_key(run_cli, run_dir, argv, named):
    r = run_cli("config", "show", run_dir, *argv)
    assert r.code == 2
    assert r.err.startswith("sgnav: error: ") and named in r.err, r.err


def test_batch_and_navigate_reject_unknown_keys(run_cli, run_dir, tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("mapping:\n  triangulate_width: 2\n")
    r = run_cli("batch", run_dir, "--out", tmp_path / "res", "--config", path)
    assert r.code == 2 and "unknown key mapping.triangulate_width" in r.err
    assert str(path) in r.err
    assert not (tmp_path / "res" / "report.json").exists()
    r = run_cli("navigate", "--sim", "field", "--out", tmp_path / "nav",
                "--set", "reassociation.passs=1")
    assert r.code == 2 and "unknown key reassociation.passs" in r.err


def test_meta_json_states_settings_in_its_flat_names(run_cli, run_dir):
    """What importers write (``localization.localizer`` in LocalizerConfig's former flat
    names, and sections) keeps its meaning; an unknown name is an error naming it."""
    meta_path = run_dir / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["localization"] = {"localizer": {"floor_frame": "keyframe", "planar_sigma_z_m": None,
                                          "floor_band_m": 0.05, "reassociate_passes": 2,
                                          "backend": {"pixel_sigma_px": 1.0},
                                          "prior": {"base_px": 12.8}}}
    meta_path.write_text(json.dumps(meta))
    shown = _show(run_cli, run_dir, "--set", "floor.sigma_m=0.004")
    assert shown["floor"]["frame"] == "keyframe" and shown["floor"]["band_m"] == 0.05
    assert shown["floor"]["sigma_m"] == 0.004
    assert shown["planar"]["sigma_z_m"] is None
    assert shown["reassociation"]["passes"] == 2
    assert shown["backend"]["pixel_sigma_px"] == 1.0
    assert shown["tracking"]["prior"]["base_px"] == pytest.approx(1.28, rel=1e-12)
    meta["localization"] = {"localizer": {"floor_bnd_m": 0.05}}
    meta_path.write_text(json.dumps(meta))
    r = run_cli("config", "show", run_dir)
    assert r.code == 2 and "localization.localizer.floor_bnd_m" in r.err
    assert "meta.json" in r.err


def test_what_the_user_sets_wins_over_what_meta_json_states(run_cli, run_dir):
    meta_path = run_dir / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["localization"] = {"localizer": {"floor_sigma_m": 0.05, "floor_band_m": 0.2},
                            "orb": {"repair_tearing": False}}
    meta_path.write_text(json.dumps(meta))
    shown = _show(run_cli, run_dir, "--set", "floor.sigma_m=7", "--set", "orb.repair_tearing=true")
    assert shown["floor"]["sigma_m"] == 7.0  # the user's, not meta.json's 0.05
    assert shown["floor"]["band_m"] == 0.2  # meta.json's where the user said nothing
    assert shown["orb"]["repair_tearing"] is True


def test_config_from_mapping_changes_only_what_it_names():
    base = BatchConfig(solver=Solver.BATCH)
    config = config_from_mapping({"floor": {"frame": "keyframe"}, "backend": {"huber_k": 2}},
                                 base)
    assert config.solver is Solver.BATCH
    assert config.localizer.floor.frame is FloorFrame.KEYFRAME
    assert config.localizer.floor.band_m == base.localizer.floor.band_m
    assert config.localizer.backend.huber_k == 2.0
    assert config.localizer.backend.outlier_px == base.localizer.backend.outlier_px


def test_dataclass_from_mapping_over_a_base():
    base = LocalizerConfig(floor=dataclass_from_mapping(
        type(LocalizerConfig().floor), {"band_m": 0.01}))
    out = dataclass_from_mapping(LocalizerConfig, {"floor": {"frame": "keyframe"}}, base=base)
    assert out.floor.band_m == 0.01 and out.floor.frame is FloorFrame.KEYFRAME
    assert out.tracking == base.tracking
    with pytest.raises(ConfigError, match=r"unknown key floor\.bnd_m"):
        dataclass_from_mapping(LocalizerConfig, {"floor": {"bnd_m": 1.0}}, base=base)
    with pytest.raises(ConfigError, match="floor: expected a mapping"):
        dataclass_from_mapping(LocalizerConfig, {"floor": 3}, base=base)


def test_assignments_nest_dotted_keys_and_parse_yaml_values():
    assert mapping_from_assignments(
        ["floor.band_m=0.01", "floor.frame=keyframe", "planar.sigma_z_m=null",
         "batch.floor_prior=false", "floor.band_m=2e-2", "a.b.c=[1, 2]"]) == {
        "floor": {"band_m": 0.02, "frame": "keyframe"}, "planar": {"sigma_z_m": None},
        "batch": {"floor_prior": False}, "a": {"b": {"c": [1, 2]}}}
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        mapping_from_assignments(["floor..band_m=1"])
