"""The daemon on simulated hardware, judged on the true world: a tall box beside the path that
the forward-looking camera cannot see from the start (the daemon used to drive through it,
treating unseen space as free), and every safe set the daemon used inside the space observed
free at the time (checked by sampling against the free-space grid, independent of the boxes
the planner got)."""

from __future__ import annotations

import io
from dataclasses import replace
from typing import Any

import numpy as np

from mobile_arm.geometry.box import Box
from mobile_arm.geometry.polytope import polytope_vertices
from mobile_arm.model.robot import MobileArm
from mobile_arm.planning.scene import Scene
from mobile_arm.runtime.config import load_settings
from mobile_arm.runtime.daemon import Daemon, MapSnapshot
from mobile_arm.runtime.launch import connect
from mobile_arm.runtime.mission import scene_mission
from mobile_arm.runtime.states import EventLog
from mobile_arm.sim.world import SimWorld
from tests.reference.daemon import DRIVERS

NAMED = {"reached", "no_corridor", "stalled", "unreachable"}


def side_box_room() -> Scene:
    """The goal up and to the left; a tall box stands on the straight way there, 73° off the
    camera's axis at the start (its field of view is ±35°)."""
    return Scene("mobile_arm", ("J1", "J2", "J3", "J4", "J5", "J6"), 0.0,
                 np.array([-0.6, -0.6, -0.01]), np.array([1.6, 2.6, 1.2]), np.zeros(9),
                 (np.array([0.6, 1.8]), np.array([1.0, 2.2])), None,
                 (Box(np.array([0.35, 1.0, 0.4]), np.array([0.2, 0.12, 0.4])),),
                 name="side-box")


def _run(robot: MobileArm, scene: Scene) -> tuple[Daemon, dict[str, Any], list[Any]]:
    """The daemon's run in `scene` (watchdogs and the drivers' stall timeouts relaxed for a
    shared machine, as `tests.reference.daemon`: an unacknowledged line for 0.25 s faulted a
    run under load), the true trajectory's safety report, and (safe set, map snapshot in
    force) for every set used."""
    settings = load_settings()
    settings = replace(settings, daemon=replace(settings.daemon, overrun=20.0,
                                                perception_timeout=2.0, state_timeout=0.5),
                       drivers=replace(settings.drivers, ack_timeout=DRIVERS.ack_timeout,
                                       feedback_timeout=DRIVERS.feedback_timeout))
    mission = scene_mission(robot, scene, settings, grasp=False)
    world = SimWorld.for_run(robot, scene, settings, seed=0)
    daemon = Daemon(settings, robot, mission, lambda: connect(robot, settings, *world.ports),
                    world.camera_spec, truth=world.camera_pose, log=EventLog(io.StringIO()))
    in_force: list[MapSnapshot] = []
    used: list[tuple[Any, MapSnapshot]] = []
    plan_map, filter_ = daemon._map, daemon.filter.filter

    def mapped(snap: MapSnapshot) -> Any:
        in_force.append(snap)
        return plan_map(snap)

    def filtered(q: np.ndarray, u: np.ndarray, safe_set: Any) -> Any:
        if safe_set is not None and (not used or used[-1][0] is not safe_set
                                     or used[-1][1] is not in_force[-1]):
            used.append((safe_set, in_force[-1]))
        return filter_(q, u, safe_set)

    daemon._map = mapped  # type: ignore[method-assign]
    daemon.filter.filter = filtered  # type: ignore[method-assign]
    try:
        daemon.run(handle_signals=False)
        report = world.safety_report()
    finally:
        world.close()
    return daemon, report, used


def _outside_free(safe_set: Any, snap: MapSnapshot, rng: np.random.Generator) -> int:
    """How many of 4000 points sampled in the safe set lie, above the floor, outside the
    lowest observed-free run of their voxel column (`FreeSpace.runs`)."""
    space = snap.free_space
    V = polytope_vertices(safe_set.A, safe_set.b)
    pts = rng.uniform(V.min(axis=0), V.max(axis=0), size=(20000, 3))
    pts = pts[np.all(pts @ safe_set.A.T <= safe_set.b, axis=1)][:4000]
    g = space.grid
    pts = pts[pts[:, 2] >= g.lower[2]]  # below the floor: the floor carries the robot
    ijk, inside = g.index(pts)
    lo, hi = space.runs()
    i, j, k = ijk[inside].T
    return int(np.sum(~inside) + np.sum((k < lo[i, j]) | (k >= hi[i, j])))


def test_box_beside_the_path_is_not_driven_into(robot: MobileArm) -> None:
    """The daemon used to drive through the unseen box (68 samples in collision, exit 0).
    Now: no true collision (coal on the simulators' state), a named outcome, the exit status
    saying whether it arrived, and no safe set it used reaching into unobserved space."""
    daemon, report, used = _run(robot, side_box_room())
    assert report["samples"] > 100 and report["collisions"] == 0, report
    assert report["min_clearance_m"] > 0.02
    summary = daemon.summary()
    assert summary["outcome"] in NAMED, summary["reason"]
    assert (summary["exit_code"] == 0) == (summary["outcome"] == "reached")
    assert summary["state"] == "done", summary  # a named outcome is no fault, whatever it is
    assert len(used) >= 2 and all(snap.free_space is not None for _, snap in used)
    rng = np.random.default_rng(0)
    assert [_outside_free(S, snap, rng) for S, snap in used] == [0] * len(used)
