"""A scene that locks joints (`[robot] joints`, the paper's 1-4 joint cases) on the daemon:
the filter's model holds the locked joints (velocity limit 0) and the planner runs on the
reduced model, driven with the full q the hardware reports."""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from mobile_arm.geometry.box import Box
from mobile_arm.model.dh import ARM_JOINTS
from mobile_arm.model.robot import MobileArm
from mobile_arm.planning.planner import Goal, ReachAvoidPlanner
from mobile_arm.planning.scene import Scene


def locks_joints(scene: Scene) -> bool:
    """Whether `scene` (a mobile-arm scene) leaves any arm joint locked."""
    return scene.kind == "mobile_arm" and tuple(scene.joints) != ARM_JOINTS


def mission_robot(robot: MobileArm, scene: Scene) -> MobileArm:
    """The full model `robot` as the daemon drives `scene`: the joints the scene locks (`[robot]
    joints`; with any arm joint locked, also base yaw, as `MobileArm.reduced`) have velocity
    limit 0, so the filter never moves them; `robot` itself when every joint is free."""
    if not locks_joints(scene):
        return robot
    free = set(robot.reduced(list(scene.joints)).joint_names)
    model = robot.model.copy()
    for name in robot.joint_names:
        if name not in free:
            model.velocityLimit[model.joints[model.getJointId(name)].idx_v] = 0.0
    return MobileArm(model, robot.config)


class Reduced:
    """The reach-avoid planner of a scene with locked joints, driven with the full q: built on
    the reduced model (`MobileArm.reduced`, the locked joints at the q the hardware reports
    then) at its first step or first replan, it sees q's free joints and commands 0 on the
    locked ones. It is a map controller as the planner is (`daemon.MapController`: the
    unknown space apart, held maps, corridors replanned off the control thread on a reduced
    model of their own), forwarding with the free joints of q."""

    def __init__(self, robot: MobileArm, joints: Sequence[str],
                 build: Callable[[MobileArm], ReachAvoidPlanner]) -> None:
        self.robot, self.joints, self.build = robot, list(joints), build
        self.planner: ReachAvoidPlanner | None = None
        self.free = np.zeros(0, dtype=int)  # index in the full q of each reduced joint
        self.map: tuple[Sequence[Box], ...] = ((),)  # the planner's update_obstacles arguments
        self._deferred = False  # the planner's (`daemon.MapController`), once it is built
        self._worker: MobileArm | None = None  # the replanning thread's reduced model
        self._lock = threading.Lock()

    @property
    def goal(self) -> Goal | None:
        return None if self.planner is None else self.planner.goal

    @property
    def corridor(self) -> Any:
        return None if self.planner is None else self.planner.corridor

    @property
    def index(self) -> int:
        return 0 if self.planner is None else self.planner.index

    @property
    def deferred(self) -> bool:
        return self._deferred

    @deferred.setter
    def deferred(self, deferred: bool) -> None:
        self._deferred = deferred
        if self.planner is not None:
            self.planner.deferred = deferred

    @property
    def rebuild_wanted(self) -> bool:
        return self.planner is not None and self.planner.rebuild_wanted

    @rebuild_wanted.setter
    def rebuild_wanted(self, wanted: bool) -> None:
        if self.planner is not None:
            self.planner.rebuild_wanted = wanted

    def update_obstacles(self, *boxes: Sequence[Box]) -> None:
        """The planner's map (obstacles, and the boxes of space not observed free), kept for
        its first step."""
        self.map = tuple(tuple(b) for b in boxes)
        if self.planner is not None:
            self.planner.update_obstacles(*self.map)

    def hold(self, *boxes: Sequence[Box]) -> None:
        """`ReachAvoidPlanner.hold` (the map kept for a planner not built yet)."""
        self.map = tuple(tuple(b) for b in boxes)
        if self.planner is not None:
            self.planner.hold(*self.map)

    def current_set_clear(self, boxes: Sequence[Box]) -> bool:
        return self.planner is not None and self.planner.current_set_clear(boxes)

    def replan(self, q: np.ndarray, robot: MobileArm, obstacles: tuple[Box, ...],
               unknown: tuple[Box, ...], corridor: Any, index: int) -> Any:
        """Off the control thread: `ReachAvoidPlanner.replan` at q's free joints on a reduced
        model of this thread's own (`robot`, the full model's copy, is not used)."""
        planner = self._planner(q)
        if self._worker is None:
            self._worker = self.robot.reduced(self.joints, q)
        return planner.replan(q[self.free], self._worker, obstacles, unknown, corridor, index)

    def adopt(self, corridor: Any, q: np.ndarray, velocity: np.ndarray | None = None
              ) -> bool | None:
        return self._planner(q).adopt(corridor, q[self.free],
                                      None if velocity is None else velocity[self.free])

    def step(self, q: np.ndarray) -> Any:
        """One tick at the full q (nq,): the reduced planner's step, its command in the full
        model's velocities (nv,)."""
        step = self._planner(q).step(q[self.free])
        u = np.zeros(self.robot.nv)
        u[self.free] = step.u_nominal
        return replace(step, u_nominal=u)

    def _planner(self, q: np.ndarray) -> ReachAvoidPlanner:
        """The planner, built at the first call on the reduced model at q (nq,)."""
        with self._lock:
            if self.planner is None:
                reduced = self.robot.reduced(self.joints, q)
                self.free = np.array([self.robot.index(n) for n in reduced.joint_names])
                planner = self.build(reduced)
                planner.deferred = self._deferred
                planner.update_obstacles(*self.map)
                self.planner = planner
            return self.planner
