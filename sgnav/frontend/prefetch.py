"""A run's frames decoded and their features extracted ahead of the estimator.

`sgnav batch` asks for each frame in turn; meanwhile a worker decodes and extracts the
next ones. The worker is a process by default: in a thread, its Python glue between
OpenCV calls waits for the GIL, which the estimator holds (iSAM2's update, 12 ms at a
time), and the main loop then waited for the worker (4.1 ms a frame, median, on
tools/bench_slam.py's run, with one or three frames ahead alike). The results are the
same either way; only the timings differ.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from sgnav.camera import CameraModel
from sgnav.errors import RunLogError
from sgnav.frontend.features import Features, OrbConfig, OrbExtractor
from sgnav.io.runlog import EVENTS_FILE, RunLog, load_image_file


class PrefetchWorker(Enum):
    """Where frames are decoded and extracted ahead: ``process`` (a worker process, no
    GIL shared with the estimator), ``thread`` (a worker thread), ``none`` (on request,
    on the calling thread)."""

    PROCESS = "process"
    THREAD = "thread"
    NONE = "none"


@dataclass
class Frame:
    """One frame's grayscale image (None when unreadable, or not asked for from a worker
    process), features (None: unreadable), the error that made it unreadable, and the
    decode and extraction time (ms)."""

    image: np.ndarray | None
    features: Features | None
    error: RunLogError | None
    extract_ms: float


@dataclass(frozen=True)
class _Job:
    """What a worker needs to load one frame (picklable)."""

    path: Path
    events_path: Path
    line: int | None


def _load(extractor: OrbExtractor, job: _Job, keep_image: bool) -> Frame:
    """Decode and extract one frame; an unreadable image is a Frame with its error, an
    image of the wrong size raises (the run log is inconsistent)."""
    t0 = time.perf_counter()
    camera = extractor.camera
    try:
        image = load_image_file(job.path, grayscale=True, events_path=job.events_path,
                                line=job.line)
    except RunLogError as err:
        return Frame(None, None, err, (time.perf_counter() - t0) * 1e3)
    if image.shape[:2] != (camera.height, camera.width):
        raise RunLogError(f"image is {image.shape[1]}x{image.shape[0]}, the camera "
                          f"{camera.width}x{camera.height}", job.path)
    feats = extractor.extract(image)
    return Frame(image if keep_image else None, feats, None, (time.perf_counter() - t0) * 1e3)


_worker_extractor: OrbExtractor | None = None  # in a worker process: its own extractor


def _init_worker(camera: CameraModel, config: OrbConfig) -> None:
    import signal

    global _worker_extractor
    # Ctrl-C goes to the whole process group: the parent stops the worker.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _worker_extractor = OrbExtractor(camera, config)


def _load_in_worker(job: _Job, keep_image: bool) -> Frame:
    assert _worker_extractor is not None
    return _load(_worker_extractor, job, keep_image)


class FramesAhead:
    """Each frame of ``inputs`` (objects with the frame's ``event``), decoded and
    extracted up to ``ahead`` frames ahead by ``worker``. ``next(inp)`` returns the frame
    of ``inp``; inputs must be asked for in order. A worker process returns the image
    only with ``keep_images``. Use as a context manager (the worker is stopped at the
    end)."""

    def __init__(self, run: RunLog, extractor: OrbExtractor, inputs: list[Any],
                 worker: PrefetchWorker = PrefetchWorker.PROCESS, ahead: int = 2,
                 keep_images: bool = False):
        self._run = run
        self._extractor = extractor
        self._inputs = inputs
        self._ahead = max(1, ahead)
        self._keep_images = keep_images
        self._pending: dict[int, Any] = {}
        self._pos = 0
        self._pool: Any = None
        self._in_process = worker is PrefetchWorker.PROCESS
        if worker is PrefetchWorker.THREAD:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sgnav-orb")
        elif self._in_process:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            # forkserver: a fresh process forks the workers (this one may have threads,
            # e.g. OpenCV's pool, which a fork would copy half-held); it imports this
            # module once, so that a worker starts in milliseconds.
            methods = multiprocessing.get_all_start_methods()
            ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods
                                              else "spawn")
            if ctx.get_start_method() == "forkserver":
                ctx.set_forkserver_preload([__name__])
            self._pool = ProcessPoolExecutor(max_workers=1, mp_context=ctx,
                                             initializer=_init_worker,
                                             initargs=(extractor.camera, extractor.config))

    def __enter__(self) -> FramesAhead:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            for fut in self._pending.values():
                fut.cancel()
            self._pool.shutdown(wait=True)

    def _job(self, inp: Any) -> _Job:
        run = self._run
        return _Job(run.image_path(inp.event), run.run_dir / EVENTS_FILE, inp.event.line)

    def _submit(self, inp: Any) -> Any:
        assert self._pool is not None
        if self._in_process:
            return self._pool.submit(_load_in_worker, self._job(inp), self._keep_images)
        return self._pool.submit(_load, self._extractor, self._job(inp), True)

    def next(self, inp: Any) -> Frame:
        if self._pool is None:
            return _load(self._extractor, self._job(inp), True)
        i = self._pos
        self._pos += 1
        for j in range(i, min(i + self._ahead + 1, len(self._inputs))):
            if j not in self._pending:
                self._pending[j] = self._submit(self._inputs[j])
        return self._pending.pop(i).result()
