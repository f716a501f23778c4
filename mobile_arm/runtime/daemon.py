"""The onboard daemon: camera → obstacle map → planner → SafetyFilter → drivers, at filter.dt.

Each tick reads the state the hardware reports (the arm's latest status line, polled by its
driver every tick, and the base's odometry from its wheel feedback), runs the controller (the
reach-avoid planner, then the grasp), filters its nominal command and sends the result through
`safety.Actuators`. With a mission workspace, perception keeps the observed-free space and the
planner avoids the space not observed free like an obstacle; the robot first looks around
(`Mission.looker`). A changed map (from the perception process, `camera.py`) that the
planner's current safe set still misses (exact check) is taken without braking: the regions
are rebuilt in a thread and switched in between ticks (`Replanner`). Any other change is
handed to the controller between ticks with the robot braked, so a rebuild is not a loop
overrun. The state machine (`states.py`) logs every transition; the watchdogs
(`safety.Supervisor` and the per-tick checks here: stale or jumping state, a filter braking
without recovering, the run's time) turn every fault into a safe stop. `Daemon.run()` returns
the process exit code (`mobile_arm.exit_codes.ExitCode`, or 128 + the signal number after a
stop signal: `signals.INTERRUPTS`). Every wait and all the work beside the loop (perception,
replans, builds, the supervisor) go through the daemon's `timebase`: the wall's on the robot,
a simulated world's virtual clock (`runtime.timebase.VirtualClock`) in simulation.
"""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol, TypeGuard, TypeVar

import numpy as np

from drivers.contracts import ArmState, Pose2D
from drivers.errors import DriverError, DriverTimeout
from mobile_arm.exit_codes import ExitCode
from mobile_arm.geometry.angles import wrap_angle
from mobile_arm.geometry.box import Box, same_box
from mobile_arm.model.dh import ARM_JOINTS
from mobile_arm.model.mecanum import compose
from mobile_arm.model.robot import MobileArm
from mobile_arm.model.urdf import BASE_JOINTS
from mobile_arm.planning.planner import Goal
from mobile_arm.runtime.camera import CameraImages, CameraSpec, CameraThread, MapSnapshot
from mobile_arm.runtime.config import Settings
from mobile_arm.runtime.safety import (
    Actuators,
    Supervisor,
    output_fault,
    realtime,
    signal_fault,
)
from mobile_arm.runtime.states import EventLog, Fault, State, StateMachine
from mobile_arm.runtime.timebase import Timebase, VirtualClock, WallTime
from mobile_arm.safety.cbf import SafetyFilter
from mobile_arm.signals import INTERRUPTS, handled
from mobile_arm.stats import Quantiles
from mobile_arm.text import plural

STAGES = ("state", "controller", "filter", "send", "record")
# Python hands the GIL over every this many s (default 5 ms): short, so that the drivers'
# reader threads answer the control loop while the perception thread computes.
SWITCH_INTERVAL = 0.0005
TARGET_SHIFT = 0.05  # m: a measured target farther than this from the expected one is not used
# The garbage collector's automatic passes stop every thread for as long as they take (tens of
# ms over a long run): during a run only the young generations are collected, between ticks
# with this fraction of the period to spare, the middle one every GC_OLD_EVERY ticks.
GC_SLACK = 0.5
GC_OLD_EVERY = 50
OBSTACLE_TOLERANCE = 0.02  # m: a map change smaller than this does not rebuild the regions
# s: at most one replan off the control thread per this (its CPU is the control loop's too)
REPLAN_PERIOD = 0.3
STOP_POLL = 0.01  # s: how often the main thread checks for a stop while a driver call blocks
# virtual s (modelled) that background work takes on a virtual clock, whatever its compute:
REPLAN_LATENCY = 0.1  # a replan off the control thread (measured: 28-113 ms a build)
PLAN_LATENCY = 0.2  # building the navigator or the grasp while the loop ticks braked
SplitMap = tuple[tuple[Box, ...], tuple[Box, ...]]  # (obstacles, boxes of space not observed free)
T = TypeVar("T")


@dataclass
class Step:
    """One tick of a controller, the fields the daemon reads (`planner.PlanStep` has them too):
    command `u_nominal` (nv,), its `safe_set`, whether it is `done` with which `outcome` and
    `reason`; `close_gripper` asks the daemon to close the gripper, then step again."""

    u_nominal: np.ndarray
    safe_set: Any
    done: bool = False
    outcome: str | None = None
    reason: str = ""
    close_gripper: bool = False


class Controller(Protocol):
    """Per-tick nominal controller: `planner.ReachAvoidPlanner` or a grasp phase.
    `step(q)` returns an object with `u_nominal` (nv,), `safe_set`, `done`, `outcome`, `reason`."""

    def update_obstacles(self, boxes: Sequence[Box]) -> None: ...

    def step(self, q: np.ndarray) -> Any: ...


@dataclass
class Mission:
    """What the run does. `start_pose` (3,) is the base's world pose at start (odometry origin);
    `navigator(obstacles, target)` builds the reach-avoid controller once the map is known
    (target: the best estimate of the grasp target, or None); `grasper(q, obstacles, target,
    last_step, seen)` the grasp controller after the goal is reached, moving clear of
    `obstacles` (with the unknown space), its goal over `seen` (the obstacles alone) (None: the
    mission ends in the goal region). `target` (3,) is where the target is expected (the
    scene's): the camera's measurement replaces it when it lies within `TARGET_SHIFT` of it.
    `target_box` is the expected target's box (the support under it is cut below it when the
    camera's is not used)."""

    start_pose: np.ndarray
    navigator: Callable[[Sequence[Box], np.ndarray | None], Controller]
    grasper: Callable[[np.ndarray, Sequence[Box], np.ndarray, Any, Sequence[Box]],
                      Controller] | None = None
    target: np.ndarray | None = None
    target_box: Box | None = None
    # (lower, upper) (3,) of the room: perception keeps the observed-free space over it and
    # the planner avoids the rest; None: obstacles only (unknown space counts as free)
    workspace: tuple[np.ndarray, np.ndarray] | None = None
    # looker(q, obstacles): the look-around before the navigation (None: none)
    looker: Callable[[np.ndarray, Sequence[Box]], Controller] | None = None

    def best_target(self, seen: np.ndarray | None) -> tuple[np.ndarray | None, str]:
        """(target, source): the camera's if it agrees with the expected one, else that."""
        if seen is not None and (self.target is None or
                                 np.linalg.norm(seen - self.target) <= TARGET_SHIFT):
            return np.asarray(seen, float), "perception"
        return self.target, "expected"


class MapHolder(Controller, Protocol):
    """A controller that can keep moving on a map change its current safe set misses
    (`mission.LookAround`)."""

    def current_set_clear(self, boxes: Sequence[Box]) -> bool: ...

    def hold(self, boxes: Sequence[Box]) -> None: ...


