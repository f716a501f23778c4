"""`mobile-arm config --print-default / --check`, and the daemon's settings validation."""

from __future__ import annotations

import ast
import dataclasses
import re
import sys
import tomllib
from pathlib import Path

import pytest

from mobile_arm.cli import main
from mobile_arm.cli.config import schemas
from mobile_arm.config import ConfigError, build_section, core_sections
from mobile_arm.runtime.config import DaemonConfig, field_comments, load_settings


def printed_default(capsys) -> str:
    assert main(["config", "--print-default"]) == 0
    return capsys.readouterr().out


def plain(value):
    """A dataclass default as tomllib would read it back (tuples → lists, nested → dict; a
    core section held by another, e.g. the drivers' `limits`, is printed as its own)."""
    if dataclasses.is_dataclass(value):
        return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if type(getattr(value, f.name)) not in core_sections()}
    if isinstance(value, tuple | list):
        return [plain(v) for v in value]
    return value


def test_print_default_is_every_key_of_every_section(capsys) -> None:
    data = tomllib.loads(printed_default(capsys))
    found = schemas()
    assert set(data) == set(found)
    for name, cls in found.items():
        assert data[name] == plain(cls()), name  # independent: dataclass defaults vs TOML


def test_print_default_round_trips_through_the_loader(capsys) -> None:
    data = tomllib.loads(printed_default(capsys))
    for name, cls in schemas().items():
        assert build_section(cls, data[name], name) == cls()


def test_every_printed_key_says_what_it_means(capsys) -> None:
    """Each key has its own comment, at the end of its line or on the lines above it, and none
    is a placeholder for a key its source left uncommented ("# number", "# list of number")."""
    placeholder = re.compile(r"^(list of )*(number|integer|text|true / false|values)$")
    lines = printed_default(capsys).splitlines()
    for i, line in enumerate(lines):
        if "=" in line and not line.startswith(("#", "[")):
            inline = line.split("  # ", 1)[1] if "  # " in line else ""
            above = lines[i - 1][2:] if lines[i - 1].startswith("# ") else ""
            comment = inline or above
            assert comment and not placeholder.match(comment), line


def test_daemon_comments_come_from_the_source() -> None:
    _, inline = field_comments(DaemonConfig)["perception_timeout"]
    assert inline.startswith("obstacle map older than this")
    above, _ = field_comments(DaemonConfig)["state_timeout"]
    assert above == []


def test_check_accepts_the_default_file(tmp_path: Path, capsys) -> None:
    f = tmp_path / "robot.toml"
    f.write_text(printed_default(capsys))
    assert main(["config", "--check", str(f)]) == 0
    assert "ok" in capsys.readouterr().out


@pytest.mark.parametrize(("text", "message"), [
    ("[daemon]\noverrun = 0.5\n", "daemon.overrun = 0.5"),
    ("[daemon]\ncamera = 'webcam'\n", "daemon.camera = 'webcam'"),
    ("[daemon]\ncamera = 'file'\n", "daemon.camera_file"),
    ("[daemon]\nperception_timeout = -1\n", "daemon.perception_timeout = -1"),
    ("[daemon]\nrate = 50\n", "unknown key(s) ['rate'] in [daemon]"),
    ("[daemon]\nhome = 'yes'\n", "daemon.home must be a bool"),
    ("[daemon]\nsupervisor_period = 0.01\n", "daemon.supervisor_period = 0.01"),
    ("[daemon]\nrealtime_priority = 120\n", "daemon.realtime_priority = 120"),
    ("[filter]\ndt = 0.2\n", "filter.dt = 0.2"),
    ("[drivers]\nmax_unacked = 0\n", "max_unacked"),
    ("[perception]\nmin_depth = 9.0\n", "min_depth"),
    ("[nonsense]\nx = 1\n", "unknown config section"),
    ("[perception.free_space]\ncell = 1e-6\n",
     "perception.free_space.cell = 1e-06: expected value(s) in [0.01, 0.5] m"),
    ("[perception.free_space]\ncell = 100\n", "perception.free_space.cell = 100.0"),
    ("[daemon]\nperceive_timeout = 1e9\n",
     "daemon.perceive_timeout = 1000000000.0: expected value(s) in (0, 120] s"),
    ("[daemon]\nlook_j1 = 99\n", "daemon.look_j1 = 99.0: expected value(s) in [0, 3.14159] rad"),
    ("[daemon]\nlook_j1 = 1.8\n", "within J1's range [-1.745, 1.745] rad"),
    ("[daemon]\noverrun = 1e6\n", "daemon.overrun = 1000000.0: expected value(s) in [1, 50]"),
    ("[daemon\n", "not valid TOML"),
])
def test_check_rejects_a_bad_file_naming_the_key(tmp_path: Path, capsys, text: str,
                                                 message: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    assert main(["config", "--check", str(f)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("mobile-arm config: error:") and message in err, err
    assert len(err.strip().splitlines()) == 1


def test_check_missing_file(tmp_path: Path, capsys) -> None:
    assert main(["config", "--check", str(tmp_path / "nope.toml")]) == 1
    assert "does not exist" in capsys.readouterr().err


def test_config_needs_one_action(capsys) -> None:
    with pytest.raises(SystemExit) as e:
        main(["config"])
    assert e.value.code == 2


def test_load_settings_cross_checks(tmp_path: Path) -> None:
    f = tmp_path / "c.toml"
    f.write_text("[filter]\ndt = 0.01\n[daemon]\nsupervisor_period = 0.002\n")
    s = load_settings(f)
    assert s.core.filter.dt == 0.01 and s.daemon.supervisor_period == 0.002
    f.write_text("[filter]\ndt = 0.005\n")  # supervisor 2 ms > dt / 4
    with pytest.raises(ConfigError, match=r"daemon\.supervisor_period"):
        load_settings(f)


@pytest.mark.parametrize("module", ["config", "run"])
def test_command_modules_import_only_the_standard_library(module: str) -> None:
    """Heavy imports stay inside `run` so `mobile-arm --help` starts fast."""
    path = Path(__file__).parents[2] / "mobile_arm" / "cli" / f"{module}.py"
    tree = ast.parse(path.read_text())
    for node in tree.body:
        if isinstance(node, ast.Import | ast.ImportFrom):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [
                node.module or ""]
            for name in names:
                top = name.split(".")[0]
                # --record/--live and the shared argument types: standard library only
                light = name in ("mobile_arm.recording.live", "mobile_arm.cli.common")
                assert light or top == "__future__" or top in sys.stdlib_module_names, name
