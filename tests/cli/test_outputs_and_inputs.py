"""Issue 18, second review: a default output is checked as an explicit one (never overwrites
an input or another output), and inputs that are not regular files, or too large, are refused
in one line before they are read. Each over a subprocess, as a user runs it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from mobile_arm.config import MAX_TEXT_BYTES

CLI = [sys.executable, "-m", "mobile_arm.cli"]


def _run(*argv: str, cwd: Path, stdin: int | None = subprocess.DEVNULL
         ) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *argv], cwd=cwd, capture_output=True, text=True, timeout=60,
                          stdin=stdin)


def test_the_default_recording_never_overwrites_the_config(tmp_path: Path) -> None:
    config = tmp_path / "cfg.toml"
    config.write_text("[filter]\ndt = 0.02\n")
    os.link(config, tmp_path / "demo.rrd")
    proc = _run("--config", "cfg.toml", "demo", cwd=tmp_path)
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1
    assert "demo.rrd is the same file as --config cfg.toml" in proc.stderr
    assert config.read_text() == "[filter]\ndt = 0.02\n"
    assert "written" not in proc.stdout + proc.stderr


def test_the_default_recording_is_no_other_output(tmp_path: Path) -> None:
    proc = _run("demo", "--trajectory", "demo.rrd", cwd=tmp_path)
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1
    assert "demo.rrd is the same file as --trajectory demo.rrd" in proc.stderr
    assert not (tmp_path / "demo.rrd").exists()


@pytest.mark.parametrize("argv, expected", [
    (("sim", "arm", "--scene", "/dev/zero"), "scene file /dev/zero is a device"),
    (("sim", "arm", "--scene", "/dev/urandom"), "scene file /dev/urandom is a device"),
    (("--config", "/dev/zero", "check"), "config file /dev/zero is a device"),
    (("config", "--check", "/dev/zero"), "config file /dev/zero is a device"),
    (("sim", "arm", "--scene", "big.toml"), "scene file big.toml is larger than 1 MiB"),
    (("--config", "big.toml", "check"), "config file big.toml is larger than 1 MiB"),
])
def test_inputs_that_are_no_regular_file_or_too_large_are_refused(
        tmp_path: Path, argv: tuple[str, ...], expected: str) -> None:
    (tmp_path / "big.toml").write_text("#" * (MAX_TEXT_BYTES + 1))
    proc = _run(*argv, cwd=tmp_path)
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1, proc.stderr
    assert expected in proc.stderr and "Traceback" not in proc.stderr


def test_config_from_a_terminal_or_pipe_on_stdin_is_refused(tmp_path: Path) -> None:
    proc = _run("--config", "/dev/stdin", "check", cwd=tmp_path, stdin=subprocess.PIPE)
    assert proc.returncode == 1 and "is a pipe or socket" in proc.stderr
    proc = _run("--config", "/dev/stdin", "check", cwd=tmp_path)  # /dev/null: a device
    assert proc.returncode == 1 and "config file /dev/stdin is a device" in proc.stderr


@pytest.mark.parametrize("argv, expected", [
    (("arm", "move", "1", "2", "3"), "argument J: expected 6 joint angles J1..J6 in degrees"),
    (("arm", "move", "nan", "0", "0", "0", "0", "0"), "argument J1: expected a number in"),
    (("arm", "move", "--speed", "-5", "0", "0", "0", "0", "0", "0"), "argument --speed:"),
    (("base", "drive", "a", "0", "0"), "argument vx: expected a number in [-10, 10] m/s, got a"),
    (("base", "drive", "0.1", "0", "0", "--duration", "0"), "argument --duration:"),
    (("arm", "--baud", "12345", "status"), "argument --baud: expected a standard baud rate"),
    (("sim-hw", "--homing-time", "-1"), "argument --homing-time:"),
])
def test_malformed_driver_values_are_usage_errors(tmp_path: Path, argv: tuple[str, ...],
                                                  expected: str) -> None:
    port = () if argv[0] == "sim-hw" else ("--port", "/dev/nonexistent")  # never opened
    proc = _run(*argv, *port, cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert expected in proc.stderr


SCENE = """\
[workspace]
lower = [-1.0, -1.0, -0.01]
upper = [1.0, 1.0, 1.2]
[start]
q = [0, 0, 0, 0, 0, 0, 0, 0, {j6}]
[goal]
region = {{ lower = [-0.3, -0.3], upper = [0.3, 0.3] }}
"""


def test_a_scene_starting_outside_a_joint_range_is_refused_at_load(tmp_path: Path) -> None:
    (tmp_path / "far.toml").write_text(SCENE.format(j6=99))
    proc = _run("sim", "arm", "--scene", "far.toml", cwd=tmp_path)
    assert proc.returncode == 1 and proc.stderr.count("\n") == 1, proc.stderr
    assert "start.q[8] = 99.0: expected J6 within its range [-3.142, 3.142] rad" in proc.stderr
    # the config's own (narrower) soft limits are the range
    (tmp_path / "near.toml").write_text(SCENE.format(j6=1.0))
    (tmp_path / "cfg.toml").write_text("[limits]\njoint_range_deg = [[-100, 160], [-30, 70], "
                                       "[-170, 60], [-350, 350], [-205, 36], [-45, 45]]\n")
    proc = _run("--config", "cfg.toml", "sim", "arm", "--scene", "near.toml", cwd=tmp_path)
    assert proc.returncode == 1 and "J6 within its range [-0.7854, 0.7854] rad" in proc.stderr
