"""Exact dense QP and LP solves for the safety filter and the safe sets.

QP2 (``min ‖x − target‖² s.t. C x ≤ d, lb ≤ x ≤ ub``, rows normalised by the caller) has two
backends behind one call, `QP2Solver.project`, chosen by ``[filter] solver``:

- ``daqp``: a dual active-set method; it ends on an exact optimum or an exact infeasibility
  verdict (primal tolerance `PRIMAL_TOL` on the normalised rows).
- ``proxqp`` (proxsuite, dense): a proximal augmented-Lagrangian method whose answer is only
  approximate, so it is *polished*: the KKT system is solved on the rows (and bounds) ProxQP holds
  with a positive multiplier, and the result is used only if it is primal feasible and its
  multipliers are dual feasible, which makes it the exact optimum.

Every answer is checked against the rows (`FEASIBLE_TOL`); an answer that fails, a failed
polish, or an infeasibility verdict that the least-violation LP does not confirm hands the
problem to the other backend, and the returned `Projection.note` says so. Infeasibility is
always decided by the same LP, so both backends give identical verdicts. `tools/bench_qp.py`
measures both against quadprog on the filter's own QPs.
"""

from __future__ import annotations

import ctypes
import functools
from importlib import metadata
from typing import NamedTuple

import daqp
import numpy as np
import proxsuite

from mobile_arm.config import QP_SOLVERS
from mobile_arm.safety import kernels

NO_BOUND = 1e30  # daqp's infinity
_max = np.maximum.reduce
OPTIMAL, SOFT_OPTIMAL, INFEASIBLE = 1, 2, -1
BACKENDS = QP_SOLVERS
PRIMAL_TOL = 1e-9  # daqp's primal tolerance on normalised rows (its default 1e-6 is too loose)
FEASIBLE_TOL = 1e-9  # accepted row or bound violation of an answer (distance in x-space)
DUAL_TOL = 1e-9  # accepted negative multiplier in the polished KKT point
PROXQP_EPS = 1e-9  # ProxQP's absolute tolerance before the polish
ACTIVE_Z = 1e-7  # a ProxQP multiplier above this marks its row or bound active
POLISH_STEPS = 3  # active-set repairs the polish may make, per row and bound
DAQP_C_ABI = ("0.11.0",)  # the daqp releases whose C structs _kernels.c mirrors (types.h, api.h)


def solve_qp(
    H: np.ndarray,
    f: np.ndarray,
    A: np.ndarray,
    upper: np.ndarray,
    lower: np.ndarray,
    start: np.ndarray | None = None,
    **settings: float | np.ndarray,
) -> tuple[np.ndarray, int]:
    """min ½ xᵀHx + fᵀx s.t. lower ≤ [x; A x] ≤ upper, where the first len(upper) − len(A)
    bounds are simple bounds on x. `start` warm-starts the active set from a primal guess.
    Returns (x, daqp exit flag: 1 optimal, −1 infeasible, other values failures)."""
    sense = _zeros(len(upper))
    if start is not None:
        settings["primal_start"] = start
    x, _, flag, _ = daqp.solve(H, f, A, upper, lower, sense, **settings)
    return np.asarray(x, dtype=float), int(flag)


class Projection(NamedTuple):
    """Answer of `QP2Solver.project`.

    `status` is "optimal" (`x` the exact optimum, inside the bounds), "infeasible" (`x` the
    least-violation point, `violation` > FEASIBLE_TOL its largest row excess) or "failed" (no
    backend produced a checked answer; `x` is zeros). `solver` names the backend whose answer it
    is, `note` the fallbacks taken and why ("" when the configured backend answered).
    """

    status: str
    x: np.ndarray
    solver: str
    note: str = ""
    violation: float = 0.0


