"""Adversarial review of issue 9 (reach-avoid): every finding kept as a regression test.

The scenes here are written from the README's scene format alone and run through the CLI; the
checker recomputes the clearance from the CSV with its own DH product (dh.py's table, not the
library's FK), its own link capsules and boxes, and coal.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mobile_arm.cli import main


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def _column(chunks, path: str, component: str) -> dict[int, np.ndarray]:
    """{tick: value} of one component of one entity over every chunk of a recording."""
    rows: dict[int, np.ndarray] = {}
    for c in chunks:
        if c.entity_path != path:
            continue
        batch = c.to_record_batch()
        for t, v in zip(batch.column("tick").to_pylist(), batch.column(component).to_pylist(),
                        strict=True):
            rows[int(t)] = np.asarray(v, dtype=float)
    return rows


def test_recorded_margins_belong_to_the_recorded_pose(tmp_path: Path) -> None:
    """Regression: the recording showed q after the step with the margins from before it (edge
    colours and inspect's "where" were one tick off). At every tick the recorded edge points must
    be the trajectory's pose of that tick and the recorded margins that pose's margins."""
    from rerun.chunk import RrdReader

    from mobile_arm.planning.scene import random_room
    from mobile_arm.recording import Recorder
    from mobile_arm.sim.kinematic import simulate

    room = random_room(1)
    path = tmp_path / "run.rrd"
    with Recorder(path) as rec:
        r = simulate(room, recorder=rec, max_ticks=15)
    chunks = list(RrdReader(str(path)).stream().to_chunks())
    points = _column(chunks, "/world/robot/edge_points", "Points3D:positions")
    margins = _column(chunks, "/control/margin/J1", "Scalars:scalars")
    robot = room.robot()
    idx = room.model_indices(robot)
    j1 = robot.edge_names.index("J1")
    assert len(margins) == r.ticks
    for tick, m in margins.items():
        np.testing.assert_allclose(points[tick], robot.positions(r.trajectory[tick][idx]),
                                   atol=1e-5)
        assert m[0] == pytest.approx(r.margins[tick, j1], abs=1e-9)
    # the pose after the last step is recorded too
    np.testing.assert_allclose(points[r.ticks], robot.positions(r.trajectory[r.ticks][idx]),
                               atol=1e-5)


def test_sim_cli_module_builds_its_parser_with_the_standard_library_only() -> None:
    """Regression: register() imported mobile_arm.recording (numpy) to add --record/--live."""
    code = ("import argparse, sys; import mobile_arm.cli.sim as m; "
            "m.register(argparse.ArgumentParser().add_subparsers()); "
            "heavy = [x for x in ('numpy', 'pinocchio', 'rerun', 'cv2', 'coal') "
            "if x in sys.modules];"
            "print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_demo_task_has_help(capsys) -> None:
    """Regression: `demo --task` had no help text."""
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    out = capsys.readouterr().out
    line = out[out.index("--task"):]
    assert "reach" in line and "grasp" in line and "goal region" in line


# -- an independent checker: DH product from dh.py's table, own capsules and boxes, coal --------
def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def _homogeneous(R: np.ndarray, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def _dh(alpha: float, a: float, theta: float, d: float) -> np.ndarray:
    """Craig: RotX(α) TransX(a) RotZ(θ) TransZ(d), composed from elementary transforms."""
    return (_homogeneous(_rot(0, alpha), [0, 0, 0]) @ _homogeneous(np.eye(3), [a, 0, 0])
            @ _homogeneous(_rot(2, theta), [0, 0, 0]) @ _homogeneous(np.eye(3), [0, 0, d]))


def _box_geom(T: np.ndarray, lo, hi):
    import coal

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    centre = T[:3, :3] @ ((lo + hi) / 2) + T[:3, 3]
    return coal.Box(*(hi - lo)), coal.Transform3s(T[:3, :3], centre)


def _capsule_geom(a: np.ndarray, b: np.ndarray, r: float):
    import coal

    d = b - a
    z = d / np.linalg.norm(d)
    x = np.cross(z, [1.0, 0, 0] if abs(z[0]) < 0.9 else [0, 1.0, 0])
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    return coal.Capsule(r, float(np.linalg.norm(d))), coal.Transform3s(R, (a + b) / 2)


def arm_bodies(q: np.ndarray) -> list:
    """coal bodies of the mobile arm at full q (9,): 4 link capsules, base, camera, gripper."""
    from mobile_arm.config import RobotConfig
    from mobile_arm.model.dh import MIROBOT_DH

    cfg = RobotConfig()
    base = _homogeneous(_rot(2, q[2]), [q[0], q[1], 0.0])
    T = base @ _homogeneous(np.eye(3), cfg.arm_mount)
    frames = []
    for row, theta in zip(MIROBOT_DH, q[3:], strict=True):
        T = T @ _dh(row.alpha, row.a, theta + row.theta_offset, row.b)
        frames.append(T)
    joints = [frames[i][:3, 3] for i in (0, 1, 2, 4, 5)]  # J1 J2 J3 J5 J6
    bodies = [_capsule_geom(a, b, r) for a, b, r in
              zip(joints[:-1], joints[1:], cfg.capsule_radii, strict=True)]
    lx, ly, h = cfg.base_size
    bodies.append(_box_geom(base, [-lx / 2, -ly / 2, 0], [lx / 2, ly / 2, h]))
    r, p, y = cfg.camera_rpy
    cam = frames[2] @ _homogeneous(_rot(2, y) @ _rot(1, p) @ _rot(0, r), cfg.camera_xyz)
    wx, wy, depth = cfg.camera_size
    bodies.append(_box_geom(cam, [-wx / 2, -wy / 2, -depth], [wx / 2, wy / 2, 0]))
    tx, ty, length = cfg.tool_size
    bodies.append(_box_geom(frames[5], [-tx / 2, -ty / 2, -length], [tx / 2, ty / 2, 0]))
    return bodies


def rod_bodies(q: np.ndarray, length: float, radius: float = 0.02) -> list:
    """The rod at (x, y, θ) of its midpoint: one capsule between its ends, in z = 0."""
    d = np.array([np.cos(q[2]), np.sin(q[2]), 0.0]) * length / 2
    m = np.array([q[0], q[1], 0.0])
    return [_capsule_geom(m - d, m + d, radius)]


def obstacle_geom(o: dict):
    """coal box of a scene-file obstacle table (2-D: a tall prism)."""
    import coal

    c = np.array(o["center"], float)
    h = np.array(o["half_sizes"], float)
    n = len(c)
    R = np.array(o["rotation"], float) if "rotation" in o else _rot(2, o.get("yaw", 0.0))[:n, :n]
    if n == 2:
        R3 = np.eye(3)
        R3[:2, :2] = R
        c, h, R = np.r_[c, 0.0], np.r_[h, 10.0], R3
    return coal.Box(*(2 * h)), coal.Transform3s(R, c)


def csv_clearance(csv: Path, obstacles: list[dict], rod_length: float | None = None
                  ) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(header, rows (T, 1 + nq), clearance (T,)) recomputed from the CSV alone."""
    import coal

    lines = csv.read_text().splitlines()
    header = lines[0].split(",")
    rows = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    obs = [obstacle_geom(o) for o in obstacles]
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    out = []
    for row in rows:
        q = row[1:]
        bodies = rod_bodies(q, rod_length) if rod_length else arm_bodies(q)
        d = np.inf
        for g, tf in bodies:
            for s, stf in obs:
                res.clear()
                d = min(d, coal.distance(g, tf, s, stf, req, res))
        out.append(d)
    return header, rows, np.array(out)


def test_independent_checker_agrees_with_the_model() -> None:
    """The checker's bodies give the library's coal distances on random poses (so a
    disagreement on a CSV is the simulator's, not the checker's)."""
    import coal

    from mobile_arm.geometry.box import Box
    from mobile_arm.model.robot import MobileArm

    robot = MobileArm.load()
    rng = np.random.default_rng(3)
    boxes = [Box.from_yaw(rng.uniform(-1, 1, 3) + np.array([0, 0, 0.4]), rng.uniform(0.05, 0.3, 3),
                          rng.uniform(-3, 3)) for _ in range(6)]
    tables = [{"center": b.center.tolist(), "half_sizes": b.half_sizes.tolist(),
               "rotation": b.rotation.tolist()} for b in boxes]
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    for _ in range(20):
        q = rng.uniform(robot.lower.clip(-3), robot.upper.clip(max=3))
        mine = np.empty((7, len(boxes)))
        for i, (g, tf) in enumerate(arm_bodies(q)):
            for j, t in enumerate(tables):
                res.clear()
                mine[i, j] = coal.distance(g, tf, *obstacle_geom(t), req, res)
        np.testing.assert_allclose(mine, robot.distances(q, boxes), atol=1e-6)


# -- scenes written from the README format, run through the CLI, re-checked from the CSV -------
ROOM = """
[robot]
joints = ["J1", "J2", "J3", "J5"]
[workspace]
lower = [-0.5, -0.5, -0.01]
upper = [4.0, 3.0, 1.2]
[start]
q = [0, 0, 0, 0, 0, 0, 0, 0, 0]
[goal]
region = { lower = [3.5, 2.5], upper = [3.75, 2.75] }
[[obstacles]]
center = [1.5, 1.0, 0.25]
half_sizes = [0.2, 0.3, 0.25]
yaw = 0.3
[[obstacles]]
center = [2.5, 2.0, 0.4]
half_sizes = [0.1, 0.5, 0.4]
rotation = [[0.8, -0.6, 0], [0.6, 0.8, 0], [0, 0, 1]]
[[obstacles]]
center = [1.0, 2.2, 0.9]
half_sizes = [0.4, 0.3, 0.05]
"""


def run_scene(capsys, tmp_path: Path, text: str, world: str = "arm") -> tuple[int, dict, Path]:
    scene, csv = tmp_path / "scene.toml", tmp_path / "run.csv"
    scene.write_text(text)
    rc, out, _ = run_cli(capsys, "sim", world, "--scene", str(scene), "--json",
                         "--trajectory", str(csv))
    return rc, json.loads(out), csv


def assert_safe_and_reached(data: dict, csv: Path, text: str) -> None:
    """The JSON agrees with the checker's clearance from the CSV; the base ends in the goal."""
    import tomllib

    scene = tomllib.loads(text)
    rod = scene.get("robot", {}).get("kind") == "rod"
    length = scene["robot"].get("length", 1.4) if rod else None
    header, rows, c = csv_clearance(csv, scene["obstacles"], length)
    assert header[0] == "t" and len(header) == (4 if rod else 10)
    assert data["outcome"] == "reached", data["reason"]
    assert data["collisions"] == int((c < 0).sum()) == 0
    assert data["min_clearance_m"] == pytest.approx(c.min(), abs=1e-5)  # the start included
    lo, hi = scene["goal"]["region"]["lower"], scene["goal"]["region"]["upper"]
    x, y = rows[-1, 1:3]
    assert lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1]


