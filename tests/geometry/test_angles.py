"""wrap_angle: one wrap into [-π, π) for floats and arrays (mission, planner, workspace and the
daemon's yaw rate had a copy each)."""

from __future__ import annotations

import math

import numpy as np

from mobile_arm.geometry.angles import wrap_angle


def test_wrap_angle_lands_in_minus_pi_to_pi_and_keeps_the_direction() -> None:
    a = np.random.default_rng(0).uniform(-50.0, 50.0, 2000)
    w = wrap_angle(a)
    assert np.all((w >= -math.pi) & (w < math.pi))
    assert np.allclose(np.sin(w), np.sin(a)) and np.allclose(np.cos(w), np.cos(a))
    assert wrap_angle(math.pi) == -math.pi and wrap_angle(-math.pi) == -math.pi
    assert isinstance(wrap_angle(7.0), float) and wrap_angle(7.0) == 7.0 - 2 * math.pi
