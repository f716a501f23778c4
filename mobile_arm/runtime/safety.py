"""What stands between the control loop and the motors: the command gate and the watchdogs.

`Actuators` is the only path from the daemon to the drivers: it takes a `FilterResult` (so no
command leaves that the SafetyFilter did not check) and it owns the safe stop (zero base
velocity frame, arm feed hold). Once stopped it sends nothing else; a command that raced the
stop is followed by the stop bytes again, so a stop is always the last thing on both lines.
The arm streams ahead of its status (the queued blocks and the status line's age: 0.05 s
median, over 0.1 s on a loaded machine), and the filter's joint-limit barrier starts from the
status: with a lag beyond 1/joint_gamma − dt its command would take the streamed position past
a firmware soft limit, which the arm refuses. So the gate keeps the position its streamed
blocks end at and scales the whole command down (s u, 0 ≤ s ≤ 1: every barrier row holds for
s u when it holds for u and for 0) so that position stays within the joint ranges.

`Supervisor` is a thread polling at `daemon.supervisor_period` (on a virtual clock an event
at that period: `runtime.timebase`): a stop request (a stop
signal), a driver's sticky fault (lost serial line, alarm, timeout, unreadable reply), a tick
overrunning `daemon.overrun` periods, a stale obstacle map while moving and an event stream
that failed (stdout closed: `EventLog.check`) each trip the safe stop at once, from this
thread, whatever the control loop is doing; so does the control loop reading no state from
the hardware for `daemon.state_timeout` while moving.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from drivers.contracts import Tool
from mobile_arm.model.dh import ARM_JOINTS
from mobile_arm.model.robot import MobileArm
from mobile_arm.runtime.config import DaemonConfig
from mobile_arm.runtime.states import EventLog, Fault
from mobile_arm.runtime.timebase import Timebase, VirtualClock
from mobile_arm.safety.cbf import FilterResult

RANGE_MARGIN = 1e-5  # rad: the streamed arm position is kept this far inside its joint ranges


@dataclass(frozen=True)
class Trip:
    """Why and when the robot was stopped. `trigger` is when the condition arose (monotonic
    s), `stopped` when both stops were written; `signal` is set for an operator stop."""

    fault: Fault
    trigger: float
    stopped: float
    signal: int | None = None
    notes: tuple[str, ...] = ()

    @property
    def latency(self) -> float:
        """Seconds from the condition to the stop bytes."""
        return self.stopped - self.trigger


class Actuators:
    """Filter results to driver commands, and the safe stop. Thread-safe."""

    def __init__(self, robot: MobileArm, arm: Any, base: Any, dt: float,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.robot = robot
        self.arm, self.base, self.dt, self.clock = arm, base, dt, clock
        self._arm_idx = np.array([robot.index(j) for j in ARM_JOINTS])
        self._lo = robot.lower[self._arm_idx] + RANGE_MARGIN
        self._hi = robot.upper[self._arm_idx] - RANGE_MARGIN
        self.streamed: np.ndarray | None = None  # (6,) rad: where the streamed blocks end
        self.stopped = False
        self.commands = 0
        self._lock = threading.Lock()

    def send(self, res: FilterResult, q: np.ndarray) -> np.ndarray:
        """Send the filter's command for one period at state q; returns the u sent ((nv,),
        zero when the filter braked or the gate is stopped, scaled down when it would stream
        the arm past a joint range)."""
        if not isinstance(res, FilterResult):
            raise TypeError(f"only SafetyFilter results are sent, got {type(res).__name__}")
        u = np.zeros(self.robot.nv) if res.braking else res.u
        if self.stopped:
            return np.zeros_like(u)
        if self.streamed is None:  # the first block: the arm streams from where it stands
            self.streamed = np.array(q[self._arm_idx], dtype=float)
        u = u * self._in_range(u[self._arm_idx] * self.dt)
        body = self.robot.base_velocity_map(q) @ u
        self.arm.stream_velocity(u[self._arm_idx], self.dt)
        self.streamed = self.streamed + u[self._arm_idx] * self.dt
        self.base.send_velocity(body)
        self.commands += 1
        if self.stopped:  # a stop was written while this command was: stop again, last
            self._stop_bytes()
        return u

    def _in_range(self, step: np.ndarray) -> float:
        """The largest s in [0, 1] that keeps `streamed` + s `step` (6,) rad within the joint
        ranges on every joint moving outward (0 for one already past its range)."""
        assert self.streamed is not None
        room = np.where(step < 0, self.streamed - self._lo, self._hi - self.streamed)
        moving = step != 0
        if not moving.any():
            return 1.0
        return float(np.clip(np.min(room[moving] / np.abs(step[moving])), 0.0, 1.0))

    def brake(self) -> None:
        """The filter's braking command u = 0 for the coming period: a zero base frame (the arm
        is streamed one period at a time, so it stops at the end of its last block)."""
        if not self.stopped:
            self.base.send_velocity(np.zeros(3))
            if self.stopped:
                self._stop_bytes()

    def close_gripper(self) -> None:
        """Close the gripper (not a motion command); nothing once stopped."""
        if not self.stopped:
            self.arm.set_tool(Tool.GRIPPER_CLOSED)

    def safe_stop(self) -> tuple[float, list[str]]:
        """Zero base velocity and arm feed hold, once; returns (time written, notes on what
        could not be sent because that driver had already stopped or lost its line)."""
        with self._lock:
            first = not self.stopped
            self.stopped = True
        notes = self._stop_bytes() if first else []
        return self.clock(), notes

    def _stop_bytes(self) -> list[str]:
        notes = []
        for name, call in (("base", self.base.stop), ("arm", self.arm.hold)):
            try:
                call()
            except Exception as e:  # the driver's own fault handling already sent its stop
                notes.append(f"{name} stop not sent ({type(e).__name__}: {e})")
        return notes


class Supervisor:
    """Watchdog thread; `trip` is also how the control loop reports a fault of its own."""

    def __init__(self, cfg: DaemonConfig, period: float, actuators: Actuators, log: EventLog,
                 *, perception_age: Callable[[float], float | None] | None = None,
                 state_age: Callable[[float], float | None] | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 timebase: Timebase | None = None) -> None:
        self.cfg, self.period, self.actuators, self.log, self.clock = (
            cfg, period, actuators, log, clock)
        self.perception_age, self.state_age = perception_age, state_age
        self.timebase = timebase  # a virtual clock polls it as an event at its period
        self.moving = False  # perception watchdog armed (navigate, grasp)
        self.trip_record: Trip | None = None
        self._tick_start: float | None = None
        self._signal: tuple[int, float] | None = None
        self._drivers: list[tuple[str, Any]] = []
        self._lock = threading.Lock()
        self._running = False
        self._thread: threading.Thread | None = None

    # -- control loop side ---------------------------------------------------------------------
    def watch(self, name: str, driver: Any) -> None:
        """Trip when `driver.fault` (a sticky driver fault) is set."""
        self._drivers.append((name, driver))

    def tick_begin(self, t: float) -> None:
        self._tick_start = t

    def tick_end(self) -> None:
        self._tick_start = None

    def request_stop(self, signum: int, at: float | None = None) -> None:
        """From a signal handler: only records the request (the thread acts on it); `at`:
        when the signal came (`clock` s; default now)."""
        if self._signal is None:
            self._signal = (signum, self.clock() if at is None else at)

    @property
    def tripped(self) -> bool:
        return self.trip_record is not None

    def trip(self, fault: Fault, trigger: float | None = None, signal: int | None = None
             ) -> Trip:
        """Safe stop for `fault` (first one wins) and log it; returns the trip record."""
        with self._lock:
            if self.trip_record is not None:
                return self.trip_record
            trigger = self.clock() if trigger is None else trigger
            stopped, notes = self.actuators.safe_stop()
            rec = Trip(fault, trigger, stopped, signal, tuple(notes))
            self.trip_record = rec
        self.log.emit("safe_stop", "WARN" if signal else "ERROR", source=fault.source,
                      reason=fault.reason, latency_ms=round(1e3 * rec.latency, 3),
                      notes=list(notes))
        return rec

    # -- thread ------------------------------------------------------------------------------
    def start(self) -> None:
        """Poll in a thread; on a virtual clock, as its event every `supervisor_period`."""
        self._running = True
        if isinstance(self.timebase, VirtualClock):
            self.timebase.every(self.cfg.supervisor_period, self._poll)
            return
        self._thread = threading.Thread(target=self._run, name="supervisor", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._running = False
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)

    def _run(self) -> None:
        refused = realtime(self.cfg.realtime_priority)
        if refused:
            self.log.emit("realtime", "WARN", thread="supervisor", refused=refused)
        while self._poll():
            time.sleep(self.cfg.supervisor_period)

    def _poll(self) -> bool:
        """One watchdog pass (a found condition trips); whether to poll again."""
        if not self._running or self.tripped:
            return False
        try:
            found = self.check(self.clock())
        except Exception as e:  # a watchdog bug must stop the robot, not the watchdog
            found = (Fault("supervisor", f"{type(e).__name__}: {e}"), self.clock(), None)
        if found is not None:
            self.trip(*found)
            return False
        return True

    def check(self, now: float) -> tuple[Fault, float, int | None] | None:
        """The first watchdog condition that holds at `now`: (fault, trigger time, signal)."""
        if self._signal is not None:
            signum, t = self._signal
            return signal_fault(signum), t, signum
        if (lost := self.log.check()) is not None:
            return output_fault(lost), now, None
        for name, driver in self._drivers:
            err = getattr(driver, "fault", None)
            if err is not None:
                t = getattr(driver, "fault_time", None) or now
                return Fault(f"{name} driver", f"{type(err).__name__}: {err}"), t, None
        start = self._tick_start
        limit = self.cfg.overrun * self.period
        if start is not None and now - start > limit:
            return Fault("loop overrun", f"a tick has run {1e3 * (now - start):.1f} ms, limit "
                                         f"{1e3 * limit:.1f} ms"), start + limit, None
        if self.moving and self.state_age is not None:
            age = self.state_age(now)
            limit = self.cfg.state_timeout
            if age is not None and age > limit:
                return (Fault("state", f"no state read from the hardware for {age:.3f} s, "
                                       f"limit {limit} s"), now - age + limit, None)
        if self.moving and self.perception_age is not None:
            age = self.perception_age(now)
            timeout = self.cfg.perception_timeout
            if age is None or age > timeout:
                seen = "never updated" if age is None else f"{age:.3f} s old"
                trigger = now if age is None else now - age + timeout
                return (Fault("perception", f"obstacle map {seen}, limit {timeout} s"),
                        min(trigger, now), None)
        return None



def signal_fault(signum: int) -> Fault:
    """The fault of an operator's stop signal (`signals.INTERRUPTS`)."""
    try:
        name = f"{signal.Signals(signum).name} (signal {signum})"
    except ValueError:
        name = f"signal {signum}"
    return Fault("signal", f"stop requested by {name}")


def output_fault(error: BaseException) -> Fault:
    """The fault of an event stream that failed (`EventLog.broken`): nobody can follow the run."""
    return Fault("output", f"the event stream cannot be written ({type(error).__name__}: {error}); "
                           "a run nobody can follow is stopped")


def realtime(priority: int) -> str | None:
    """Give the calling thread SCHED_FIFO `priority` (0: leave it); threads and processes it
    starts later get normal scheduling. Returns why it was refused, or None."""
    if priority <= 0:
        return None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK,
                              os.sched_param(priority))
    except (OSError, AttributeError) as e:
        return f"{type(e).__name__}: {e}"
    return None