class MapController(Protocol):
    """A controller that takes the space not observed free apart from the obstacles, keeps
    moving on a map change that leaves its current safe set valid and has its corridor
    replanned off the control thread (`planner.ReachAvoidPlanner`). With `deferred` set it
    does no rebuild in `step`: it sets `rebuild_wanted`, and the caller replans."""

    deferred: bool
    rebuild_wanted: bool

    def update_obstacles(self, boxes: Sequence[Box], unknown: Sequence[Box] = ()) -> None: ...

    def step(self, q: np.ndarray) -> Any: ...

    def current_set_clear(self, boxes: Sequence[Box]) -> bool: ...

    def hold(self, boxes: Sequence[Box], unknown: Sequence[Box] = ()) -> None: ...

    @property
    def corridor(self) -> Any: ...

    @property
    def index(self) -> int: ...

    def replan(self, q: np.ndarray, robot: MobileArm, obstacles: tuple[Box, ...],
               unknown: tuple[Box, ...], corridor: Any, index: int) -> Any: ...

    def adopt(self, corridor: Any, q: np.ndarray, velocity: np.ndarray | None = None
              ) -> bool | None:
        """Switch to `corridor` from `replan`: True; False: not from where the robot is, moving
        at `velocity` (nv,) (replan again); None: there is none on this map (the next step
        ends the run)."""
        ...


class Replanner:
    """Replans a `MapController` beside the control loop (with its own FK data) from the
    newest request (q, obstacles, unknown, with its corridor and region index then), one
    replan per `REPLAN_PERIOD` at most; `take()` returns the corridor of the newest request
    once (None until then). Older requests are dropped. On `WallTime` the replans run in a
    thread; on a virtual clock inline when picked up, the corridor ready `REPLAN_LATENCY`
    (virtual s, modelled) later."""

    def __init__(self, controller: MapController, robot: MobileArm,
                 timebase: Timebase | None = None) -> None:
        self.controller, self.robot = controller, MobileArm(robot.model, robot.config)
        self.timebase = timebase or WallTime()
        self._lock = threading.Lock()
        self._request: tuple[Any, ...] | None = None
        self._done: tuple[int, Any] | None = None
        self._serial = 0
        self._thread: threading.Thread | None = None
        self._busy = False  # virtual clock: a replan is running or its period not over
        self.builds_ms = Quantiles()  # ms a replan took, streamed (bounded memory)

    def request(self, q: np.ndarray, obstacles: Sequence[Box], unknown: Sequence[Box], *,
                keep: bool = True) -> None:
        """Replan from q on this map; `keep`: the current corridor may be kept if valid."""
        with self._lock:
            self._serial += 1
            self._request = (self._serial, q.copy(), tuple(obstacles), tuple(unknown),
                             self.controller.corridor if keep else None,
                             self.controller.index)
            if isinstance(self.timebase, VirtualClock):
                if not self._busy:
                    self._busy = True
                    self.timebase.at(self.timebase.now(), self._virtual)
            elif self._thread is None:
                self._thread = threading.Thread(target=self._work, name="replan", daemon=True)
                self._thread.start()

    def take(self) -> Any:
        with self._lock:
            done, self._done = self._done, None
        return None if done is None or done[0] != self._serial else done[1]

    def _replan(self) -> tuple[int, Any, float] | None:
        """The newest request replanned: (its serial, the corridor, s spent); None: none."""
        with self._lock:
            request, self._request = self._request, None
            if request is None:
                return None
        serial, q, obstacles, unknown, corridor, index = request
        t0 = time.perf_counter()
        corridor = self.controller.replan(q, self.robot, obstacles, unknown, corridor, index)
        spent = time.perf_counter() - t0
        self.builds_ms.add(1e3 * spent)
        return serial, corridor, spent

    def _publish(self, serial: int, corridor: Any) -> None:
        with self._lock:
            self._done = (serial, corridor)

    def _work(self) -> None:
        while True:
            with self._lock:
                if self._request is None:
                    self._thread = None
                    return
            done = self._replan()
            if done is not None:
                self._publish(done[0], done[1])
                time.sleep(max(0.0, REPLAN_PERIOD - done[2]))

    def _virtual(self) -> None:
        """One replan on the virtual clock (an event): published after `REPLAN_LATENCY`,
        the next one picked up after `REPLAN_PERIOD`."""
        clock = self.timebase
        assert isinstance(clock, VirtualClock)
        done = self._replan()
        if done is None:
            self._busy = False
            return
        serial, corridor = done[0], done[1]
        clock.at(clock.now() + REPLAN_LATENCY, lambda: self._publish(serial, corridor))
        clock.at(clock.now() + max(REPLAN_PERIOD, REPLAN_LATENCY), self._virtual)


def _stages() -> dict[str, Quantiles]:
    return {s: Quantiles() for s in STAGES}


@dataclass
class RunStats:
    """Timing of the ticks: per stage wall time and thread CPU (ms), tick time and start jitter
    (ms), each streamed into bounded memory (`stats.Quantiles`: exact up to its capacity,
    then within `stats.RESOLUTION`; an 8-hour run keeps flat memory); `last_ms` the latest
    tick's stage wall times."""

    wall_ms: dict[str, Quantiles] = field(default_factory=_stages)
    cpu_ms: dict[str, Quantiles] = field(default_factory=_stages)
    tick_ms: Quantiles = field(default_factory=Quantiles)
    jitter_ms: Quantiles = field(default_factory=Quantiles)
    last_ms: dict[str, float] = field(default_factory=dict)
    late_ticks: int = 0
    ticks: int = 0
    braked_replans: int = 0  # map changes taken with the robot braked (rebuilt between ticks)
    held_replans: int = 0  # map changes taken moving (the current safe set still valid)
    adopted: int = 0  # corridors built off the control thread and switched in
    replans: int = 0  # map changes handed to a controller
    braked_s: float = 0.0  # s the robot was held: map changes (braked between ticks), filter

    def lap(self, stage: str, wall_ms: float, cpu_ms: float) -> None:
        """One stage of a tick took `wall_ms` wall and `cpu_ms` thread CPU (ms)."""
        self.wall_ms[stage].add(wall_ms)
        self.cpu_ms[stage].add(cpu_ms)
        self.last_ms[stage] = wall_ms

    def summary(self) -> dict[str, Any]:
        """{stage: {median, p99}} wall and CPU, tick time, jitter (ms; None before a tick)."""
        return {"ticks": self.ticks, "late_ticks": self.late_ticks,
                "replans": self.replans, "replans_braked": self.braked_replans,
                "replans_held": self.held_replans, "corridors_adopted": self.adopted,
                "braked_s": round(self.braked_s, 4),
                "tick_ms": self.tick_ms.summary(), "jitter_ms": self.jitter_ms.summary(),
                "wall_ms": {s: v.summary() for s, v in self.wall_ms.items()},
                "cpu_ms": {s: v.summary() for s, v in self.cpu_ms.items()}}


