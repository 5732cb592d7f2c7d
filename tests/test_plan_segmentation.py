import json
import zipfile

import cv2
import numpy as np
import pytest

from sgnav.errors import PlanError
from sgnav.io.ground_model import load_model, save_model
from sgnav.plan.classifier import SvmConfig, train_classifier
from sgnav.plan.segmentation import (
    ColorSpace,
    FeatureConfig,
    block_features,
    block_labels,
    blocks_to_mask,
    boundary_rule,
    dct_basis,
    drop_floor_lines,
    foot_band,
    full_block_dct,
    min_obstacle_blocks_by_row,
    tall_obstacles_only,
)
from tests.plan_helpers import textured_scene


def near_rects(rng, n):
    rects = []
    for _ in range(n):
        x0, y0 = rng.uniform(0.06, 0.35), rng.uniform(-0.2, 0.15)
        rects.append((x0, x0 + rng.uniform(0.02, 0.1), y0, y0 + rng.uniform(0.02, 0.1)))
    return rects


@pytest.fixture(scope="module")
def scenes():
    rng = np.random.default_rng(1)
    return [textured_scene(rng, near_rects(rng, 3)) for _ in range(8)]


@pytest.fixture(scope="module")
def trained(scenes):
    cfg = FeatureConfig()
    X = np.concatenate([block_features(im, cfg).reshape(-1, cfg.n_features)
                        for im, _ in scenes[:6]])
    y = np.concatenate([block_labels(m, cfg.block_px).ravel() for _, m in scenes[:6]])
    return train_classifier(X, y, cfg, SvmConfig(C=10.0, seed=0)), X, y


def test_block_dct_matches_opencv():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (80, 120, 3), dtype=np.uint8)
    full = full_block_dct(img, 40)
    assert full.shape == (2, 3, 3, 40, 40)
    for r, c, ch in [(0, 0, 0), (1, 2, 2), (1, 1, 1)]:
        blk = img[40 * r:40 * r + 40, 40 * c:40 * c + 40, ch].astype(np.float32)
        assert np.abs(full[r, c, ch] - cv2.dct(blk)).max() < 2e-2  # float32, |coef| ~ 1e4
    D = dct_basis(8)
    assert np.allclose(D @ D.T, np.eye(8), atol=1e-12)


def test_features_layout_and_values():
    rng = np.random.default_rng(2)
    img = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    cfg = FeatureConfig(block_px=40, dct_size=3, color_space=ColorSpace.BGR)
    f = block_features(img, cfg)
    assert f.shape == (12, 16, cfg.n_features) == (12, 16, 3 * 9 + 3 + 1)
    blk = img[80:120, 200:240].astype(np.float64)
    assert abs(f[2, 5, 0] - blk[..., 0].mean()) < 1e-3          # DC / b = channel mean
    assert abs(f[2, 5, 9] - blk[..., 1].mean()) < 1e-3
    assert np.allclose(f[2, 5, 27:30], blk.std(axis=(0, 1)), atol=0.05)
    assert abs(f[2, 5, 30] - 2.5 / 12) < 1e-6
    assert np.all(f[..., :27] >= 0)


def test_block_labels_half_rule():
    m = np.zeros((80, 80), dtype=bool)
    m[:, :20] = True            # block (0,0) and (1,0): exactly 50% -> ground
    m[40:, 40:59] = True        # block (1,1): 19/40 < 50% -> not ground
    lab = block_labels(m, 40)
    assert lab.tolist() == [[True, False], [True, False]]


def test_tall_obstacles_only_keeps_runs_high_enough_or_reaching_the_top():
    g = np.ones((8, 5), dtype=bool)
    g[6, 0] = False            # a one-block band with floor above: a floor mark
    g[4:6, 1] = False          # two blocks: still a mark at min_rows 3
    g[3:6, 2] = False          # three blocks: an obstacle
    g[:2, 3] = False           # reaches the top row: the far wall, kept however short
    g[7, 4] = False            # a mark at the bottom ...
    g[:4, 4] = False           # ... below a box reaching the top
    before = g.copy()
    out = tall_obstacles_only(g, 3)
    assert np.array_equal(g, before)  # the input is left alone
    assert out[:, 0].all() and out[:, 1].all()
    assert not out[3:6, 2].any() and out[6:, 2].all() and out[:3, 2].all()
    assert not out[:2, 3].any() and out[2:, 3].all()
    assert out[7, 4] and not out[:4, 4].any() and out[4:7, 4].all()
    # the boundary rule then stops each column at its first tall run only
    assert boundary_rule(out).sum(axis=0).tolist() == [8, 8, 2, 6, 4]
    assert boundary_rule(g).sum(axis=0).tolist() == [1, 2, 2, 6, 0]


def test_the_narrowest_obstacle_spans_more_blocks_nearer_the_camera():
    # a level camera 5 cm above the floor, f = 400 px: the row whose far edge is v px
    # below the centre sees the floor at z = 0.05 * 400 / v m
    K = np.array([[400.0, 0.0, 320.0], [0.0, 400.0, 240.0], [0.0, 0.0, 1.0]])
    R_body_cam = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R_body_cam, [0.0, 0.0, 0.05]
    out = min_obstacle_blocks_by_row(K, T, 480, 40, 0.11)
    assert out[:7].tolist() == [0] * 7  # the horizon (v = 240) and above see no floor
    # far edges 40-200 px below the centre: the floor at 0.5-0.1 m, 11 cm there is
    # 88-440 px
    assert out[7:].tolist() == [2, 4, 6, 8, 11]


