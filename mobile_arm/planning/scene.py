"""Scenes: a robot, the free-space bounds, a start, a goal and box obstacles.

A scene file is TOML (format: README, "Your own room"); `load_scene` checks every key first
and raises `SceneError` naming the key and the bad value. Built-in scenes: `maze_scene` (the
paper's rod maze), `random_room` (seeded box rooms for the mobile arm, each proved to have a
collision-free path for the robot in its travel posture when generated) and `grasp_room` (a room
with a target cube for the grasp task). Units: m, rad.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from mobile_arm.config import Config, LimitsConfig, read_text_file
from mobile_arm.geometry.box import Box
from mobile_arm.model.dh import ARM_JOINTS, joint_ranges
from mobile_arm.model.robot import MobileArm, coal_box
from mobile_arm.model.rod import ROD_JOINTS, rod_robot
from mobile_arm.planning.planner import Goal, travel_path

#: The paper's cases: free arm joints of the reduced models (base x, y always free).
JOINT_CASES = {
    "1": ("J1",),
    "2": ("J1", "J2"),
    "3": ("J1", "J2", "J3"),
    "4": ("J1", "J2", "J3", "J5"),
    "full": ARM_JOINTS,
}
KINDS = ("mobile_arm", "rod")
MAX_COORDINATE = 1e4  # m (or rad): any larger scene number is a mistake
ROTATION_TOLERANCE = 1e-5  # |RᵀR − I| of a rotation written to 5-6 decimals (re-orthonormalised)
MAX_ROD_LENGTH = 10.0  # m, the longest rod a scene (and `sim maze --length`) may have
_KEYS = {
    "robot": {"kind", "joints", "length"},
    "workspace": {"lower", "upper"},
    "start": {"q"},
    "goal": {"region", "target"},
    "obstacles": set(),
}
_OBSTACLE_KEYS = {"center", "half_sizes", "yaw", "rotation"}


class SceneError(ValueError):
    """A scene entry is missing, mistyped or out of range; the message names the key."""


@dataclass(frozen=True)
class Scene:
    """One planning problem.

    `start_q` is the full model's q (9 for the mobile arm: x, y, yaw, θ1..θ6; 3 for the rod: x,
    y, θ of its midpoint). `goal_region` = (lower (2,), upper (2,)) bounds the base x, y (the
    rod's midpoint); `goal_target` (3,) is a point for the tool. Obstacles are `Box` of the
    workspace's dimension (3, or 2 for the rod). Joints not in `joints` are locked at `start_q`.
    """

    kind: str
    joints: tuple[str, ...]
    length: float
    lower: np.ndarray
    upper: np.ndarray
    start_q: np.ndarray
    goal_region: tuple[np.ndarray, np.ndarray] | None
    goal_target: np.ndarray | None
    obstacles: tuple[Box, ...]
    target_box: Box | None = None
    name: str = "scene"

    @property
    def dim(self) -> int:
        """Dimension of the workspace and the regions: 2 for the rod, 3 for the mobile arm."""
        return len(self.lower)

    def robot(self, config: Config | None = None) -> MobileArm:
        """The model this scene drives: the rod, the full 9-DOF arm, or a reduced model with
        only base x, y and `joints` free (locked joints at `start_q`)."""
        if self.kind == "rod":
            return rod_robot(self.length, config)
        full = MobileArm.load(config=config)
        if tuple(self.joints) == ARM_JOINTS:
            return full
        return full.reduced(list(self.joints), self.start_q)

    def full_names(self) -> tuple[str, ...]:
        """Joint names of the full model's q, as in `start_q` (CSV header order)."""
        if self.kind == "rod":
            return ROD_JOINTS
        return ("base_x", "base_y", "base_yaw", *(f"joint{j[1:]}" for j in ARM_JOINTS))

    def model_indices(self, robot: MobileArm) -> np.ndarray:
        """(nq,) index in the full q of each of `robot`'s joints."""
        names = self.full_names()
        return np.array([names.index(n) for n in robot.joint_names])

    def to_dict(self) -> dict[str, Any]:
        """The scene as plain lists and numbers (JSON), in the scene file's layout."""
        goal: dict[str, Any] = {}
        if self.goal_region is not None:
            goal["region"] = {"lower": _list(self.goal_region[0]),
                              "upper": _list(self.goal_region[1])}
        if self.goal_target is not None:
            goal["target"] = _list(self.goal_target)
        robot: dict[str, Any] = {"kind": self.kind}
        if self.kind == "rod":
            robot["length"] = self.length
        else:
            robot["joints"] = list(self.joints)
        return {
            "name": self.name,
            "robot": robot,
            "workspace": {"lower": _list(self.lower), "upper": _list(self.upper)},
            "start": {"q": _list(self.start_q)},
            "goal": goal,
            "obstacles": [
                {"center": _list(b.center), "half_sizes": _list(b.half_sizes),
                 "rotation": [_list(r) for r in b.rotation]}
                for b in self.obstacles
            ],
        }


def _list(a: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(a).reshape(-1)]


# -- scene files --------------------------------------------------------------------------------
def load_scene(path: str | Path, limits: LimitsConfig | None = None) -> Scene:
    """Read and validate a TOML scene file (the arm's start within the joint ranges of
    `limits`, default the firmware's: `scene_from_dict`); SceneError names the first bad
    key."""
    p = Path(path)
    try:
        data = tomllib.loads(read_text_file(p, "scene file", SceneError))
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"scene file {p} is not valid TOML: {e}") from None
    if not data:
        raise SceneError(
            f"scene file {p} is empty: expected at least [workspace], [goal] and [[obstacles]]"
        )
    try:
        return scene_from_dict(data, name=p.stem, limits=limits)
    except SceneError as e:
        raise SceneError(f"scene file {p}: {e}") from None


