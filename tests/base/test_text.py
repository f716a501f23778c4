"""Counts in messages: "1 region", "2 regions" (the command line said "after 1 regions")."""

from __future__ import annotations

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
