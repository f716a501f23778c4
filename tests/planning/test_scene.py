"""Scene files (format, every bad key named), the built-in maze and the seeded random rooms."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mobile_arm.model.robot import MobileArm
from mobile_arm.planning.scene import (
    JOINT_CASES,
    ROOM_GOAL,
    SceneError,
    grasp_room,
    load_scene,
    maze_scene,
    random_room,
    scene_from_dict,
)

DESIGN_SCENE = """
[robot]
joints = ["J1", "J2", "J3", "J5"]
[workspace]
lower = [-0.5, -0.5, -0.01]
upper = [4.0, 3.0, 1.2]
[start]
q = [0, 0, 0, 0, 0, 0, 0, 0, 0]
[goal]
region = { lower = [3.2, 2.2], upper = [3.8, 2.8] }
[[obstacles]]
center = [1.5, 1.0, 0.25]
half_sizes = [0.2, 0.3, 0.25]
yaw = 0.3
[[obstacles]]
center = [2.5, 1.0, 0.25]
half_sizes = [0.2, 0.3, 0.25]
rotation = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "scene.toml"
    p.write_text(text)
    return p


def test_design_example(tmp_path: Path) -> None:
    s = load_scene(write(tmp_path, DESIGN_SCENE))
    assert s.kind == "mobile_arm" and s.joints == ("J1", "J2", "J3", "J5") and s.dim == 3
    assert len(s.obstacles) == 2
    np.testing.assert_allclose(s.obstacles[0].yaw, 0.3)
    np.testing.assert_allclose(s.obstacles[1].yaw, np.pi / 2)
    np.testing.assert_allclose(s.goal_region[0], [3.2, 2.2])
    robot = s.robot()
    assert robot.joint_names == ("base_x", "base_y", "joint1", "joint2", "joint3", "joint5")
    assert s.model_indices(robot).tolist() == [0, 1, 3, 4, 5, 7]
    again = scene_from_dict(json.loads(json.dumps(s.to_dict())))
    for a, b in zip(again.obstacles, s.obstacles, strict=True):
        np.testing.assert_allclose(a.rotation, b.rotation, atol=1e-12)
    assert again.to_dict() == s.to_dict()


def test_rod_scene(tmp_path: Path) -> None:
    s = load_scene(write(tmp_path, """
[robot]
kind = "rod"
length = 1.8
[workspace]
lower = [0, 0]
upper = [5, 5]
[start]
q = [1, 1, 0]
[goal]
region = { lower = [4, 4], upper = [4.5, 4.5] }
[[obstacles]]
center = [2.5, 2.5]
half_sizes = [0.5, 0.2]
"""))
    assert s.kind == "rod" and s.length == 1.8 and s.obstacles[0].dim == 2
    assert s.robot().joint_names == ("x", "y", "theta")


BAD = [
    ("", "is empty"),
    ("[workspace]\nlower = [0, 0, 0]\nupper = [1, 1, 1]\n", "goal"),
    (DESIGN_SCENE.replace("yaw = 0.3", "yaw = nan"), "obstacles[0].yaw"),
    (DESIGN_SCENE.replace("[1.5, 1.0, 0.25]", "[1.5, inf, 0.25]"), r"obstacles\[0\].center\[1\]"),
    (DESIGN_SCENE.replace("[0.2, 0.3, 0.25]\nyaw", "[0.2, -0.3, 0.25]\nyaw"), "half_sizes"),
    (DESIGN_SCENE.replace("upper = [4.0, 3.0, 1.2]", "upper = [4.0, -3.0, 1.2]"),
     "workspace.upper"),
    (DESIGN_SCENE.replace("upper = [4.0, 3.0, 1.2]", "upper = [4.0, 3.0]"), "workspace.upper"),
    (DESIGN_SCENE.replace("q = [0, 0, 0, 0, 0, 0, 0, 0, 0]", "q = [0, 0, 0]"), "start.q"),
    (DESIGN_SCENE.replace('"J5"]', '"J7"]'), "robot.joints"),
    (DESIGN_SCENE.replace("[robot]", "[robot]\nkind = \"tank\""), "robot.kind"),
    (DESIGN_SCENE.replace("[robot]", "[robot]\nspeed = 3"), "robot.speed"),
    (DESIGN_SCENE + "[camera]\nx = 1\n", "unknown section"),
    (DESIGN_SCENE.replace("yaw = 0.3", "yaw = 0.3\nrotation = [[1,0,0],[0,1,0],[0,0,1]]"),
     "not both"),
    (DESIGN_SCENE.replace("[0, -1, 0], [1, 0, 0]", "[0, 2, 0], [1, 0, 0]"), "rotation"),
    (DESIGN_SCENE.replace("upper = [3.8, 2.8]", "upper = [3.0, 2.8]"), "goal.region.upper"),
    (DESIGN_SCENE.replace("yaw = 0.3", "colour = 1"), "obstacles[0].colour"),
    ("this is = not toml [", "not valid TOML"),
]


