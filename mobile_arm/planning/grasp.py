"""Grasp IK and the grasp motion: tool to the target, approach from above, through the filter.

`run_grasp` moves the arm (base held: its nominal command is zero) in two phases, each a
joint-space motion u_p = k (q_goal − q) bent by the SafetyFilter inside an IRIS safe set grown
around the robot's edge points at the start and the goal posture of the phase:

1. to the pre-grasp posture (tool backed off along the approach), the target's own box among
   the obstacles;
2. the last centimetres down to the grasp posture along the straight line of the approach
   (IK waypoints every centimetre, all of them seeds of the safe set), with the target's box
   removed from the obstacles (the gripper must enclose it);

then the gripper closes. Every tick is checked by coal against every obstacle but the target.

`solve_ik` finds arm joints (base fixed) with the tool point at a target and, optionally, the
tool's pointing axis along an approach direction: Levenberg-Marquardt on Pinocchio's frame
Jacobian, clipped to the joint limits, from several seeds (the current configuration first);
the converged solution closest to the current configuration wins, and without one the answer is
a failure with the best residual, never a configuration that misses the target.

The tool axis is the direction the gripper points, from J5 through J6 (−z of the tool frame).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from mobile_arm.config import load_section, require
from mobile_arm.errors import NoRegionError
from mobile_arm.geometry.box import Box, same_box
from mobile_arm.model.dh import ARM_JOINTS
from mobile_arm.model.robot import MobileArm
from mobile_arm.planning.camera import aim_camera
from mobile_arm.planning.regions import iris
from mobile_arm.safety.cbf import SafetyFilter
from mobile_arm.safety.qp import NO_BOUND, OPTIMAL, SOFT_OPTIMAL, solve_qp
from mobile_arm.safety.safe_sets import PartitionedSafeSet, Polytope


@dataclass(frozen=True)
class GraspConfig:
    """Grasp motion: approach, pre-grasp, IK tolerances, the gripper and the workspace grid."""

    approach: tuple[float, float, float] = (0.0, 0.0, -1.0)  # tool axis at the grasp (world)
    pregrasp_height: float = 0.06  # pre-grasp: this far back along the approach (m)
    ik_tolerance: float = 1e-4  # tool position error at which IK stops (m)
    ik_accept: float = 1e-3  # largest position error an IK answer may have (m)
    approach_tolerance: float = 0.01  # largest tool-axis error an IK answer may have (rad)
    ik_seeds: int = 8  # starts tried, the current configuration first
    ik_iterations: int = 60  # LM iterations per seed
    gain: float = 2.0  # joint-space gain of the grasp motion (1/s)
    grasp_tolerance: float = 0.005  # tool within this of the target: grasped (m)
    release_margin: float = 0.02  # target box dropped from the obstacles this close to it (m)
    gripper_close_s: float = 0.5  # time to close the gripper (s)
    max_time_s: float = 30.0  # the grasp motion gives up after this (s)
    workspace_resolution: float = 0.01  # voxel size of the workspace W (m)

    def __post_init__(self) -> None:
        a = self.approach
        require("grasp", "approach", a, math.isfinite(sum(a)) and np.linalg.norm(a) > 1e-6,
                "a non-zero direction")
        for key in ("pregrasp_height", "ik_tolerance", "ik_accept", "approach_tolerance", "gain",
                    "grasp_tolerance", "release_margin", "gripper_close_s", "max_time_s"):
            v = getattr(self, key)
            require("grasp", key, v, v > 0, "a positive number")
        require("grasp", "ik_accept", self.ik_accept, self.ik_accept >= self.ik_tolerance,
                f"≥ ik_tolerance ({self.ik_tolerance})")
        for key in ("ik_seeds", "ik_iterations"):
            v = getattr(self, key)
            require("grasp", key, v, 1 <= v <= 1000, "an integer 1 … 1000")
        h = self.workspace_resolution
        require("grasp", "workspace_resolution", h, 1e-3 <= h <= 0.1, "0.001 … 0.1 m")

    @classmethod
    def load(cls, path: str | Path | None = None) -> GraspConfig:
        return load_section("grasp", cls, path)


@dataclass(frozen=True)
class IKResult:
    """`q` (nq,) within the limits; `ok` when the tool is within `ik_accept` of the target and
    (with an approach) its axis within `approach_tolerance`; `residual_m` the tool's distance
    to the target, `approach_error_rad` its axis error (0 without an approach)."""

    q: np.ndarray
    ok: bool
    residual_m: float
    approach_error_rad: float
    reason: str
    iterations: int = 0


class GraspIK:
    """IK for one robot model; reuses its Pinocchio data between calls."""

    def __init__(self, robot: MobileArm, config: GraspConfig | None = None) -> None:
        self.robot, self.config = robot, config or GraspConfig()
        self.model = robot.model
        self.data = self.model.createData()
        self.tool = self.model.getFrameId("tool")
        try:
            idx = [robot.index(j) for j in ARM_JOINTS]
        except KeyError:
            raise ValueError(f"grasp IK needs the six arm joints; the model has "
                             f"{list(robot.joint_names)}") from None
        contiguous = idx == list(range(idx[0], idx[0] + len(idx)))
        self.arm = slice(idx[0], idx[-1] + 1) if contiguous else np.array(idx)
        self._eye = np.eye(len(idx))
        self.lower, self.upper = robot.lower[self.arm], robot.upper[self.arm]
        q0 = robot.neutral()
        R = robot.frame_pose("tool", q0)[:3, :3]
        flange = robot.frame_pose("J6", q0)[:3, 3] - robot.frame_pose("J5", q0)[:3, 3]
        self.axis_sign = -1.0 if R[:, 2] @ flange < 0 else 1.0  # tool axis = sign · z_tool
        self._rng_seed = 0

    def tool_axis(self, q: np.ndarray) -> np.ndarray:
        """(3,) the tool's pointing direction in the world at q."""
        return self.axis_sign * self.robot.frame_pose("tool", q)[:3, 2]

    def solve(
        self, target: np.ndarray, q_current: np.ndarray,
        approach: np.ndarray | tuple[float, float, float] | None = (0.0, 0.0, -1.0),
        seeds: int | None = None, iterations: int | None = None,
    ) -> IKResult:
        """Arm joints putting the tool at `target` (3,) (world), base fixed at q_current's.

        `seeds`: how many starts to try (default `ik_seeds`); 1 only continues from q_current.
        `iterations`: LM iterations per seed (default `ik_iterations`).
        """
        q_current = self.robot.check_configuration(q_current)
        p = np.asarray(target, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"IK target must be a finite (3,) point, got {p.tolist()}")
        a = None
        if approach is not None:
            a = np.asarray(approach, dtype=float).reshape(-1)
            if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-9:
                raise ValueError(f"approach must be a non-zero (3,) direction, got {a.tolist()}")
            a = a / np.linalg.norm(a)
        cfg = self.config
        best: IKResult | None = None
        found: list[IKResult] = []
        starts = self._seeds(q_current, seeds or cfg.ik_seeds)
        first = starts[0]
        for seed in starts:
            res = self._descend(seed, p, a, iterations or cfg.ik_iterations)
            if res.ok:
                found.append(res)
                if len(found) >= 2 or seed is first:
                    break
            elif best is None or _worse(best, res):
                best = res
        if found:
            dq = [np.abs(r.q[self.arm] - q_current[self.arm]).sum() for r in found]
            return found[int(np.argmin(dq))]
        assert best is not None
        why = f"no configuration within the joint limits puts the tool at {p.round(4).tolist()}"
        if a is not None:
            why += f" with the approach {a.round(3).tolist()}"
        return IKResult(
            best.q, False, best.residual_m, best.approach_error_rad,
            f"{why}: best of {len(starts)} seeds misses by {best.residual_m * 1000:.1f} mm"
            + (f" and {math.degrees(best.approach_error_rad):.1f}°" if a is not None else ""),
            best.iterations,
        )

    def _seeds(self, q_current: np.ndarray, n: int) -> list[np.ndarray]:
        """The current configuration, then random in-limit arm joints (fixed seed).

        A solution from the current configuration is taken at once (it is the one the arm
        reaches by continuing its motion); otherwise the closer of the first two is.
        """
        rng = np.random.default_rng(self._rng_seed)
        seeds = [q_current.copy()]
        for _ in range(n - 1):
            q = q_current.copy()
            q[self.arm] = rng.uniform(self.lower, self.upper)
            seeds.append(q)
        return seeds

    def _descend(
        self, q: np.ndarray, target: np.ndarray, a: np.ndarray | None, iterations: int
    ) -> IKResult:
        """Levenberg-Marquardt from q on the tool position (and axis), clipped to the limits."""
        cfg, model, data, fid, arm = self.config, self.model, self.data, self.tool, self.arm
        w = 0.05  # m per rad: weight of the axis error against the position error
        it = 0
        while it < iterations:
            it += 1
            J6 = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
            M = data.oMf[fid]
            e = target - M.translation
            Jp = J6[:3, arm]
            if a is None:
                err_a, J, r = 0.0, Jp, e
            else:
                axis = self.axis_sign * M.rotation[:, 2]
                ea = a - axis
                err_a = _angle(axis, a)
                Ja = -_skew(axis) @ J6[3:, arm]  # d axis / dq = ω × axis
                J = np.vstack([Jp, w * Ja])
                r = np.concatenate([e, w * ea])
            converged = err_a <= 0.1 * cfg.approach_tolerance
            if converged and math.sqrt(float(e @ e)) <= cfg.ik_tolerance:
                break
            lam = 1e-4 + float(r @ r)
            dq = np.linalg.solve(J.T @ J + lam * self._eye, J.T @ r)
            step = np.abs(dq).max()
            if step > 0.5:
                dq *= 0.5 / step
            q[arm] = np.clip(q[arm] + dq, self.lower, self.upper)
        pin.framesForwardKinematics(model, data, q)
        M = data.oMf[fid]
        res = float(np.linalg.norm(target - M.translation))
        err_a = 0.0 if a is None else _angle(self.axis_sign * M.rotation[:, 2], a)
        ok = res <= cfg.ik_accept and (a is None or err_a <= cfg.approach_tolerance)
        return IKResult(q, ok, res, err_a, "" if ok else "did not converge", it)