def test_goal_near_a_wall_is_reached(capsys, tmp_path: Path) -> None:
    """Regression: a goal region 0.25 m from the workspace's walls, where the robot fits with
    5 cm to spare, was "blocked: no pose ... is collision-free and inside the workspace" — the
    travel grid padded the bounds by the obstacles' sweep allowance (0.12 m)."""
    rc, data, csv = run_scene(capsys, tmp_path, ROOM)
    assert rc == 0
    assert_safe_and_reached(data, csv, ROOM)


def test_blocked_goal_reason_names_the_grid_and_clearance(capsys, tmp_path: Path) -> None:
    """Regression: a goal the planner's grid cannot use was reported as one where no pose is
    collision-free, though one is (base at (3.6, 2.78): 0.08 m from the box, inside the walls);
    the refined grid now reaches it. A goal a box does cover is refused with a reason that
    says what was checked: the grid and the clearance."""
    text = ROOM.replace("lower = [3.5, 2.5], upper = [3.75, 2.75]",
                        "lower = [3.2, 2.2], upper = [3.8, 2.8]") + """
[[obstacles]]
center = [3.3, 2.3, 0.3]
half_sizes = [0.2, 0.2, 0.3]
"""
    rc, data, csv = run_scene(capsys, tmp_path, text)
    assert rc == 0 and data["outcome"] == "reached", data["reason"]
    assert_safe_and_reached(data, csv, text)
    covered = text.replace("half_sizes = [0.2, 0.2, 0.3]", "half_sizes = [0.6, 0.6, 0.3]")
    rc, data, _ = run_scene(capsys, tmp_path, covered)
    assert rc == 3 and data["outcome"] == "no_corridor"
    assert "grid" in data["reason"] and "clear of every obstacle" in data["reason"]


