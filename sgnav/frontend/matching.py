"""Descriptor matching for ORB (Hamming), guided by predicted pixel positions."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

FloatArray = NDArray[np.float64]

_POPCOUNT = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint8)
# Above this many allowed pairs per query row the mask counts as dense (OpenCV's matcher
# then wins: it computes every pair, but with SIMD popcount).
_SPARSE_PAIRS_PER_ROW = 64


def hamming(a: NDArray[np.uint8], b: NDArray[np.uint8]) -> NDArray[np.int32]:
    """Row-wise Hamming distance of two (N,32) uint8 descriptor arrays -> (N,)."""
    a = np.ascontiguousarray(a)
    b = np.ascontiguousarray(b)
    if a.shape[1] % 8 == 0:
        return _word_sums(np.bitwise_count(np.bitwise_xor(a.view(np.uint64),
                                                          b.view(np.uint64))))
    return _POPCOUNT[np.bitwise_xor(a, b)].sum(axis=1, dtype=np.int32)


def hamming_pairs(desc_a: NDArray[np.uint8], desc_b: NDArray[np.uint8],
                  ia: NDArray[np.int64], ib: NDArray[np.int64]) -> NDArray[np.int32]:
    """(P,) Hamming distance of each pair (desc_a[ia[p]], desc_b[ib[p]]): ``hamming``
    without the (P,32) uint8 copies (gathering 64-bit words is several times faster)."""
    desc_a = np.ascontiguousarray(desc_a)
    desc_b = np.ascontiguousarray(desc_b)
    if desc_a.shape[1] % 8:
        return hamming(desc_a[ia], desc_b[ib])
    x = np.take(desc_a.view(np.uint64), ia, axis=0)
    x ^= np.take(desc_b.view(np.uint64), ib, axis=0)
    return _word_sums(np.bitwise_count(x))


def _word_sums(counts: NDArray[np.uint8]) -> NDArray[np.int32]:
    """(N,) row sums of (N,W) per-word bit counts, a column at a time (a sum over axis 1
    of so short rows is several times slower)."""
    out = counts[:, 0].astype(np.int32)
    for j in range(1, counts.shape[1]):
        out += counts[:, j]
    return out


def _may_decide(dist: NDArray[np.int64], max_distance: int, ratio: float
                ) -> NDArray[np.bool_]:
    """The candidate pairs that can decide a best match under a distance limit and a
    ratio test. A pair farther than max_distance / ratio can be neither an accepted best
    match nor the second best that vetoes one (best <= max_distance < ratio * it), nor
    the best partner, the other way, of a point that has an accepted match. Dropping
    the others (most pairs: ORB distances of unrelated points are around 128) leaves
    the matches as they were, with less to sort."""
    if ratio <= 0:
        return np.ones(dist.shape, dtype=bool)
    return dist <= max_distance / min(ratio, 1.0)


def guided_match(pred_uv: FloatArray, radius_px: FloatArray, query_desc: NDArray[np.uint8],
                 kp_uv: FloatArray, kp_desc: NDArray[np.uint8], max_distance: int = 64,
                 ratio: float = 0.9) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Match each query (a projected landmark at ``pred_uv`` (N,2) with search radius
    ``radius_px`` (N,) and descriptor (N,32)) to the best keypoint within its radius.

    Accepts a match when its distance <= max_distance and the second best within the
    radius is not within ``ratio``; each keypoint is used once (best distance wins).
    Returns (query indices, keypoint indices).
    """
    if pred_uv.shape[0] == 0 or kp_uv.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    r_max = float(np.max(radius_px))
    # Every (query, keypoint) pair within r_max, as arrays (half the time of per-query
    # lists from query_ball_point), in query then keypoint order as those lists were.
    near = cKDTree(pred_uv).sparse_distance_matrix(cKDTree(kp_uv), r_max,
                                                    output_type="ndarray")
    if near.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    # in query then keypoint order: one int64 key (lexsort on two took 1.2 ms a frame)
    m = kp_uv.shape[0]
    flat = np.sort(near["i"].astype(np.int64) * m + near["j"])
    q_idx, k_idx = np.divmod(flat, m)
    d_px = np.linalg.norm(kp_uv[k_idx] - pred_uv[q_idx], axis=1)
    inside = d_px <= radius_px[q_idx]
    q_idx, k_idx = q_idx[inside], k_idx[inside]
    if q_idx.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    dist = hamming_pairs(query_desc, kp_desc, q_idx, k_idx).astype(np.int64)
    keep = _may_decide(dist, max_distance, ratio)
    q_idx, k_idx, dist = q_idx[keep], k_idx[keep], dist[keep]
    if q_idx.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    # best and second best per query (stable: equal distances keep keypoint order)
    span = 8 * query_desc.shape[1] + 1
    order = np.argsort(q_idx * span + dist, kind="stable")
    q_s, k_s, d_s = q_idx[order], k_idx[order], dist[order]
    first = np.ones(q_s.size, dtype=bool)
    first[1:] = q_s[1:] != q_s[:-1]
    best_pos = np.nonzero(first)[0]
    second_ok = np.ones(best_pos.size, dtype=bool)
    has_second = best_pos + 1 < q_s.size
    nxt = np.minimum(best_pos + 1, q_s.size - 1)
    same = has_second & (q_s[nxt] == q_s[best_pos])
    second_ok[same] = d_s[best_pos[same]] < ratio * d_s[nxt[same]]
    good = (d_s[best_pos] <= max_distance) & second_ok
    bq, bk, bd = q_s[best_pos][good], k_s[best_pos][good], d_s[best_pos][good]
    # one query per keypoint: keep the lowest distance (then the lowest query)
    order = np.argsort(bk * span + bd, kind="stable")
    bk_s = bk[order]
    uniq = np.ones(bk_s.size, dtype=bool)
    uniq[1:] = bk_s[1:] != bk_s[:-1]
    keep = order[uniq]
    return bq[keep], bk[keep]


