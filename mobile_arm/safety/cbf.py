"""The safety filter (the paper's QP2): bend the nominal command as little as possible so every
edge point stays in the safe set.

    u* = argmin ‖u − u_p‖²
         s.t.  n_kj · J_k u ≤ γ h_kj(δ)        every edge point k, every face j that can bind,
               lo_i ≤ u_i ≤ hi_i                velocity limits ∩ joint-limit barriers,
               |W M(yaw) u| ≤ w_max              Mecanum rim-speed limit (4 wheels, ± rows).

h_kj(δ) = h_kj − δ is face j's barrier (metres) of the set eroded by edge point k's radius r_k,
less the margin δ = `SafetyFilter.margin`; n_kj = −∇h_kj its outward normal. With q ← q + u dt
the linear rows need γ dt ≤ 1.

**Inter-tick safety.** Between ticks q(t) = q + u t, t ∈ [0, dt]. With A_k the bound on
‖p̈_k‖ at the velocity limits (`MobileArm.motion_bounds`) and h affine in p with ‖∇h‖ = 1 (a
polytope face), Taylor's theorem gives h(t) ≥ h(0) + t ḣ(0) − t² A_k/2, and the row gives
ḣ(0) ≥ −γ (h(0) − δ), so

    h(t) ≥ h(0) (1 − γ t) + t (γ δ − t A_k / 2) ≥ 0   for every t ≤ dt   if   δ ≥ dt A_k / (2γ)

(h(0) ≥ 0, γ dt ≤ 1): no edge point leaves a polytope between ticks. `tick_margin` is that
bound over all edge points, and the margin used is max(filter.margin, tick_margin); the default
filter.margin is the bound of the default robot, rounded up. (An ellipsoid's barrier is concave,
which adds ‖ṗ‖²‖∇²h‖ to A_k; the margin does not cover that term, only the check at q + u dt.)

**Rows and tolerances, in one place** (`_rows`). A row's scale is its reach, the largest normal
speed |C_i|·v_max the velocity limits allow. Rows with reach ≤ d_i cannot bind and are dropped;
rows that need more than their reach (d_i < −reach_i − ROW_NOISE) cannot hold and brake, certified;
rows whose reach is below ROW_NOISE are numerically zero and are dropped otherwise. The rest are
normalised to unit norm for the solver, so every tolerance (FEASIBLE_TOL) is a distance in u-space.

The solution is checked with exact FK at q + u* dt; any doubt (an edge point already outside,
an empty feasible set, a solver failure, a failed check) gives the braking command u = 0 (the
robot is velocity-controlled, so stopping never leaves the set) and a status naming the
constraint.

**One kernel call a tick on a polytope.** For a `Polytope` the whole step (both FK passes, the
barriers, the bounds, the rows by the same kernels as `_rows`, the NOMINAL test, daqp through
its C API, the check) runs in the kernels' `QP2.run`, and the result keeps one record it builds
u, the rows and the sets from on access; Python runs only for a brake or a QP daqp's C API did
not answer. The answers are those of the general path (any other safe set), bit for bit, on
any machine: both place the edge points by the kernels' `edge_points` arithmetic, not by a BLAS
product whose rounding depends on the CPU.
"""

from __future__ import annotations

import enum
import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from mobile_arm.config import Config
from mobile_arm.model.mecanum import MecanumKinematics
from mobile_arm.safety import kernels
from mobile_arm.safety.qp import FEASIBLE_TOL, NO_BOUND, PRIMAL_TOL, QP2Solver, daqp_c_api
from mobile_arm.safety.safe_sets import Polytope, SafeSet

if TYPE_CHECKING:  # the filter takes a robot; its module (and Pinocchio, coal) is the caller's
    from mobile_arm.model.robot import MobileArm

ROW_NOISE = 1e-12  # m/s: rounding level of a barrier row's value; reach below it moves nothing
JOINT_TOL = 1e-9  # rad or m: a joint this close past a limit is at the limit (rounding)
MAX_NOMINAL = 1e3  # |u_p| beyond this many velocity limits is rejected as bad input
NO_JOINT_MOVES_IT = " is within the margin and no joint moves it"
_min = np.minimum.reduce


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