def test_rod_fits_its_corner_goal_diagonally(capsys, tmp_path: Path) -> None:
    """Regression: a 4 m rod whose corner goal it only fits turned diagonally was refused as
    "blocked" (the bounds were padded by the grid's sweep allowance); its ends stay inside."""
    text = """
[robot]
kind = "rod"
length = 4.0
[workspace]
lower = [0, 0]
upper = [10, 10]
[start]
q = [5, 1.5, 0]
[goal]
region = { lower = [8, 8], upper = [9.5, 9.5] }
[[obstacles]]
center = [2.0, 6.0]
half_sizes = [0.5, 0.5]
yaw = 0.4
"""
    rc, data, csv = run_scene(capsys, tmp_path, text, world="maze")
    assert rc == 0
    assert_safe_and_reached(data, csv, text)
    rows = np.loadtxt(csv, delimiter=",", skiprows=1)
    heading = np.c_[np.cos(rows[:, 3]), np.sin(rows[:, 3])] * 2.0
    ends = np.concatenate([rows[:, 1:3] + heading, rows[:, 1:3] - heading])
    assert ends.min() >= 0.02 and ends.max() <= 10 - 0.02


@pytest.mark.parametrize("command", [("sim", "maze"), ("demo",)])
def test_trajectory_path_is_checked_before_the_run(capsys, monkeypatch, tmp_path: Path,
                                                   command: tuple[str, ...]) -> None:
    """Regression: `--trajectory` into a missing folder failed only after the whole run."""
    import mobile_arm.sim.kinematic

    def must_not_run(*args, **kwargs):
        raise AssertionError("the run started before --trajectory was checked")

    monkeypatch.setattr(mobile_arm.sim.kinematic, "simulate", must_not_run)
    for bad in (tmp_path / "missing" / "out.csv", tmp_path):
        rc, out, err = run_cli(capsys, *command, "--trajectory", str(bad))
        assert rc == 1 and out == "" and "--trajectory" in err and len(err.splitlines()) == 1


