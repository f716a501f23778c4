"""Kinematic simulation of a reach-avoid run: q ← q + u dt with u from the SafetyFilter applied to
the planner's nominal command, one `ReachAvoidPlanner.step` per tick.

Safety is checked independently of the filter, every tick, on the simulated q: the exact coal
distance from every link capsule and every box of the robot (base, camera, gripper) to every
obstacle (`min_clearance_m`; `collisions` counts ticks below 0, and the first one ends the run).
Every run ends in one outcome with its reason: reached, no_corridor, stalled, infeasible
(a bad start, or the filter braking for longer than the planner can recover), collision, timeout.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mobile_arm.config import Config
from mobile_arm.model.dh import ARM_JOINTS, joint_ranges
from mobile_arm.model.robot import MobileArm
from mobile_arm.planning.planner import Goal, PlanStep, ReachAvoidPlanner
from mobile_arm.planning.scene import Scene
from mobile_arm.safety.cbf import SafetyFilter
from mobile_arm.stats import median_p99
from mobile_arm.text import plural

OUTCOMES = ("reached", "no_corridor", "stalled", "infeasible", "collision", "timeout")
MAX_TIME = 120.0  # s of simulated time before "timeout" unless max_ticks says otherwise
BRAKE_TIME = 6.0  # s of consecutive filter brakes that end the run as "infeasible"


@dataclass
class SimResult:
    """A finished run. `trajectory` (T, nq) holds the full model's q per tick (locked joints at
    their locked values), `margins` (T, k) each edge point's distance to its safe set's boundary
    (m), `clearance` (T,) the coal clearance; `timing_ms` {stage: {median, p99}}."""

    outcome: str
    reason: str
    scene: Scene
    ticks: int = 0
    time_s: float = 0.0
    regions: int = 0
    replans: int = 0
    min_clearance_m: float = float("inf")
    collisions: int = 0
    timing_ms: dict[str, dict[str, float]] = field(default_factory=dict)
    trajectory: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    margins: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    clearance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    edge_names: tuple[str, ...] = ()
    joint_names: tuple[str, ...] = ()
    samples_ms: dict[str, np.ndarray] = field(default_factory=dict)  # per tick (per region: iris)

    @property
    def q_final(self) -> np.ndarray:
        return self.trajectory[-1] if len(self.trajectory) else self.scene.start_q.copy()

    def to_json(self) -> dict[str, Any]:
        """The DESIGN keys: outcome, reason, ticks, time_s, regions, min_clearance_m, collisions,
        timing_ms, scene (plus replans and q_final)."""
        clear = self.min_clearance_m
        return {
            "outcome": self.outcome,
            "reason": self.reason,
            "ticks": self.ticks,
            "time_s": round(self.time_s, 6),
            "regions": self.regions,
            "replans": self.replans,
            "min_clearance_m": None if not np.isfinite(clear) else float(clear),
            "collisions": self.collisions,
            "timing_ms": self.timing_ms,
            "q_final": [float(x) for x in self.q_final],
            "scene": self.scene.to_dict(),
        }


def start_problem(scene: Scene, robot: MobileArm, q: np.ndarray) -> str:
    """Why the start cannot be used ("" if it can): outside the joint limits, an edge point
    outside the workspace bounds, or a body in collision."""
    lo, hi = robot.lower, robot.upper
    bad = np.flatnonzero((q < lo - 1e-9) | (q > hi + 1e-9))
    if len(bad):
        i = int(bad[0])
        return (f"start joint {robot.joint_names[i]} = {q[i]:.4g} is outside its limits "
                f"[{lo[i]:.4g}, {hi[i]:.4g}]")
    if scene.kind == "mobile_arm":  # the locked joints too: the arm holds them there
        names = scene.full_names()
        for joint, (j_lo, j_hi) in zip(ARM_JOINTS, joint_ranges(robot.config.limits),
                                       strict=True):
            value = float(scene.start_q[names.index(f"joint{joint[1:]}")])
            if not j_lo - 1e-9 <= value <= j_hi + 1e-9:
                return (f"start joint {joint} = {math.degrees(value):.4g}° is outside its "
                        f"limits [{math.degrees(j_lo):.4g}, {math.degrees(j_hi):.4g}]° "
                        "(the DH table ∩ the firmware's soft limits)")
    n = scene.dim
    P = robot.positions(q)[:, :n]
    r = robot.edge_radii[:, None]
    lower = scene.lower.copy()
    if n == 3:
        lower[2] = min(lower[2], 0.0)  # the floor carries the base
    out = np.flatnonzero(np.any((P - r < lower) | (P + r > scene.upper), axis=1))
    if len(out):
        k = int(out[0])
        return (f"start is outside the workspace: edge point {robot.edge_names[k]} at "
                f"{np.round(P[k], 3).tolist()} (radius {r[k, 0]:g} m) is not within "
                f"{scene.lower.tolist()}..{scene.upper.tolist()}")
    if scene.obstacles:
        D = robot.distances(q, scene.obstacles)
        i, j = np.unravel_index(int(np.argmin(D)), D.shape)
        if D[i, j] <= 0:
            return (f"start is in collision: {robot.body_names()[i]} meets obstacle {j} "
                    f"(distance {D[i, j]:.4f} m)")
    return ""


def simulate(
    scene: Scene,
    *,
    config: Config | None = None,
    recorder: Any = None,
    goal: Goal | None = None,
    max_ticks: int | None = None,
    progress: Callable[[int, np.ndarray, PlanStep], None] | None = None,
) -> SimResult:
    """Run `scene` to its outcome. `goal` overrides the scene's goal region; `progress(tick,
    q_full, plan)` is called every tick; `recorder` (mobile_arm.recording.Recorder) records."""
    config = config or Config()
    if max_ticks is not None and not (isinstance(max_ticks, int) and max_ticks >= 1):
        raise ValueError(f"max_ticks must be an integer ≥ 1, got {max_ticks!r}")
    if goal is None:
        if scene.goal_region is None:
            raise ValueError("the scene has no [goal] region: pass a goal (e.g. from the goal "
                             "region of its target) or run it as a grasp task")
        goal = Goal.from_box(*scene.goal_region)
    robot = scene.robot(config)
    idx = scene.model_indices(robot)
    q = scene.start_q[idx].copy()
    result = SimResult("infeasible", "", scene, edge_names=robot.edge_names,
                       joint_names=scene.full_names())
    start = robot.clearance(q, scene.obstacles) if scene.obstacles else float("inf")
    problem = start_problem(scene, robot, q)
    if problem:
        result.reason = problem
        result.trajectory = scene.start_q[None].copy()
        result.min_clearance_m, result.collisions = start, int(start < 0)
        return result
    safety = SafetyFilter(robot, config=config)
    planner = ReachAvoidPlanner(robot, goal, scene.lower, scene.upper, config)
    planner.update_obstacles(scene.obstacles)
    dt = safety.dt
    limit = int(MAX_TIME / dt) if max_ticks is None else int(max_ticks)
    run = _Run(scene, robot, idx, recorder, start)
    run.start(goal)
    brakes = 0
    outcome, reason = "timeout", f"not in the goal region after {limit} ticks ({limit * dt:g} s)"
    for tick in range(limit):
        t0 = time.perf_counter()
        plan = planner.step(q)
        t1 = time.perf_counter()
        run.corridor(tick, tick * dt, planner)
        if plan.done:
            outcome, reason = str(plan.outcome), plan.reason
            break
        res = safety.filter(q, plan.u_nominal, plan.safe_set)
        t2 = time.perf_counter()
        brakes = brakes + 1 if res.braking else 0
        if brakes * dt > BRAKE_TIME:
            outcome = "infeasible"
            reason = f"the filter braked for {BRAKE_TIME:g} s: {res.conflict}"
            break
        run.record(q, plan, res, t2 - t1)
        q = q + res.u * dt
        c = robot.clearance(q, scene.obstacles)
        t3 = time.perf_counter()
        run.tick(q, res, c, {"planner": t1 - t0, "filter": t2 - t1, "check": t3 - t2})
        if progress is not None:
            progress(tick + 1, run.full(q), plan)
        if c < 0:
            outcome = "collision"
            reason = f"clearance {c:.4f} m at tick {tick + 1} (coal, every body to every box)"
            break
    return run.finish(result, outcome, reason, planner, dt)


class _Run:
    """What a run keeps per tick (trajectory, margins, clearance, timings) and records."""

    def __init__(self, scene: Scene, robot: MobileArm, idx: np.ndarray, recorder: Any,
                 start_clearance: float) -> None:
        self.scene, self.robot, self.idx = scene, robot, idx
        self.start_clearance = start_clearance  # m, the start pose's (part of the run)
        self.recorder = recorder if recorder is not None and recorder.enabled else None
        self.q_full = scene.start_q.copy()
        self.trajectory = [self.q_full.copy()]
        self.margins: list[np.ndarray] = []
        self.clearance: list[float] = []
        self.times: dict[str, list[float]] = {"planner": [], "filter": [], "check": []}
        self.collisions = 0
        self._corridor: object = None
        self._region = -1
        self._iris = 0  # IRIS regions whose time is recorded

    def full(self, q: np.ndarray) -> np.ndarray:
        self.q_full[self.idx] = q
        return self.q_full.copy()

    def start(self, goal: Goal) -> None:
        if self.recorder is None:
            return
        rec = self.recorder
        rec.set_time(0, 0.0)
        rec.log_obstacles(list(self.scene.obstacles))
        rec.log_goal_region(goal)
        if self.scene.goal_target is not None:
            rec.log_target(self.scene.goal_target)

    def corridor(self, tick: int, t: float, planner: ReachAvoidPlanner) -> None:
        """Start tick `tick` (time t, s) of the recording; record the corridor when it is
        rebuilt (and the time of each IRIS region built) and the current set when it
        switches."""
        if self.recorder is None:
            return
        self.recorder.set_time(tick, t)
        self.recorder.log_samples("iris", planner.iris_ms[self._iris:])
        self._iris = len(planner.iris_ms)
        if planner.corridor is None:
            return
        regions = planner.corridor.regions
        if planner.corridor is not self._corridor:
            self._corridor, self._region = planner.corridor, -1
            self.recorder.log_corridor([r.safe_set for r in regions])
            self.recorder.log_text(f"corridor of {plural(len(regions), 'region')} "
                                   f"{planner.corridor.reason}".strip())
        if regions and planner.index != self._region:
            self._region = planner.index
            self.recorder.log_safe_set(regions[planner.index].safe_set)

    def record(self, q: np.ndarray, plan: PlanStep, res: Any, filter_s: float) -> None:
        """Record the tick's pose q (where it starts) with that pose's margins, and the
        command the filter chose there in `filter_s` s (colours match the pose)."""
        if self.recorder is not None:
            self.recorder.log_robot(self.robot, q, res.margins)
            self.recorder.log_filter(self.robot, plan.u_nominal, res, 1e3 * filter_s)

    def tick(self, q: np.ndarray, res: Any, c: float, seconds: dict[str, float]) -> None:
        """Keep the tick's outcome: the pose q after the step, its clearance c (m), timings."""
        self.trajectory.append(self.full(q))
        self.margins.append(res.margins)
        self.clearance.append(c)
        self.collisions += int(c < 0)
        ms = {k: 1e3 * v for k, v in seconds.items()}
        for k, v in ms.items():
            self.times[k].append(v)
        if self.recorder is not None:
            self.recorder.log_timing(ms)

    def finish(self, result: SimResult, outcome: str, reason: str, planner: ReachAvoidPlanner,
               dt: float) -> SimResult:
        result.outcome, result.reason = outcome, reason
        result.ticks = len(self.clearance)
        result.time_s = result.ticks * dt
        result.regions = len(planner.corridor.regions) if planner.corridor else 0
        result.replans = planner.replans
        result.collisions = self.collisions
        result.min_clearance_m = min([self.start_clearance, *self.clearance])
        result.trajectory = np.array(self.trajectory)
        result.margins = np.array(self.margins).reshape(-1, len(self.robot.edge_names))
        result.clearance = np.array(self.clearance)
        stages = {**self.times, "iris": planner.iris_ms}
        result.samples_ms = {k: np.array(v) for k, v in stages.items()}
        result.timing_ms = {k: median_p99(v) for k, v in stages.items() if v}
        if self.recorder is not None:
            self.recorder.set_time(result.ticks, result.time_s)
            self.recorder.log_robot(self.robot, result.trajectory[-1][self.idx])
            self.recorder.log_outcome(outcome, reason, result.to_json())
        return result


__all__ = ["OUTCOMES", "SimResult", "simulate", "start_problem"]