class _Rows:
    """The barrier rows of one solve, kept to name the active ones on request: the unit rows
    C (n, nv) ≤ d (n,) the solver saw, of the pairs flat (n,) = edge point · n_faces + face."""

    __slots__ = ("C", "d", "edge_names", "flat", "n_faces")

    def __init__(self, edge_names: tuple[str, ...], n_faces: int, flat: np.ndarray,
                 C: np.ndarray, d: np.ndarray) -> None:
        self.edge_names: tuple[str, ...] = edge_names
        self.n_faces: int = n_faces
        self.flat: np.ndarray = flat
        self.C, self.d = C, d

    def at_bound(self, u: np.ndarray, tol: float = 1e-7) -> list[tuple[str, int]]:
        """Rows within `tol` (distance in u-space) of their bound at u."""
        hit = self.C.dot(u) >= self.d - tol
        points, faces = divmod(self.flat[hit], self.n_faces)
        return [(self.edge_names[k], int(j)) for k, j in zip(points, faces, strict=True)]


class _Layout(NamedTuple):
    """How a `QP2` record is laid out (`_kernels.c`): [u (nv,); P, P_next (k, 3); the kept rows
    (n, nv); their bounds (n,)] as float64, then their pairs (n,) as int64, for a filter of nv
    joints and k edge points of `radii` (k,), in a safe set of `n_faces` faces."""

    nv: int
    k: int
    n_faces: int
    edge_names: tuple[str, ...]
    radii: np.ndarray


class _Buffers:
    """Preallocated stacks for one number of faces, shared by the NOMINAL test and the solver,
    in daqp's layout: rows (n_rows, nv) = [barrier rows; wheel rows], upper (nv + n_rows,) =
    [ub; their bounds] and lower = [lb; −NO_BOUND], with views lb, ub, row_upper of the parts,
    and the (point, face) pairs flat (k·m,) of the barrier rows. For a polytope, `qp2` (the
    kernels' QP2) runs the step, FK included, on them and on its own: q, u_p, u, q_next (nv,)
    and the edge points P, P_next (k, 3) at q and q + u dt."""

    __slots__ = ("P", "P_next", "flat", "kernels", "layout", "lb", "lower", "n_faces", "q",
                 "q_next", "qp2", "row_upper", "rows", "u", "u_p", "ub", "upper")

    def __init__(self, f: SafetyFilter, n_faces: int) -> None:
        robot, nv = f.robot, f._nv
        k = len(robot.edge_names)
        n_pairs, n_wheel = k * n_faces, len(f._wheel_up)
        self.rows = np.zeros((n_pairs + n_wheel, nv))
        self.upper = np.empty(nv + n_pairs + n_wheel)
        self.lower = np.full(nv + n_pairs + n_wheel, -NO_BOUND)
        self.lb, self.ub, self.row_upper = self.lower[:nv], self.upper[:nv], self.upper[nv:]
        self.flat = np.empty(n_pairs, dtype=np.int64)
        self.q, self.u_p, self.u, self.q_next = (np.zeros(nv) for _ in range(4))
        self.P, self.P_next = np.zeros((k, 3)), np.zeros((k, 3))
        self.layout = _Layout(nv, k, n_faces, robot.edge_names, robot.edge_radii)
        self.n_faces, self.kernels = n_faces, kernels.IMPLEMENTATION  # what qp2 is made for
        yaw = robot.index("base_yaw") if "base_yaw" in robot.joint_names else -1
        self.qp2 = kernels.QP2(
            robot.placements, robot.jacobian_columns, robot.edge_parents, robot.edge_offsets,
            f._eroded, robot.edge_radii, f._reach_h, f._support, f.v_max, f._g_lo, f._g_hi,
            f._max_nominal, f._wheels, f._wheel_up, self.q, self.u_p, self.u, self.q_next,
            self.P, self.P_next, np.zeros(n_pairs), np.zeros((n_pairs, nv)), self.flat,
            self.rows, self.upper, self.lower, f.gamma, f.joint_gamma, f._joint_slack, ROW_NOISE,
            f.dt, yaw, robot.locked_yaw, FEASIBLE_TOL, PRIMAL_TOL, f._update_motion,
            f._update_positions, daqp_c_api() if f.solver.backend == "daqp" else None,
        )