def test_floor_lines_are_dropped_and_obstacles_and_poles_kept():
    min_blocks = np.array([0, 0, 0, 1, 2, 3, 3, 4])
    g = np.ones((8, 12), dtype=bool)
    g[:2] = False              # the far wall above the horizon
    g[4:8, 2] = False          # a grout line seen along it: floor above, narrow
    g[5, 5:8] = False          # a box: three blocks where three are the narrowest
    g[:, 9] = False            # a thin pole rising to the top: no floor above it
    g[2:8, 11] = False         # at the image's side: may be partly out of view
    out = drop_floor_lines(g, min_blocks)
    assert out[4:8, 2].all()
    assert not out[5, 5:8].any()
    assert not out[:, 9].any()
    assert not out[2:8, 11].any()
    assert not out[:2].any()  # rows that see no floor are left alone
    assert np.array_equal(out[:, [0, 1, 3, 4, 8, 10]], g[:, [0, 1, 3, 4, 8, 10]])
    # where one block is the narrowest obstacle a one-block run is kept
    g2 = np.ones((8, 9), dtype=bool)
    g2[3, 3] = False
    assert not drop_floor_lines(g2, min_blocks)[3, 3]


def test_boundary_rule_per_column_from_the_bottom():
    g = np.array([[1, 1, 1, 0],
                  [0, 1, 1, 1],
                  [1, 1, 0, 1],
                  [1, 1, 1, 0]], dtype=bool)
    free = boundary_rule(g)
    assert free.astype(int).tolist() == [[0, 1, 0, 0],
                                         [0, 1, 0, 0],
                                         [1, 1, 0, 0],
                                         [1, 1, 1, 0]]
    mask = blocks_to_mask(free, 170, 170, 40)  # edge strips copy their neighbours
    assert mask.shape == (170, 170)
    assert mask[165, 5] and not mask[165, 165] and mask[100, 45] and not mask[0, 0]


def test_foot_band_keeps_only_the_rows_above_each_obstacles_foot():
    """Per column the band starts at the lowest non-traversable pixel and reaches
    band_px rows up; the hidden rows above it and free columns become traversable."""
    m = np.ones((10, 4), dtype=bool)
    m[:6, 0] = False  # a foot at row 5, everything above hidden
    m[:1, 1] = False  # a foot at the top row
    m[:9, 3] = False  # a foot at row 8, a floor mark below it does not count here
    m[3, 3] = True
    band = foot_band(m, 3)
    assert band.shape == m.shape
    assert np.flatnonzero(~band[:, 0]).tolist() == [3, 4, 5]
    assert np.flatnonzero(~band[:, 1]).tolist() == [0]
    assert band[:, 2].all()
    assert np.flatnonzero(~band[:, 3]).tolist() == [6, 7, 8]
    tall = foot_band(m, 100)  # a band taller than the image: all from the foot up
    assert np.flatnonzero(~tall[:, 0]).tolist() == list(range(6))
    assert np.flatnonzero(~tall[:, 3]).tolist() == list(range(9))
    with pytest.raises(PlanError):
        foot_band(m, 0)


def test_svm_separates_held_out_scenes(scenes, trained):
    clf, _, _ = trained
    acc = []
    for img, m in scenes[6:]:
        acc.append(np.mean(clf.predict_blocks(img) == block_labels(m, 40)))
    assert min(acc) >= 0.95, acc


def test_array_prediction_equals_sklearn(trained):
    from sklearn.svm import SVC

    clf, X, y = trained
    Z = (X - clf.feature_mean.astype(np.float64)) / clf.feature_scale.astype(np.float64)
    ref = SVC(C=10.0, kernel="rbf", gamma=clf.gamma, class_weight="balanced")
    ref.fit(Z, y.astype(int))
    ours = clf.decision(X)
    theirs = ref.decision_function(Z)
    assert np.max(np.abs(ours - theirs)) < 1e-3 * max(1.0, np.abs(theirs).max())
    assert np.mean((ours > 0) == (theirs > 0)) > 0.999


def test_model_round_trip_and_bad_files(tmp_path, trained):
    clf, X, _ = trained
    path = tmp_path / "m.npz"
    save_model(path, clf)
    back = load_model(path)
    assert back.features == clf.features
    assert np.array_equal(back.decision(X[:50]), clf.decision(X[:50]))
    assert back.info["support_vectors"] == clf.support_vectors.shape[0]

    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(PlanError, match="junk.npz"):
        load_model(tmp_path / "junk.npz")
    # An object array needs pickle to load: it must be refused, not unpickled.
    np.savez(tmp_path / "obj.npz", meta=np.array([{"a": 1}], dtype=object))
    with pytest.raises(PlanError, match="obj.npz"):
        load_model(tmp_path / "obj.npz")
    # A header with an unknown feature setting names the setting and the file.
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    meta = json.loads(arrays["meta"].tobytes())
    meta["features"]["wavelets"] = 3
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(PlanError, match=r"bad.npz.*wavelets"):
        load_model(tmp_path / "bad.npz")
    assert zipfile.is_zipfile(path)
