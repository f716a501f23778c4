"""Review of issue 8 (operator-grade command line): each finding of the adversarial review as a
regression test, over the pty simulators where a robot is involved."""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import serial

import mobile_arm.cli.drivers
from drivers import gcode
from drivers.config import DriversConfig
from drivers.mirobot import MirobotDriver
from drivers.sim.mecanum import MecanumSim
from drivers.sim.mirobot import MirobotSim
from mobile_arm.cli import build_parser, main
from mobile_arm.cli.common import signals_as_exceptions
from mobile_arm.config import ConfigError
from tests.reference.drivers import *  # noqa: F403  (fixtures)
from tests.reference.drivers import FAST, wait_for

CLI = [sys.executable, "-m", "mobile_arm.cli"]


def _start(*argv: str) -> subprocess.Popen[str]:
    return subprocess.Popen([*CLI, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


@pytest.fixture
def homed_sim(arm_sim: MirobotSim) -> Iterator[MirobotSim]:
    with MirobotDriver(arm_sim.path, config=FAST) as drv:
        drv.home()
    yield arm_sim


def _moving_arm(sim: MirobotSim) -> subprocess.Popen[str]:
    """`arm move` of J1 to 60° at 30 °/s, once the arm has started moving."""
    proc = _start("arm", "--port", sim.path, "move", "60", "0", "0", "0", "0", "0",
                  "--speed", "30")
    assert wait_for(lambda: sim.joints_deg()[0] > 3.0, 10.0)
    return proc


# -- closing the terminal (SIGHUP) or Ctrl-\ (SIGQUIT) is an interruption like Ctrl-C ----------

@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGQUIT])
def test_hangup_during_arm_move_stops_the_arm(homed_sim: MirobotSim, sig: int) -> None:
    proc = _moving_arm(homed_sim)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 128 + sig
    assert f"arm stopped after {signal.Signals(sig).name} (feed hold, then soft reset)" in err
    j1 = homed_sim.joints_deg()[0]
    time.sleep(0.3)
    assert homed_sim.joints_deg()[0] == j1 < 59.0, "the arm kept moving"


def test_hangup_during_base_drive_stops_the_base(base_sim: MecanumSim) -> None:
    proc = _start("base", "--port", base_sim.path, "drive", "0.3", "0", "0", "--duration", "10")
    assert wait_for(lambda: base_sim.body_velocity[0] > 0.1, 10.0)
    proc.send_signal(signal.SIGHUP)
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 129 and "base stopped after SIGHUP (zero velocity sent)" in err
    assert not base_sim.target_velocity.any()  # at once, not after the firmware's 1 s watchdog


def test_ignored_hangup_stays_ignored() -> None:
    """Under `nohup` SIGHUP is ignored: the command line must not turn it back on."""
    old = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with signals_as_exceptions():
            assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGQUIT) is not signal.SIG_DFL
    finally:
        signal.signal(signal.SIGHUP, old)


def _links(tmp_path: Path) -> tuple[Path, Path]:
    return tmp_path / "arm", tmp_path / "base"


def test_sim_hw_removes_its_links_when_the_terminal_closes(tmp_path: Path) -> None:
    arm, base = _links(tmp_path)
    proc = _start("sim-hw", "--arm-link", str(arm), "--base-link", str(base))
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == f"mirobot: {arm}"
    assert proc.stdout.readline().strip() == f"mecanum: {base}"
    proc.send_signal(signal.SIGHUP)
    proc.communicate(timeout=10)
    assert not arm.is_symlink() and not base.is_symlink()


def test_sim_hw_removes_its_links_when_its_output_closes(tmp_path: Path) -> None:
    import os

    arm, base = _links(tmp_path)
    read, write = os.pipe()
    os.close(read)  # the reader is gone before the paths are printed
    try:
        proc = subprocess.run([*CLI, "sim-hw", "--arm-link", str(arm), "--base-link", str(base)],
                              stdout=write, stderr=subprocess.PIPE, text=True, timeout=30)
    finally:
        os.close(write)
    assert proc.returncode == 141 and "Traceback" not in proc.stderr
    assert not arm.is_symlink() and not base.is_symlink()


# -- the arm is never reported stopped when the stop could not be sent -------------------------

