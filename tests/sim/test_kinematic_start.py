"""`min_clearance_m` covers the start pose: a run that begins next to a box and drives away
reports the start's clearance (coal), and so does a run that ends before its first tick."""

from __future__ import annotations

import numpy as np

from mobile_arm.planning.scene import scene_from_dict
from mobile_arm.sim.kinematic import simulate

ROOM = {
    "workspace": {"lower": [-0.6, -1.0, -0.01], "upper": [3.0, 1.0, 1.2]},
    "goal": {"region": {"lower": [2.0, -0.3], "upper": [2.5, 0.3]}},
    # 3 cm behind the base (its back face is at x = -0.21): the nearest the run ever comes
    "obstacles": [{"center": [-0.34, 0.0, 0.3], "half_sizes": [0.1, 0.3, 0.3]}],
}


def test_min_clearance_includes_the_start_pose() -> None:
    scene = scene_from_dict(ROOM)
    robot = scene.robot()
    start = robot.clearance(scene.start_q, scene.obstacles)
    assert 0.02 < start < 0.04
    r = simulate(scene)
    assert r.outcome == "reached", r.reason
    assert r.clearance.min() > start  # every tick after the start is farther from the box
    np.testing.assert_allclose(r.min_clearance_m, start, atol=1e-12)
    assert r.to_json()["min_clearance_m"] == r.min_clearance_m


def test_min_clearance_of_a_run_that_ends_at_the_start() -> None:
    blocked = dict(ROOM, obstacles=[*ROOM["obstacles"],
                                    {"center": [1.5, 0.0, 0.5], "half_sizes": [0.1, 1.0, 0.5]}])
    scene = scene_from_dict(blocked)
    r = simulate(scene)
    assert r.outcome == "no_corridor" and r.ticks == 0
    start = scene.robot().clearance(scene.start_q, scene.obstacles)
    np.testing.assert_allclose(r.to_json()["min_clearance_m"], start, atol=1e-12)
