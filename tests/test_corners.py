"""FAST under a mask of empty cells, detected on crops of the mask's rectangles: the
same corners, responses and order as OpenCV's detection over the whole masked image."""

import cv2
import numpy as np
import pytest

from sgnav.frontend.corners import mask_rectangles, masked_fast


def _texture(seed: int, w: int, h: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w), np.float32)
    for cell in (2, 5, 13):
        small = rng.normal(size=(h // cell + 2, w // cell + 2)).astype(np.float32)
        img += cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)[:h, :w] * cell ** 0.5
    return ((img - img.min()) / (img.max() - img.min()) * 255).astype(np.uint8)


def _cell_mask(seed: int, w: int, h: int, margin: int, cols: int, rows: int) -> np.ndarray:
    empty = np.random.default_rng(seed).random((rows, cols)) < 0.3
    mask = np.zeros((h, w), np.uint8)
    mask[margin:h - margin, margin:w - margin] = cv2.resize(
        empty.astype(np.uint8) * 255, (w - 2 * margin, h - 2 * margin),
        interpolation=cv2.INTER_NEAREST)
    return mask


@pytest.mark.parametrize("seed", range(6))
def test_masked_fast_matches_opencv_masked_detection(seed):
    w, h = 401 + 37 * seed, 203 + 11 * seed
    img = _texture(seed, w, h)
    mask = _cell_mask(seed, w, h, margin=19, cols=(w - 38) // 32, rows=(h - 38) // 32)
    fast = cv2.FastFeatureDetector_create(5, True)
    kps = fast.detect(img, mask)
    xy, resp = masked_fast(img, fast, mask)
    assert len(kps) > 200
    np.testing.assert_array_equal(xy, cv2.KeyPoint_convert(kps).astype(np.float64))
    np.testing.assert_array_equal(resp, [k.response for k in kps])


def test_mask_rectangles_tile_the_mask_once():
    mask = _cell_mask(3, 500, 300, margin=19, cols=14, rows=8)
    cover = np.zeros(mask.shape, np.int64)
    for y0, y1, x0, x1 in mask_rectangles(mask):
        cover[y0:y1, x0:x1] += 1
    np.testing.assert_array_equal(cover, (mask != 0).astype(np.int64))
    assert mask.any()