def pregrasp_point(
    robot: MobileArm, target: np.ndarray, approach: np.ndarray, target_box: Box | None,
    config: GraspConfig,
) -> np.ndarray:
    """(3,) the tool point of the pre-grasp: backed off from `target` against the approach far
    enough that every protected body ahead of the tool (gripper corners, J6's ball) clears the
    target's box by `release_margin`, and by at least `pregrasp_height`."""
    a = np.asarray(approach, dtype=float) / np.linalg.norm(approach)
    lead = _tool_lead(robot)
    depth = 0.0 if target_box is None else float(np.abs(target_box.rotation.T @ a) @
                                                 target_box.half_sizes)
    back = max(config.pregrasp_height, lead + depth + config.release_margin)
    return np.asarray(target, dtype=float) - back * a


def _tool_lead(robot: MobileArm) -> float:
    """How far (m) protected bodies reach ahead of the tool point along the tool axis: the
    largest (p_k − tool)·axis + r_k over the edge points on the tool's link."""
    ik = GraspIK(robot)
    q = robot.neutral()
    tool = robot.frame_pose("tool", q)[:3, 3]
    axis = ik.tool_axis(q)
    model = robot.model
    link = model.frames[model.getFrameId("tool")].parentJoint
    P = robot.edge_points(q)
    lead = 0.0
    for k, name in enumerate(robot.edge_names):
        if model.frames[model.getFrameId(name)].parentJoint == link:
            lead = max(lead, float((P[k] - tool) @ axis + robot.edge_radii[k]))
    return lead


