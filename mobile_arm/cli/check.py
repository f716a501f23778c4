"""`mobile-arm check`: load the model, run the safety filter, print kinematics and timing."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from mobile_arm.cli.common import count
from mobile_arm.exit_codes import ExitCode
from mobile_arm.text import plural

PROGRESS_PERIOD = 1.0  # s (wall time) between progress lines on stderr


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "check",
        help="load the robot model, run the safety filter, print kinematics and timing",
        description="Loads the model from the DH table and the config, prints the edge points "
        "at the neutral configuration, then runs the CBF safety filter closed-loop for --steps "
        "ticks in a box-shaped safe set with a nominal command that pushes into its walls, "
        "and prints the step time. Exits 4 (a fault) if any edge point left the set or the "
        "filter braked (could not move the robot) on any tick; the braking ticks and their "
        "first conflict are printed. --record writes the run (edge points, links, safe set, "
        "commands, margins, timing) as a Rerun .rrd file.",
    )
    p.add_argument("--steps", type=count(1), default=2000, help="filter ticks to run")
    from mobile_arm.recording.live import add_arguments

    add_arguments(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from mobile_arm.cli.common import recording
    from mobile_arm.model.robot import MobileArm
    from mobile_arm.safety.cbf import SafetyFilter
    from mobile_arm.safety.safe_sets import Polytope

    robot = MobileArm.load(config=args.config_file.core)
    f = SafetyFilter(robot, config=args.config_file.core)
    q = robot.neutral()
    print(f"model: nq = {robot.nq}, joints {', '.join(robot.joint_names)}")
    print("edge points at the neutral configuration (m):")
    width = max(map(len, robot.edge_names))
    points = np.round(robot.edge_points(q), 4) + 0.0  # no "-0.0000"
    for name, p, r in zip(robot.edge_names, points, robot.edge_radii, strict=True):
        print(f"  {name:<{width}} {p[0]:+.4f} {p[1]:+.4f} {p[2]:+.4f}   radius {r:.3f}")
    camera = robot.frame_pose("camera", q)[:3, 3]
    print(f"camera at ({', '.join(f'{c:+.4f}' for c in camera)}) m")

    box = Polytope.from_box([-0.5, -0.5, -0.02], [0.9, 0.5, 0.6])
    with recording(args, "mobile_arm_check") as rec:
        return _closed_loop(args, robot, f, box, rec)


def _closed_loop(args: argparse.Namespace, robot: Any, f: Any, box: Any, rec: Any) -> int:
    """`check`'s closed loop from the neutral configuration: filter steps, the verdict, the
    outcome in the recording; the exit code."""
    import numpy as np

    q = robot.neutral()
    rec.set_time(0, 0.0)
    rec.log_safe_set(box)
    t = np.arange(args.steps) * f.dt
    phase = np.linspace(0.0, np.pi, robot.nv)
    times, worst, statuses = [], np.inf, {}
    brakes: list[tuple[int, str]] = []  # (tick, conflict) of every braking tick
    shown = time.monotonic()
    for k in range(args.steps):
        if time.monotonic() - shown >= PROGRESS_PERIOD:
            shown = time.monotonic()
            print(f"check: tick {k} of {args.steps}", file=sys.stderr, flush=True)
        u_p = 1.5 * robot.velocity_limit * np.sin(0.7 * t[k] + phase)
        t0 = time.perf_counter_ns()
        res = f.filter(q, u_p, box)
        times.append(time.perf_counter_ns() - t0)
        statuses[res.status.name] = statuses.get(res.status.name, 0) + 1
        if res.braking:
            brakes.append((k, res.conflict or res.status.value))
        rec.set_time(k, float(t[k]))  # also when off: an interruption says this tick
        if rec.enabled:
            rec.log_robot(robot, q, res.margins)
            rec.log_filter(robot, u_p, res, times[-1] / 1e6)
        q = q + res.u * f.dt
        margins = box.barrier_values(robot.edge_points(q), robot.edge_radii)
        worst = float(np.min([worst, np.min(margins)]))  # NaN propagates: a fault, never "ok"
    us = np.array(times[len(times) // 10 :]) / 1e3
    print(f"filter: {plural(args.steps, 'tick')}, "
          + ", ".join(f"{n} {c}" for n, c in statuses.items()))
    print(f"filter step: median {np.median(us):.1f} µs, p99 {np.percentile(us, 99):.1f} µs")
    print(f"smallest edge-point margin over the run: {worst * 1000:.3f} mm")
    code = _verdict(worst, brakes, args.steps)
    reason = (plural(len(brakes), "braking tick") if brakes else "no braking tick") + (
        f", smallest margin after a step {worst * 1000:.3f} mm")
    rec.log_outcome("ok" if code == 0 else "fail", reason,
                    {"ticks": args.steps, "braking_ticks": len(brakes), "min_margin_m": worst})
    return code


def _verdict(worst: float, brakes: list[tuple[int, str]], steps: int) -> int:
    """Print the braking ticks and ok / FAIL lines; the exit code."""
    failed = False
    if brakes:
        tick, conflict = brakes[0]
        print(f"FAIL: the filter braked (u = 0, the robot did not move) on {len(brakes)} of "
              f"{plural(steps, 'tick')}; first at tick {tick}: {conflict}")
        failed = True
    if not worst >= 0:  # negative or NaN
        print("FAIL: an edge point left the safe set" if worst < 0
              else "FAIL: an edge-point margin is not a number (NaN)")
        failed = True
    if failed:
        return ExitCode.FAULT
    print("ok")
    return 0
