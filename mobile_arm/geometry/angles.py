"""Angles: the one wrap of an angle (rad) into [-π, π)."""

from __future__ import annotations

import math
from typing import TypeVar

import numpy as np

A = TypeVar("A", float, np.ndarray)


def wrap_angle(angle: A) -> A:
    """`angle` (rad; a float or an array, elementwise) in [-π, π)."""
    wrapped: A = (angle + math.pi) % (2 * math.pi) - math.pi
    return wrapped
