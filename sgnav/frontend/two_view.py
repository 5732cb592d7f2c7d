"""Two-view initialization for runs without a known initial motion (pure numerics).

As in ORB-SLAM: from matched ideal pixels of two frames, a homography (planar or
low-parallax scene) and an essential matrix (general scene) are both fitted by RANSAC
and scored by their symmetric transfer errors, truncated at the chi-square bound of
one or two degrees of freedom; the homography is chosen when ``R_H = S_H / (S_H + S_F)
> 0.45``. The chosen model is decomposed into the rotation and the translation's
direction, keeping the solution that puts most points in front of both cameras with
enough parallax. The scale is not visual: the caller takes it from the odometry over
the same interval (``scale_to_odometry``).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import cv2
import numpy as np
from numpy.typing import NDArray

from sgnav.frontend.triangulation import TriangulationChecks, triangulate
from sgnav.geometry import hat, so3_exp

FloatArray = NDArray[np.float64]


class TwoViewModel(Enum):
    ESSENTIAL = "essential"
    HOMOGRAPHY = "homography"


@dataclass(frozen=True)
class TwoViewConfig:
    """sigma_px: pixel noise (px, scaled by the image size by the caller);
    ransac_confidence; min_inliers; min_parallax_rad: median parallax of the
    triangulated inliers; homography_ratio: R_H above which H is chosen."""

    sigma_px: float = 1.0
    ransac_confidence: float = 0.999
    min_inliers: int = 50
    min_parallax_rad: float = np.deg2rad(1.0)
    homography_ratio: float = 0.45
    min_good_ratio: float = 0.7  # of inliers in front with parallax, for the best solution
    # With odometry, candidate matches lie within this fraction of the image width of
    # the epipolar line of the odometry's motion (the caller's gate).
    odometry_gate_frac: float = 0.03


@dataclass(frozen=True)
class TwoViewResult:
    """Camera b in camera a, ``T_a_b`` (4,4), with unit translation; inlier mask (N,);
    the model used; its score ratio R_H; median parallax (rad) of the inliers."""

    T_a_b: FloatArray
    inliers: NDArray[np.bool_]
    model: TwoViewModel
    ratio_h: float
    parallax_rad: float


_CHI2_1DOF = 3.841
_CHI2_2DOF = 5.991


def _score_h(H: FloatArray, ua: FloatArray, ub: FloatArray, sigma: float) -> FloatArray:
    """Per-match ORB-SLAM score of a homography (both transfer directions)."""
    def transfer(M: FloatArray, u: FloatArray) -> FloatArray:
        p = np.c_[u, np.ones(len(u))] @ M.T
        return p[:, :2] / np.where(np.abs(p[:, 2:]) > 1e-12, p[:, 2:], 1e-12)

    try:
        Hinv = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return np.zeros(len(ua))
    e1 = np.sum((transfer(H, ua) - ub) ** 2, axis=1) / sigma**2
    e2 = np.sum((transfer(Hinv, ub) - ua) ** 2, axis=1) / sigma**2
    return np.where(e1 < _CHI2_2DOF, _CHI2_2DOF - e1, 0.0) + np.where(
        e2 < _CHI2_2DOF, _CHI2_2DOF - e2, 0.0)


def _score_f(F: FloatArray, ua: FloatArray, ub: FloatArray, sigma: float) -> FloatArray:
    """Per-match ORB-SLAM score of a fundamental matrix (distances to both epipolar
    lines, bounded by the 1-dof chi-square but scored on the 2-dof scale)."""
    ha = np.c_[ua, np.ones(len(ua))]
    hb = np.c_[ub, np.ones(len(ub))]
    lb = ha @ F.T
    la = hb @ F
    num = np.sum(hb * lb, axis=1) ** 2
    e1 = num / (np.sum(lb[:, :2] ** 2, axis=1) + 1e-12) / sigma**2
    e2 = num / (np.sum(la[:, :2] ** 2, axis=1) + 1e-12) / sigma**2
    return np.where(e1 < _CHI2_1DOF, _CHI2_2DOF - e1, 0.0) + np.where(
        e2 < _CHI2_1DOF, _CHI2_2DOF - e2, 0.0)


def _check_solution(K: FloatArray, R_b_a: FloatArray, t_b_a: FloatArray, ua: FloatArray,
                    ub: FloatArray, checks: TriangulationChecks
                    ) -> tuple[int, float, NDArray[np.bool_]]:
    """(points in front with parallax, median parallax, mask) of one decomposition."""
    T_a_b = np.eye(4)
    T_a_b[:3, :3] = R_b_a.T
    T_a_b[:3, 3] = -R_b_a.T @ t_b_a
    pts, ok = triangulate(K, np.eye(4), T_a_b, ua, ub, checks)
    if not ok.any():
        return 0, 0.0, ok
    ra = pts[ok]
    rb = pts[ok] - T_a_b[:3, 3]
    cos = np.sum(ra * rb, axis=1) / (np.linalg.norm(ra, axis=1) * np.linalg.norm(rb, axis=1))
    return int(ok.sum()), float(np.median(np.arccos(np.clip(cos, -1, 1)))), ok


def two_view_pose(K: FloatArray, uv_a: FloatArray, uv_b: FloatArray,
                  config: TwoViewConfig | None = None, seed: int = 0,
                  T_a_b_prior: FloatArray | None = None) -> TwoViewResult | None:
    """Relative pose of camera b in camera a from matched ideal pixels (N,2) each, up
    to scale (unit translation); None when the geometry is not well determined (too
    few inliers, too little parallax, or an ambiguous decomposition).

    ``T_a_b_prior`` (4,4), e.g. the odometry's camera motion, breaks the two-fold
    ambiguity of a homography (two solutions with every point in front): the one
    whose translation direction is closer to the prior's is kept."""
    c = config or TwoViewConfig()
    n = uv_a.shape[0]
    if n < max(c.min_inliers, 8):
        return None
    cv2.setRNGSeed(seed)
    thr = np.sqrt(_CHI2_2DOF) * c.sigma_px
    try:
        H, mask_h = cv2.findHomography(uv_a, uv_b, cv2.RANSAC, thr,
                                       confidence=c.ransac_confidence)
        E, mask_e = cv2.findEssentialMat(uv_a, uv_b, K, cv2.RANSAC, c.ransac_confidence,
                                         np.sqrt(_CHI2_1DOF) * c.sigma_px)
    except cv2.error:
        # degenerate input (identical or collinear points): OpenCV's solvers assert
        return None
    if E is None or E.shape != (3, 3):
        return None
    Kinv = np.linalg.inv(K)
    F = Kinv.T @ E @ Kinv
    s_h = float(_score_h(H, uv_a, uv_b, c.sigma_px).sum()) if H is not None else 0.0
    s_f = float(_score_f(F, uv_a, uv_b, c.sigma_px).sum())
    ratio_h = s_h / max(s_h + s_f, 1e-12)
    checks = TriangulationChecks(min_parallax_rad=0.0, max_reprojection_px=4.0 * c.sigma_px,
                                 min_depth_m=1e-6, max_depth_m=1e6)
    candidates: list[tuple[FloatArray, FloatArray]] = []
    if ratio_h > c.homography_ratio and H is not None:
        model = TwoViewModel.HOMOGRAPHY
        inl = mask_h.ravel().astype(bool)
        _, Rs, ts, _ = cv2.decomposeHomographyMat(H, K)
        for R, t in zip(Rs, ts, strict=True):
            norm = np.linalg.norm(t)
            if norm > 1e-9:
                candidates.append((np.asarray(R), np.asarray(t).ravel() / norm))
    else:
        model = TwoViewModel.ESSENTIAL
        inl = mask_e.ravel().astype(bool)
        R1, R2, t = cv2.decomposeEssentialMat(E)
        t = t.ravel()
        candidates = [(R1, t), (R1, -t), (R2, t), (R2, -t)]
    if inl.sum() < c.min_inliers or not candidates:
        # no candidate: a homography of a camera that did not move (zero translation)
        return None
    ua, ub = uv_a[inl], uv_b[inl]
    scored = [(_check_solution(K, R, t, ua, ub, checks), R, t) for R, t in candidates]
    scored.sort(key=lambda x: -x[0][0])
    best_good = scored[0][0][0]
    rivals = [x for x in scored if x[0][0] > 0.7 * best_good]
    if len(rivals) > 1 and T_a_b_prior is not None and np.linalg.norm(T_a_b_prior[:3, 3]) > 0:
        d_prior = T_a_b_prior[:3, 3] / np.linalg.norm(T_a_b_prior[:3, 3])
        # candidate (R_b_a, t_b_a): camera b's centre in a is -R^T t
        rivals.sort(key=lambda x: -float(-(x[1].T @ x[2]) @ d_prior))
        rivals = rivals[:1]
    if len(rivals) > 1:
        return None
    (good, parallax, ok), R, t = rivals[0]
    if good < c.min_good_ratio * inl.sum():
        return None
    if parallax < c.min_parallax_rad:
        return None
    mask = np.zeros(n, dtype=bool)
    mask[np.nonzero(inl)[0][ok]] = True
    T_a_b = np.eye(4)
    T_a_b[:3, :3] = R.T
    T_a_b[:3, 3] = -R.T @ t
    return TwoViewResult(T_a_b, mask, model, ratio_h, parallax)


