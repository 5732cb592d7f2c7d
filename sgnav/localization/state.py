"""The localizer's shared records: the camera rig, keyframes, the landmark table, each
frame's pose reference and result, and the tracking state its parts hand on.

Pose convention: every pose is ``T_world_body`` (4,4) unless named ``T_world_cam``;
the camera is ``T_world_body @ T_body_cam``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from sgnav.arrays import grown
from sgnav.backend.odometry import OdometryNoise
from sgnav.camera import CameraModel
from sgnav.frontend.features import Features

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Rig:
    """The camera (distorted model; ``K`` (3,3) of the undistorted pixels handed to the
    back end), its pose on the body ``T_body_cam`` (4,4) and the odometry's noise."""

    camera: CameraModel
    K: FloatArray
    T_body_cam: FloatArray
    T_cam_body: FloatArray
    noise: OdometryNoise

    @classmethod
    def of(cls, camera: CameraModel, T_body_cam: FloatArray, noise: OdometryNoise) -> Rig:
        T_body_cam = np.asarray(T_body_cam, dtype=float)
        return cls(camera, camera.K.copy(), T_body_cam, np.linalg.inv(T_body_cam), noise)

    def pixel_noise_scale(self) -> float:
        """The factor on pixel-noise settings stated for a 640 px wide image:
        sqrt(width / 640), never below 1 (wider images, more pixels of the same blur)."""
        return max(1.0, self.camera.width / 640.0) ** 0.5


@dataclass
class Keyframe:
    """A keyframe: its id, its frame's index, its keypoints and each keypoint's landmark
    id (-1: none), whether it belongs to the initial head manoeuvre, and whether its
    frame was tracked (False: a lost frame's keyframe, posed by odometry alone)."""

    kf: int
    frame: int
    features: Features
    lm_of_kp: NDArray[np.int64]
    is_init: bool
    tracked: bool = True


class FrameRef(NamedTuple):
    """A processed frame's pose: ``T_kf_body`` (4,4) relative to keyframe ``kf``."""

    frame: int
    t: float
    kf: int
    T_kf_body: FloatArray


@dataclass
class FrameResult:
    """What processing one frame gave: tracked or lost, the keyframe it made (if any),
    pose-refinement inliers and matches, the time spent (ms), its keypoints (N,2,
    distorted pixels), which of them were tracked inliers, and whether the inliers and
    matches are the tracker's guided matching's (False: an initializer's counts)."""

    index: int
    t: float
    tracked: bool
    keyframe: int | None
    inliers: int
    matches: int
    frame_ms: float
    update_ms: float
    keypoints_uv: FloatArray | None = None
    tracked_mask: NDArray[np.bool_] | None = None
    guided: bool = False


class LandmarkTable:
    """The front end's record of each landmark, by landmark id (0, 1, ...): its
    descriptor (32 bytes, from the keyframe that created it), how often it was
    predicted in view and how often found there, whether it is culled. Arrays, so
    that a frame's bookkeeping over its local map is a few vectorised calls."""

    def __init__(self) -> None:
        self.size = 0
        self.descriptor = np.zeros((0, 32), np.uint8)
        self.visible = np.zeros(0, np.int64)
        self.found = np.zeros(0, np.int64)
        self.culled = np.zeros(0, bool)

    def add(self, descriptors: NDArray[np.uint8]) -> int:
        """New landmarks with these descriptors (N,32); returns the first one's id (the
        others follow in order)."""
        first, n = self.size, self.size + descriptors.shape[0]
        self.descriptor = grown(self.descriptor, n - 1, 1024)
        self.visible = grown(self.visible, n - 1, 1024)
        self.found = grown(self.found, n - 1, 1024)
        self.culled = grown(self.culled, n - 1, 1024)
        self.descriptor[first:n] = descriptors
        self.size = n
        return first


@dataclass
class TrackState:
    """What the tracker and the initializers hand on from frame to frame: the last
    nominal (non-manoeuvre) body pose estimate and its (3,3) planar covariance, the
    count of frames lost in a row, the last inter-frame motion (for runs without
    odometry), each processed frame's pose reference, and how the map was started."""

    last_body: FloatArray | None = None
    last_body_cov: FloatArray = field(default_factory=lambda: np.zeros((3, 3)))
    lost_streak: int = 0
    velocity_T: FloatArray = field(default_factory=lambda: np.eye(4))
    frame_refs: list[FrameRef] = field(default_factory=list)
    # False until the map has a metric start: a known-motion init or a two-view init.
    initialized: bool = False
    init_attempts: int = 0
    frames_rotation_only: int = 0  # frames before the map whose turn alone was tracked
    restarts: int = 0  # new two-view starts after tracking was lost (no odometry)
    # a restart's metres per frame (the last tracked motion's): the new start's unit
    restart_step_m: float = 0.0
    init_model: str | None = None
    # the latest tracked frames' out-of-plane angles against their prediction (rad)
    tilts_rad: list[float] = field(default_factory=list)
    # known-manoeuvre frames whose rotation the images corrected (a head off its gait map)
    init_rotation_corrections: int = 0