def test_rounded_rotation_rows_become_an_exact_rotation() -> None:
    """Regression: rotation rows accepted within 1e-6 of orthonormal were stored as given, so
    the obstacle (coal, closest points, corners) was a slightly sheared box."""
    from mobile_arm.planning.scene import scene_from_dict

    s = 0.6 + 5e-7
    scene = scene_from_dict({
        "workspace": {"lower": [-0.5, -0.5, -0.01], "upper": [4, 3, 1.2]},
        "goal": {"region": {"lower": [3.2, 2.2], "upper": [3.8, 2.8]}},
        "obstacles": [{"center": [1, 1, 0.2], "half_sizes": [0.1, 0.1, 0.1],
                       "rotation": [[0.8, -s, 0], [s, 0.8, 0], [0, 0, 1]]}],
    })
    R = scene.obstacles[0].rotation
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(R, [[0.8, -0.6, 0], [0.6, 0.8, 0], [0, 0, 1]], atol=1e-6)


def test_too_narrow_passage_reason_says_what_was_checked(capsys, tmp_path: Path) -> None:
    """Regression: a 0.5 m passage the 0.4 m wide robot fits through physically was "no
    collision-free path" (the coarse grid's clearance); the refined grid reaches it. A 0.42 m
    one (1 cm a side) is refused, the reason naming the grids, the clearance the planner
    keeps and the knob that changes it."""
    text = """
[robot]
joints = ["J1", "J2"]
[workspace]
lower = [-0.5, -1.0, -0.01]
upper = [4.0, 1.0, 1.0]
[goal]
region = { lower = [3.0, -0.3], upper = [3.6, 0.3] }
[[obstacles]]
center = [1.6, 0.625, 0.5]
half_sizes = [0.3, 0.375, 0.5]
[[obstacles]]
center = [1.6, -0.625, 0.5]
half_sizes = [0.3, 0.375, 0.5]
"""
    rc, data, csv = run_scene(capsys, tmp_path, text)
    assert rc == 0 and data["outcome"] == "reached", data["reason"]
    assert_safe_and_reached(data, csv, text)
    narrow = text.replace("0.625", "0.585")
    rc, data, _ = run_scene(capsys, tmp_path, narrow)
    assert rc == 3 and data["outcome"] == "no_corridor"
    assert "0.015 m grid" in data["reason"] and "waypoint_margin" in data["reason"]


