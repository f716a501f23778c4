"""Observed-free space (perception.free_space), the exact safe-set test (planner.clear_of) and
the frontier travel path, against independent references: synthetic ground truth checked with
coal, scipy's LP, and brute-force voxel sampling."""

from __future__ import annotations

import time

import coal
import numpy as np
import pytest
from scipy.optimize import linprog

from mobile_arm.config import ConfigError
from mobile_arm.geometry.box import Box
from mobile_arm.model.robot import MobileArm, coal_box
from mobile_arm.planning.planner import Goal, PlannerConfig, clear_of, travel_path
from mobile_arm.safety.safe_sets import Polytope
from perception.config import FreeSpaceConfig, PerceptionConfig
from perception.frame import Frame, Intrinsics
from perception.free_space import FreeSpace
from perception.synthetic import NoiseModel, Scene, SceneObject, look_at, render

LOWER, UPPER = np.array([-0.6, -1.5, -0.01]), np.array([3.5, 2.0, 1.2])
BOXES = (Box(np.array([1.2, 0.3, 0.25]), np.array([0.15, 0.2, 0.25])),
         Box.from_yaw(np.array([0.6, -0.7, 0.3]), np.array([0.2, 0.12, 0.3]), 0.5),
         Box(np.array([2.2, -0.2, 0.45]), np.array([0.1, 0.3, 0.05])))  # a shelf in the air


def _views(robot: MobileArm) -> list[np.ndarray]:
    """Camera poses of the robot at its start: J1 and J3 swept as in the look-around."""
    poses = []
    for j1 in np.linspace(-0.9, 0.9, 7):
        for j3 in (0.5, 0.0, -0.5):
            q = robot.neutral()
            q[robot.index("joint1")], q[robot.index("joint3")] = j1, j3
            poses.append(robot.frame_pose("camera", q))
    return poses


def _carved(robot: MobileArm, config: PerceptionConfig, noise: NoiseModel,
            boxes: tuple[Box, ...] = BOXES) -> FreeSpace:
    scene = Scene(tuple(SceneObject(b, "red") for b in boxes))
    space = FreeSpace.over(LOWER, UPPER, config)
    rng = np.random.default_rng(3)
    k = Intrinsics.d435(320, 240)
    for T in _views(robot):
        space.carve(render(scene, T, k, noise, rng), T)
    return space


def _voxel_boxes(space: FreeSpace, mask: np.ndarray) -> list[Box]:
    g = space.grid
    idx = np.argwhere(mask)
    return [Box(g.lower + (i + 0.5) * g.cell, np.full(3, g.cell / 2)) for i in idx]


def _touching(a: Box, b: Box) -> bool:
    """coal: whether boxes a and b overlap (deeper than 1e-9 m)."""
    req, res = coal.CollisionRequest(), coal.CollisionResult()
    sa, ta = coal_box(a)
    sb, tb = coal_box(b)
    req.security_margin = -1e-9
    return coal.collide(sa, ta, sb, tb, req, res) > 0


def _above_floor(box: Box, floor: float) -> Box:
    """The part of an upright box above height `floor`."""
    lo, hi = box.center[2] - box.half_sizes[2], box.center[2] + box.half_sizes[2]
    lo = max(lo, floor)
    return Box(np.r_[box.center[:2], (lo + hi) / 2], np.r_[box.half_sizes[:2], (hi - lo) / 2],
               box.rotation)


@pytest.mark.parametrize("ground_standing", [False, True])
def test_cells_marked_free_are_truly_free(robot: MobileArm, ground_standing: bool) -> None:
    """Every observed-free voxel (noisy synthetic depth, the look-around's views) misses every
    true obstacle (coal) above floor_tolerance (1 cm: a return lower is the floor seen there;
    this was above the floor layer, 4 cm, when ground_contact was the floor's), and so does
    every point outside the unknown boxes below max_height (the planner's view). The strict
    model sees the shelf in the air too; the ground-standing one assumes what it has not seen
    stands on the ground."""
    cfg = PerceptionConfig(free_space=FreeSpaceConfig(ground_standing=ground_standing))
    boxes = BOXES[:2] if ground_standing else BOXES
    space = _carved(robot, cfg, NoiseModel(), boxes)
    floor = cfg.free_space.floor_tolerance
    truth = [_above_floor(b, floor) for b in boxes]
    free = _voxel_boxes(space, space.free)
    assert len(free) > 2000
    assert not [v for v in free for b in truth if _touching(v, b)]
    unknown = space.unknown_boxes()
    rng = np.random.default_rng(0)
    pts = rng.uniform(np.r_[LOWER[:2], floor], np.r_[UPPER[:2], 0.8], size=(40000, 3))
    known = ~np.any([u.contains(pts) for u in unknown], axis=0)
    assert known.sum() > 3000
    assert not any(b.contains(pts[known]).any() for b in boxes)


