"""Goal, travel path, safe sets and corridor, checked independently: coal distances along the
path, quadprog distances between each safe set and each obstacle, the shared robot pose of
consecutive regions, and the per-tick planner's outcomes."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import quadprog

from mobile_arm.config import Config, ConfigError
from mobile_arm.geometry.box import Box
from mobile_arm.model.robot import MobileArm
from mobile_arm.planning.planner import Goal, PlannerConfig, ReachAvoidPlanner, travel_path
from mobile_arm.planning.scene import ROOM_GOAL, ROOM_LOWER, ROOM_UPPER, maze_scene, random_room
from mobile_arm.runtime.daemon import Replanner
from mobile_arm.safety.safe_sets import Polytope


@pytest.fixture(scope="module")
def arm() -> MobileArm:
    return MobileArm.load()


def polytope_box_distance(S: Polytope, box: Box) -> float:
    """min ‖x − y‖ over x ∈ S, y ∈ box, by quadprog (independent of daqp and of the planner)."""
    n = 3
    B = box.to_3d(-10.0, 10.0)
    # y = c + R z, |z| ≤ h: variables (x, z).
    G = np.block([[np.eye(n), -B.rotation], [-B.rotation.T, np.eye(n)]]) + 1e-9 * np.eye(2 * n)
    a = np.concatenate([-B.center, B.rotation.T @ B.center])
    # quadprog: min ½ vᵀGv − aᵀv s.t. Cᵀ v ≥ b.
    C = np.vstack([np.hstack([-S.A, np.zeros((len(S.b), n))]),
                   np.hstack([np.zeros((n, n)), -np.eye(n)]),
                   np.hstack([np.zeros((n, n)), np.eye(n)])])
    lb = np.concatenate([-S.b, -B.half_sizes, -B.half_sizes])
    v = quadprog.solve_qp(G, a, C.T, lb)[0]
    x, y = v[:n], B.center + B.rotation @ v[n:]
    return float(np.linalg.norm(x - y))


def test_goal() -> None:
    g = Goal.from_box([1, 2], [3, 4])
    assert g.contains([2, 3]) and not g.contains([0, 3])
    assert g.contains(np.array([[2, 3], [3.5, 3]])).tolist() == [True, False]
    assert not g.contains([1.02, 3], margin=0.05)
    with pytest.raises(ValueError, match="lower < upper"):
        Goal.from_box([1, 2], [0, 4])
    with pytest.raises(ValueError, match="finite"):
        Goal(np.array([[1.0, 0], [0, 1], [-1, -1]]), np.array([1, np.nan, 1]))


def test_planner_config(tmp_path: Path) -> None:
    p = tmp_path / "c.toml"
    p.write_text("[planner]\nk_p = 3.0\nmax_replans = 1\n")
    cfg = PlannerConfig.load(p)
    assert cfg.k_p == 3.0 and cfg.max_replans == 1
    for text, key in (("k_p = -1.0", "planner.k_p"), ("switch_margin = 0.5", "switch_margin"),
                      ("speed = 1.0", "speed"), ("max_replans = 1.5", "max_replans"),
                      # implausible values (config --check said ok; 1e-9 ran silently coarser)
                      ("grid_step = 1e-9", r"planner\.grid_step = 1e-09: expected value\(s\) in "
                                           r"\[0\.01, 1\] m"),
                      ("grid_step = 0.001", "planner.grid_step"),
                      ("margin = 1e10", r"planner\.margin = 10000000000\.0: expected "
                                        r"value\(s\) in \[0, 0\.5\] m"),
                      ("frontier_time = 1e9", "planner.frontier_time")):
        p.write_text(f"[planner]\n{text}\n")
        with pytest.raises(ConfigError, match=key):
            PlannerConfig.load(p)
    p.write_text("[planner]\nlookahead = 0.0\n")
    planner = ReachAvoidPlanner(maze_scene(1.0).robot(), Goal.from_box([8, 8], [9, 9]),
                                [0, 0], [10, 10], Config.load(p))
    assert planner.cfg.lookahead == 0.0


def test_travel_path_is_collision_free(arm: MobileArm) -> None:
    goal = Goal.from_box(*ROOM_GOAL)
    cfg = PlannerConfig()
    for seed in range(4):
        room = random_room(seed)
        path = travel_path(arm, room.start_q, goal, room.obstacles, ROOM_LOWER, ROOM_UPPER)
        assert path.ok, path.reason
        Q = path.configurations
        np.testing.assert_array_equal(Q[0], room.start_q)
        assert goal.contains(Q[-1, :2], cfg.goal_margin)
        np.testing.assert_array_equal(Q[:, 2:], np.repeat(room.start_q[None, 2:], len(Q), 0))
        steps = np.abs(np.diff(Q[:, :2], axis=0)).max(axis=1)
        assert steps.max() <= cfg.grid_step + 1e-9
        clear = min(arm.distances(q, room.obstacles).min() for q in Q[1:])
        assert clear >= cfg.margin


def test_travel_path_failures(arm: MobileArm) -> None:
    q = arm.neutral()
    goal = Goal.from_box(*ROOM_GOAL)
    blocker = Box([2.9, 1.9, 0.3], [0.6, 0.6, 0.3])
    path = travel_path(arm, q, goal, [blocker], ROOM_LOWER, ROOM_UPPER)
    assert not path.ok and "goal region is blocked" in path.reason
    wall = Box([1.5, 1.0, 0.5], [0.1, 2.0, 0.5])
    path = travel_path(arm, q, goal, [wall], ROOM_LOWER, ROOM_UPPER)
    assert not path.ok and "no collision-free path" in path.reason
    low = ROOM_UPPER.copy()
    low[2] = 0.3
    path = travel_path(arm, q, goal, [], ROOM_LOWER, low)
    assert not path.ok and "does not fit" in path.reason


def corridor_of(scene, robot):
    planner = ReachAvoidPlanner(robot, Goal.from_box(*scene.goal_region), scene.lower,
                                scene.upper)
    planner.update_obstacles(scene.obstacles)
    q = scene.start_q[scene.model_indices(robot)]
    return planner, planner.build(q)


@pytest.mark.parametrize("which", ["room-0", "room-3", "room-5", "maze"])
def test_corridor_regions_are_free_and_share_a_pose(which: str) -> None:
    scene = maze_scene(1.8) if which == "maze" else random_room(int(which[-1]), "4")
    robot = scene.robot()
    planner, corridor = corridor_of(scene, robot)
    assert corridor.regions, corridor.reason
    radii = robot.edge_radii
    for i, c in enumerate(corridor.regions):
        for box in scene.obstacles:
            assert polytope_box_distance(c.safe_set, box) >= -1e-7
        P = corridor.points[c.exit]
        assert c.safe_set.barrier_values(P, radii).min() >= planner.cfg.margin - 1e-9
        if i + 1 < len(corridor.regions):
            nxt = corridor.regions[i + 1].safe_set
            assert nxt.barrier_values(P, radii).min() >= planner.cfg.margin - 1e-9
            assert corridor.regions[i + 1].exit > c.exit
    assert corridor.regions[-1].exit == len(corridor.path) - 1
    start = robot.positions(scene.start_q[scene.model_indices(robot)])
    assert corridor.regions[0].safe_set.barrier_values(start, radii).min() >= 0


def test_step_outcomes(arm: MobileArm) -> None:
    room = random_room(2)
    planner = ReachAvoidPlanner(arm, Goal.from_box(*ROOM_GOAL), ROOM_LOWER, ROOM_UPPER)
    planner.update_obstacles(room.obstacles)
    step = planner.step(room.start_q)
    assert not step.done and step.u_nominal.shape == (arm.nv,)
    assert np.all(np.abs(step.u_nominal) <= arm.velocity_limit + 1e-12)
    assert step.safe_set.contains(arm.edge_points(room.start_q)).all()
    corridor = planner.corridor
    planner.update_obstacles(list(room.obstacles))  # same boxes: no rebuild
    planner.step(room.start_q)
    assert planner.corridor is corridor
    at_goal = room.start_q.copy()
    at_goal[:2] = (ROOM_GOAL[0] + ROOM_GOAL[1]) / 2
    planner.update_obstacles(room.obstacles[:-1])  # changed: rebuilt from where the robot is
    step = planner.step(at_goal)
    assert planner.corridor is not corridor
    assert step.done and step.outcome == "reached"


def test_no_corridor_when_walled_off(arm: MobileArm) -> None:
    planner = ReachAvoidPlanner(arm, Goal.from_box(*ROOM_GOAL), ROOM_LOWER, ROOM_UPPER)
    planner.update_obstacles([Box([1.5, 1.0, 0.5], [0.1, 2.0, 0.5])])
    step = planner.step(arm.neutral())
    assert step.done and step.outcome == "no_corridor" and "no collision-free path" in step.reason
    with pytest.raises(ValueError, match="3-D"):
        planner.update_obstacles([Box([1.0, 1.0], [0.1, 0.1])])
    with pytest.raises(ValueError, match="finite"):
        planner.step(np.full(arm.nq, np.nan))


def test_map_change_held_while_the_current_set_is_valid(arm: MobileArm) -> None:
    """No stop-and-go: a box far from the robot leaves its current safe set valid (quadprog
    distance > 0), is held without a rebuild, and the replanner keeps the corridor when all its
    remaining sets miss the box (else builds one, switched in by adopt from where the robot
    is); a box in the current set invalidates it; the robot switches to no region the new map
    has not been checked against until a corridor is adopted."""
    room = random_room(2)
    planner = ReachAvoidPlanner(arm, Goal.from_box(*ROOM_GOAL), ROOM_LOWER, ROOM_UPPER)
    planner.update_obstacles(room.obstacles)
    q = room.start_q
    planner.step(q)
    corridor = planner.corridor
    current = corridor.regions[planner.index].safe_set
    far = Box(np.array([ROOM_UPPER[0] - 0.1, ROOM_LOWER[1] + 0.1, 0.3]), np.full(3, 0.05))
    assert planner.current_set_clear((*room.obstacles, far))
    assert polytope_box_distance(current, far) > 1e-6
    planner.hold((*room.obstacles, far))
    step = planner.step(q)
    assert planner.corridor is corridor and step.safe_set is current and not step.done
    assert planner._limit == planner.index
    kept = all(polytope_box_distance(r.safe_set, far) > 1e-6 for r in corridor.regions)
    replanner = Replanner(planner, arm)
    replanner.request(q, (*room.obstacles, far), ())
    for _ in range(500):
        new = replanner.take()
        if new is not None:
            break
        time.sleep(0.01)
    assert new is not None and (new is corridor) == kept
    assert planner.adopt(new, q) and planner._limit is None
    inside = Box(arm.edge_points(q)[0], np.full(3, 0.02))
    assert not planner.current_set_clear((*room.obstacles, inside))


def test_frontier_look_turns_the_base_beyond_j1_and_sweeps(arm: MobileArm) -> None:
    """A goal behind the robot (180° off its heading, beyond J1's ±100°): the look turned J1
    only and the camera never faced it. Now the base yaw turns the rest of the way (the travel
    posture taking the heading), and once the camera faces a bearing the next of the sweep
    follows."""
    planner = ReachAvoidPlanner(arm, Goal.from_box([-2.2, -0.2], [-1.8, 0.2]),
                                np.array([-3.0, -3.0, -0.01]), np.array([3.0, 3.0, 1.2]))
    q = arm.neutral()
    planner.posture = q.copy()
    j1, yaw = arm.index("joint1"), arm.index("base_yaw")
    u = planner._look(q)
    assert u[j1] < 0 and u[yaw] < 0  # J1 to its limit, the base the rest of the way
    q2 = q.copy()
    q2[j1], q2[yaw] = arm.lower[j1], -0.3
    planner._look(q2)
    assert planner.posture[yaw] == -0.3  # travels on with the new heading
    q3 = q.copy()  # facing the goal: J1 at 0, the base turned round
    q3[yaw] = np.pi
    assert np.allclose(planner._look(q3), 0.0) and planner._sweep == 1
    u = planner._look(q3)  # the next bearing of the sweep: 0.6 rad to the left
    assert u[j1] > 0 and u[yaw] == 0.0


def test_region_radius_shrinks_for_a_hull_near_a_box(arm: MobileArm) -> None:
    """A region's seeds (the robot where it is, or path poses through a narrow passage) each
    15 cm from a box whose face comes 3.5 cm from their hull: IRIS with radius ρ refuses it
    (the run ended no_corridor); the first region, or any on a refined path, shrinks its
    radius."""
    from mobile_arm.errors import NoRegionError

    planner = ReachAvoidPlanner(arm, Goal.from_box([1.0, 1.0], [1.2, 1.2]),
                                np.array([-1.0, -1.0, -0.01]), np.array([2.0, 2.0, 1.2]))
    seeds = np.array([[0.0, 0.0, 0.3], [0.4, 0.0, 0.3]])
    box = Box(np.array([0.2, 0.135, 0.3]), np.array([0.05, 0.1, 0.05]))
    assert 0.035 < planner.rho < float(np.min(box.distance(seeds)))
    with pytest.raises(NoRegionError):
        planner._region((box,), seeds, shrink=False)  # a coarse path's later region
    region = planner._region((box,), seeds, shrink=True)
    assert region.contains(seeds).all()


def test_a_moving_robot_adopts_a_corridor_only_if_it_can_enter_its_first_set(
        arm: MobileArm) -> None:
    """A replanned corridor is switched in when every edge point is inside its first safe set
    by the filter's margin at q and at q + q̇/γ (the motion meets the set's barrier rows): at
    rest or moving slowly, yes; moving fast toward a face, no (it was yes: a base ramping its
    speed down then coasted out of the set, a fault)."""
    room = random_room(2)
    goal = Goal.from_box(*ROOM_GOAL)
    q = room.start_q

    def fresh() -> ReachAvoidPlanner:
        p = ReachAvoidPlanner(arm, goal, ROOM_LOWER, ROOM_UPPER)
        p.update_obstacles(room.obstacles)
        return p

    corridor = fresh().build(q)
    S = corridor.regions[0].safe_set
    planner = fresh()
    fast = np.zeros(arm.nv)
    fast[0] = 2.0 * planner.gamma  # m/s: q + q̇/γ is the base 2 m further along x
    ahead = arm.positions(q + fast / planner.gamma)
    assert S.barrier_values(ahead, arm.edge_radii).min() < 0  # out of the set there
    assert planner.enters(S, q) and planner.enters(S, q, np.zeros(arm.nv))
    assert planner.enters(S, q, fast * 1e-4)  # 2 mm/s
    assert not planner.enters(S, q, fast)
    assert planner.adopt(corridor, q, fast) is False and planner.corridor is None
    assert planner.adopt(corridor, q, fast * 1e-4) is True and planner.corridor is corridor