def scene_from_dict(data: dict[str, Any], name: str = "scene",
                    limits: LimitsConfig | None = None) -> Scene:
    """Build a Scene from a parsed scene file (the TOML layout); SceneError on a bad entry,
    e.g. an arm joint of `start.q` outside the model's range (`dh.joint_ranges` of `limits`,
    default `LimitsConfig()`: the firmware's soft limits ∩ the DH table's)."""
    data = dict(data)
    label = data.pop("name", name)
    _expect(isinstance(label, str), "name", label, "a string")
    unknown = sorted(set(data) - set(_KEYS))
    if unknown:
        raise SceneError(f"unknown section(s) {unknown}; expected {sorted(_KEYS)} (and name)")
    for section, keys in _KEYS.items():
        value = data.get(section, {} if section != "obstacles" else [])
        if section == "obstacles":
            _expect(isinstance(value, list), "obstacles", value, "an array of tables [[obstacles]]")
            continue
        _expect(isinstance(value, dict), section, value, f"a table [{section}]")
        extra = sorted(set(value) - keys)
        _expect(not extra, f"{section}.{extra[0] if extra else ''}", "", f"one of {sorted(keys)}")
    robot = data.get("robot", {})
    kind = robot.get("kind", "mobile_arm")
    _expect(kind in KINDS, "robot.kind", kind, f"one of {list(KINDS)}")
    rod = kind == "rod"
    other = "joints" if rod else "length"
    _expect(other not in robot, f"robot.{other}", robot.get(other),
            f"no {other} for kind = {kind!r}")
    n = 2 if rod else 3
    length = _number(robot.get("length", 1.4), "robot.length", positive=True) if rod else 0.0
    _expect(length <= MAX_ROD_LENGTH, "robot.length", length,
            f"a rod length in (0, {MAX_ROD_LENGTH:g}] m")
    joints = _joints(robot.get("joints", list(ARM_JOINTS)), rod)
    _expect("workspace" in data, "workspace", None, "a [workspace] table with lower and upper")
    ws = data["workspace"]
    lower = _vector(ws.get("lower"), "workspace.lower", n)
    upper = _vector(ws.get("upper"), "workspace.upper", n)
    _expect(bool(np.all(upper > lower)), "workspace.upper", upper.tolist(),
            f"every entry greater than workspace.lower {lower.tolist()}")
    nq = 3 if rod else 9
    start_q = _vector(data.get("start", {}).get("q", [0.0] * nq), "start.q", nq)
    if not rod:
        _start_in_range(start_q, limits or LimitsConfig())
    goal_region, goal_target = _goal(data.get("goal", {}), n)
    listed = data.get("obstacles", [])
    obstacles = tuple(_obstacle(o, f"obstacles[{i}]", n) for i, o in enumerate(listed))
    return Scene(kind, joints, length, lower, upper, start_q, goal_region, goal_target,
                 obstacles, name=label)


