"""Things on the floor lower than the base, through the daemon's loop on a virtual clock: a
reviewer's room with a plate 2.5 cm tall across the whole path is never driven over (was: the
plate's returns counted as the floor, its space observed free, and the base box hit it)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mobile_arm.cli import main
from mobile_arm.exit_codes import for_outcome
from mobile_arm.model.robot import MobileArm
from mobile_arm.planning.scene import load_scene

LOW_PLATE = """\
# a flat plate 2.5 cm tall (under the detector's ground_contact, 3 cm) across the whole path
[workspace]
lower = [-0.6, -1.2, -0.01]
upper = [3.0, 1.2, 1.2]
[start]
q = [0, 0, 0, 0, 0, 0, 0, 0, 0]
[goal]
region = { lower = [2.0, -0.3], upper = [2.5, 0.3] }
[[obstacles]]
center = [1.2, 0.0, 0.0125]
half_sizes = [0.25, 1.2, 0.0125]
"""


def test_a_low_plate_across_the_path_is_never_driven_over(
        tmp_path: Path, robot: MobileArm, capsys: pytest.CaptureFixture[str]) -> None:
    """`run --sim --clock virtual --scene` on the perceived map: no true collision, and not
    reached (the plate spans the workspace: no way to the goal but over it); the exit status
    is the outcome's. It was `collision`, exit 4, 2.5 cm deep (the base box, from z = 0)."""
    path = tmp_path / "low_plate.toml"
    path.write_text(LOW_PLATE)
    scene = load_scene(path)
    (plate,) = scene.obstacles
    y = plate.center[1] + np.array([-1, 1]) * plate.half_sizes[1]
    assert y[0] <= scene.lower[1] and y[1] >= scene.upper[1]  # wall to wall
    q0, q1 = scene.start_q, scene.start_q.copy()
    q1[:2] = np.mean(scene.goal_region, axis=0)
    assert min(robot.distances(q0 + f * (q1 - q0), [plate]).min()
               for f in np.linspace(0, 1, 30)) < 0  # the straight way crosses it
    code = main(["run", "--sim", "--clock", "virtual", "--scene", str(path), "--json"])
    s = json.loads(capsys.readouterr().out)
    assert s["map"] == "perceived" and s["true_collisions"] == 0, s["reason"]
    assert s["true_min_clearance_m"] >= 0.0
    assert s["outcome"] not in ("collision", "reached") and code == for_outcome(s["outcome"])
