"""Front-end statistics of a localized run, the figures that compare one camera's
sequences with another's (the hard simulator against real footage): keypoints per
frame, the guided matching's inlier ratio, track length, the spread of the
reprojection residuals at the estimated poses, frames lost and keyframes. Pure
numerics over the Localizer's public queries.

Percentiles are numpy's (linear interpolation); a figure over no values is None.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sgnav.errors import LocalizationError
from sgnav.localization.localizer import FrameResult, Localizer, Observations
from sgnav.localization.state import FloatArray

MAD_TO_SIGMA = 1.4826  # a Gaussian's sigma over its median absolute deviation
_MIN_DEPTH_M = 1e-9  # a point at or behind the camera has no pixel


def percentiles(values: Sequence[float] | FloatArray, names: dict[str, float]
                ) -> dict[str, float | None]:
    """``{name: the q-th percentile of values}`` for each (name, q in 0..100); None
    for every name when there are no values."""
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return dict.fromkeys(names)
    return {name: float(np.percentile(a, q)) for name, q in names.items()}


def robust_sigma(values: FloatArray) -> float | None:
    """1.4826 times the median absolute deviation from the median of ``values`` (N,): a
    Gaussian's sigma that outliers barely move; None without values."""
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return None
    return float(MAD_TO_SIGMA * np.median(np.abs(a - np.median(a))))


def reprojection_residuals_px(K: FloatArray, T_world_cam: FloatArray, p_world: FloatArray,
                              uv_px: FloatArray) -> FloatArray:
    """(N,2) projected minus measured pixel of each observation: point ``p_world`` (N,3,
    m) through the pinhole ``K`` (3,3) at camera pose ``T_world_cam`` (N,4,4), against
    ``uv_px`` (N,2, undistorted); NaN rows where the point is not in front."""
    R_world_cam, t_world_cam = T_world_cam[:, :3, :3], T_world_cam[:, :3, 3]
    p_cam = np.einsum("nji,nj->ni", R_world_cam, p_world - t_world_cam)
    z = p_cam[:, 2]
    front = z > _MIN_DEPTH_M
    uv = np.full((len(z), 2), np.nan)
    pix = p_cam[front] @ K.T
    uv[front] = pix[:, :2] / pix[:, 2:3]
    return uv - uv_px


def track_lengths(landmark_ids: NDArray[np.int64]) -> NDArray[np.int64]:
    """(M,) observations of each distinct landmark among ``landmark_ids`` (N,)."""
    return np.unique(landmark_ids, return_counts=True)[1]


def residual_stats(residuals_px: FloatArray) -> dict[str, Any]:
    """Spread of (N,2) residuals (NaN rows: not in front): median and p95 of their length
    (px), the robust sigma of their u and v components together (px), the counts."""
    ok = np.all(np.isfinite(residuals_px), axis=1)
    r = residuals_px[ok]
    norms = np.linalg.norm(r, axis=1)
    return {**percentiles(norms, {"median_px": 50, "p95_px": 95}),
            "robust_sigma_px": robust_sigma(r.ravel()),
            "observations": int(ok.sum()), "not_in_front": int((~ok).sum())}


def frame_stats(results: Sequence[FrameResult]) -> dict[str, Any]:
    """Keypoints per frame, the guided-match inlier ratio (inliers / matches) of the
    tracker's tracked frames, frames lost (and the tracker's inliers in each, in
    order) and keyframes over ``results``."""
    n = len(results)
    keypoints = [0 if r.keypoints_uv is None else len(r.keypoints_uv) for r in results]
    ratios = [r.inliers / r.matches for r in results if r.tracked and r.guided and r.matches]
    lost = sum(1 for r in results if not r.tracked)
    keyframes = sum(1 for r in results if r.keyframe is not None)
    return {
        "frames": n,
        "keypoints_per_frame": percentiles(keypoints, {"median": 50, "p5": 5, "p95": 95}),
        "inlier_ratio": {**percentiles(ratios, {"median": 50, "p5": 5, "p95": 95}),
                         "frames": len(ratios)},
        "frames_lost": {"count": lost, "fraction": lost / n if n else None,
                        "guided_inliers": [r.inliers for r in results
                                           if r.guided and not r.tracked]},
        "keyframes_fraction": keyframes / n if n else None,
    }


def map_stats(K: FloatArray, frames: NDArray[np.int64], T_world_cam: FloatArray,
              landmark_ids: NDArray[np.int64], p_world: FloatArray, obs: Observations
              ) -> dict[str, Any]:
    """Track lengths and reprojection residuals of the observations ``obs`` at the
    trajectory (frame indices (F,), ``T_world_cam`` (F,4,4)) and the map (ids (M,)
    ascending, positions (M,3) m), through the pinhole ``K`` (3,3)."""
    row_of_frame = {int(f): i for i, f in enumerate(frames)}
    rows = np.array([row_of_frame[int(f)] for f in obs.frames], dtype=np.int64)
    cols = np.minimum(np.searchsorted(landmark_ids, obs.landmark_ids), len(landmark_ids) - 1)
    if obs.landmark_ids.size and np.any(landmark_ids[cols] != obs.landmark_ids):
        raise LocalizationError("an observation's landmark is not in the map")
    res = reprojection_residuals_px(K, T_world_cam[rows].reshape(-1, 4, 4),
                                    p_world[cols].reshape(-1, 3), obs.uv_ideal_px)
    lengths = track_lengths(obs.landmark_ids)
    track = {**percentiles(lengths, {"median": 50, "p95": 95}),
             "mean": float(lengths.mean()) if lengths.size else None,
             "landmarks": int(lengths.size)}
    return {"track_length": track, "reprojection": residual_stats(res)}


def frontend_stats(localizer: Localizer, K: FloatArray) -> dict[str, Any]:
    """Every statistic of the frames ``localizer`` processed, at its full estimate
    (``K`` (3,3): the pinhole of its undistorted pixels, the camera's)."""
    results = localizer.frame_results()
    _ts, T_world_cam = localizer.trajectory_cam()
    ids, p_world = localizer.map()
    frames = np.array([r.index for r in results], dtype=np.int64)
    return {**frame_stats(results),
            **map_stats(np.asarray(K, dtype=float), frames, T_world_cam, ids, p_world,
                        localizer.observations())}