def test_lost_port_during_move_does_not_claim_the_arm_stopped(
        homed_sim: MirobotSim, capsys: pytest.CaptureFixture[str]) -> None:
    def unplug() -> None:
        wait_for(lambda: homed_sim.joints_deg()[0] > 3.0, 10.0)
        homed_sim.disconnect()

    threading.Thread(target=unplug, daemon=True).start()
    rc = main(["arm", "--port", homed_sim.path, "move", "60", "0", "0", "0", "0", "0",
               "--speed", "30"])
    err = capsys.readouterr().err
    assert rc == 1
    assert homed_sim.state == "Run"  # the simulated firmware never got the stop
    assert "arm stopped" not in err
    assert "the stop could NOT be sent" in err and "may still be moving" in err


def test_broken_pipe_is_named_not_an_error(homed_sim: MirobotSim,
                                           monkeypatch: pytest.MonkeyPatch,
                                           capfd: pytest.CaptureFixture[str]) -> None:
    def closed(*args: object) -> None:
        raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(mobile_arm.cli.drivers, "_print_status", closed)
    assert main(["arm", "--port", homed_sim.path, "unlock"]) == 141  # (a command that acts)
    err = capfd.readouterr().err
    assert "arm stopped after the output closed (broken pipe)" in err
    assert "after an error" not in err


# -- baud rates and the [drivers] messages ------------------------------------------------------