def test_unknown_boxes_cover_every_voxel_not_free(robot: MobileArm) -> None:
    """Strict model, no rounding: each voxel not observed free has its centre in an unknown box,
    each free voxel of a column's lowest run has none; a few dozen boxes."""
    cfg = PerceptionConfig(free_space=FreeSpaceConfig(ground_standing=False, box_height=0.05,
                                                      max_height=2.0))
    space = _carved(robot, cfg, NoiseModel.exact())
    unknown = space.unknown_boxes()
    g = space.grid
    centres = g.lower + (np.argwhere(np.ones(g.shape, bool)) + 0.5) * g.cell
    inside = np.zeros(len(centres), bool)
    for u in unknown:
        inside |= u.contains(centres)
    free = space.free.reshape(-1)
    assert inside[~free].all()
    lo, hi = space.runs()
    layer = np.arange(g.shape[2])[None, None, :]
    in_run = ((layer >= lo[..., None]) & (layer < hi[..., None])).reshape(-1)
    assert in_run.any() and not inside[in_run].any()
    assert len(unknown) < 2000


def test_pixels_without_depth_carve_nothing() -> None:
    """Depth 0 (no return), NaN and beyond max_depth: no voxel becomes free."""
    k = Intrinsics.d435(64, 48)
    depth = np.zeros((48, 64))
    depth[:16] = np.nan
    depth[16:32] = 9.0
    frame = Frame(np.zeros((48, 64, 3), np.uint8), depth, k)
    space = FreeSpace.over(LOWER, UPPER)
    T = np.eye(4)
    T[:3, 3] = (0.0, 0.0, 0.4)
    space.carve(frame, T)
    assert not space.free.any()


def test_ground_standing_column_free_up_to_its_lowest_return() -> None:
    """A column whose floor is seen is free from the floor to its lowest return, not beyond."""
    space = FreeSpace.over(np.array([0.0, 0.0, 0.0]), np.array([0.5, 0.5, 1.0]))
    space.carved[1:8, 1:8, 0:2] = True  # the floor seen there, and just above it
    space.occupied[4, 4, 12] = True
    lo, hi = space.runs()
    assert (lo[4, 4], hi[4, 4]) == (0, 12)
    assert (lo[2, 2], hi[2, 2]) == (0, 16)  # up to max_height
    assert hi[1, 1] == 0  # a neighbour not seen: unknown


def test_robot_volume_marked_free() -> None:
    space = FreeSpace.over(np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.0]))
    space.mark_free(np.array([-0.3, -0.3, 0.0]), np.array([0.3, 0.3, 0.5]))
    assert space.contains(np.array([[0.0, 0.0, 0.25], [0.24, -0.24, 0.44]])).all()
    assert not space.contains(np.array([[0.0, 0.0, 0.6], [0.5, 0.0, 0.1]])).any()


def test_carve_cost_at_the_daemons_camera_size(robot: MobileArm) -> None:
    """One 320 x 240 frame carved and turned into boxes in well under the camera period."""
    scene = Scene(tuple(SceneObject(b, "red") for b in BOXES))
    T = _views(robot)[10]
    frame = render(scene, T, Intrinsics.d435(320, 240), NoiseModel(), np.random.default_rng(0))
    space = FreeSpace.over(LOWER, UPPER)
    t0 = time.process_time()
    for _ in range(5):
        space.carve(frame, T)
        space.unknown_boxes()
    assert (time.process_time() - t0) / 5 < 0.1


def _lp_intersects(S: Polytope, box: Box) -> bool:
    """scipy: whether S and the box have a common point (a feasibility LP)."""
    R, c, h = box.rotation, box.center, box.half_sizes
    A = np.vstack([S.A, R.T, -R.T])
    b = np.concatenate([S.b, R.T @ c + h, h - R.T @ c])
    res = linprog(np.zeros(3), A_ub=A, b_ub=b, bounds=[(None, None)] * 3, method="highs")
    return res.status == 0