class _Tripped(Exception):
    """Unwinds the control loop after the supervisor stopped the robot."""


class _SignalStop(Exception):
    """A stop signal arrived before anything was connected."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"{signal_fault(signum).reason} before connecting")
        self.signum = signum


class _Clock:
    """Stage stopwatch of one tick (wall and thread CPU)."""

    def __init__(self, stats: RunStats) -> None:
        self.stats = stats
        self.wall, self.cpu = time.perf_counter(), time.thread_time()

    def lap(self, stage: str) -> None:
        wall, cpu = time.perf_counter(), time.thread_time()
        self.stats.lap(stage, 1e3 * (wall - self.wall), 1e3 * (cpu - self.cpu))
        self.wall, self.cpu = wall, cpu


class Daemon:
    """One run of the robot. `connect()` returns (arm, base) drivers (`drivers.contracts`);
    `camera` is the perception worker's frame source, `truth` the true camera pose of a
    synthetic one (see `camera.CameraThread`)."""

    def __init__(self, settings: Settings, robot: MobileArm, mission: Mission,
                 connect: Callable[[], tuple[Any, Any]], camera: CameraSpec, *,
                 truth: Callable[[], np.ndarray | None] | None = None,
                 recorder: Any = None, log: EventLog | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 timebase: Timebase | None = None) -> None:
        self.settings, self.robot, self.mission = settings, robot, mission
        self.cfg = settings.daemon
        self.period = settings.core.filter.dt
        self.connect, self.camera_spec, self.truth = connect, camera, truth
        # the loop's sleeps and the work beside it: a virtual clock's time (a simulated
        # world's) or the wall's
        self.timebase = timebase or WallTime(clock)
        self.recorder, self.clock = recorder, self.timebase.now
        clock = self.clock
        self._fk = MobileArm(robot.model, robot.config)  # the camera thread's own FK data
        self.log = log or EventLog(clock=clock)
        if recorder is not None and getattr(recorder, "enabled", False):
            self.log.sinks.append(lambda text, level: recorder.log_text(text, level=level))
        self.sm = StateMachine(self.log)
        self.filter = SafetyFilter(robot, dt=self.period, config=settings.core)
        self.stats = RunStats()
        self.arm: Any = None
        self.base: Any = None
        self.actuators: Actuators | None = None
        self.supervisor: Supervisor | None = None
        self.camera: CameraThread | None = None
        self.outcome, self.reason = "", ""
        self.exit_code = ExitCode.FAULT
        self.q: np.ndarray | None = None  # last state read from the hardware
        self._q_stamps = np.zeros(robot.nq)  # when each coordinate of q was measured (s)
        self._state_stamp = 0.0
        self._base_idx = np.array([robot.index(n) for n in BASE_JOINTS])
        self._arm_idx = np.array([robot.index(j) for j in ARM_JOINTS])
        self._tick = 0
        self._logged_images: CameraImages | None = None
        self._logged_frames = 0
        self._realtime = False  # the loop runs SCHED_FIFO
        self._signal: tuple[int, float] | None = None  # the first stop signal, when (clock s)

    # -- the run -------------------------------------------------------------------------------
    def run(self, *, handle_signals: bool = True) -> int:
        """Run the mission to its end; returns the exit code. Never raises once its signal
        handlers are in: with `handle_signals`, every stop signal (`INTERRUPTS`, also one the
        caller ignores) from here until the summary is written requests a stop (`_signals`);
        without, the caller's KeyboardInterrupt (with its `signum`, if any) is one."""
        with self._signals(handle_signals):
            switch = sys.getswitchinterval()
            sys.setswitchinterval(SWITCH_INTERVAL)
            policy = os.sched_getscheduler(0), os.sched_getparam(0)
            gc_was_enabled = gc.isenabled()
            try:
                self.log.emit("start", config=str(self.settings.source or "defaults"),
                              period_s=self.period)
                refused = realtime(self.cfg.realtime_priority)
                self._realtime = self.cfg.realtime_priority > 0 and not refused
                if refused:
                    self.log.emit("realtime", "WARN", thread="control loop", refused=refused)
                gc.freeze()  # what exists now is never scanned again
                gc.disable()  # young generations are collected between ticks (`_drive`)
                self._mission()
            except _Tripped:
                pass
            except (_SignalStop, KeyboardInterrupt) as e:
                self._stopped_by(getattr(e, "signum", signal.SIGINT))
            except Fault as f:
                self._fault(f)
            except DriverError as e:
                self._driver_fault(e)
            except Exception as e:
                where = traceback.extract_tb(e.__traceback__)[-1]
                self._fault(Fault("exception", f"{type(e).__name__}: {e} "
                                               f"({where.filename}:{where.lineno})"))
            finally:
                self._shutdown()
                sys.setswitchinterval(switch)
                with contextlib.suppress(OSError):
                    os.sched_setscheduler(0, *policy)
                gc.unfreeze()
                if gc_was_enabled:
                    gc.enable()
        return int(self.exit_code)

    def _mission(self) -> None:
        self._connect()
        self._recover_arm()
        if self.cfg.home:
            self.sm.go(State.HOME)
            self._unblocked(self.arm.home, "home")
        else:
            self._unblocked(self.arm.unlock, "unlock")
        self._check_tripped()
        x, y, yaw = (float(v) for v in self.mission.start_pose)
        self.base.reset_odometry(Pose2D(x, y, yaw))
        self._first_state()
        self.sm.go(State.PERCEIVE)
        snap = self._perceive()
        step = self._navigate(snap)
        if step.outcome != "reached":
            return self._mission_failed("planner", step)
        if self.mission.grasper is None:
            return self._done(step)
        step = self._grasp(step, snap)
        if step.outcome != "grasped":
            return self._mission_failed("grasp", step)
        return self._done(step)

    def _connect(self) -> None:
        """Open the drivers; from here on the supervisor watches them (and acts on a stop
        signal that came while they were being opened)."""
        self._check_tripped()
        self.sm.go(State.CONNECT)
        before = {t.ident for t in threading.enumerate()}
        self.arm, self.base = self._unblocked(self.connect, "connect", _close_all)
        self._realtime_driver_threads(before)
        self.actuators = Actuators(self.robot, self.arm, self.base, self.period, self.clock)
        self.supervisor = Supervisor(self.cfg, self.period, self.actuators, self.log,
                                     perception_age=self._perception_age,
                                     state_age=self._state_age, clock=self.clock,
                                     timebase=self.timebase)
        self.supervisor.watch("arm", self.arm)
        self.supervisor.watch("base", self.base)
        self.supervisor.start()
        if self._signal is not None:
            self.supervisor.request_stop(*self._signal)
        self.log.emit("connected", arm=getattr(self.arm, "port", "?"),
                      base=getattr(self.base, "port", "?"))

    def _recover_arm(self) -> None:
        """Start from whatever state the firmware reports: a held arm (a safe stop mid-motion
        leaves it in Hold, where it queues `$H` forever), an alarm, a motion still running,
        are stopped and reset (`recover`) before homing."""
        state = self._unblocked(lambda: self.arm.status().state, "arm status")
        if state is not ArmState.IDLE:
            after = self._unblocked(self.arm.recover, "arm recover").state
            self.log.emit("arm_recover", "WARN", state=state.value, after=after.value)

    def _unblocked(self, work: Callable[[], T], name: str,
                   abandon: Callable[[T], None] | None = None) -> T:
        """`work()`, a driver call that may block for seconds (connecting, `recover`, homing),
        with the main thread free to act on a stop: it runs in a thread while the main thread
        checks every `STOP_POLL` s (`_check_tripped`) and unwinds the mission at once (closing
        the drivers then ends the call). A result that comes after the mission has left is
        handed to `abandon` (connected drivers: closed). On a virtual clock, inline."""
        if self.timebase.virtual:
            return work()
        lock = threading.Lock()
        box: dict[str, Any] = {}

        def call() -> None:
            try:
                value = work()
            except BaseException as e:  # handed to the main thread
                box["error"] = e
                return
            with lock:
                box["value"], left = value, "left" in box
            if left and abandon is not None:
                abandon(value)
        thread = threading.Thread(target=call, name=name, daemon=True)
        thread.start()
        try:
            while thread.is_alive():
                self._check_tripped()
                thread.join(STOP_POLL)
        except BaseException:
            with lock:
                box["left"] = True
            if "value" in box and abandon is not None:
                abandon(box["value"])
            raise
        if "error" in box:
            raise box["error"]
        return box["value"]

    def _realtime_driver_threads(self, before: set[int | None]) -> None:
        """The drivers' reader threads (those `connect` started) one priority below the loop:
        the loop waits on their locks, so a normally scheduled one preempted by other work
        would stall a tick (priority inversion)."""
        priority = self.cfg.realtime_priority - 1
        if priority <= 0 or not self._realtime:
            return
        for t in threading.enumerate():
            if t.ident in before or t.native_id is None:
                continue
            try:
                os.sched_setscheduler(t.native_id, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK,
                                      os.sched_param(priority))
            except OSError as e:
                self.log.emit("realtime", "WARN", thread=t.name, refused=f"{type(e).__name__}: {e}")

    def _navigate(self, snap: MapSnapshot) -> Any:
        """Reach-avoid into the goal; returns the planner's last step."""
        assert self.supervisor is not None
        target = self.mission.best_target(snap.target)[0]
        obstacles = self._map(snap)[0]
        # the goal over the obstacles alone: it may lie in space not yet observed free, which
        # the planner approaches through observed-free space, looking (a frontier path)
        navigator = self._braked_while(lambda: self.mission.navigator(obstacles, target))
        if not _takes_map(navigator):
            navigator.update_obstacles(_joined(self._moving_map(snap)))
        self._record_goal(navigator, target, snap)
        self.read_state()  # building the planner may have taken a while
        self.sm.go(State.NAVIGATE, f"{plural(len(snap.obstacles), 'obstacle')} in the map")
        self.supervisor.moving = True
        return self._drive(navigator, snap, self._moving_map)

    def _braked_while(self, work: Callable[[], T]) -> T:
        """`work()` (seconds of planning) in a thread while the loop ticks on braked at the
        control period, the state read every tick (its watchdogs fed, a stop signal acted
        on); its result, or its exception raised here."""
        assert self.supervisor is not None and self.actuators is not None
        job = self.timebase.start(work, "plan", PLAN_LATENCY)
        next_t = self.clock()
        while job.alive():
            self._check_tripped()
            now = self.clock()
            if now < next_t:
                self.timebase.sleep(next_t - now)
            self.supervisor.tick_begin(self.clock())
            self.read_state()
            self.actuators.brake()
            self.supervisor.tick_end()
            next_t += self.period
        return job.result()

    def _grasp(self, reached: Any, snap: MapSnapshot) -> Any:
        """The grasp from the goal region, at the measured target if it agrees with the
        expected one; returns the grasp's last step."""
        assert self.supervisor is not None and self.q is not None
        self.sm.go(State.GRASP, "goal region reached")
        self.supervisor.moving = False  # braked while the grasp is prepared
        snap = self.camera.latest() if self.camera is not None else snap
        target, source = self.mission.best_target(snap.target)
        if target is None:
            raise Fault("perception", "the grasp target was not seen from the goal region")
        self.log.emit("target", point=target, source=source, seen=snap.target)
        grasper, q, split = self.mission.grasper, self.q, self._map(snap)
        assert grasper is not None
        grasp = self._braked_while(lambda: grasper(q, _joined(split), target, reached, split[0]))
        self.read_state()
        self.supervisor.moving = True
        return self._drive(grasp, snap)

    def _map(self, snap: MapSnapshot) -> SplitMap:
        """(obstacles, boxes of space not observed free) to plan on, with the grasp target's
        room: the support under it cut below it (`below`), the unknown boxes open above its
        bottom over its footprint (`open_above`): the target is what the robot reaches for."""
        source = self.mission.best_target(snap.target)[1]
        tbox = snap.target_box if source == "perception" else self.mission.target_box
        if tbox is None:
            return snap.obstacles, snap.unknown
        return below(snap.obstacles, tbox, measured=snap.measured), open_above(snap.unknown, tbox)

    def _moving_map(self, snap: MapSnapshot) -> SplitMap:
        """The map the robot drives and looks around on: with the observed-free space kept,
        its unknown boxes alone (every return the camera has had lies inside them, so the
        obstacle boxes, merged and inflated, would only close passages the camera has seen
        free); without it, `_map`."""
        obstacles, unknown = self._map(snap)
        return ((), unknown) if snap.free_space is not None else (obstacles, unknown)

    def _perceive(self) -> MapSnapshot:
        """Start perception; wait (robot still, state watched) for a fresh map; then the
        mission's look-around, filtered like every motion. Returns the map after it."""
        self.camera = CameraThread(self._spec(), self.cfg.camera_rate, self._camera_pose,
                                   self.truth, self.clock, self.timebase)
        self.camera.start()
        deadline = self.clock() + self.cfg.perceive_timeout
        while True:
            self._check_tripped()
            self.read_state()
            snap = self.camera.latest()
            if snap.updated is not None:
                self.log.emit("map", obstacles=len(snap.obstacles), unknown=len(snap.unknown),
                              frames=snap.frames, target=snap.target)
                break
            if self.clock() > deadline:
                raise Fault("perception", f"no usable obstacle map within "
                                          f"{self.cfg.perceive_timeout} s "
                                          f"({plural(snap.frames, 'frame')}, last: {snap.status})")
            self.timebase.sleep(self.period)
        if self.mission.looker is None:
            return snap
        assert self.supervisor is not None and self.q is not None
        looker = self.mission.looker(self.q, _joined(self._moving_map(snap)))
        self._record_robot()  # the model's first logging (~10 ms CPU) before the first tick
        self.supervisor.moving = True
        step = self._drive(looker, snap, self._moving_map)
        self.supervisor.moving = False
        snap = self.camera.latest()
        self.log.emit("looked", outcome=step.outcome, reason=step.reason,
                      obstacles=len(snap.obstacles), unknown=len(snap.unknown))
        return snap

    def _spec(self) -> CameraSpec:
        """The camera spec of this run: images back at the recording's rate, and with a
        mission workspace the observed-free space over it, the robot's volume at the start
        (its edge points' box with their radii, grown by `start_clearance`) known free."""
        spec = self.camera_spec
        if self._recording:  # frames come back for the recording at its image rate
            rate = float(getattr(getattr(self.recorder, "config", None), "image_rate_hz", 5.0))
            spec = replace(spec, image_period=1.0 / rate)
        if self.mission.workspace is None or self.q is None:
            return spec
        lower, upper = (np.asarray(b, float) for b in self.mission.workspace)
        P, r = self.robot.positions(self.q), self.robot.edge_radii[:, None]
        grow = self.cfg.start_clearance
        body = (tuple((P - r).min(axis=0) - grow), tuple((P + r).max(axis=0) + grow))
        return replace(spec, free_lower=tuple(lower), free_upper=tuple(upper),
                       known_free=(body,))

    def _drive(self, controller: Controller, snap: MapSnapshot,
               map_of: Callable[[MapSnapshot], SplitMap] | None = None) -> Any:
        """Tick `controller` at the control period until it is done; returns its last step.
        A changed map goes to a `MapController`'s `Replanner`, which rebuilds its corridor off
        the control thread, switched in between ticks; the robot keeps moving if its current
        safe set misses the new map, else it is braked (the loop ticking on) until the new
        corridor comes. A controller that can `hold` a map its set misses keeps moving too;
        any other change is handed to the controller between ticks, the robot braked, so that
        a rebuild of its regions (tens of ms) is not a loop overrun. `map_of`: the map of a
        snapshot it moves on (default `_map`)."""
        assert self.supervisor is not None and self.actuators is not None
        map_of = map_of or self._map
        mapped = controller if _takes_map(controller) else None
        holder = controller if _holds_map(controller) else None
        replanner = Replanner(mapped, self.robot, self.timebase) if mapped is not None else None
        split = map_of(snap)
        version = snap.version
        # braked for a map the current safe set meets (or before the first corridor, which
        # the replanner builds too), until a new corridor is switched in
        stopped = mapped is not None and replanner is not None
        if mapped is not None and replanner is not None:
            mapped.deferred = True
            mapped.update_obstacles(*split)
            replanner.request(self._state(), *split)
            step: Any = Step(np.zeros(self.robot.nv), None)
        else:
            step = self._prime(controller, None, map_of)
        braking_since: float | None = None
        t_start = next_t = self.clock()
        # the robot's measured motion between the last two ticks' states: a moving robot
        # adopts a corridor only if it can enter its first safe set at that velocity
        velocity, last = np.zeros(self.robot.nv), (t_start, self._state())
        safe_set = None
        while not step.done:
            self._check_tripped()
            snap = self.camera.latest() if self.camera is not None else snap
            if snap.version != version and _map_changed(split, fresh := map_of(snap)):
                new, split = _joined(fresh), fresh
                clear = holder is not None and holder.current_set_clear(new)
                if mapped is not None and replanner is not None:  # rebuilt off the control
                    mapped.hold(*split)  # thread, the robot braked if need be
                    replanner.request(self._state(), *split)
                    if not clear and not stopped:
                        self.actuators.brake()
                        stopped = True
                        self.stats.braked_replans += 1
                    self.stats.held_replans += int(clear)
                    self.stats.replans += 1
                elif holder is not None and clear:
                    holder.hold(new)
                    self.stats.held_replans += 1
                    self.stats.replans += 1
                else:
                    step = self._prime(controller, snap, map_of)
                    next_t = self.clock()
                    if step.done:
                        break
            version = snap.version
            if (mapped is not None and replanner is not None
                    and (corridor := replanner.take()) is not None):
                adopted = mapped.adopt(corridor, self._state(), velocity)
                if adopted:
                    stopped = False
                    self.stats.adopted += 1
                    self._record_corridor(controller)
                elif adopted is False:  # the robot has left its first region: again
                    replanner.request(self._state(), *split)
                else:  # no corridor on this map: the controller's step says why
                    step = controller.step(self.read_state())
                    if step.done:
                        break
            now = self.clock()
            if now < next_t:
                self.timebase.sleep(next_t - now)
            t0 = self.clock()
            self.supervisor.tick_begin(t0)
            self.stats.jitter_ms.add(1e3 * (t0 - next_t))
            sw = _Clock(self.stats)
            q = self.read_state(query=stopped)  # braked, the arm streams no status lines
            velocity, last = self._velocity(q, t0, last), (t0, q)
            sw.lap("state")
            if stopped:  # the current safe set is invalid: braked until a corridor comes
                self.actuators.brake()
                self.stats.braked_s += self.period
            else:
                step = controller.step(q)
                sw.lap("controller")
                if step.done:
                    self.supervisor.tick_end()
                    break
                if mapped is not None and replanner is not None and mapped.rebuild_wanted:
                    mapped.rebuild_wanted = False  # stalled: rebuilt off this thread
                    replanner.request(q, *split, keep=False)
                    stopped = True
                    self.stats.braked_replans += 1
                res = self.filter.filter(q, step.u_nominal, step.safe_set)
                sw.lap("filter")
                self.actuators.send(res, q)
                sw.lap("send")
                braking_since = self._brake_watch(res, braking_since, t0)
                self.stats.braked_s += self.period if res.braking else 0.0
                self._record(q, step, res,
                             step.safe_set if step.safe_set is not safe_set else None, snap)
                safe_set = step.safe_set
                sw.lap("record")
            self.supervisor.tick_end()
            t1 = self.clock()
            self.stats.tick_ms.add(1e3 * (t1 - t0))
            self.stats.ticks += 1
            self._tick += 1
            if t1 - t_start > self.cfg.run_timeout:
                step.done, step.outcome = True, "timeout"
                step.reason = f"not done within {self.cfg.run_timeout} s"
            next_t += self.period
            if t1 > next_t:  # this tick overran its period: start the next at once
                self.stats.late_ticks += 1
                next_t = t1
            elif next_t - t1 > GC_SLACK * self.period:
                gc.collect(0 if self._tick % GC_OLD_EVERY else 1)
            if self._gripper(step):
                next_t = self.clock()
        self.actuators.brake()
        self.log.emit("phase_end", outcome=step.outcome, reason=step.reason, ticks=self._tick,
                      q=self.q)
        return step

    def _gripper(self, step: Any) -> bool:
        """Close the gripper if `step` asks (between ticks: waits for the arm); whether it did."""
        assert self.actuators is not None
        if not getattr(step, "close_gripper", False):
            return False
        self.actuators.close_gripper()
        self.log.emit("gripper", tool="closed")
        return True

    def _prime(self, controller: Controller, snap: MapSnapshot | None,
               map_of: Callable[[MapSnapshot], SplitMap]) -> Any:
        """Between ticks, robot braked and the moving-robot watchdogs paused: hand over the
        map of `snap` (None: none) and take one step from the current state, which rebuilds
        whatever the controller derives from it; its command is not sent (the next tick
        computes a fresh one from a fresh state)."""
        assert self.actuators is not None and self.supervisor is not None
        self.actuators.brake()
        armed, self.supervisor.moving = self.supervisor.moving, False
        t0, held = time.perf_counter(), self.clock()
        if snap is not None:
            obstacles, unknown = map_of(snap)
            if _takes_map(controller):
                controller.update_obstacles(obstacles, unknown)
            else:
                controller.update_obstacles(obstacles + unknown)
            self._record_obstacles(snap.obstacles)
        step = controller.step(self.read_state())
        self._gripper(step)  # a grasp step asks once: primed or not, the gripper closes
        self._record_corridor(controller)
        ms = 1e3 * (time.perf_counter() - t0)
        self.read_state()
        self.supervisor.moving = armed
        if snap is not None:
            self.stats.braked_replans += 1
            self.stats.replans += 1
            self.stats.braked_s += self.clock() - held
        self.log.emit("replan", obstacles=None if snap is None else len(snap.obstacles),
                      unknown=None if snap is None else len(snap.unknown), ms=round(ms, 2),
                      done=step.done)
        return step

    # -- state and watchdogs of the loop -------------------------------------------------------
    def read_state(self, query: bool = True) -> np.ndarray:
        """(nq,) state from the hardware: arm joints (a status query, or with `query` False the
        latest status line, which the driver polls every tick while streaming) and base
        odometry (wheel feedback, extrapolated to now at the reported velocity). Faults when
        stale or jumping."""
        now = self.clock()
        status = None if query else getattr(self.arm, "latest_status", None)
        status = status if status is not None else self.arm.status()
        if status.state is ArmState.ALARM and self.sm.state is not State.CONNECT:
            raise Fault("arm", "the Mirobot reports Alarm")
        fb = self.base.feedback()
        limit = self.cfg.state_timeout
        for name, stamp in (("arm status", status.stamp), ("base feedback", fb.stamp)):
            if now - stamp > limit:
                raise Fault("state", f"{name} is {now - stamp:.3f} s old, limit {limit} s")
        pose = self.base.odometry()
        lag = max(0.0, self.clock() - fb.stamp)
        q = np.zeros(self.robot.nq)
        q[self._base_idx] = compose(np.array((pose.x, pose.y, pose.yaw)),
                                    np.asarray(fb.velocity, float) * lag)
        q[self._arm_idx] = status.joints
        stamps = np.full(self.robot.nq, now)  # the base extrapolated to now, the arm as reported
        stamps[self._arm_idx] = status.stamp
        self._check_jump(q, stamps)
        self.q, self._q_stamps = q, stamps
        self._state_stamp = min(status.stamp, fb.stamp)
        return q

    def _velocity(self, q: np.ndarray, t: float, last: tuple[float, np.ndarray]) -> np.ndarray:
        """(nv,) q̇ from the state `last` (its time s, q) to q at t (s), the yaw's change
        wrapped to [−π, π); 0 within one clock step."""
        dt = t - last[0]
        if dt <= 0:
            return np.zeros(self.robot.nv)
        dq = q - last[1]
        yaw = self._base_idx[2]
        dq[yaw] = wrap_angle(dq[yaw])
        return dq / dt

    def _state(self) -> np.ndarray:
        """(nq,) the last state read from the hardware."""
        assert self.q is not None, "no state read yet"
        return self.q

    def _first_state(self) -> None:
        """Read the state once both devices have reported (the base streams feedback at its
        own rate, so the first frame may take one of its periods)."""
        deadline = self.clock() + self.settings.drivers.feedback_timeout
        while True:
            self._check_tripped()
            try:
                self.read_state()
                return
            except DriverTimeout:
                if self.clock() > deadline:
                    raise
            self.timebase.sleep(0.005)

    def _check_jump(self, q: np.ndarray, stamps: np.ndarray) -> None:
        """Fault unless q (nq,) moved from the last state by at most 2 v_max · the time
        between the two measurements of each coordinate (`stamps` (nq,) s: a status line read
        again is 0 s newer, a fresh one after a stale one its age newer) + `state_jump`."""
        if not np.all(np.isfinite(q)):
            raise Fault("state", f"reported state is not finite: {q}")
        if self.q is None:
            return
        elapsed = np.maximum(stamps - self._q_stamps, 0.0)
        allowed = 2.0 * self.robot.velocity_limit * elapsed + self.cfg.state_jump
        jump = np.abs(q - self.q)
        if np.any(jump > allowed):
            i = int(np.argmax(jump - allowed))
            raise Fault("state", f"{self.robot.joint_names[i]} jumped {jump[i]:.4f} in "
                                 f"{elapsed[i]:.3f} s (allowed {allowed[i]:.4f})")

    def _brake_watch(self, res: Any, since: float | None, now: float) -> float | None:
        if not res.braking:
            return None
        since = now if since is None else since
        if now - since > self.cfg.brake_timeout:
            raise Fault("filter", f"braking for {now - since:.2f} s without recovering: "
                                  f"{res.status.value}: {res.conflict}")
        return since

    def _state_age(self, now: float) -> float | None:
        """Age (s) of the older of the two reports the last state was made of."""
        return None if self.q is None else now - self._state_stamp

    def _perception_age(self, now: float) -> float | None:
        return None if self.camera is None else self.camera.age(now)

    def _camera_pose(self) -> np.ndarray | None:
        """world_T_camera (4, 4) for the next frame: FK of the last state the hardware
        reported (None before the first)."""
        q = self.q
        return None if q is None else self._fk.frame_pose("camera", q)

    def _check_tripped(self) -> None:
        """Unwind the mission if the supervisor stopped the robot; before it watches (nothing
        connected yet), on a stop signal or a failed event stream."""
        if self.supervisor is not None:
            if self.supervisor.tripped:
                raise _Tripped
        elif self._signal is not None:
            raise _SignalStop(self._signal[0])
        elif (lost := self.log.check()) is not None:
            raise output_fault(lost)

    # -- endings -------------------------------------------------------------------------------
    def _fault(self, fault: Fault) -> None:
        if self.supervisor is not None:
            self.supervisor.trip(fault)
        else:  # nothing connected: nothing can have moved
            self.log.emit("safe_stop", "ERROR", source=fault.source, reason=fault.reason,
                          latency_ms=0.0, notes=["no driver connected"])
            self.outcome, self.reason = "fault", str(fault)
            self.sm.go(State.FAULT, str(fault))

    def _driver_fault(self, err: DriverError) -> None:
        """A driver call raised: name the driver (the one whose sticky fault it is, or whose
        call it was) and trip at the time the driver recorded it."""
        owners = [(n, d) for n, d in (("arm", self.arm), ("base", self.base))
                  if d is not None and getattr(d, "fault", None) is err]
        if owners:
            name, trigger = owners[0][0], getattr(owners[0][1], "fault_time", None)
        else:
            name, trigger = ("base" if _raised_in(err, "mecanum") else "arm"), None
        fault = Fault(f"{name} driver", f"{type(err).__name__}: {err}")
        if self.supervisor is not None:
            self.supervisor.trip(fault, trigger)
        else:
            self._fault(fault)

    def _mission_failed(self, part: str, step: Any) -> None:
        """The mission ended with a named outcome short of its goal (`no_corridor`,
        `stalled`, ...): done, not a fault (nothing failed; exit `MISSION_FAILED`)."""
        assert self.actuators is not None
        self.actuators.safe_stop()
        self.outcome, self.reason = step.outcome, f"{part}: {step.reason}"
        self.exit_code = ExitCode.MISSION_FAILED
        self.sm.go(State.DONE, f"{part} outcome {step.outcome}: {step.reason}")

    def _done(self, step: Any) -> None:
        assert self.actuators is not None
        self.actuators.safe_stop()
        self.outcome, self.reason = step.outcome, step.reason
        self.exit_code = ExitCode.DONE
        self.sm.go(State.DONE, f"{step.outcome}: {step.reason}")

    def _stopped_by(self, signum: int) -> None:
        """A stop signal the main thread unwound on (before the drivers, or raised as
        KeyboardInterrupt by the caller's handler): the robot stopped if connected."""
        self._on_signal(signum, None)
        fault = signal_fault(signum)
        if self.supervisor is not None:
            self.supervisor.trip(fault, self._signal[1] if self._signal else None, signum)
        else:
            self.exit_code = 128 + signum
            self.outcome, self.reason = "stopped", f"{fault.reason} before connecting"
            self.sm.go(State.STOPPED, self.reason)

    def _shutdown(self) -> None:
        """Stop the watchdogs, the camera and the drivers; the outcome of a trip; the
        summary. A stop signal that came after the mission ended (before the summary) makes
        the exit 128 + N, unless the run faulted."""
        sup = self.supervisor
        if sup is not None:
            sup.stop()
            trip = sup.trip_record
            if trip is not None and not self.sm.state.terminal:
                if trip.signal is not None:
                    self.exit_code = 128 + trip.signal
                    self.outcome, self.reason = "stopped", trip.fault.reason
                    self.sm.go(State.STOPPED, str(trip.fault))
                else:
                    self.exit_code = ExitCode.FAULT
                    self.outcome, self.reason = "fault", str(trip.fault)
                    self.sm.go(State.FAULT, str(trip.fault))
        if self.camera is not None:
            self.camera.stop()
        for driver in (self.arm, self.base):
            if driver is not None:
                with contextlib.suppress(Exception):
                    driver.close()
        if self._signal is not None and self.exit_code != ExitCode.FAULT:
            self.exit_code = 128 + self._signal[0]
        summary = self.summary()
        self.log.emit("summary", **summary)
        if self.recorder is not None and getattr(self.recorder, "enabled", False):
            self.recorder.log_outcome(self.outcome, self.reason, summary)

    def summary(self) -> dict[str, Any]:
        """The run's end: state, outcome, reason, exit code, timing."""
        trip = self.supervisor.trip_record if self.supervisor is not None else None
        return {"state": self.sm.state.value, "outcome": self.outcome, "reason": self.reason,
                "exit_code": int(self.exit_code),
                "stop_latency_ms": None if trip is None else round(1e3 * trip.latency, 3),
                "commands": 0 if self.actuators is None else self.actuators.commands,
                **self.stats.summary()}

    # -- recording and signals -----------------------------------------------------------------
    @property
    def _recording(self) -> bool:
        return self.recorder is not None and bool(getattr(self.recorder, "enabled", False))

    def _record(self, q: np.ndarray, step: Any, res: Any, safe_set: Any,
                snap: MapSnapshot) -> None:
        """One tick: the robot at q, the filter, the summary's stage times (ms: this tick's,
        `record` the previous tick's, known once it was recorded; `perception` when a new
        frame came back), the camera when a frame came with its images, the safe set when it
        changed."""
        if not self._recording:
            return
        rec = self.recorder
        rec.set_time(self._tick, self._tick * self.period)
        rec.log_robot(self.robot, q, res.margins)
        rec.log_filter(self.robot, step.u_nominal, res, self.stats.last_ms["filter"])
        if safe_set is not None:
            rec.log_safe_set(safe_set)
        timing = {s: self.stats.last_ms[s] for s in STAGES if s in self.stats.last_ms}
        if snap.frames != self._logged_frames and "perception" in snap.timing_ms:
            timing["perception"] = snap.timing_ms["perception"]  # the newest frame's
        self._logged_frames = snap.frames
        rec.log_timing(timing)
        images = snap.images
        if images is not None and images is not self._logged_images:
            self._logged_images = images
            rec.log_camera(images.world_T_camera, images.intrinsics, images.color_bgr,
                           images.depth_m, images.mask)

    def _record_robot(self) -> None:
        """The robot at its current state, between ticks."""
        if self._recording and self.q is not None:
            self.recorder.set_time(self._tick, self._tick * self.period)
            self.recorder.log_robot(self.robot, self.q)

    def _record_obstacles(self, obstacles: Sequence[Box]) -> None:
        if self._recording:
            self.recorder.set_time(self._tick, self._tick * self.period)
            self.recorder.log_obstacles(list(obstacles))

    def _record_corridor(self, controller: Controller) -> None:
        """The planner's corridor (its regions' safe sets), after a rebuild (the look-around's
        one safe set is recorded as the current safe set)."""
        regions = getattr(getattr(controller, "corridor", None), "regions", None)
        if self._recording and regions is not None:
            self.recorder.log_corridor([r.safe_set for r in regions])

    def _record_goal(self, navigator: Controller, target: np.ndarray | None,
                     snap: MapSnapshot) -> None:
        """The navigation's goal region (base x, y) and the grasp target, if any; also the
        robot and the camera before the first tick (their first logging starts the recorder's
        threads and imports: not inside a tick)."""
        if not self._recording:
            return
        self._record_robot()
        images = snap.images
        if images is not None:
            self._logged_images = images
            self.recorder.log_camera(images.world_T_camera, images.intrinsics, images.color_bgr,
                                     images.depth_m, images.mask)
        goal = getattr(navigator, "goal", None)
        if isinstance(goal, Goal):
            self.recorder.log_goal_region(goal)
        if target is not None:
            self.recorder.log_target(target)

    @contextlib.contextmanager
    def _signals(self, enabled: bool) -> Iterator[None]:
        """`INTERRUPTS`, also those the caller ignores (a background job ignores SIGINT: a
        daemon stops on any), request a stop (`_on_signal`); SIGPIPE is ignored, so a closed
        output is an error the event log reports (a fault), never a silent death."""
        if not enabled:
            yield
            return
        with handled(INTERRUPTS, self._on_signal, keep_ignored=False), \
                handled((signal.SIGPIPE,), signal.SIG_IGN, keep_ignored=False):
            yield

    def _on_signal(self, signum: int, frame: object) -> None:
        """A stop signal: recorded (the first one; never raises, it runs between any two
        bytecodes of the main thread) and handed to the supervisor, which stops the robot
        from its own thread at once; the main thread unwinds at its next `_check_tripped`
        (at most `STOP_POLL` s in a blocking driver call, one period in the loops)."""
        if self._signal is None:
            self._signal = (signum, self.clock())
        if self.supervisor is not None:
            self.supervisor.request_stop(*self._signal)


