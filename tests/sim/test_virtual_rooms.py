"""Reviewers' rooms through the daemon's loop on a virtual clock (`run --sim --clock virtual`):
a 0.55 m door for the 0.40 m base is driven through with every edge point in its safe set
(was: a corridor replanned while the robot moved was adopted with J6 7 mm inside its first
set and moving toward that face at 0.4 m/s; the base, ramping its speed down, coasted 5 cm out
of it, and the filter's brake ended the run as a fault, exit 4)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mobile_arm.cli import main
from mobile_arm.exit_codes import for_outcome

DOOR_055 = """\
# wall at x=1.6 with a 0.55 m door centred at y=0.07
[workspace]
lower = [-0.6, -1.2, -0.01]
upper = [3.2, 1.2, 1.2]
[start]
q = [0, 0, 0, 0, 0, 0, 0, 0, 0]
[goal]
region = { lower = [2.4, -0.3], upper = [2.9, 0.3] }
[[obstacles]]
center = [1.6, -0.7025, 0.5]
half_sizes = [0.06, 0.49749999999999994, 0.5]
[[obstacles]]
center = [1.6, 0.7725, 0.5]
half_sizes = [0.06, 0.4275, 0.5]
"""


def test_a_narrow_door_keeps_every_edge_point_in_its_safe_set(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The door room on the perceived map: no fault (no edge point outside its set), no true
    collision; the exit status is the outcome's."""
    path = tmp_path / "door_055.toml"
    path.write_text(DOOR_055)
    code = main(["run", "--sim", "--clock", "virtual", "--scene", str(path), "--json"])
    s = json.loads(capsys.readouterr().out)
    assert s["map"] == "perceived" and s["true_collisions"] == 0, s["reason"]
    assert s["outcome"] != "fault" and "outside" not in s["reason"], s["reason"]
    assert code == for_outcome(s["outcome"])
