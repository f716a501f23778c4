"""Loop timing of the onboard daemon on simulated hardware (the `run --sim` path).

The real daemon drives both firmware simulators over ptys through pyserial, with perception in
its worker process rendering and detecting the synthetic camera, while a patrol controller keeps
the base circling and J1 sweeping (every tick filtered and sent). Reports the tick start jitter
(actual − scheduled start), tick time, wall and CPU time per stage, the perception frame time,
and a TX2 estimate: 4× this machine's single-thread CPU time for the loop, and for perception
the worker's onboard work only (detection and free-space carving, from the worker's own stage
timings): the synthetic render, which only the simulation does, is left out. The settings are
the shipped defaults (`load_settings(None)`) unless an option says otherwise (--overrun,
--realtime, --camera, --loose; the run timeout is raised to the run length + 30 s only where the
shipped one is shorter). Then `--stops` short runs are
each stopped by a stop request at a random moment of the patrol: the stop latency is measured
on the simulators' own clocks (the later of the zero base frame and the arm feed hold after the
request). The strict bounds — jitter p99 ≤ `JITTER_P99_MS`, every stop within one period —
print MISSED and exit 1 when not met (the tests allow scheduling slack; this does not).

    python tools/bench_daemon.py                 # 20 s, 10 stops
    python tools/bench_daemon.py --minutes 5 --stops 30 --json out.json
"""

from __future__ import annotations

import argparse
import inspect
import io
import json
import math
import random
import resource
import signal
import sys
import threading
import time
from dataclasses import replace
from typing import Any

import numpy as np

from mobile_arm.geometry.box import Box
from mobile_arm.model.robot import MobileArm
from mobile_arm.runtime.camera import CameraThread
from mobile_arm.runtime.config import load_settings
from mobile_arm.runtime.daemon import Daemon, Mission, Step
from mobile_arm.runtime.launch import connect
from mobile_arm.runtime.states import EventLog, State
from mobile_arm.safety.safe_sets import Polytope
from mobile_arm.sim.config import SimConfig
from mobile_arm.sim.world import SimWorld
from mobile_arm.stats import Quantiles
from perception.frame import Intrinsics

TX2_SLOWDOWN = 4.0  # a TX2 core against one of this machine's (3–5× measured)
ONBOARD_STAGES = ("total", "free_space")  # perception worker stages a real camera also runs
JITTER_P99_MS = 2.0  # strict bound on the tick start jitter at 50 Hz
OBSTACLES = (Box.from_yaw(np.array([1.4, 0.3, 0.15]), np.array([0.12, 0.2, 0.15]), 0.3),
             Box.from_yaw(np.array([1.2, -0.6, 0.2]), np.array([0.1, 0.1, 0.2]), 0.0))
ROOM = Polytope.from_box(np.array([-1.0, -1.0, -0.01]), np.array([1.0, 1.0, 1.2]))


class Patrol:
    """Base on a circle of `radius` m at `rate` rad/s, J1 sweeping ±0.3 rad, for `duration` s."""

    def __init__(self, robot: MobileArm, duration: float, dt: float, radius: float = 0.25,
                 rate: float = 0.8) -> None:
        self.robot, self.duration, self.dt, self.radius, self.rate = (
            robot, duration, dt, radius, rate)
        self.j1 = robot.index("J1")
        self.t = 0.0

    def update_obstacles(self, boxes: Any) -> None:
        """The patrol ignores the map (its safe set keeps it clear of the obstacles)."""

    def step(self, q: np.ndarray) -> Step:
        self.t += self.dt
        u = np.zeros(self.robot.nv)
        if self.t > self.duration:
            return Step(u, ROOM, True, "reached", f"patrolled {self.duration:.0f} s")
        w, r, t = self.rate, self.radius, self.t
        goal = r * np.array([math.cos(w * t) - 1.0, math.sin(w * t)])
        u[:2] = 2.0 * (goal - q[:2]) + r * w * np.array([-math.sin(w * t), math.cos(w * t)])
        u[self.j1] = 2.0 * (0.3 * math.sin(0.5 * t) - q[self.j1]) + 0.15 * math.cos(0.5 * t)
        return Step(u, ROOM)


