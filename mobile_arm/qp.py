"""ProxQP dense solvers with the settings that give exact answers on CBF problems.

Measured pitfall: ProxQP's default infeasibility tolerances (1e-4) report small feasible LPs and
warm-started CBF QPs as "primal infeasible". Every QP in the project is built here.
"""

from __future__ import annotations

import numpy as np
import proxsuite

INF = 1e20  # ProxQP's "no bound"

Status = proxsuite.proxqp.QPSolverOutput
InitialGuess = proxsuite.proxqp.InitialGuess


def make_qp(n: int, n_eq: int, n_in: int, *, box: bool = False, eps_abs: float = 1e-9,
            max_iter: int = 200) -> proxsuite.proxqp.dense.QP:
    """A dense ProxQP problem of fixed size with tight tolerances, warm-started from its last
    result on every later solve."""
    qp = proxsuite.proxqp.dense.QP(n, n_eq, n_in, box)
    s = qp.settings
    s.eps_abs = eps_abs
    s.eps_rel = 0.0
    s.eps_primal_inf = 1e-12
    s.eps_dual_inf = 1e-12
    s.max_iter = max_iter
    s.verbose = False
    s.initial_guess = InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
    return qp


def solve_lp(c: np.ndarray, C: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, bool]:
    """min c·x s.t. C x ≤ u (dense, small). Returns (x, solved); x is meaningless if not solved.

    The caller must make the LP bounded; ProxQP solves LPs exactly at these tolerances.
    """
    n, m = len(c), len(u)
    qp = make_qp(n, 0, m, max_iter=10_000)
    qp.settings.initial_guess = InitialGuess.NO_INITIAL_GUESS
    qp.init(np.zeros((n, n)), c, None, None, C, np.full(m, -INF), u)
    qp.solve()
    return qp.results.x.copy(), qp.results.info.status == Status.PROXQP_SOLVED