def _worse(a: IKResult, b: IKResult) -> bool:
    """Whether b is a better failed answer than a (smaller position, then axis, error)."""
    return b.residual_m + 0.05 * b.approach_error_rad < a.residual_m + 0.05 * a.approach_error_rad


def _angle(u: np.ndarray, v: np.ndarray) -> float:
    """Angle (rad) between unit vectors u and v: 2 asin(|u − v| / 2)."""
    d = u - v
    return 2.0 * math.asin(min(1.0, 0.5 * math.sqrt(float(d @ d))))


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def solve_ik(
    robot: MobileArm, target: np.ndarray, q_current: np.ndarray,
    approach: np.ndarray | tuple[float, float, float] | None = (0.0, 0.0, -1.0),
    config: GraspConfig | None = None,
) -> IKResult:
    """Arm joints with the tool at `target` (3,) and its axis along `approach` (None: any)."""
    return GraspIK(robot, config).solve(target, q_current, approach)


#: Outcomes of `run_grasp`.
OUTCOMES = ("grasped", "unreachable", "no_safe_set", "stalled", "collision", "timeout", "missed")
#: The grasp motion's timing stages in run summaries and recordings: ``grasp_filter``,
#: ``grasp_check`` (the navigation's are ``filter``, ``check``).
TIMING_PREFIX = "grasp_"
STALL_S = 1.0  # no progress toward the phase's posture for this long: stalled (s)
#: A phase that stalls this close (m or rad, largest joint) to its posture has arrived: the dock
#: and pre-grasp need not be exact, and the final approach is judged by the tool's error.
NEAR = {"dock": 0.01, "pregrasp": 0.01, "approach": 0.05, "correction": 0.05}
MAX_SHIFT = 0.05  # m: a measured target farther than this from the expected one is not used
WAYPOINT_STEP = 0.01  # m: spacing of the final approach's waypoints along its line
WAYPOINT_TOL = 0.02  # rad: a waypoint before the last is passed this close
POSTURE_TOL = 1e-3  # rad: a phase ends when every arm joint is this close to its posture
FACE_MARGIN = 0.01  # m: a box face this close to a seed is replaced by a farther plane
_BALL = np.vstack([np.eye(3), -np.eye(3), np.array(np.meshgrid(*[[-1, 1]] * 3)).reshape(3, -1).T
                   / math.sqrt(3.0)])  # (14, 3) directions sampling a ball's surface