def stats(xs: list[float]) -> dict[str, float]:
    a = np.asarray([x for x in xs if math.isfinite(x)])
    if not len(a):
        return {"median": math.nan, "p99": math.nan, "max": math.nan, "mean": math.nan}
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max()), "mean": float(a.mean())}


def series(q: Quantiles) -> dict[str, float]:
    """`stats` of one of the daemon's streamed series (`RunStats`: median and p99 within
    `mobile_arm.stats.RESOLUTION` after its first values, max and mean exact)."""
    if not q.count:
        return stats([])
    med, p99 = q.quantile(0.5), q.quantile(0.99)
    assert med is not None and p99 is not None and q.max is not None and q.mean is not None
    return {"median": med, "p99": p99, "max": q.max, "mean": q.mean}


def bench_settings(seconds: float, overrun: float | None, priority: int | None,
                   loose: bool) -> Any:
    """The shipped settings, changed only where an option asks (None: as shipped)."""
    settings = load_settings(None)
    daemon_cfg = settings.daemon
    changes: dict[str, Any] = {"run_timeout": max(daemon_cfg.run_timeout, seconds + 30.0)}
    if overrun is not None:
        changes["overrun"] = overrun
    if priority is not None:
        changes["realtime_priority"] = priority
    daemon_cfg = replace(daemon_cfg, **changes)
    drivers_cfg = settings.drivers
    if loose:  # measure through stalls of the machine instead of stopping at the first
        daemon_cfg = replace(daemon_cfg, state_timeout=1.0, perception_timeout=2.0)
        drivers_cfg = replace(drivers_cfg, ack_timeout=1.0, feedback_timeout=1.0)
    return replace(settings, daemon=daemon_cfg, drivers=drivers_cfg)


def patrol_daemon(robot: MobileArm, settings: Any, world: SimWorld, seconds: float,
                  width: int, height: int) -> Daemon:
    """The real daemon on `world`, patrolling for `seconds`."""
    dt = settings.core.filter.dt
    camera = world.camera(settings.perception, Intrinsics.d435(width, height))
    patrol = Patrol(robot, seconds, dt)
    mission = Mission(np.zeros(3), lambda obstacles, target: patrol)
    daemon = Daemon(settings, robot, mission,
                    lambda: connect(robot, settings, world.arm_port, world.base_port),
                    camera.spec, truth=camera.true_pose, log=EventLog(io.StringIO()))
    world.start_truth(dt)
    return daemon


def stop_latency(robot: MobileArm, settings: Any, width: int, height: int,
                 rng: random.Random) -> float | None:
    """One patrol stopped by a stop request 0.2–0.6 s into the navigation: seconds from the
    request to the later of the zero base frame and the arm feed hold (simulators' clocks);
    inf when either never came, None when the run ended (a fault) before the request."""
    with SimWorld(robot, robot.neutral(), OBSTACLES, drivers=settings.drivers) as world:
        daemon = patrol_daemon(robot, settings, world, 30.0, width, height)
        asked: list[float] = []

        def request() -> None:
            deadline = time.monotonic() + 30.0
            while daemon.sm.state is not State.NAVIGATE and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(rng.uniform(0.2, 0.6))
            if daemon.supervisor is not None:
                asked.append(time.monotonic())
                daemon.supervisor.request_stop(signal.SIGTERM)

        thread = threading.Thread(target=request, daemon=True)
        thread.start()
        daemon.run(handle_signals=False)
        thread.join(timeout=1.0)
        if not asked or daemon.supervisor is None or daemon.supervisor.trip_record is None:
            return None
        if daemon.supervisor.trip_record.signal is None:  # a fault stopped it first
            return None
        t = asked[0]
        base = [x for x, v in list(world.base.command_log) if x >= t and not np.any(v)]
        arm = [x for x in world.arm.event_times("rt", "!") if x >= t]
        return max(base[0], arm[0]) - t if base and arm else math.inf


def recorded_timings(into: list[dict[str, float]]) -> Any:
    """A CameraThread._publish that also appends each frame's worker stage timings (ms) to
    `into`; the caller puts it in place and restores the original."""
    original = CameraThread._publish
    signature = inspect.signature(original)

    def publish(self: CameraThread, *args: Any, **kwargs: Any) -> None:
        into.append(dict(signature.bind(self, *args, **kwargs).arguments["timing"]))
        original(self, *args, **kwargs)

    return publish


