"""The daemon on simulated hardware through real pyserial: a nominal run and its log."""

from __future__ import annotations

import json

import numpy as np

from mobile_arm.exit_codes import ExitCode
from tests.reference.daemon import rig_factory  # noqa: F401  (fixture)


def test_nominal_run_reaches_goal_with_state_from_hardware(rig_factory) -> None:
    rig = rig_factory()
    code = rig.daemon.run()
    lines = [json.loads(x) for x in rig.out.getvalue().splitlines()]
    states = [(x["from"], x["to"]) for x in lines if x["event"] == "state"]
    assert states == [("start", "connect"), ("connect", "home"), ("home", "perceive"),
                      ("perceive", "navigate"), ("navigate", "done")], lines
    assert code == ExitCode.DONE
    true_q = rig.world.true_q()
    assert np.linalg.norm(true_q[:2] - [0.0, 0.35]) < 0.05, true_q
    summary = lines[-1]
    assert summary["event"] == "summary" and summary["state"] == "done"
    assert summary["ticks"] > 10
    # the room's one box, seen as one: a count in a message has its noun in the right number
    # (it said "1 obstacles in the map")
    assert [x["reason"] for x in lines if x["event"] == "state" and x["to"] == "navigate"] == [
        "1 obstacle in the map"]


def test_navigator_built_while_the_loop_ticks_braked(rig_factory) -> None:
    """Building the navigator (the goal region, the planner: seconds in a cluttered room) used
    to run on the control thread: no state read for its whole duration, then stale-data faults
    under load. Now the loop ticks on braked while it is built."""
    import time
    from dataclasses import replace

    rig = rig_factory()
    daemon = rig.daemon
    reads: list[float] = []
    built: list[float] = []
    read_state = daemon.read_state

    def timed(query: bool = True) -> np.ndarray:
        reads.append(time.monotonic())
        return read_state(query)

    def slow(obstacles, target):  # type: ignore[no-untyped-def]
        built.append(time.monotonic())
        time.sleep(0.6)
        built.append(time.monotonic())
        return rig.controller

    daemon.read_state = timed  # type: ignore[method-assign]
    daemon.mission = replace(daemon.mission, navigator=slow)
    assert daemon.run() == ExitCode.DONE
    during = [t for t in reads if built[0] <= t <= built[1]]
    assert len(during) >= 10, (len(during), built)  # 20 ms period: ~30 ticks in 0.6 s
    gaps = np.diff([built[0], *during, built[1]])
    assert gaps.max() < 0.15, gaps.max()
