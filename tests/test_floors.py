"""The floors a room may have: carpet, polished concrete, tiles, lino; the hard world
draws one per run and states it in meta.json."""

import json

import cv2
import numpy as np
import pytest

from sgnav.sim.floors import FLOOR_DETAIL_GAINS, FloorKind, floor_texture
from sgnav.sim.hard_scene import HardSceneModel, draw_floor
from sgnav.sim.scenario import load_scenario
from sgnav.sim.world import FLOOR, build_world
from tests import sim_helpers

TEXEL_M = 1e-3
SHAPE = (600, 900)  # 0.6 x 0.9 m


def _texture(kind: FloorKind, seed: int = 3) -> np.ndarray:
    return floor_texture(np.random.default_rng(seed), SHAPE, TEXEL_M, kind)


def _gradient(img: np.ndarray) -> float:
    g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32)
    return float(np.mean(np.abs(cv2.Sobel(g, cv2.CV_32F, 1, 0)))
                 + np.mean(np.abs(cv2.Sobel(g, cv2.CV_32F, 0, 1))))


@pytest.mark.parametrize("kind", list(FloorKind))
def test_each_floor_is_seeded_and_its_own(kind):
    a, b = _texture(kind), _texture(kind)
    assert a.shape == (*SHAPE, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    assert not np.array_equal(a, _texture(kind, seed=4))


def test_the_hard_floors_have_far_less_texture_than_carpet():
    """Polished concrete and lino have under a quarter of the carpet's gradient energy
    (what ORB corners and the DCT blocks feed on); tiles, outside their grout, too."""
    carpet = _gradient(_texture(FloorKind.CARPET))
    assert _gradient(_texture(FloorKind.CONCRETE)) < 0.25 * carpet
    assert _gradient(_texture(FloorKind.LINO)) < 0.25 * carpet
    tiles = _texture(FloorKind.TILES)
    assert _gradient(tiles[20:180, 20:180]) < 0.25 * carpet  # inside the first tile
    assert max(FLOOR_DETAIL_GAINS[k] for k in FloorKind if k is not FloorKind.CARPET) \
        < 0.25 * FLOOR_DETAIL_GAINS[FloorKind.CARPET]


def test_tiles_repeat_their_grout_at_their_pitch():
    """The grout lines come every 20, 30 or 40 cm on both axes: the darkest (or
    brightest) columns and rows lie on one grid."""
    img = cv2.cvtColor(_texture(FloorKind.TILES), cv2.COLOR_BGR2GRAY).astype(float)
    for profile in (img.mean(axis=0), img.mean(axis=1)):
        dev = np.abs(profile - np.median(profile))
        lines = np.nonzero(dev > 0.5 * dev.max())[0]
        starts = lines[np.r_[True, np.diff(lines) > 1]]
        gaps = np.diff(starts)
        assert gaps.size >= 1
        assert np.all(np.isin(np.round(gaps / 100.0) * 100.0, [200.0, 300.0, 400.0]))
        assert np.ptp(gaps) <= 2


def test_lino_prints_one_10cm_cell_over_and_over():
    img = cv2.cvtColor(_texture(FloorKind.LINO), cv2.COLOR_BGR2GRAY).astype(float)
    a, b = img[:, :-100], img[:, 100:]
    # Only the broad shading (3 % over 50 cm) differs between a cell and the next.
    assert np.corrcoef(a.ravel(), b.ravel())[0, 1] > 0.95
    assert np.corrcoef(img[:, :-37].ravel(), img[:, 37:].ravel())[0, 1] < 0.5


def test_the_hard_world_draws_a_floor_per_run_and_states_it(tmp_path):
    drawn = {draw_floor(HardSceneModel(), s) for s in range(40)}
    assert drawn == set(FloorKind)
    assert draw_floor(HardSceneModel(floors=("tiles",)), 5) is FloorKind.TILES
    with pytest.raises(ValueError, match="floors"):
        HardSceneModel(floors=("marble",))
    run, = sim_helpers.paper_runs(tmp_path, (("hard", "hard", 3),), 1).values()
    meta = json.loads((run / "meta.json").read_text())
    assert meta["hard_scene"]["floor"] == draw_floor(HardSceneModel(), 3).value


def test_the_floor_changes_the_floor_surface_only():
    sc = load_scenario("paper")
    carpet, tiles = build_world(sc), build_world(sc, floor=FloorKind.TILES)
    assert carpet.floor is FloorKind.CARPET and tiles.floor is FloorKind.TILES
    assert tiles.surfaces.detail_gain[FLOOR] == FLOOR_DETAIL_GAINS[FloorKind.TILES]
    np.testing.assert_array_equal(carpet.surfaces.shade, tiles.surfaces.shade)
    np.testing.assert_array_equal(carpet.surfaces.detail_gain[FLOOR + 1:],
                                  tiles.surfaces.detail_gain[FLOOR + 1:])
