"""The hard world's camera (``--world hard``): seeded and byte-identical per seed, each
effect present in the images with the parameters its truth record states."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from sgnav.batch import BatchConfig, run_batch
from sgnav.io.gait_files import default_gait
from sgnav.sim.field import realize_field
from sgnav.sim.hard_camera import HardCamera, HardCameraModel, WorldMode
from sgnav.sim.motion import TruthModel
from sgnav.sim.run import default_camera
from sgnav.sim.scenario import FieldDensity, load_scenario
from sgnav.sim.snake import SnakeSim
from tests import sim_helpers

CYCLES = 2
EFFECT_KEYS = {"exposure_s", "blur_px", "blur_max_px", "blur_dir_deg", "readout_s",
               "shutter_shift_max_px", "vignette_corner",
               "gain", "gain_target", "read_sigma", "shot_coeff", "jpeg_quality"}
# Only the effect under test: no noise, (almost) lossless JPEG, no vignetting.
QUIET = dict(read_sigma=0.0, shot_coeff=0.0, jpeg_quality=100, vignette_corner=1.0)


def _events(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]


def _frames(run: Path) -> list[bytes]:
    return [p.read_bytes() for p in sorted((run / "frames").glob("*.png"))]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("hard")
    specs = (("hard", "hard", 3), ("hard_again", "hard", 3), ("hard_other", "hard", 4),
             ("clean", "clean", 3))
    return sim_helpers.paper_runs(root, specs, CYCLES)


def _sim(model: HardCameraModel | None, seed: int = 0) -> SnakeSim:
    camera, T_head_cam = default_camera()
    world = sim_helpers.paper_world()
    sim = SnakeSim(world, camera, T_head_cam, default_gait(), seed=seed, truth=TruthModel(),
                   world_mode=WorldMode.CLEAN if model is None else WorldMode.HARD,
                   hard_camera=model)
    sim.reset(0.0, 0.0, 0.0)
    return sim


def _grad_energy(image: np.ndarray, angle_rad: float, top: int = 8) -> float:
    """Mean squared grey-level derivative along the image direction ``angle_rad``, in
    the rows from ``top`` down."""
    g = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float32)
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0)
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1)
    d = math.cos(angle_rad) * gx + math.sin(angle_rad) * gy
    return float(np.mean(d[top:-8, 8:-8] ** 2))


def _blockiness(image: np.ndarray) -> float:
    """Mean |horizontal step| across 8-px block boundaries over that within blocks."""
    g = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float32)
    d = np.abs(np.diff(g, axis=1))  # d[:, j] is the step between columns j and j + 1
    at_edge = (np.arange(d.shape[1]) % 8) == 7
    return float(d[:, at_edge].mean() / d[:, ~at_edge].mean())


def test_same_seed_same_bytes_other_seed_other_noise(runs):
    assert (runs["hard"] / "events.jsonl").read_bytes() == (
        runs["hard_again"] / "events.jsonl").read_bytes()
    assert _frames(runs["hard"]) == _frames(runs["hard_again"])
    assert len(_frames(runs["hard"])) == 3 + CYCLES
    assert all(a != b for a, b in zip(_frames(runs["hard"]), _frames(runs["hard_other"]),
                                     strict=True))


def test_truth_records_and_meta_state_the_effects(runs):
    hard = [e for e in _events(runs["hard"]) if e["kind"] == "truth"]
    assert len(hard) == 3 + CYCLES
    for e in hard:
        fx = e["camera_effects"]
        assert set(fx) == EFFECT_KEYS
        assert fx["jpeg_quality"] == 60 and fx["exposure_s"] == 0.04
        assert fx["readout_s"] == 0.03
        assert fx["shutter_shift_max_px"] == pytest.approx(0.375 * fx["blur_max_px"], abs=1e-3)
        assert 0.3 <= fx["gain"] <= 4.0
    # The head manoeuvre's frames are taken with the body at rest; gait frames are not.
    assert all(e["camera_effects"]["blur_max_px"] == 0.0 for e in hard[:3])
    assert all(e["camera_effects"]["blur_px"] > 0.3 for e in hard[3:])
    meta = json.loads((runs["hard"] / "meta.json").read_text())
    assert meta["world"] == "hard" and meta["hard_camera"]["jpeg_quality"] == 60
    clean_meta = json.loads((runs["clean"] / "meta.json").read_text())
    assert "world" not in clean_meta and "hard_camera" not in clean_meta
    assert not any("camera_effects" in e for e in _events(runs["clean"]))
    # Same seed: other images (the hard robot moves the head off the clean world's
    # poses too, tests/test_hard_robot.py).
    for a, b in zip(_frames(runs["clean"]), _frames(runs["hard"]), strict=True):
        ia = cv2.imdecode(np.frombuffer(a, np.uint8), cv2.IMREAD_COLOR).astype(float)
        ib = cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_COLOR).astype(float)
        assert np.mean(np.abs(ia - ib)) > 5.0


def test_jpeg_blocks_in_hard_frames_only(runs):
    clean = cv2.imread(str(runs["clean"] / "frames" / "000004.png"))
    hard = cv2.imread(str(runs["hard"] / "frames" / "000004.png"))
    assert clean is not None and hard is not None
    assert _blockiness(clean) < 1.05
    assert _blockiness(hard) > 1.15


def test_blur_follows_the_heads_true_motion():
    """Gait frames are blurred along the stated direction, which points down the image
    (the floor streams towards the camera); a longer exposure blurs proportionally."""
    sims = {"clean": _sim(None), "short": _sim(HardCameraModel(exposure_s=0.05, **QUIET)),
            "long": _sim(HardCameraModel(exposure_s=0.1, **QUIET))}
    caps = {}
    for name, sim in sims.items():
        sim.step(0.0)
        caps[name] = sim.capture()
    short, long_ = caps["short"].effects, caps["long"].effects
    assert 0.0 < short["blur_dir_deg"] < 180.0
    assert long_["blur_px"] == pytest.approx(2.0 * short["blur_px"], rel=0.1)
    along = math.radians(long_["blur_dir_deg"])
    across = along + 0.5 * math.pi
    clean, hard = caps["clean"].image, caps["long"].image
    # The floor's lower half: its motion is largest there, and nearly of one direction.
    top = clean.shape[0] // 2
    ratio_along = _grad_energy(hard, along, top) / _grad_energy(clean, along, top)
    ratio_across = _grad_energy(hard, across, top) / _grad_energy(clean, across, top)
    assert ratio_along < 0.75 * ratio_across


def test_blur_of_a_stated_camera_turn():
    """A camera turning right by theta during the exposure smears the image leftwards
    by about fx * theta px, and only along the image rows."""
    camera, _ = default_camera()
    sim = _sim(None)
    cap = sim.capture()
    hard = HardCamera(camera, HardCameraModel(**QUIET))
    theta = 0.02
    T_start_end = np.eye(4)
    T_start_end[:3, :3] = cv2.Rodrigues(np.array([0.0, theta, 0.0]))[0]
    out, fx = hard.apply(cap.image, cap.depth_m, T_start_end, 0.0, np.random.default_rng(0))
    assert fx["blur_px"] == pytest.approx(camera.fx * theta, rel=0.1)
    assert abs(abs(fx["blur_dir_deg"]) - 180.0) < 3.0
    rx = _grad_energy(out, 0.0) / _grad_energy(cap.image, 0.0)
    ry = _grad_energy(out, 0.5 * math.pi) / _grad_energy(cap.image, 0.5 * math.pi)
    assert rx < 0.5 * ry


def _edge_columns(image: np.ndarray, rows: slice) -> float:
    """Mean column (px, sub-pixel) of the dark-to-bright step of a vertical edge over
    ``rows``: where a sharp step of the same area would stand."""
    g = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float32)[rows]
    bright = float(np.median(g[:, -100:]))  # not the max: interpolation overshoots by 1
    return float(np.mean(g.shape[1] - g.sum(axis=1) / bright))


def test_a_rolling_shutter_shears_a_vertical_edge_by_the_readouts_motion():
    """A camera turning right by theta over the exposure moves the image left by about
    fx * theta px; read out over five exposures, the bottom rows (read last) show a
    vertical edge 5 fx theta px further left than the top rows, the middle row in its
    place; a global shutter (readout 0) leaves the edge straight."""
    camera, _ = default_camera()
    h, w = camera.height, camera.width
    image = np.zeros((h, w, 3), np.uint8)
    image[:, w // 2:] = 200
    depth = np.ones((h, w), np.float32)
    theta = 0.003
    T_start_end = np.eye(4)
    T_start_end[:3, :3] = cv2.Rodrigues(np.array([0.0, theta, 0.0]))[0]
    shift = camera.fx * theta
    band = 20
    top, mid, bottom = slice(0, band), slice(h // 2 - band // 2, h // 2 + band // 2), \
        slice(h - band, h)
    for readout in (0.0, 0.2):
        model = HardCameraModel(exposure_s=0.04, readout_s=readout, **QUIET)
        out, fx = HardCamera(camera, model).apply(image, depth, T_start_end, 0.0,
                                                 np.random.default_rng(0))
        shear = _edge_columns(out, top) - _edge_columns(out, bottom)
        # Rows ``band`` px from either edge are read that much closer to the middle.
        expected = (readout / 0.04) * shift * (h - band) / (h - 1)
        assert shear == pytest.approx(expected, abs=1.0)
        # The blur (ending at the row's read time) leaves the step half a blur left.
        assert _edge_columns(out, mid) == pytest.approx(w / 2 - shift / 2, abs=0.5)
        assert fx["shutter_shift_max_px"] == pytest.approx(
            0.5 * readout / 0.04 * fx["blur_max_px"], rel=1e-3)
    assert expected > 5.0  # the 0.2 s readout's shear is well beyond the tolerance


def _grey_frames(hard: HardCamera, levels: list[int], dt_s: float = 2.5):
    h, w = hard.camera.height, hard.camera.width
    depth = np.ones((h, w), np.float32)
    rng = np.random.default_rng(1)
    return [hard.apply(np.full((h, w, 3), v, np.uint8), depth, np.eye(4), k * dt_s, rng)
            for k, v in enumerate(levels)]


def test_vignetting_darkens_the_corners_by_the_stated_factor():
    camera, _ = default_camera()
    model = HardCameraModel(read_sigma=0.0, shot_coeff=0.0, jpeg_quality=100,
                            vignette_corner=0.6)
    (out, fx), = _grey_frames(HardCamera(camera, model), [100])
    g = out[..., 1].astype(float)
    h, w = g.shape
    centre = g[h // 2 - 2:h // 2 + 3, w // 2 - 2:w // 2 + 3].mean()
    corners = np.mean([g[:3, :3].mean(), g[:3, -3:].mean(), g[-3:, :3].mean(),
                       g[-3:, -3:].mean()])
    assert fx["vignette_corner"] == 0.6
    assert corners / centre == pytest.approx(0.6, abs=0.02)


def test_auto_exposure_lags_a_brightness_step():
    camera, _ = default_camera()
    model = HardCameraModel(read_sigma=0.0, shot_coeff=0.0, jpeg_quality=100,
                            vignette_corner=1.0, ae_tau_s=2.0)
    frames = _grey_frames(HardCamera(camera, model), [100, 100, 50, 50, 50, 50, 50, 50])
    gains = [fx["gain"] for _, fx in frames]
    assert gains[0] == pytest.approx(1.1, rel=1e-6)  # settled on the first frame
    alpha = 1.0 - math.exp(-2.5 / 2.0)
    assert gains[2] == pytest.approx(1.1 + alpha * (2.2 - 1.1), rel=1e-6)
    assert gains[2] < 0.9 * frames[2][1]["gain_target"]
    assert gains[-1] == pytest.approx(2.2, rel=0.01)
    means = [float(out.mean()) for out, _ in frames]
    assert means[2] < 0.9 * 110.0 and means[-1] == pytest.approx(110.0, abs=1.5)


def test_sensor_noise_has_the_stated_strength():
    camera, _ = default_camera()
    model = HardCameraModel(read_sigma=3.0, shot_coeff=0.2, jpeg_quality=100,
                            vignette_corner=1.0)
    (out, fx), = _grey_frames(HardCamera(camera, model), [100])
    # On the luma: JPEG's chroma subsampling averages the channels' independent noise.
    luma = cv2.cvtColor(out, cv2.COLOR_BGR2YCrCb)[200:280, 280:360, 0].astype(float)
    luma_weight = math.sqrt(0.299 ** 2 + 0.587 ** 2 + 0.114 ** 2)
    expected = luma_weight * fx["gain"] * math.sqrt(3.0 ** 2 + 0.2 * 100)
    assert luma.std() == pytest.approx(expected, rel=0.15)


def test_batch_on_a_hard_run(runs, tmp_path):
    report = run_batch(runs["hard"], tmp_path / "res", BatchConfig())
    assert (tmp_path / "res" / "report.json").is_file()
    assert report["frames"] == 3 + CYCLES
    assert math.isfinite(report["ate_rmse_m"])


def test_navigate_sim_takes_the_world(run_cli, tmp_path):
    res = run_cli("navigate", "--sim", "field", "--world", "hard", "--density", "dense",
                  "--max-cycles", "1", "--out", tmp_path / "nav", "--quiet")
    assert res.code in (0, 1)
    truth = [e for e in _events(tmp_path / "nav") if e["kind"] == "truth"]
    assert truth and all(set(e["camera_effects"]) == EFFECT_KEYS for e in truth)
    meta = json.loads((tmp_path / "nav" / "meta.json").read_text())
    assert meta["world"] == "hard"
    # The log says which field it was: the one realize_field draws for the seed.
    _, draw = realize_field(load_scenario("field"), default_gait(), 0, FieldDensity.DENSE)
    assert meta["field"] == {"density": "dense", "clearance_m": pytest.approx(0.03465),
                             "boxes_requested": 54, "boxes_placed": draw.boxes_placed,
                             "nearest_box_m": pytest.approx(draw.nearest_box_m)}