def _close_all(drivers: tuple[Any, Any]) -> None:
    """Close connected drivers nobody will use (their connect ended after a stop)."""
    for driver in drivers:
        with contextlib.suppress(Exception):
            driver.close()


def _takes_map(controller: Any) -> TypeGuard[MapController]:
    """Whether `controller` is a `MapController`."""
    return _holds_map(controller) and all(hasattr(controller, n) for n in ("adopt", "replan"))


def _holds_map(controller: Any) -> TypeGuard[MapHolder]:
    """Whether `controller` can take a map change that its current safe set misses while
    moving (`current_set_clear`, `hold`)."""
    return all(hasattr(controller, name) for name in ("current_set_clear", "hold"))


def _map_changed(old: tuple[tuple[Box, ...], tuple[Box, ...]],
                 new: tuple[tuple[Box, ...], tuple[Box, ...]]) -> bool:
    """Whether (obstacles, unknown boxes) changed: an obstacle by more than
    `OBSTACLE_TOLERANCE` (`obstacles_changed`), an unknown box at all (their edges are voxel
    faces: any change is a voxel)."""
    return obstacles_changed(old[0], new[0]) or not (
        len(old[1]) == len(new[1]) and all(map(same_box, old[1], new[1])))


def _joined(split: tuple[tuple[Box, ...], tuple[Box, ...]]) -> tuple[Box, ...]:
    """The obstacles and the unknown boxes in one tuple."""
    return split[0] + split[1]


