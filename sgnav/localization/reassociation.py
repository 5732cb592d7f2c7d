"""The batch solve's re-association: every keyframe searched again for the map's
landmarks at the smoothed estimate, duplicates merged (union of landmarks found to be
one), each pass followed by a Levenberg-Marquardt solve of the whole graph."""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from sgnav.backend.smoother import Smoother
from sgnav.errors import LocalizationError
from sgnav.frontend.matching import guided_match
from sgnav.frontend.triangulation import project
from sgnav.localization.config import LocalizerConfig
from sgnav.localization.mapper import Mapper
from sgnav.localization.state import Rig

log = logging.getLogger(__name__)


class LandmarkSets:
    """Landmarks found to be one: ``parent`` links each younger landmark to the older
    one it was found to be. One found to be two different older ones is ambiguous and
    merged into neither."""

    def __init__(self) -> None:
        self.parent: dict[int, int] = {}
        self._ambiguous: set[int] = set()

    def join(self, a: int, b: int) -> None:
        if a == b:
            return  # a landmark is one with itself: no link (a link to itself is a loop)
        young, old = max(a, b), min(a, b)
        if young in self._ambiguous or self.parent.setdefault(young, old) == old:
            return
        del self.parent[young]
        self._ambiguous.add(young)

    def root(self, lm: int) -> int:
        """The oldest landmark ``lm`` was found to be. Links run from younger to older,
        so a path ends; one that comes back to a landmark raises LocalizationError."""
        seen = {lm}
        while lm in self.parent:
            lm = self.parent[lm]
            if lm in seen:
                raise LocalizationError(f"re-association links landmark {lm} into a cycle")
            seen.add(lm)
        return lm


