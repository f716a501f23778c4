"""The `mobile-arm` entry point: help, check, and errors for bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from mobile_arm.cli import main


def test_check_runs_the_filter_and_reports(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "--steps", "200"]) == 0
    out = capsys.readouterr().out
    assert "edge points at the neutral configuration" in out
    assert "base_corner_7" in out and "filter step: median" in out and out.rstrip().endswith("ok")


def test_check_rejects_bad_steps(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        main(["check", "--steps", "0"])
    assert e.value.code == 2
    assert "argument --steps: expected an integer ≥ 1, got 0" in capsys.readouterr().err


def test_bad_config_is_an_error_naming_the_key(tmp_path: Path, capsys) -> None:
    cfg = tmp_path / "robot.toml"
    cfg.write_text("[filter]\ngamma = 'high'\n")
    assert main(["--config", str(cfg), "check", "--steps", "10"]) == 1
    assert "filter.gamma" in capsys.readouterr().err


def test_console_script_help_lists_the_commands() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "mobile_arm.cli", "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    for command in ("check", "sim-hw", "arm", "base", "perceive"):
        assert command in out


def test_long_work_says_how_far_it_is_on_stderr(capsys: pytest.CaptureFixture[str],
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """`demo` (through the grasp, not only the navigation), `sim maze` and `check` print
    progress on stderr only: stdout holds the result (with --json, one JSON object)."""
    import json

    from mobile_arm.cli import check

    assert main(["demo", "--no-record", "--json"]) == 0
    out, err = capsys.readouterr()
    result = json.loads(out)  # nothing but the result
    ticks = [int(line.split()[1]) for line in err.splitlines() if line.startswith("tick ")]
    assert max(ticks) > result["navigation"]["ticks"] and "grasp: approach" in err
    assert max(ticks) == result["ticks"] // 100 * 100  # every 100 ticks to the end
    assert main(["sim", "maze"]) == 0
    out, err = capsys.readouterr()
    assert "tick   100  base" in err and "tick " not in out
    monkeypatch.setattr(check, "PROGRESS_PERIOD", 0.0)  # a line every tick
    assert main(["check", "--steps", "30"]) == 0
    out, err = capsys.readouterr()
    assert "check: tick 29 of 30" in err and "check: tick" not in out


@pytest.mark.parametrize(("world", "kind", "other"), [("maze", "mobile_arm", "arm"),
                                                       ("arm", "rod", "maze")])
def test_sim_refuses_a_scene_of_the_other_kind(world: str, kind: str, other: str,
                                                tmp_path: Path, capsys) -> None:
    """`sim maze --scene` given an arm scene (or `sim arm` a rod) ran it anyway: one line
    naming the scene's kind, the kind the world runs and the command that runs it; exit 1."""
    scene = tmp_path / "scene.toml"
    rod = kind == "rod"
    scene.write_text(("[robot]\nkind = \"rod\"\nlength = 0.5\n" if rod else "")
                     + f"[workspace]\nlower = {[0, 0] if rod else [0, 0, -0.01]}\n"
                     f"upper = {[3, 3] if rod else [3, 3, 1.2]}\n"
                     f"[start]\nq = {[0.5] * 2 + [0] if rod else [0.5, 0.5] + [0] * 7}\n"
                     "[goal]\nregion = { lower = [2.2, 2.2], upper = [2.8, 2.8] }\n")
    assert main(["sim", other, "--scene", str(scene), "--json"]) in (0, 3)  # its own world
    capsys.readouterr()
    assert main(["sim", world, "--scene", str(scene)]) == 1
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1
    assert f"is a {kind} scene" in err and f"sim {world} runs" in err
    assert f"sim {other} --scene {scene}" in err