@pytest.mark.parametrize("wall", [
    "center = [-0.35, 0.0, 0.3]\nhalf_sizes = [0.1, 0.3, 0.3]",  # 4 cm behind the base
    "center = [-0.315, 0.0, 0.3]\nhalf_sizes = [0.1, 0.3, 0.3]",  # 5 mm behind
    "center = [0.0, 0.32, 0.3]\nhalf_sizes = [0.3, 0.1, 0.3]",  # 2 cm beside
    "center = [0.0, 0.305, 0.3]\nhalf_sizes = [0.3, 0.1, 0.3]",  # 5 mm beside
])
def test_wall_close_to_the_start(capsys, tmp_path: Path, wall: str) -> None:
    """Regression: a wall closer to the base than the regions' radius (5 cm) ended the run
    "no_corridor" (the travel grid's start had no free neighbour; the start's edge points could
    not seed a region) though the robot can drive away: the grid lets the start step to a
    neighbour keeping the regions' radius, and the first region keeps half the start's
    clearance."""
    text = ROOM.replace("lower = [3.5, 2.5], upper = [3.75, 2.75]",
                        "lower = [3.2, 2.2], upper = [3.8, 2.8]") + f"""
[[obstacles]]
{wall}
"""
    rc, data, csv = run_scene(capsys, tmp_path, text)
    assert rc == 0
    assert_safe_and_reached(data, csv, text)


def test_replanned_corridor_is_recorded_at_its_tick(tmp_path: Path, monkeypatch) -> None:
    """The corridor and current set are logged at the tick that rebuilt them (a tick's time is
    set before the planner's step, not after it)."""
    from rerun.chunk import RrdReader

    from mobile_arm.planning.planner import ReachAvoidPlanner
    from mobile_arm.planning.scene import random_room
    from mobile_arm.recording import Recorder
    from mobile_arm.sim.kinematic import simulate

    step = ReachAvoidPlanner.step

    def rebuild_at_tick_7(self, q):
        if self._tick == 6:  # the 7th call (tick index 6) rebuilds
            self._stale = True
        return step(self, q)

    monkeypatch.setattr(ReachAvoidPlanner, "step", rebuild_at_tick_7)
    path = tmp_path / "run.rrd"
    with Recorder(path) as rec:
        simulate(random_room(1), recorder=rec, max_ticks=10)
    chunks = list(RrdReader(str(path)).stream().to_chunks())
    ticks = sorted(t for c in chunks if c.entity_path == "/log"
                   for t in c.to_record_batch().column("tick").to_pylist())
    assert 6 in ticks and 5 not in ticks


def test_rod_length_beyond_the_model_names_the_key(capsys, tmp_path: Path) -> None:
    """Regression: `length = 5000` passed the scene check and failed later in the URDF generator
    with a message that named neither the file nor the key."""
    scene = tmp_path / "rod.toml"
    scene.write_text('[robot]\nkind = "rod"\nlength = 5000\n[workspace]\nlower = [0, 0]\n'
                     'upper = [6, 4]\n[goal]\nregion = { lower = [4, 2], upper = [5, 3] }\n')
    rc, out, err = run_cli(capsys, "sim", "maze", "--scene", str(scene))
    assert rc == 1 and out == "" and len(err.splitlines()) == 1
    assert "robot.length" in err and str(scene) in err


def test_rod_reached_names_the_midpoint(capsys) -> None:
    """The rod has no base: its reached reason names the midpoint that `[goal] region` bounds."""
    from mobile_arm.planning.scene import scene_from_dict
    from mobile_arm.sim.kinematic import simulate

    r = simulate(scene_from_dict({
        "robot": {"kind": "rod", "length": 1.0}, "start": {"q": [1, 1, 0]},
        "workspace": {"lower": [0, 0], "upper": [4, 4]},
        "goal": {"region": {"lower": [2.5, 2.5], "upper": [3.5, 3.5]}}}))
    assert r.outcome == "reached" and r.reason.startswith("midpoint at")


def test_low_ceiling_reason_names_the_margin(capsys, tmp_path: Path) -> None:
    """Regression: a ceiling 1.4 cm above the arm (inside the planner's 2 cm margin) was "the
    robot does not fit", though it does; the reason names the margin it lacks."""
    text = ROOM.replace("upper = [4.0, 3.0, 1.2]", "upper = [4.0, 3.0, 0.47]")
    rc, data, _ = run_scene(capsys, tmp_path, text)
    assert rc == 3 and data["outcome"] == "no_corridor" and "margin" in data["reason"]


