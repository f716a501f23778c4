"""The kinematic world behind the daemon's own loop, in process and on a virtual clock.

`VirtualWorld` gives the daemon in-process arm and base drivers (`VirtualArm`, `VirtualBase`:
the calls the daemon makes of `MirobotDriver` and `MecanumDriver`), the synthetic camera
rendering from the true pose, and a `timebase.VirtualClock`: the daemon's clock and sleeps,
its perception, replanner and supervisor all run on it (`runtime.timebase`), so a room runs as
fast as the CPU allows and the same inputs give the same run. The background work's compute
is not charged to the clock: each has a fixed modelled latency (perception one camera period,
a replan `daemon.REPLAN_LATENCY`, the navigator or grasp build `daemon.PLAN_LATENCY`).

The motion is the firmware's, integrated exactly in virtual time: the arm follows each
streamed velocity block for its period, one block after the other, scaled uniformly to the
firmware's joint speeds ($11x) and refused outside the driver's joint limits (as
`MirobotDriver`); feed hold stops it where it is. The base ramps its body velocity toward the
command at the firmware's acceleration limits, every wheel clamped to the firmware's speed
(`drivers.sim.mecanum`, at its `PHYSICS_HZ`), the command dropped after the host's watchdog;
its odometry is exact (no wheel slip) and both devices report fresh at every read. The true
state is sampled every filter period and judged by coal (`TrueWorld.safety_report`).
"""

from __future__ import annotations

import inspect
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from drivers.config import DriversConfig
from drivers.contracts import ArmState, ArmStatus, BaseFeedback, Pose2D, Tool
from drivers.errors import DriverError, JointLimitError
from drivers.sim.mecanum import FIRMWARE_MAX_SPEED, GRAVITY, PHYSICS_HZ, MecanumSim
from mobile_arm.geometry.box import Box
from mobile_arm.model.mecanum import MecanumKinematics, compose
from mobile_arm.model.robot import MobileArm
from mobile_arm.planning.scene import Scene as PlanScene
from mobile_arm.runtime.config import Settings
from mobile_arm.runtime.timebase import VirtualClock
from mobile_arm.sim.config import SimConfig
from mobile_arm.sim.world import TrueWorld

# the base firmware's acceleration limits, the simulator's defaults: m/s², m/s², rad/s²
_SIM = inspect.signature(MecanumSim).parameters
BASE_ACCEL = np.array([_SIM["accel"].default] * 2 + [_SIM["angular_accel"].default], float)
HOMING_TIME = 0.2  # s of virtual time the homing cycle takes


@dataclass
class _Block:
    """One streamed arm block: joint velocity (6,) rad/s over [start, end] virtual s."""

    start: float
    end: float
    qdot: np.ndarray


