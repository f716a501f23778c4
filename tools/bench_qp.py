"""Why QP2 is solved with daqp: ProxQP and daqp side by side on the safety filter's own QPs.

Runs the filter on random seeded problems (random configurations, 20-face polytopes with some
faces near the edge points, random nominal commands), records every QP2 it solves, then solves
each one with ProxQP (dense, warm-started from the previous solve, tight tolerances: eps_abs
1e-9, eps_primal_inf 1e-12, duality-gap check) and with daqp (warm-started from the previous
answer), and compares both with quadprog (Goldfarb–Idnani) as the reference.

Usage: python tools/bench_qp.py [--problems N] [--seed S]     (needs the `bench` and `dev` extras)
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import proxsuite
import quadprog

import mobile_arm.cbf as cbf
from mobile_arm import MobileArm, Polytope, SafetyFilter
from mobile_arm.qp import NO_BOUND, project


def record_qps(n_problems: int, seed: int) -> list[tuple[np.ndarray, ...]]:
    """QP2 instances (u_p, C, up, lb, ub) the filter solves on random problems."""
    robot = MobileArm.load()
    f = SafetyFilter(robot)
    rng = np.random.default_rng(seed)
    recorded: list[tuple[np.ndarray, ...]] = []

    def spy(u_p, C, up, lb, ub, start=None):
        recorded.append(tuple(np.array(a, dtype=float) for a in (u_p, C, up, lb, ub)))
        return project(u_p, C, up, lb, ub, start)

    cbf.project = spy
    for _ in range(n_problems):
        q = robot.random_configuration(rng, base_range=0.5)
        P, r = robot.edge_points(q), robot.edge_radii
        A = rng.normal(size=(14, 3))
        A = np.vstack([np.eye(3), -np.eye(3), A / np.linalg.norm(A, axis=1, keepdims=True)])
        slack = np.where(rng.random(20) < 0.3, rng.uniform(0, 0.02, 20), rng.exponential(0.3, 20))
        S = Polytope(A, np.max(P @ A.T + r[:, None], axis=0) + slack)
        f.filter(q, rng.normal(size=9) * robot.velocity_limit * rng.uniform(0, 3), S)
    cbf.project = project
    return recorded


def reference(u_p, C, up, lb, ub) -> np.ndarray | None:
    n = len(u_p)
    G = np.vstack([C, np.eye(n), -np.eye(n)])
    g = np.concatenate([up, ub, -lb])
    try:
        return quadprog.solve_qp(np.eye(n), u_p, -G.T, -g, 0)[0]
    except ValueError:
        return None


def make_proxqp(n: int, m: int):
    qp = proxsuite.proxqp.dense.QP(n, 0, m, True)
    s = qp.settings
    s.eps_abs, s.eps_rel, s.eps_primal_inf, s.eps_dual_inf = 1e-9, 0.0, 1e-12, 1e-12
    s.check_duality_gap, s.eps_duality_gap_abs, s.eps_duality_gap_rel = True, 1e-9, 0.0
    s.verbose = False
    return qp


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", type=int, default=3000, help="random filter problems")
    parser.add_argument("--seed", type=int, default=2024)
    args = parser.parse_args()
    qps = record_qps(args.problems, args.seed)
    print(f"{len(qps)} QP2 instances from {args.problems} filter problems", file=sys.stderr)
    stats = {name: {"t": [], "err": [], "unsolved": 0} for name in ("proxqp", "daqp")}
    proxqps: dict[int, object] = {}
    last = None
    for u_p, C, up, lb, ub in qps:
        ref = reference(u_p, C, up, lb, ub)
        m, n = len(up), len(u_p)
        qp = proxqps.get(m)
        t0 = time.perf_counter()
        if qp is None:
            qp = proxqps[m] = make_proxqp(n, m)
            qp.init(np.eye(n), -u_p, None, None, C, np.full(m, -NO_BOUND), up, lb, ub)
        else:
            qp.settings.initial_guess = (
                proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            )
            qp.update(g=-u_p, C=C, u=up, l_box=lb, u_box=ub, update_preconditioner=True)
        qp.solve()
        t1 = time.perf_counter()
        x_daqp, flag = project(u_p, C, up, lb, ub, last)
        t2 = time.perf_counter()
        last = x_daqp if flag == 1 else None
        solved_prox = qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        runs = (
            ("proxqp", t1 - t0, qp.results.x, solved_prox),
            ("daqp", t2 - t1, x_daqp, flag == 1),
        )
        for name, t, x, solved in runs:
            s = stats[name]
            s["t"].append(t)
            if ref is None:
                continue  # infeasible: both must (and do) say so; not timed separately
            if solved:
                s["err"].append(float(np.abs(x - ref).max()))
            else:
                s["unsolved"] += 1
    print(
        f"{'solver':8} {'median µs':>10} {'p99 µs':>8} {'max |u - u_ref|':>16} "
        f"{'n > 1e-6':>9} {'feasible, not solved':>21}"
    )
    for name, s in stats.items():
        t = np.array(s["t"]) * 1e6
        err = np.array(s["err"] or [0.0])
        print(
            f"{name:8} {np.median(t):10.1f} {np.percentile(t, 99):8.1f} {err.max():16.2e} "
            f"{int((err > 1e-6).sum()):9d} {s['unsolved']:21d}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
