"""Descriptor matching: the sparse (gated pairs) and OpenCV paths of mutual_matches."""

from __future__ import annotations

import numpy as np

from sgnav.frontend.matching import (
    _mutual_matches_cv,
    epipolar_pairs,
    hamming,
    mutual_matches,
    mutual_matches_among,
)


def _descriptors(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.integers(0, 256, size=(n, 32), dtype=np.uint8)


def test_hamming_counts_differing_bits():
    a = np.zeros((3, 32), np.uint8)
    b = a.copy()
    b[1, 0] = 0b1011  # 3 bits
    b[2, :] = 255  # all 256 bits
    assert hamming(a, b).tolist() == [0, 3, 256]


def test_sparse_gate_matches_like_opencv(rng):
    """On a sparse gate, with near-duplicate descriptors so that the ratio test and the
    mutual check both decide, the pair path returns OpenCV's matches exactly."""
    desc_b = _descriptors(rng, 400)
    true_b = rng.permutation(400)[:300]
    desc_a = desc_b[true_b].copy()
    flips = rng.integers(0, 256, size=desc_a.shape, dtype=np.uint8) & (
        rng.random(desc_a.shape) < 0.1).astype(np.uint8) * 0x11
    desc_a ^= flips
    desc_a[:20] = desc_a[20:40]  # duplicates: equal distances, ties broken by index
    allowed = rng.random((300, 400)) < 0.03
    allowed[np.arange(300), true_b] = True
    want = _mutual_matches_cv(desc_a, desc_b, 50, 0.8, allowed)
    got = mutual_matches(desc_a, desc_b, 50, 0.8, allowed)
    assert want[0].size > 20
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


def test_dense_gate_and_no_gate_still_match(rng):
    desc_b = _descriptors(rng, 100)
    desc_a = desc_b[:60].copy()
    ia, ib = mutual_matches(desc_a, desc_b, 50, 0.8, np.ones((60, 100), bool))
    np.testing.assert_array_equal(ia, np.arange(60))
    np.testing.assert_array_equal(ib, np.arange(60))
    ia, ib = mutual_matches(desc_a, desc_b, 50, 0.8)
    np.testing.assert_array_equal(ib, np.arange(60))


def test_epipolar_pairs_are_the_points_within_the_gate_of_each_line(rng):
    """Against the distances in float64: every pair within the gate, in row-major
    order, over several blocks of lines (and a last, partial one)."""
    n, m = 101, 230
    theta = rng.uniform(0, np.pi, n)
    c = rng.uniform(-200, 800, n)
    lines = np.c_[np.cos(theta), np.sin(theta), -c].astype(np.float32)  # unit normals
    pts = rng.uniform(0, 640, (m, 2))
    d = np.abs(lines.astype(float) @ np.c_[pts, np.ones(m)].T)
    clear = np.abs(d - 3.0) > 1e-3  # leave out the float32 rounding at the edge
    got = epipolar_pairs(lines, pts, 3.0, rows=16)
    assert np.all(np.diff(got) > 0)
    want = np.flatnonzero(d <= 3.0)
    assert want.size > 100
    inside = np.zeros(n * m, bool)
    inside[got] = True
    np.testing.assert_array_equal(inside[clear.ravel()], (d <= 3.0).ravel()[clear.ravel()])
    assert epipolar_pairs(lines[:0], pts, 3.0).size == 0


def test_matching_among_candidate_pairs_is_matching_with_their_mask(rng):
    desc_b = _descriptors(rng, 200)
    true_b = rng.permutation(200)[:150]
    desc_a = desc_b[true_b].copy()
    for density in (0.05, 0.9):  # the pair path and OpenCV's dense path
        allowed = rng.random((150, 200)) < density
        allowed[::2][np.arange(75), true_b[::2]] = True  # half the true pairs allowed
        want = mutual_matches(desc_a, desc_b, 50, 0.8, allowed)
        got = mutual_matches_among(desc_a, desc_b, np.flatnonzero(allowed), 50, 0.8)
        assert want[0].size >= 75
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