@dataclass
class GraspResult:
    """How a grasp ended: `outcome` (one of OUTCOMES) with `reason`; `q_final` (nq,),
    `tool_error_m` the final tool-to-target distance, `trajectory` (T, nq) from the start,
    `ticks`, `min_clearance_m` (coal, every body to every obstacle but the target), `phases`
    [(name, ticks)], `gripper_closed`. `tool_error_m` is measured to the `target` given, also
    when the grasp aimed at a measured one."""

    outcome: str
    reason: str
    q_final: np.ndarray
    tool_error_m: float
    trajectory: np.ndarray
    ticks: int = 0
    min_clearance_m: float = math.inf
    collisions: int = 0
    phases: list[tuple[str, int]] = field(default_factory=list)
    gripper_closed: bool = False
    target_source: str = "ground_truth"  # or "perception": what the grasp aimed at
    target_used: np.ndarray | None = None  # (3,) that point
    look_reason: str = ""  # why the camera's measurement was not used, if it was not
    timing_ms: dict[str, list[float]] = field(default_factory=dict, repr=False)

    @property
    def ok(self) -> bool:
        return self.outcome == "grasped"


def _grown(A: np.ndarray, b: np.ndarray, obstacles: Sequence[Box]) -> Polytope:
    """{A p ≤ b} with each face that has obstacles beyond it moved out until it touches the
    nearest of them (each stays beyond it), so points near a face (the gripper above the block
    the target stands on) get all the room there is."""
    reach = np.full(len(b), np.inf)
    for box in obstacles:
        excess = (box.corners() @ A.T).min(axis=0) - b  # how far the box lies beyond each face
        beyond = excess >= 0
        reach[beyond] = np.minimum(reach[beyond], excess[beyond])
    return Polytope(A, b + np.where(np.isfinite(reach), reach, 0.0))


