"""Grasp IK and the grasp motion: tool to the target, approach from above, through the filter.

`solve_ik` finds arm joints (base fixed) with the tool point at a target and, optionally, the
tool's pointing axis along an approach direction: Levenberg-Marquardt on Pinocchio's frame
Jacobian, clipped to the joint limits, from several seeds (the current configuration first);
the converged solution closest to the current configuration wins, and without one the answer is
a failure with the best residual, never a configuration that misses the target.

The tool axis is the direction the gripper points, from J5 through J6 (−z of the tool frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from mobile_arm.box import Box
from mobile_arm.config import load_section, require
from mobile_arm.robot import MobileArm

ARM = ("J1", "J2", "J3", "J4", "J5", "J6")


@dataclass(frozen=True)
class GraspConfig:
    """``[grasp]``: approach, pre-grasp, IK tolerances, the gripper and the workspace grid."""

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
        idx = [robot.index(j) for j in ARM]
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


__all__ = ["GraspConfig", "GraspIK", "IKResult", "solve_ik"]
