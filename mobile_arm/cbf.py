"""The safety filter (the paper's QP2): bend the nominal command as little as possible so every
edge point stays in the safe set.

    u* = argmin ‖u − u_p‖²
         s.t.  ∇h_kj · J_k u ≥ −γ (h_kj − δ)   every edge point k, every face j that can bind,
               lo_i ≤ u_i ≤ hi_i                velocity limits ∩ joint-limit barriers,
               |W M(yaw) u| ≤ w_max              Mecanum rim-speed limit (four rows).

h_kj is face j of the safe set eroded by edge point k's radius, δ a margin that absorbs the FK
nonlinearity over one tick. With q ← q + u dt the linear rows need γ dt ≤ 1. The solution is
checked with exact FK at q + u* dt; any doubt (an edge point already outside, an empty
feasible set, a solver failure, a failed check) gives the braking command u = 0 (the robot is
velocity-controlled, so stopping never leaves the set) and a status naming the constraint.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from mobile_arm.config import Config
from mobile_arm.mecanum import MecanumKinematics
from mobile_arm.qp import INFEASIBLE, NO_BOUND, OPTIMAL, least_violation, project
from mobile_arm.robot import MobileArm
from mobile_arm.safe_sets import SafeSet

ROW_TOL = 1e-12  # a barrier row with a smaller gradient cannot be moved by u


class Status(enum.Enum):
    """Outcome of one filter step; the BRAKE_* ones return u = 0."""

    NOMINAL = "nominal"  # u_p satisfies every constraint: returned unchanged
    FILTERED = "filtered"  # u_p was modified by the QP
    BRAKE_OUTSIDE = "brake: edge point or joint already outside its set"
    BRAKE_INFEASIBLE = "brake: no command satisfies every constraint"
    BRAKE_SOLVER = "brake: the QP solver did not converge"
    BRAKE_POSTCHECK = "brake: the command fails the exact next-step check"

    @property
    def braking(self) -> bool:
        return self.name.startswith("BRAKE")


@dataclass
class FilterResult:
    """One filter step. `margins` (k,) are the edge points' barrier values at q (metres for a
    polytope: distance of the point's ball to the nearest face), `next_margins` at q + u dt."""

    u: np.ndarray
    status: Status
    margins: np.ndarray
    next_margins: np.ndarray
    active: list[tuple[str, int]] = field(default_factory=list)  # (edge point, face) at bound
    conflict: str | None = None  # what made it brake, naming the constraint
    n_rows: int = 0  # barrier rows kept after pruning

    @property
    def braking(self) -> bool:
        return self.status.braking