def run(seconds: float, overrun: float | None, camera: tuple[int, int] | None,
        priority: int | None, loose: bool = False, stops: int = 0) -> dict[str, Any]:
    settings = bench_settings(seconds, overrun, priority, loose)
    sim = settings.core.section("sim", SimConfig)
    width, height = camera or (sim.camera_width, sim.camera_height)
    robot = MobileArm.load(config=settings.core)
    dt = settings.core.filter.dt
    timings: list[dict[str, float]] = []
    original_publish = CameraThread._publish
    CameraThread._publish = recorded_timings(timings)  # type: ignore[method-assign]
    try:
        with SimWorld(robot, robot.neutral(), OBSTACLES, drivers=settings.drivers) as world:
            daemon = patrol_daemon(robot, settings, world, seconds, width, height)
            cpu0 = resource.getrusage(resource.RUSAGE_SELF)
            t0 = time.monotonic()
            code = daemon.run()
            wall = time.monotonic() - t0
            cpu1 = resource.getrusage(resource.RUSAGE_SELF)
            safety = world.safety_report()
    finally:
        CameraThread._publish = original_publish  # type: ignore[method-assign]
    st = daemon.stats
    cpu_tick = sum(v.mean for v in st.cpu_ms.values() if v.mean is not None)
    frames = daemon.camera.frame_ms if daemon.camera is not None else []
    out = {
        "seconds": seconds, "realtime_priority": settings.daemon.realtime_priority,
        "overrun": settings.daemon.overrun, "loose_watchdogs": loose,
        "exit_code": code,
        "outcome": daemon.outcome, "reason": daemon.reason, "ticks": st.ticks,
        "late_ticks": st.late_ticks,
        "period_ms": 1e3 * dt, "jitter_ms": series(st.jitter_ms), "tick_ms": series(st.tick_ms),
        "wall_ms": {k: series(v) for k, v in st.wall_ms.items()},
        "cpu_ms": {k: series(v) for k, v in st.cpu_ms.items()},
        "loop_cpu_ms_per_tick": cpu_tick,
        "perception_ms_per_frame": stats(frames), "frames": len(frames),
        "onboard_perception_ms_per_frame": stats(
            [sum(t.get(k, 0.0) for k in ONBOARD_STAGES) for t in timings if "total" in t]),
        "camera": [width, height],
        "process_cpu_s": (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime),
        "wall_s": wall, "safety": safety,
    }
    rng = random.Random(0)
    measured = [stop_latency(robot, settings, width, height, rng) for _ in range(stops)]
    latencies = [1e3 * x for x in measured if x is not None]
    out["stop_latency_ms"] = stats(latencies) if latencies else None
    out["stops"] = len(latencies)
    out["stops_ended_by_a_fault_first"] = stops - len(latencies)
    out["missed"] = missed(out, latencies)
    onboard = out["onboard_perception_ms_per_frame"]["median"]
    out["tx2_estimate"] = {
        "slowdown": TX2_SLOWDOWN,
        "loop_cpu_ms_per_tick": cpu_tick * TX2_SLOWDOWN,
        "loop_budget_fraction": cpu_tick * TX2_SLOWDOWN / (1e3 * dt),
        "perception_ms_per_frame": onboard * TX2_SLOWDOWN,  # the synthetic render left out
        "perception_max_hz": 1e3 / (onboard * TX2_SLOWDOWN),
    }
    return out


def missed(r: dict[str, Any], latencies: list[float]) -> list[str]:
    """The strict bounds this run did not meet."""
    out = []
    if not r["jitter_ms"]["p99"] <= JITTER_P99_MS:
        out.append(f"tick start jitter p99 {r['jitter_ms']['p99']:.3f} ms > {JITTER_P99_MS} ms")
    late = [x for x in latencies if not x <= r["period_ms"]]
    if late:
        out.append(f"{len(late)} of {len(latencies)} stops later than one period "
                   f"({r['period_ms']:.0f} ms): max {max(late):.1f} ms")
    return out