def _box_faces(seeds: np.ndarray, obstacles: Sequence[Box], lower: np.ndarray,
               upper: np.ndarray) -> Polytope | None:
    """The bounds cut by, for each obstacle, the plane of its face that the seeds (m, 3) lie
    farthest beyond, or (when that face passes within FACE_MARGIN of a seed) the plane that
    separates the seeds from the box by the most, if that is farther; None when no plane
    separates the seeds from some obstacle.

    Near the block a target stands on this keeps the block's top face as the boundary, where
    IRIS's plane through one of its corners may pass a millimetre from the gripper; a face
    that only just clears a seed (the base's top 2 mm below a cube's bottom face) would hold
    that edge point within the filter's margin of a plane no joint moves it away from."""
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    if np.any(seeds <= lo) or np.any(seeds >= hi):
        return None
    rows, offsets = [np.eye(3), -np.eye(3)], [hi, -lo]
    for box in obstacles:
        n = np.hstack([box.rotation, -box.rotation]).T  # (6, 3) outward face normals
        o = n @ box.center + np.tile(box.half_sizes, 2)
        margin = (seeds @ n.T - o).min(axis=0)  # (6,) how far every seed is beyond each face
        i = int(np.argmax(margin))
        a, b, gap = -n[i], -o[i], margin[i]
        if gap < FACE_MARGIN:
            plane = _separating_plane(seeds, box)
            if plane is not None and plane[2] > gap:
                a, b, gap = plane
        if gap <= 0:
            return None
        rows.append(a[None])
        offsets.append(np.array([b]))
    return Polytope(np.vstack(rows), np.concatenate(offsets))


def _separating_plane(seeds: np.ndarray, box: Box) -> tuple[np.ndarray, float, float] | None:
    """(a (3,), b, gap): the plane a·p = b touching `box` with every seed (m, 3) in a·p ≤ b,
    gap (m) from the nearest seed, the largest there is (a hard-margin SVM between the seeds
    and the box's corners, by daqp); None when they cannot be separated."""
    S, V = seeds - box.center, box.corners() - box.center
    C = np.vstack([np.c_[-S, np.ones(len(S))], np.c_[V, -np.ones(len(V))]])
    upper = np.full(len(C), -1.0)
    x, flag = solve_qp(np.diag([1.0, 1.0, 1.0, 1e-6]), np.zeros(4), C, upper,
                       np.full(len(C), -NO_BOUND))
    w = x[:3]
    if flag not in (OPTIMAL, SOFT_OPTIMAL) or not np.all(np.isfinite(x)) or w @ w < 1e-18:
        return None
    a = -w / np.linalg.norm(w)  # w·s ≥ c + 1 on the seeds: they lie on the side a·p smaller
    b = float((V @ a).min())
    gap = b - float((S @ a).max())
    return (a, b + float(a @ box.center), gap) if gap > 0 else None


def grasp_safe_set(
    robot: MobileArm, postures: Sequence[np.ndarray], obstacles: Sequence[Box],
    lower: np.ndarray, upper: np.ndarray, base_postures: int = 1,
) -> PartitionedSafeSet:
    """Safe sets for the base (its edge points at the first `base_postures` postures) and for
    the arm (its edge points, and the balls of those with a radius sampled by 14 points each,
    at every posture): the bounds and one face plane of each obstacle (`_box_faces`), or an
    IRIS region when a face plane cannot separate the seeds; NoRegionError when there is none."""
    model = robot.model
    base_joint = model.getJointId("base_yaw") if model.existJointName("base_yaw") else 0
    on_base = np.array([model.frames[model.getFrameId(n)].parentJoint <= base_joint
                        for n in robot.edge_names])
    r = robot.edge_radii
    sets = []
    groups = [m for m in (on_base, ~on_base) if m.any()]
    for members in groups:
        seeds = []
        for q in postures[:base_postures] if members is on_base else postures:
            P = robot.edge_points(q)[members]
            rk = r[members]
            seeds += [P, (P[rk > 0, None, :] + rk[rk > 0, None, None] * _BALL).reshape(-1, 3)]
        S = np.vstack(seeds)
        faces = _box_faces(S, obstacles, lower, upper)
        if faces is None:
            region = iris(list(obstacles), S, lower, upper, 0.0)
            faces = _grown(region.A, region.b, obstacles)
        sets.append(faces)
    return PartitionedSafeSet(sets, (~on_base).astype(int) if len(groups) == 2 else
                              np.zeros(len(on_base), dtype=int))