@pytest.mark.parametrize("baud", ["0", "-5", "12345", "115200.0"])
def test_bad_baud_on_the_command_line(baud: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["arm", "--port", "/dev/nonexistent", "--baud", baud, "status"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "argument --baud: expected a standard baud rate (9600, " in err
    assert err.rstrip().endswith(f"got {baud} (see mobile-arm arm --help)")


@pytest.mark.parametrize(("text", "expected"), [
    ("arm_baud = 0", "drivers.arm_baud = 0: expected a standard baud rate"),
    ("base_baud = -3", "drivers.base_baud = -3: expected a standard baud rate"),
    ("base_baud = 99999999999999999999999", "drivers.base_baud = 99999999999999999999999"),
    ("arm_port = ''", "drivers.arm_port = '': expected a serial device path"),
    ("reply_timeout = -1", "drivers.reply_timeout = -1.0: expected a time in (0, 60] s"),
    ("max_unacked = 0", "drivers.max_unacked = 0: expected an integer ≥ 1"),
    ("[limits]\njoint_range_deg = [[0, 1]]",
     "limits.joint_range_deg = [[0.0, 1.0]]: expected 6 [min, max] pairs"),
    ("[limits]\njoint_range_deg = [[150, 160], [-30, 70], [-170, 60], [-350, 350], "
     "[-205, 36], [-360, 360]]",
     "limits.joint_range_deg[J1] = [150.0, 160.0]: expected a range overlapping the DH "
     "table's [-100, 100] degrees"),
])
def test_drivers_config_errors_name_the_value(tmp_path: Path, text: str, expected: str,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(text if text.startswith("[") else f"[drivers]\n{text}\n")
    assert main(["base", "status", "--config", str(cfg)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expected in err, err
    assert "cannot open" not in err  # refused before any port is opened


def test_drivers_config_checks_the_dataclass_too() -> None:
    with pytest.raises(ConfigError, match=r"drivers.arm_baud = 0: expected a standard baud"):
        DriversConfig(arm_baud=0)


# -- help shows every default, 0 included ------------------------------------------------------

def test_zero_defaults_are_shown() -> None:
    parser = build_parser()
    perceive = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)
                    ).choices["perceive"]
    assert "synthetic scene seed, ≥ 0 (default: 0)" in " ".join(perceive.format_help().split())


# -- check never says ok on a margin it could not compute --------------------------------------

def test_check_fails_on_a_nan_margin(monkeypatch: pytest.MonkeyPatch,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    from mobile_arm.safety.safe_sets import Polytope

    real = Polytope.barrier_values

    def nan_once_moved(self: Polytope, points: np.ndarray, radii: np.ndarray) -> np.ndarray:
        values = np.asarray(real(self, points, radii), dtype=float)
        return np.full_like(values, np.nan) if sys._getframe(1).f_code.co_name == "_closed_loop" \
            else values

    monkeypatch.setattr(Polytope, "barrier_values", nan_once_moved)
    assert main(["check", "--steps", "5"]) == 4  # ExitCode.FAULT
    out = capsys.readouterr().out
    assert "FAIL: an edge-point margin is not a number (NaN)" in out
    assert not out.rstrip().endswith("ok")


def test_check_aligns_the_edge_point_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "--steps", "2"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if "radius" in line]
    assert len({line.index(" radius") for line in rows}) == 1
    assert "-0.0000" not in "".join(rows)


# -- --port / --baud after the action, as an operator types them -------------------------------

def test_port_after_the_action(arm_sim: MirobotSim, base_sim: MecanumSim,
                               capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["arm", "status", "--port", arm_sim.path]) == 0
    assert main(["arm", "--port", "/dev/nonexistent", "status", "--port", arm_sim.path]) == 0
    assert main(["base", "drive", "0", "0", "0", "--duration", "0.1", "--port",
                 base_sim.path]) == 0
    assert capsys.readouterr().out.startswith("state   Alarm")
    for argv in (["arm", "move"], ["arm", "status"], ["base", "drive"], ["base", "status"]):
        with pytest.raises(SystemExit):
            main([*argv, "--help"])
        assert "--port PORT" in capsys.readouterr().out


# -- base drive fails when the base did not move ----------------------------------------------

def test_drive_with_the_motors_disabled_sends_nothing(
        base_sim: MecanumSim, capsys: pytest.CaptureFixture[str]) -> None:
    base_sim.stopped = True  # the enable switch is off
    assert main(["base", "--port", base_sim.path, "drive", "0.3", "0", "0"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "the base's motors are DISABLED by the controller" in err and "nothing sent" in err
    assert not any(v.any() for _, v in base_sim.command_log)


def test_drive_that_moved_nothing_fails(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    with MecanumSim(startup_delay=30.0) as sim:  # the controller's power-on dead time
        assert main(["base", "--port", sim.path, "drive", "0.3", "0", "0",
                     "--duration", "0.5"]) == 1
    err = capsys.readouterr().err
    assert "the base did not move: no motion measured while driving" in err


def test_drive_of_zero_or_a_short_moving_drive_is_fine(base_sim: MecanumSim) -> None:
    assert main(["base", "--port", base_sim.path, "drive", "0", "0", "0",
                 "--duration", "0.5"]) == 0
    assert main(["base", "--port", base_sim.path, "drive", "0", "0", "0.01",
                 "--duration", "0.3"]) == 0


def test_move_of_a_locked_arm_is_one_line_and_sends_nothing(
        arm_sim: MirobotSim, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["arm", "--port", arm_sim.path, "move", "10", "0", "0", "0", "0", "0"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.count("mobile-arm arm home") == 1, err
    assert "the axes are locked (Alarm), nothing sent" in err and "arm stopped" not in err
    lines = {text for _, kind, text in arm_sim.events if kind == "line"}
    assert lines <= {gcode.LINE_DISCARD} and not arm_sim.event_times("rt", "reset")


def test_arm_stop_never_claims_a_stop_it_could_not_send(
        arm_sim: MirobotSim, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    def write_fails(arm: MirobotDriver) -> bool:
        return False

    monkeypatch.setattr(mobile_arm.cli.drivers, "_stop_arm", write_fails)
    assert main(["arm", "--port", arm_sim.path, "stop"]) == 1
    out, err = capsys.readouterr()
    assert "arm stopped" not in out + err
    assert "the stop could NOT be sent" in err and "may still be moving" in err


def test_arm_stop_on_a_busy_port_says_how_to_stop(arm_sim: MirobotSim,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    with MirobotDriver(arm_sim.path, config=FAST):
        assert main(["arm", "--port", arm_sim.path, "stop"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is in use by another program" in err
    assert "interrupt that program (its Ctrl-C stops the arm) or use the arm's emergency" in err


# -- perceive and --record ---------------------------------------------------------------------

@pytest.mark.parametrize(("record", "expected"), [
    ("missing/out.rrd", "folder missing does not exist"),
    (".", "is a folder, expected a file name"),
])
def test_record_path_is_checked_before_the_run(tmp_path: Path, record: str, expected: str,
                                               monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    for argv in (["perceive", "--frames", "1"], ["check", "--steps", "1"]):
        assert main([*argv, "--record", record]) == 1
        out, err = capsys.readouterr()
        assert out == "" and err.count("\n") == 1
        assert f"error: --record {record}: {expected}" in err


def test_perceive_bad_seed_names_the_option(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:  # a command-line value out of range: usage
        main(["perceive", "--seed", "-1"])
    assert e.value.code == 2
    assert "argument --seed: expected an integer ≥ 0, got -1" in capsys.readouterr().err


def test_interrupted_perceive_prints_its_summary() -> None:
    proc = _start("perceive", "--frames", "100000")
    assert proc.stdout is not None
    assert proc.stdout.readline().startswith("frame ")  # the loop runs
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert out.splitlines()[-1].startswith("perceive: ")
    assert out.rstrip().endswith("(interrupted)") and "Traceback" not in err


@pytest.mark.parametrize(("bench", "argv", "expected"), [
    ("bench_drivers.py", ["--seconds", "0"], "--seconds must be a positive number, got 0.0"),
    ("bench_perception.py", ["--scenes", "0"], "--scenes must be at least 1, got 0"),
    ("bench_perception.py", ["--repeats", "-2"], "--repeats must be at least 1, got -2"),
])
def test_bench_bad_counts_are_usage_errors(bench: str, argv: list[str], expected: str) -> None:
    tool = Path(__file__).parents[2] / "tools" / bench
    proc = subprocess.run([sys.executable, str(tool), *argv], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and expected in proc.stderr and "Traceback" not in proc.stderr


# -- the flush on open never runs a partial line another program left -------------------------

@pytest.mark.parametrize("partial", [b"M21 G90 G00 X40", b"$H", b"G0 X40 (note", b"%"])
def test_a_half_typed_line_is_refused_not_run(homed_sim: MirobotSim, partial: bytes,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    t0 = time.monotonic()
    with serial.Serial(homed_sim.path, 115200) as terminal:  # typed, never ended with Enter
        terminal.write(partial)
        assert wait_for(lambda: homed_sim.bytes_in >= len(partial))
    assert wait_for(lambda: not homed_sim.connected)  # the simulator has seen it leave
    banners = len(homed_sim.event_times("reply", "Using reset pos!"))
    assert main(["arm", "--port", homed_sim.path, "status"]) == 0
    assert main(["arm", "--port", homed_sim.path, "move", "5", "0", "0", "0", "0", "0"]) == 0
    assert np.isclose(homed_sim.joints_deg()[0], 5.0, atol=1e-3)
    ran = [t for t in homed_sim.event_times("line", partial.decode()) if t > t0]
    assert not ran  # never executed as it was
    assert len(homed_sim.event_times("reply", "Using reset pos!")) == banners + 2  # 2 opens
    assert "Home" not in capsys.readouterr().out


def test_flush_line_alone_is_refused(raw_arm: serial.Serial) -> None:
    from tests.reference.drivers import ask

    assert ask(raw_arm, gcode.LINE_DISCARD + "\n").startswith("Error")


def test_second_ctrl_c_during_the_stop_keeps_the_message(homed_sim: MirobotSim) -> None:
    proc = _moving_arm(homed_sim)
    homed_sim.delay = 0.5  # the reset banner comes late: the stop waits for it
    proc.send_signal(signal.SIGINT)
    time.sleep(0.15)
    proc.send_signal(signal.SIGINT)  # the operator presses Ctrl-C again meanwhile
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 130
    assert "arm stopped after Ctrl-C (feed hold, then soft reset)" in err, err
    assert "Traceback" not in err
    assert homed_sim.event_times("rt", "!") and homed_sim.event_times("rt", "reset")


def test_signals_are_deferred_whichever_thread_gets_them() -> None:
    import os

    from mobile_arm.cli.common import signals_deferred

    def kill() -> None:
        os.kill(os.getpid(), signal.SIGINT)

    reached = False
    with signals_as_exceptions(), pytest.raises(KeyboardInterrupt), signals_deferred():
        t = threading.Thread(target=kill)
        t.start()
        t.join()
        time.sleep(0.05)  # the handler has had its chance to run
        reached = True
    assert reached


def test_lost_base_port_does_not_claim_zero_was_sent(
        base_sim: MecanumSim, capsys: pytest.CaptureFixture[str]) -> None:
    def unplug() -> None:
        wait_for(lambda: base_sim.body_velocity[0] > 0.1, 10.0)
        base_sim.disconnect()

    threading.Thread(target=unplug, daemon=True).start()
    assert main(["base", "--port", base_sim.path, "drive", "0.3", "0", "0",
                 "--duration", "5"]) == 1
    err = capsys.readouterr().err
    assert "zero velocity sent" not in err
    assert "zero velocity could NOT be sent" in err and "watchdog stops the base" in err


def test_every_config_section_is_validated() -> None:
    """A section whose schema cannot be found would be skipped, not checked: none may be; the
    core sections are exactly Config's fields."""
    import dataclasses

    from mobile_arm.cli.common import schema
    from mobile_arm.config import SECTIONS, Config

    core = {f.name for f in dataclasses.fields(Config) if f.name in SECTIONS}
    assert core == {name for name, home in SECTIONS.items() if home is None}
    for name in SECTIONS:
        assert dataclasses.is_dataclass(schema(name)), name


@pytest.mark.parametrize(("content", "expected"), [
    (b"\xff\xfe[drivers]", "is not UTF-8 text (a TOML file is)"),
    (None, "is a folder, expected a TOML file"),
])
def test_unreadable_config_names_the_file(tmp_path: Path, content: bytes | None, expected: str,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "c.toml"
    if content is None:
        cfg.mkdir()
    else:
        cfg.write_bytes(content)
    assert main(["arm", "status", "--config", str(cfg)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"config file {cfg} {expected}" in err, err


@pytest.mark.parametrize("action", [["move", "--relative", "50", "0", "0", "0", "0", "0"],
                                    ["tool", "suction"], ["unlock"], ["home"]])
def test_command_while_the_arm_moves_is_refused(homed_sim: MirobotSim, action: list[str],
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """A relative move queued behind a running one would be checked against the limits from
    where the arm is now, not from where the firmware adds it; an M-code or `$` line would
    wait for the motion past the reply timeout (a fault that stops the arm): refused."""
    assert main(["arm", "--port", homed_sim.path, "move", "90", "0", "0", "0", "0", "0",
                 "--no-wait"]) == 0
    assert homed_sim.state == "Run"
    assert main(["arm", "--port", homed_sim.path, *action]) == 1
    err = capsys.readouterr().err
    assert "the arm is not idle (state Run), nothing sent" in err and "arm stopped" not in err
    assert wait_for(lambda: homed_sim.state == "Idle", 10.0)
    assert np.isclose(homed_sim.joints_deg()[0], 90.0, atol=1e-3)  # never beyond J1's 100°
    assert homed_sim.pump == 0


@pytest.mark.parametrize(("limits", "joint", "expected"), [
    ("", "100.001", "J1=100.001° not in [-100, 100]°"),
    ("joint_range_deg = [[-100, 99.5], [-30, 70], [-170, 60], [-350, 350], [-205, 36], "
     "[-360, 360]]\n", "99.7", "J1=99.7° not in [-100, 99.5]°"),
])
def test_limit_error_never_rounds_into_range(arm_sim: MirobotSim, tmp_path: Path, limits: str,
                                             joint: str, expected: str,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(f"[limits]\n{limits}")
    assert main(["arm", "--port", arm_sim.path, "--config", str(cfg), "move", joint, "0", "0",
                 "0", "0", "0"]) == 1
    assert expected in capsys.readouterr().err


def test_arm_status_loads_no_heavy_module(arm_sim: MirobotSim) -> None:
    code = ("import sys; from mobile_arm.cli import main; "
            f"rc = main(['arm', '--port', {arm_sim.path!r}, 'status']); "
            "print(rc, sorted(k for k in ('pinocchio', 'coal', 'rerun', 'cv2') if k in "
            "sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60).stdout
    assert out.splitlines()[-1] == "0 []", out