class VirtualArm:
    """The Mirobot as the daemon drives it, in process (see the module text)."""

    port = "virtual arm"

    def __init__(self, clock: VirtualClock, config: DriversConfig | None = None) -> None:
        cfg = config or DriversConfig()
        self.clock = clock
        self.lo = np.radians(cfg.joint_min_deg)
        self.hi = np.radians(cfg.joint_max_deg)
        self.vmax = np.radians(np.array(cfg.firmware_joint_speed_deg_min) / 60.0)
        self.fault: Exception | None = None  # never set: no line to lose
        self.fault_time: float | None = None
        self.tool = Tool.OFF
        self.state = ArmState.ALARM  # locked at power-up until homed (as the firmware)
        self._q = np.zeros(6)  # rad, at `_t`
        self._t = clock.now()
        self._blocks: deque[_Block] = deque()
        self._commanded = np.zeros(6)  # the stream's commanded offset (driver-side limits)

    @property
    def joints(self) -> np.ndarray:
        """(6,) rad, the true joints now."""
        self._advance()
        return self._q.copy()

    def _advance(self) -> None:
        """Integrate the queued blocks up to now; drop those finished."""
        now = self.clock.now()
        while self._blocks:
            b = self._blocks[0]
            run = min(b.end, now) - max(b.start, self._t)
            if run > 0:
                self._q = self._q + b.qdot * run
            if b.end > now:
                break
            self._blocks.popleft()
        self._t = now
        if self.state is ArmState.RUN and not self._blocks:
            self.state = ArmState.IDLE

    @property
    def latest_status(self) -> ArmStatus:
        return self.status()

    def status(self) -> ArmStatus:
        """The state and joints now (no cartesian pose: zeros)."""
        q = self.joints
        return ArmStatus(self.state, q, 0.0, np.zeros(6), 0, 0, True, self.clock.now())

    def home(self) -> None:
        """The homing cycle: `HOMING_TIME` of virtual time, every joint to 0."""
        self.stop()
        self.state = ArmState.HOME
        self.clock.sleep(HOMING_TIME)
        self._q, self._t, self.state = np.zeros(6), self.clock.now(), ArmState.IDLE

    def unlock(self) -> None:
        self.state = ArmState.IDLE

    def recover(self) -> ArmStatus:
        """Stop and reset (a locked arm stays locked until homed)."""
        homed = self.state is not ArmState.ALARM
        self.stop()
        self.state = ArmState.IDLE if homed else ArmState.ALARM
        return self.status()

    def stream_velocity(self, qdot: np.ndarray, dt: float) -> None:
        """Follow `qdot` (6,) rad/s for `dt` s after the blocks queued (scaled to the firmware
        speeds; `JointLimitError` for a block moving outward past the joint limits)."""
        v = np.asarray(qdot, float)
        if v.shape != (6,) or not np.all(np.isfinite(v)):
            raise ValueError(f"joint velocity must be 6 finite values J1..J6, got {v}")
        if self.state in (ArmState.ALARM, ArmState.HOME):
            raise DriverError(f"the arm is {self.state.value}: no motion")
        if self.state is ArmState.HOLD:
            return  # queued behind the feed hold, never run
        peak = float(np.max(np.abs(v) / self.vmax))
        v = v / peak if peak > 1.0 else v
        self._advance()
        start = max(self.clock.now(), self._blocks[-1].end if self._blocks else -math.inf)
        end_q = self._q + sum((b.qdot * (b.end - max(b.start, self._t)) for b in self._blocks),
                              np.zeros(6)) + v * dt
        step = v * dt
        if np.any(((end_q < self.lo) & (step < 0)) | ((end_q > self.hi) & (step > 0))):
            raise JointLimitError(f"joint target outside limits, nothing sent: "
                                  f"{np.degrees(end_q).round(3).tolist()} deg")
        self._blocks.append(_Block(start, start + dt, v))
        self.state = ArmState.RUN

    def set_tool(self, tool: Tool) -> None:
        self.tool = tool

    def hold(self) -> None:
        """Feed hold: motion stops where it is (kept in Hold)."""
        self._advance()
        moving = bool(self._blocks)
        self._blocks.clear()
        if moving or self.state is ArmState.RUN:
            self.state = ArmState.HOLD

    def stop(self) -> None:
        """Stop now, queue discarded."""
        self._advance()
        self._blocks.clear()
        if self.state in (ArmState.RUN, ArmState.HOLD):
            self.state = ArmState.IDLE

    def close(self) -> None:
        self._advance()


