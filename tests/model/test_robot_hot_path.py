"""The robot's hot-path views for the safety filter's kernels: the edge points by parent joint
and offset, the joint placements and Jacobian read in place after `update_motion` /
`update_positions`."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from mobile_arm.model.robot import MobileArm


def _points_from_views(robot: MobileArm) -> np.ndarray:
    M = robot.placements[robot.edge_parents]  # (k, 4, 3): rotation columns, translation
    return np.einsum("kc,kcx->kx", robot.edge_offsets, M[:, :3]) + M[:, 3]


def test_parents_and_offsets_give_the_edge_points(robot: MobileArm) -> None:
    rng = np.random.default_rng(3)
    for model in (robot, robot.reduced(["J1", "J2"])):
        for _ in range(20):
            q = model.random_configuration(rng)
            model.update_positions(q)
            frames = model.model.createData()
            pin.framesForwardKinematics(model.model, frames, q)
            want = np.array([frames.oMf[i].translation for i in model.edge_frame_ids])
            np.testing.assert_allclose(_points_from_views(model), want, rtol=0, atol=1e-14)
            np.testing.assert_allclose(model.positions(q), want, rtol=0, atol=1e-14)


def test_the_jacobian_view_follows_update_motion_in_place(robot: MobileArm) -> None:
    Jt = robot.jacobian_columns
    address = Jt.__array_interface__["data"][0]
    rng = np.random.default_rng(4)
    for _ in range(5):
        q = robot.random_configuration(rng)
        robot.update_motion(q)
        data = robot.model.createData()
        J = pin.computeJointJacobians(robot.model, data, q)
        assert Jt.shape == (robot.nv, 6) and Jt.flags.c_contiguous
        assert robot.jacobian_columns.__array_interface__["data"][0] == address
        np.testing.assert_array_equal(Jt, J.T)
        _, J6 = robot.motion(q)
        np.testing.assert_array_equal(Jt, J6.T)
