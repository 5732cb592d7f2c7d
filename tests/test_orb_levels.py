"""ORB keypoint coordinates at coarse pyramid levels: OpenCV reports them half a level
pixel up and left of the image feature; the extractor corrects that."""

import cv2
import numpy as np

from sgnav.camera import CameraModel
from sgnav.frontend.corners import level_quotas
from sgnav.frontend.features import Detector, OrbConfig, OrbExtractor, level_offset_px
from tests.test_corners import _texture as fine_texture


def _texture(seed: int, w: int = 640, h: int = 480) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w), np.float32)
    for cell in (3, 7, 15, 31):
        small = rng.normal(size=(h // cell + 2, w // cell + 2)).astype(np.float32)
        img += cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)[:h, :w] * cell ** 0.5
    img = (img - img.min()) / (img.max() - img.min()) * 255
    return img.astype(np.uint8)


def _mirror_bias(extract, img: np.ndarray, axis: int, levels: range) -> float:
    """Mean over ``levels`` of the median keypoint offset (px, along ``axis``) found by
    detecting on ``img`` and on its mirror image: an unbiased detector gives 0."""
    n = img.shape[1 - axis]
    a = extract(img)
    b = extract(cv2.flip(img, 1 if axis == 0 else 0))
    bu = b.uv.copy()
    bu[:, axis] = (n - 1) - bu[:, axis]
    out = []
    for o in levels:
        A, B = a.uv[a.octave == o], bu[b.octave == o]
        d = np.linalg.norm(A[:, None] - B[None], axis=2)
        j = d.argmin(axis=1)
        ok = d[np.arange(len(A)), j] < 2.0 * 1.2 ** o
        assert ok.sum() >= 15, (o, ok.sum())
        out.append(np.median(A[ok, axis] - B[j[ok], axis]) / 2)
    return float(np.mean(out))


def test_level_offset_formula():
    assert np.allclose(level_offset_px(np.array([0, 1, 3]), 1.2),
                       [0.0, 0.1, 0.5 * (1.2**3 - 1)])


def test_coarse_level_keypoints_are_not_shifted_up_left():
    camera = CameraModel(640, 480, np.array([[420.0, 0, 319.5], [0, 420.0, 239.5], [0, 0, 1]]),
                         np.zeros(5))
    ex = OrbExtractor(camera, OrbConfig(n_features=2000, level_offset=True))
    img = _texture(3)
    levels = range(3, 8)
    expected = -float(np.mean(level_offset_px(np.arange(3, 8), 1.2)))  # -0.79 px

    def raw(image):
        f = ex.extract(image)
        f.uv[:] = f.uv - level_offset_px(f.octave, 1.2)[:, None]  # what OpenCV reports
        return f

    for axis in (0, 1):
        b_raw = _mirror_bias(raw, img, axis, levels)
        b_fixed = _mirror_bias(ex.extract, img, axis, levels)
        assert b_raw < 0.6 * expected, (axis, b_raw)   # OpenCV's: up/left by ~0.8 px
        assert abs(b_fixed) < 0.3, (axis, b_fixed)      # corrected


def test_a_blurred_frame_keeps_every_levels_share_of_keypoints():
    """The default pick is per level: a blurred, finely textured frame still gets each
    pyramid level's geometric share. The pooled pick by response drifts to the coarse levels there
    (none of 1000 on level 0 at a 4 px blur), which locate coarsely."""
    camera = CameraModel(640, 480, np.array([[420.0, 0, 319.5], [0, 420.0, 239.5],
                                             [0, 0, 1]]), np.zeros(5))
    blurred = cv2.cvtColor(cv2.GaussianBlur(fine_texture(1, 640, 480), (0, 0), 4.0),
                           cv2.COLOR_GRAY2BGR)
    config = OrbConfig()
    assert config.detector is Detector.PER_LEVEL
    per_level = np.bincount(OrbExtractor(camera, config).extract(blurred).octave,
                            minlength=config.n_levels)
    quotas = level_quotas(1000, config.n_levels, config.scale_factor)
    assert np.all(per_level >= 0.9 * quotas), (per_level, quotas)
    pooled = np.bincount(OrbExtractor(camera, OrbConfig(detector=Detector.POOLED))
                         .extract(blurred).octave, minlength=config.n_levels)
    assert pooled[:2].sum() < 0.25 * per_level[:2].sum(), pooled
