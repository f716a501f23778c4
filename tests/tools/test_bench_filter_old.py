"""bench_filter --old: the old step is the general path on the very same polytope, and a short
run prints old against new with their agreement and every target's OK / MISSED."""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
import pytest

from mobile_arm.safety.safe_sets import Polytope

BENCH = Path(__file__).parents[2] / "tools" / "bench_filter.py"


def test_the_old_step_is_the_general_path_on_the_same_arrays() -> None:
    general_path = runpy.run_path(str(BENCH))["general_path"]
    poly = Polytope.from_box(np.zeros(3), np.ones(3))
    old = general_path(poly)
    assert isinstance(old, Polytope) and type(old) is not Polytope  # filter: the general path
    assert old.A is poly.A and old.b is poly.b and old.chebyshev_radius == poly.chebyshev_radius


def test_a_short_run_prints_old_against_new(capsys: pytest.CaptureFixture[str]) -> None:
    main = runpy.run_path(str(BENCH), run_name="bench")["main"]
    main(["--steps", "60", "--warmup", "10", "--old", "--paced", "2"])
    out = capsys.readouterr().out
    assert "old (general path) / new: median" in out
    assert "the two closed loops: 0 different statuses, max |Δu| 0.00e+00" in out
    assert "paced (sleep) median old / new" in out and "old, paced (sleep between)" in out
    for target in ("back to back median", "back to back p99", "paced (sleep) median"):
        assert f"OK  {target}" in out or f"MISSED  {target}" in out