def _raised_in(err: BaseException, module: str) -> bool:
    """Whether `err` was raised inside a file named `module`.py."""
    frames = traceback.extract_tb(err.__traceback__)
    return bool(frames) and frames[-1].filename.endswith(f"{module}.py")


def below(obstacles: Sequence[Box], target: Box, gap: float = 0.002, *,
          measured: Sequence[Box] = ()) -> tuple[Box, ...]:
    """The obstacles with any that reaches over the target's bottom face (the support it
    stands on, grown by the map's inflation) cut `gap` (m) below that face; upright boxes.
    The support is taken as `measured` (the map's fused estimate before inflation, matched by
    centre) when given: the grasp reaches around the target, closer to its support than the
    inflation; every other obstacle keeps its inflation."""
    bottom = float(target.center[2] - target.half_sizes[2]) - gap
    out = []
    for b in obstacles:
        lo, hi = float(b.center[2] - b.half_sizes[2]), float(b.center[2] + b.half_sizes[2])
        over = hi > bottom and bool(b.contains(np.r_[target.center[:2], bottom][None])[0])
        if not over:
            out.append(b)
            continue
        b = _measured(b, measured)
        lo = float(b.center[2] - b.half_sizes[2])
        top = min(bottom, float(b.center[2] + b.half_sizes[2]))
        if top > lo:
            out.append(Box(np.r_[b.center[:2], (lo + top) / 2], np.r_[b.half_sizes[:2],
                           (top - lo) / 2], b.rotation, b.uncertainty))
    return tuple(out)