def run_grasp(
    robot: MobileArm, safety_filter: SafetyFilter, q: np.ndarray, target: np.ndarray,
    obstacles: Sequence[Box], target_box: Box | None, *, recorder: Any = None,
    config: GraspConfig | None = None, lower: np.ndarray | None = None,
    upper: np.ndarray | None = None, start_tick: int = 0,
    look: Callable[[np.ndarray], np.ndarray | None] | None = None,
    dock: np.ndarray | None = None,
    progress: Callable[[int, np.ndarray, str], None] | None = None,
) -> GraspResult:
    """Grasp `target` (3,) from configuration q (nq,): pre-grasp, final approach, gripper.

    `obstacles` are every box but the target's (a box equal to `target_box` is dropped);
    `lower`, `upper` (3,) the free-space bounds (default: 2 m around the robot, the floor at
    z = −0.01); `start_tick` continues the recording's timeline. With `look` (the camera:
    q ↦ measured target (3,) or None), the arm first turns the camera onto the target (J1, J3,
    through the filter) and grasps the measured target (`target_source` "perception"). With
    `dock` (x, y, yaw), the base first drives straight there (arm held), through the filter.
    `progress(tick, q, phase)` is called every tick (the phase's name: dock, look, ...).
    """
    cfg = config or GraspConfig()
    q = robot.check_configuration(q).copy()
    t = np.asarray(target, dtype=float).reshape(-1)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise ValueError(f"target must be a finite (3,) point, got {t.tolist()}")
    others = [b for b in obstacles if target_box is None or not same_box(b, target_box)]
    lo = np.r_[q[:2] - 2.0, -0.01] if lower is None else np.asarray(lower, float)
    hi = np.r_[q[:2] + 2.0, 2.0] if upper is None else np.asarray(upper, float)
    run = _GraspRun(robot, safety_filter, q, t, others, recorder, cfg, start_tick, progress)
    with_target = [*others, target_box] if target_box is not None else others
    if dock is not None:
        goal = run.q.copy()
        goal[run.base] = np.asarray(dock, dtype=float).reshape(3)
        try:
            S = grasp_safe_set(robot, [run.q, goal], with_target, lo, hi, base_postures=2)
        except NoRegionError as e:
            return run.end("no_safe_set", f"dock: no convex safe set holds the robot: {e}")
        ended = run.phase("dock", goal, S, move_base=True)
        if ended is not None:
            return ended
    if look is not None:
        ended = run.look(look, with_target, lo, hi)
        if ended is not None:
            return ended
        t = run.aim
    ik = GraspIK(robot, cfg)
    a = np.asarray(cfg.approach, dtype=float) / np.linalg.norm(cfg.approach)
    grasp = ik.solve(t, run.q, a)
    if not grasp.ok:
        return run.end("unreachable", f"grasp posture: {grasp.reason}")
    pre_point = pregrasp_point(robot, t, a, target_box, cfg)
    pre = ik.solve(pre_point, grasp.q, a)
    if not pre.ok:
        return run.end("unreachable", f"pre-grasp posture: {pre.reason}")
    try:
        S = grasp_safe_set(robot, [run.q, pre.q], with_target, lo, hi)
    except NoRegionError as e:
        return run.end("no_safe_set", f"pregrasp: no convex safe set holds the robot: {e}")
    ended = run.phase("pregrasp", pre.q, S)
    if ended is not None:
        return ended
    # The final approach follows the straight line from the pre-grasp point to the target
    # (IK waypoints, each from the last); the safe set holds the robot at every waypoint.
    path = _straight_line(ik, pre_point, t, pre.q, grasp.q, a)
    try:
        S = grasp_safe_set(robot, [run.q, *path], others, lo, hi)
    except NoRegionError as e:
        return run.end("no_safe_set", f"approach: no convex safe set holds the robot: {e}")
    for i, goal in enumerate(path):
        ended = run.phase("approach", goal, S, tol=POSTURE_TOL if i == len(path) - 1 else
                          WAYPOINT_TOL)
        if ended is not None:
            return ended
    if run.tool_error(t) > cfg.ik_accept:  # the filter moved the base: re-aim from where it is
        again = ik.solve(t, run.q, a, seeds=1)
        if again.ok:
            ended = run.phase("correction", again.q, S)
            if ended is not None:
                return ended
    run.close_gripper()
    err = run.tool_error(t)
    if err > cfg.grasp_tolerance:
        return run.end("missed", f"the tool stopped {err * 1000:.1f} mm from the target "
                       f"(tolerance {cfg.grasp_tolerance * 1000:.1f} mm)")
    return run.end("grasped", f"tool {err * 1000:.2f} mm from the target point it aimed at, "
                   "gripper closed")


