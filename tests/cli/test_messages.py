"""What the command line says: every --help, and bad input answered in one clear line with the
offending value, what was expected, in the units the user typed (issue 8)."""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from drivers.contracts import Tool
from drivers.mirobot import MirobotDriver
from drivers.sim.mecanum import MecanumSim
from drivers.sim.mirobot import MirobotSim
from mobile_arm.cli import build_parser, main
from mobile_arm.cli.common import operator_text
from tests.reference.drivers import *  # noqa: F403  (fixtures)
from tests.reference.drivers import FAST

CLI = [sys.executable, "-m", "mobile_arm.cli"]


def _parsers() -> list[tuple[list[str], argparse.ArgumentParser, str]]:
    """(argv prefix, parser, its one-line help) of every command and action."""
    out = []

    def walk(prefix: list[str], parser: argparse.ArgumentParser) -> None:
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                helps = {a.dest: a.help for a in action._choices_actions}
                for name, p in action.choices.items():
                    out.append(([*prefix, name], p, helps.get(name) or ""))
                    walk([*prefix, name], p)

    walk([], build_parser())
    return out


PARSERS = _parsers()


def _one_error_line(err: str, command: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    errors = [line for line in lines if ": error: " in line]
    assert len(errors) == 1, err
    assert errors[0].startswith(f"mobile-arm {command}"), err
    for bad in ("Traceback", "array(", "recover()", "np.float64", "Warning:", ".py:"):
        assert bad not in err, (bad, err)
    return errors[0]


def _usage_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err  # one line, not the usage block
    return err


# -- help, version, config position -------------------------------------------------------------

def test_every_command_and_action_has_a_one_line_help() -> None:
    names = {" ".join(argv) for argv, _, _ in PARSERS}
    assert {"check", "sim-hw", "arm", "arm status", "arm move", "arm stop", "arm home",
            "arm unlock", "arm tool", "base", "base drive", "base status", "perceive"} <= names
    for argv, _, text in PARSERS:
        assert text and "\n" not in text, argv


@pytest.mark.parametrize("argv", [argv for argv, _, _ in PARSERS], ids=" ".join)
def test_every_help_runs_and_shows_defaults(argv: list[str],
                                            capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main([*argv, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: mobile-arm {' '.join(argv)}")
    assert "--config" in out


def test_defaults_are_shown_in_help(capsys: pytest.CaptureFixture[str]) -> None:
    for argv, needle in ((["check"], "(default: 2000)"), (["base", "drive"], "(default: 1)"),
                         (["perceive"], "(default: synthetic)"),
                         (["sim-hw"], "(default: 0.5)")):
        with pytest.raises(SystemExit):
            main([*argv, "--help"])
        assert needle in " ".join(capsys.readouterr().out.split()), argv


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    from importlib.metadata import version

    from mobile_arm.safety import kernels

    expected = f"mobile-arm {version('mobile-arm')} (kernels: {kernels.IMPLEMENTATION})"
    assert capsys.readouterr().out.strip() == expected


def test_config_before_or_after_the_command(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[filter]\ngamma = -1.0\n")
    for argv in (["--config", str(cfg), "check"], ["check", "--config", str(cfg)]):
        assert main([*argv, "--steps", "5"]) == 1
        captured = capsys.readouterr()
        assert captured.out == ""
        assert "filter.gamma" in _one_error_line(captured.err, "check")


@pytest.mark.parametrize(("section", "argv"), [
    ("[drivers]\nreply_timeout = -1.0\n", ["check", "--steps", "5"]),
    ("[perception]\nmin_depth = 9.0\n", ["arm", "--port", "/dev/null", "status"]),
    ("[filter]\ngamma = 'x'\n", ["base", "--port", "/dev/null", "status"]),
    ("[drivers]\nnot_a_key = 1\n", ["perceive", "--frames", "1"]),
])
def test_whole_config_is_validated_before_anything_runs(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], section: str, argv: list[str]
) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(section)
    assert main([*argv, "--config", str(cfg)]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""  # nothing printed, no port opened
    key = section.splitlines()[1].split(" =")[0]
    assert key in _one_error_line(captured.err, argv[0])


# -- arm ----------------------------------------------------------------------------------------

def test_move_wrong_number_of_joints(capsys: pytest.CaptureFixture[str]) -> None:
    line = _one_error_line(_usage_error(["arm", "--port", "/dev/null", "move", "10", "5", "-5"],
                                        capsys), "arm move")
    assert "argument J: expected 6 joint angles J1..J6 in degrees, got 3: 10 5 -5" in line


@pytest.mark.parametrize("value", ["-5", "0", "nan", "fast"])
def test_move_speed_in_the_users_units(value: str, capsys: pytest.CaptureFixture[str]) -> None:
    line = _one_error_line(_usage_error(["arm", "--port", "/dev/null", "move", "0", "0", "0",
                                         "0", "0", "0", "--speed", value], capsys), "arm move")
    assert f"argument --speed: expected a number in (0, 3600] °/s, got {value} " in line
    assert "rad" not in line


@pytest.mark.parametrize(("joints", "expected"), [
    (["0", "0", "x", "0", "0", "0"], "J3: expected a number in [-720, 720] degrees, got x"),
    (["0", "0", "0", "0", "0", "-800"], "J6: expected a number in [-720, 720] degrees, got -800"),
])
def test_move_joint_not_a_number(joints: list[str], expected: str,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    """The joint named, its range in degrees (not radians) and the text given."""
    line = _one_error_line(_usage_error(["arm", "--port", "/dev/null", "move", *joints],
                                        capsys), "arm move")
    assert f"argument {expected} " in line and "rad" not in line


def test_status_in_alarm_says_what_to_do(arm_sim: MirobotSim,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["arm", "--port", arm_sim.path, "status"]) == 0
    out = capsys.readouterr().out
    assert "state   Alarm  (axes locked: run `mobile-arm arm home`" in out
    assert "output  pump off, valve off, mode" in out and "PWM" not in out


def test_speed_above_the_firmware_limit_is_capped(arm_sim: MirobotSim,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    port = ["arm", "--port", arm_sim.path]
    assert main([*port, "home"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("homing (up to") and "homed in" in out
    t0 = time.monotonic()
    assert main([*port, "move", "0", "10", "0", "0", "0", "0", "--speed", "500"]) == 0
    err = capsys.readouterr().err
    assert "notice: --speed 500 °/s is above what the firmware allows for this move " \
           "(J2 max 25 °/s): capped to 25.0 °/s" in err
    assert time.monotonic() - t0 >= 10 / 25  # the arm really ran at the cap
    assert np.isclose(arm_sim.joints_deg()[1], 10.0, atol=1e-3)


def test_long_move_prints_progress(arm_sim: MirobotSim,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    port = ["arm", "--port", arm_sim.path]
    assert main([*port, "home"]) == 0
    capsys.readouterr()
    assert main([*port, "move", "40", "0", "0", "0", "0", "0", "--speed", "30"]) == 0
    out, err = capsys.readouterr()
    progress = [line for line in err.splitlines() if line.startswith("mobile-arm arm: moving:")]
    assert progress and "Run" in progress[0] and "moving:" not in out  # stdout: the result


def test_tool_says_what_it_did(arm_sim: MirobotSim, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["arm", "--port", arm_sim.path, "unlock"]) == 0  # a locked arm refuses tools
    capsys.readouterr()
    for state, name in (("suction", "suction"), ("gripper_closed", "gripper closed"),
                        ("off", "off")):
        assert main(["arm", "--port", arm_sim.path, "tool", state]) == 0
        out = capsys.readouterr().out
        assert out.startswith(f"tool {name} (M3S") and f"pump output now {name}" in out


def test_tool_states_are_the_drivers_tools() -> None:
    from mobile_arm.cli.drivers import TOOL_STATES

    assert tuple(t.value for t in Tool) == TOOL_STATES


def test_alarm_message_has_no_api_hints(arm_sim: MirobotSim,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["arm", "--port", arm_sim.path, "move", "1", "0", "0", "0", "0", "0"]) == 1
    line = _one_error_line(capsys.readouterr().err, "arm")
    assert "run `mobile-arm arm home` (or `mobile-arm arm unlock`" in line and "()" not in line


def test_operator_text_rewrites_every_api_hint() -> None:
    for message in ("x (axes locked; call recover(), then home() or unlock())",
                    "Mirobot did not reach the target within 3.0 s; arm stopped, call recover()",
                    "Mirobot is in Alarm while streaming; call recover()"):
        text = operator_text(message)
        assert "()" not in text and "recover" not in text


# -- base ---------------------------------------------------------------------------------------

@pytest.mark.parametrize(("args", "expected"), [
    (["0.1", "0", "0", "--duration", "0"], "--duration: expected a number in (0, 3600] s, got 0"),
    (["0.1", "0", "0", "--duration", "-2"], "--duration: expected a number in (0, 3600] s, "
                                            "got -2"),
    (["nan", "0", "0"], "vx: expected a number in [-10, 10] m/s, got nan"),
    (["0", "fast", "0"], "vy: expected a number in [-10, 10] m/s, got fast"),
    (["0", "0", "inf"], "wz: expected a number in [-20, 20] rad/s, got inf"),
])
def test_drive_bad_input(args: list[str], expected: str,
                         capsys: pytest.CaptureFixture[str]) -> None:
    line = _one_error_line(_usage_error(["base", "--port", "/dev/null", "drive", *args], capsys),
                           "base drive")
    assert f"argument {expected} " in line


def test_drive_saturation_is_a_one_line_notice(base_sim: MecanumSim,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["base", "--port", base_sim.path, "drive", "5", "0", "0",
                 "--duration", "0.2"]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Warning" not in err and ".py" not in err
    assert "notice: (5, 0, 0) exceeds the wheel-speed limit 0.6 m/s; driving at (0.600" in err


def test_status_explains_the_stop_flag(base_sim: MecanumSim,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["base", "--port", base_sim.path, "status"]) == 0
    assert "standing still, motors enabled" in capsys.readouterr().out
    base_sim.stopped = True
    assert main(["base", "--port", base_sim.path, "status"]) == 0
    assert "motors DISABLED by the controller (enable switch off or fault)" in \
        capsys.readouterr().out


# -- perceive -----------------------------------------------------------------------------------

@pytest.mark.parametrize(("args", "expected"), [
    (["--source", "kinect"], "unknown --source 'kinect': expected synthetic, realsense (the "
                             "camera, or the recording [perception.realsense] playback names), "
                             "a recorded .npz of frames, or a RealSense recording: .db3"),
    (["--source", "missing.bag"], "--source missing.bag: file not found"),
    (["--source", "missing.npz"], "--source missing.npz: file not found"),
])
def test_perceive_bad_input(args: list[str], expected: str,
                            capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["perceive", *args]) == 1
    line = _one_error_line(capsys.readouterr().err, "perceive")
    assert expected in line and "pyrealsense2" not in line


@pytest.mark.parametrize("content", [b"not a zip at all", None, "npy"])
def test_perceive_non_npz_file(tmp_path: Path, content: bytes | str | None,
                               capsys: pytest.CaptureFixture[str]) -> None:
    """Also a single .npy array renamed .npz (a TypeError traceback before)."""
    path = tmp_path / "frames.npz"
    if content is None:
        np.savez(path, other=np.zeros(3))
    elif content == "npy":
        with path.open("wb") as f:
            np.save(f, np.zeros(3))
    else:
        path.write_bytes(content)
    assert main(["perceive", "--source", str(path)]) == 1
    line = _one_error_line(capsys.readouterr().err, "perceive")
    assert f"{path} is not a recorded-frames .npz file" in line and "pickle" not in line


def test_perceive_quiet_summary_and_record(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    out_path = tmp_path / "p.rrd"
    assert main(["perceive", "--frames", "2", "--quiet", "--record", str(out_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("perceive: 2 frames (2 ok); final map 2 obstacles")
    assert lines[1].startswith(f"recording written to {out_path} (ticks 0..") and len(lines) == 2


# -- pipes --------------------------------------------------------------------------------------

@pytest.mark.parametrize("argv", [["--help"], ["perceive", "--frames", "3"]])
def test_no_broken_pipe_error_into_head(argv: list[str]) -> None:
    shell = " ".join([*CLI, *argv]) + " | head -n 1"
    proc = subprocess.run(["bash", "-o", "pipefail", "-c", shell], capture_output=True,
                          text=True, timeout=60)
    assert proc.stdout.count("\n") == 1
    assert "Broken pipe" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


def test_help_does_not_import_heavy_modules() -> None:
    code = ("import sys, mobile_arm.cli as c; c.build_parser(); "
            "print(sorted(m for m in ('rerun', 'cv2', 'pyrealsense2', 'serial') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_command_modules_import_only_what_they_use(tmp_path: Path) -> None:
    """With the `mobile_arm` package itself loaded lazily (a stub here, so its own eager
    imports do not count), building the parser and loading the whole config for `arm status`
    import neither Pinocchio, Rerun nor OpenCV."""
    root = Path(__file__).parents[2]
    cfg = tmp_path / "c.toml"
    cfg.write_text("[drivers]\nreply_timeout = 1.0\n[perception]\nmin_depth = 0.2\n")
    code = (
        "import sys, types\n"
        f"m = types.ModuleType('mobile_arm'); m.__path__ = [{str(root / 'mobile_arm')!r}]\n"
        "sys.modules['mobile_arm'] = m\n"
        "import mobile_arm.cli as c\n"
        "c.build_parser()\n"
        f"c.load_config_file({str(cfg)!r})\n"
        "import drivers.mirobot, drivers.mecanum\n"
        "print(sorted(k for k in ('pinocchio', 'coal', 'rerun', 'cv2') if k in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize(("port", "reason"), [("/dev/nonexistent", "No such file or directory"),
                                              ("/tmp", "Is a directory"),
                                              ("/dev/null", "not a serial device")])
def test_port_open_failure_in_a_few_words(port: str, reason: str,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["arm", "--port", port, "status"]) == 1
    line = _one_error_line(capsys.readouterr().err, "arm")
    assert line == f"mobile-arm arm: error: cannot open Mirobot port {port}: {reason}"


def test_arm_moves_after_a_clean_session(arm_sim: MirobotSim) -> None:
    """Regression: the line-ending flush on open does not disturb a normal session."""
    with MirobotDriver(arm_sim.path, config=FAST) as drv:
        drv.home()
        drv.move_joints(np.radians([3, 0, 0, 0, 0, 0]))
    assert np.isclose(arm_sim.joints_deg()[0], 3.0, atol=1e-3)


# -- benchmarks ---------------------------------------------------------------------------------

@pytest.mark.parametrize("bench", ["bench_drivers", "bench_perception"])
def test_bench_help_needs_nothing_heavy(bench: str) -> None:
    path = Path(__file__).parents[2] / "tools" / f"{bench}.py"
    code = (f"import runpy, sys; sys.argv = ['{bench}', '--help']\n"
            f"try:\n    runpy.run_path({str(path)!r}, run_name='__main__')\n"
            "except SystemExit as e:\n    assert e.code == 0\n"
            "print(sorted(m for m in ('numpy', 'cv2', 'serial', 'pinocchio') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60, check=True)
    assert "usage:" in proc.stdout and "target" in proc.stdout.lower()
    assert proc.stdout.strip().endswith("[]")


def test_bench_verdict_prints_missed_and_fails(capsys: pytest.CaptureFixture[str]) -> None:
    import runpy

    bench = runpy.run_path(str(Path(__file__).parents[2] / "tools" / "bench_drivers.py"))
    assert bench["verdict"]("CPU 6.00 %", False, "≤ 5 %") == 1
    assert bench["verdict"]("CPU 4.00 %", True, "≤ 5 %") == 0
    out = capsys.readouterr().out.splitlines()
    assert out == ["CPU 6.00 % (target ≤ 5 %): MISSED", "CPU 4.00 % (target ≤ 5 %): OK"]


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
@pytest.mark.parametrize("to", ["trajectory", "stdout"])
def test_a_full_output_is_one_line_and_an_error(to: str, tmp_path: Path) -> None:
    """`--trajectory /dev/full`, or standard output into /dev/full: one line saying what could
    not be written and why, exit 1; no traceback."""
    scene = tmp_path / "rod.toml"
    scene.write_text("[robot]\nkind = \"rod\"\nlength = 0.5\n[workspace]\nlower = [0, 0]\n"
                     "upper = [3, 3]\n[start]\nq = [0.5, 0.5, 0]\n"
                     "[goal]\nregion = { lower = [2.2, 2.2], upper = [2.8, 2.8] }\n")
    argv = [sys.executable, "-m", "mobile_arm.cli", "sim", "maze", "--scene", str(scene)]
    with open("/dev/full", "w") as full:
        done = subprocess.run(argv + (["--trajectory", "/dev/full"] if to == "trajectory" else []),
                              stdout=subprocess.DEVNULL if to == "trajectory" else full,
                              stderr=subprocess.PIPE, text=True, timeout=60)
    errors = [line for line in done.stderr.splitlines() if not line.startswith("tick ")]
    assert done.returncode == 1 and len(errors) == 1, done.stderr
    assert errors[0].startswith("mobile-arm sim: error: ") and "No space left" in errors[0]
    assert to == "stdout" or "cannot write the trajectory to /dev/full" in errors[0]
