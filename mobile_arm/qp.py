"""Exact dense QP and LP solves for the safety filter and the safe sets, by daqp.

daqp is a dual active-set method: it ends on an exact optimum or an exact infeasibility verdict,
in microseconds at this size (9 variables, tens of rows). It replaced ProxQP, the solver first
chosen, for a measured reason; `tools/bench_qp.py` repeats the comparison on the filter's own QPs
against quadprog. ProxQP, warm-started with tight tolerances (eps_abs 1e-9, eps_primal_inf 1e-12,
duality-gap check), is about ten times slower in median and leaves some feasible, degenerate
problems unsolved or calls them infeasible, even from a cold start; with two-sided normalised
rows it also returned answers up to 1e-2 from the optimum while reporting success, and it reads
uninitialised memory when warm-started before its first solve. daqp matches quadprog to 1e-12.
"""

from __future__ import annotations

import functools

import daqp
import numpy as np

NO_BOUND = 1e30  # daqp's infinity
OPTIMAL, SOFT_OPTIMAL, INFEASIBLE = 1, 2, -1


def solve_qp(
    H: np.ndarray,
    f: np.ndarray,
    A: np.ndarray,
    upper: np.ndarray,
    lower: np.ndarray,
    start: np.ndarray | None = None,
    **settings: float,
) -> tuple[np.ndarray, int]:
    """min ½ xᵀHx + fᵀx s.t. lower ≤ [x; A x] ≤ upper, where the first len(upper) − len(A)
    bounds are simple bounds on x. `start` warm-starts the active set from a primal guess.
    Returns (x, daqp exit flag: 1 optimal, −1 infeasible, other values failures)."""
    sense = _zeros(len(upper))
    if start is not None:
        settings["primal_start"] = start
    x, _, flag, _ = daqp.solve(H, f, A, upper, lower, sense, **settings)
    return np.asarray(x, dtype=float), int(flag)


def project(
    target: np.ndarray,
    C: np.ndarray,
    up: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    start: np.ndarray | None = None,
) -> tuple[np.ndarray, int]:
    """The closest x to `target` with C x ≤ up and lb ≤ x ≤ ub (the form of QP2).
    Returns (x, exit flag)."""
    n, m = len(target), len(up)
    lower = np.concatenate((lb, _no_bound(m)))
    return solve_qp(_identity(n), -target, C, np.concatenate((ub, up)), lower, start)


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
