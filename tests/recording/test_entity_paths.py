"""The README's entity paths are what recordings hold: each command's recording read back with
Rerun's reader (`demo`, `check`, `perceive` on the synthetic source, `sim arm`), and every path
the README's "Recordings" section names is found in one of them (`run`'s region ellipsoids
aside: a daemon run is too slow here; `tests/sim/test_run_sim.py` runs it)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from mobile_arm.cli import main
from tests.reference.rerun import read

README = Path(__file__).resolve().parents[2] / "README.md"
ROBOT = {"world/robot/edge_points", "world/robot/links", "world/robot/tool",
         "control/u_nominal", "control/u_safe", "control/status", "control/active",
         "world/safe_set/current", "log", "run/summary"}
PLANNING = {"world/obstacles", "world/safe_set/corridor/0", "world/goal_region",
            "world/goal_region/outline"}
CAMERA = {"world/camera", "world/camera/rgb", "world/camera/depth", "world/camera/mask",
          "world/camera_decimated"}
RUN_ONLY = ("…/ellipsoid",)  # `run`'s corridor regions carry their inscribed ellipsoids


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> dict[str, set[str]]:
    """command -> the entity paths of its recording (no leading slash)."""
    folder = tmp_path_factory.mktemp("entities")
    runs = {"demo": ["demo"], "check": ["check", "--steps", "5"],
            "perceive": ["perceive", "--frames", "2", "--quiet"],
            "sim arm": ["sim", "arm", "--joints", "2", "--json"]}
    out = {}
    for name, argv in runs.items():
        path = folder / f"{name.replace(' ', '_')}.rrd"
        assert main([*argv, "--record", str(path)]) in (0, 3), name
        out[name] = {p.lstrip("/") for p in read(path)}
    return out


def test_each_command_records_what_the_readme_says(recorded: dict[str, set[str]]) -> None:
    demo, check, perceive, arm = (recorded[k] for k in ("demo", "check", "perceive", "sim arm"))
    grasp = {"world/target", "world/goal_region/poses", "world/workspace"}
    assert ROBOT | PLANNING | grasp <= demo and not CAMERA & demo  # no camera in demo.rrd
    assert {f"timing/{s}_ms" for s in ("planner", "filter", "check", "iris", "grasp_filter",
                                       "grasp_check")} <= demo
    assert check >= ROBOT and not PLANNING & check
    assert arm >= ROBOT | PLANNING and not grasp & arm
    assert CAMERA | {"world/obstacles", "world/target", "world/truth/obstacles",
                     "world/truth/target"} <= perceive
    assert any(p.startswith("world/robot/model/") for p in demo & check & arm)


def test_every_path_the_readme_names_is_recorded(recorded: dict[str, set[str]]) -> None:
    section = README.read_text().split("## Recordings", 1)[1].split("\n## ", 1)[0]
    named = set(re.findall(r"`((?:world|control|timing|run)/[\w/<>.…]*|log)`", section))
    images = re.search(r"`world/camera` \(([^)]*)\)", section)[1]  # (...; `/rgb` JPEG, ...)
    named |= {f"world/camera{s}" for s in re.findall(r"`(/\w+)`", images)}
    everything = set().union(*recorded.values())
    for path in sorted(named):
        if path.startswith(RUN_ONLY):
            continue
        pattern = re.escape(path).replace(re.escape("…"), ".*")
        pattern = re.sub(r"<\w+>", "[^/]+", pattern.replace("\\<", "<").replace("\\>", ">"))
        assert any(re.fullmatch(pattern, p) for p in everything), path
    assert {"world/camera_decimated", "world/goal_region/poses", "world/truth/target",
            "world/camera/rgb"} <= named
