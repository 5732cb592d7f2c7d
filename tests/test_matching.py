"""Descriptor matching: the sparse (gated pairs) and OpenCV paths of mutual_matches."""

from __future__ import annotations

import numpy as np

from sgnav.frontend.matching import _mutual_matches_cv, hamming, mutual_matches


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
