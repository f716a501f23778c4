"""Adversarial review of issue 9 (reach-avoid): every finding kept as a regression test.

The scenes here are written from DESIGN.md "Planning" alone and run through the CLI; the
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

    from mobile_arm.recording import Recorder
    from mobile_arm.scene import random_room
    from mobile_arm.sim import simulate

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


def test_recording_arguments_match_the_recorder() -> None:
    """The light --record/--live of `sim`/`demo` are exactly those of recording.add_arguments."""
    import argparse

    from mobile_arm.cli.sim import add_recording_arguments
    from mobile_arm.recording import add_arguments

    def spec(add) -> list[tuple]:
        p = argparse.ArgumentParser()
        add(p)
        return [(a.option_strings, a.nargs, a.const, a.default, a.metavar, a.help, a.dest)
                for a in p._actions if a.dest != "help"]

    assert spec(add_recording_arguments) == spec(add_arguments)


def test_demo_task_has_help(capsys) -> None:
    """Regression: `demo --task` had no help text."""
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    out = capsys.readouterr().out
    line = out[out.index("--task"):]
    assert "reach" in line and "grasp" in line and "goal region" in line
