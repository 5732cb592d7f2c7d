"""The factor registry: every factor the smoother has added, its kind and its state
(active, its index in iSAM2), indexed by landmark and keyframe, with the projection
factors' measurements in numpy arrays for bulk reads."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import Enum

import gtsam
import numpy as np
from numpy.typing import NDArray

from sgnav.arrays import grown
from sgnav.backend.keys import CHR_SHIFT, INDEX_MASK, POSE_CHR, copy_value
from sgnav.errors import LocalizationError

FloatArray = NDArray[np.float64]

_GROW_FACTORS = 4096  # rows the projection arrays grow by


class FactorKind(Enum):
    PROJECTION = "proj"  # a landmark seen in a keyframe
    BETWEEN = "between"  # relative pose of two keyframes (odometry, known motion)
    PRIOR = "prior"  # the gauge: a keyframe held at its guess
    PLANAR = "planar"  # a keyframe standing on the floor plane
    FLOOR = "floor"  # a landmark on the floor
    LANDMARK_PRIOR = "lm_prior"  # the weak prior of a retired landmark
    SCALE_PRIOR = "scale_prior"
    SCALE_WALK = "scale_walk"
    BIAS_PRIOR = "bias_prior"
    BIAS_WALK = "bias_walk"
    STABILIZE = "stabilize"  # a weak prior on a variable the graph left indeterminate


@dataclass
class Factor:
    """One factor of the graph; ``lm``/``kf`` are -1 where they do not apply."""

    kind: FactorKind
    factor: gtsam.NonlinearFactor
    keys: tuple[int, ...]
    lm: int = -1
    kf: int = -1
    uv: FloatArray | None = None  # measured undistorted pixel (2,) of a projection factor
    level: int = 0  # pyramid level of a projection factor's keypoint
    isam_index: int = -1
    active: bool = True
    # the exact factor, which the batch solve linearizes afresh at each round's start
    # (``factor`` is its linearization online, or itself)
    exact: gtsam.NonlinearFactor | None = None


def linearized(factor: gtsam.NonlinearFactor, keys: tuple[int, ...],
               sources: Sequence[gtsam.Values]) -> gtsam.LinearContainerFactor:
    """``factor`` linearized at the values of its ``keys``, each from the first of
    ``sources`` that has it, as a factor iSAM2 relinearizes to first order about that
    point without calling back into Python. Raises LocalizationError if a key has none."""
    at = gtsam.Values()
    for key in keys:
        source = next((s for s in sources if s.exists(key)), None)
        if source is None:
            raise LocalizationError(f"no value for {gtsam.DefaultKeyFormatter(key)} "
                                    "to linearize the factor at")
        copy_value(source, at, key)
    return gtsam.LinearContainerFactor(factor.linearize(at), at)


class FactorRegistry:
    """Factors by id (their order of insertion)."""

    def __init__(self) -> None:
        self._factors: list[Factor] = []
        self._of_landmark: dict[int, list[int]] = {}
        self._keys_of_keyframe: dict[int, set[int]] = {}  # keys of the factors on X(kf)
        self._projections_of_keyframe: dict[int, list[int]] = {}
        # per factor id, projection factors only: keyframe, landmark, measured uv, level
        self._kf = np.zeros(0, dtype=np.int64)
        self._lm = np.zeros(0, dtype=np.int64)
        self._uv = np.zeros((0, 2))
        self._level = np.zeros(0, dtype=np.int64)

    def __getitem__(self, fid: int) -> Factor:
        return self._factors[fid]

    def add(self, f: Factor) -> int:
        """Register ``f``; returns its id."""
        fid = len(self._factors)
        self._factors.append(f)
        if f.kind is FactorKind.PROJECTION:
            self._store_projection(fid, f)
        if f.lm >= 0:
            self._of_landmark.setdefault(f.lm, []).append(fid)
        for k in f.keys:
            if k >> CHR_SHIFT == POSE_CHR:
                self._keys_of_keyframe.setdefault(k & INDEX_MASK, set()).update(f.keys)
        return fid

    def _store_projection(self, fid: int, f: Factor) -> None:
        if fid >= self._kf.shape[0]:  # the four arrays grow together
            self._kf = grown(self._kf, fid, _GROW_FACTORS, -1)
            self._lm = grown(self._lm, fid, _GROW_FACTORS, -1)
            self._uv = grown(self._uv, fid, _GROW_FACTORS)
            self._level = grown(self._level, fid, _GROW_FACTORS)
        self._kf[fid] = f.kf
        self._lm[fid] = f.lm
        self._uv[fid] = f.uv
        self._level[fid] = f.level
        self._projections_of_keyframe.setdefault(f.kf, []).append(fid)

    def set_isam_indices(self, fids: list[int], indices: Iterable[int]) -> None:
        """Record iSAM2's indices of the factors ``fids`` (from getNewFactorsIndices)."""
        for fid, idx in zip(fids, indices, strict=True):
            self._factors[fid].isam_index = int(idx)

    def keys_of_keyframe(self, kf: int) -> set[int] | tuple[()]:
        """The keys of every factor on X(kf)."""
        return self._keys_of_keyframe.get(kf, ())

    def active_projection_ids_of(self, keyframes: Iterable[int]) -> list[int]:
        """Ids of the active projection factors of ``keyframes``, in their order."""
        return [fid for kf in keyframes for fid in self._projections_of_keyframe.get(kf, ())
                if self._factors[fid].active]

    def active_projection_ids(self) -> list[int]:
        """Ids of every projection factor still in the graph."""
        return [fid for fid, f in enumerate(self._factors)
                if f.kind is FactorKind.PROJECTION and f.active]

    def of_landmark(self, lm: int) -> list[Factor]:
        """Every factor of landmark ``lm`` (active or not)."""
        return [self._factors[fid] for fid in self._of_landmark.get(lm, [])]

    def active_projections(self, lm: int) -> list[Factor]:
        """Landmark ``lm``'s projection factors still in the graph."""
        return [f for f in self.of_landmark(lm)
                if f.kind is FactorKind.PROJECTION and f.active]

    def projection_rows(self, fids: Sequence[int] | NDArray[np.int64]
                        ) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray,
                                   NDArray[np.int64]]:
        """(keyframe (N,), landmark (N,), uv (N,2), level (N,)) of projection ``fids``."""
        idx = np.asarray(fids, dtype=np.int64)
        return self._kf[idx], self._lm[idx], self._uv[idx], self._level[idx]

    def active_of_kind(self, kind: FactorKind) -> list[gtsam.NonlinearFactor]:
        """The active factors of ``kind``, in their order of insertion."""
        return [f.factor for f in self._factors if f.kind is kind and f.active]

    def active_count(self) -> int:
        return sum(1 for f in self._factors if f.active)

    def active_graph(self, relinearize_at: gtsam.Values | None = None
                     ) -> tuple[gtsam.NonlinearFactorGraph, list[int]]:
        """The active factors and their ids; with ``relinearize_at``, the factors kept
        linearized (``Factor.exact``) linearized again at those values."""
        graph = gtsam.NonlinearFactorGraph()
        ids = []
        for fid, f in enumerate(self._factors):
            if f.active:
                if relinearize_at is not None and f.exact is not None:
                    graph.add(linearized(f.exact, f.keys, [relinearize_at]))
                else:
                    graph.add(f.factor)
                ids.append(fid)
        return graph, ids