class VirtualBase:
    """The Mecanum base as the daemon drives it, in process (see the module text); `pose`
    is the true world pose."""

    port = "virtual base"

    def __init__(self, clock: VirtualClock, kinematics: MecanumKinematics, start: np.ndarray,
                 config: DriversConfig | None = None) -> None:
        self.clock, self.kinematics = clock, kinematics
        self.watchdog = (config or DriversConfig()).base_watchdog
        self.fault: Exception | None = None
        self.fault_time: float | None = None
        self.pose = np.asarray(start, float).copy()  # (3,) world x, y, yaw
        self.velocity = np.zeros(3)  # body frame, actual
        self.accel = np.zeros(3)
        self.target = np.zeros(3)
        self._last_command = -math.inf
        self._next = clock.now()  # the next physics step's time
        self._odom_origin = (np.zeros(3), self.pose.copy())  # (reset pose, world pose then)

    def _advance(self) -> None:
        """The firmware's physics steps up to now (`MecanumSim._physics`)."""
        step, now = 1.0 / PHYSICS_HZ, self.clock.now()
        while self._next <= now:
            t = self._next
            target = self.target if t - self._last_command <= self.watchdog else np.zeros(3)
            wheels = np.clip(self.kinematics.wheel_speeds(target), -FIRMWARE_MAX_SPEED,
                             FIRMWARE_MAX_SPEED)
            dv = np.clip(self.kinematics.body_velocity(wheels) - self.velocity,
                         -BASE_ACCEL * step, BASE_ACCEL * step)
            old, self.velocity = self.velocity, self.velocity + dv
            self.accel = dv / step
            vx, vy, wz = 0.5 * (old + self.velocity)
            yaw = self.pose[2] + 0.5 * wz * step
            c, s = math.cos(yaw), math.sin(yaw)
            self.pose = self.pose + np.array([(c * vx - s * vy) * step,
                                              (s * vx + c * vy) * step, wz * step])
            self._next = t + step

    def true_pose(self) -> np.ndarray:
        self._advance()
        return self.pose.copy()

    def send_velocity(self, velocity: np.ndarray) -> np.ndarray:
        """Command body velocity (3,) (the driver's wheel-speed saturation); returns it."""
        v = np.asarray(velocity, float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise ValueError(f"base velocity must be 3 finite values, got {v}")
        self._advance()
        self.target = self.kinematics.saturate(v)
        self._last_command = self.clock.now()
        return self.target.copy()

    def feedback(self) -> BaseFeedback:
        self._advance()
        accel = np.array([self.accel[0], self.accel[1], GRAVITY])
        return BaseFeedback(False, self.velocity.copy(), accel,
                            np.array([0.0, 0.0, self.velocity[2]]), 24.5, self.clock.now())

    def odometry(self) -> Pose2D:
        """The pose since `reset_odometry` (exact: no slip)."""
        self._advance()
        reset, world = self._odom_origin
        d, c, s = self.pose - world, math.cos(world[2]), math.sin(world[2])
        x, y, yaw = compose(reset, np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]]))
        return Pose2D(float(x), float(y), float(yaw))

    def reset_odometry(self, pose: Pose2D | None = None) -> None:
        p = pose or Pose2D(0.0, 0.0, 0.0)
        self._advance()
        self._odom_origin = (np.array([p.x, p.y, p.yaw]), self.pose.copy())

    def stop(self) -> None:
        self.send_velocity(np.zeros(3))

    def close(self) -> None:
        self.stop()


class VirtualWorld(TrueWorld):
    """A `runtime.launch.World` on a virtual clock: build it with `for_run`."""

    def __init__(self, robot: MobileArm, start_q: np.ndarray, obstacles: Sequence[Box],
                 target_box: Box | None = None, *, drivers: DriversConfig | None = None,
                 clock: VirtualClock | None = None) -> None:
        super().__init__(robot, start_q, obstacles, target_box)
        self.clock = clock or VirtualClock()
        self.arm = VirtualArm(self.clock, drivers)
        self.base = VirtualBase(self.clock, MecanumKinematics.from_config(robot.config.mecanum),
                                self.start_q[self._base_idx], drivers)
        self._sampling = False

    @property
    def timebase(self) -> VirtualClock:
        return self.clock

    def now(self) -> float:
        return self.clock.now()

    def connect(self, robot: MobileArm, settings: Settings) -> tuple[VirtualArm, VirtualBase]:
        return self.arm, self.base

    def true_q(self) -> np.ndarray:
        q = self.start_q.copy()
        q[self._base_idx] = self.base.true_pose()
        q[self._arm_idx] = self.arm.joints
        return q

    def start_truth(self, period: float) -> None:
        """Sample the true q every `period` virtual s (into `truth`) until `stop_truth`."""
        self._sampling = True

        def sample() -> bool:
            if self._sampling:
                self.truth.append((self.clock.now(), self.true_q()))
            return self._sampling
        self.clock.every(period, sample)

    def stop_truth(self) -> None:
        self._sampling = False

    def close(self) -> None:
        self.stop_truth()

    @classmethod
    def for_run(cls, robot: MobileArm, scene: PlanScene, settings: Settings, seed: int = 0,
                sim: SimConfig | None = None, map: str = "perceived") -> VirtualWorld:
        """The world of `run --sim --clock virtual`: as `SimWorld.for_run`, in process."""
        world = cls(robot, scene.start_q, scene.obstacles, scene.target_box,
                    drivers=settings.drivers)
        world.run_camera_for(settings, sim, seed, map)
        world.start_truth(settings.core.filter.dt)
        return world


__all__ = ["VirtualArm", "VirtualBase", "VirtualWorld"]
