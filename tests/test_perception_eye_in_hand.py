"""Eye-in-hand: one world scene seen from many camera poses gives the same world boxes."""

import numpy as np

from perception import Detector, Intrinsics, NoiseModel, Scene, SceneObject, render
from perception.boxes import Box, aligned, yaw_rotation
from perception.synthetic import look_at

K = Intrinsics.d435()
SCENE = Scene((
    SceneObject(Box(np.array([1.2, 0.15, 0.1]), np.array([0.08, 0.06, 0.1]), yaw_rotation(0.4)),
                "red"),
    SceneObject(Box(np.array([1.0, -0.25, 0.06]), np.array([0.05, 0.1, 0.06]),
                    yaw_rotation(-0.9)), "red"),
    SceneObject(Box(np.array([0.9, 0.0, 0.02]), np.array([0.02, 0.02, 0.02]),
                    yaw_rotation(0.2)), "green"),
))


def camera_poses():
    """Twelve poses: base moved and turned, camera raised, tilted and panned (as J1-J3 do)."""
    poses = []
    for i, (x, y, h, pan) in enumerate([(0.0, 0.0, 0.45, 0.0), (0.2, 0.1, 0.5, 0.05),
                                        (-0.1, -0.2, 0.4, -0.1), (0.3, -0.1, 0.55, 0.1),
                                        (0.1, 0.3, 0.35, -0.2), (-0.2, 0.1, 0.6, 0.0),
                                        (0.25, 0.25, 0.45, 0.15), (0.0, -0.3, 0.5, 0.2),
                                        (-0.3, -0.1, 0.45, -0.05), (0.35, 0.0, 0.4, 0.0),
                                        (0.15, -0.25, 0.65, 0.1), (-0.15, 0.25, 0.5, -0.15)]):
        aim = np.array([1.05 + 0.05 * np.sin(i), -0.05 + pan, 0.05])
        poses.append(look_at(np.array([x, y, h]), aim))
    return poses


def world_boxes(poses):
    detector = Detector()
    rng = np.random.default_rng(11)
    out = []
    for T in poses:
        det = detector.detect(render(SCENE, T, K, NoiseModel(), rng), T)
        assert det.ok and len(det.obstacles) == 2 and det.target is not None
        out.append((sorted(det.obstacles, key=lambda b: b.center[1]), det.target))
    return out


def test_same_world_boxes_from_every_pose():
    poses = camera_poses()
    assert len({tuple(T[:3, 3]) for T in poses}) >= 10
    truth = sorted(SCENE.boxes("red"), key=lambda b: b.center[1])
    for boxes, target in world_boxes(poses):
        assert np.linalg.norm(target - SCENE.boxes("green")[0].center) < 0.015
        for b, t in zip(boxes, truth, strict=True):
            assert np.linalg.norm(b.center - t.center) < 0.03
            assert np.abs(2 * aligned(b, t.yaw).half_sizes - 2 * t.half_sizes).max() < 0.03
