"""A scene file as the daemon's mission: where the base starts, the reach-avoid planner toward
the goal, then (with a target) the grasp.

With a `[goal] region` the planner drives the base into it. With a `[goal] target` the goal
comes from the target's goal region X_goal over the perceived map (`planning.goal_region`):
the planner drives to a staging square behind X_goal's dock pose, and the grasp first docks
(the base straight to the dock pose, filtered), as `mobile_arm.sim.grasp_task` does in simulation.

Before the navigation the robot looks around (`LookAround`, `[daemon] look`; in a scene that
locks joints, when J1 and J3 are free; a scene locking a joint away from 0, where homing leaves
it, is refused): J1 swept to each side with the camera tilted down by J3 and at its start
tilt, the base turned a quarter turn to each side with it (`LOOK_SEQUENCE`), so that the
camera sees the floor all around the robot but straight behind it; last, J1 turns the camera
toward the goal, the travel posture the planner keeps: the camera faces the way the robot
goes. All of it inside the safe set around the robot over the map, so that the floor around
the robot is observed before anything drives over it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from mobile_arm.errors import InfeasibleError, NoRegionError, PlanningError
from mobile_arm.geometry.angles import wrap_angle
from mobile_arm.geometry.box import Box
from mobile_arm.model.dh import ARM_JOINTS
from mobile_arm.model.robot import MobileArm
from mobile_arm.planning.grasp import GraspConfig
from mobile_arm.planning.planner import (
    Goal,
    PlannerConfig,
    ReachAvoidPlanner,
    clear_of,
    iris_lower,
    safe_set,
    seed_radius,
)
from mobile_arm.planning.regions import iris
from mobile_arm.planning.scene import Scene
from mobile_arm.runtime.config import Settings
from mobile_arm.runtime.daemon import Controller, Mission, Step
from mobile_arm.runtime.locked import Reduced, locks_joints
from mobile_arm.safety.safe_sets import Polytope

LOOK_GAIN = 4.0  # 1/s: the look-around's joint command toward the next posture
LOOK_TOLERANCE = 0.02  # rad: a posture is reached within this on every joint it moves
# The look-around's postures: (J1 turn in units of `look_j1`, J3 tilt in units of
# `look_pitch`, base yaw turn in rad), from the start: down to one side, the base a quarter
# turn that way, up to the start's tilt, across (J1 and the base) to the other side, down,
# the base back (the camera's bearing reaches ±(pi/2 + look_j1), its field of view ±28°
# beyond; straight behind is left). Down, the camera sees the floor from a few cm in front of
# the robot; at the start's tilt, from 0.35 m on (the observed-free floor is what the
# ground-standing free space needs: `perception.free_space.ground_standing`). Then, last, the
# start's tilt with J1 toward the goal (`LookAround`'s `aim`). Without the base's yaw, the
# postures turning it are left out.
QUARTER = np.pi / 2
LOOK_SEQUENCE = ((1, 1, 0.0), (1, 1, QUARTER), (1, 0, QUARTER), (-1, 0, -QUARTER),
                 (-1, 1, -QUARTER), (-1, 1, 0.0))
LOOK_JOINTS = {"J1", "J3"}  # the look-around needs these free (a scene may lock the rest)
LOCKED_TOLERANCE = 1e-6  # rad: a locked joint's start angle farther than this from 0 is refused


def scene_mission(robot: MobileArm, scene: Scene, settings: Settings, *,
                  grasp: bool = True) -> Mission:
    """The mission of `scene` for the full model `robot` (see the module text; the daemon's
    robot is `mission_robot(robot, scene)`); `grasp`: grasp the scene's target after reaching
    the goal (needs `[goal] target` and every arm joint free). A scene that locks joints
    (`[robot] joints`) drives only its free ones (`Reduced`)."""
    if scene.kind != "mobile_arm":
        raise ValueError(f"the daemon drives the mobile arm; scene {scene.name!r} is a "
                         f"{scene.kind!r} scene")
    if scene.goal_region is None and scene.goal_target is None:
        raise ValueError(f"scene {scene.name!r} has no [goal] region or target")
    locked = locks_joints(scene)
    if locked and grasp and scene.goal_target is not None:
        raise ValueError(f"scene {scene.name!r} locks joints ([robot] joints = "
                         f"{list(scene.joints)}): the grasp needs every arm joint; give a "
                         "[goal] region, or run without the grasp")
    start_q = np.asarray(scene.start_q, float)
    if locked:
        _check_locked_start(robot, scene, start_q)
    start = start_q[:3].copy()
    dock: list[np.ndarray | None] = [None]  # X_goal's dock pose, once the goal is computed

    def navigator(obstacles: Sequence[Box], target: np.ndarray | None) -> Controller:
        from mobile_arm.runtime.grasp_phase import FailedGrasp

        try:
            goal, dock[0] = scene_goal(robot, scene, obstacles, target, settings)
        except PlanningError as e:  # the target's goal region is empty: a named outcome
            return FailedGrasp(robot, "unreachable", str(e))

        def planner(model: MobileArm) -> ReachAvoidPlanner:
            return ReachAvoidPlanner(model, goal, scene.lower, scene.upper, settings.core,
                                     settings.core.section("planner", PlannerConfig))
        controller: Controller = Reduced(robot, scene.joints, planner) if locked else planner(robot)
        controller.update_obstacles(tuple(obstacles))
        return controller

    def grasper(q: np.ndarray, obstacles: Sequence[Box], target: np.ndarray,
                last: Any, seen: Sequence[Box] | None = None) -> Controller:
        """The grasp, its dock pose recomputed over the map seen from the staging area: over
        `obstacles` (with the unknown space: a dock in observed-free space), else over the
        obstacles `seen` alone (as the navigator's goal), its motion over `obstacles`."""
        from mobile_arm.runtime.grasp_phase import FailedGrasp, GraspPhase

        maps = [obstacles] if seen is None else [obstacles, seen]
        for i, boxes in enumerate(maps if dock[0] is not None else []):
            try:
                dock[0] = scene_goal(robot, scene, boxes, target, settings)[1]
                break
            except PlanningError as e:
                if i == len(maps) - 1:
                    return FailedGrasp(robot, "unreachable", str(e))
        return GraspPhase.start(robot, settings, q, target, obstacles, dock=dock[0])

    target = None if scene.goal_target is None else np.asarray(scene.goal_target, float)
    aim = (target[:2] if target is not None else
           np.mean(np.asarray(scene.goal_region, float), axis=0))

    def looker(q: np.ndarray, obstacles: Sequence[Box]) -> Controller:
        cfg = settings.daemon
        return LookAround(robot, q, obstacles, scene.lower, scene.upper, settings,
                          cfg.look_j1, cfg.look_pitch, aim)

    wants_grasp = grasp and target is not None
    return Mission(start, navigator, grasper if wants_grasp else None, target, scene.target_box,
                   (np.asarray(scene.lower, float), np.asarray(scene.upper, float)),
                   looker if settings.daemon.look and set(scene.joints) >= LOOK_JOINTS else None)


def _check_locked_start(robot: MobileArm, scene: Scene, start_q: np.ndarray) -> None:
    """ValueError (one line) if `scene` locks an arm joint away from where homing leaves it
    (0): the daemon holds locked joints where they are and does not move them there."""
    away = [(j, float(np.degrees(start_q[robot.index(j)]))) for j in ARM_JOINTS
            if j not in scene.joints and abs(start_q[robot.index(j)]) > LOCKED_TOLERANCE]
    if away:
        said = ", ".join(f"{j} = {a:.4g}°" for j, a in away)
        raise ValueError(f"scene {scene.name!r} locks {said} at its start; the daemon holds "
                         "locked joints where homing leaves them (0°): start them at 0 or free "
                         "them in [robot] joints")


class LookAround:
    """The look-around (module text): postures in turn from q (nq,) (`LOOK_SEQUENCE`, within
    the joint ranges; those turning the base only when the model has its yaw, free), the last
    with
    J1 toward `aim` (world x, y; None: J1 as at q), the base's position still; each
    tick's command (nv,) is `LOOK_GAIN` x the error of the arm and the base yaw to the next
    posture within the velocity limits, its safe set the IRIS region (with the planner's
    margin) around the robot
    at q and at every posture left (at q and the next one, or at q alone, when those can't
    share a region) over `obstacles`, replanned off the control thread when they change
    (`daemon.MapController`). A posture the filter keeps the robot from (no progress for the
    planner's `stall_time`) is skipped; "looked" after the last."""

    def __init__(self, robot: MobileArm, q: np.ndarray, obstacles: Sequence[Box],
                 lower: np.ndarray, upper: np.ndarray, settings: Settings, j1: float,
                 pitch: float, aim: np.ndarray | None = None) -> None:
        self.robot = robot
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.cfg = settings.core.section("planner", PlannerConfig)
        self.rho = float(robot.edge_radii.max()) + self.cfg.margin
        self.dt = settings.core.filter.dt
        names = robot.joint_names
        yaw = robot.index("base_yaw") if "base_yaw" in names else None
        if yaw is not None and not robot.velocity_limit[yaw] > 0:
            yaw = None  # held (a scene locking arm joints: `locked.mission_robot`)
        self.moved = np.array([i for i, n in enumerate(names)
                               if n.startswith("joint") or i == yaw])
        i1, i3 = robot.index("joint1"), robot.index("joint3")
        self.postures = []
        for turn, tilt, base in LOOK_SEQUENCE:
            if base and yaw is None:
                continue
            p = q.copy()
            p[i1] += turn * j1
            p[i3] += tilt * pitch
            if base:
                p[yaw] += base
            self.postures.append(np.clip(p, robot.lower, robot.upper))
        self.postures.append(_facing(robot, q, aim, yaw))
        self.index = 0
        self.obstacles: tuple[Box, ...] = ()
        self.safe_set: Polytope | None = None
        self._best, self._since = np.inf, 0
        self._tick = 0
        self._failed = False  # the replanner found no safe set
        self.deferred = self.rebuild_wanted = False  # (`daemon.MapController`: never wanted)
        self.update_obstacles(obstacles)

    def update_obstacles(self, boxes: Sequence[Box], unknown: Sequence[Box] = ()) -> None:
        """Use these obstacles and unknown boxes; the safe set is rebuilt at the next step."""
        self.obstacles, self.safe_set = tuple(boxes) + tuple(unknown), None

    def current_set_clear(self, boxes: Sequence[Box]) -> bool:
        """Whether the current safe set misses every box (`planner.clear_of`)."""
        return self.safe_set is not None and clear_of(self.safe_set, boxes)

    def hold(self, boxes: Sequence[Box], unknown: Sequence[Box] = ()) -> None:
        """Use these obstacles, keeping the current safe set until `adopt` replaces it."""
        self.obstacles = tuple(boxes) + tuple(unknown)

    @property
    def corridor(self) -> Polytope | None:
        """The current safe set (what `replan` keeps or replaces)."""
        return self.safe_set

    def replan(self, q: np.ndarray, robot: MobileArm, obstacles: tuple[Box, ...],
               unknown: tuple[Box, ...], corridor: Polytope | None, index: int) -> Any:
        """Off the control thread (`robot`: its own FK data): `corridor` if it misses the
        obstacles and unknown boxes, else the safe set around the robot at q (None: none)."""
        everything = obstacles + unknown
        if corridor is not None and clear_of(corridor, everything):
            return corridor
        return self._region(q, robot, everything, index)

    def adopt(self, safe_set: Polytope | None, q: np.ndarray,
              velocity: np.ndarray | None = None) -> bool | None:
        """Switch to `safe_set` (from `replan`) if the robot at q is inside it, and at
        q + velocity / γ when moving at `velocity` (nv,) (its motion meets the set's barrier
        rows, see `ReachAvoidPlanner.enters`): True; False if not (replan again); None if
        there is none (the next step ends the look)."""
        if safe_set is None:
            self._failed = True
            return None
        if safe_set is not self.safe_set:
            at = [q] if velocity is None else [q, q + velocity / self.robot.config.filter.gamma]
            if min(safe_set.barrier_values(self.robot.positions(p), self.robot.edge_radii).min()
                   for p in at) <= 0:
                return False
        self.safe_set = safe_set
        return True

    def step(self, q: np.ndarray) -> Step:
        self._tick += 1
        if self.safe_set is None and not self._failed:
            self.safe_set = self._region(q, self.robot, self.obstacles, self.index)
        if self.safe_set is None:
            return Step(np.zeros(self.robot.nv), None, True, "looked",
                        "no safe set around the robot to look around in")
        err = self._error(q)
        if err < LOOK_TOLERANCE or self._stalled(err):
            self.index += 1
            self._best, self._since = np.inf, self._tick
            if self.index == len(self.postures):
                return Step(np.zeros(self.robot.nv), self.safe_set, True, "looked",
                            f"{len(self.postures)} postures")
        u = np.zeros(self.robot.nv)
        m = self.moved
        e = self.postures[self.index][m] - q[m]
        u[m] = np.clip(LOOK_GAIN * e, -self.robot.velocity_limit[m], self.robot.velocity_limit[m])
        return Step(u, self.safe_set)

    def _error(self, q: np.ndarray) -> float:
        m = self.moved
        return float(np.max(np.abs(self.postures[self.index][m] - q[m])))

    def _stalled(self, err: float) -> bool:
        if err < self._best - LOOK_TOLERANCE / 2:
            self._best, self._since = err, self._tick
        return (self._tick - self._since) * self.dt > self.cfg.stall_time

    def _region(self, q: np.ndarray, robot: MobileArm, obstacles: tuple[Box, ...],
                index: int) -> Polytope | None:
        """The safe set around the robot at q and the postures from `index` on, or the next
        one, or none (see the class text); FK by `robot`."""
        here = robot.positions(q)
        left = self.postures[min(index, len(self.postures) - 1):]
        ahead = [np.vstack([robot.positions(p) for p in left]), robot.positions(left[0]),
                 here[:0]]
        radius = seed_radius(here, obstacles, self.rho)
        for more in ahead:
            try:
                region = iris(obstacles, np.vstack([here, more]), iris_lower(self.lower),
                              self.upper, radius)
            except NoRegionError:
                continue
            S = safe_set(region, obstacles, self.rho, self.lower, self.upper)
            if S is not None and S.barrier_values(here, robot.edge_radii).min() > 0:
                return S
        return None


def _facing(robot: MobileArm, q: np.ndarray, aim: np.ndarray | None,
            yaw: int | None) -> np.ndarray:
    """q (nq,) with the camera turned toward `aim` (world x, y; None: q): J1 to its bearing,
    and, when that lies beyond J1's range, the base (index `yaw`; None: none) by the quarter
    turns nearest it first (quarter turns keep the robot's footprint, which the planner's grid
    bounds by its axis-aligned box)."""
    out = q.copy()
    if aim is None:
        return out
    i1 = robot.index("joint1")
    d = np.asarray(aim, float) - robot.frame_pose("joint1", q)[:2, 3]
    bearing = wrap_angle(math.atan2(d[1], d[0]) - robot.base_yaw(q) - q[i1]) + q[i1]
    if yaw is not None and not robot.lower[i1] <= bearing <= robot.upper[i1]:
        turn = QUARTER * round(bearing / QUARTER)
        out[yaw] += turn
        bearing = wrap_angle(bearing - turn)
    out[i1] = bearing
    return np.clip(out, robot.lower, robot.upper)


def scene_goal(robot: MobileArm, scene: Scene, obstacles: Sequence[Box],
               target: np.ndarray | None, settings: Settings
               ) -> tuple[Goal, np.ndarray | None]:
    """(base (x, y) goal, dock pose (3,) or None): the scene's region; else the staging square
    of the goal region X_goal of `target` (the mission's best estimate) over the perceived
    obstacles, and X_goal's dock pose."""
    if scene.goal_region is not None:
        return Goal.from_box(*scene.goal_region), None
    if target is None:
        raise InfeasibleError("no grasp target: no goal region to plan into")
    from mobile_arm.planning.grasp_plan import plan_grasp

    cfg = settings.core.section("grasp", GraspConfig)
    t = np.asarray(target, float)
    seen = replace(scene, obstacles=tuple(obstacles))
    region, dock, staging = plan_grasp(robot, seen, t, list(obstacles), None, settings.core, cfg)
    if not region.reachable or staging is None:
        raise InfeasibleError(f"no base pose reaches the target {np.round(t, 3).tolist()}: "
                              f"{region.reason}")
    return staging, dock
