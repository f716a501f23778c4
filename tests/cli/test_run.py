"""`mobile-arm run` as a process: a bad config fails before anything connects; SIGTERM mid-run
(SIGHUP, SIGQUIT) is a safe stop with exit 128 + signum, JSON lines on stdout and the summary on
stderr."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mobile_arm.planning.scene import random_room


def toml_value(v) -> str:
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list | tuple | np.ndarray):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(float(v))


def scene_file(path: Path) -> Path:
    """random_room(0) as a scene file (README scene format), written apart from the code."""
    d = random_room(0).to_dict()
    lines = ["[robot]", f'kind = "{d["robot"]["kind"]}"', "[workspace]",
             f"lower = {toml_value(d['workspace']['lower'])}",
             f"upper = {toml_value(d['workspace']['upper'])}", "[start]",
             f"q = {toml_value(d['start']['q'])}", "[goal]",
             f"region = {toml_value(d['goal']['region'])}"]
    for o in d["obstacles"]:
        lines += ["[[obstacles]]", f"center = {toml_value(o['center'])}",
                  f"half_sizes = {toml_value(o['half_sizes'])}",
                  f"rotation = {toml_value(o['rotation'])}"]
    path.write_text("\n".join(lines) + "\n")
    return path


def mobile_arm(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mobile_arm.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def test_bad_config_fails_before_anything_connects(tmp_path: Path) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text("[daemon]\nstate_timeout = -1\n")
    p = mobile_arm("--config", str(cfg), "run", "--sim")
    out, err = p.communicate(timeout=60)
    assert p.returncode == 1
    assert out == "", "something ran before the config was checked"
    assert err.strip() == ("mobile-arm run: error: daemon.state_timeout = -1.0: expected "
                           "value(s) in (0, 5] s"), err


def test_run_without_scene_on_the_robot_is_an_error() -> None:
    p = mobile_arm("run")
    out, err = p.communicate(timeout=60)
    assert p.returncode == 1 and "no scene" in err and out == ""


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT])
def test_stop_signal_mid_run_is_a_safe_stop_with_exit_128_plus_signum(tmp_path: Path,
                                                                     signum: int) -> None:
    """SIGTERM (143), SIGHUP (129) and SIGQUIT (131) through the command line's own handlers:
    each a safe stop, never a traceback."""
    cfg = tmp_path / "robot.toml"
    cfg.write_text("[daemon]\noverrun = 5.0\nperception_timeout = 1.5\n"
                   "[sim]\ncamera_width = 160\ncamera_height = 120\n")
    p = mobile_arm("--config", str(cfg), "run", "--sim", "--no-grasp", "--scene",
                   str(scene_file(tmp_path / "room.toml")))
    lines = []
    deadline = time.monotonic() + 90
    assert p.stdout is not None
    for text in p.stdout:  # wait until it moves (the look-around, or the way), then stop it
        lines.append(json.loads(text))
        if lines[-1]["event"] in ("map", "replan") or time.monotonic() > deadline:
            break
    time.sleep(0.3)
    os.kill(p.pid, signum)
    rest, err = p.communicate(timeout=60)
    lines += [json.loads(x) for x in rest.splitlines()]
    assert p.returncode == 128 + signum, err
    assert "Traceback" not in err
    (stop,) = [x for x in lines if x["event"] == "safe_stop"]
    # One period on the robot; + 100 ms of scheduling on a loaded shared machine (the
    # benchmark holds the strict bound).
    assert stop["source"] == "signal" and stop["latency_ms"] < 20.0 + 100.0, stop
    summary = [x for x in lines if x["event"] == "summary"][-1]
    assert summary["state"] == "stopped" and summary["exit_code"] == 128 + signum
    assert "mobile-arm run: stopped" in err and "true trajectory" in err
    safety = [x for x in lines if x["event"] == "safety"][-1]
    assert safety["collisions"] == 0


def test_a_rod_scene_is_refused_before_anything_connects(tmp_path: Path) -> None:
    rod = tmp_path / "rod.toml"
    rod.write_text('[robot]\nkind = "rod"\nlength = 1.4\n[workspace]\nlower = [0, 0]\n'
                   'upper = [5, 5]\n[start]\nq = [1, 1, 0]\n[goal]\n'
                   'region = { lower = [3, 3], upper = [4, 4] }\n')
    p = mobile_arm("run", "--sim", "--scene", str(rod))
    out, err = p.communicate(timeout=60)
    assert p.returncode == 1 and out == ""
    assert "drives the mobile arm" in err and "'rod'" in err, err


# -- a stop signal at any moment of start-up ends the process within a second -----------------

STOP_BOUND = 1.0  # s from a stop signal (or a closed output) to the process's exit
SLACK = 2.0  # s of scheduling on a loaded shared machine on top (the fault was a 40 s wait)
SMALL_CAMERA = "[sim]\ncamera_width = 160\ncamera_height = 120\n"


def _sim_run(tmp_path: Path, **kw) -> subprocess.Popen:
    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL_CAMERA)
    return mobile_arm("--config", str(cfg), "run", "--sim", "--no-grasp", cwd=tmp_path, **kw)


def _wait_for(p: subprocess.Popen, text: str, timeout: float = 60.0) -> list[str]:
    """The event lines up to the first that contains `text`."""
    lines: list[str] = []
    deadline = time.monotonic() + timeout
    assert p.stdout is not None
    for line in p.stdout:
        lines.append(line)
        if text in line or time.monotonic() > deadline:
            break
    assert lines and text in lines[-1], f"{text!r} never came: {lines[-3:]}"
    return lines


def _exit_after(p: subprocess.Popen, since: float) -> tuple[str, str, float]:
    """(stdout, stderr, s from `since` to the exit); killed after STOP_BOUND + 20 s."""
    try:
        out, err = p.communicate(timeout=STOP_BOUND + 20.0)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        pytest.fail(f"still running {STOP_BOUND + 20.0} s after: {err[-500:]}")
    return out, err, time.monotonic() - since


@pytest.mark.parametrize("when", ['"to": "connect"', '"to": "home"', '"event": "map"'])
def test_ctrl_c_at_start_up_ends_the_process_within_a_second(tmp_path: Path, when: str) -> None:
    """Ctrl-C while connecting, homing (it waited for the homing reply, 40 s) and perceiving:
    exit 130 within a second, the stop and the summary logged, no traceback."""
    p = _sim_run(tmp_path)
    lines = _wait_for(p, when)
    t = time.monotonic()
    p.send_signal(signal.SIGINT)
    out, err, took = _exit_after(p, t)
    assert p.returncode == 130, err
    assert took <= STOP_BOUND + SLACK, f"exit {took:.2f} s after the signal"
    events = [json.loads(x) for x in lines + out.splitlines()]
    summary = [x for x in events if x["event"] == "summary"][-1]
    assert summary["state"] == "stopped", summary
    assert summary["exit_code"] == 130 and "SIGINT" in summary["reason"]
    assert "Traceback" not in err and "mobile-arm run: stopped" in err, err


def _catches(pid: int, signum: int) -> bool:
    """Whether process `pid` has a handler for `signum` (Linux: /proc/PID/status SigCgt)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (signum - 1) & 1)
    return False


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
def test_ctrl_c_the_caller_ignores_is_not_lost_before_the_daemon_starts(tmp_path: Path) -> None:
    """A script's background job (`mobile-arm run --sim & kill -INT $!`) starts with SIGINT
    ignored: the command line handles it from its first handlers on (here: sent as soon as
    SIGTERM has a handler, before the daemon's own), it was lost and the run went on."""
    p = _sim_run(tmp_path, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    deadline = time.monotonic() + 30.0
    while not _catches(p.pid, signal.SIGTERM) and time.monotonic() < deadline:
        time.sleep(0.001)
    t = time.monotonic()
    p.send_signal(signal.SIGINT)
    _, err, took = _exit_after(p, t)
    assert p.returncode == 130, err
    assert took <= STOP_BOUND + SLACK and "Traceback" not in err, err
    assert "stopped" in err and "SIGINT" in err, err


@pytest.mark.parametrize("when", ['"event": "start"', '"event": "map"'])
def test_a_reader_that_quits_is_a_safe_stop_with_exit_4(tmp_path: Path, when: str) -> None:
    """`mobile-arm run --sim | head -1`: it died with 141, nothing said; a reader gone while
    no line is due (after the map: the look-around logs nothing for seconds) was noticed only
    at the next line. Now: a fault (4) within a second, the reason on stderr."""
    p = _sim_run(tmp_path)
    _wait_for(p, when)
    assert p.stdout is not None
    p.stdout.close()  # the reader quits
    t = time.monotonic()
    try:
        err = p.stderr.read() if p.stderr is not None else ""
        p.wait(timeout=STOP_BOUND + 20.0)
    except subprocess.TimeoutExpired:
        p.kill()
        pytest.fail("still running after its output closed")
    took = time.monotonic() - t
    assert p.returncode == 4, err
    assert took <= STOP_BOUND + SLACK, f"exit {took:.2f} s after the output closed"
    assert "reason: output: the event stream cannot be written (BrokenPipeError" in err, err
    assert "Traceback" not in err and "Exception ignored" not in err, err


def test_a_scene_start_outside_the_configured_joint_ranges_is_refused_at_load(
        tmp_path: Path) -> None:
    """run --sim checks the scene's start against the config's [limits], not the defaults:
    J6 at 0 is inside the factory range but outside a board set to J6 in [10, 20]°."""
    cfg = tmp_path / "robot.toml"
    ranges = [[-100, 100], [-30, 70], [-170, 60], [-180, 180], [-205, 36], [10, 20]]
    cfg.write_text(f"[limits]\njoint_range_deg = {ranges}\n")
    p = mobile_arm("--config", str(cfg), "run", "--sim", "--clock", "virtual", "--scene",
                   str(scene_file(tmp_path / "room.toml")), "--no-grasp")
    out, err = p.communicate(timeout=60)
    assert p.returncode == 1, err
    assert "J6" in err and "range" in err and out == "", err


def test_a_closed_output_loses_the_json_summary_loudly(tmp_path: Path) -> None:
    """`run --sim --json | true`: the reader is gone when the summary comes (the events go to
    stderr); was exit 141 after "done", silently. Now one line and exit 4; the trajectory the
    run asked for is still written."""
    read, write = os.pipe()
    os.close(read)  # a reader that quit before the end
    csv = tmp_path / "true.csv"
    p = subprocess.Popen([sys.executable, "-m", "mobile_arm.cli", "run", "--sim", "--clock",
                          "virtual", "--map", "truth", "--no-grasp", "--json", "--trajectory",
                          str(csv), "--scene", str(scene_file(tmp_path / "room.toml"))],
                         stdout=write, stderr=subprocess.PIPE, text=True)
    os.close(write)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 4, err[-800:]
    assert "the JSON summary could not be written: standard output was closed" in err
    assert "Traceback" not in err and csv.read_text().startswith("t,")


def test_with_stderr_closed_stdout_holds_only_the_json_summary(tmp_path: Path) -> None:
    """`run --sim --json 2>&-`: Python sets sys.stderr to None and print(file=None) writes to
    stdout, so the event lines went to stdout beside the summary (25 lines). Stdout is the one
    summary object."""
    p = subprocess.run([sys.executable, "-m", "mobile_arm.cli", "run", "--sim", "--clock",
                        "virtual", "--map", "truth", "--no-grasp", "--json", "--scene",
                        str(scene_file(tmp_path / "room.toml"))],
                       stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                       timeout=300, preexec_fn=lambda: os.close(2))
    lines = p.stdout.splitlines()
    assert len(lines) == 1, lines[:3]
    assert json.loads(lines[0])["exit_code"] == p.returncode