def _start_in_range(start_q: np.ndarray, limits: LimitsConfig) -> None:
    """Each arm joint of a mobile arm's start q (9,) within its range (rad, `joint_ranges`):
    the arm cannot start elsewhere, nor could a joint locked there."""
    for i, (lo, hi) in enumerate(joint_ranges(limits)):
        v = float(start_q[3 + i])
        _expect(lo <= v <= hi, f"start.q[{3 + i}]", v,
                f"J{i + 1} within its range [{lo:.4g}, {hi:.4g}] rad (the firmware's soft "
                "limits [limits] joint_range_deg ∩ the DH table's)")


def _expect(ok: bool, key: str, value: Any, expected: str) -> None:
    if not ok:
        shown = "" if value == "" else f" = {value!r}"
        raise SceneError(f"{key}{shown}: expected {expected}")


def _number(value: Any, key: str, positive: bool = False) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and abs(value) <= MAX_COORDINATE and (not positive or value > 0)
    kind = "a positive number" if positive else "a finite number"
    _expect(ok, key, value, f"{kind} within ±{MAX_COORDINATE:g} (m or rad)")
    return float(value)


def _vector(value: Any, key: str, n: int) -> np.ndarray:
    _expect(isinstance(value, list) and len(value) == n, key, value, f"a list of {n} numbers")
    return np.array([_number(v, f"{key}[{i}]") for i, v in enumerate(value)])


def _joints(value: Any, rod: bool) -> tuple[str, ...]:
    if rod:
        return ROD_JOINTS
    _expect(isinstance(value, list) and len(value) > 0, "robot.joints", value,
            f"a non-empty list of arm joints from {list(ARM_JOINTS)}")
    bad = [j for j in value if j not in ARM_JOINTS]
    _expect(not bad and len(set(value)) == len(value), "robot.joints", value,
            f"distinct names from {list(ARM_JOINTS)}")
    return tuple(j for j in ARM_JOINTS if j in value)


def _goal(goal: dict[str, Any], n: int) -> tuple[tuple[np.ndarray, np.ndarray] | None,
                                                 np.ndarray | None]:
    _expect(("region" in goal) != ("target" in goal), "goal", goal,
            "a [goal] table with either region = { lower = [x, y], upper = [x, y] } (the base "
            "ends inside) or target = [x, y, z] (the tool grasps it), not both")
    region = None
    if "region" in goal:
        r = goal["region"]
        _expect(isinstance(r, dict) and set(r) == {"lower", "upper"}, "goal.region", r,
                "a table { lower = [x, y], upper = [x, y] }")
        lo = _vector(r["lower"], "goal.region.lower", 2)
        hi = _vector(r["upper"], "goal.region.upper", 2)
        _expect(bool(np.all(hi > lo)), "goal.region.upper", hi.tolist(),
                f"every entry greater than goal.region.lower {lo.tolist()}")
        region = (lo, hi)
    target = _vector(goal["target"], "goal.target", 3) if "target" in goal else None
    _expect(target is None or n == 3, "goal.target", goal.get("target"),
            "no target for the rod (use goal.region)")
    return region, target