def test_clear_of_agrees_with_an_lp() -> None:
    """clear_of(S, [box]) is True exactly when scipy's LP finds no common point (random
    polytopes and oriented boxes, many of them near-touching)."""
    rng = np.random.default_rng(1)
    disagreements, clear = 0, 0
    for _ in range(300):
        A = np.vstack([rng.normal(size=(6, 3)), np.eye(3), -np.eye(3)])
        S = Polytope(A, np.r_[np.abs(rng.normal(size=6)) * 0.5 + 0.2, np.full(6, 1.5)])
        box = Box.from_yaw(rng.uniform(-1, 1, 3), rng.uniform(0.05, 0.4, 3), rng.uniform(-3, 3))
        ours = clear_of(S, [box])
        clear += ours
        disagreements += ours == _lp_intersects(S, box)
    assert disagreements == 0 and 30 < clear < 270


def test_frontier_path_when_only_unknown_space_blocks_the_goal(robot: MobileArm) -> None:
    """A goal behind unknown space: a frontier path to the observed-free pose nearest it;
    without the unknown boxes the ordinary path; with a real wall instead, no path."""
    q = robot.neutral()
    goal = Goal.from_box([2.5, -0.3], [2.9, 0.3])
    lower, upper = np.array([-0.6, -1.0, -0.01]), np.array([3.2, 1.0, 1.2])
    unknown = (Box(np.array([2.0, 0.0, 0.5]), np.array([0.2, 1.0, 0.7])),)
    cfg = PlannerConfig()
    plain = travel_path(robot, q, goal, (), lower, upper, cfg)
    assert plain.ok and not plain.frontier
    front = travel_path(robot, q, goal, (), lower, upper, cfg, unknown)
    assert front.ok and front.frontier and "not observed free" in front.reason
    end = front.configurations[-1, :2]
    assert 1.0 < end[0] < 1.8
    wall = travel_path(robot, q, goal, unknown, lower, upper, cfg)
    assert not wall.ok


def test_free_space_reaches_the_voxel_in_front_of_a_face_seen_head_on(robot: MobileArm) -> None:
    """A wall 1 m ahead, its face 2 cm into a voxel: the voxel in front of that one is observed
    free where the camera sees the face below its view's top edge (rays carve to within
    1 cm + 3 sigma of the returns; a return occupies its own voxel only), none beyond the face.
    It used to end a voxel earlier (returns occupied their neighbours, rays stopped 5 cm
    short): every face grew by 5-10 cm, closing doors the robot fits through."""
    face = 1.22
    wall = Box(np.array([face + 0.15, 0.0, 0.4]), np.array([0.15, 0.6, 0.4]))
    scene = Scene((SceneObject(wall, "red"),))
    space = FreeSpace.over(LOWER, UPPER)
    rng = np.random.default_rng(0)
    k = Intrinsics.d435(320, 240)
    T = robot.frame_pose("camera", robot.neutral())
    for _ in range(3):
        space.carve(render(scene, T, k, NoiseModel(), rng), T)
    g = space.grid
    i = round((face - g.lower[0]) / g.cell) - 1  # the voxel [1.15, 1.20)
    assert g.lower[0] + (i + 1) * g.cell == pytest.approx(1.2)
    j = slice(*np.searchsorted(g.lower[1] + g.cell * np.arange(g.shape[1]), [-0.2, 0.2]))
    z = slice(*np.searchsorted(g.z(np.arange(g.shape[2])), [0.05, 0.2]))
    assert space.free[i, j, z].mean() > 0.9
    assert not space.free[i + 1:].any()


def test_ground_standing_column_free_above_a_surface_seen_from_above() -> None:
    """A run that starts on a return (a support's top seen from above) is free up to the
    column's next return, as one from the floor (it ended where the rays stopped crossing it,
    so the arm could not reach over the support beside the grasp target); a run in mid-air
    (nothing seen under it) keeps only the voxels rays crossed."""
    space = FreeSpace.over(np.array([0.0, 0.0, 0.0]), np.array([0.5, 0.5, 1.0]))
    space.carved[1:8, 1:8, 5:9] = True  # crossed just above the top of a support...
    space.occupied[1:8, 1:8, 4] = True  # ... seen at layer 4
    space.occupied[4, 4, 12] = True
    space.occupied[2, 2, 4] = False  # no return under this column's run: in mid-air
    lo, hi = space.runs()
    assert (lo[4, 4], hi[4, 4]) == (6, 12)  # rounded up to a box_height step, to the return
    assert (lo[3, 3], hi[3, 3]) == (6, 16)  # up to max_height
    assert (lo[2, 2], hi[2, 2]) == (6, 8)  # the layers rays crossed (and their neighbours)