def scale_to_odometry(T_cama_camb_unit: FloatArray, T_body_cam: FloatArray,
                      T_a_b_odometry: FloatArray) -> tuple[FloatArray, float]:
    """The body motion ``T_a_b`` (4,4) of the visual relative pose (camera b in camera
    a, unit translation) with the scale whose body translation best matches the
    odometry's (least squares, lever arm of the camera mount included); and that scale.
    """
    T_cam_body = np.linalg.inv(T_body_cam)
    R_bc = T_body_cam[:3, :3]
    R_ab = R_bc @ T_cama_camb_unit[:3, :3] @ R_bc.T
    # body translation(s) = s * R_bc t_c + t_bc - R_ab t_bc
    d = R_bc @ T_cama_camb_unit[:3, 3]
    c0 = T_body_cam[:3, 3] - R_ab @ T_body_cam[:3, 3]
    target = T_a_b_odometry[:3, 3] - c0
    s = float(max(d @ target / max(d @ d, 1e-12), 0.0))
    T_c = T_cama_camb_unit.copy()
    T_c[:3, 3] *= s
    return T_body_cam @ T_c @ T_cam_body, s


def rotation_only(K: FloatArray, uv_a: FloatArray, uv_b: FloatArray, min_inliers: int,
                  max_px: float = 2.0, seed: int = 0) -> FloatArray | None:
    """The rotation ``R_a_b`` (3,3) of camera b in camera a when the matched ideal pixels
    (N,2) each are explained by a rotation about the camera centre alone (a camera that
    turns but has not moved far enough for parallax); None when fewer than
    ``min_inliers`` (and half the matches) fit within ``max_px``.

    The homography of a pure rotation is K R_b_a K^-1: RANSAC's homography gives the
    candidate rotation, which is then refitted (Kabsch) to the inliers' bearings and
    checked against every match, so that a translating camera over a plane (also a
    homography) is not taken for a turning one."""
    n = uv_a.shape[0]
    if n < max(min_inliers, 8):
        return None
    cv2.setRNGSeed(seed)
    H, _ = cv2.findHomography(uv_a.astype(np.float64), uv_b.astype(np.float64), cv2.RANSAC,
                              max_px)
    if H is None:
        return None
    Kinv = np.linalg.inv(K)
    M = Kinv @ H @ K
    U, _, Vt = np.linalg.svd(M)
    R_b_a = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    fa = np.c_[uv_a, np.ones(n)] @ Kinv.T
    fa /= np.linalg.norm(fa, axis=1, keepdims=True)
    fb = np.c_[uv_b, np.ones(n)] @ Kinv.T
    fb /= np.linalg.norm(fb, axis=1, keepdims=True)
    inl = np.zeros(n, dtype=bool)
    for _ in range(2):  # inliers of the rotation, then the rotation of the inliers
        p = (fa @ R_b_a.T) @ K.T
        inl = np.linalg.norm(p[:, :2] / p[:, 2:3] - uv_b, axis=1) < max_px
        if np.count_nonzero(inl) < 3:
            return None
        U, _, Vt = np.linalg.svd(fb[inl].T @ fa[inl])
        R_b_a = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    p = (fa @ R_b_a.T) @ K.T
    inl = (p[:, 2] > 0) & (np.linalg.norm(p[:, :2] / p[:, 2:3] - uv_b, axis=1) < max_px)
    count = int(np.count_nonzero(inl))
    if count < min_inliers or count < 0.5 * n:
        return None
    return R_b_a.T