def _obstacle(o: Any, key: str, n: int) -> Box:
    _expect(isinstance(o, dict), key, o, "a table with center, half_sizes and yaw or rotation")
    extra = sorted(set(o) - _OBSTACLE_KEYS)
    _expect(not extra, f"{key}.{extra[0] if extra else ''}", "", f"one of {sorted(_OBSTACLE_KEYS)}")
    _expect(not ("yaw" in o and "rotation" in o), key, "", "yaw or rotation, not both")
    center = _vector(o.get("center"), f"{key}.center", n)
    half = _vector(o.get("half_sizes"), f"{key}.half_sizes", n)
    _expect(bool(np.all(half > 0)), f"{key}.half_sizes", half.tolist(), "positive numbers")
    if "rotation" in o:
        rows = o["rotation"]
        _expect(isinstance(rows, list) and len(rows) == n, f"{key}.rotation", rows,
                f"{n} rows of {n} numbers")
        R = np.array([_vector(r, f"{key}.rotation[{i}]", n) for i, r in enumerate(rows)])
        error = float(np.abs(R.T @ R - np.eye(n)).max())
        ok = error <= ROTATION_TOLERANCE and np.linalg.det(R) > 0
        _expect(bool(ok), f"{key}.rotation", R.tolist(),
                f"a proper rotation matrix (|RᵀR − I| ≤ {ROTATION_TOLERANCE:g}; here {error:.2g})")
        if error > 1e-13:  # rows rounded in the file: the nearest rotation, so that the box is
            U, _, Vt = np.linalg.svd(R)  # not sheared
            R = U @ Vt
        return Box(center, half, R)
    return Box.from_yaw(center, half, _number(o.get("yaw", 0.0), f"{key}.yaw"))


# -- built-in scenes ------------------------------------------------------------------------------
def maze_scene(length: float = 1.4) -> Scene:
    """The paper's rod maze: a 10 m × 10 m plane with two long walls that make a three-lane
    switchback, pillars in the lanes, start bottom left, goal region top right."""
    walls = [((3.5, 3.3), (3.5, 0.15), 0.0), ((6.5, 6.6), (3.5, 0.15), 0.0),
             ((4.6, 1.0), (0.35, 0.35), 0.5), ((5.2, 5.6), (0.3, 0.3), 0.3),
             ((2.2, 8.9), (0.3, 0.5), 0.0), ((7.4, 7.6), (0.25, 0.25), 0.8)]
    obstacles = tuple(Box.from_yaw(c, h, yaw) for c, h, yaw in walls)
    return Scene(
        "rod", ROD_JOINTS, float(_number(length, "length", positive=True)),
        np.array([0.0, 0.0]), np.array([10.0, 10.0]), np.array([1.5, 1.5, 0.0]),
        (np.array([8.0, 8.0]), np.array([9.5, 9.5])), None, obstacles, name=f"maze-{length:g}",
    )


#: Random rooms: bounds of the free space, start base position, goal region of the base.
ROOM_LOWER = np.array([-0.6, -0.6, -0.01])
ROOM_UPPER = np.array([3.6, 2.6, 1.2])
ROOM_GOAL = (np.array([2.6, 1.6]), np.array([3.2, 2.2]))
ROOM_KEEP_OUT = 0.35  # m: no obstacle closer than this to the robot at the start or the goal
MAX_DRAWS = 100


