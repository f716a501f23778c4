"""The grasp's dock on the daemon (runtime.grasp_phase): a dock pose whose straight leg from the
staging pose no convex set holds (a quarter turn beside the target's support, as in seed 0's
grasp room) is reached in two legs, each in a safe set holding the robot at both its ends."""

from __future__ import annotations

import numpy as np
import pytest

from mobile_arm.errors import NoRegionError
from mobile_arm.geometry.box import Box
from mobile_arm.model.robot import MobileArm
from mobile_arm.planning.grasp import grasp_safe_set
from mobile_arm.runtime.config import load_settings
from mobile_arm.runtime.grasp_phase import DOCK_BACKOFF, GraspPhase

# The support as perceived (inflated, cut below the target), the target on it, the staging pose
# and the dock pose X_goal chose below it, turned a quarter turn (seed 0's grasp room).
SUPPORT = Box(np.array([3.45, 1.9, 0.08]), np.array([0.13, 0.13, 0.12]))
TARGET = np.array([3.45, 1.9, 0.22])
STAGING = np.array([2.66, 1.77, 0.0])
DOCK = np.array([3.36, 1.53, np.pi / 2])


def test_a_dock_beside_the_support_is_reached_in_two_legs(robot: MobileArm) -> None:
    settings = load_settings(None)
    q = robot.neutral()
    q[:3] = STAGING
    docked = q.copy()
    docked[:3] = DOCK
    lo, hi = np.r_[q[:2] - 2.0, -0.01], np.r_[q[:2] + 2.0, 2.0]
    with pytest.raises(NoRegionError):  # the straight leg: its hull meets the support's corner
        grasp_safe_set(robot, [q, docked], [SUPPORT], lo, hi, base_postures=2)
    grasp = GraspPhase.start(robot, settings, q, TARGET, [SUPPORT], dock=DOCK)
    assert isinstance(grasp, GraspPhase), grasp.reason
    legs = [p for p in grasp.phases if p.name == "dock"]
    assert len(legs) == 2
    behind = legs[0].posture[:2]
    np.testing.assert_allclose(DOCK[:2] - behind, DOCK_BACKOFF * np.array([0.0, 1.0]),
                               atol=1e-12)
    np.testing.assert_array_equal(legs[1].posture, docked)
    for start, leg in zip((q, legs[0].posture), legs, strict=True):
        for pose in (start, leg.posture):
            assert leg.safe_set.barrier_values(robot.positions(pose), robot.edge_radii).min() > 0
