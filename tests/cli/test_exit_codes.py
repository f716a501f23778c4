"""One exit-code scheme for every command (`mobile_arm.exit_codes`), outputs that never
overwrite inputs, and strict JSON (issue: operator-grade, second pass)."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mobile_arm.cli import main
from mobile_arm.exit_codes import ExitCode, for_outcome
from mobile_arm.jsonout import dumps, jsonable

SCENE = """
[workspace]
lower = [-0.5, -0.5, -0.01]
upper = [3.0, 2.0, 1.2]
[goal]
region = { lower = [2.2, 1.2], upper = [2.8, 1.8] }
"""


def usage_code(*argv: str) -> int:
    with pytest.raises(SystemExit) as e:
        main(list(argv))
    return int(e.value.code)


@pytest.mark.parametrize("argv", [
    ("sim", "arm", "--joints", "7"), ("sim", "arm", "--seed", "abc"),
    ("sim", "arm", "--seed", "-5"), ("sim", "maze", "--length", "0"),
    ("sim", "maze", "--length", "inf"), ("demo", "--task", "fly"), ("check", "--steps", "0"),
    ("perceive", "--frames", "0"), ("perceive", "--seed", "-1"),
    ("no-such-command",),
])
def test_every_command_line_mistake_is_usage(argv: tuple[str, ...]) -> None:
    """Malformed and out-of-range values alike: 2, never an outcome's code."""
    assert usage_code(*argv) == ExitCode.USAGE == 2


def test_outcomes_have_their_own_codes() -> None:
    assert [for_outcome(o) for o in ("reached", "grasped", "done")] == [0, 0, 0]
    assert for_outcome("collision") == ExitCode.FAULT == 4
    for outcome in ("no_corridor", "stalled", "infeasible", "timeout", None):
        assert for_outcome(outcome) == ExitCode.NOT_ACHIEVED == 3
    assert len({int(c) for c in (ExitCode.DONE, ExitCode.BAD_INPUT, ExitCode.USAGE,
                                 ExitCode.NOT_ACHIEVED, ExitCode.FAULT)}) == 5


def test_bad_input_file_is_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "arm", "--scene", str(tmp_path)]) == ExitCode.BAD_INPUT
    assert "is a folder, expected a TOML file" in capsys.readouterr().err
    binary = tmp_path / "b.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    assert main(["sim", "arm", "--scene", str(binary)]) == ExitCode.BAD_INPUT
    err = capsys.readouterr().err
    assert "not UTF-8 text" in err and "codec" not in err


