"""Perception beside the control loop: frames → obstacle map at camera rate, in its own process.

The camera, the detector and the obstacle map run in a worker process (so their numpy and
OpenCV work never holds the control loop's interpreter lock); `CameraThread`, on the daemon's
side, asks it for one frame at a time with the camera pose it estimates (FK of the state the
drivers reported, as on the robot) and publishes the answer as a `MapSnapshot`: the obstacles
and, over the spec's `free_lower..free_upper`, the observed-free space
(`perception.free_space`) with the boxes covering the rest (`MapSnapshot.unknown`). A synthetic
camera renders in the worker from the true camera pose the caller supplies (`truth`); `truth`
returning None is a stalled camera: no frame. The camera kind "truth" skips perception: each
frame's map is the scene's true boxes, all space observed free (reproducing the paper).

On a virtual clock (`timebase.VirtualClock`) there is no worker process: each frame is
computed inline, at the camera's period in virtual time, from the poses at that time, and
its map published one camera period later (a modelled latency, whatever it took to compute).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from mobile_arm.geometry.box import Box
from mobile_arm.runtime.timebase import Timebase, VirtualClock

START_TIMEOUT = 30.0  # s for the worker to import and open the camera


@dataclass(frozen=True)
class CameraSpec:
    """How the worker builds its frame source (picklable): kind "realsense" (`realsense`
    settings), "file" (recorded frames at `path`), "synthetic" (`scene` rendered with
    `intrinsics`, `noise`, `seed` from the true pose of each request) or "truth" (no frames:
    `scene`'s red boxes are the obstacles, its green one the target)."""

    kind: str
    perception: Any  # perception.config.PerceptionConfig
    path: str = ""
    scene: Any = None  # perception.synthetic.Scene
    intrinsics: Any = None  # perception.frame.Intrinsics
    noise: Any = None  # perception.synthetic.NoiseModel
    seed: int = 0
    image_period: float = 0.0  # s between frames whose images come back (0: none; recording)
    free_lower: tuple[float, ...] | None = None  # (3,) free-space grid bounds (m); None: none
    free_upper: tuple[float, ...] | None = None
    known_free: tuple[tuple[tuple[float, ...], tuple[float, ...]], ...] = ()  # (lower, upper)
    # axis-aligned boxes free without being seen (the robot's volume at the start)


@dataclass(frozen=True)
class CameraImages:
    """A frame's images for the recording: world_T_camera (4, 4) the map used, the pinhole
    (fx, fy, ppx, ppy, width, height; px), colour (H, W, 3) uint8 BGR, depth (H, W) float32
    m, class mask (H, W) uint8 (`perception.recording.class_mask`)."""

    world_T_camera: np.ndarray
    intrinsics: tuple[float, ...]
    color_bgr: np.ndarray
    depth_m: np.ndarray
    mask: np.ndarray


@dataclass(frozen=True)
class MapSnapshot:
    """The obstacle map as last published: inflated world boxes, the target point (3,) or None,
    when the map was last updated by a usable frame (monotonic s, None: never), a version
    number that grows with each usable update, and the last frame's status and timing (ms)."""

    obstacles: tuple[Box, ...] = ()
    target: np.ndarray | None = None
    updated: float | None = None
    target_box: Box | None = None  # the target's fitted box, when last seen
    version: int = 0
    frames: int = 0
    status: str = "no frame yet"
    timing_ms: dict[str, float] = field(default_factory=dict)
    images: CameraImages | None = None  # the last frame sent back with its images
    measured: tuple[Box, ...] = ()  # the map's fused estimates before inflation
    unknown: tuple[Box, ...] = ()  # boxes covering the space not observed free
    free_space: Any = None  # perception.free_space.FreeSpace as of `updated` (None: not kept)

    def planning_obstacles(self) -> tuple[Box, ...]:
        """What the planner must avoid: the obstacles and the space not observed free."""
        return self.obstacles + self.unknown


class CameraThread:
    """Drives the perception worker at `rate` Hz. `pose()` gives the estimated world_T_camera
    (4, 4) or None; `truth()` the true one for a synthetic camera (None: stalled)."""

    def __init__(self, spec: CameraSpec, rate: float, pose: Callable[[], np.ndarray | None],
                 truth: Callable[[], np.ndarray | None] | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 timebase: Timebase | None = None) -> None:
        self.spec, self.rate, self.pose, self.truth, self.clock = spec, rate, pose, truth, clock
        self.timebase = timebase
        self._snapshot = MapSnapshot()
        self.frame_ms: list[float] = []  # the worker's time per frame (read, detect, map)
        self._lock = threading.Lock()
        self._running = False
        self._thread: threading.Thread | None = None
        self._process: Any = None
        self._conn: Any = None
        self._ready = False  # the worker said hello (its camera open)

    def latest(self) -> MapSnapshot:
        with self._lock:
            return self._snapshot

    def age(self, now: float) -> float | None:
        """Seconds since the last usable map update (None: never)."""
        updated = self.latest().updated
        return None if updated is None else now - updated

    def start(self) -> None:
        if isinstance(self.timebase, VirtualClock):
            self._start_inline(self.timebase)
            return
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._process = ctx.Process(target=_worker, args=(child, self.spec), name="perception",
                                    daemon=True)
        self._process.start()
        child.close()
        self._running = True
        self._thread = threading.Thread(target=self._run, name="perception", daemon=True)
        self._thread.start()

    def _start_inline(self, clock: VirtualClock) -> None:
        """Frames computed on the virtual clock's events (see the module text)."""
        try:
            answers = _Answers(self.spec, clock.now)
        except Exception as e:
            self._set_status(f"camera failed to start: {type(e).__name__}: {e}")
            return
        self._running = True
        latency = 1.0 / self.rate

        def frame() -> bool:
            if not self._running:
                answers.close()
                return False
            request = self._request()
            if request is not None:
                answer = answers(*request)
                clock.at(clock.now() + latency, lambda: self._publish(*answer))
            return True
        clock.every(1.0 / self.rate, frame)

    def stop(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._process is not None:
            with contextlib.suppress(OSError, ValueError):
                self._conn.send(None)
            if not self._ready:  # still starting (a spawn imports for ~1 s): nothing to close
                self._process.terminate()
            self._process.join(timeout=2.0)
            if self._process.is_alive():
                self._process.terminate()
                self._process.join(timeout=1.0)
            self._conn.close()
            self._process = None

    def _run(self) -> None:
        if not self._wait_ready():
            return
        self._ready = True
        next_t = self.clock()
        while self._running:
            request = self._request()
            if request is not None:
                try:
                    self._conn.send(request)
                    self._publish(*self._conn.recv())
                except (EOFError, OSError) as e:
                    self._set_status(f"perception process died: {type(e).__name__}")
                    return
            next_t = max(next_t + 1.0 / self.rate, self.clock())
            time.sleep(max(0.0, next_t - self.clock()))

    def _wait_ready(self) -> bool:
        """Wait for the worker's hello (its camera opened) or its error."""
        deadline = self.clock() + START_TIMEOUT
        while self._running and self.clock() < deadline:
            if self._conn.poll(0.05):
                try:
                    ok, message = self._conn.recv()
                except (EOFError, OSError):
                    ok, message = False, "perception process died while starting"
                if not ok:
                    self._set_status(message)
                return ok
        self._set_status(f"perception process did not start within {START_TIMEOUT} s")
        return False

    def _request(self) -> tuple[np.ndarray | None, np.ndarray | None] | None:
        """(estimated pose, true pose) for the next frame; None: no frame this cycle."""
        true = None
        if self.truth is not None:
            true = self.truth()
            if true is None:
                return None
        return self.pose(), true

    def _set_status(self, status: str) -> None:
        new = replace(self.latest(), status=status)
        with self._lock:
            self._snapshot = new

    def _publish(self, obstacles: tuple[Box, ...], target: np.ndarray | None,
                 target_box: Box | None, updated: float | None, status: str,
                 timing: dict[str, float], images: CameraImages | None,
                 measured: tuple[Box, ...], unknown: tuple[Box, ...], free_space: Any) -> None:
        old = self.latest()
        self.frame_ms.append(timing.get("perception", float("nan")))
        fresh = updated is not None and updated != old.updated
        new = MapSnapshot(obstacles if fresh else old.obstacles,
                          target if target is not None else old.target, updated,
                          target_box if target_box is not None else old.target_box,
                          old.version + int(fresh), old.frames + 1, status, timing,
                          images if images is not None else old.images,
                          measured if fresh else old.measured,
                          unknown if fresh else old.unknown,
                          free_space if fresh else old.free_space)
        with self._lock:
            self._snapshot = new


class _RequestedSource:
    """Worker-side frame source: the real one, or the synthetic camera at the requested pose
    (frames stamped by `clock`)."""

    def __init__(self, spec: CameraSpec, clock: Callable[[], float] = time.monotonic) -> None:
        self.spec, self.clock = spec, clock
        self.true_pose: np.ndarray | None = None
        self._count = 0
        if spec.kind == "synthetic":
            self._rng = np.random.default_rng(spec.seed)
            self._device = None
        elif spec.kind == "file":
            from perception.sources import FileSource

            self._device = FileSource(spec.path, loop=True)
        elif spec.kind == "realsense":
            from perception.realsense import RealSenseSource

            self._device = RealSenseSource(spec.perception.realsense)
        else:
            raise ValueError(f"unknown camera kind {spec.kind!r}")

    def read(self, timeout: float = 1.0) -> Any:
        if self._device is not None:
            return self._device.read(timeout)
        from perception.synthetic import render

        n = self._count
        self._count += 1
        return render(self.spec.scene, self.true_pose, self.spec.intrinsics, self.spec.noise,
                      self._rng, self.clock(), n)

    def close(self) -> None:
        if self._device is not None:
            self._device.close()


class _Answers:
    """One frame's map per call (estimated pose, true pose) → the tuple `CameraThread.
    _publish` takes; the worker's, or inline on a virtual clock (`clock` stamps the frames
    and the map). Kind "truth": the scene's true boxes, no unknown space."""

    def __init__(self, spec: CameraSpec, clock: Callable[[], float] = time.monotonic) -> None:
        self.spec, self.clock = spec, clock
        self._last_images = -float("inf")
        if spec.kind == "truth":
            self.loop: Any = None
            return
        from perception.loop import PerceptionLoop

        self.source = _RequestedSource(spec, clock)
        self._estimate: np.ndarray | None = None
        self.loop = PerceptionLoop(self.source, pose=self._pose, config=spec.perception,
                                   clock=clock, free_space=_free_space(spec))

    def _pose(self, frame: Any) -> np.ndarray:
        if self._estimate is None:
            raise ValueError("no robot state read yet")
        return self._estimate

    def __call__(self, estimate: np.ndarray | None, true_pose: np.ndarray | None
                 ) -> tuple[Any, ...]:
        if self.loop is None:
            return self._truth()
        self._estimate, self.source.true_pose = estimate, true_pose
        t0 = time.perf_counter()
        loop, step = self.loop, self.loop.step()
        timing = dict(step.detection.timing) if step.detection is not None else {}
        timing["perception"] = 1e3 * (time.perf_counter() - t0)
        status = f"{step.status}: {step.message}" if step.message else str(step.status)
        det = step.detection
        target_box = det.target_box if det is not None and det.usable else None
        images, period = None, self.spec.image_period
        if period > 0 and self.clock() - self._last_images >= period:
            images = _images(step, self.spec.perception)
            self._last_images = self.clock() if images is not None else self._last_images
        return (tuple(step.obstacles), step.target, target_box, loop.map.last_update, status,
                timing, images, tuple(t.box for t in loop.map.tracks), tuple(step.unknown),
                loop.free_space)

    def _truth(self) -> tuple[Any, ...]:
        """The true map now: the scene's obstacles (measured = inflated = true), its target."""
        scene = self.spec.scene
        obstacles = tuple(scene.boxes("red"))
        targets = scene.boxes("green")
        target_box = targets[0] if targets else None
        target = None if target_box is None else np.asarray(target_box.center, float).copy()
        return (obstacles, target, target_box, self.clock(), "truth", {}, None, obstacles, (),
                None)

    def close(self) -> None:
        if self.loop is not None:
            self.loop.close()


def _worker(conn: Any, spec: CameraSpec) -> None:
    """Perception process: one frame per request (estimated pose, true pose) → map answer."""
    try:
        answers = _Answers(spec)
    except Exception as e:
        conn.send((False, f"camera failed to start: {type(e).__name__}: {e}"))
        return
    conn.send((True, ""))
    try:
        while (request := conn.recv()) is not None:
            conn.send(answers(*request))
    except (EOFError, OSError, KeyboardInterrupt):
        pass
    finally:
        answers.close()


def _free_space(spec: CameraSpec) -> Any:
    """The spec's observed-free space grid, its known-free boxes marked (None: no grid)."""
    if spec.free_lower is None or spec.free_upper is None:
        return None
    from perception.free_space import FreeSpace

    space = FreeSpace.over(np.asarray(spec.free_lower), np.asarray(spec.free_upper),
                           spec.perception)
    for lower, upper in spec.known_free:
        space.mark_free(np.asarray(lower), np.asarray(upper))
    return space


def _images(step: Any, config: Any) -> CameraImages | None:
    """The step's frame as `CameraImages` (None without a frame or a pose)."""
    frame, pose = step.frame, step.world_T_camera
    if frame is None or pose is None or frame.problem() is not None:
        return None
    from perception.recording import class_mask

    k = frame.intrinsics
    return CameraImages(np.asarray(pose, float), (k.fx, k.fy, k.ppx, k.ppy, k.width, k.height),
                        frame.color_bgr, np.asarray(frame.depth_m, np.float32),
                        class_mask(frame.color_bgr, config))
