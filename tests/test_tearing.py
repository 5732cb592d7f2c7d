"""Torn bands (an analog link's lost horizontal sync): found in the image alone, shifted
back, and nothing found where there is none."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from sgnav.frontend.features import OrbConfig, OrbExtractor
from sgnav.frontend.tearing import TornBand, find_torn_band, repair_tearing, shift_back
from sgnav.io.runlog import read_run
from sgnav.sim.rf_noise import RfNoiseModel, apply_rf_noise
from tests import sim_helpers

paper_run = sim_helpers.paper_run  # the shared fixture

# The radio link without its tears and wrecked frames: sensor noise, flicker, colour
# bleed and line dropouts stay.
NO_TEARS = RfNoiseModel(tear_probability=0.0, corrupt_probability=0.0)


def _frames(run_dir: Path, every: int = 1) -> list[np.ndarray]:
    run = read_run(run_dir)
    return [run.load_image(frame) for frame in run.frames[::every]]


def _gray(bgr: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)


def _tear(gray: np.ndarray, band: TornBand) -> np.ndarray:
    out = gray.copy()
    out[band.v0:band.v1] = np.roll(gray[band.v0:band.v1], band.shift_px, axis=1)
    return out


@pytest.fixture(scope="module")
def noisy_frames(paper_run):
    """Every other frame of the clean `paper` run through the link without tears (seeded)."""
    rng = np.random.default_rng(11)
    return [_gray(apply_rf_noise(f, rng, NO_TEARS)[0]) for f in _frames(paper_run, 2)]


def test_no_tear_is_found_in_untorn_frames(paper_run, noisy_frames):
    clean = [_gray(f) for f in _frames(paper_run)]
    assert [i for i, g in enumerate(clean) if find_torn_band(g) is not None] == []
    assert [i for i, g in enumerate(noisy_frames) if find_torn_band(g) is not None] == []


def test_finds_and_shifts_back_a_tear(noisy_frames):
    """Bands drawn as the simulator's link draws them (4 to 160 rows, up to 12 px, the
    bottom clipped at the frame's edge), on the noisy frames: nearly all with a shift of
    3 px or more are found, the shift within 1 px (the colour bleed smears the lines
    sideways) and the edges within 2 rows, and hardly any is found wrong."""
    rng = np.random.default_rng(5)
    found = wrong = tried = 0
    for gray in noisy_frames:
        h, w = gray.shape
        for _ in range(3):
            v0 = int(rng.integers(0, h - 8))
            v1 = min(h, v0 + int(rng.integers(12, h // 3)))
            shift = int(rng.choice([-1, 1]) * rng.integers(3, 13))
            truth = TornBand(v0, v1, shift)
            band = find_torn_band(_tear(gray, truth))
            tried += 1
            if band is None:
                continue
            exact = (abs(band.shift_px - shift) <= 1 and abs(band.v0 - v0) <= 2
                     and abs(band.v1 - v1) <= 2)
            found += exact
            wrong += not exact
    assert tried == 3 * len(noisy_frames)
    assert found >= 0.85 * tried, (found, wrong, tried)
    assert wrong <= 0.02 * tried, (wrong, tried)


def test_repair_restores_the_rows(noisy_frames):
    gray = noisy_frames[3]
    truth = TornBand(140, 260, -9)
    repaired, band = repair_tearing(_tear(gray, truth))
    assert band == truth
    assert np.array_equal(repaired, gray)  # the tear rolled the band: rolled back whole
    same, none = repair_tearing(gray)
    assert none is None and same is gray


def test_band_that_runs_to_the_bottom(noisy_frames):
    gray = noisy_frames[5]
    h = gray.shape[0]
    assert find_torn_band(_tear(gray, TornBand(h - 90, h, 7))) == TornBand(h - 90, h, 7)
    # One edge high in the frame, no other edge: which side tore is unknown, nothing is
    # shifted (a band is at most a third of the frame tall).
    assert find_torn_band(_tear(gray, TornBand(150, h, 7))) is None


def test_thin_bands_are_left_alone(noisy_frames):
    assert find_torn_band(_tear(noisy_frames[2], TornBand(200, 205, 10))) is None


def _texture(rng: np.random.Generator, shape: tuple[int, int], blur: float) -> np.ndarray:
    noise = cv2.GaussianBlur(rng.uniform(0, 255, shape).astype(np.float32), (0, 0), blur)
    return (noise - noise.mean()) / noise.std()


def test_slanted_lines_are_not_a_tear():
    """Slanted stripes (a wall's foot or a fence seen obliquely): each line is the one
    above it shifted sideways, over the whole width, as at a tear's edge; but so are
    the lines around it, where a tear's edge is alone."""
    rng = np.random.default_rng(3)
    h, w = 480, 640
    image = 120 + 25 * _texture(rng, (h, w), 1.5)
    rows, cols = np.mgrid[0:h, 0:w]
    stripes = 120 + 60 * np.sin(2 * np.pi * (cols - 8 * rows) / 37.0)
    image = np.where(rows >= 300, stripes, image) + rng.normal(0, 2.0, (h, w))
    assert find_torn_band(np.clip(image, 0, 255).astype(np.uint8)) is None


def test_a_shift_in_part_of_the_lines_is_not_a_tear():
    """A band of lines offset in one part of the width only (a textured patch on a bare
    wall, drawn offset): both its edges are isolated, but a tear moves whole lines."""
    rng = np.random.default_rng(4)
    h, w = 480, 640
    image = 128 + rng.normal(0, 2.0, (h, w))  # bare wall, sensor noise only
    patch = 128 + 50 * _texture(rng, (h, 90), 1.2)
    image[:, 20:110] = patch
    image[200:300, 20:110] = np.roll(patch[200:300], 9, axis=1)
    assert find_torn_band(np.clip(image, 0, 255).astype(np.uint8)) is None


def test_extractor_repairs_before_detection(noisy_frames, paper_run):
    """With the repair, the keypoints of a torn band sit where the untorn frame has
    them; without it they sit the tear's shift off. The features say how many rows were
    shifted back."""
    camera = read_run(paper_run).meta.camera
    gray = noisy_frames[4]
    torn = _tear(gray, TornBand(180, 330, 10))
    on, off = OrbExtractor(camera), OrbExtractor(camera, OrbConfig(repair_tearing=False))
    ref = off.extract(gray)
    assert ref.torn_rows == 0

    def share_at(feats, dx: float) -> float:
        """Of the keypoints well inside the band, the share that the untorn frame has
        within 1 px of where they are, moved by -dx."""
        uv = feats.uv
        sel = (uv[:, 1] > 195) & (uv[:, 1] < 315) & (uv[:, 0] > 40) & (uv[:, 0] < 600)
        moved = uv[sel] - [dx, 0.0]
        d = np.linalg.norm(moved[:, None, :] - ref.uv[None, :, :], axis=2).min(axis=1)
        return float(np.mean(d <= 1.0))

    repaired = on.extract(torn)
    assert repaired.torn_rows == 150
    band = repaired.torn_band  # (the shift may come out a pixel short: 9 measured here)
    assert (band.v0, band.v1) == (180, 330) and abs(band.shift_px - 10) <= 1
    # (the grid bucketing keeps a somewhat different set of corners in either case: 0.73
    # and 0.80 found again measured, 0.07 where they should not be)
    assert share_at(repaired, 0.0) > 0.6 and share_at(repaired, 10.0) < 0.2
    unrepaired = off.extract(torn)
    assert unrepaired.torn_rows == 0
    assert share_at(unrepaired, 10.0) > 0.6 and share_at(unrepaired, 0.0) < 0.2


def test_a_colour_image_is_shifted_back_as_its_grey_one(noisy_frames, paper_run):
    """The band found in the grey image puts the colour image's rows back too (what
    Rerun shows and the ground classifier reads with those features)."""
    camera = read_run(paper_run).meta.camera
    gray = noisy_frames[2]
    colour = np.dstack([gray, np.roll(gray, 3, axis=0), 255 - gray])
    band = TornBand(100, 220, -7)
    torn = colour.copy()
    torn[band.v0:band.v1] = np.roll(colour[band.v0:band.v1], band.shift_px, axis=1)
    torn_gray = torn[:, :, 0]
    found = find_torn_band(torn_gray)
    assert found == band
    np.testing.assert_array_equal(shift_back(torn, found), colour)
    np.testing.assert_array_equal(shift_back(torn_gray, found), gray)
    feats = OrbExtractor(camera).extract(torn)  # from the colour image
    assert feats.torn_band == band
    np.testing.assert_array_equal(feats.as_seen(torn), colour)
    assert OrbExtractor(camera).extract(colour).as_seen(colour) is colour
