"""An open-loop scripted simulator run, written as a run log (the I/O edge of sgnav.sim).

Layout (frame i at t = i * cycle_s): frame 0 at the nominal head pose with the body at
the start; frames 1-2 with the head swept left and right (body still), each with an
``init_motion`` record relative to frame 0; then one ``command`` per gait cycle at the
cycle's start and the frame at its end. Records written:

- ``frame``: ``image``, ``cycle``, ``index``, ``phase`` ("init" or "gait").
- ``truth`` (at each frame's t): ``T_world_cam``, ``T_world_body`` (4x4), ``frame``
  (index), ``clearance_m`` (head to the nearest box or wall over the cycle that ended
  here; at init frames, at the body's pose), ``collision`` (bool), ``corrupted`` (bool:
  the radio link wrecked the frame); in the hard world also ``camera_effects`` (the
  hard camera's parameters of the frame: blur, gain, vignetting, noise, JPEG quality)
  and ``robot`` (the hard robot's truth: ``true_speed_scale``, ``true_turn_scale`` of
  the cycle that ended here, its ``slip``, ``slip_loss_frac``, ``slip_lateral_m``,
  ``slip_yaw_rad``, and the frame's extra ``head_roll_rad``, ``head_pitch_rad``).
- ``init_motion``: ``frame_a``, ``frame_b``, ``T_a_b`` (4x4, measured: truth perturbed
  by the sigmas), ``sigma_rot_rad``, ``sigma_trans_m``.
- ``command``: ``kappa`` (1/m), ``cycle`` (the command at t = n * cycle_s has cycle n
  and moves the body to the frame of cycle n + 1).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sgnav.camera import CameraModel
from sgnav.errors import SimError
from sgnav.gait.map import GaitMap
from sgnav.io.config import read_calibration, shipped_file
from sgnav.io.gait_files import default_gait
from sgnav.io.runlog import FRAMES_DIR, MASKS_DIR, TRUTH_FILE, RunLogWriter, RunMeta
from sgnav.sim.collision import Footprint
from sgnav.sim.field import FieldDraw, realize_field
from sgnav.sim.floors import FloorKind
from sgnav.sim.hard_camera import WorldMode
from sgnav.sim.hard_scene import HardSceneModel, draw_floor
from sgnav.sim.motion import TruthModel
from sgnav.sim.rf_noise import CameraNoise
from sgnav.sim.scenario import FieldDensity, Scenario, load_scenario
from sgnav.sim.snake import Capture, SnakeSim
from sgnav.sim.world import build_world

PHASE_INIT = "init"
PHASE_GAIT = "gait"


@dataclass(frozen=True)
class SimRunSummary:
    """What a scripted run did: frames written, gait cycles, the true path length (m),
    the smallest clearance (m), whether it collided and whether the head passed the
    goal."""

    run_dir: str
    frames: int
    cycles: int
    path_length_m: float
    min_clearance_m: float
    collided: bool
    reached_goal: bool | None


def default_camera() -> tuple[CameraModel, NDArray[np.float64]]:
    """The simulator's camera and the camera's mount on the head (calib/sim_camera.yaml)."""
    cal = read_calibration(shipped_file("sim_camera.yaml"))
    assert cal.T_body_cam is not None
    return cal.camera, cal.T_body_cam


def _clear_run(run_dir: Path) -> None:
    """Remove what a previous run log left at ``run_dir`` (its truth.tum is appended to
    by the writer; old frames would outlive a shorter new run)."""
    (run_dir / TRUTH_FILE).unlink(missing_ok=True)
    for sub in (FRAMES_DIR, MASKS_DIR):
        for png in sorted((run_dir / sub).glob("[0-9]*.png")):
            png.unlink()


def _mask_png(mask: NDArray[np.bool_]) -> NDArray[np.uint8]:
    return mask.astype(np.uint8) * 255


def build_sim(scenario: Scenario, seed: int, gait: GaitMap, truth: TruthModel,
              camera: CameraModel, T_head_cam: NDArray[np.float64],
              camera_noise: CameraNoise = CameraNoise.NONE,
              world_mode: WorldMode = WorldMode.CLEAN,
              density: FieldDensity = FieldDensity.NORMAL
              ) -> tuple[Scenario, SnakeSim, FieldDraw | None]:
    """The scenario realized for ``seed`` (random fields drawn at ``density``), its
    simulator, not yet reset to the start, and what the field became (None without a
    random field). Raises SimError for a dense density without a random field."""
    if density is not FieldDensity.NORMAL and scenario.random_field is None:
        raise SimError(f"density {density.value} needs a scenario with a random field "
                       f"({scenario.name} has none)")
    footprint = Footprint(sway_m=truth.head_lateral_m)
    scenario, draw = realize_field(scenario, gait, seed, density, footprint)
    # One scene model for the floor drawn here and the light the simulator draws.
    scene = HardSceneModel()
    floor = draw_floor(scene, seed) if world_mode is WorldMode.HARD else FloorKind.CARPET
    sim = SnakeSim(build_world(scenario, floor=floor), camera, T_head_cam, gait, seed=seed,
                   truth=truth, camera_noise=camera_noise, world_mode=world_mode,
                   footprint=footprint, hard_scene=scene)
    return scenario, sim, draw


def sim_meta_extra(scenario: Scenario, seed: int, camera_noise: CameraNoise, sim: SnakeSim,
                   truth: TruthModel, T_head_cam: NDArray[np.float64],
                   cycles: int | None, draw: FieldDraw | None = None) -> dict[str, object]:
    """meta.json's simulation keys: the scenario, with a random field its ``field``
    (``FieldDraw.to_dict()``: density, clearance, boxes asked for and placed, the
    nearest box's distance to the passage), seed, camera noise and the ``sim``
    object (the run's drawn truth, the head model, the footprint, goal and start). In
    the hard world also ``world`` ("hard"), ``hard_camera``, ``hard_robot`` and
    ``hard_scene`` (their models, the scene's with its drawn light; ``sim.true_gait``
    is then the hard robot's per-run draw); a meta.json
    without ``world`` is of the clean world (kept byte-identical to before the hard one).
    """
    hard: dict[str, object] = {}
    if sim.hard_camera is not None:
        hard = {"world": sim.world_mode.value,
                "hard_camera": dataclasses.asdict(sim.hard_camera.model)}
        if sim.hard_robot is not None:
            hard["hard_robot"] = dataclasses.asdict(sim.hard_robot)
        if sim.lighting is not None:
            hard["hard_scene"] = {**dataclasses.asdict(sim.lighting.model),
                                  **sim.lighting.light.to_meta(),
                                  "floor": sim.world.floor.value,
                                  **({} if sim.finish is None
                                     else sim.finish.finishes.to_meta())}
    return {
        "scenario": scenario.name,
        **({} if draw is None else {"field": draw.to_dict()}),
        "seed": int(seed),
        "camera_noise": camera_noise.value,
        **hard,
        "sim": {
            "true_gait": sim.true_gait.to_dict(),
            "truth_model": dataclasses.asdict(truth),
            "capture_phase": sim.head.phase,
            "T_head_cam": np.asarray(T_head_cam).tolist(),
            "init_sigma_rot_rad": truth.init_sigma_rot_rad,
            "init_sigma_trans_m": truth.init_sigma_trans_m,
            "footprint": dataclasses.asdict(sim.footprint),
            "goal_x_m": scenario.goal_x_m,
            "start": dataclasses.asdict(scenario.start),
            "cycles": cycles,
        }}


def effects_field(cap: Capture) -> dict[str, object]:
    """The truth record's ``camera_effects``, ``robot`` and ``scene`` of a hard-world
    frame (none in the clean world, whose records stay as they were)."""
    out: dict[str, object] = {}
    if cap.effects is not None:
        out["camera_effects"] = cap.effects
    if cap.robot is not None:
        out["robot"] = cap.robot
    if cap.scene is not None:
        out["scene"] = cap.scene
    return out


def run_scripted(scenario: Scenario | str | Path, out: str | Path, *, seed: int = 0,
                 cycles: int | None = None, camera_noise: CameraNoise | str = CameraNoise.NONE,
                 gait: GaitMap | None = None, truth: TruthModel | None = None,
                 camera: CameraModel | None = None, T_head_cam: NDArray[np.float64] | None = None,
                 overwrite: bool = False, world: WorldMode | str = WorldMode.CLEAN,
                 density: FieldDensity | str = FieldDensity.NORMAL,
                 on_frame: Callable[[int, int], None] | None = None) -> SimRunSummary:
    """Simulate ``scenario``'s open-loop script (``cycles`` gait cycles after the head
    manoeuvre; default: the script's length) and write the run log at ``out``.

    ``scenario``: a Scenario, a shipped scenario's name or a scenario file's path;
    ``camera_noise``, ``world``, ``density``: CameraNoise ("none", "rf"), WorldMode
    ("clean", "hard": the hard camera's effects, before the radio link's), FieldDensity
    ("normal", "dense": of a random field) or their values. ``on_frame(written,
    total)`` is called after each frame (for a progress bar). Raises RunLogError when
    ``out`` holds a run log already (unless ``overwrite``).
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    camera_noise, world = CameraNoise(camera_noise), WorldMode(world)
    gait = gait or default_gait()
    truth = truth or TruthModel()
    if camera is None or T_head_cam is None:
        cam0, T0 = default_camera()
        camera = camera or cam0
        T_head_cam = T0 if T_head_cam is None else T_head_cam
    scenario, sim, draw = build_sim(scenario, seed, gait, truth, camera, T_head_cam,
                                    camera_noise, world, FieldDensity(density))
    kappas = scenario.kappa_schedule(gait, cycles)
    offsets = sim.head.manoeuvre_offsets()
    total = 1 + len(offsets) + len(kappas)
    meta = RunMeta(camera=camera, T_body_cam=sim.T_body_cam, source="sim",
                   gait=gait.to_dict(),
                   extra=sim_meta_extra(scenario, seed, camera_noise, sim, truth, T_head_cam,
                                        len(kappas), draw))
    if overwrite:
        _clear_run(Path(out))
    start = scenario.start
    sim.reset(start.x_m, start.y_m, math.radians(start.yaw_deg))
    min_clear = math.inf
    collided = reached = False
    path_m = 0.0
    with RunLogWriter(out, meta, overwrite=overwrite) as log:

        def write(cap: Capture, phase: str, clear: tuple[bool, float]) -> int:
            index = log.write_frame(cap.t_s, cap.image, cap.cycle, mask=_mask_png(cap.ground_mask),
                                    phase=phase)
            log.write_truth(cap.t_s, cap.T_world_cam, T_world_body=cap.T_world_body,
                            frame=index, clearance_m=round(clear[1], 6), collision=clear[0],
                            corrupted=cap.corrupted, **effects_field(cap))
            log.flush()
            if on_frame is not None:
                on_frame(index + 1, total)
            return index

        clear0 = sim.clearance()
        min_clear = clear0[1]
        first = sim.capture()
        write(first, PHASE_INIT, clear0)
        for offset in offsets:
            sim.hold()
            cap = sim.capture(offset)
            index = write(cap, PHASE_INIT, clear0)
            km = sim.known_motion(first, cap)
            log.append("init_motion", cap.t_s, frame_a=0, frame_b=index, T_a_b=km.T_a_b,
                       sigma_rot_rad=km.sigma_rot_rad, sigma_trans_m=km.sigma_trans_m)
        for kappa in kappas:
            s0 = sim.state
            log.append("command", s0.t_s, kappa=float(kappa), cycle=s0.cycle)
            s1 = sim.step(float(kappa))
            path_m += abs(s1.v_mps) * gait.cycle_s  # arc length of the cycle
            clear = sim.last_clearance()
            min_clear = min(min_clear, clear[1])
            collided = collided or clear[0]
            head_x = (s1.T_world_body @ sim.T_body_cam)[0, 3]
            if scenario.goal_x_m is not None and head_x >= scenario.goal_x_m:
                reached = True
            write(sim.capture(), PHASE_GAIT, clear)
    return SimRunSummary(str(out), total, len(kappas), path_m, float(min_clear), collided,
                         reached if scenario.goal_x_m is not None else None)