class Reassociator:
    """Re-association passes and the batch solve over the graph the online pass built."""

    def __init__(self, rig: Rig, config: LocalizerConfig, smoother: Smoother, mapper: Mapper):
        self._rig, self._config, self._smoother, self._mapper = rig, config, smoother, mapper

    def optimize_batch(self) -> dict[str, Any]:
        """The batch solve of a whole run (``--solver batch``): Levenberg-Marquardt over
        the whole graph (``Smoother.optimize_batch``), after each pass of
        ``reassociate``, which completes the graph with what the online pass could not
        see; a pass that finds little ends the passes.

        Returns ``passes``, per pass its re-association's counts and the solve's figures
        (``error_start``, ``error_round1``, ...), and over the passes the graph's error
        at the online estimate (the first pass's ``error_start``) and at the end
        (``error_end``), and the summed ``factors_dropped``, ``reassociated_observations``
        and ``merged_landmarks``, and ``reassociation_passes``."""
        cfg, sm = self._config, self._smoother
        sm.flush()
        passes: list[dict[str, float]] = []
        for _ in range(max(cfg.reassociation.passes, 1)):
            found = self.reassociate() if cfg.reassociation.passes else {}
            solved = sm.optimize_batch()
            passes.append({**found, **solved})
            if sum(found.values()) < cfg.reassociation.min_fraction * sm.observations()[0].size:
                break
        last_round = max(k for k in passes[-1] if k.startswith("error_round"))
        summed = ("factors_dropped", "reassociated_observations", "merged_landmarks")
        return {"error_start": passes[0]["error_start"], "error_end": passes[-1][last_round],
                **{key: sum(p.get(key, 0) for p in passes) for key in summed},
                "reassociation_passes": len(passes) if cfg.reassociation.passes else 0,
                "passes": passes}

    def reassociate(self) -> dict[str, float]:
        """Search every keyframe for the landmarks the online pass did not match there,
        at the smoothed estimate (the graph flushed). Online, a frame is matched against
        the local map of the last keyframes only: a point seen again after a gap (a
        loss, an occlusion, a loop) becomes a new landmark, and a keypoint it was not
        matched to stays unused. A landmark found at a keypoint that has none gains that
        observation; found at a keypoint of another landmark, the two are merged (the
        younger into the older).

        Returns ``reassociated_observations`` and ``merged_landmarks``."""
        cfg, sm, rig, mapper = self._config, self._smoother, self._rig, self._mapper
        lms = mapper.landmarks
        ids = np.array(sorted(sm.landmarks), dtype=np.int64)
        ids = ids[~lms.culled[ids]] if ids.size else ids
        if ids.size == 0:
            return {"reassociated_observations": 0, "merged_landmarks": 0}
        P = sm.landmark_positions(ids)
        row = np.full(lms.size, -1, np.int64)
        row[ids] = np.arange(ids.size)
        obs_lm, obs_kf, _ = sm.observations()
        keep = row[obs_lm] >= 0
        obs_lm, obs_kf = obs_lm[keep], obs_kf[keep]
        # the view that created each landmark: its first observing keyframe
        first_kf = np.full(ids.size, np.iinfo(np.int64).max)
        np.minimum.at(first_kf, row[obs_lm], obs_kf)
        T_world_cam = {kf: sm.pose(kf) @ rig.T_body_cam for kf in mapper.order}
        ref_ray = P - np.array([T_world_cam[int(kf)][:3, 3] for kf in first_kf])
        ref_len = np.linalg.norm(ref_ray, axis=1)
        seen = np.zeros(ids.size, dtype=bool)
        by_kf = np.argsort(obs_kf, kind="stable")
        starts = np.searchsorted(obs_kf[by_kf], mapper.order)
        ends = np.searchsorted(obs_kf[by_kf], mapper.order, side="right")
        added = 0
        same = LandmarkSets()
        cos_max = np.cos(cfg.reassociation.max_angle_rad)
        max_distance_m = cfg.reassociation.max_distance_m or np.inf
        for kf, a, b in zip(mapper.order, starts, ends, strict=True):
            rec = mapper.keyframes[kf]
            feats = rec.features
            if not len(feats):
                continue
            uv, z = project(rig.K, np.linalg.inv(T_world_cam[kf]), P)
            ray = P - T_world_cam[kf][:3, 3]
            length = np.linalg.norm(ray, axis=1)
            seen[:] = False
            seen[row[obs_lm[by_kf[a:b]]]] = True
            cand = np.nonzero(
                ~seen & (z > cfg.backend.min_depth_m) & (z < cfg.backend.max_depth_m)
                & (uv[:, 0] >= 0) & (uv[:, 0] < rig.camera.width)
                & (uv[:, 1] >= 0) & (uv[:, 1] < rig.camera.height)
                & (np.sum(ray * ref_ray, axis=1) >= cos_max * length * ref_len)
                & (length <= cfg.reassociation.max_distance_ratio * ref_len)
                & (ref_len <= cfg.reassociation.max_distance_ratio * length)
                & (length <= max_distance_m))[0]
            if cand.size == 0:
                continue
            q, k = guided_match(uv[cand], np.full(cand.size, cfg.reassociation.px),
                                lms.descriptor[ids[cand]], feats.uv_ideal,
                                feats.descriptors, cfg.reassociation.distance, 0.8)
            for i, kp in zip(cand[q].tolist(), k.tolist(), strict=True):
                lm, other = int(ids[i]), int(rec.lm_of_kp[kp])
                if other == lm:
                    continue  # its observation here was dropped as an outlier: keep it out
                if other < 0:
                    rec.lm_of_kp[kp] = lm
                    sm.add_observation(lm, kf, feats.uv_ideal[kp], feats.octave[kp])
                    added += 1
                elif row[other] >= 0 and other in sm.landmarks and np.linalg.norm(
                        P[i] - P[row[other]]) <= cfg.reassociation.merge_fraction * length[i]:
                    same.join(lm, other)
        merged = self._merge(same)
        log.info("re-association: %d observations added, %d landmarks merged", added, merged)
        return {"reassociated_observations": added, "merged_landmarks": merged}

    def _merge(self, sets: LandmarkSets) -> int:
        """Merge each linked landmark of ``sets`` (a forest: younger -> older) into its
        root, in the graph and in the keyframes' keypoint records."""
        into = {lm: sets.root(lm) for lm in sets.parent}
        for gone in sorted(into):
            self._smoother.merge_landmark(into[gone], gone)
        gones = np.array(sorted(into), dtype=np.int64)
        for rec in self._mapper.keyframes.values():
            lm = rec.lm_of_kp
            # in the order the graph merged them: a keyframe that saw two of one set
            # keeps the first one's observation (merge_landmark), as its record does
            for gone in np.intersect1d(lm[lm >= 0], gones).tolist():
                lm[lm == gone] = -1 if np.any(lm == into[gone]) else into[gone]
        return len(into)