class QP2Solver:
    """QP2 by the configured backend (`BACKENDS`), falling back to the other one."""

    def __init__(self, backend: str = "daqp") -> None:
        if backend not in BACKENDS:
            raise ValueError(f"QP2 solver {backend!r}: expected one of {list(BACKENDS)}")
        self.backend = backend
        self._order = (backend, *(b for b in BACKENDS if b != backend))

    def project(
        self, target: np.ndarray, C: np.ndarray, d: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> Projection:
        """min ‖x − target‖² s.t. C x ≤ d (rows of unit norm), lb ≤ x ≤ ub."""
        n, m = len(target), len(d)
        return self.project_stacked(
            target, np.ascontiguousarray(C, dtype=float),
            np.concatenate((ub, d)), np.concatenate((lb, _no_bound(m))), n,
        )

    def project_stacked(
        self, target: np.ndarray, C: np.ndarray, upper: np.ndarray, lower: np.ndarray, n: int
    ) -> Projection:
        """`project` with the bounds stacked as daqp takes them: upper = [ub (n,); d (m,)],
        lower = [lb (n,); −NO_BOUND (m,)], C (m, n) C-contiguous (views of the caller's
        buffers are fine; nothing is written to them)."""
        notes: list[str] = []
        for name in self._order:
            x, why = _SOLVE[name](target, C, upper, lower, n)
            if x is not None:
                excess = kernels.violation(C, upper, lower, x, True)  # clipped to lb, ub
                if excess <= FEASIBLE_TOL:
                    return Projection("optimal", x, name, "; ".join(notes))
                why = f"its answer breaks a row by {excess:.3g}"
            elif why == "infeasible":
                violation, witness = least_violation(C, upper[n:], lower[:n], upper[:n])
                if violation > FEASIBLE_TOL:
                    return Projection("infeasible", witness, name, "; ".join(notes), violation)
                why = f"called it infeasible, but its least violation is {violation:.3g}"
            notes.append(f"{name} {why}")
        return Projection("failed", np.zeros(len(target)), self.backend, "; ".join(notes))


def _daqp(target: np.ndarray, C: np.ndarray, upper: np.ndarray, lower: np.ndarray, n: int
          ) -> tuple[np.ndarray | None, str]:
    x, flag = solve_qp(_identity(n), -target, C, upper, lower, primal_tol=PRIMAL_TOL)
    if flag == OPTIMAL:
        return x, ""
    return None, "infeasible" if flag == INFEASIBLE else f"failed (exit flag {flag})"


def _proxqp(target: np.ndarray, C: np.ndarray, upper: np.ndarray, lower: np.ndarray, n: int
            ) -> tuple[np.ndarray | None, str]:
    """ProxQP's answer, polished to the exact optimum; (None, why) if that fails. The polish
    starts from ProxQP's multipliers, or from no active row where ProxQP did not solve (it
    calls some feasible, degenerate problems infeasible): a KKT point it reaches is the
    optimum either way."""
    lb, ub, d = lower[:n], upper[:n], upper[n:]
    m = len(d)
    qp = proxsuite.proxqp.dense.QP(n, 0, m, True)
    s = qp.settings
    s.eps_abs, s.eps_rel, s.verbose = PROXQP_EPS, 0.0, False
    qp.init(_identity(n), -target, None, None, C, _no_bound(m), d, lb, ub)
    qp.solve()
    status = qp.results.info.status
    solved = status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
    x, why = polish(target, C, d, lb, ub, qp.results.z if solved else np.zeros(m + n))
    if x is None and status == proxsuite.proxqp.QPSolverOutput.PROXQP_PRIMAL_INFEASIBLE:
        return None, "infeasible"
    if x is None and not solved:
        return None, f"failed ({status.name}, {why})"
    return x, why


def polish(
    target: np.ndarray, C: np.ndarray, d: np.ndarray, lb: np.ndarray, ub: np.ndarray,
    z: np.ndarray,
) -> tuple[np.ndarray | None, str]:
    """Exact optimum of QP2 from an approximate one's multipliers z (m + n,): start from the
    active set they show (rows with z_i > ACTIVE_Z hold with equality, bounds with |z| > ACTIVE_Z
    are fixed), solve the KKT system, and repair the set (add the most violated row or bound,
    drop the most negative multiplier) until x is primal feasible and the multipliers are dual
    feasible — the KKT conditions of this convex QP, so x is then its exact optimum.
    Returns (x, "") or (None, why) after POLISH_STEPS · (m + n) repairs."""
    m = len(d)
    active = set(np.flatnonzero(z[:m] > ACTIVE_Z).tolist())
    side = np.where(z[m:] > ACTIVE_Z, 1, np.where(z[m:] < -ACTIVE_Z, -1, 0))  # +1 at ub, −1 at lb
    steps = POLISH_STEPS * (m + len(target))
    for _ in range(steps):
        rows = np.array(sorted(active), dtype=int)
        x, lam, grad = _kkt(target, C, d, lb, ub, rows, side)
        if x is None or grad is None:
            return None, "polish failed: inconsistent active set"
        row_excess = C.dot(x) - d if m else np.zeros(0)
        bound_excess = np.maximum(lb - x, x - ub)
        worst_row = int(np.argmax(row_excess)) if m else -1
        worst_bound = int(np.argmax(bound_excess))
        mult = np.concatenate((lam, -grad * side))  # every multiplier must be ≥ 0
        if m and row_excess[worst_row] > FEASIBLE_TOL and row_excess[worst_row] >= bound_excess[
            worst_bound
        ]:
            active.add(worst_row)
        elif bound_excess[worst_bound] > FEASIBLE_TOL:
            side[worst_bound] = 1 if x[worst_bound] > ub[worst_bound] else -1
        elif len(mult) and mult.min() < -DUAL_TOL:
            i = int(np.argmin(mult))
            if i < len(rows):
                active.discard(int(rows[i]))
            else:
                side[i - len(rows)] = 0
        else:
            return x, ""
    return None, f"polish failed: no KKT point after {steps} active-set repairs"


def _kkt(target: np.ndarray, C: np.ndarray, d: np.ndarray, lb: np.ndarray, ub: np.ndarray,
         rows: np.ndarray, side: np.ndarray
         ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray | None]:
    """x, row multipliers λ (len(rows),) and the gradient of the Lagrangian without the bound
    terms (n,) for min ‖x − target‖² with rows `rows` at equality and bounds `side` fixed."""
    fixed, free = side != 0, side == 0
    x = target.copy()
    x[side > 0], x[side < 0] = ub[side > 0], lb[side < 0]
    lam = np.zeros(len(rows))
    if len(rows):
        CA = C[rows]
        CF = CA[:, free]
        rhs = d[rows] - CA[:, fixed] @ x[fixed]
        lam = np.linalg.lstsq(CF @ CF.T, CF @ target[free] - rhs, rcond=None)[0]
        x[free] = target[free] - CF.T @ lam
        if len(rhs) and np.abs(CF @ x[free] - rhs).max() > FEASIBLE_TOL:
            return None, lam, None
    grad = x - target + C[rows].T @ lam if len(rows) else x - target
    return x, lam, grad


_SOLVE = {"daqp": _daqp, "proxqp": _proxqp}


@functools.cache
def daqp_c_api() -> tuple[int, int] | None:
    """The addresses of `daqp_quadprog` and `daqp_default_settings` in daqp's extension module,
    for the C kernels' QP2 to call `_daqp`'s solve without Python objects in between; None for
    a daqp release whose C structs are not the ones `_kernels.c` mirrors (DAQP_C_ABI), a build
    without the symbols, or one whose C API fails the self-test `_c_api_agrees` (the QP then
    goes through daqp's Python API)."""
    try:
        if metadata.version("daqp") not in DAQP_C_ABI:  # a layout unchecked is never guessed
            return None
        lib = ctypes.CDLL(daqp.__file__)  # the loaded module: dlopen returns its handle
        solve, settings = (ctypes.cast(getattr(lib, name), ctypes.c_void_p).value
                           for name in ("daqp_quadprog", "daqp_default_settings"))
    except (metadata.PackageNotFoundError, OSError, AttributeError):
        return None
    address = (solve, settings) if solve and settings else None
    return address if address is not None and _c_api_agrees(address) else None


def _abi_test_qp() -> tuple[np.ndarray, ...]:
    """(H, f, A, upper, lower) of min ½‖x‖² − (2, 0.5)·x s.t. x₁ + 2 x₂ ≤ 1.5, −1 ≤ x ≤ 0.8:
    x* = (0.8, 0.35), a bound and a row active (fresh arrays: daqp may write to them)."""
    return (np.eye(2), np.array([-2.0, -0.5]), np.array([[1.0, 2.0]]),
            np.array([0.8, 0.8, 1.5]), np.array([-1.0, -1.0, -NO_BOUND]))


def _c_api_agrees(address: tuple[int, int]) -> bool:
    """Whether daqp's C API at `address`, called through the structs `_kernels.c` mirrors
    (`_kernels._daqp_solve`), solves one small QP as daqp's Python API does; False without the
    C kernels (nothing would call it)."""
    try:
        c_kernels = kernels.module("C")
    except ImportError:
        return False
    x = np.zeros(2)
    flag = c_kernels._daqp_solve(address, *_abi_test_qp(), x)
    want, want_flag = solve_qp(*_abi_test_qp())
    return flag == want_flag == OPTIMAL and bool(np.allclose(x, want, rtol=0.0, atol=1e-12))


def solve_lp(
    c: np.ndarray,
    C: np.ndarray,
    u: np.ndarray,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, bool]:
    """min c·x s.t. C x ≤ u and lb ≤ x ≤ ub; the caller keeps it bounded.
    Returns (x, solved). daqp solves it by proximal-point outer iterations, exactly."""
    n, m = len(c), len(u)
    lb, ub = bounds if bounds is not None else (np.zeros(0), np.zeros(0))
    x, flag = solve_qp(
        np.zeros((n, n)), np.asarray(c, float), np.asarray(C, float),
        np.concatenate((ub, u)), np.concatenate((lb, _no_bound(m))), eps_prox=1e-2,
    )
    return x, flag in (OPTIMAL, SOFT_OPTIMAL)


def least_violation(
    C: np.ndarray, up: np.ndarray, lb: np.ndarray, ub: np.ndarray
) -> tuple[float, np.ndarray]:
    """min t s.t. C x ≤ up + t, lb ≤ x ≤ ub, t ≥ 0: how far the rows are from being satisfiable
    together (0 when they are). Returns (t*, x); t* = inf if the LP failed."""
    n, m = C.shape[1], len(up)
    c = np.zeros(n + 1)
    c[n] = 1.0
    Ct = np.hstack([C, -np.ones((m, 1))])
    x, solved = solve_lp(c, Ct, up, (np.r_[lb, 0.0], np.r_[ub, NO_BOUND]))
    return (float(x[n]) if solved else np.inf), x[:n]


# Constant arrays, cached by size. daqp needs writable buffers; nothing writes to these.
@functools.cache
def _identity(n: int) -> np.ndarray:
    return np.eye(n)


@functools.cache
def _zeros(n: int) -> np.ndarray:
    return np.zeros(n, dtype=np.intc)


@functools.cache
def _no_bound(n: int) -> np.ndarray:
    return np.full(n, -NO_BOUND)
