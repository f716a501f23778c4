"""The perception thread: frames → obstacle map at camera rate, beside the control loop.

`CameraThread` runs `perception.PerceptionLoop.step` (which never raises) every 1 / rate s and
publishes a `MapSnapshot`; the control loop and the watchdog read the latest one. The camera
pose of each frame comes from the caller's `pose` function: FK of the state the drivers
reported, as on the robot.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mobile_arm.box import Box
from perception.loop import PerceptionLoop, Step


@dataclass(frozen=True)
class MapSnapshot:
    """The obstacle map as last published: inflated world boxes, the target point (3,) or None,
    when the map was last updated by a usable frame (monotonic s, None: never), a version
    number that grows with each usable update, and per-frame timing (ms)."""

    obstacles: tuple[Box, ...] = ()
    target: np.ndarray | None = None
    updated: float | None = None
    version: int = 0
    frames: int = 0
    status: str = "no frame yet"
    timing_ms: dict[str, float] = field(default_factory=dict)


class CameraThread:
    """Runs a `PerceptionLoop` at `rate` Hz in a daemon thread."""

    def __init__(self, loop: PerceptionLoop, rate: float,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.loop = loop
        self.rate = rate
        self.clock = clock
        self._snapshot = MapSnapshot()
        self._lock = threading.Lock()
        self._running = False
        self._thread: threading.Thread | None = None

    def latest(self) -> MapSnapshot:
        with self._lock:
            return self._snapshot

    def age(self, now: float) -> float | None:
        """Seconds since the last usable map update (None: never)."""
        updated = self.latest().updated
        return None if updated is None else now - updated

    def start(self) -> None:
        self._running = True
        self._thread = threading.Thread(target=self._run, name="perception", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self.loop.close()

    def _run(self) -> None:
        next_t = self.clock()
        while self._running:
            t0 = time.perf_counter()
            step = self.loop.step()
            ms = 1e3 * (time.perf_counter() - t0)
            self._publish(step, ms)
            next_t = max(next_t + 1.0 / self.rate, self.clock())
            time.sleep(max(0.0, next_t - self.clock()))

    def _publish(self, step: Step, ms: float) -> None:
        old = self.latest()
        updated = self.loop.map.last_update
        fresh = updated is not None and updated != old.updated
        timing = dict(step.detection.timing) if step.detection is not None else {}
        timing["perception"] = ms
        status = f"{step.status}: {step.message}" if step.message else str(step.status)
        new = MapSnapshot(
            tuple(step.obstacles) if fresh else old.obstacles,
            step.target if step.target is not None else old.target,
            updated, old.version + int(fresh), old.frames + 1, status, timing)
        with self._lock:
            self._snapshot = new