def mutual_matches(desc_a: NDArray[np.uint8], desc_b: NDArray[np.uint8],
                   max_distance: int = 50, ratio: float = 0.8,
                   allowed: NDArray[np.bool_] | None = None
                   ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Mutual nearest neighbours between two descriptor sets, with a ratio test;
    ``allowed`` (N,M) masks pairs out (e.g. by an epipolar gate).

    A sparse gate (an epipolar band leaves a few percent of the pairs) is matched on its
    allowed pairs alone (vectorised, about 1 ms for 800 x 800 at a 2 px band); a dense
    or absent one by OpenCV's brute-force Hamming matcher with the mask (SIMD popcount:
    about 2 ms for 800 x 800, against 35 ms for numpy all-pairs distances). Both keep
    the lowest index among equal distances, as OpenCV does, so they agree exactly.
    """
    if allowed is not None:  # np.flatnonzero: far faster than a 2-D np.nonzero
        return mutual_matches_among(desc_a, desc_b, np.flatnonzero(allowed), max_distance,
                                    ratio, allowed=allowed)
    if desc_a.shape[0] == 0 or desc_b.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return _mutual_matches_cv(desc_a, desc_b, max_distance, ratio, None)


def mutual_matches_among(desc_a: NDArray[np.uint8], desc_b: NDArray[np.uint8],
                         flat: NDArray[np.int64], max_distance: int = 50, ratio: float = 0.8,
                         allowed: NDArray[np.bool_] | None = None
                         ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """``mutual_matches`` over the candidate pairs ``flat`` = i * len(desc_b) + j
    (ascending), such as ``epipolar_pairs`` gives; ``allowed``: their (N,M) mask, if the
    caller has it (OpenCV's path for many pairs takes a mask)."""
    n_a, n_b = desc_a.shape[0], desc_b.shape[0]
    empty = np.zeros(0, np.int64)
    if n_a == 0 or n_b == 0:
        return empty, empty
    if flat.size <= _SPARSE_PAIRS_PER_ROW * n_a:
        ia, ib = np.divmod(flat, n_b)
        return _mutual_matches_pairs(desc_a, desc_b, ia, ib, max_distance, ratio)
    if allowed is None:
        allowed = np.zeros(n_a * n_b, dtype=bool)
        allowed[flat] = True
        allowed = allowed.reshape(n_a, n_b)
    return _mutual_matches_cv(desc_a, desc_b, max_distance, ratio, allowed)


def epipolar_pairs(lines: NDArray[np.float32], pts: FloatArray, gate_px: float,
                   rows: int = 32) -> NDArray[np.int64]:
    """Flat indices i * M + j (ascending) of the pairs whose point ``pts[j]`` (M,2)
    lies within ``gate_px`` of line ``lines[i]`` ((N,3), scaled so that l . (u, v, 1) is
    the distance in pixels).

    In blocks of ``rows`` lines through one buffer: the whole N x M distance matrix (900
    x 900 float32, 3.2 MB) was a fresh allocation per call, and the new-landmark step
    took 14.0-16.2 ms a keyframe with it against 11.0-14.9 in blocks (tools/bench_slam.py,
    three runs each; docs/localization.md, "Per frame" step 6). The gate's booleans go
    into one (N,M) array and one flatnonzero: a flatnonzero per block cost a third more.
    """
    n, m = lines.shape[0], pts.shape[0]
    if n == 0 or m == 0:
        return np.zeros(0, np.int64)
    pts_h = np.ascontiguousarray(np.c_[pts, np.ones(m)].T, dtype=np.float32)  # (3,M)
    dist = np.empty((min(rows, n), m), np.float32)
    near = np.empty((n, m), bool)
    for start in range(0, n, rows):
        k = min(rows, n - start)
        d = np.matmul(lines[start:start + k], pts_h, out=dist[:k])
        np.abs(d, out=d)
        np.less_equal(d, gate_px, out=near[start:start + k])
    return np.flatnonzero(near)


def _mutual_matches_pairs(desc_a: NDArray[np.uint8], desc_b: NDArray[np.uint8],
                          ia: NDArray[np.int64], ib: NDArray[np.int64], max_distance: int,
                          ratio: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """``mutual_matches`` over the candidate pairs (ia[p], ib[p]) (row-major order)."""
    empty = np.zeros(0, np.int64)
    if ia.size == 0:
        return empty, empty
    ia = ia.astype(np.int64)
    ib = ib.astype(np.int64)
    dist = hamming_pairs(desc_a, desc_b, ia, ib).astype(np.int64)
    keep = _may_decide(dist, max_distance, ratio)
    ia, ib, dist = ia[keep], ib[keep], dist[keep]
    if ia.size == 0:
        return empty, empty
    # Sorts on one int64 key (several times faster than lexsort). Forward: best and
    # second best b of each a; the pairs come in row-major order and the sort is stable,
    # so equal distances keep the lowest b index.
    span = 8 * desc_a.shape[1] + 1  # distances are 0 .. 8 * bytes
    order = np.argsort(ia * span + dist, kind="stable")
    a_s, b_s, d_s = ia[order], ib[order], dist[order]
    first = np.ones(a_s.size, dtype=bool)
    first[1:] = a_s[1:] != a_s[:-1]
    best = np.nonzero(first)[0]
    nxt = np.minimum(best + 1, a_s.size - 1)
    has_second = (best + 1 < a_s.size) & (a_s[nxt] == a_s[best])
    keep = d_s[best] <= max_distance
    keep &= ~has_second | (d_s[best] < ratio * d_s[nxt])
    qa, qb = a_s[best][keep], b_s[best][keep]
    # backward: best a of each b (equal distances: the lowest a index)
    order = np.argsort((ib * span + dist) * desc_a.shape[0] + ia)
    b_s2, a_s2 = ib[order], ia[order]
    first = np.ones(b_s2.size, dtype=bool)
    first[1:] = b_s2[1:] != b_s2[:-1]
    back = np.full(desc_b.shape[0], -1, np.int64)
    back[b_s2[first]] = a_s2[first]
    mutual = back[qb] == qa
    return qa[mutual], qb[mutual]


def _mutual_matches_cv(desc_a: NDArray[np.uint8], desc_b: NDArray[np.uint8],
                       max_distance: int, ratio: float,
                       allowed: NDArray[np.bool_] | None
                       ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    n_b = desc_b.shape[0]
    mask = None if allowed is None else np.ascontiguousarray(allowed, dtype=np.uint8)
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    fwd = bf.knnMatch(desc_a, desc_b, k=2, mask=mask)
    bwd = bf.knnMatch(desc_b, desc_a, k=1, mask=None if mask is None else mask.T.copy())
    back = np.full(n_b, -1, np.int64)
    for ms in bwd:
        if ms:
            back[ms[0].queryIdx] = ms[0].trainIdx
    ia, ib = [], []
    for ms in fwd:
        if not ms:
            continue
        best = ms[0]
        if best.distance > max_distance:
            continue
        if len(ms) > 1 and best.distance >= ratio * ms[1].distance:
            continue
        if back[best.trainIdx] != best.queryIdx:
            continue
        ia.append(best.queryIdx)
        ib.append(best.trainIdx)
    return np.asarray(ia, np.int64), np.asarray(ib, np.int64)