def test_goal_with_region_and_target_is_refused(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "both.toml"
    path.write_text(SCENE.replace("[goal]\n", "[goal]\ntarget = [2.5, 1.5, 0.05]\n"))
    assert main(["sim", "arm", "--scene", str(path)]) == ExitCode.BAD_INPUT
    assert "not both" in capsys.readouterr().err


def test_rod_scene_length_as_the_command_line(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "rod.toml"
    path.write_text('[robot]\nkind = "rod"\nlength = 99\n[workspace]\nlower = [0, 0]\n'
                    'upper = [10, 10]\n[start]\nq = [1, 1, 0]\n'
                    '[goal]\nregion = { lower = [8, 8], upper = [9, 9] }\n')
    assert main(["sim", "maze", "--scene", str(path)]) == ExitCode.BAD_INPUT
    assert "(0, 10] m" in capsys.readouterr().err


@pytest.mark.parametrize("link", [False, True])
def test_an_output_never_overwrites_an_input(tmp_path: Path, link: bool,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    scene = tmp_path / "victim.toml"
    scene.write_text(SCENE)
    out = scene
    if link:
        out = tmp_path / "alias.rrd"
        out.symlink_to(scene)
    before = scene.read_bytes()
    assert main(["sim", "arm", "--scene", str(scene), "--record", str(out)]) == 1
    assert "same file as --scene" in capsys.readouterr().err
    assert scene.read_bytes() == before


def test_config_and_outputs_are_distinct(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("[filter]\ndt = 0.02\n")
    assert main(["--config", str(cfg), "sim", "maze", "--trajectory", str(cfg)]) == 1
    assert "same file as --config" in capsys.readouterr().err
    assert cfg.read_text() == "[filter]\ndt = 0.02\n"
    same = tmp_path / "same.out"
    assert main(["sim", "maze", "--record", str(same), "--trajectory", str(same)]) == 1
    assert "--trajectory" in capsys.readouterr().err and not same.exists()


def test_json_is_strict() -> None:
    value = {"median": math.nan, "p99": math.inf, "a": np.float64(1.5), "v": np.arange(2),
             "e": ExitCode.FAULT, "n": [np.nan, -np.inf]}
    assert jsonable(value) == {"median": None, "p99": None, "a": 1.5, "v": [0, 1], "e": 4,
                               "n": [None, None]}
    assert json.loads(dumps(value), parse_constant=pytest.fail)["median"] is None


def test_sim_json_outcome_and_exit_code(tmp_path: Path) -> None:
    """A run whose goal lies behind a wall: strict JSON, outcome and exit code agree."""
    path = tmp_path / "walled.toml"
    path.write_text(SCENE + "[[obstacles]]\ncenter = [2.0, 0.75, 0.6]\n"
                    "half_sizes = [0.05, 1.3, 0.6]\n")
    proc = subprocess.run([sys.executable, "-m", "mobile_arm.cli", "sim", "arm", "--scene",
                           str(path), "--joints", "1", "--json"], capture_output=True,
                          text=True, timeout=120, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    out = json.loads(proc.stdout, parse_constant=pytest.fail)  # NaN / Infinity rejected
    assert out["outcome"] != "reached"
    assert proc.returncode == for_outcome(out["outcome"]) == ExitCode.NOT_ACHIEVED, proc.stderr


# -- review findings ---------------------------------------------------------------------------

MA = [sys.executable, "-m", "mobile_arm.cli"]


def test_a_config_named_output_never_overwrites_the_config(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]
                                                           ) -> None:
    """[daemon] record = the config file itself replaced it with a recording."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[daemon]\nrecord = "{cfg}"\n')
    before = cfg.read_bytes()
    assert main(["--config", str(cfg), "run", "--sim", "--no-grasp"]) == ExitCode.BAD_INPUT
    assert "same file as --config" in capsys.readouterr().err and cfg.read_bytes() == before


def test_record_never_overwrites_the_config_s_scene(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    scene = tmp_path / "s.toml"
    scene.write_text(SCENE)
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[daemon]\nscene = "{scene}"\n')
    argv = ["--config", str(cfg), "run", "--sim", "--no-grasp", "--record", str(scene)]
    assert main(argv) == ExitCode.BAD_INPUT
    assert "same file as [daemon] scene" in capsys.readouterr().err
    assert scene.read_text() == SCENE


@pytest.mark.parametrize("argv", [
    ["sim", "arm", "--scene", "{fifo}"], ["--config", "{fifo}", "check"],
    ["check", "--steps", "10", "--record", "{fifo}"],
])
def test_a_pipe_is_refused_not_waited_on(tmp_path: Path, argv: list[str]) -> None:
    fifo = tmp_path / "ff"
    os.mkfifo(fifo)
    proc = subprocess.run(MA + [a.format(fifo=fifo) for a in argv], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 1 and "is a pipe or socket" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_an_output_that_is_standard_output_is_refused(tmp_path: Path) -> None:
    with (tmp_path / "out.txt").open("w") as out:
        proc = subprocess.run([*MA, "check", "--steps", "5", "--record", "/dev/stdout"],
                              stdout=out, stderr=subprocess.PIPE, text=True, timeout=60)
    assert proc.returncode == 1 and "standard output" in proc.stderr
    assert (tmp_path / "out.txt").read_text() == ""


@pytest.mark.parametrize("argv", [
    ("check", "--live", "garbage"), ("check", "--live", "serve:99999"),
    ("run", "--sim", "--seed", "-1"), ("demo", "--no-record", "--record", "x.rrd"),
    ("--config", "a.toml", "check", "--config", "b.toml"),
])
def test_more_command_line_mistakes_are_usage(argv: tuple[str, ...], tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    try:
        code = main(list(argv))
    except SystemExit as e:
        code = int(e.code)
    assert code == ExitCode.USAGE, capsys.readouterr().err
    assert capsys.readouterr().out == "" and not (tmp_path / "x.rrd").exists()


def test_ctrl_c_before_the_recorder_opened_says_not_written(tmp_path: Path) -> None:
    proc = subprocess.Popen([*MA, "check", "--steps", "100000", "--record", "c.rrd"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    assert proc.stdout is not None
    for line in proc.stdout:  # the model is loaded; the recorder opens next
        if line.startswith("model:"):
            break
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, (proc.returncode, err)
    assert re.search(r"(interrupted before the run started; recording c\.rrd not written|"
                     r"interrupted at tick \d+; recording written to c\.rrd)", err), err


def test_the_interrupted_line_never_claims_a_tick_the_file_lacks(tmp_path: Path) -> None:
    from mobile_arm.recording.inspect import inspect_recording

    proc = subprocess.Popen([*MA, "check", "--steps", "100000", "--record", "c.rrd"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith("camera at"):
            break
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    claimed = int(re.search(r"recording written to c\.rrd \(ticks 0\.\.(\d+)\)", err).group(1))
    assert claimed <= inspect_recording(tmp_path / "c.rrd")["last_tick"]  # never a tick it lacks


def test_a_start_in_collision_is_a_fault_with_its_clearance(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]
                                                            ) -> None:
    """It exited 3 ("safe throughout") with 0 collisions; the start pose is part of the run."""
    path = tmp_path / "in.toml"
    path.write_text(SCENE + "[[obstacles]]\ncenter = [0.0, 0.0, 0.2]\n"
                    "half_sizes = [0.3, 0.3, 0.2]\n")
    assert main(["sim", "arm", "--scene", str(path), "--json"]) == ExitCode.FAULT
    out = json.loads(capsys.readouterr().out)
    assert out["outcome"] == "infeasible" and "start is in collision" in out["reason"]
    assert out["collisions"] == 1 and out["min_clearance_m"] < 0
    assert for_outcome("reached", collisions=1) == ExitCode.FAULT


def test_a_locked_joint_outside_the_firmware_limits_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """J2 locked at 80° (firmware 70°) once ran and 'reached' with the arm there all along; a
    start outside the joint ranges, locked joints included, is now a bad scene file refused at
    load (exit 1, nothing run, no JSON outcome), naming the entry, its value and J2's range in
    the file's units (rad)."""
    path = tmp_path / "j2.toml"
    path.write_text('[robot]\njoints = ["J1", "J3"]\n' + SCENE.replace(
        "[goal]", "[start]\nq = [0, 0, 0, 0, 1.3962634015954636, 0, 0, 0, 0]\n[goal]"))
    assert main(["sim", "arm", "--scene", str(path), "--json"]) == ExitCode.BAD_INPUT
    captured = capsys.readouterr()
    assert captured.out == ""
    errors = [line for line in captured.err.splitlines() if line.strip()]
    assert len(errors) == 1 and errors[0].startswith(f"mobile-arm sim: error: scene file {path}: ")
    assert "start.q[4] = 1.3962634015954636: expected J2 within its range [-0.5236, 1.222] rad" \
        in errors[0]
