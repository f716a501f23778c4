"""The simulated world of `mobile-arm run --sim`: both firmware simulators on pseudo-terminals,
the true robot state they imply, and a synthetic RGB-D camera rendering from it.

The true base pose is the start pose composed with the pose the base simulator integrates from
its own wheel motion; the true arm joints are the Mirobot simulator's. The camera renders the
scene's obstacles (red) and target (green) from the true camera pose (FK of the true state),
while the daemon, like on the robot, knows only what the drivers report.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence

import numpy as np

from drivers.config import DriversConfig
from drivers.sim.mecanum import MecanumSim
from drivers.sim.mirobot import MirobotSim
from mobile_arm.box import Box
from mobile_arm.mecanum import MecanumKinematics
from mobile_arm.robot import MobileArm
from mobile_arm.runtime.safety import ARM_JOINTS
from perception.frame import Frame, Intrinsics
from perception.synthetic import NoiseModel, Scene, SceneObject, render


def compose(pose: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Planar pose (3,) = x, y, yaw followed by `delta` expressed in its frame."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([pose[0] + c * delta[0] - s * delta[1],
                     pose[1] + s * delta[0] + c * delta[1], pose[2] + delta[2]])


class SimWorld:
    """Simulators and ground truth for one run; `close()` (or `with`) removes the ptys."""

    def __init__(self, robot: MobileArm, start_q: np.ndarray, obstacles: Sequence[Box],
                 target_box: Box | None = None, *, drivers: DriversConfig | None = None,
                 homing_time: float = 0.2, seed: int = 0) -> None:
        self.robot = robot
        self.start_q = robot.check_configuration(start_q).copy()
        self.obstacles = tuple(obstacles)
        self.target_box = target_box
        self._base_idx = np.array([robot.index(n) for n in ("base_x", "base_y", "base_yaw")])
        self._arm_idx = np.array([robot.index(j) for j in ARM_JOINTS])
        self.arm = MirobotSim(drivers, homing_time=homing_time, seed=seed)
        self.arm.position[:6] = np.degrees(self.start_q[self._arm_idx])
        self.base = MecanumSim(MecanumKinematics.from_config(robot.config.mecanum), seed=seed)
        objects = [SceneObject(b, "red") for b in self.obstacles]
        if target_box is not None:
            objects.append(SceneObject(target_box, "green"))
        self.scene = Scene(tuple(objects))
        self.arm.start()
        self.base.start()

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def arm_port(self) -> str:
        return self.arm.path

    @property
    def base_port(self) -> str:
        return self.base.path

    def true_q(self) -> np.ndarray:
        """(nq,) the robot's true configuration now, from the simulators' own state."""
        q = self.start_q.copy()
        q[self._base_idx] = compose(self.start_q[self._base_idx], self.base.true_pose)
        q[self._arm_idx] = self.arm.joints
        return q

    def clearance(self, q: np.ndarray | None = None) -> float:
        """Exact (coal) smallest distance (m) from the robot at q (default: true q) to every
        obstacle and to the target; inf without obstacles."""
        boxes = [*self.obstacles, *([self.target_box] if self.target_box is not None else [])]
        if not boxes:
            return math.inf
        return float(self.robot.distances(self.true_q() if q is None else q, boxes).min())

    def camera(self, intrinsics: Intrinsics, noise: NoiseModel | None = None,
               seed: int = 0, fps: float = 30.0) -> SimCamera:
        return SimCamera(self, intrinsics, noise or NoiseModel(), seed, fps)

    def close(self) -> None:
        self.arm.stop()
        self.base.stop()


class SimCamera:
    """A perception `Source`: renders the world from the true camera pose; `stall(seconds)`
    makes it deliver nothing (a frozen USB camera)."""

    def __init__(self, world: SimWorld, intrinsics: Intrinsics, noise: NoiseModel, seed: int,
                 fps: float) -> None:
        self.world, self.intrinsics, self.noise, self.fps = world, intrinsics, noise, fps
        self._rng = np.random.default_rng(seed)
        self._count = 0
        self._stall_until = 0.0
        self._lock = threading.Lock()

    def stall(self, seconds: float = math.inf) -> None:
        with self._lock:
            self._stall_until = time.monotonic() + seconds

    def read(self, timeout: float = 1.0) -> Frame | None:
        """The next frame, or None after `timeout` s while stalled."""
        with self._lock:
            stall_until = self._stall_until
        if time.monotonic() < stall_until:
            time.sleep(min(timeout, stall_until - time.monotonic()))
            return None
        pose = self.world.robot.frame_pose("camera", self.world.true_q())
        n = self._count
        self._count += 1
        return render(self.world.scene, pose, self.intrinsics, self.noise, self._rng,
                      time.monotonic(), n)

    def close(self) -> None:
        """Nothing to release."""
