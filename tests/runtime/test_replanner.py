"""The daemon's off-thread `Replanner` on a virtual clock: its build times are streamed into
bounded memory (an 8-hour run replans thousands of times)."""

from __future__ import annotations

from typing import Any

from mobile_arm.model.robot import MobileArm
from mobile_arm.runtime.daemon import REPLAN_PERIOD, Replanner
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
