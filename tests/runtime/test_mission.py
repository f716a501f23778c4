"""The look-around of the daemon's mission (runtime.mission.LookAround): what the camera sees
while it runs (synthetic depth of an empty floor carved into the observed-free space, stepped
by a plain integrator), where it leaves the camera, and the postures of a model without the
base's yaw."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mobile_arm.model.robot import MobileArm
from mobile_arm.planning.scene import random_room
from mobile_arm.runtime.config import load_settings
from mobile_arm.runtime.locked import mission_robot
from mobile_arm.runtime.mission import LOOK_SEQUENCE, LookAround
from perception.frame import Intrinsics
from perception.free_space import FreeSpace
from perception.synthetic import NoiseModel, Scene, render

LOWER, UPPER = np.array([-2.0, -2.0, -0.01]), np.array([2.0, 2.0, 1.2])
CAMERA_EVERY = 5  # ticks between frames: the daemon's camera at 10 Hz, the filter at 50 Hz


def _look(robot: MobileArm, aim: np.ndarray | None = None,
          space: FreeSpace | None = None) -> tuple[np.ndarray, LookAround]:
    """Step a look-around from the neutral pose in an empty room (q += u dt, as a filter that
    never intervenes), carving a frame of the bare floor into `space` every `CAMERA_EVERY`
    ticks; the final q (nq,) and the controller."""
    settings = load_settings(None)
    q = robot.neutral()
    args = (robot, q, (), LOWER, UPPER, settings, settings.daemon.look_j1,
            settings.daemon.look_pitch)
    look = LookAround(*args) if aim is None else LookAround(*args, aim)
    k = Intrinsics.d435(160, 120)
    rng = np.random.default_rng(0)
    dt = settings.core.filter.dt
    for tick in range(5000):
        step = look.step(q)
        if step.done:
            assert step.outcome == "looked", step.reason
            return q, look
        q = q + step.u_nominal * dt
        if space is not None and tick % CAMERA_EVERY == 0:
            T = robot.frame_pose("camera", q)
            space.carve(render(Scene(()), T, k, NoiseModel(), rng), T)
    raise AssertionError("the look-around did not end")


def _floor_free(space: FreeSpace, xy: np.ndarray) -> np.ndarray:
    """(k,) whether the floor column at each point (k, 2) is observed free from the floor up."""
    lo, hi = space.runs()
    ij, inside = space.grid.index(np.c_[xy, np.zeros(len(xy))])
    assert inside.all()
    return (lo[ij[:, 0], ij[:, 1]] == 0) & (hi[ij[:, 0], ij[:, 1]] > 0)


def test_the_look_around_sees_the_floor_beside_the_robot(robot: MobileArm) -> None:
    """After the look-around the floor 1 m away is observed free ahead, to both sides and
    half-way behind (it used to end at ±79° from ahead: J1 ±0.9 rad and half the field of
    view, so a goal to the side lay in unknown space); straight behind stays unseen."""
    space = FreeSpace.over(LOWER, UPPER)
    _look(robot, space=space)
    bearings = np.radians([0.0, 45.0, 90.0, 135.0, -45.0, -90.0, -135.0])
    for r in (0.7, 1.0, 1.4):
        ring = r * np.c_[np.cos(bearings), np.sin(bearings)]
        seen = _floor_free(space, ring)
        assert seen.all(), (r, np.degrees(bearings[~seen]))
    assert not _floor_free(space, np.array([[-1.4, 0.0]])).any()


@pytest.mark.parametrize("aim", [(2.5, 1.8), (0.0, 2.0), (-1.0, 1.4), (-2.0, 0.1),
                                 (0.3, -2.0)])
def test_the_look_around_ends_with_the_camera_toward_the_goal(robot: MobileArm,
                                                             aim: tuple[float, float]) -> None:
    """The last posture turns the camera toward the aim (the goal): by J1 within its range,
    else the base by quarter turns and J1 the rest; the base keeps its place."""
    q, _ = _look(robot, np.array(aim))
    T = robot.frame_pose("camera", q)
    axis = math.atan2(T[1, 2], T[0, 2])
    toward = math.atan2(aim[1] - T[1, 3], aim[0] - T[0, 3])
    assert abs((axis - toward + math.pi) % (2 * math.pi) - math.pi) < math.radians(3)
    yaw = q[robot.index("base_yaw")]
    assert abs(yaw - round(yaw / (math.pi / 2)) * math.pi / 2) < 0.03
    np.testing.assert_allclose(q[:2], 0.0, atol=1e-9)


@pytest.mark.parametrize("held", [False, True])
def test_without_the_base_yaw_the_look_around_moves_the_arm_alone(robot: MobileArm,
                                                                  held: bool) -> None:
    """A model without base_yaw (reduced), or holding it (a scene locking arm joints: velocity
    limit 0), leaves out the postures that turn the base (they used to stall, 2 s each)."""
    if held:
        model = mission_robot(robot, random_room(0, "3"))
        assert model.velocity_limit[model.index("base_yaw")] == 0
    else:
        model = robot.reduced(["J1", "J2", "J3"])
    settings = load_settings(None)
    look = LookAround(model, model.neutral(), (), LOWER, UPPER, settings,
                      settings.daemon.look_j1, settings.daemon.look_pitch, np.array([-2.0, 1.0]))
    turning = sum(1 for *_, base in LOOK_SEQUENCE if base)
    assert turning and len(look.postures) == len(LOOK_SEQUENCE) - turning + 1
    base = [model.index(n) for n in model.joint_names if n.startswith("base")]
    assert all(np.all(p[base] == 0.0) for p in look.postures)