def report(r: dict[str, Any]) -> str:
    def ms(s: dict[str, float]) -> str:
        return f"median {s['median']:7.3f}  p99 {s['p99']:7.3f}  max {s['max']:7.3f} ms"

    tx = r["tx2_estimate"]
    lines = [f"daemon on simulated hardware: {r['seconds']:.0f} s, {r['ticks']} ticks at "
             f"{r['period_ms']:.0f} ms, {r['late_ticks']} late; exit {r['exit_code']} "
             f"({r['outcome']}: {r['reason']}); loop SCHED_FIFO {r['realtime_priority']} "
             f"(0: off), overrun fault after {r['overrun']:g} periods",
             f"  tick start jitter  {ms(r['jitter_ms'])}",
             f"  tick time          {ms(r['tick_ms'])}"]
    for k in r["wall_ms"]:
        lines.append(f"  {k:<10} wall {ms(r['wall_ms'][k])} | cpu {ms(r['cpu_ms'][k])}")
    lines += [f"  loop CPU per tick  {r['loop_cpu_ms_per_tick']:.3f} ms (mean, all stages)",
              f"  perception         {ms(r['perception_ms_per_frame'])} per frame "
              f"({r['frames']} frames at {r['camera'][0]}x{r['camera'][1]}, worker process, "
              "synthetic render included)",
              f"  of which onboard   {ms(r['onboard_perception_ms_per_frame'])} per frame "
              "(detection + free-space carving, the worker's stage timings)",
              f"  process CPU        {r['process_cpu_s']:.1f} s over {r['wall_s']:.1f} s wall "
              "(daemon, drivers and both simulators in this process)",
              f"  true trajectory    {r['safety']['collisions']} collisions, min clearance "
              f"{r['safety']['min_clearance_m']:.3f} m ({r['safety']['samples']} samples)",
              f"  TX2 ({tx['slowdown']:g}x this machine's single-thread CPU): loop "
              f"{tx['loop_cpu_ms_per_tick']:.2f} ms/tick = "
              f"{100 * tx['loop_budget_fraction']:.0f}% of the period; perception (onboard "
              f"work, no render) {tx['perception_ms_per_frame']:.1f} ms/frame (≤ "
              f"{tx['perception_max_hz']:.1f} Hz on one core)"]
    if r["stop_latency_ms"] is not None:
        lines.append(f"  stop latency       {ms(r['stop_latency_ms'])} ({r['stops']} stop "
                     f"requests, simulators' clocks; {r['stops_ended_by_a_fault_first']} runs "
                     "ended by a fault before the request)")
    lines += [f"  MISSED: {m}" for m in r["missed"]] or ["  strict bounds met"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=float, default=20.0 / 60.0, help="run length (min)")
    p.add_argument("--overrun", type=float,
                   help="loop overrun fault after this many periods (default: as shipped)")
    p.add_argument("--camera", help="synthetic camera WxH (default: as shipped)")
    p.add_argument("--realtime", type=int,
                   help="SCHED_FIFO priority of the loop and watchdog threads, 0: off "
                   "(default: as shipped)")
    p.add_argument("--loose", action="store_true",
                   help="stale state after 1 s, stale map after 2 s, drivers' acknowledgement "
                   "and feedback timeouts 1 s (defaults 0.25, 0.5, 0.25, 0.3 s): keep "
                   "measuring through stalls of a shared machine")
    p.add_argument("--stops", type=int, default=10,
                   help="short runs each stopped by a stop request (stop latency)")
    p.add_argument("--json", help="also write the numbers to this file")
    args = p.parse_args(argv)
    camera = None
    if args.camera is not None:
        try:
            w, h = (int(v) for v in args.camera.lower().split("x"))
        except ValueError:
            p.error(f"--camera must be WxH in pixels, e.g. 320x240, got {args.camera!r}")
        camera = (w, h)
    r = run(60.0 * args.minutes, args.overrun, camera, args.realtime, args.loose, args.stops)
    print(report(r))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(r, f, indent=2)
    return 0 if r["exit_code"] == 0 and not r["missed"] else 1


if __name__ == "__main__":
    sys.exit(main())
