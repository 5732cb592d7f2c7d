"""Descriptor matching: the sparse (gated pairs) and OpenCV paths of mutual_matches."""

from __future__ import annotations

import numpy as np

from sgnav.frontend.matching import (
    _mutual_matches_cv,
    epipolar_pairs,
    guided_match,
    hamming,
    hamming_pairs,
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


def test_hamming_pairs_equals_hamming_of_the_gathered_rows(rng):
    a, b = _descriptors(rng, 50), _descriptors(rng, 70)
    ia, ib = rng.integers(0, 50, 500), rng.integers(0, 70, 500)
    d = hamming_pairs(a, b, ia, ib)
    bits = np.unpackbits(a[ia] ^ b[ib], axis=1).sum(axis=1)
    assert d.dtype == np.int32 and d.tolist() == bits.tolist()
    assert hamming_pairs(a, b, ia[:0], ib[:0]).shape == (0,)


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


def _flipped(base: np.ndarray, bits: range) -> np.ndarray:
    """``base`` (32,) with the given bit positions (0..255) inverted."""
    out = np.unpackbits(base.copy())
    out[list(bits)] ^= 1
    return np.packbits(out)


def test_a_second_best_beyond_the_distance_limit_still_vetoes(rng):
    """The ratio test looks at second bests up to max_distance / ratio, beyond the
    distance limit itself: pairs dropped before it must not include those."""
    base = _descriptors(rng, 2)
    # query 0: best 45, second 55 (45 >= 0.8 * 55: vetoed); query 1: best 45, second 70
    desc_a = base.copy()
    desc_b = np.stack([_flipped(base[0], range(45)), _flipped(base[0], range(100, 155)),
                       _flipped(base[1], range(45)), _flipped(base[1], range(100, 170))])
    assert hamming(desc_a[[0, 0, 1, 1]], desc_b).tolist() == [45, 55, 45, 70]
    flat = np.array([0, 1, 6, 7])  # a0-b0, a0-b1, a1-b2, a1-b3
    ia, ib = mutual_matches_among(desc_a, desc_b, flat, 50, 0.8)
    assert ia.tolist() == [1] and ib.tolist() == [2]
    # guided: limit 64, ratio 0.9; query 0 best 60 second 66 (vetoed), query 1 best 60
    # second 70 (kept)
    desc_b = np.stack([_flipped(base[0], range(60)), _flipped(base[0], range(100, 166)),
                       _flipped(base[1], range(60)), _flipped(base[1], range(100, 170))])
    kp_uv = np.array([[10.0, 10], [12, 10], [50, 50], [52, 50]])
    q, k = guided_match(np.array([[11.0, 10], [51, 50]]), np.array([5.0, 5.0]), desc_a,
                        kp_uv, desc_b, 64, 0.9)
    assert q.tolist() == [1] and k.tolist() == [2]


def _guided_reference(pred_uv, radius, qd, kp_uv, kd, max_distance, ratio):
    """guided_match's rule, query by query in plain Python."""
    best = {}
    for q in range(pred_uv.shape[0]):
        cand = [(int(hamming(qd[q:q + 1], kd[j:j + 1])[0]), j) for j in range(kp_uv.shape[0])
                if np.linalg.norm(kp_uv[j] - pred_uv[q]) <= radius[q]]
        cand.sort()
        if not cand or cand[0][0] > max_distance:
            continue
        if len(cand) > 1 and not cand[0][0] < ratio * cand[1][0]:
            continue
        d, j = cand[0]
        if j not in best or d < best[j][0]:  # equal distances: the lower query stays
            best[j] = (d, q)
    ks = sorted(best)
    return [best[j][1] for j in ks], ks


def test_guided_match_follows_its_rule(rng):
    """Against a per-query reference: within each radius, the best keypoint if under
    the limit and clear of the second best by the ratio; each keypoint to its closest
    query. Near-duplicate keypoints make ties and vetoes common."""
    for trial in range(30):
        n, m = int(rng.integers(1, 40)), int(rng.integers(1, 80))
        pred = rng.uniform(0, 100, (n, 2))
        kp = rng.uniform(0, 100, (m, 2))
        radius = rng.uniform(2, 30, n)
        qd = _descriptors(rng, n)
        kd = _descriptors(rng, m)
        for j in range(m):
            if rng.random() < 0.6:
                noise = (rng.random(32) < 0.15).astype(np.uint8) * rng.integers(1, 256, 32,
                                                                               dtype=np.uint8)
                kd[j] = qd[rng.integers(n)] ^ noise
        if trial % 3 == 0:
            kd[: m // 2] = kd[0]
        q, k = guided_match(pred, radius, qd, kp, kd, 64, 0.9)
        want_q, want_k = _guided_reference(pred, radius, qd, kp, kd, 64, 0.9)
        assert q.tolist() == want_q and k.tolist() == want_k
