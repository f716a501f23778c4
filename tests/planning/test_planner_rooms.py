"""Hard rooms written in the scene format (tests/planning/rooms/*.toml): doors 1.2x and 1.25x
the base's width off the start's grid (one with the arm reaching sideways, which must fold;
one beside the robot, which must turn), an S-shaped detour, a table to pass under, a tilted
beam above the arm, staggered pillars, a 4 x 4 cm goal region. Each comes with a witness path
checked by coal (the room is provably feasible); the simulation must reach every one with no
true collision (coal on every sample of its trajectory)."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from mobile_arm.geometry.box import Box
from mobile_arm.model.robot import MobileArm
from mobile_arm.planning.planner import Goal, PlannerConfig, travel_path
from mobile_arm.planning.scene import Scene, load_scene
from mobile_arm.sim.kinematic import simulate

ROOMS = Path(__file__).parent / "rooms"
WITNESS_CLEARANCE = 0.02  # m: every witness keeps this much (coal) from every obstacle
#: Witness waypoints per room: base x, y, then the base yaw, J1, J2, ... if they move (else
#: as at the start).
WITNESSES = {
    "door_048": [(0, 0), (0.9, 0.037), (2.45, 0.037)],
    "door_050": [(0, 0), (0.9, 0.037), (2.45, 0.037)],
    "arm_sideways": [(0, 0, 0, 1.5708, 0.9, -0.5), (0, 0, 0, 0, 0, 0), (0.9, 0.037, 0, 0, 0, 0),
                     (2.45, 0.037, 0, 0, 0, 0)],
    "turn_door": [(0, 0, 0), (0, 0, np.pi / 2), (0.037, 0.5, np.pi / 2),
                  (0.037, 2.25, np.pi / 2)],
    "detour": [(0, 0), (0.5, 1.11), (1.42, 1.11), (1.42, -0.91), (2.6, -0.91), (3.05, 0)],
    "under_table": [(0, 0), (2.55, 0)],
    "beam": [(0, 0), (2.45, 0)],
    "clutter": [(0, 0), (0.3, 0.39), (1.4, 0.39), (1.4, 0), (2.35, 0), (2.35, 0.41),
                (3.6, 0.41), (3.6, 0)],
    "goal_small": [(0, 0), (0.5, 0.6), (2.033, 0.6), (2.033, 0.337)],
}


def witness(scene: Scene, step: float = 0.005, turn: float = 0.01) -> np.ndarray:
    """(T, 9) the scene's witness path sampled every `step` (m) of the base and `turn` (rad)
    of a joint or less."""
    poses = []
    for w in WITNESSES[scene.name]:
        q = scene.start_q.copy()
        q[:2] = w[:2]
        q[2:len(w)] = w[2:]
        poses.append(q)
    rows = []
    for a, b in itertools.pairwise(poses):
        n = max(1, int(np.ceil(max(np.linalg.norm(b[:2] - a[:2]) / step,
                                   np.abs(b[2:] - a[2:]).max() / turn))))
        rows += [a + (b - a) * t for t in np.linspace(0.0, 1.0, n, endpoint=False)]
    return np.vstack([*rows, poses[-1]])


def coal_clearance(robot: MobileArm, scene: Scene, Q: np.ndarray) -> np.ndarray:
    """(T,) the least coal distance from every body to every obstacle at each q."""
    return np.array([robot.distances(q, scene.obstacles).min() for q in Q])


def inside_workspace(robot: MobileArm, scene: Scene, Q: np.ndarray) -> bool:
    r = robot.edge_radii[:, None]
    lower = scene.lower.copy()
    lower[2] = min(lower[2], 0.0)
    return all(np.all((robot.positions(q) - r >= lower) & (robot.positions(q) + r <= scene.upper))
               for q in Q)


@pytest.fixture(scope="module")
def arm() -> MobileArm:
    return MobileArm.load()


@pytest.mark.parametrize("name", sorted(WITNESSES))
def test_room_has_a_witness_and_is_reached_without_collision(name: str, arm: MobileArm) -> None:
    scene = load_scene(ROOMS / f"{name}.toml")
    assert scene.name == name and scene.goal_region is not None
    W = witness(scene)
    assert np.all(np.abs(np.diff(W, axis=0)) <= 0.01 + 1e-12)
    assert coal_clearance(arm, scene, W).min() >= WITNESS_CLEARANCE
    assert inside_workspace(arm, scene, W)
    assert Goal.from_box(*scene.goal_region).contains(W[-1, :2])
    result = simulate(scene)
    assert result.outcome == "reached", result.reason
    if name == "arm_sideways":  # the arm folded (the 0.52 m it reached across cannot pass)
        np.testing.assert_allclose(result.q_final[3:6], 0.0, atol=0.1)
    if name == "turn_door":  # the base turned a quarter turn (0.57 m long, 0.40 m wide)
        assert abs(abs(result.q_final[2]) - np.pi / 2) < 0.15
    assert result.collisions == 0
    assert coal_clearance(arm, scene, result.trajectory).min() >= 0.0


@pytest.mark.parametrize("name", ["door_048", "under_table", "beam", "goal_small", "turn_door"])
def test_refined_path_keeps_the_waypoint_margin(name: str, arm: MobileArm) -> None:
    """The coarse grid alone (what random rooms are drawn with) finds none of these; the
    refined grid does, every pose `waypoint_margin` clear of every obstacle (coal)."""
    scene = load_scene(ROOMS / f"{name}.toml")
    goal = Goal.from_box(*scene.goal_region)
    args = (arm, scene.start_q, goal, scene.obstacles, scene.lower, scene.upper)
    coarse = travel_path(*args, refine=False)
    assert not coarse.ok and "0.1 m grid" in coarse.reason
    path = travel_path(*args)
    assert path.ok, path.reason
    Q = path.configurations
    assert goal.contains(Q[-1, :2])
    assert np.abs(np.diff(Q[:, :2], axis=0)).max() < 0.02
    turns = np.abs(np.diff(Q[:, 2]))
    assert turns.max() <= np.pi / 32 + 1e-9  # a quarter turn in 16 steps, in place
    assert np.all(np.abs(np.diff(Q[:, :2], axis=0))[turns > 0] == 0)
    assert (abs(Q[-1, 2]) > 1.5) == (name == "turn_door")
    assert coal_clearance(arm, scene, Q).min() >= PlannerConfig().waypoint_margin


def test_a_door_narrower_than_the_base_is_refused_with_the_reason(arm: MobileArm) -> None:
    scene = load_scene(ROOMS / "door_048.toml")
    shift = np.array([0.0, 0.05, 0.0])  # each wall 5 cm into the door: 0.38 m
    low, high = scene.obstacles
    walls = [Box(low.center + shift, low.half_sizes), Box(high.center - shift, high.half_sizes)]
    path = travel_path(arm, scene.start_q, Goal.from_box(*scene.goal_region), walls,
                       scene.lower, scene.upper)
    assert not path.ok
    assert "no collision-free path" in path.reason and "0.015 m grid" in path.reason
    assert "0.1 m grid with the regions' full clearance" in path.reason
    assert "arm folded" not in path.reason  # it is folded at the start


def test_a_frontier_path_goes_through_a_narrow_door(arm: MobileArm) -> None:
    """The goal beyond the 0.48 m door lies in space not observed free: the coarse grid has
    no path, not even a frontier one (its clearance closes the door); the refined grid's
    frontier path passes the door."""
    scene = load_scene(ROOMS / "door_048.toml")
    goal = Goal.from_box(*scene.goal_region)
    unknown = (Box(np.array([2.6, 0.0, 0.5]), np.array([0.5, 1.0, 0.7])),)  # x from 2.1 on
    args = (arm, scene.start_q, goal, scene.obstacles, scene.lower, scene.upper)
    coarse = travel_path(*args, unknown=unknown, refine=False)
    assert not coarse.ok
    path = travel_path(*args, unknown=unknown)
    assert path.ok and path.frontier and path.configurations[-1, 0] > 1.6
    assert coal_clearance(arm, scene, path.configurations).min() >= PlannerConfig().waypoint_margin


def test_a_narrow_door_beats_a_frontier_path(arm: MobileArm) -> None:
    """Two ways to the goal: a 0.48 m door and a wide opening behind which the space is not
    observed free. The coarse grid finds only the frontier path toward the opening; the
    refined grid's path through the door reaches the goal, and is the one returned."""
    scene = load_scene(ROOMS / "door_048.toml")
    goal = Goal.from_box(*scene.goal_region)
    upper = scene.upper + np.array([0, 1.0, 0])  # the far wall opens from y = 1.0 to 2.0
    unknown = (Box(np.array([2.2, 1.5, 0.5]), np.array([0.9, 0.5, 0.7])),)
    args = (arm, scene.start_q, goal, scene.obstacles, scene.lower, upper)
    coarse = travel_path(*args, unknown=unknown, refine=False)
    assert coarse.ok and coarse.frontier
    path = travel_path(*args, unknown=unknown)
    assert path.ok and not path.frontier and goal.contains(path.configurations[-1, :2])


