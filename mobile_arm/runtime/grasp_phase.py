"""The grasp on the hardware, one tick at a time: dock (the base straight to the pose the goal
region chose, arm held; when no convex safe set holds the robot there and where it is, such as
a dock beside the support turned from the robot's heading, in two legs: to `DOCK_BACKOFF` behind
the dock pose along its heading, then straight in), pre-grasp above the target, the final
approach (base held), the gripper closed. Every command is the SafetyFilter's.

Postures come from grasp IK (`mobile_arm.planning.grasp.GraspIK`), safe sets from
`grasp.grasp_safe_set` (a set for the base, one for the arm, IRIS around the edge
points of the postures of each phase, over the perceived obstacles). The nominal command moves
the phase's joints (base or arm) toward its posture at `grasp.gain` (1/s); a phase is over when
they are within `DOCK_TOL` / `POSTURE_TOL` of it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mobile_arm.errors import NoRegionError
from mobile_arm.geometry.box import Box
from mobile_arm.model.dh import ARM_JOINTS
from mobile_arm.model.robot import MobileArm
from mobile_arm.model.urdf import BASE_JOINTS
from mobile_arm.planning.grasp import GraspConfig, GraspIK, grasp_safe_set, pregrasp_point
from mobile_arm.runtime.config import Settings
from mobile_arm.runtime.daemon import Step

POSTURE_TOL = 2e-3  # rad: a phase ends when every arm joint is this close to its posture
DOCK_TOL = 0.003  # m, rad: docking ends when the base is this close to the dock pose
APPROACH_SAMPLES = 6  # postures between pre-grasp and grasp seeding the approach's safe set
DOCK_BACKOFF = 0.3  # m behind the dock pose (along its heading): the second leg's start


@dataclass
class _Phase:
    name: str
    posture: np.ndarray  # (nq,)
    safe_set: Any


class GraspPhase:
    """Per-tick grasp controller; build it with `GraspPhase.start`."""

    def __init__(self, robot: MobileArm, phases: list[_Phase], config: GraspConfig,
                 dt: float, target: np.ndarray) -> None:
        self.robot, self.phases, self.cfg, self.dt = robot, phases, config, dt
        self.target = target
        self.arm = np.array([robot.index(j) for j in ARM_JOINTS])
        self.base = np.array([robot.index(n) for n in BASE_JOINTS])
        self.index = 0
        self.gripper_closed = False
        self._ticks = 0
        self._closing = 0

    @classmethod
    def start(cls, robot: MobileArm, settings: Settings, q: np.ndarray, target: np.ndarray,
              obstacles: Sequence[Box], dock: np.ndarray | None = None
              ) -> GraspPhase | FailedGrasp:
        """Postures and safe sets for grasping `target` (3,) from q (nq,) among `obstacles`
        (the perceived map), first driving the base to `dock` (x, y, yaw) if given; a
        `FailedGrasp` (done at its first step) when there are none."""
        cfg = settings.core.section("grasp", GraspConfig)
        t = np.asarray(target, dtype=float)
        a = np.asarray(cfg.approach, dtype=float) / np.linalg.norm(cfg.approach)
        lo = np.r_[q[:2] - 2.0, -0.01]
        hi = np.r_[q[:2] + 2.0, 2.0]
        phases = []
        if dock is not None:
            try:
                phases += _dock(robot, q, np.asarray(dock, float), list(obstacles), lo, hi)
            except NoRegionError as e:
                return FailedGrasp(robot, "no_safe_set", f"dock: no convex safe set: {e}")
            q = phases[-1].posture
        ik = GraspIK(robot, cfg)
        grasp = ik.solve(t, q, a)
        if not grasp.ok:
            return FailedGrasp(robot, "unreachable", f"grasp posture: {grasp.reason} "
                               f"({grasp.residual_m:.4f} m)")
        pre_point = pregrasp_point(robot, t, a, None, cfg)
        pre = ik.solve(pre_point, grasp.q, a)
        if not pre.ok:
            return FailedGrasp(robot, "unreachable", f"pre-grasp posture: {pre.reason}")
        line = [pre.q + s * (grasp.q - pre.q) for s in np.linspace(0, 1, APPROACH_SAMPLES)]
        try:
            phases += [_Phase("pregrasp", pre.q, grasp_safe_set(robot, [q, pre.q],
                                                                list(obstacles), lo, hi)),
                       _Phase("approach", grasp.q, grasp_safe_set(robot, [q, *line],
                                                                  list(obstacles), lo, hi))]
        except NoRegionError as e:
            return FailedGrasp(robot, "no_safe_set", f"no convex safe set holds the robot: {e}")
        return cls(robot, phases, cfg, settings.core.filter.dt, t)

    def update_obstacles(self, boxes: Sequence[Box]) -> None:
        """The grasp keeps the safe sets it started with (the map seen from the goal region)."""

    def step(self, q: np.ndarray) -> Step:
        """One control tick at q (nq,): the phases q has reached are over, the next one's
        command (nv,) moves its joints toward its posture; once all are over, the gripper."""
        self._ticks += 1
        u = np.zeros(self.robot.nv)
        if self._ticks * self.dt > self.cfg.max_time_s:
            return Step(u, self._set(), True, "timeout",
                             f"not grasped within {self.cfg.max_time_s} s")
        while self.index < len(self.phases) and self._reached(self.phases[self.index], q):
            self.index += 1
        if self.index == len(self.phases):
            return self._close(q, u)
        phase = self.phases[self.index]
        moving = self._moving(phase)
        vmax = self.robot.velocity_limit[moving]
        u[moving] = np.clip(self.cfg.gain * (phase.posture[moving] - q[moving]), -vmax, vmax)
        return Step(u, phase.safe_set)

    def _moving(self, phase: _Phase) -> np.ndarray:
        """Indices of the joints `phase` moves: the base's when docking, else the arm's."""
        return self.base if phase.name == "dock" else self.arm

    def _reached(self, phase: _Phase, q: np.ndarray) -> bool:
        """Whether q (nq,) is within `DOCK_TOL` / `POSTURE_TOL` of the phase's posture."""
        moving = self._moving(phase)
        tol = DOCK_TOL if phase.name == "dock" else POSTURE_TOL
        return bool(np.max(np.abs(phase.posture[moving] - q[moving])) <= tol)

    def _close(self, q: np.ndarray, u: np.ndarray) -> Step:
        """With the tool within `grasp_tolerance` of the perceived target, hold still while
        the gripper closes (`gripper_close_s`), then done ("grasped"); else "missed", the
        gripper left open."""
        error = float(np.linalg.norm(self.robot.frame_pose("tool", q)[:3, 3] - self.target))
        tol = self.cfg.grasp_tolerance
        if not self.gripper_closed and error > tol:
            return Step(u, self._set(), True, "missed", f"the tool stopped {1e3 * error:.1f} mm "
                        f"from the perceived target, more than grasp.grasp_tolerance "
                        f"{1e3 * tol:g} mm; gripper not closed")
        if not self.gripper_closed:
            self.gripper_closed = True
            return Step(u, self._set(), close_gripper=True)
        self._closing += 1
        if self._closing * self.dt < self.cfg.gripper_close_s:
            return Step(u, self._set())
        return Step(u, self._set(), True, "grasped", f"gripper closed with the tool "
                    f"{1e3 * error:.1f} mm from the perceived target (tolerance {1e3 * tol:g} mm)")

    def _set(self) -> Any:
        return self.phases[min(self.index, len(self.phases) - 1)].safe_set