def test_base_passes_under_floating_boxes(capsys, tmp_path: Path) -> None:
    """Regression: the travel grid treated the robot as one prism from the floor to the arm's
    top, so two floating boxes (z 0.35..0.65 m) leaving a 0.4 m gap at arm height blocked a
    robot whose 0.2 m tall base passes under them (0.15 m) and whose arm fits the gap: each
    obstacle is now tested against the bodies within its height range."""
    text = """
[robot]
joints = ["J1", "J2"]
[workspace]
lower = [-0.5, -1.0, -0.01]
upper = [4.0, 1.0, 1.0]
[goal]
region = { lower = [3.0, -0.3], upper = [3.6, 0.3] }
[[obstacles]]
center = [1.6, 0.6, 0.5]
half_sizes = [0.3, 0.4, 0.15]
[[obstacles]]
center = [1.6, -0.6, 0.5]
half_sizes = [0.3, 0.4, 0.15]
"""
    rc, data, csv = run_scene(capsys, tmp_path, text)
    assert rc == 0
    assert_safe_and_reached(data, csv, text)


# -- regions: an exact checker (quadprog distance from the polytope to each box) ------------------
def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    w, x, y, z = (q := rng.normal(size=4)) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def polytope_box_distance(A: np.ndarray, b: np.ndarray, box) -> float:
    """min ‖x − y‖ over A x ≤ b and y in the box (y = c + R u, |u| ≤ h), by quadprog."""
    import quadprog

    n = A.shape[1]
    M = np.hstack([np.eye(n), -box.rotation])
    G = 2 * M.T @ M + 1e-10 * np.eye(2 * n)
    C = np.vstack([np.hstack([-A, np.zeros((len(b), n))]),
                   np.hstack([np.zeros((n, n)), np.eye(n)]),
                   np.hstack([np.zeros((n, n)), -np.eye(n)])])
    bounds = np.concatenate([-b, -box.half_sizes, -box.half_sizes])
    z = quadprog.solve_qp(G, 2 * M.T @ box.center, C.T, bounds, 0)[0]
    return float(np.linalg.norm(M @ z - box.center))


@pytest.mark.parametrize("n", [2, 3])
def test_iris_against_an_exact_checker(n: int) -> None:
    """Seeded scenes of rotated boxes (any 3-D rotation, slivers), 1-4 seeds, radius 0..0.2:
    every region holds its seeds, keeps ≥ radius from every box (exact QP distance), holds
    its ellipsoid, lies in the bounds; or the seeds' hull provably meets a box (NoRegionError)."""
    from mobile_arm.errors import NoRegionError
    from mobile_arm.geometry.box import Box
    from mobile_arm.planning.regions import iris

    lo, hi = np.zeros(n), np.full(n, 4.0)
    built = 0
    for seed in range(25):
        rng = np.random.default_rng(seed)
        radius = [0.0, 0.05, 0.2][seed % 3]
        boxes = []
        for _ in range(8 + seed % 10):
            h = rng.uniform(0.05, 0.6, n)
            if rng.random() < 0.2:
                h[rng.integers(n)] = rng.uniform(1e-4, 1e-2)
            R = _random_rotation(rng) if n == 3 else _rot(2, rng.uniform(-3, 3))[:2, :2]
            boxes.append(Box(rng.uniform(0, 4, n), h, R))
        seeds: list[np.ndarray] = []
        while len(seeds) < 1 + seed % 4:
            p = rng.uniform(0.01, 3.99, n) if not seeds else seeds[0] + rng.normal(0, 0.15, n)
            if (np.all((p > lo) & (p < hi))
                    and all(b.distance(p[None])[0] > radius + 1e-6 for b in boxes)):
                seeds.append(p)
        S = np.array(seeds)
        try:
            region = iris(boxes, S, lo, hi, radius)
        except NoRegionError as e:
            assert "hull" in str(e)
            continue
        built += 1
        assert region.contains(S).all()
        for box in boxes:
            assert polytope_box_distance(region.A, region.b, box) >= radius - 1e-7
        np.testing.assert_allclose(np.linalg.norm(region.A, axis=1), 1.0, atol=1e-9)
        reach = np.linalg.norm(region.C @ region.A.T, axis=0) + region.A @ region.d
        assert np.all(reach <= region.b + 1e-7)
        verts = region.vertices()
        assert np.all(verts >= lo - 1e-7) and np.all(verts <= hi + 1e-7)
    assert built >= 20