class _Sets(NamedTuple):
    """What a result's barrier values are computed from, on request: the safe set, the edge
    radii (k,) and the edge points at q and at q + u dt, P and P_next (k, 3)."""

    safe_set: SafeSet
    radii: np.ndarray
    P: np.ndarray
    P_next: np.ndarray


class FilterResult:
    """One filter step: the command `u` (nv,), its `status`, and what it is based on.

    `margins` (k,) are the edge points' barrier values at q (metres: the distance of the
    point's ball to the nearest face, a lower bound of it for an ellipsoid), `next_margins` the
    same at q + u dt (exact FK) for the solved command — for BRAKE_POSTCHECK those of the
    rejected command (u is 0), for the other brakes the values at q. `barriers` and
    `next_barriers` (k, m) are the per-face values. `solver` names the QP backend that answered
    ("" when no QP was solved), `solver_note` any fallback it took. `conflict` names what made
    it brake, `n_rows` the barrier rows kept after pruning. A step on a polytope keeps one
    record of the kernels (`QP2.post`) and builds u, the rows and the sets from it on access.
    """

    __slots__ = ("_barriers", "_next_barriers", "_record", "_rows", "_sets", "_u", "conflict",
                 "n_rows", "solver", "solver_note", "status")

    def __init__(self, u: np.ndarray | None, status: Status, conflict: str | None = None,
                 n_rows: int = 0, solver: str = "", solver_note: str = "",
                 rows: _Rows | None = None, sets: _Sets | None = None,
                 record: tuple[bytearray, _Layout, SafeSet] | None = None) -> None:
        self._u, self.status, self.conflict, self.n_rows = u, status, conflict, n_rows
        self.solver, self.solver_note, self._rows, self._sets = solver, solver_note, rows, sets
        self._record = record
        self._barriers: np.ndarray | None = None
        self._next_barriers: np.ndarray | None = None

    def __repr__(self) -> str:
        return (f"FilterResult(u={self.u!r}, status={self.status}, conflict={self.conflict!r}, "
                f"n_rows={self.n_rows}, solver={self.solver!r}, "
                f"solver_note={self.solver_note!r})")

    def _floats(self, start: int, count: int) -> np.ndarray:
        """count float64 of the record from item `start` (a view)."""
        assert self._record is not None
        return np.frombuffer(self._record[0], count=count, offset=8 * start)

    @property
    def u(self) -> np.ndarray:
        if self._u is None:
            self._u = self._floats(0, self._given_record().nv)
        return self._u

    @property
    def rows(self) -> _Rows | None:
        """The barrier rows the solver saw (None for a brake)."""
        if self._rows is None and self._record is not None:
            layout, n = self._record[1], self.n_rows
            start = layout.nv + 6 * layout.k
            C = self._floats(start, n * layout.nv).reshape(n, layout.nv)
            d = self._floats(start + n * layout.nv, n)
            flat = np.frombuffer(self._record[0], dtype=np.int64, count=n,
                                 offset=8 * (start + n * (layout.nv + 1)))
            self._rows = _Rows(layout.edge_names, layout.n_faces, flat, C, d)
        return self._rows

    @property
    def braking(self) -> bool:
        return self.status.braking

    @property
    def barriers(self) -> np.ndarray:
        if self._barriers is None:
            sets = self._given_sets()
            self._barriers = sets.safe_set.barrier_values(sets.P, sets.radii)
        return self._barriers

    @property
    def next_barriers(self) -> np.ndarray:
        if self._next_barriers is None:
            sets = self._given_sets()
            self._next_barriers = sets.safe_set.barrier_values(sets.P_next, sets.radii)
        return self._next_barriers

    @property
    def margins(self) -> np.ndarray:
        margins: np.ndarray = self.barriers.min(axis=1)
        return margins

    @property
    def next_margins(self) -> np.ndarray:
        margins: np.ndarray = self.next_barriers.min(axis=1)
        return margins

    def _given_record(self) -> _Layout:
        assert self._record is not None, "a FilterResult has u or a record"
        return self._record[1]

    def _given_sets(self) -> _Sets:
        if self._sets is None and self._record is not None:
            layout, k = self._record[1], self._record[1].k
            P = self._floats(layout.nv, 3 * k).reshape(k, 3)
            P_next = self._floats(layout.nv + 3 * k, 3 * k).reshape(k, 3)
            self._sets = _Sets(self._record[2], layout.radii, P, P_next)
        if self._sets is None:
            raise ValueError("this FilterResult was made without its safe set and edge points")
        return self._sets

    @property
    def active(self) -> list[tuple[str, int]]:
        """(edge point, face) of the barrier rows that hold with equality at u."""
        rows = self.rows
        return [] if rows is None else rows.at_bound(self.u)