def test_tilted_boxes_are_separated_exactly_and_soundly(arm: MobileArm) -> None:
    """The refined grid's test of a tilted box (3-D separating axes against the box around the
    robot's bodies in its height range): every pose it calls free is free by coal, and it
    frees poses under a tilted beam whose bounding box covers the robot's height."""
    from mobile_arm.planning.planner import _Body, _bounds, _Clearance

    rng = np.random.default_rng(3)
    q = arm.neutral()
    body = _Body(arm, 3)
    parts = body.parts(q)
    center, half, _, _ = _bounds(parts)
    axes = [np.linspace(-0.8, 0.8, 17), np.linspace(-0.8, 0.8, 17), np.array([0.4])]
    lower, upper = np.array([-5.0, -5.0, -0.01]), np.array([5.0, 5.0, 2.0])
    sat = _Clearance(axes, center, half, parts, 0.0, lower, upper, exact=True)
    counts = np.zeros(2, dtype=int)
    for _ in range(12):
        angles = rng.uniform(-0.6, 0.6, 3)
        c, s = np.cos(angles), np.sin(angles)
        R = (np.array([[1, 0, 0], [0, c[0], -s[0]], [0, s[0], c[0]]])
             @ np.array([[c[1], 0, s[1]], [0, 1, 0], [-s[1], 0, c[1]]])
             @ np.array([[c[2], -s[2], 0], [s[2], c[2], 0], [0, 0, 1]]))
        box = Box(np.r_[rng.uniform(-0.3, 0.3, 2), rng.uniform(0.3, 0.9)],
                  np.r_[rng.uniform(0.05, 0.6, 2), rng.uniform(0.02, 0.1)], R)
        free = sat.free([box], 0.0, 0.0)[..., 0]
        counts += [free.sum(), (~free).sum()]
        for i, j in zip(*np.nonzero(free), strict=True):
            pose = q.copy()
            pose[:3] = axes[0][i], axes[1][j], 0.4
            assert arm.distances(pose, [box]).min() > -1e-9
    assert counts.min() > 100  # both free and blocked poses were tested
    beam = load_scene(ROOMS / "beam.toml").obstacles[0]
    assert beam.corners()[:, 2].min() < 0.49  # the bounding box reaches the arm's height
    lifted = Box(beam.center - [1.5, 0, 0], beam.half_sizes, beam.rotation)  # over the grid
    assert sat.free([lifted], 0.015, 0.015).all()


def test_a_narrow_door_in_a_large_room(arm: MobileArm) -> None:
    """The 0.48 m door in a 7 m x 5 m room: the coarse grid's step grows with the room, the
    refined grid's stays fine enough (at most `FINE_NODES` nodes); every pose clear by coal."""
    lower, upper = np.array([-2.0, -2.5, -0.01]), np.array([5.0, 2.5, 1.2])
    walls = [Box(np.array([1.5, (a + b) / 2, 0.5]), np.array([0.05, (b - a) / 2, 0.5]))
             for a, b in ((lower[1], 0.037 - 0.24), (0.037 + 0.24, upper[1]))]
    goal = Goal.from_box([2.2, -0.3], [2.7, 0.3])
    path = travel_path(arm, arm.neutral(), goal, walls, lower, upper)
    assert path.ok, path.reason
    clear = min(arm.distances(q, walls).min() for q in path.configurations)
    assert clear >= PlannerConfig().waypoint_margin