def _sampson(E: FloatArray, xa: FloatArray, xb: FloatArray) -> FloatArray:
    """Signed Sampson distances (N,) of normalized matches xa, xb (N,3) to ``E``."""
    Ea = xa @ E.T
    Eb = xb @ E
    num = np.sum(xb * Ea, axis=1)
    den = np.sqrt(Ea[:, 0] ** 2 + Ea[:, 1] ** 2 + Eb[:, 0] ** 2 + Eb[:, 1] ** 2) + 1e-15
    return num / den


def rotation_for_translation(K: FloatArray, uv_a: FloatArray, uv_b: FloatArray,
                             T_a_b_known: FloatArray, axes_b: FloatArray, sigma_px: float,
                             min_inliers: int, seed: int = 0) -> tuple[FloatArray, int] | None:
    """The rotation ``R_a_b`` (3,3) of camera b in camera a that, with the translation of
    ``T_a_b_known`` (4,4; camera b in camera a, metric) held, best explains the matched
    ideal pixels (N,2) each, correcting the known rotation about the unit axes ``axes_b``
    (3,k) of camera b alone; and its inlier count. None with fewer than ``min_inliers``.

    For a motion whose translation is known better than its rotation (a head manoeuvre
    commanded to the millimetre, on a head that rolls and pitches a few degrees): RANSAC's
    essential matrix picks the inliers, and a Gauss-Newton fit (Huber-weighted Sampson
    distances) corrects the rotation. A turn about ``z x t`` (a pan, for a sideways step)
    moves points along their epipolar lines just as depth does, so the images alone
    cannot give it: the caller's axes say what may move (the head's roll and pitch),
    and a roll's share of pan follows from its share of turn about the optical axis."""
    n = uv_a.shape[0]
    t_ab = T_a_b_known[:3, 3]
    if n < max(min_inliers, 8) or np.linalg.norm(t_ab) < 1e-9:
        return None
    cv2.setRNGSeed(seed)
    try:
        E, mask = cv2.findEssentialMat(uv_a, uv_b, K, cv2.RANSAC, 0.999,
                                       np.sqrt(_CHI2_1DOF) * sigma_px)
    except cv2.error:
        return None
    if E is None or E.shape != (3, 3):
        return None
    inl = mask.ravel().astype(bool)
    if inl.sum() < min_inliers:
        return None
    R_b_a = T_a_b_known[:3, :3].T
    t_b_a = -R_b_a @ t_ab
    t_b_a = t_b_a / np.linalg.norm(t_b_a)
    basis = np.asarray(axes_b, dtype=float).reshape(3, -1)
    Kinv = np.linalg.inv(K)
    xa = np.c_[uv_a[inl], np.ones(inl.sum())] @ Kinv.T
    xb = np.c_[uv_b[inl], np.ones(inl.sum())] @ Kinv.T
    sigma_n = sigma_px / (0.5 * (K[0, 0] + K[1, 1]))
    huber = 1.345 * sigma_n
    for _ in range(10):
        r0 = _sampson(hat(t_b_a) @ R_b_a, xa, xb)
        J = np.empty((r0.size, basis.shape[1]))
        for k in range(basis.shape[1]):  # numeric Jacobian: two or three parameters
            J[:, k] = (_sampson(hat(t_b_a) @ so3_exp(1e-6 * basis[:, k]) @ R_b_a, xa, xb)
                       - r0) / 1e-6
        a = np.abs(r0)
        wts = np.where(a <= huber, 1.0, huber / np.maximum(a, 1e-15))
        H = J.T @ (J * wts[:, None])
        step = -np.linalg.solve(H + 1e-12 * np.eye(basis.shape[1]), J.T @ (wts * r0))
        R_b_a = so3_exp(basis @ step) @ R_b_a
        if np.linalg.norm(step) < 1e-8:
            break
    r = _sampson(hat(t_b_a) @ R_b_a, xa, xb)
    count = int(np.count_nonzero(np.abs(r) < np.sqrt(_CHI2_1DOF) * sigma_n))
    if count < min_inliers:
        return None
    return R_b_a.T, count
