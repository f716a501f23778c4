"""The simulated world of `mobile-arm run --sim`: both firmware simulators on pseudo-terminals,
the true robot state they imply, and a synthetic RGB-D camera rendering from it.
(`TrueWorld` is what every simulated world shares: the true state judged by coal, the camera;
`sim.virtual.VirtualWorld` is the in-process one on a virtual clock.)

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
from dataclasses import replace
from typing import Any, Self

import numpy as np

from drivers.config import DriversConfig
from drivers.sim.mecanum import MecanumSim
from drivers.sim.mirobot import MirobotSim
from mobile_arm.geometry.box import Box
from mobile_arm.model.dh import ARM_JOINTS
from mobile_arm.model.mecanum import MecanumKinematics, compose
from mobile_arm.model.robot import MobileArm
from mobile_arm.model.urdf import BASE_JOINTS
from mobile_arm.planning.scene import Scene as PlanScene
from mobile_arm.runtime.camera import CameraSpec
from mobile_arm.runtime.config import Settings
from mobile_arm.runtime.timebase import WallTime
from mobile_arm.sim.config import SimConfig
from perception.config import PerceptionConfig
from perception.frame import Intrinsics
from perception.synthetic import NoiseModel, Scene, SceneObject

MAPS = ("perceived", "truth")  # what the daemon plans on: its camera's map, or the true boxes


class TrueWorld:
    """The ground truth of a simulated world: the true state (`true_q`, the subclass's), its
    samples `truth` judged by coal (`safety_report`, `trajectory`) and the synthetic camera
    seeing the true obstacles from the true pose."""

    def __init__(self, robot: MobileArm, start_q: np.ndarray, obstacles: Sequence[Box],
                 target_box: Box | None = None) -> None:
        # Own FK data (used from threads); every body judged, camera and gripper included,
        # whatever the filter protects (`[robot] protect`).
        config = replace(robot.config, robot=replace(robot.config.robot, protect="whole_robot"))
        self.robot = MobileArm(robot.model, config)
        self.start_q = robot.check_configuration(start_q).copy()
        self.obstacles = tuple(obstacles)
        self.target_box = target_box
        self._base_idx = np.array([robot.index(n) for n in BASE_JOINTS])
        self._arm_idx = np.array([robot.index(j) for j in ARM_JOINTS])
        objects = [SceneObject(b, "red") for b in self.obstacles if b is not target_box]
        if target_box is not None:
            objects.append(SceneObject(target_box, "green"))
        self.scene = Scene(tuple(objects))
        self.truth: list[tuple[float, np.ndarray]] = []  # (s, true q) samples
        self.run_camera: SimCamera | None = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None: ...

    def now(self) -> float:
        """The world's time (s): monotonic, or a virtual clock's."""
        return time.monotonic()

    def true_q(self) -> np.ndarray:
        """(nq,) the robot's true configuration now."""
        raise NotImplementedError

    def clearance(self, q: np.ndarray | None = None) -> float:
        """Exact (coal) smallest distance (m) from every body of the robot at q (default: the
        true q now) to every obstacle but the grasp target; inf without obstacles."""
        boxes = [b for b in self.obstacles if b is not self.target_box]
        if not boxes:
            return math.inf
        return float(self.robot.distances(self.true_q() if q is None else q, boxes).min())

    def safety_report(self) -> dict[str, float | int | None]:
        """Coal clearance over the sampled true trajectory: {samples, min_clearance_m,
        collisions (samples below 0), tool_error_m (m, the true tool point at the last sample
        to the true target's centre; None without a target or samples)}."""
        self.stop_truth()
        c = np.array([self.clearance(q) for _, q in self.truth]) if self.truth else np.zeros(0)
        tool_error = None
        if self.target_box is not None and self.truth:
            tool = self.robot.frame_pose("tool", self.truth[-1][1])[:3, 3]
            tool_error = float(np.linalg.norm(tool - self.target_box.center))
        return {"samples": len(c), "min_clearance_m": float(c.min()) if len(c) else math.inf,
                "collisions": int(np.sum(c < 0)), "tool_error_m": tool_error}

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """The sampled true state: times (n,) s from the first sample, q (n, nq)."""
        samples = list(self.truth)
        if not samples:
            return np.zeros(0), np.zeros((0, self.robot.nq))
        t = np.array([s[0] for s in samples])
        return t - t[0], np.array([s[1] for s in samples])

    def stop_truth(self) -> None:
        """Stop sampling (the report covers the samples so far)."""

    def run_camera_for(self, settings: Settings, sim: SimConfig | None, seed: int,
                       map: str) -> None:
        """The camera of a run: the synthetic one of `[sim]` (or `sim`), or with `map`
        "truth" the true boxes as the map (`camera.CameraSpec` kind "truth")."""
        if map not in MAPS:
            raise ValueError(f"map must be one of {list(MAPS)}, got {map!r}")
        cfg = sim or settings.core.section("sim", SimConfig)
        camera = self.camera(settings.perception,
                             Intrinsics.d435(cfg.camera_width, cfg.camera_height), seed=seed)
        if map == "truth":
            camera.spec = replace(camera.spec, kind="truth")
        self.run_camera = camera

    @property
    def camera_spec(self) -> CameraSpec:
        assert self.run_camera is not None, "no camera: build the world with for_run"
        return self.run_camera.spec

    def camera_pose(self) -> np.ndarray | None:
        assert self.run_camera is not None, "no camera: build the world with for_run"
        return self.run_camera.true_pose()

    def camera(self, perception: PerceptionConfig, intrinsics: Intrinsics,
               noise: NoiseModel | None = None, seed: int = 0) -> SimCamera:
        """The synthetic RGB-D camera on the arm, seeing this world."""
        return SimCamera(self, CameraSpec("synthetic", perception, scene=self.scene,
                                          intrinsics=intrinsics, noise=noise or NoiseModel(),
                                          seed=seed))


class SimWorld(TrueWorld):
    """Simulators and ground truth for one run; `close()` (or `with`) removes the ptys."""

    def __init__(self, robot: MobileArm, start_q: np.ndarray, obstacles: Sequence[Box],
                 target_box: Box | None = None, *, drivers: DriversConfig | None = None,
                 homing_time: float = 0.2, seed: int = 0) -> None:
        super().__init__(robot, start_q, obstacles, target_box)
        self.arm = MirobotSim(drivers, homing_time=homing_time, seed=seed)
        self.base = MecanumSim(MecanumKinematics.from_config(robot.config.mecanum), seed=seed)
        self._sampling = False
        self._sampler: threading.Thread | None = None
        self.arm.start()
        self.base.start()

    @property
    def arm_port(self) -> str:
        return self.arm.path

    @property
    def base_port(self) -> str:
        return self.base.path

    @property
    def ports(self) -> tuple[str, str]:
        return self.arm_port, self.base_port

    @property
    def timebase(self) -> WallTime:
        return WallTime()

    def connect(self, robot: MobileArm, settings: Settings) -> tuple[Any, Any]:
        """The robot's drivers on the simulators' ptys."""
        from mobile_arm.runtime.launch import connect

        return connect(robot, settings, *self.ports)

    def true_q(self) -> np.ndarray:
        """(nq,) the robot's true configuration now, from the simulators' own state."""
        q = self.start_q.copy()
        q[self._base_idx] = compose(self.start_q[self._base_idx], self.base.true_pose)
        q[self._arm_idx] = self.arm.joints
        return q

    def start_truth(self, period: float) -> None:
        """Sample the true q every `period` s in a thread (into `truth`) until `close()`."""
        def sample() -> None:
            while self._sampling:
                self.truth.append((time.monotonic(), self.true_q()))
                time.sleep(period)

        self._sampling = True
        self._sampler = threading.Thread(target=sample, name="truth", daemon=True)
        self._sampler.start()

    def stop_truth(self) -> None:
        self._sampling = False
        if self._sampler is not None:
            self._sampler.join(timeout=1.0)
            self._sampler = None

    @classmethod
    def for_run(cls, robot: MobileArm, scene: PlanScene, settings: Settings,
                seed: int = 0, sim: SimConfig | None = None, map: str = "perceived"
                ) -> SimWorld:
        """The world of `run --sim`: `scene` on both simulators, the synthetic camera of
        `[sim]` (or `sim`; `map` "truth": the true map), the true state sampled at the
        filter's rate (a `World`)."""
        world = cls(robot, scene.start_q, scene.obstacles, scene.target_box,
                    drivers=settings.drivers, seed=seed)
        world.run_camera_for(settings, sim, seed, map)
        world.start_truth(settings.core.filter.dt)
        return world

    def close(self) -> None:
        self.stop_truth()
        self.arm.stop()
        self.base.stop()


class SimCamera:
    """The synthetic camera: `spec` for the perception worker, `true_pose()` the true camera
    pose of the next frame; `stall(seconds)` makes it deliver nothing (a frozen USB camera)."""

    def __init__(self, world: TrueWorld, spec: CameraSpec) -> None:
        self.world, self.spec = world, spec
        self._fk = MobileArm(world.robot.model, world.robot.config)  # own FK data: a thread
        self._stall_until = 0.0

    def stall(self, seconds: float = math.inf) -> None:
        self._stall_until = self.world.now() + seconds

    def true_pose(self) -> np.ndarray | None:
        """(4, 4) world_T_camera from the simulators' true state; None while stalled."""
        if self.world.now() < self._stall_until:
            return None
        return self._fk.frame_pose("camera", self.world.true_q())