class SafetyFilter:
    """QP2 for one robot model, solved exactly by daqp, warm-started from the last command."""

    def __init__(self, robot: MobileArm, dt: float | None = None, config: Config | None = None):
        cfg = (config or robot.config).filter
        self.robot = robot
        self.dt = float(cfg.dt if dt is None else dt)
        self.gamma, self.joint_gamma, self.margin = cfg.gamma, cfg.joint_gamma, cfg.margin
        if not (self.dt > 0 and np.isfinite(self.dt)):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        for name, g in (("gamma", self.gamma), ("joint_gamma", self.joint_gamma)):
            if not (g > 0 and g * self.dt <= 1.0 + 1e-12):
                raise ValueError(
                    f"filter.{name} = {g} with dt = {self.dt}: need 0 < {name}·dt ≤ 1 for the "
                    f"discrete-time barrier to hold"
                )
        self.mecanum = MecanumKinematics.from_config((config or robot.config).mecanum)
        self.v_max = robot.velocity_limit
        self.q_lo, self.q_hi = robot.lower, robot.upper
        self._qps: dict[int, object] = {}
        self._g_lo, self._g_hi = self.joint_gamma * self.q_lo, self.joint_gamma * self.q_hi
        self._H = np.eye(robot.nv)
        self._wheel_up = np.full(4, self.mecanum.max_wheel_speed)
        self._last_u: np.ndarray | None = None  # warm start of the active set
        self._wheels = self._wheel_terms()

    def _wheel_terms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Rim-speed rows W M(yaw) = W_cos cos(yaw) + W_sin sin(yaw) + W_const, each (4, nv)."""
        terms = self.robot.base_velocity_terms()
        return None if terms is None else tuple(self.mecanum.matrix @ M for M in terms)

    # -- public ------------------------------------------------------------------------------
    def filter(self, q: np.ndarray, u_nominal: np.ndarray, safe_set: SafeSet) -> FilterResult:
        """Safe command for configuration q (nq,) and nominal command u_nominal (nv,)."""
        robot = self.robot
        q = robot.check_configuration(q)
        u_p = np.asarray(u_nominal, dtype=float)
        if u_p.shape != (robot.nv,) or not np.all(np.isfinite(u_p)):
            raise ValueError(f"u_nominal must be finite with shape ({robot.nv},), got {u_p!r}")
        radii = robot.edge_radii
        P, J = robot.kinematics(q)
        h, C = safe_set.barrier_rows(P, J, radii)
        margins = h.min(axis=1)
        if margins.min() < 0:
            return self._brake(Status.BRAKE_OUTSIDE, margins, self._worst_face(h, "is outside"))
        lb, ub, limit_conflict = self._bounds(q)
        if limit_conflict:
            return self._brake(Status.BRAKE_OUTSIDE, margins, limit_conflict)

        # Barrier rows C u ≤ d; a row the velocity bounds cannot make bind is implied: drop it.
        d = self.gamma * (h - self.margin)
        reach = np.abs(C) @ np.maximum(-lb, ub)
        keep = reach > d
        rows = np.column_stack(keep.nonzero())  # (n, 2): edge point, face
        n = len(rows)
        C, d = C[keep], d[keep]
        stuck = reach[keep] <= ROW_TOL  # d < 0 here, and nothing moves the point inward
        if stuck.any():
            msg = (
                self._row_name(rows[stuck.argmax()]) + " is within the margin and no joint moves it"
            )
            return self._brake(Status.BRAKE_INFEASIBLE, margins, msg)
        if self._wheels is not None:  # two-sided rows −w_max ≤ W M(yaw) u ≤ w_max
            C = np.concatenate((C, self._wheel_rows(q)))
            d = np.concatenate((d, self._wheel_up))
        scale = 1.0 / np.sqrt(np.einsum("ij,ij->i", C, C))
        C *= scale[:, None]
        d *= scale
        lo = -d
        lo[:n] = -NO_BOUND

        Cu = C @ u_p
        if (u_p >= lb).all() and (u_p <= ub).all() and (Cu <= d).all() and (Cu >= lo).all():
            u, status = u_p.copy(), Status.NOMINAL
        else:
            u, flag = project(u_p, C, lo, d, lb, ub, self._last_u)
            if flag == INFEASIBLE:
                msg = self._conflict(rows, C, lo, d, lb, ub)
                return self._brake(Status.BRAKE_INFEASIBLE, margins, msg)
            if flag != OPTIMAL:
                msg = f"daqp exit flag {flag} on QP2 with {len(d)} rows"
                return self._brake(Status.BRAKE_SOLVER, margins, msg)
            status = Status.FILTERED
        self._last_u = u
        next_h = safe_set.barrier_values(robot.positions(q + u * self.dt), radii)
        next_margins = next_h.min(axis=1)
        if next_margins.min() < 0:
            msg = self._worst_face(next_h, f"would leave the set at q + u dt (u = {u})")
            return self._brake(Status.BRAKE_POSTCHECK, margins, msg, next_margins)
        at_bound = np.flatnonzero(C[: len(rows)] @ u >= d[: len(rows)] - 1e-7)
        active = [self._row_key(rows[i]) for i in at_bound]
        return FilterResult(u, status, margins, next_margins, active, None, len(rows))

    # -- constraints ------------------------------------------------------------------------
    def _bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, str | None]:
        """Velocity bounds ∩ joint-limit barriers: −γ_j (q − lo) ≤ u ≤ γ_j (hi − q)."""
        gq = self.joint_gamma * q
        lb = np.maximum(-self.v_max, self._g_lo - gq)
        ub = np.minimum(self.v_max, self._g_hi - gq)
        if (lb > 0).any() or (ub < 0).any():  # q < lo or q > hi
            i = int(np.argmax((lb > 0) | (ub < 0)))
            name = self.robot.joint_names[i]
            return (
                lb,
                ub,
                (
                    f"joint {name} at {q[i]:.6g} is outside its limits [{self.q_lo[i]:.6g}, "
                    f"{self.q_hi[i]:.6g}]"
                ),
            )
        return lb, ub, None

    def _wheel_rows(self, q: np.ndarray) -> np.ndarray:
        """(4, nv) rim speeds as a function of u: W M(yaw), linear in (cos yaw, sin yaw)."""
        W_cos, W_sin, W_const = self._wheels
        yaw = self.robot.base_yaw(q)
        return W_cos * math.cos(yaw) + W_sin * math.sin(yaw) + W_const

    # -- reporting ---------------------------------------------------------------------------
    def _brake(self, status, margins, conflict, next_margins=None) -> FilterResult:
        nm = margins if next_margins is None else next_margins
        return FilterResult(np.zeros(self.robot.nv), status, margins, nm, [], conflict)

    def _row_key(self, row: np.ndarray) -> tuple[str, int]:
        return self.robot.edge_names[row[0]], int(row[1])

    def _row_name(self, row: np.ndarray) -> str:
        name, face = self._row_key(row)
        return f"edge point {name} / face {face}"

    def _worst_face(self, h: np.ndarray, what: str) -> str:
        k, j = np.unravel_index(np.argmin(h), h.shape)
        return f"{self._row_name(np.array([k, j]))} {what} (barrier {h[k, j]:.3g})"

    def _conflict(self, rows, C, lo, up, lb, ub) -> str:
        """Name the constraints that stay violated at the least-violating command."""
        violation, u = least_violation(C, lo, up, lb, ub)
        excess = np.maximum(C @ u - up, lo - C @ u)
        worst = np.flatnonzero(excess >= violation - 1e-7)
        names = [
            self._row_name(rows[i]) if i < len(rows) else "the Mecanum wheel-speed limit"
            for i in worst
        ]
        return (
            f"{' and '.join(dict.fromkeys(names)) or 'the velocity bounds'} cannot all hold "
            f"with the velocity and joint limits (least violation {violation:.3g} m/s)"
        )