def _plate_views(plate: Box, ranges: tuple[float, ...], config: PerceptionConfig) -> FreeSpace:
    """Free space carved by a camera 0.43 m up (the neutral camera's height) looking at the
    plate's centre from each range (m) in turn, from -x, three noisy frames each."""
    scene = Scene((SceneObject(plate, "red"),))
    space = FreeSpace.over(np.array([-4.0, -1.5, -0.01]), np.array([3.5, 1.5, 1.2]), config)
    rng = np.random.default_rng(5)
    k = Intrinsics.d435(320, 240)
    for r in ranges:
        eye = plate.center + np.array([-np.sqrt(r**2 - 0.43**2), 0.0, 0.43 - plate.center[2]])
        T = look_at(eye, plate.center)
        for _ in range(3):
            space.carve(render(scene, T, k, NoiseModel(), rng), T)
    return space


@pytest.mark.parametrize("height, ranges, pose_error", [
    (0.025, (1.0, 0.74, 0.59), None),  # approached as the robot drives at it: the defaults
    (0.025, (1.0,), 0.0),  # a pose known exactly
    (0.015, (2.0, 0.8), 0.0)])
def test_a_low_plate_seen_near_is_never_free(height: float, ranges: tuple[float, ...],
                                              pose_error: float | None) -> None:
    """A plate on the path, 2.5 cm tall, seen from 1, 0.74 and 0.59 m (0.9, 0.6, 0.4 m to its
    centre over the floor): no point of its near half (the side the robot comes from) is
    observed free; with a pose known exactly (pose_error 0), 2.5 cm seen from 1 m and 1.5 cm
    from 0.8 m (after 2 m): no point of it is observed free (its returns stand above
    floor_tolerance plus 3 sigma of their height plus pose_error times their horizontal
    distance), although the floor beyond it is, out to 3 m (no voxel but the plate's is
    occupied). They were free: returns within ground_contact
    (3 cm) of the floor counted as the floor, and the base box, from z = 0, drove into the
    plate. From afar much of it is within the tolerance (floor); seen near, its returns win
    over that carve."""
    fs = FreeSpaceConfig() if pose_error is None else FreeSpaceConfig(pose_error=pose_error)
    cfg = PerceptionConfig(free_space=fs)
    plate = Box(np.array([1.0, 0.0, height / 2]), np.array([0.25, 0.3, height / 2]))
    inside = plate.center + plate.half_sizes * np.random.default_rng(0).uniform(-1, 1, (500, 3))
    if pose_error is None:  # its far half is nearer than 0.5 m only under the camera
        inside = inside[inside[:, 0] <= plate.center[0]]
    if len(ranges) > 1:
        assert _plate_views(plate, ranges[:1], cfg).contains(inside).mean() > 0.3  # floor there
    space = _plate_views(plate, ranges, cfg)
    assert not space.contains(inside).any()
    g = space.grid
    centres = g.lower + (np.argwhere(space.occupied) + 0.5) * g.cell
    assert len(centres) and plate.inflated(g.cell).contains(centres).all()  # the plate only
    x = np.linspace(1.4, 3.0 if len(ranges) == 1 else 2.0, 30)  # the floor beyond, seen free
    floor = np.column_stack([x, np.zeros_like(x), np.full_like(x, 0.01)])
    assert space.contains(floor).mean() > 0.8


def test_floor_tolerance_and_pose_error_are_validated() -> None:
    with pytest.raises(ConfigError, match=r"floor_tolerance.*\(0, 0\.1\] m"):
        FreeSpaceConfig(floor_tolerance=0.0)
    with pytest.raises(ConfigError, match="floor_tolerance"):
        FreeSpaceConfig(floor_tolerance=0.5)
    with pytest.raises(ConfigError, match=r"pose_error.*\[0, 0\.2\] rad"):
        FreeSpaceConfig(pose_error=-0.01)
