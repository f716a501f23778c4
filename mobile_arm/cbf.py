"""The safety filter (the paper's QP2): bend the nominal command as little as possible so every
edge point stays in the safe set.

    u* = argmin ‖u − u_p‖²
         s.t.  ∇h_kj · J_k u ≥ −γ (h_kj − δ)   every edge point k, every face j that can bind,
               lo_i ≤ u_i ≤ hi_i                velocity limits ∩ joint-limit barriers,
               |W M(yaw) u| ≤ w_max              Mecanum rim-speed limit (4 wheels, ± rows).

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
from mobile_arm.qp import INFEASIBLE, OPTIMAL, least_violation, project
from mobile_arm.robot import MobileArm
from mobile_arm.safe_sets import SafeSet

ROW_TOL = 1e-12  # a row whose reach (max |C u| within v_max) is below this: u cannot move it
JOINT_TOL = 1e-9  # rad or m: a joint this close past a limit is at the limit (rounding)
FEASIBLE_TOL = 1e-8  # constraint violation accepted in the solver's answer (m/s, rad/s)
MAX_NOMINAL = 1e3  # |u_p| beyond this many velocity limits is rejected as bad input
NO_JOINT_MOVES_IT = " is within the margin and no joint moves it"


class Status(enum.Enum):
    """Outcome of one filter step; the BRAKE_* ones return u = 0."""

    NOMINAL = "nominal"  # u_p satisfies every constraint: returned unchanged
    FILTERED = "filtered"  # u_p was modified by the QP
    BRAKE_OUTSIDE = "brake: edge point or joint already outside its set"
    BRAKE_INFEASIBLE = "brake: no command satisfies every constraint"
    BRAKE_SOLVER = "brake: the QP solver failed"
    BRAKE_POSTCHECK = "brake: the command fails the exact next-step check"

    @property
    def braking(self) -> bool:
        return self.name.startswith("BRAKE")


@dataclass(frozen=True)
class _Rows:
    """The barrier rows of one solve, kept to name the active ones on request."""

    edge_names: tuple[str, ...]
    n_faces: int
    flat: np.ndarray  # (n,) edge point · n_faces + face
    C: np.ndarray  # (≥ n, nv) rows, the barrier rows first
    d: np.ndarray  # (≥ n,)

    def at_bound(self, u: np.ndarray, tol: float = 1e-7) -> list[tuple[str, int]]:
        """Rows within `tol` (m/s along the face normal) of their bound at u."""
        n = len(self.flat)
        C, d = self.C[:n], self.d[:n]
        hit = C @ u >= d - tol * np.linalg.norm(C, axis=1)
        points, faces = divmod(self.flat[hit], self.n_faces)
        return [(self.edge_names[k], int(j)) for k, j in zip(points, faces, strict=True)]


@dataclass
class FilterResult:
    """One filter step: the command `u` (nv,), its `status`, and what it is based on.

    `margins` (k,) are the edge points' barrier values at q (metres for a polytope: the distance
    of the point's ball to the nearest face), `next_margins` the same at q + u dt (exact FK).
    """

    u: np.ndarray
    status: Status
    barriers: np.ndarray  # (k, m) barrier values at q
    # (k, m) barrier values at q + u dt for the solved command; for BRAKE_POSTCHECK those of the
    # rejected command (u is 0), for the other brakes the values at q.
    next_barriers: np.ndarray
    conflict: str | None = None  # what made it brake, naming the constraint
    n_rows: int = 0  # barrier rows kept after pruning
    rows: _Rows | None = field(default=None, repr=False)

    @property
    def braking(self) -> bool:
        return self.status.braking

    @property
    def margins(self) -> np.ndarray:
        return self.barriers.min(axis=1)

    @property
    def next_margins(self) -> np.ndarray:
        return self.next_barriers.min(axis=1)

    @property
    def active(self) -> list[tuple[str, int]]:
        """(edge point, face) of the barrier rows that hold with equality at u."""
        return [] if self.rows is None else self.rows.at_bound(self.u)


class SafetyFilter:
    """QP2 for one robot model, solved exactly by daqp, warm-started from the last command."""

    def __init__(self, robot: MobileArm, dt: float | None = None, config: Config | None = None):
        config = config or robot.config
        cfg = config.filter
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
        self.mecanum = MecanumKinematics.from_config(config.mecanum)
        self.v_max = robot.velocity_limit
        self.q_lo, self.q_hi = robot.lower, robot.upper
        self._joint_slack = self.joint_gamma * JOINT_TOL
        self._wheel_up = np.full(8, self.mecanum.max_wheel_speed)
        self._max_nominal = MAX_NOMINAL * self.v_max
        self._gamma_margin = self.gamma * self.margin
        self._last_u: np.ndarray | None = None  # warm start of the active set
        self._wheels = self._wheel_terms()

    def _wheel_terms(self) -> np.ndarray | None:
        """(8, nv, 3): rows ±W M(yaw) = terms @ (cos yaw, sin yaw, 1), from the base map."""
        terms = self.robot.base_velocity_terms()
        if terms is None:
            return None
        W = np.stack([self.mecanum.matrix @ M for M in terms], axis=-1)  # (4, nv, 3)
        return np.concatenate((W, -W))

    # -- public ------------------------------------------------------------------------------
    def filter(self, q: np.ndarray, u_nominal: np.ndarray, safe_set: SafeSet) -> FilterResult:
        """Safe command for configuration q (nq,) and nominal command u_nominal (nv,)."""
        robot = self.robot
        q, u_p = self._check_input(q, u_nominal)
        radii = robot.edge_radii
        P, J = robot.kinematics(q)
        h, C = safe_set.barrier_rows(P, J, radii)
        if not h.min() >= 0:  # NaN-safe
            return self._brake(Status.BRAKE_OUTSIDE, h, self._worst_face(h, "is outside"))
        lb, ub = self._bounds(q)
        if lb.max() > self._joint_slack or ub.min() < -self._joint_slack:  # q < lo or q > hi
            return self._brake(Status.BRAKE_OUTSIDE, h, self._joint_outside(q, lb, ub))

        # Barrier rows C u ≤ d. A row that even |u| = v_max cannot make bind is implied: drop it.
        m = h.shape[1]
        C = C.reshape(-1, robot.nv)
        d = h.ravel() * self.gamma - self._gamma_margin
        reach = np.abs(C) @ self.v_max
        kept = (reach > d).nonzero()[0]  # flat (edge point, face) indices of the rows
        n = len(kept)
        if d.min() < ROW_TOL:  # a kept row with d < 0 that nothing moves cannot hold
            stuck = reach[kept] <= ROW_TOL
            if stuck.any():
                row = self._row_name(kept[stuck.argmax()], m)
                return self._brake(Status.BRAKE_INFEASIBLE, h, row + NO_JOINT_MOVES_IT)
        if self._wheels is None:
            C, d = C[kept], d[kept]
        else:  # |W M(yaw) u| ≤ w_max as rows +W and −W
            C = np.concatenate((C[kept], self._wheel_rows(q)))
            d = np.concatenate((d[kept], self._wheel_up))

        Cu = C @ u_p
        if (u_p >= lb).all() and (u_p <= ub).all() and (Cu <= d).all():
            u, status = u_p.copy(), Status.NOMINAL
        else:
            u, flag = project(u_p, C, d, lb, ub, self._last_u)
            if flag == INFEASIBLE:
                status, msg = self._conflict(kept, m, C, d, lb, ub)
                return self._brake(status, h, msg)
            # daqp's answer, made to meet the velocity box exactly (a clip of rounding size),
            # must meet every row; with γ_j dt ≤ 1 the box keeps q + u dt within the joint limits.
            u = np.minimum(np.maximum(u, lb), ub)
            if flag != OPTIMAL or not (C @ u - d).max() <= FEASIBLE_TOL:
                msg = f"daqp exit flag {flag} on QP2 with {len(d)} rows"
                if flag == OPTIMAL:
                    msg = f"the QP answer {u} breaks a wheel or barrier row"
                return self._brake(Status.BRAKE_SOLVER, h, msg)
            status = Status.FILTERED
        self._last_u = u
        q_next = q + u * self.dt
        next_h = safe_set.barrier_values(robot.positions(q_next), radii)
        if not next_h.min() >= 0:  # NaN-safe
            msg = self._worst_face(next_h, f"would leave the set at q + u dt (u = {u})")
            return self._brake(Status.BRAKE_POSTCHECK, h, msg, next_h)
        return FilterResult(u, status, h, next_h, None, n, _Rows(robot.edge_names, m, kept, C, d))

    def _check_input(self, q: np.ndarray, u_nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, u_p) as float arrays; ValueError on a wrong shape or a NaN/inf entry."""
        q = np.asarray(q, dtype=float)
        u_p = np.asarray(u_nominal, dtype=float)
        nv = self.robot.nv
        if (
            q.shape == u_p.shape == (nv,)
            and np.isfinite(q).all()
            and (np.abs(u_p) <= self._max_nominal).all()  # False for NaN too
        ):
            return q, u_p
        self.robot.check_configuration(q)
        if u_p.shape != (nv,) or not np.isfinite(u_p).all():
            raise ValueError(f"u_nominal must be finite with shape ({nv},), got {u_p!r}")
        raise ValueError(
            f"u_nominal {u_p} exceeds {MAX_NOMINAL:g} times the velocity limits {self.v_max}"
        )

    # -- constraints ------------------------------------------------------------------------
    def _bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Velocity bounds ∩ joint-limit barriers: −γ_j (q − lo) ≤ u ≤ γ_j (hi − q)."""
        g = self.joint_gamma
        return np.maximum(-self.v_max, g * (self.q_lo - q)), np.minimum(
            self.v_max, g * (self.q_hi - q)
        )

    def _joint_outside(self, q: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> str:
        i = int(np.argmax((lb > self._joint_slack) | (ub < -self._joint_slack)))
        return (
            f"joint {self.robot.joint_names[i]} at {q[i]:.6g} is outside its limits "
            f"[{self.q_lo[i]:.6g}, {self.q_hi[i]:.6g}]"
        )

    def _wheel_rows(self, q: np.ndarray) -> np.ndarray:
        """(8, nv) rows ±W M(yaw) u ≤ w_max of the rim speeds."""
        yaw = self.robot.base_yaw(q)
        return self._wheels @ np.array((math.cos(yaw), math.sin(yaw), 1.0))

    # -- reporting ---------------------------------------------------------------------------
    def _brake(self, status, h, conflict, next_h=None) -> FilterResult:
        nh = h if next_h is None else next_h
        return FilterResult(np.zeros(self.robot.nv), status, h, nh, conflict)

    def _row_name(self, flat: int, n_faces: int) -> str:
        k, j = divmod(int(flat), n_faces)
        return f"edge point {self.robot.edge_names[k]} / face {j}"

    def _worst_face(self, h: np.ndarray, what: str) -> str:
        i = int(np.argmin(h))
        return f"{self._row_name(i, h.shape[1])} {what} (barrier {h.flat[i]:.3g})"

    def _conflict(self, kept, n_faces, C, up, lb, ub) -> tuple[Status, str]:
        """(status, message) for a QP daqp called infeasible: name the constraints that stay
        violated at the least-violating command, or report a solver failure if none does."""
        norm = np.linalg.norm(C, axis=1)  # in m/s along each face normal
        C, up = C / norm[:, None], up / norm
        violation, u = least_violation(C, up, lb, ub)
        if violation <= FEASIBLE_TOL:
            return Status.BRAKE_SOLVER, (
                f"daqp called QP2 infeasible but its least violation is {violation:.3g} m/s"
            )
        excess = C @ u - up
        worst = np.flatnonzero(excess >= violation - 1e-7)
        names = [
            self._row_name(kept[i], n_faces) if i < len(kept) else "the Mecanum wheel-speed limit"
            for i in worst
        ]
        return Status.BRAKE_INFEASIBLE, (
            f"{' and '.join(dict.fromkeys(names)) or 'the velocity bounds'} cannot all hold "
            f"with the velocity and joint limits (least violation {violation:.3g} m/s)"
        )