class SafetyFilter:
    """QP2 for one robot model, solved exactly by the configured backend (`[filter] solver`).

    A filter and its robot serve one thread: a step runs FK in the robot's Pinocchio data and
    keeps its state in the filter's buffers between the two FK passes, so two threads sharing
    either see each other's numbers or errors (give each thread its own robot and filter)."""

    def __init__(self, robot: MobileArm, dt: float | None = None, config: Config | None = None):
        config = config or robot.config
        cfg = config.filter
        self.robot = robot
        self._nv = robot.nv
        self.dt = float(cfg.dt if dt is None else dt)
        self.gamma, self.joint_gamma = cfg.gamma, cfg.joint_gamma
        if not (self.dt > 0 and np.isfinite(self.dt)):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        for name, g in (("gamma", self.gamma), ("joint_gamma", self.joint_gamma)):
            if not (g > 0 and g * self.dt <= 1.0 + 1e-12):
                raise ValueError(
                    f"filter.{name} = {g} with dt = {self.dt}: need 0 < {name}·dt ≤ 1 for the "
                    f"discrete-time barrier to hold"
                )
        self.solver = QP2Solver(cfg.solver)
        self.mecanum = MecanumKinematics.from_config(config.mecanum)
        self.v_max = robot.velocity_limit
        self.q_lo, self.q_hi = robot.lower, robot.upper
        self._g_lo, self._g_hi = self.joint_gamma * self.q_lo, self.joint_gamma * self.q_hi
        self._joint_slack = self.joint_gamma * JOINT_TOL
        self._max_nominal = MAX_NOMINAL * self.v_max
        #: (k,) speed (m/s) and acceleration (m/s²) bounds of the edge points at v_max.
        self.speed_bound, self.accel_bound = robot.motion_bounds(self.v_max)
        #: Inter-tick bound (m): the margin that keeps every edge point inside mid-tick.
        self.tick_margin = float((self.dt * self.accel_bound / (2.0 * self.gamma)).max())
        self.margin = max(cfg.margin, self.tick_margin)  # δ (m), used in every barrier row
        self._reach_h = self.speed_bound / self.gamma  # (k,) γ h ≥ V_k: cannot bind
        self._eroded = robot.edge_radii + self.margin
        self._support = np.ascontiguousarray(robot.support[:, 0])  # (k, nv)
        self._wheels, self._wheel_up = self._wheel_terms()
        self._stacks: dict[tuple[int, str], _Buffers] = {}
        self._last: _Buffers | None = None  # the polytope step's last buffers
        self._update_motion, self._update_positions = robot.update_motion, robot.update_positions

    def _wheel_terms(self) -> tuple[np.ndarray, np.ndarray]:
        """(3, 8·nv) the 8 unit rows ±W M(yaw) / ‖·‖ = (cos yaw, sin yaw, 1) @ terms, and (8,)
        their bounds w_max / ‖·‖ (a row's norm does not depend on the yaw); none without a base."""
        terms = self.robot.base_velocity_terms()
        if terms is None:
            return np.zeros((3, 0)), np.zeros(0)
        W = np.stack([self.mecanum.matrix @ M for M in terms], axis=-1)  # (4, nv, 3)
        norm = np.linalg.norm(W[:, :, 0] + W[:, :, 2], axis=1)  # yaw = 0
        W = W / norm[:, None, None]
        up = self.mecanum.max_wheel_speed / norm
        W = np.concatenate((W, -W))  # (8, nv, 3)
        return np.ascontiguousarray(W.transpose(2, 0, 1).reshape(3, -1)), np.concatenate((up, up))

    # -- public ------------------------------------------------------------------------------
    def filter(self, q: np.ndarray, u_nominal: np.ndarray, safe_set: SafeSet) -> FilterResult:
        """Safe command for configuration q (nq,) and nominal command u_nominal (nv,).

        On a polytope the kernels' QP2 runs the step, both FK passes included, and keeps the
        answer in one record; Python builds only what the slow paths (a brake, a QP that daqp's
        C API did not answer) need, as the general path (`_general_step`, any other safe set)
        does."""
        if type(safe_set) is not Polytope:
            return self._general_step(q, u_nominal, safe_set)
        buf = self._last
        if buf is None or buf.n_faces != len(safe_set.b) or buf.kernels != kernels.IMPLEMENTATION:
            buf = self._last = self._buffers(safe_set.n_faces)
        step = buf.qp2
        code, record = step.run(q, u_nominal, safe_set.A, safe_set.b)
        if code == kernels.BAD_INPUT:  # converted as the general path converts them, or refused
            code, record = step.run(*self._check_input(q, u_nominal), safe_set.A, safe_set.b)
        solver = note = ""
        if code == kernels.FILTERED:
            solver = self.solver.backend  # daqp, through its C API
        elif code != kernels.NOMINAL:
            slow = self._polytope_slow_path(code, buf, safe_set)
            if isinstance(slow, FilterResult):
                return slow
            record, solver, note = slow
        if record is None:  # the check at q + u dt failed
            P_next = buf.P_next.copy()
            sets = _Sets(safe_set, self.robot.edge_radii, buf.P.copy(), P_next)
            next_h = safe_set.barrier_values(P_next, sets.radii)
            return self._postcheck_brake(sets, next_h, buf.u.copy(), solver, note)
        layout = buf.layout
        kept = (len(record) // 8 - layout.nv - 6 * layout.k) // (layout.nv + 2)
        return FilterResult(None, Status.NOMINAL if code == kernels.NOMINAL else Status.FILTERED,
                            None, kept, solver, note, record=(record, layout, safe_set))

    def _general_step(self, q: np.ndarray, u_nominal: np.ndarray, safe_set: SafeSet
                      ) -> FilterResult:
        """`filter` on any safe set, by the per-stage kernels and the solver."""
        robot, nv = self.robot, self._nv
        q, u_p = self._check_input(q, u_nominal)
        radii = robot.edge_radii
        self._update_motion(q)
        P, J = self._edge_points(), robot.data.J  # J (6, nv): linear rows, then angular
        h = safe_set.barrier_values(P, self._eroded)  # (k, m): h − δ
        sets = _Sets(safe_set, radii, P, P)
        if not _min(h, None) >= 0:  # NaN-safe; some point is inside its margin or outside
            h_r = safe_set.barrier_values(P, radii)
            if not _min(h_r, None) >= 0:
                return self._brake(Status.BRAKE_OUTSIDE, sets, self._worst_face(h_r, "is outside"))
        buf = self._buffers(h.shape[1])
        outside = kernels.bounds(q, self._g_lo, self._g_hi, self.joint_gamma, self.v_max,
                                  self._joint_slack, buf.lb, buf.ub)
        if outside >= 0:  # q < lo or q > hi
            return self._brake(Status.BRAKE_OUTSIDE, sets, self._joint_outside(q, outside))

        rows = self._rows(safe_set, P, J, h, q, buf)
        if isinstance(rows, str):
            return self._brake(Status.BRAKE_INFEASIBLE, sets, rows)
        kept, r = rows  # buf holds r rows: the barrier rows, then the wheel rows
        C, upper, lower = buf.rows[:r], buf.upper[: nv + r], buf.lower[: nv + r]
        if kernels.violation(C, upper, lower, u_p, False) <= 0.0:
            u, status, solver, note = u_p.copy(), Status.NOMINAL, "", ""
        else:
            x, status, conflict, solver, note = self._project(u_p, buf, kept.flat, kept.n_faces, r)
            if x is None:
                return self._brake(status, sets, conflict, solver, note)
            u = x
        q_next = u * self.dt
        q_next += q
        self._update_positions(q_next)
        P_next = self._edge_points()
        next_h = safe_set.barrier_values(P_next, radii)
        sets = _Sets(safe_set, radii, P, P_next)
        if not _min(next_h, None) >= 0:  # NaN-safe
            return self._postcheck_brake(sets, next_h, u, solver, note)
        return FilterResult(u, status, None, len(kept.flat), solver, note, kept, sets)

    def _edge_points(self) -> np.ndarray:
        """(k, 3) the edge points of the robot's last FK by the kernel QP2 computes them with
        (`kernels.edge_points`): the two paths see the same bits on any machine and BLAS."""
        robot = self.robot
        P = np.empty((len(robot.edge_names), 3))
        kernels.edge_points(robot.placements, robot.edge_parents, robot.edge_offsets, P)
        return P

    def _polytope_slow_path(self, code: int, buf: _Buffers, poly: Polytope
                            ) -> FilterResult | tuple[bytearray | None, str, str]:
        """After QP2.run's `code` (a brake, or a QP for the solver): the brake, or the solver's
        answer checked at q + u dt by QP2.finish: (its record or None, solver, note)."""
        step = buf.qp2
        kept, r, worst, d, reach, joint = step.info()
        x: np.ndarray | None = None
        solver = note = ""
        if code == kernels.OUTSIDE:
            status = Status.BRAKE_OUTSIDE
            h_r = poly.barrier_values(buf.P, self.robot.edge_radii)
            conflict = self._worst_face(h_r, "is outside")
        elif code == kernels.JOINT:
            status, conflict = Status.BRAKE_OUTSIDE, self._joint_outside(buf.q, joint)
        elif code == kernels.ROW:
            status = Status.BRAKE_INFEASIBLE
            conflict = self._cannot_hold(worst, d, reach, poly.n_faces)
        else:  # CALLER_QP
            x, status, conflict, solver, note = self._project(
                buf.u_p, buf, buf.flat[:kept], poly.n_faces, r)
        if x is None:
            P = buf.P.copy()
            return self._brake(status, _Sets(poly, self.robot.edge_radii, P, P), conflict,
                               solver, note)
        buf.u[:] = x
        np.multiply(buf.u, self.dt, out=buf.q_next)
        buf.q_next += buf.q
        return step.finish(), solver, note

    def _project(self, u_p: np.ndarray, buf: _Buffers, flat: np.ndarray, n_faces: int, r: int
                 ) -> tuple[np.ndarray | None, Status, str, str, str]:
        """QP2 on the r rows stacked in buf (the barrier rows of the pairs `flat` first) by the
        solver: (u, FILTERED, "", solver, note), or (None, the brake's status, its conflict,
        solver, note)."""
        nv = self._nv
        C, upper, lower = buf.rows[:r], buf.upper[: nv + r], buf.lower[: nv + r]
        sol = self.solver.project_stacked(u_p, C, upper, lower, nv)
        if sol.status == "infeasible":
            msg = self._conflict(flat, n_faces, C, upper[nv:], sol.x, sol.violation)
            return None, Status.BRAKE_INFEASIBLE, msg, sol.solver, sol.note
        if sol.status != "optimal":
            msg = f"no backend solved QP2 with {r} rows: {sol.note}"
            return None, Status.BRAKE_SOLVER, msg, sol.solver, sol.note
        return sol.x, Status.FILTERED, "", sol.solver, sol.note

    def _postcheck_brake(self, sets: _Sets, next_h: np.ndarray, u: np.ndarray, solver: str,
                         note: str) -> FilterResult:
        msg = self._worst_face(next_h, f"would leave the set at q + u dt (u = {u})")
        return self._brake(Status.BRAKE_POSTCHECK, sets, msg, solver, note)

    def _check_input(self, q: np.ndarray, u_nominal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, u_p) as float arrays; ValueError on a wrong shape, a NaN/inf entry or a nominal
        command beyond MAX_NOMINAL times the velocity limits."""
        q = np.ascontiguousarray(q, dtype=float)
        u_p = np.ascontiguousarray(u_nominal, dtype=float)
        shape = (self._nv,)
        if q.shape == u_p.shape == shape and kernels.inputs_ok(q, u_p, self._max_nominal):
            return q, u_p
        self.robot.check_configuration(q)
        if u_p.shape != shape or not np.isfinite(u_p).all():
            raise ValueError(f"u_nominal must be finite with shape {shape}, got {u_p!r}")
        if not (np.abs(u_p) <= self._max_nominal).all():
            raise ValueError(
                f"u_nominal {u_p} exceeds {MAX_NOMINAL:g} times the velocity limits {self.v_max}"
            )
        return q, u_p

    # -- constraints ------------------------------------------------------------------------
    def _buffers(self, n_faces: int) -> _Buffers:
        """The stacked row and bound buffers for safe sets of `n_faces` faces (made once per
        kernel implementation)."""
        key = (n_faces, kernels.IMPLEMENTATION)  # QP2 is one implementation's
        buf = self._stacks.get(key)
        if buf is None:
            buf = self._stacks[key] = _Buffers(self, n_faces)
        return buf

    def _rows(
        self, safe_set: SafeSet, P: np.ndarray, J: np.ndarray, h: np.ndarray, q: np.ndarray,
        buf: _Buffers,
    ) -> tuple[_Rows, int] | str:
        """Write the barrier rows n·J_k u ≤ γ h that can bind, unit norm, into `buf`, and the
        wheel rows after them; return (the barrier rows as kept, the number of rows r) or the
        message of a row that cannot hold.

        A row's normal speed is at most the point's speed bound V_k (‖n‖ ≤ 1), so only rows
        with γ h < V_k are built (by the safe set, from Pinocchio's joint Jacobian), masked by
        the joints that move the point, then judged by their exact reach (module docstring).
        """
        m = h.shape[1]
        h = np.ascontiguousarray(h, dtype=float)
        n = kernels.candidates(h, self._reach_h, buf.flat)
        C = np.ascontiguousarray(safe_set.cbf_rows(P, J, buf.flat[:n]), dtype=float)
        yaw = self.robot.base_yaw(q)
        kept, r, worst, d, reach = kernels.stack(
            C, buf.flat, h, self._support, self.v_max, buf.rows, buf.row_upper, self._wheels,
            self._wheel_up, gamma=self.gamma, noise=ROW_NOISE, cos_yaw=math.cos(yaw),
            sin_yaw=math.sin(yaw),
        )
        if worst >= 0:
            return self._cannot_hold(worst, d, reach, m)
        rows = _Rows(self.robot.edge_names, m, buf.flat[:kept].copy(), buf.rows[:kept].copy(),
                     buf.row_upper[:kept].copy())
        return rows, r

    def _cannot_hold(self, worst: int, d: float, reach: float, n_faces: int) -> str:
        """The message of the row of pair `worst` that needs d (m/s) beyond its reach."""
        name = self._row_name(worst, n_faces)
        if reach <= ROW_NOISE:
            return name + NO_JOINT_MOVES_IT
        return (
            f"{name} is within the margin and must move back at {-d:.3g} m/s, faster "
            f"than the velocity limits allow ({reach:.3g} m/s)"
        )

    def _joint_outside(self, q: np.ndarray, i: int) -> str:
        return (
            f"joint {self.robot.joint_names[i]} at {q[i]:.6g} is outside its limits "
            f"[{self.q_lo[i]:.6g}, {self.q_hi[i]:.6g}]"
        )

    # -- reporting ---------------------------------------------------------------------------
    def _brake(self, status: Status, sets: _Sets, conflict: str, solver: str = "",
               note: str = "") -> FilterResult:
        return FilterResult(np.zeros(self._nv), status, conflict, 0, solver, note,
                            None, sets)

    def _row_name(self, flat: int, n_faces: int) -> str:
        k, j = divmod(int(flat), n_faces)
        return f"edge point {self.robot.edge_names[k]} / face {j}"

    def _worst_face(self, h: np.ndarray, what: str) -> str:
        i = int(np.argmin(h))
        return f"{self._row_name(i, h.shape[1])} {what} (barrier {h.flat[i]:.3g})"

    def _conflict(self, flat: np.ndarray, n_faces: int, C: np.ndarray, d: np.ndarray,
                  u: np.ndarray, violation: float) -> str:
        """Name the rows that stay violated at the least-violating command u."""
        worst = np.flatnonzero(C.dot(u) - d >= violation - 1e-7)
        names = [
            self._row_name(flat[i], n_faces) if i < len(flat) else "the Mecanum wheel-speed limit"
            for i in worst
        ]
        return (
            f"{' and '.join(dict.fromkeys(names)) or 'the velocity bounds'} cannot all hold "
            f"with the velocity and joint limits (least violation {violation:.3g}, a distance in u)"
        )
