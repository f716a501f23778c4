"""Issue 18, second review: a run a stop signal ends says the tick it got to (with or without a
recording), records the outcome "interrupted" that `inspect` reads back, and with --json still
prints its (strict JSON) summary object. Subprocesses signalled once their progress shows."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from mobile_arm.recording.inspect import format_text, inspect_recording

CLI = [sys.executable, "-m", "mobile_arm.cli"]


def _interrupt(argv: list[str], cwd: Path, sig: int, marker: str) -> tuple[int, str, str]:
    """Run the command, send `sig` once a stderr line contains `marker` (its progress), and
    return its exit code, stdout and the rest of stderr."""
    proc = subprocess.Popen([*CLI, *argv], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if marker in line:
            break
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    return proc.returncode, out, "".join(seen) + err


def _progress_tick(err: str, prefix: str) -> int:
    return max(int(line.split()[2 if prefix == "check:" else 1]) for line in err.splitlines()
               if line.startswith(prefix))


def test_check_without_a_recording_says_the_tick_it_reached(tmp_path: Path) -> None:
    rc, _, err = _interrupt(["check", "--steps", "10000000"], tmp_path, signal.SIGTERM,
                            "check: tick")
    assert rc == 128 + signal.SIGTERM
    last = err.strip().splitlines()[-1]
    assert last.startswith("interrupted at tick ")
    # "tick k of N" is printed before tick k runs: the last tick done is at least k - 1
    assert int(last.split()[-1]) >= _progress_tick(err, "check:") - 1 > 0


def test_an_interrupted_recording_is_inspected_as_interrupted(tmp_path: Path) -> None:
    rc, _, err = _interrupt(["check", "--steps", "10000000", "--record", "c.rrd"], tmp_path,
                            signal.SIGINT, "check: tick")
    assert rc == 130
    tick = int(err.strip().splitlines()[-1].split(";")[0].split()[-1])
    report = inspect_recording(tmp_path / "c.rrd")
    assert report["outcome"] == "interrupted" and report["interrupted"]
    assert not report["complete"] and report["ticks"] == tick == report["last_tick"]
    assert report["consistent"] is True
    text = format_text(report)
    assert "interrupted: the run did not finish" in text and f"at tick {tick}" in text


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_json_run_prints_its_summary_object(tmp_path: Path, sig: int) -> None:
    rc, out, err = _interrupt(["demo", "--json", "--no-record"], tmp_path, sig, "tick ")
    assert rc == 128 + sig
    summary = json.loads(out, parse_constant=lambda c: pytest.fail(f"not strict JSON: {c}"))
    assert summary["outcome"] == "interrupted" and summary["exit_code"] == rc
    assert summary["ticks"] >= _progress_tick(err, "tick") > 0
    assert f"interrupted at tick {summary['ticks']}" in err
