"""`mobile-arm sim-hw`, `arm …` and `base …` against the simulators."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from drivers.sim.mecanum import MecanumSim
from drivers.sim.mirobot import MirobotSim
from mobile_arm.cli import main
from tests.reference.drivers import *  # noqa: F403  (fixtures)


def test_arm_commands(arm_sim: MirobotSim, capsys: pytest.CaptureFixture[str]) -> None:
    port = ["arm", "--port", arm_sim.path]
    assert main([*port, "status"]) == 0
    assert "Alarm" in capsys.readouterr().out
    assert main([*port, "home"]) == 0
    assert main([*port, "move", "10", "5", "-5", "0", "-10", "20", "--speed", "90"]) == 0
    out = capsys.readouterr().out
    assert "Idle" in out and "10.000" in out and "20.000" in out
    assert main([*port, "move", "150", "0", "0", "0", "0", "0"]) == 1
    assert "outside limits" in capsys.readouterr().err
    assert main([*port, "tool", "suction"]) == 0
    assert arm_sim.pump == 1000


def test_base_commands(base_sim: MecanumSim, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["base", "--port", base_sim.path, "drive", "0.2", "0", "0.3",
                 "--duration", "0.6"]) == 0
    out = capsys.readouterr().out
    assert "before the stop: vx=+0.200" in out and "odometry" in out
    assert out.split("after the stop:")[1].startswith("\nbase     standing still")
    assert main(["base", "--port", base_sim.path, "status"]) == 0
    assert "battery 24.50 V" in capsys.readouterr().out


def test_missing_port_is_an_operator_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["arm", "--port", "/dev/nonexistent", "status"]) == 1
    assert "cannot open Mirobot port" in capsys.readouterr().err


def test_sim_hw_prints_both_paths() -> None:
    proc = subprocess.Popen([sys.executable, "-m", "mobile_arm.cli", "sim-hw"],
                            stdout=subprocess.PIPE, text=True)
    try:
        arm_line, base_line = proc.stdout.readline(), proc.stdout.readline()
        assert arm_line.startswith("mirobot: /dev/pts/")
        assert base_line.startswith("mecanum: /dev/pts/")
        assert main(["arm", "--port", arm_line.split()[1], "home"]) == 0
        assert main(["base", "--port", base_line.split()[1], "status"]) == 0
    finally:
        proc.terminate()
        assert proc.wait(timeout=5) == 0
        proc.stdout.close()


# -- read-only commands write no command byte; the device is identified before any write -------

def test_status_into_a_closed_output_stops_nothing(arm_sim: MirobotSim) -> None:
    """`arm status | head -1` while the arm moves: the closed pipe ends the command (141) and
    neither holds nor resets the arm."""
    import os

    port = ["arm", "--port", arm_sim.path]
    assert main([*port, "home"]) == 0
    assert main([*port, "move", "60", "0", "0", "0", "0", "0", "--speed", "20", "--no-wait"]) == 0
    read, write = os.pipe()
    os.close(read)  # the reader is gone before the status is printed
    try:
        proc = subprocess.run([sys.executable, "-m", "mobile_arm.cli", *port, "status"],
                              stdout=write, stderr=subprocess.PIPE, text=True, timeout=30)
    finally:
        os.close(write)
    assert proc.returncode == 141 and "arm stopped" not in proc.stderr, proc.stderr
    assert not arm_sim.event_times("rt", "!") and not arm_sim.event_times("rt", "reset")
    assert arm_sim.state == "Run"


def test_base_status_on_the_arm_port_says_so_and_writes_nothing(
        arm_sim: MirobotSim, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["base", "--port", arm_sim.path, "status"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is not a Mecanum base" in err, err
    assert arm_sim.bytes_in == 0  # not a byte (a zero-velocity frame was written before)


def test_arm_status_on_the_base_port_says_so_and_writes_nothing(
        base_sim: MecanumSim, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["arm", "--port", base_sim.path, "status"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is not a Mirobot" in err and "base's port" in err, err
    assert base_sim.bytes_in == 0  # neither the line flush nor `?` reached the base


def test_base_status_writes_nothing(base_sim: MecanumSim,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["base", "--port", base_sim.path, "status"]) == 0
    assert "battery 24.50 V" in capsys.readouterr().out
    assert base_sim.bytes_in == 0  # no zero-velocity frame on close: it commanded nothing


def test_tool_on_a_locked_arm_is_refused(arm_sim: MirobotSim,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    assert arm_sim.state == "Alarm"
    assert main(["arm", "--port", arm_sim.path, "tool", "suction"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the axes are locked (Alarm), nothing sent" in err, err
    assert arm_sim.pump == 0 and not arm_sim.event_times("line", "M3S1000")


def test_progress_goes_to_stderr(base_sim: MecanumSim, tmp_path: Path,
                                 capsys: pytest.CaptureFixture[str],
                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """`base drive` and `arm home` say how far they are on stderr, never in their result on
    stdout (PRINT_PERIOD shortened so a short drive has some)."""
    from mobile_arm.cli import drivers as cli_drivers

    monkeypatch.setattr(cli_drivers, "PRINT_PERIOD", 0.1)
    assert main(["base", "--port", base_sim.path, "drive", "0.2", "0", "0", "--duration",
                 "0.6"]) == 0
    out, err = capsys.readouterr()
    assert "mobile-arm base: driving:" in err and "of 0.6 s; measured vx=" in err
    assert "driving:" not in out and "odometry" in out
    with MirobotSim(homing_time=0.8, link=tmp_path / "arm") as arm_sim:
        assert main(["arm", "--port", arm_sim.path, "home"]) == 0
    out, err = capsys.readouterr()
    assert "mobile-arm arm: homing:" in err and "homing:" not in out and "homed in" in out