@pytest.mark.parametrize("text, key", BAD)
def test_bad_scene_names_the_key(tmp_path: Path, text: str, key: str) -> None:
    with pytest.raises(SceneError, match=key if "\\" in key else key.replace("[", r"\[")):
        load_scene(write(tmp_path, text))


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="does not exist"):
        load_scene(tmp_path / "nope.toml")


def test_maze_start_is_free() -> None:
    for length in (1.0, 1.4, 1.8):
        s = maze_scene(length)
        assert s.robot().distances(s.start_q, s.obstacles).min() > 0.1


def test_random_room_is_seeded_and_shared_by_the_cases() -> None:
    rooms = [random_room(7, case) for case in JOINT_CASES]
    for room in rooms[1:]:
        assert len(room.obstacles) == len(rooms[0].obstacles)
        for a, b in zip(room.obstacles, rooms[0].obstacles, strict=True):
            np.testing.assert_array_equal(a.center, b.center)
    assert rooms[0].joints == ("J1",) and rooms[-1].joints == JOINT_CASES["full"]
    other = random_room(8)
    assert not np.array_equal(other.obstacles[0].center, rooms[0].obstacles[0].center)


def test_random_rooms_keep_start_and_goal_free() -> None:
    robot = MobileArm.load()
    for seed in range(6):
        room = random_room(seed)
        assert 5 <= len(room.obstacles) <= 8
        assert robot.distances(room.start_q, room.obstacles).min() > 0.3
        at_goal = room.start_q.copy()
        at_goal[:2] = (ROOM_GOAL[0] + ROOM_GOAL[1]) / 2
        assert robot.distances(at_goal, room.obstacles).min() > 0.3


def test_random_room_bad_joints() -> None:
    with pytest.raises(ValueError, match="joints"):
        random_room(0, "5")


def test_grasp_room_target() -> None:
    s = grasp_room(3)
    assert s.goal_region is None and s.target_box is not None
    assert s.target_box.contains(s.goal_target[None])[0]
    assert any(b is s.target_box for b in s.obstacles)


#: A rotation written to 6 decimals: |RᵀR − I| = 1.26e-6 (refused when the tolerance was 1e-6).
ROUNDED = [[0.704466, -0.603183, 0.37403], [0.593364, 0.789688, 0.155926],
           [-0.389418, 0.112091, 0.914215]]


def test_a_rotation_rounded_to_6_decimals_is_reorthonormalised(tmp_path: Path) -> None:
    R = np.array(ROUNDED)
    assert 1e-6 < np.abs(R.T @ R - np.eye(3)).max() < 1e-5
    text = DESIGN_SCENE.replace("[[0, -1, 0], [1, 0, 0], [0, 0, 1]]", str(ROUNDED))
    box = load_scene(write(tmp_path, text)).obstacles[1]
    np.testing.assert_allclose(box.rotation.T @ box.rotation, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(box.rotation, R, atol=2e-6)
    sheared = R.copy()
    sheared[0, 0] += 3e-5  # beyond the 1e-5 a rounding leaves: not a rotation
    text = DESIGN_SCENE.replace("[[0, -1, 0], [1, 0, 0], [0, 0, 1]]", str(sheared.tolist()))
    with pytest.raises(SceneError, match=r"obstacles\[1\]\.rotation.*proper rotation"):
        load_scene(write(tmp_path, text))
