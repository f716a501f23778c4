"""The daemon's state read: the jump check judges each coordinate over the time between its
two measurements (the arm's status lines arrive every `status_period`, 0.1 s by default, and
a tick reads the latest one)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest

from drivers.contracts import ArmState, ArmStatus, BaseFeedback, Pose2D
from mobile_arm.model.robot import MobileArm
from mobile_arm.runtime.daemon import Daemon, Mission
from mobile_arm.runtime.states import Fault
from tests.reference.daemon import settings


@dataclass
class Arm:
    """The arm driver's latest status line: J1 at `j1` rad, arrived at `stamp` s."""

    j1: float = 0.0
    stamp: float = 0.0

    @property
    def latest_status(self) -> ArmStatus:
        joints = np.array([self.j1, 0, 0, 0, 0, 0], dtype=float)
        return ArmStatus(ArmState.RUN, joints, 0.0, np.zeros(6), 0, 0, True, self.stamp)


@dataclass
class Base:
    """A base standing still, its feedback always fresh."""

    now: list[float]

    def feedback(self) -> BaseFeedback:
        return BaseFeedback(False, np.zeros(3), np.zeros(3), np.zeros(3), 12.0, self.now[0])

    def odometry(self) -> Pose2D:
        return Pose2D(0.0, 0.0, 0.0)


def daemon(robot: MobileArm, now: list[float]) -> Daemon:
    d = Daemon(replace(settings(), daemon=replace(settings().daemon, state_jump=0.05)), robot,
               Mission(np.zeros(3), lambda obs, target: None), lambda: (None, None),
               None,  # type: ignore[arg-type]  (no camera: only the state is read)
               clock=lambda: now[0])
    d.base = Base(now)
    return d


def test_a_fresh_status_after_a_stale_one_is_no_jump(robot: MobileArm) -> None:
    """J1 at full speed; a tick reads a status line 0.1 s old, the next tick 1 ms later a
    fresh one: J1 moved v_max · 0.1 s between the two measurements (0.052 rad). It used to
    be judged over the 1 ms between the reads: a "state" fault, stopping a sound run."""
    v = robot.velocity_limit[robot.index("J1")]
    now = [10.0]
    d = daemon(robot, now)
    d.arm = Arm(0.0, stamp=9.9)
    d.read_state(query=False)
    now[0] += 0.001
    d.arm = Arm(v * 0.101, stamp=now[0])
    q = d.read_state(query=False)
    assert q[robot.index("J1")] == pytest.approx(v * 0.101)


def test_a_jump_between_two_measurements_is_a_fault(robot: MobileArm) -> None:
    now = [10.0]
    d = daemon(robot, now)
    d.arm = Arm(0.0, stamp=9.99)
    d.read_state(query=False)
    now[0] += 0.02
    d.arm = Arm(0.2, stamp=now[0])  # 0.2 rad in 0.03 s: far beyond 2 v_max dt + 0.05
    with pytest.raises(Fault, match=r"joint1 jumped 0\.2000 in 0\.030 s"):
        d.read_state(query=False)
    d.arm = Arm(0.06, stamp=9.99)  # the same line again, a different J1: no time between
    with pytest.raises(Fault, match=r"joint1 jumped 0\.0600 in 0\.000 s"):
        d.read_state(query=False)