def _straight_line(ik: GraspIK, start: np.ndarray, end: np.ndarray, q_start: np.ndarray,
                   q_end: np.ndarray, approach: np.ndarray) -> list[np.ndarray]:
    """Postures with the tool every ≤ WAYPOINT_STEP m along the segment start → end (the
    last is q_end); a waypoint IK cannot reach is skipped."""
    n = max(1, math.ceil(float(np.linalg.norm(end - start)) / WAYPOINT_STEP))
    path, q = [], q_start
    for s in np.linspace(0.0, 1.0, n + 1)[1:-1]:
        res = ik.solve(start + s * (end - start), q, approach, seeds=1)
        if res.ok:
            path.append(res.q)
            q = res.q
    return [*path, q_end]


class _GraspRun:
    """The state of one grasp motion: q, trajectory, clearance, recording."""

    def __init__(self, robot, safety_filter, q, target, obstacles, recorder, cfg, start_tick,
                 progress=None):
        self.robot, self.filter, self.q, self.target = robot, safety_filter, q, target
        self.obstacles, self.cfg = obstacles, cfg
        self.recorder = recorder if recorder is not None and recorder.enabled else None
        self.dt = safety_filter.dt
        self.tick0, self.tick = start_tick, start_tick
        self.progress, self.name = progress, ""  # `run_grasp`'s; the phase running
        self.trajectory = [q.copy()]
        self.clearance = math.inf
        self.collisions = 0
        self.phases: list[tuple[str, int]] = []
        self.closed = False
        self.aim, self.source, self.look_reason = target, "ground_truth", ""
        self.timing: dict[str, list[float]] = {"filter": [], "check": []}
        self.base = [robot.index(n) for n in ("base_x", "base_y", "base_yaw")
                     if n in robot.joint_names]

    def tool_error(self, point: np.ndarray | None = None) -> float:
        p = self.target if point is None else point
        return float(np.linalg.norm(self.robot.frame_pose("tool", self.q)[:3, 3] - p))

    def look(self, camera: Callable[[np.ndarray], np.ndarray | None], boxes: list[Box],
             lo: np.ndarray, hi: np.ndarray) -> GraspResult | None:
        """Turn the camera onto the target through the filter and measure it; falls back to
        the given target (with the reason) when it cannot look or sees nothing."""
        q_look = aim_camera(self.robot, self.q, self.target)
        if q_look is None:
            self.look_reason = "the camera cannot be turned onto the target (J1, J3)"
            return None
        try:
            S = grasp_safe_set(self.robot, [self.q, q_look], boxes, lo, hi)
        except NoRegionError as e:
            self.look_reason = f"no safe set holds the look posture: {e}"
            return None
        ended = self.phase("look", q_look, S)
        if ended is not None and ended.outcome == "collision":
            return ended
        if ended is not None:  # stalled on the way: look from where the arm is
            self.look_reason = f"the look posture was not reached ({ended.reason})"
        seen = camera(self.q)
        if seen is None or not np.all(np.isfinite(seen)):
            self.look_reason = "the camera did not see the target"
        elif np.linalg.norm(np.asarray(seen, float).reshape(3) - self.target) > MAX_SHIFT:
            self.look_reason = (f"the camera saw the target {np.round(seen, 3).tolist()}, more "
                                f"than {MAX_SHIFT} m from where it was expected: not used")
        else:
            self.aim, self.source = np.asarray(seen, dtype=float).reshape(3), "perception"
        return None

    def phase(self, name: str, goal: np.ndarray, S: PartitionedSafeSet,
              move_base: bool = False, tol: float = POSTURE_TOL) -> GraspResult | None:
        """Drive the arm (and with `move_base` the base) to `goal` inside S; None when it got
        there (or stalled within `NEAR[name]` of it: the filter holds it off a face by its
        margin), else the ending result."""
        cfg, robot = self.cfg, self.robot
        self.name = name
        if self.recorder is not None:
            self.recorder.log_safe_set(S.sets[-1])
            self.recorder.log_text(f"grasp: {name} phase")
        v_max = robot.velocity_limit
        best, best_tick = math.inf, self.tick
        start = self.tick
        limit = self.tick + int(cfg.max_time_s / self.dt)
        while True:
            dq = goal - self.q
            if not move_base:  # the base's nominal is zero (the filter may still move it)
                dq[self.base] = 0.0
            dist = float(np.abs(dq).max())
            if dist <= tol:
                self._done(name, start)
                return None
            if dist < best - 1e-6:
                best, best_tick = dist, self.tick
            elif (self.tick - best_tick) * self.dt > STALL_S:
                if dist <= NEAR.get(name, tol):
                    self._done(name, start)
                    return None
                return self.end("stalled", f"{name}: no progress for {STALL_S:g} s, "
                                f"{dist:.4f} rad from the posture ({self.last_status})")
            if self.tick >= limit:
                return self.end("timeout", f"{name}: not done after {cfg.max_time_s:g} s")
            u_p = np.clip(cfg.gain * dq, -v_max, v_max)
            ended = self.step(u_p, S)
            if ended is not None:
                return ended

    def _done(self, name: str, start: int) -> None:
        """Count a phase's ticks (waypoints of one phase add up)."""
        if self.phases and self.phases[-1][0] == name:
            self.phases[-1] = (name, self.phases[-1][1] + self.tick - start)
        else:
            self.phases.append((name, self.tick - start))

    def step(self, u_p: np.ndarray, S: PartitionedSafeSet) -> GraspResult | None:
        """One filtered tick; the result when it collided."""
        t0 = time.perf_counter()
        res = self.filter.filter(self.q, u_p, S)
        t1 = time.perf_counter()
        self.last_status = res.status.value + (f": {res.conflict}" if res.conflict else "")
        self.q = self.q + res.u * self.dt
        self.tick += 1
        self.trajectory.append(self.q.copy())
        c = self._clearance()
        self.timing["filter"].append(1e3 * (t1 - t0))
        self.timing["check"].append(1e3 * (time.perf_counter() - t1))
        if self.recorder is not None:
            self.recorder.set_time(self.tick, self.tick * self.dt)
            self.recorder.log_robot(self.robot, self.q, res.margins)
            self.recorder.log_filter(self.robot, u_p, res, self.timing["filter"][-1],
                                     stage=f"{TIMING_PREFIX}filter")
            self.recorder.log_timing({f"{TIMING_PREFIX}check": self.timing["check"][-1]})
        self._progress()
        if c < 0:
            self.collisions += 1
            return self.end("collision", f"clearance {c:.4f} m at tick {self.tick} (coal)")
        return None

    last_status = "nominal"

    def _progress(self) -> None:
        if self.progress is not None:
            self.progress(self.tick, self.q, self.name)

    def _clearance(self) -> float:
        c = self.robot.clearance(self.q, self.obstacles)
        self.clearance = min(self.clearance, c)
        return c

    def close_gripper(self) -> None:
        """Hold still while the gripper closes."""
        self.name = "close_gripper"
        for _ in range(max(1, round(self.cfg.gripper_close_s / self.dt))):
            self.tick += 1
            self.trajectory.append(self.q.copy())
            self._progress()
            if self.recorder is not None:
                self.recorder.set_time(self.tick, self.tick * self.dt)
                self.recorder.log_robot(self.robot, self.q)
        self.closed = True
        self.phases.append(("close_gripper", round(self.cfg.gripper_close_s / self.dt)))
        if self.recorder is not None:
            self.recorder.log_text("grasp: gripper closed")

    def end(self, outcome: str, reason: str) -> GraspResult:
        if self.recorder is not None:
            self.recorder.log_text(f"grasp {outcome}: {reason}",
                                   level="INFO" if outcome == "grasped" else "WARN")
        return GraspResult(
            outcome, reason, self.q.copy(), self.tool_error(), np.array(self.trajectory),
            self.tick - self.tick0, self.clearance, self.collisions, self.phases, self.closed,
            self.source, self.aim, self.look_reason, self.timing,
        )


__all__ = [
    "OUTCOMES", "GraspConfig", "GraspIK", "GraspResult", "IKResult",
    "grasp_safe_set",
    "pregrasp_point", "run_grasp", "solve_ik",
]
