"""The daemon's off-thread `Replanner` on a virtual clock: its build times are streamed into
bounded memory (an 8-hour run replans thousands of times); the daemon's measured velocity its
corridors are adopted at."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from mobile_arm.model.robot import MobileArm
from mobile_arm.model.urdf import BASE_JOINTS
from mobile_arm.runtime.daemon import REPLAN_PERIOD, Daemon, Replanner
from mobile_arm.runtime.timebase import VirtualClock
from mobile_arm.stats import Quantiles


class Corridors:
    """A `MapController` stand-in whose replan returns the number of replans so far."""

    deferred = rebuild_wanted = False
    corridor: Any = None
    index = 0

    def __init__(self) -> None:
        self.replans = 0

    def replan(self, *args: Any) -> int:
        self.replans += 1
        return self.replans


def test_replan_build_times_are_streamed_in_bounded_memory(robot: MobileArm) -> None:
    clock, controller = VirtualClock(), Corridors()
    replanner = Replanner(controller, robot, clock)  # type: ignore[arg-type]
    n = 2 * Quantiles().capacity
    for _ in range(n):
        replanner.request(robot.neutral(), (), ())
        clock.sleep(REPLAN_PERIOD)
    assert controller.replans == n and replanner.take() == n
    builds = replanner.builds_ms
    assert isinstance(builds, Quantiles) and builds.count == n
    assert set(builds.summary()) == {"median", "p99"} and builds.summary()["median"] is not None
    assert builds._values is None  # past its capacity: a histogram, not every value


def test_the_velocity_adopt_is_given_is_the_last_two_states_rate(robot: MobileArm) -> None:
    """`Daemon._velocity`: (q − q_last) / dt with the yaw's change wrapped (a turn across ±π
    is a small rate, not 2π/dt); 0 when no time passed."""
    d = SimpleNamespace(robot=robot, _base_idx=np.array([robot.index(n) for n in BASE_JOINTS]))
    yaw = robot.index("base_yaw")
    q0, q1 = robot.neutral(), robot.neutral()
    q0[yaw], q1[yaw] = np.pi - 0.01, -np.pi + 0.01
    q1[0], q1[4] = 0.01, -0.02
    v = Daemon._velocity(d, q1, 1.02, (1.0, q0))
    expected = np.zeros(robot.nv)
    expected[0], expected[4], expected[yaw] = 0.5, -1.0, 1.0
    np.testing.assert_allclose(v, expected, atol=1e-9)
    np.testing.assert_array_equal(Daemon._velocity(d, q1, 1.0, (1.0, q0)), np.zeros(robot.nv))
