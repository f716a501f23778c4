"""The TOML config: defaults, overrides, and errors that name the key."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mobile_arm import Config, ConfigError, MobileArm, SafetyFilter


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "robot.toml"
    p.write_text(text)
    return p


def test_defaults_and_overrides(tmp_path: Path) -> None:
    assert Config.load().filter.dt == 0.02
    cfg = Config.load(
        write(tmp_path, "[filter]\ndt = 0.01\ngamma = 50\n[robot]\nlink_radius = 0.05\n")
    )
    assert cfg.filter.dt == 0.01 and cfg.filter.gamma == 50.0 and cfg.robot.link_radius == 0.05
    assert cfg.limits == Config().limits
    robot = MobileArm.load(config=cfg)
    assert robot.edge_radii[0] == 0.05
    assert SafetyFilter(robot).dt == 0.01


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[filter]\ndtt = 0.01\n", "dtt"),
        ("[filter]\ndt = 'fast'\n", "filter.dt"),
        ("[robot]\nbase_size = [0.4, 0.3]\n", "robot.base_size"),
        ("[robot]\nbase_size = [0.4, 0.3, true]\n", r"robot.base_size\[2\]"),
        ("[nonsense]\nx = 1\n", "nonsense"),
        ("[filter\n", "not valid TOML"),
        ("filter = 3\n", r"\[filter\] must be a table"),
        ("[robot]\nlink_radius = -0.05\n", r"robot.link_radius = -0.05: expected a radius in"),
        # physically implausible values (accepted before, then a 300-digit margin in mm)
        ("[robot]\nbase_size = [0.42, 0.4, 1e300]\n", r"robot.base_size.*\(0, 5\] m"),
        ("[robot]\nbase_size = [0.42, 0.4, inf]\n", r"robot.base_size"),
        ("[filter]\ndt = 5\n", r"filter.dt = 5.0: expected value\(s\) in \(0, 1\] s"),
        ("[mecanum]\nwheel_radius = 3\n", r"mecanum.wheel_radius.*\(0, 0.5\] m"),
        ("[limits]\nbase_velocity = [0.5, 0.5, 1e9]\n", r"limits.base_velocity"),
        ("[filter]\nmargin = -0.5\n", "filter.margin"),
        ("[filter]\ndt = 0\n", "filter.dt"),
        ("[limits]\nbase_travel = [-1, 1, 1]\n", "limits.base_travel"),
        ("[limits]\njoint_velocity = [0.5]\n", "limits.joint_velocity.*6 values"),
        ("[limits]\njoint_velocity = [1, 1, 1, 1, 1, -1]\n", "limits.joint_velocity"),
        ("[mecanum]\nhalf_track = 0\n", "mecanum.half_track"),
        ("[robot]\nlink_radii = [0.03, 0.03]\n", r"robot.link_radii.*4 radii"),
        ("[robot]\nlink_radii = [0.03, 0.03, -0.01, 0.03]\n", r"robot.link_radii"),
        ("[robot]\nprotect = 'camera'\n", r"robot.protect = 'camera'.*whole_robot"),
        ("[robot]\ncamera_size = [0.09, 0, 0.025]\n", r"robot.camera_size"),
        ("[robot]\ntool_size = [0.05, 0.03]\n", r"robot.tool_size"),
        ("[filter]\nsolver = 'osqp'\n", r"filter.solver = 'osqp'.*daqp.*proxqp"),
    ],
)
def test_bad_entries_name_the_key(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        Config.load(write(tmp_path, text))


def test_whole_robot_entries_reach_the_model(tmp_path: Path) -> None:
    text = (
        "[robot]\nlink_radii = [0.02, 0.05, 0.03, 0.01]\ntool_size = [0.04, 0.04, 0.1]\n"
        "[filter]\nsolver = 'proxqp'\n"
    )
    cfg = Config.load(write(tmp_path, text))
    robot = MobileArm.load(config=cfg)
    assert robot.link_radii.tolist() == [0.02, 0.05, 0.03, 0.01]
    tool = robot.edge_points(robot.neutral())[robot.boxes["tool"]]
    assert np.ptp(tool[:, 2]) == pytest.approx(0.1)  # the gripper hangs 0.1 m below J6
    assert SafetyFilter(robot, config=cfg).solver.backend == "proxqp"


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        Config.load(tmp_path / "nope.toml")


def test_within_has_an_open_or_a_closed_lower_bound() -> None:
    from types import SimpleNamespace

    from mobile_arm.config import within

    obj = SimpleNamespace(a=0.0, b=(1.0, 2.0))
    within("s", obj, {"a": (0.0, 1.0, "m")}, low_open=False)
    with pytest.raises(ConfigError, match=r"s.a = 0.0: expected value\(s\) in \(0, 1\] m"):
        within("s", obj, {"a": (0.0, 1.0, "m")})
    with pytest.raises(ConfigError, match=r"s.b = \(1.0, 2.0\): expected value\(s\) in \[0, 1\]"):
        within("s", obj, {"b": (0.0, 1.0, "")}, low_open=False)