def open_above(unknown: Sequence[Box], target: Box, gap: float = 0.002) -> tuple[Box, ...]:
    """The axis-aligned unknown boxes with those whose footprint meets the target's (its
    corners' x, y range) cut `gap` (m) below the target's bottom: the voxel columns the
    target stands in count as known from its bottom up (the camera sees the target's faces,
    not its inside, and the gripper closes around it)."""
    C = target.corners()
    lo, hi = C[:, :2].min(axis=0), C[:, :2].max(axis=0)
    bottom = float(C[:, 2].min()) - gap
    out = []
    for b in unknown:
        b_lo, b_hi = b.center - b.half_sizes, b.center + b.half_sizes
        if not (np.all(b_lo[:2] < hi) and np.all(b_hi[:2] > lo) and b_hi[2] > bottom):
            out.append(b)
        elif b_lo[2] < bottom:
            top = np.r_[b_hi[:2], bottom]
            out.append(Box((b_lo + top) / 2, (top - b_lo) / 2))
    return tuple(out)


def _measured(inflated: Box, measured: Sequence[Box]) -> Box:
    """The measured box `inflated` was grown from (same centre and rotation), else itself."""
    for m in measured:
        if (np.allclose(m.center, inflated.center, atol=1e-9)
                and np.allclose(m.rotation, inflated.rotation, atol=1e-9)
                and np.all(m.half_sizes <= inflated.half_sizes + 1e-9)):
            return m
    return inflated


def obstacles_changed(old: Sequence[Box], new: Sequence[Box],
                      tol: float = OBSTACLE_TOLERANCE) -> bool:
    """Whether the map differs by more than `tol` (m): a box added or removed, or one whose
    centre or half sizes moved further than `tol` from every old box's."""
    if len(old) != len(new):
        return True
    if not new:
        return False
    a = np.array([np.r_[b.center, b.half_sizes] for b in old])
    b = np.array([np.r_[b.center, b.half_sizes] for b in new])
    d = np.abs(b[:, None, :] - a[None, :, :]).max(axis=2)  # (new, old)
    return bool(np.any(d.min(axis=1) > tol) or np.any(d.min(axis=0) > tol))
