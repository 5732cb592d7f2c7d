"""The smoother's estimate: a gtsam.Values of poses and calibration variables, and the
landmark positions mirrored in numpy for bulk reads (the front end reads hundreds a
frame). After an update only the recent variables are read back; the landmarks among
them go into the mirror alone, which is the estimate of the landmarks."""

from __future__ import annotations

from collections.abc import Iterable

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X
from numpy.typing import NDArray

from sgnav.arrays import grown
from sgnav.backend.keys import CHR_SHIFT, INDEX_MASK, LANDMARK_CHR, POSE_CHR, copy_value
from sgnav.errors import LocalizationError

FloatArray = NDArray[np.float64]

_GROW_LANDMARKS = 1024  # rows the landmark arrays grow by


class EstimateMirror:
    """Row j of the landmark arrays is L(j): its position (world, m), whether the
    estimate has one, whether it is a landmark of the graph (not retired)."""

    def __init__(self) -> None:
        self.values = gtsam.Values()
        self._xyz = np.zeros((0, 3))
        self._known = np.zeros(0, dtype=bool)
        self._active = np.zeros(0, dtype=bool)
        self.partial = False  # older variables not read back since an update

    # -- reads -------------------------------------------------------------------------
    def pose(self, kf: int) -> FloatArray:
        """``T_world_body`` (4,4) of keyframe ``kf``."""
        return self.values.atPose3(X(kf)).matrix()

    def landmark_position(self, lm: int) -> FloatArray | None:
        """Landmark ``lm``'s position (3,), None if it has none yet."""
        if lm < self._known.size and self._known[lm]:
            return self._xyz[lm].copy()
        return None

    def landmark_positions(self, ids: list[int] | NDArray[np.int64]) -> FloatArray:
        """(N,3) positions (world, m) of landmarks ``ids`` (N,); LocalizationError if
        one has none."""
        idx = np.asarray(ids, dtype=np.int64).reshape(-1)
        if idx.size and (idx.max() >= self._known.size or not self._known[idx].all()):
            raise LocalizationError("a landmark asked for is not in the estimate")
        return self._xyz[idx].copy()

    def have_landmarks(self, ids: NDArray[np.int64]) -> NDArray[np.bool_]:
        """(N,) whether each of ``ids`` is an active landmark with a position."""
        idx = np.asarray(ids, dtype=np.int64).reshape(-1)
        ok = np.zeros(idx.size, dtype=bool)
        inside = idx < self._known.size
        ok[inside] = self._known[idx[inside]] & self._active[idx[inside]]
        return ok

    def known_landmarks(self) -> NDArray[np.int64]:
        """Ids of the landmarks with a position, ascending."""
        return np.nonzero(self._known)[0]

    # -- writes ------------------------------------------------------------------------
    def set_active(self, lm: int, active: bool) -> None:
        """Mark ``lm`` a landmark of the graph (or retired)."""
        if active:
            self._grow(lm)
        if lm < self._active.size:
            self._active[lm] = active

    def _grow(self, lm: int) -> None:
        if lm < self._known.size:  # the three arrays grow together
            return
        self._xyz = grown(self._xyz, lm, _GROW_LANDMARKS)
        self._known = grown(self._known, lm, _GROW_LANDMARKS)
        self._active = grown(self._active, lm, _GROW_LANDMARKS)

    def _store_landmarks(self, ids: NDArray[np.int64], xyz: FloatArray) -> None:
        if ids.size == 0:
            return
        self._grow(int(ids.max()))
        self._xyz[ids] = xyz
        self._known[ids] = True

    def mirror_landmarks(self, values: gtsam.Values) -> None:
        """Mirror every landmark of ``values``.

        GTSAM 4.3's extractPoint3 appends a row of garbage per 1-vector value (the S and B
        variables) after the points, in key order as Values: only the first rows are read,
        and the last of them is checked against the Values."""
        keys = np.array(values.keys(), dtype=np.uint64)
        lm_keys = keys[(keys >> np.uint64(CHR_SHIFT)) == np.uint64(LANDMARK_CHR)]
        if lm_keys.size == 0:
            return
        xyz = gtsam.utilities.extractPoint3(values).reshape(-1, 3)[:lm_keys.size]
        if xyz.shape[0] != lm_keys.size or not np.array_equal(
                xyz[-1], values.atPoint3(int(lm_keys[-1]))):
            raise LocalizationError("extractPoint3 does not list the landmarks in key order")
        self._store_landmarks((lm_keys & np.uint64(INDEX_MASK)).astype(np.int64), xyz)

    def refresh(self, isam: gtsam.ISAM2, force: bool = False) -> None:
        """Read iSAM2's whole solution back if it is partial (or ``force``)."""
        if force or self.partial:
            self.values = isam.calculateEstimate()
            self.mirror_landmarks(self.values)
            self.partial = False

    def refresh_keys(self, isam: gtsam.ISAM2, keys: Iterable[int]) -> None:
        """Read iSAM2's solution of ``keys`` back (calculateEstimate() would copy every
        variable, and the front end reads only the local map)."""
        fresh = gtsam.Values()
        lm_ids, lm_xyz = [], []
        for key in keys:
            kind = key >> CHR_SHIFT
            if kind == LANDMARK_CHR:
                lm_ids.append(key & INDEX_MASK)
                lm_xyz.append(isam.calculateEstimatePoint3(key))
            elif kind == POSE_CHR:
                fresh.insert(key, isam.calculateEstimatePose3(key))
            else:
                fresh.insert(key, isam.calculateEstimateVector(key))
        self.values.insert_or_assign(fresh)
        self._store_landmarks(np.array(lm_ids, dtype=np.int64),
                              np.array(lm_xyz, dtype=float).reshape(-1, 3))
        self.partial = True

    def take_solution(self, result: gtsam.Values) -> None:
        """A whole-graph solution (the batch solve's) over the estimate."""
        estimate = gtsam.Values(self.values)
        estimate.update(result)
        self.values = estimate
        self.mirror_landmarks(result)
        self.partial = False

    def with_landmarks(self, new_values: gtsam.Values) -> gtsam.Values:
        """A copy of the estimate with the mirrored landmarks and the values of
        ``new_values`` it lacks: the starting point of a rebuilt graph."""
        values = gtsam.Values(self.values)
        for lm in np.nonzero(self._known)[0].tolist():
            if values.exists(L(lm)):
                values.update(L(lm), self._xyz[lm])
            else:
                values.insert(L(lm), self._xyz[lm])
        for key in new_values.keys():
            if not values.exists(key):
                copy_value(new_values, values, key)
        return values
