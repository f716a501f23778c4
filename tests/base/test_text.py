"""Counts in messages: "1 region", "2 regions" (the command line said "after 1 regions")."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mobile_arm.cli import main
from mobile_arm.text import plural


def test_plural() -> None:
    assert plural(1, "region") == "1 region" and plural(2, "region") == "2 regions"
    assert plural(0, "box", "boxes") == "0 boxes" and plural(1, "box", "boxes") == "1 box"


def test_one_tick_is_one_tick(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "--steps", "1"]) == 0
    out = capsys.readouterr().out
    assert "filter: 1 tick, " in out and "1 ticks" not in out


def test_one_region_is_one_region(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A rod in an empty room reaches its goal through a single region: "after 1 region"."""
    scene = tmp_path / "rod.toml"
    scene.write_text("[robot]\nkind = \"rod\"\nlength = 0.5\n[workspace]\nlower = [0, 0]\n"
                     "upper = [3, 3]\n[start]\nq = [0.5, 0.5, 0]\n"
                     "[goal]\nregion = { lower = [2.2, 2.2], upper = [2.8, 2.8] }\n")
    assert main(["sim", "maze", "--scene", str(scene), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["regions"] == 1 and result["reason"].endswith("after 1 region")
