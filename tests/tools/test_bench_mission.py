"""tools/bench_mission.py: seeded rooms through the daemon on a virtual clock, each true
trajectory re-checked by coal every sample; per room and total lines, both maps side by side."""

from __future__ import annotations

import functools
import json
import runpy
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mobile_arm.planning.scene import random_room

TOOLS = Path(__file__).parents[2] / "tools"


@functools.cache
def tool() -> dict[str, Any]:
    return runpy.run_path(str(TOOLS / "bench_mission.py"))


def test_rooms_cycle_the_joint_cases_then_the_grasp_rooms() -> None:
    rooms = tool()["rooms"](6, 2, 10)
    assert [r[2] for r in rooms[:6]] == ["1", "2", "3", "4", "full", "1"]
    assert [r[:2] for r in rooms] == [("region", s) for s in range(10, 16)] + [
        ("grasp", 10), ("grasp", 11)]


def test_the_clearance_check_finds_a_planted_collision(robot) -> None:
    scene = random_room(0)
    q = np.array([scene.start_q, scene.start_q])
    q[1, :2] = scene.obstacles[0].center[:2]  # the base inside a box
    clear = tool()["true_clearances"](robot, scene, q)
    assert clear[0] > 0 > clear[1]


def test_a_fault_exits_4_a_mission_outcome_as_for_outcome() -> None:
    expected = tool()["expected_exit"]
    assert [expected(o) for o in ("reached", "grasped", "no_corridor", "collision", "fault")] == [
        0, 0, 3, 4, 4]


def test_a_missed_target_is_named() -> None:
    t = {"true_collisions": 1, "goal_pct": 100.0, "exit_mismatches": 0}
    assert [ok for ok, _ in tool()["targets"](t)] == [False, True, True]


def test_one_room_on_the_true_map(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bench.json"
    assert tool()["main"](["--scenes", "1", "--grasp-scenes", "0", "--map", "truth",
                           "--seed", "2", "--json", str(out)]) == 0
    text, err = capsys.readouterr()
    assert "[1/1] region 2 (1) truth" in err  # progress on stderr
    assert text.splitlines()[0].startswith("region seed    2 joints 1     truth: reached")
    assert "TOTAL truth: 1 rooms: 0 true collisions" in text
    assert "OK  truth: 0 true collisions (target 0)" in text and "MISSED" not in text
    data = json.loads(out.read_text())
    (run,) = data["runs"]["truth"]
    assert run["true_collisions"] == 0 == run["world_collisions"] and run["exit_ok"]
    assert run["samples"] > 100 and run["mission_s"] > 2 and run["wall_per_sim_s"] < 1
    assert data["totals"]["truth"]["goal_pct"] == 100.0