def _dock(robot: MobileArm, q: np.ndarray, dock: np.ndarray, obstacles: list[Box],
          lo: np.ndarray, hi: np.ndarray) -> list[_Phase]:
    """The dock phases from q (nq,) to the base pose `dock` (x, y, yaw), the arm held: one
    leg, or two by the pose `DOCK_BACKOFF` behind it (module text), each in the safe set around
    the robot at both its ends; NoRegionError (both tried) when neither holds them."""
    base = [robot.index(n) for n in BASE_JOINTS]
    docked = q.copy()
    docked[base] = dock
    try:
        return [_Phase("dock", docked, grasp_safe_set(robot, [q, docked], obstacles, lo, hi,
                                                      base_postures=2))]
    except NoRegionError as e:
        straight = e
    behind = docked.copy()
    behind[base[:2]] -= DOCK_BACKOFF * np.array([np.cos(dock[2]), np.sin(dock[2])])
    try:
        return [_Phase("dock", leg[1], grasp_safe_set(robot, list(leg), obstacles, lo, hi,
                                                      base_postures=2))
                for leg in ((q, behind), (behind, docked))]
    except NoRegionError as e:
        raise NoRegionError(f"straight: {straight}; from {DOCK_BACKOFF:g} m behind it: {e}") \
            from e


class FailedGrasp:
    """A grasp that cannot start: its first step ends the phase with the outcome."""

    def __init__(self, robot: MobileArm, outcome: str, reason: str) -> None:
        self.robot, self.outcome, self.reason = robot, outcome, reason

    def update_obstacles(self, boxes: Sequence[Box]) -> None:
        """Nothing to update."""

    def step(self, q: np.ndarray) -> Step:
        return Step(np.zeros(self.robot.nv), None, True, self.outcome, self.reason)
