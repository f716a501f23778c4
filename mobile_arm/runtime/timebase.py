"""The daemon's time: the wall clock, or a virtual clock that a simulated world advances.

Everything in the daemon that waits or works beside the control loop goes through a
`Timebase`: the loop's sleeps, the planner built while the loop ticks braked (`start`), the
replanner, the perception thread and the supervisor (`every`, `at` on a virtual clock).
`WallTime` is the robot's: `time.monotonic`, `time.sleep`, work in threads. `VirtualClock` is
a simulation's: time is a number that only `sleep` advances, running every event that falls
due on the way, in time order, on the calling thread. Work started on it runs inline at once
and its result counts as ready a fixed modelled `latency` (s) later, whatever its compute
took: a run is deterministic for its inputs and runs as fast as the CPU allows.
"""

from __future__ import annotations

import heapq
import threading
import time
from collections.abc import Callable
from typing import Generic, Protocol, TypeVar

T = TypeVar("T")
T_co = TypeVar("T_co", covariant=True)


class Job(Protocol[T_co]):
    """Work started beside the loop: `alive()` until its result is ready."""

    def alive(self) -> bool: ...

    def result(self) -> T_co:
        """Its value, or its exception raised here (once not alive)."""
        ...


class Timebase(Protocol):
    """The clock the daemon reads and sleeps on (see the module text)."""

    @property
    def virtual(self) -> bool: ...

    def now(self) -> float:
        """Seconds (monotonic)."""
        ...

    def sleep(self, seconds: float) -> None: ...

    def start(self, work: Callable[[], T], name: str, latency: float) -> Job[T]:
        """Run `work` beside the loop (`latency`: its modelled duration on a virtual clock)."""
        ...


class _Outcome(Generic[T]):
    """The value or the exception of a finished `work()`."""

    def __init__(self) -> None:
        self.ok, self.value, self.error = False, None, None  # type: ignore[var-annotated]

    def run(self, work: Callable[[], T]) -> None:
        try:
            self.value, self.ok = work(), True  # type: ignore[assignment]
        except BaseException as e:  # handed to the caller of `result`
            self.error = e  # type: ignore[assignment]

    def get(self) -> T:
        if not self.ok:
            assert self.error is not None, "the work has not finished"
            raise self.error
        return self.value  # type: ignore[return-value]


class _ThreadJob(Generic[T]):
    def __init__(self, work: Callable[[], T], name: str) -> None:
        self._outcome: _Outcome[T] = _Outcome()
        self._thread = threading.Thread(target=self._outcome.run, args=(work,), name=name,
                                        daemon=True)
        self._thread.start()

    def alive(self) -> bool:
        return self._thread.is_alive()

    def result(self) -> T:
        self._thread.join()
        return self._outcome.get()


class WallTime:
    """The robot's time: `time.monotonic` (or `clock`), `time.sleep`, work in threads."""

    virtual = False

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.now = clock

    def sleep(self, seconds: float) -> None:
        time.sleep(max(0.0, seconds))

    def start(self, work: Callable[[], T], name: str, latency: float) -> Job[T]:
        return _ThreadJob(work, name)


class _InlineJob(Generic[T]):
    def __init__(self, clock: VirtualClock, work: Callable[[], T], latency: float) -> None:
        self._clock, self._ready = clock, clock.now() + latency
        self._outcome: _Outcome[T] = _Outcome()
        self._outcome.run(work)

    def alive(self) -> bool:
        return self._clock.now() < self._ready

    def result(self) -> T:
        return self._outcome.get()


class VirtualClock:
    """Virtual seconds from `start`. `sleep(s)` moves time on by s, running each event due
    on the way at its own time (ties in the order scheduled); `at(t, fn)` schedules `fn()`,
    `every(period, fn)` calls `fn()` every `period` s from now while it returns True. Events
    may schedule events but not sleep."""

    virtual = True

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)
        self._events: list[tuple[float, int, Callable[[], None]]] = []
        self._serial = 0
        self._advancing = False

    def now(self) -> float:
        return self._t

    def at(self, t: float, fn: Callable[[], None]) -> None:
        self._serial += 1
        heapq.heappush(self._events, (max(float(t), self._t), self._serial, fn))

    def every(self, period: float, fn: Callable[[], bool]) -> None:
        if period <= 0:
            raise ValueError(f"period must be > 0 s, got {period}")
        t0, count = self._t, [0]

        def tick() -> None:
            if fn():
                count[0] += 1
                self.at(t0 + count[0] * period, tick)  # no drift from summed periods
        self.at(t0, tick)

    def sleep(self, seconds: float) -> None:
        self.advance_to(self._t + max(0.0, float(seconds)))

    def advance_to(self, t: float) -> None:
        """Run the events due up to `t` in order, each at its time; then the time is `t`."""
        if self._advancing:
            raise RuntimeError("a virtual-clock event may not sleep")
        self._advancing = True
        try:
            while self._events and self._events[0][0] <= t:
                when, _, fn = heapq.heappop(self._events)
                self._t = max(self._t, when)
                fn()
            self._t = max(self._t, t)
        finally:
            self._advancing = False

    def start(self, work: Callable[[], T], name: str, latency: float) -> Job[T]:
        return _InlineJob(self, work, latency)