def random_room(seed: int, joints: int | str | tuple[str, ...] = "full",
                config: Config | None = None) -> Scene:
    """A seeded box room for the mobile arm (same room for a seed whatever `joints`, a case of
    `JOINT_CASES` — 1, 2, 3, 4, "full" — or a tuple of arm joints): 5-8
    boxes standing on the floor (some rotated), sometimes a shelf hanging over the path. Boxes
    are drawn until the robot in its travel posture (the start posture) has a collision-free
    path from the start to the goal region, found on a grid and checked with coal distances of
    every link capsule and the base box at every pose of the path."""
    joints = str(joints) if isinstance(joints, int) else joints
    if isinstance(joints, str) and joints not in JOINT_CASES:
        raise ValueError(f"joints must be one of {list(JOINT_CASES)}, got {joints!r}")
    free = JOINT_CASES[joints] if isinstance(joints, str) else _joints(list(joints), rod=False)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be an integer ≥ 0, got {seed!r}")
    rng = np.random.default_rng(seed)
    robot = MobileArm.load(config=config)
    start_q = robot.neutral()
    goal = Goal.from_box(*ROOM_GOAL)
    for _ in range(MAX_DRAWS):
        obstacles = _draw_boxes(rng, start_q)
        path = travel_path(robot, start_q, goal, obstacles, ROOM_LOWER, ROOM_UPPER,
                           refine=False)  # the coarse grid: each seed's room as drawn
        if path.ok and _path_clear(robot, path.configurations, obstacles):
            return Scene("mobile_arm", free, 0.0, ROOM_LOWER.copy(), ROOM_UPPER.copy(), start_q,
                         ROOM_GOAL, None, obstacles, name=f"room-{seed}")
    raise RuntimeError(f"no room with a free path after {MAX_DRAWS} draws for seed {seed}")


def _draw_boxes(rng: np.random.Generator, start_q: np.ndarray) -> tuple[Box, ...]:
    """5-8 random boxes away from the start pose and the goal region."""
    start = Box(np.r_[start_q[:2], 0.5], np.array([0.35, 0.3, 0.5]))
    goal = Box(np.r_[(ROOM_GOAL[0] + ROOM_GOAL[1]) / 2, 0.5], np.array([0.55, 0.55, 0.5]))
    boxes: list[Box] = []
    count = rng.integers(5, 9)
    while len(boxes) < count:
        half = np.r_[rng.uniform(0.08, 0.3, 2), rng.uniform(0.1, 0.5)]
        center = np.r_[rng.uniform(0.2, 3.0), rng.uniform(-0.5, 2.5), half[2]]
        if rng.random() < 0.2:  # a shelf hanging over the floor, above the arm
            half[2] = 0.08
            center[2] = rng.uniform(0.6, 1.0)
        box = Box.from_yaw(center, half, rng.uniform(-np.pi, np.pi) if rng.random() < 0.6 else 0)
        if not _overlaps(box, (start, goal)):
            boxes.append(box)
    return tuple(boxes)


def _overlaps(box: Box, keep_out: tuple[Box, ...]) -> bool:
    """Whether `box` comes within ROOM_KEEP_OUT of any keep-out box (exact, coal)."""
    import coal

    req, res = coal.DistanceRequest(), coal.DistanceResult()
    for k in keep_out:
        res.clear()
        if coal.distance(*coal_box(box), *coal_box(k), req, res) < ROOM_KEEP_OUT:
            return True
    return False


def _path_clear(robot: MobileArm, configurations: np.ndarray, obstacles: tuple[Box, ...]) -> bool:
    """Every configuration (T, nq) collision-free by coal (every link capsule and the base)."""
    return all(robot.distances(q, obstacles).min() > 0 for q in configurations)


def grasp_room(seed: int, config: Config | None = None) -> Scene:
    """`random_room(seed)` with a pedestal in the goal area carrying a 4 cm target cube; the
    goal is the cube's centre (`goal_target`), the cube is `target_box` and an obstacle."""
    room = random_room(seed, "full", config)
    lo, hi = ROOM_GOAL
    xy = np.array([hi[0] + 0.25, (lo[1] + hi[1]) / 2])
    pedestal = Box(np.r_[xy, 0.1], np.array([0.08, 0.08, 0.1]))
    cube = Box(np.r_[xy, 0.22], np.full(3, 0.02))
    return replace(room, goal_region=None, goal_target=cube.center.copy(), target_box=cube,
                   obstacles=(*room.obstacles, pedestal, cube), name=f"grasp-room-{seed}")


__all__ = [
    "JOINT_CASES", "Scene", "SceneError", "grasp_room", "load_scene", "maze_scene",
    "random_room", "scene_from_dict",
]
