"""Benchmark: safety-filter (QP2) step time for the full 9-DOF mobile arm, optionally against pink.

    python tools/bench_filter.py [--steps 10000] [--seed 0] [--compare pink] [--paced N]
                                 [--kernels auto|c|numpy|both] [--old]

Scene: the whole robot's edge points (J1, J2, J3, J5, J6 with their link radii, the corners of
the base, camera and gripper boxes) in a 20-face polytope (6 box faces + 14 random planes
0.05–0.4 m from the edge points), joint-limit barriers, velocity and Mecanum wheel-speed limits.
A smooth nominal command u_p(t) (sinusoids of 1–2× the velocity limits plus a drift toward
faces) is filtered closed loop, q ← q + u* dt, and every ``SafetyFilter.filter`` call
(kinematics, QP and the exact next-step check included) is timed with ``time.perf_counter_ns``
after a warm-up, back to back.

``--paced N`` then runs N more calls one every filter.dt (20 ms, as in the 50 Hz loop),
sleeping in between, and reports them separately: caches go cold between calls.

``--kernels`` picks the filter's kernels (`mobile_arm.safety.kernels`: the C extension or its
numpy fallback); ``both`` runs the two closed loops interleaved in blocks, then filters the C
loop's trajectory again on the numpy kernels step by step: statuses must be identical and
|Δu| ≤ 1e-12.

``--old`` also runs the step as it was before the polytope kernel (QP2): the same polytope
taken by `SafetyFilter.filter`'s general path (per-stage kernels, daqp's Python API), closed
loops interleaved in blocks with ours and, with --paced, paced calls alternating with ours;
it prints old against new and checks that the two agree (statuses identical, |Δu| ≤ 1e-12).

``--compare pink`` runs pink's barrier IK (pin-pink, a benchmark-only dependency: the ``bench``
extra, ``pip install 'mobile-arm[bench]'``) with the same barriers, margins, gains, limits, dt
and u_p sequence in the same process, interleaved with a closed loop of ours twice: in blocks
of 200 steps each, alternating (both warm within a block), and alternating every step (both
cold: each call starts after the other's). Both ratios of medians are printed, and ours must
never violate a (edge point, face) barrier at a step where pink's next configuration keeps it.

Targets (each prints OK or MISSED; a missed one makes the exit code 1): our run safe (every
visited configuration inside the polytope and the joint limits) with no BRAKE_SOLVER tick,
median ≤ 35 µs and p99 ≤ 100 µs back to back, with --paced a median ≤ 150 µs paced (sleeping
in between), and with --compare pink ≥ 40× faster than pink warm and ≥ 25× cold with no such
violation. Times are wall clock: on a shared machine other load inflates them (the load
average is printed); the ratios against pink, interleaved in the same process, are the robust
figures.
"""

from __future__ import annotations

import argparse
import gc
import logging
import os
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields

import numpy as np
import pinocchio as pin

from mobile_arm import MobileArm, Polytope, SafetyFilter
from mobile_arm.safety import kernels

TARGET_MEDIAN_US = 35.0
TARGET_P99_US = 100.0
MIN_SPEEDUP_WARM = 40.0  # pink/ours, ratio of medians, interleaved in blocks of BLOCK steps
MIN_SPEEDUP_COLD = 25.0  # the same, alternating every step
TARGET_PACED_US = 150.0  # median, one call every dt with sleeps in between
PAPER_MS = (22.0, 29.0)  # CVXGEN, per step, as reported in the paper
PROGRESS_EVERY = 2000
BLOCK = 200  # steps per block when two kernel implementations are interleaved
MAX_KERNEL_DU = 1e-12  # |Δu| allowed between the C and the numpy kernels


# -- scene and nominal command ------------------------------------------------------------------
def start_configuration(robot: MobileArm) -> np.ndarray:
    """(nq,) base at the origin, arm in a bent, non-singular pose well inside its limits."""
    q = robot.neutral()
    for joint, angle in (("J2", 0.3), ("J3", -0.4), ("J5", -0.5)):
        q[robot.index(joint)] = angle
    return q


def make_polytope(
    robot: MobileArm, q0: np.ndarray, rng: np.random.Generator, n_random: int = 14
) -> Polytope:
    """6 box faces around the edge points at q0 plus `n_random` planes at 0.05–0.4 m from them.

    Each random plane has a random unit normal a and offset b = max_k (a·p_k + r_k) + d, d drawn
    in [0.05, 0.4] m: a supporting plane of the eroded points pushed out by d, so every eroded
    edge point starts inside with margin ≥ 0.05 m and the closest faces bind within a few ticks.
    """
    P, r = robot.edge_points(q0), robot.edge_radii
    lo = (P - r[:, None]).min(axis=0) - np.array([0.25, 0.25, 0.05])
    hi = (P + r[:, None]).max(axis=0) + np.array([0.25, 0.25, 0.15])
    A = [np.vstack([np.eye(3), -np.eye(3)])]
    b = [np.concatenate([hi, -lo])]
    normals = rng.normal(size=(n_random, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    offsets = (P @ normals.T + r[:, None]).max(axis=0) + rng.uniform(0.05, 0.4, n_random)
    A.append(normals)
    b.append(offsets)
    poly = Polytope(np.vstack(A), np.concatenate(b))
    start = poly.barrier_values(P, r).min()
    if start < 0.05 - 1e-9:
        raise RuntimeError(f"scene bug: an eroded edge point starts {start:.3g} m from a face")
    return poly


def nominal_commands(
    robot: MobileArm, poly: Polytope, q0: np.ndarray, n: int, dt: float, rng: np.random.Generator
) -> np.ndarray:
    """(n, nv) smooth open-loop nominal command u_p(t), t = i dt, the same for every filter.

    Per joint, three sinusoids (0.05–0.5 Hz, random phases) whose amplitudes add up to 1–2× the
    joint's velocity limit, plus a drift that every 3 s turns (over 0.5 s, raised cosine) toward
    a random face: the base's (ẋ, ẏ) along the face normal at half the base speed limit, the
    arm joints along J_J6(q0)ᵀ a (the first-order direction that moves J6 toward the face) at
    half their limits.
    """
    nv, v_max = robot.nv, robot.velocity_limit
    t = np.arange(n)[:, None] * dt
    n_sin = 3
    freq = rng.uniform(0.05, 0.5, (n_sin, nv))
    phase = rng.uniform(0.0, 2 * np.pi, (n_sin, nv))
    weight = rng.uniform(0.3, 1.0, (n_sin, nv))
    amp = weight / weight.sum(axis=0) * rng.uniform(1.0, 2.0, nv) * v_max
    U = sum(amp[k] * np.sin(2 * np.pi * freq[k] * t + phase[k]) for k in range(n_sin))

    ix, iy = robot.index("base_x"), robot.index("base_y")
    arm = [robot.index(f"J{i}") for i in range(1, 7)]
    J6 = robot.edge_jacobians(q0)[robot.edge_names.index("J6")]
    seg, ramp = round(3.0 / dt), round(0.5 / dt)
    n_seg = n // seg + 2
    D = np.zeros((n_seg, nv))
    for s, j in enumerate(rng.integers(0, poly.n_faces, n_seg)):
        a = poly.A[j]
        if np.hypot(a[0], a[1]) > 0.1:
            D[s, [ix, iy]] = 0.5 * v_max[[ix, iy]] * a[:2] / np.hypot(a[0], a[1])
        g = J6[:, arm].T @ a
        D[s, arm] = 0.5 * v_max[arm] * g / max(np.abs(g).max(), 1e-9)
    i = np.arange(n)
    s, k = i // seg, i % seg
    blend = 0.5 - 0.5 * np.cos(np.pi * np.minimum(k / ramp, 1.0))
    prev = D[np.maximum(s - 1, 0)]
    U += prev + blend[:, None] * (D[s] - prev)
    return U


# -- independent checks -------------------------------------------------------------------------
class Checker:
    """Barrier values from Pinocchio frame placements on its own model data, independent of
    `MobileArm.kinematics`/`positions` (which the filter uses)."""

    def __init__(self, robot: MobileArm, poly: Polytope) -> None:
        self.model = robot.model
        self.data = robot.model.createData()
        self.ids = robot.edge_frame_ids
        self.radii = robot.edge_radii
        self.poly = poly
        self.lo, self.hi = robot.lower, robot.upper

    def barriers(self, Q: np.ndarray) -> np.ndarray:
        """(n, k, m) barrier values b − r_k − a_j·p_k at each configuration of Q (n, nq)."""
        out = np.empty((len(Q), len(self.ids), self.poly.n_faces))
        for i, q in enumerate(Q):
            pin.framesForwardKinematics(self.model, self.data, q)
            P = np.array([self.data.oMf[f].translation for f in self.ids])
            out[i] = self.poly.barrier_values(P, self.radii)
        return out

    def min_margin(self, Q: np.ndarray, chunk: int = 10_000) -> float:
        """Smallest barrier value over the configurations of Q, in chunks (long runs)."""
        return min(float(self.barriers(Q[i : i + chunk]).min()) for i in range(0, len(Q), chunk))

    def joint_excess(self, Q: np.ndarray) -> np.ndarray:
        """(n, nq) how far each coordinate of Q is outside its joint limits (0 inside)."""
        return np.maximum(np.maximum(self.lo - Q, Q - self.hi), 0.0)

    def joint_violations(self, Q: np.ndarray) -> int:
        """Number of visited configurations outside the joint limits."""
        return int(np.count_nonzero(self.joint_excess(Q).any(axis=1)))


# -- runs -----------------------------------------------------------------------------------------
@dataclass
class Run:
    """One closed-loop run: per-step times (ns), visited configurations Q (n + 1, nq), commands
    U (n, nv) and per-step outcome counts."""

    name: str
    times_ns: np.ndarray
    Q: np.ndarray
    U: np.ndarray
    outcomes: Counter = field(default_factory=Counter)
    n_rows: np.ndarray | None = None  # barrier rows kept per step (ours only)
    n_active: np.ndarray | None = None  # barrier rows at their bound per step (ours only)
    solver_min_next_margin: float = np.inf  # from the filter's own post-check (ours only)


def _progress(name: str, i: int, n: int, times_ns: np.ndarray, start: float) -> None:
    if (i + 1) % PROGRESS_EVERY == 0 or i + 1 == n:
        med = np.median(times_ns[: i + 1]) / 1e3
        print(
            f"[{name}] step {i + 1}/{n}  running median {med:.1f} µs  "
            f"({time.perf_counter() - start:.1f} s)",
            file=sys.stderr,
            flush=True,
        )


def general_path(poly: Polytope) -> Polytope:
    """The same polytope (its very arrays) as a subclass, which `SafetyFilter.filter` takes by
    its general path: the step as it was before the polytope kernel QP2 (for --old)."""

    class GeneralPath(Polytope):
        pass

    old = object.__new__(GeneralPath)
    for f in fields(poly):
        object.__setattr__(old, f.name, getattr(poly, f.name))
    return old


class _OursLoop:
    """One closed loop with `SafetyFilter.filter` on kernels `kernels_name`, run in blocks."""

    def __init__(self, robot: MobileArm, poly: Polytope, q0: np.ndarray, U_nom: np.ndarray,
                 kernels_name: str, label: str = "") -> None:
        self.f, self.poly, self.U_nom, self.kernels = SafetyFilter(robot), poly, U_nom, kernels_name
        n = len(U_nom)
        self.name = f"ours/{kernels_name}{label}"
        self.run = Run(self.name, np.empty(n, dtype=np.int64), np.empty((n + 1, robot.nq)),
                       np.empty((n, robot.nv)), Counter(), np.zeros(n, dtype=np.int64),
                       np.zeros(n, dtype=np.int64))
        self.statuses: list[str] = []
        self.run.Q[0], self.i, self.start = q0, 0, time.perf_counter()

    def advance(self, count: int) -> None:
        """The next `count` steps; each call is timed, nothing else is."""
        kernels.use(self.kernels)
        f, run, clock, dt = self.f, self.run, time.perf_counter_ns, self.f.dt
        q, n = run.Q[self.i].copy(), len(self.U_nom)
        if count > 1:  # a block; not between steps interleaved one by one
            gc.collect()
        for i in range(self.i, min(self.i + count, n)):
            t0 = clock()
            res = f.filter(q, self.U_nom[i], self.poly)
            t1 = clock()
            run.times_ns[i] = t1 - t0
            u = res.u
            q = q + u * dt
            run.Q[i + 1], run.U[i] = q, u
            run.n_rows[i], run.n_active[i] = res.n_rows, len(res.active)  # type: ignore[index]
            run.outcomes[res.status.name] += 1
            self.statuses.append(res.status.name)
            if not res.braking:
                run.solver_min_next_margin = min(run.solver_min_next_margin,
                                                 float(res.next_margins.min()))
            _progress(self.name, i, n, run.times_ns, self.start)
        self.i = min(self.i + count, n)


OLD = " old (general path)"  # the label of the --old loop


def run_ours(robot: MobileArm, poly: Polytope, q0: np.ndarray, U_nom: np.ndarray,
             kernel_names: Sequence[str], block: int = BLOCK, old: bool = False
             ) -> list[_OursLoop]:
    """Closed loops with `SafetyFilter.filter`, one per kernel implementation, then with `old`
    one on the general path (kernels kernel_names[0]); several are interleaved in blocks of
    `block` steps (so the machine's load falls on each alike)."""
    loops = [_OursLoop(robot, poly, q0, U_nom, name) for name in kernel_names]
    if old:
        loops.append(_OursLoop(robot, general_path(poly), q0, U_nom, kernel_names[0], OLD))
    step = block if len(loops) > 1 else len(U_nom)
    while loops[0].i < len(U_nom):
        for loop in loops:
            loop.advance(step)
    return loops


def replay(robot: MobileArm, poly: Polytope, loop: _OursLoop, kernels_name: str
           ) -> tuple[int, float]:
    """Loop's trajectory filtered again on kernels `kernels_name`, step by step at the same q:
    (steps whose status differs, max |Δu|)."""
    kernels.use(kernels_name)
    f, run = SafetyFilter(robot), loop.run
    differ, du = 0, 0.0
    for i, (q, u_p) in enumerate(zip(run.Q[:-1], loop.U_nom, strict=True)):
        res = f.filter(q, u_p, poly)
        differ += res.status.name != loop.statuses[i]
        du = max(du, float(np.abs(res.u - run.U[i]).max()))
    return differ, du


class _PinkLoop:
    """One closed loop with pink's barrier IK on the same problem (same barriers, margins, gains,
    limits, dt and u_p sequence), run in blocks like `_OursLoop`."""

    def __init__(self, robot: MobileArm, poly: Polytope, q0: np.ndarray, U_nom: np.ndarray,
                 solver: str, label: str = "") -> None:
        import pink  # benchmark-only dependency (the `bench` extra)
        from pink.barriers import Barrier
        from pink.limits import ConfigurationLimit, Limit, VelocityLimit
        from pink.tasks import Task

        f = SafetyFilter(robot)  # for the same dt, gains, margins and Mecanum limit
        dt, gamma = f.dt, f.gamma

        class PolytopeFrameBarrier(Barrier):
            """h(q) = b − r − δ − A p_frame(q) ≥ 0 (m,): the frame's r-ball inside {A p ≤ b},
            with the filter's margin δ so that pink's rows equal ours."""

            def __init__(self, frame_id: int, radius: float, delta: float) -> None:
                super().__init__(dim=poly.n_faces, gain=gamma, safe_displacement_gain=0.0)
                self.frame_id = frame_id
                self.offset = poly.b - radius - delta

            def compute_barrier(self, configuration: pink.Configuration) -> np.ndarray:
                return self.offset - poly.A @ configuration.data.oMf[self.frame_id].translation

            def compute_jacobian(self, configuration: pink.Configuration) -> np.ndarray:
                J = pin.getFrameJacobian(
                    configuration.model,
                    configuration.data,
                    self.frame_id,
                    pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,
                )
                return -poly.A @ J[:3]

        class VelocityTrackingTask(Task):
            """½‖Δq − u_p dt‖²: the unconstrained optimum is u = u_p. (pink 4.4's
            JointVelocityTask has the opposite sign: its optimum is −v_ref.)"""

            def __init__(self) -> None:
                super().__init__(cost=None, gain=1.0, lm_damping=0.0)
                self.target = np.zeros(robot.nv)

            def compute_error(self, configuration: pink.Configuration) -> np.ndarray:
                return -self.target * dt

            def compute_jacobian(self, configuration: pink.Configuration) -> np.ndarray:
                return configuration.tangent.eye

            def __repr__(self) -> str:
                return "VelocityTrackingTask()"

        class MecanumLimit(Limit):
            """|W M(yaw) Δq| ≤ w_max dt: the filter's four rim-speed rows, two-sided."""

            def compute_qp_inequalities(
                self, configuration: pink.Configuration, dt: float
            ) -> tuple[np.ndarray, np.ndarray]:
                WM = f.mecanum.matrix @ robot.base_velocity_map(configuration.q)
                w = np.full(4, f.mecanum.max_wheel_speed * dt)
                return np.vstack([WM, -WM]), np.concatenate([w, w])

        model = pin.Model(robot.model)
        self.config = pink.Configuration(model, model.createData(), q0)
        self.task = VelocityTrackingTask()
        self.barriers = [
            PolytopeFrameBarrier(fid, float(r), f.margin)
            for fid, r in zip(robot.edge_frame_ids, robot.edge_radii, strict=True)
        ]
        self.limits = [
            ConfigurationLimit(model, config_limit_gain=f.joint_gamma * dt),
            VelocityLimit(model),
            MecanumLimit(),
        ]
        n = len(U_nom)
        self.name = f"pink/{solver}{label}"
        self.run = Run(self.name, np.empty(n, dtype=np.int64), np.empty((n + 1, robot.nq)),
                       np.empty((n, robot.nv)), Counter())
        self.run.Q[0], self.i, self.start = q0, 0, time.perf_counter()
        self.U_nom, self.solver, self.dt, self.zero = U_nom, solver, dt, np.zeros(robot.nv)
        self.differences = [
            f"solver {solver} via qpsolvers (default settings); ours: {f.solver.backend}, cold",
            "decision variable Δq = u dt (objective ½‖Δq − u_p dt‖² + 1e-12‖Δq‖² damping), "
            "same optimum as ours up to the 1e-12 damping",
            f"all {len(self.barriers)}×{poly.n_faces} barrier rows; ours drops the rows the "
            "velocity limits already imply (same feasible set)",
            "joint limits as velocity bounds u ≥ −γ_j(q − lo), u ≤ γ_j(hi − q) "
            "(ConfigurationLimit gain γ_j dt), same as ours",
            "Mecanum rim-speed limit as a custom Limit (the same 4 rim speeds, two-sided)",
            "no exact next-step check and no braking: on NoSolutionFound the harness brakes "
            "(u = 0); solve_ik(safety_break=False), so pink solves on if it leaves the joint "
            "limits",
            "barrier values/Jacobians cached while np.allclose(q, q_cached) (pink's own cache)",
        ]

    def advance(self, count: int) -> None:
        """The next `count` steps; each update + solve_ik is timed, nothing else is."""
        import pink
        from pink.exceptions import PinkError

        run, clock, n = self.run, time.perf_counter_ns, len(self.U_nom)
        q = run.Q[self.i].copy()
        # safety_break=False: outside the joint limits pink logs a warning and solves on (its
        # ConfigurationLimit then steers back) instead of raising; silence those warnings.
        logging.disable(logging.WARNING)
        if count > 1:
            gc.collect()
        try:
            for i in range(self.i, min(self.i + count, n)):
                self.task.target = self.U_nom[i]
                t0 = clock()
                self.config.update(q)
                try:
                    v = pink.solve_ik(self.config, [self.task], self.dt, solver=self.solver,
                                      limits=self.limits, barriers=self.barriers,
                                      safety_break=False)
                    outcome = "SOLVED"
                except PinkError as e:  # NoSolutionFound
                    v, outcome = self.zero, f"BRAKE ({type(e).__name__})"
                run.times_ns[i] = clock() - t0
                q = q + v * self.dt
                run.Q[i + 1], run.U[i] = q, v
                run.outcomes[outcome] += 1
                _progress(self.name, i, n, run.times_ns, self.start)
        finally:
            logging.disable(logging.NOTSET)
        self.i = min(self.i + count, n)


def interleave_with_pink(robot: MobileArm, poly: Polytope, q0: np.ndarray, U_nom: np.ndarray,
                         kernels_name: str, solver: str, block: int
                         ) -> tuple[_OursLoop, _PinkLoop]:
    """Our closed loop and pink's, alternating every `block` steps: block = BLOCK keeps each
    warm within its block, block = 1 makes every call start after the other's (both cold)."""
    label = f" (blocks of {block})"
    ours, pink_loop = (_OursLoop(robot, poly, q0, U_nom, kernels_name),
                       _PinkLoop(robot, poly, q0, U_nom, solver, label))
    ours.name += label
    while ours.i < len(U_nom):
        ours.advance(block)
        pink_loop.advance(block)
    return ours, pink_loop


def run_paced(
    robot: MobileArm, polys: Sequence[Polytope], q0: np.ndarray, U_nom: np.ndarray,
    spin: bool = False,
) -> list[np.ndarray]:
    """(n,) ns per `SafetyFilter.filter` call for each closed loop, one loop per safe set of
    `polys`, one call every dt in turn (each loop's calls dt·len(polys) apart): sleeping until
    the next tick, or busy-waiting for it (`spin`)."""
    filters = [SafetyFilter(robot) for _ in polys]
    dt = filters[0].dt
    times = [np.empty(len(U_nom), dtype=np.int64) for _ in polys]
    clock, qs = time.perf_counter_ns, [q0.copy() for _ in polys]
    tick = clock()
    for i, u_p in enumerate(U_nom):
        for j, (f, poly) in enumerate(zip(filters, polys, strict=True)):
            tick += round(dt * 1e9)
            if spin:
                while clock() < tick:
                    pass
            else:
                time.sleep(max(0.0, (tick - clock()) / 1e9))
            t0 = clock()
            res = f.filter(qs[j], u_p, poly)
            times[j][i] = clock() - t0
            qs[j] = qs[j] + res.u * dt
    return times


def time_call(fn: Callable[[np.ndarray], object], Q: np.ndarray) -> np.ndarray:
    """(n,) ns per call of fn(q) over configurations Q."""
    clock = time.perf_counter_ns
    out = np.empty(len(Q), dtype=np.int64)
    gc.collect()
    for i, q in enumerate(Q):
        t0 = clock()
        fn(q)
        out[i] = clock() - t0
    return out


# -- reporting ------------------------------------------------------------------------------------
def stats_us(times_ns: np.ndarray) -> dict[str, float]:
    """median, p90, p99, max in µs."""
    t = times_ns / 1e3
    return {
        "median": float(np.median(t)),
        "p90": float(np.quantile(t, 0.90)),
        "p99": float(np.quantile(t, 0.99)),
        "max": float(t.max()),
    }


def print_table(rows: list[tuple[str, np.ndarray]]) -> None:
    print(f"  {'µs per call':34s} {'median':>9s} {'p90':>9s} {'p99':>9s} {'max':>9s}")
    for name, times in rows:
        s = stats_us(times)
        print(f"  {name:34s} {s['median']:9.1f} {s['p90']:9.1f} {s['p99']:9.1f} {s['max']:9.1f}")


def print_outcomes(run: Run, n: int) -> None:
    parts = [f"{k} {v / n:.1%}" for k, v in sorted(run.outcomes.items(), key=lambda kv: -kv[1])]
    print(f"  {run.name} outcomes: " + ", ".join(parts))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 2)[2],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--steps", type=int, default=10000, help="timed steps (default 10000)")
    parser.add_argument("--warmup", type=int, default=200, help="untimed steps first (200)")
    parser.add_argument("--seed", type=int, default=0, help="scene and trajectory seed (0)")
    parser.add_argument(
        "--compare", choices=["pink"], help="also run pink's barrier IK on the same trajectory"
    )
    parser.add_argument(
        "--pink-solver", default="daqp", help="qpsolvers backend for pink (daqp; or proxqp, ...)"
    )
    parser.add_argument("--cpu", type=int, help="pin the process to this CPU (default: no pin)")
    parser.add_argument(
        "--paced", type=int, default=0, metavar="N",
        help="then N calls one every dt (20 ms), sleeping in between (default 0: skip)",
    )
    parser.add_argument(
        "--kernels", choices=["auto", "c", "numpy", "both"], default="auto",
        help="the filter's kernels: auto (as chosen at import: C if built, or "
        "MOBILE_ARM_KERNELS), c, numpy, or both interleaved in blocks of "
        f"{BLOCK} steps with a step-by-step agreement check (default auto)",
    )
    parser.add_argument(
        "--old", action="store_true",
        help="also run the step as before the polytope kernel (the general path), interleaved, "
        "and print old against new",
    )
    args = parser.parse_args(argv)
    if args.steps < 1 or args.warmup < 0 or args.paced < 0:
        parser.error("--steps must be ≥ 1, --warmup and --paced ≥ 0")
    if args.compare == "pink":
        try:
            import pink  # noqa: F401
        except ImportError:
            parser.error("--compare pink needs pin-pink: pip install 'mobile-arm[bench]'")
    names = _kernel_names(args.kernels)
    missing = [name for name in names if name not in kernels.available()]
    if missing:
        parser.error(f"--kernels {args.kernels}: the C kernels are not built here")
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})

    robot = MobileArm.load()
    rng = np.random.default_rng(args.seed)
    q0 = start_configuration(robot)
    poly = make_polytope(robot, q0, rng)
    dt = SafetyFilter(robot).dt
    n, w = args.warmup + args.steps, args.warmup
    U_nom = nominal_commands(robot, poly, q0, n, dt, rng)
    checker = Checker(robot, poly)

    loops = run_ours(robot, poly, q0, U_nom, names, old=args.old)
    ours = loops[0].run
    kernels.use(names[0])  # the first implementation for every later measurement
    kin = time_call(robot.motion, ours.Q[w:n])
    fk = time_call(robot.positions, ours.Q[w:n])

    f = SafetyFilter(robot)
    print(
        f"bench_filter: {robot.nv}-DOF mobile arm, {len(robot.edge_names)} edge points "
        f"({sum(robot.edge_radii > 0)} with link radius {robot.edge_radii.max():g} m), "
        f"{poly.n_faces}-face polytope, joint limits, wheel-speed limit; dt {dt:g} s, "
        f"γ {f.gamma:g}, margin {f.margin * 1e3:g} mm (inter-tick bound "
        f"{f.tick_margin * 1e3:.2f} mm), QP2 by {f.solver.backend}; seed {args.seed}; "
        f"kernels {' and '.join(names)}"
        + (f" (closed loops interleaved in blocks of {BLOCK} steps)" if len(loops) > 1 else "")
    )
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(
        f"  {args.steps} timed steps after {w} warm-up steps, one process, closed loop; "
        f"load average {load} on {os.cpu_count()} CPUs (other load inflates p99)"
    )
    print_table(
        [(f"{loop.name}: SafetyFilter.filter", loop.run.times_ns[w:]) for loop in loops]
        + [("  of which robot.motion(q)", kin), ("  of which robot.positions(q)", fk)]
    )
    for loop in loops:
        print_outcomes(loop.run, n)
    min_margin = checker.min_margin(ours.Q)  # independent FK at every visited configuration
    print(
        f"  barrier rows kept per step: mean {ours.n_rows.mean():.1f}, max {ours.n_rows.max()} "
        f"of {len(robot.edge_names) * poly.n_faces}; steps with a barrier row at its bound "
        f"{np.mean(ours.n_active > 0):.1%}"
    )
    print(
        f"  min margin over the run {min_margin * 1e3:.3f} mm (independent FK; filter's own "
        f"post-check min {ours.solver_min_next_margin * 1e3:.3f} mm); configurations outside "
        f"the joint limits: {checker.joint_violations(ours.Q)}"
    )
    s = stats_us(ours.times_ns[w:])
    paper = PAPER_MS[0] * 1e3 / s["median"]
    print(f"  paper (CVXGEN) {PAPER_MS[0]:g}–{PAPER_MS[1]:g} ms per step: ours ≥ {paper:.0f}× "
          "faster")

    failures: list[str] = []
    if len(names) > 1:
        failures += compare_kernels(robot, poly, loops[:2], w)
    if args.old:
        failures += compare_old(loops[0], loops[-1], w)
    if min_margin < 0:
        failures.append(f"our run left the safe set (min margin {min_margin:.3g} m)")
    if checker.joint_violations(ours.Q):
        failures.append("our run left the joint limits")
    if ours.outcomes["BRAKE_SOLVER"]:
        failures.append(f"{ours.outcomes['BRAKE_SOLVER']} BRAKE_SOLVER ticks")
    for name, value, target in (("median", s["median"], TARGET_MEDIAN_US),
                                ("p99", s["p99"], TARGET_P99_US)):
        print(f"  {'OK' if value <= target else 'MISSED'}  back to back {name} {value:.1f} µs "
              f"≤ {target:g} µs")
        if value > target:
            failures.append(f"{name} {value:.1f} µs > {target:g} µs")
    if args.paced:
        polys = [poly, general_path(poly)] if args.old else [poly]
        paced, *paced_old = run_paced(robot, polys, ours.Q[n], U_nom[: args.paced])
        spun, *spun_old = run_paced(robot, polys, ours.Q[n], U_nom[: args.paced], spin=True)
        print(f"\npaced: {args.paced} calls, one every {dt * 1e3:g} ms, from the end of the "
              "closed loop" + (", alternating with the old step's" if args.old else ""))
        print_table([
            ("ours, paced (sleep between)", paced),
            ("ours, paced (busy-wait between)", spun),
            ("ours, back to back", ours.times_ns[w:]),
            *[(f"old, paced ({how} between)", t[0])
              for how, t in (("sleep", paced_old), ("busy-wait", spun_old)) if t],
        ])
        if args.old:
            print(f"  paced (sleep) median old / new: "
                  f"{np.median(paced_old[0]) / np.median(paced):.2f}×")
        print("  between paced calls other work runs on the core (other processes, or none and "
              "a clocked-down core), so each call starts with cold caches and predictors; a "
              "busy-wait keeps the core on the loop only if nothing else is scheduled on it "
              "(a dedicated core: --cpu N on an otherwise idle CPU)")
        paced_median = stats_us(paced)["median"]
        print(f"  {'OK' if paced_median <= TARGET_PACED_US else 'MISSED'}  paced (sleep) median "
              f"{paced_median:.1f} µs ≤ {TARGET_PACED_US:g} µs")
        if paced_median > TARGET_PACED_US:
            failures.append(f"paced median {paced_median:.1f} µs > {TARGET_PACED_US:g} µs")

    if args.compare == "pink":
        failures += compare_pink(robot, poly, q0, U_nom, checker, names[0], args.pink_solver, w)

    print()
    for failure in failures:
        print(f"MISSED: {failure}")
    print("FAIL" if failures else "OK")
    return 1 if failures else 0


def _kernel_names(choice: str) -> list[str]:
    """The kernel implementations --kernels asks for, in run order."""
    return {"auto": [kernels.IMPLEMENTATION], "c": ["C"], "numpy": ["numpy"],
            "both": list(kernels.IMPLEMENTATIONS)}[choice]


def compare_kernels(robot: MobileArm, poly: Polytope, loops: list[_OursLoop], w: int
                    ) -> list[str]:
    """Print the second loop's time against the first's, and the agreement of the second's
    kernels with the first's on the first's trajectory (and between the two closed loops);
    return the failures (a status that differs, |Δu| > MAX_KERNEL_DU)."""
    first, second = loops
    ratio = np.median(second.run.times_ns[w:]) / np.median(first.run.times_ns[w:])
    differ, du = replay(robot, poly, first, second.kernels)
    kernels.use(first.kernels)
    loop_differ, loop_du = _agreement(first, second)
    print(f"  {second.name} / {first.name} median {ratio:.2f}×; on {first.name}'s trajectory "
          f"{second.kernels} gives {differ} different statuses, max |Δu| {du:.2e} (need ≤ "
          f"{MAX_KERNEL_DU:g}); the two closed loops: {loop_differ} different statuses, max "
          f"|Δu| {loop_du:.2e}")
    failures = []
    if differ or du > MAX_KERNEL_DU:
        failures.append(f"{second.kernels} kernels differ from {first.kernels}: {differ} "
                        f"statuses, max |Δu| {du:.3g}")
    return failures


def _agreement(a: _OursLoop, b: _OursLoop) -> tuple[int, float]:
    """Two closed loops of the same steps: how many statuses differ, and max |Δu|."""
    differ = sum(x != y for x, y in zip(a.statuses, b.statuses, strict=True))
    return differ, float(np.abs(a.run.U - b.run.U).max())


def compare_old(new: _OursLoop, old: _OursLoop, w: int) -> list[str]:
    """Print the old step's time against the new one's (closed loops interleaved in blocks) and
    their agreement; return the failures (a status that differs, |Δu| > MAX_KERNEL_DU)."""
    s_new, s_old = stats_us(new.run.times_ns[w:]), stats_us(old.run.times_ns[w:])
    differ, du = _agreement(new, old)
    print(f"  old (general path) / new: median {s_old['median']:.1f} / {s_new['median']:.1f} µs "
          f"= {s_old['median'] / s_new['median']:.2f}×, p99 {s_old['p99']:.1f} / "
          f"{s_new['p99']:.1f} µs; the two closed loops: {differ} different statuses, max "
          f"|Δu| {du:.2e} (need ≤ {MAX_KERNEL_DU:g})")
    if differ or du > MAX_KERNEL_DU:
        return [f"the new step differs from the old one: {differ} statuses, max |Δu| {du:.3g}"]
    return []


def compare_pink(robot: MobileArm, poly: Polytope, q0: np.ndarray, U_nom: np.ndarray,
                 checker: Checker, kernels_name: str, solver: str, w: int) -> list[str]:
    """Ours and pink on the same u_p sequence, interleaved: in blocks of BLOCK steps (warm) and
    alternating every step (cold). Prints the times, both ratios of medians and the safety
    comparison; returns the failures."""
    warm = interleave_with_pink(robot, poly, q0, U_nom, kernels_name, solver, BLOCK)
    cold = interleave_with_pink(robot, poly, q0, U_nom, kernels_name, solver, 1)
    kernels.use(kernels_name)
    ours, pink_run = warm[0].run, warm[1].run
    print(f"\ncompare: pink {_pink_version()} barrier IK on the same u_p sequence, the two "
          f"closed loops interleaved in blocks of {BLOCK} steps (warm) and step by step (cold)")
    print_table([(loop.name, loop.run.times_ns[w:]) for loop in (*warm, *cold)])
    print_outcomes(pink_run, len(U_nom))
    ratios = {name: float(np.median(p.run.times_ns[w:]) / np.median(o.run.times_ns[w:]))
              for name, (o, p) in (("warm", warm), ("cold", cold))}
    print(f"  ratio of medians pink/ours: warm {ratios['warm']:.1f}× (need ≥ "
          f"{MIN_SPEEDUP_WARM:g}×), cold {ratios['cold']:.1f}× (need ≥ {MIN_SPEEDUP_COLD:g}×)")
    H_pink, H_ours = checker.barriers(pink_run.Q), checker.barriers(ours.Q)  # (n + 1, k, m)
    # Step i's next configuration is Q[i + 1]; compare per (edge point, face).
    hp, ho = H_pink[1:], H_ours[1:]
    pink_keeps_ours_not = (hp >= 0) & (ho < 0)
    n_bad = int(pink_keeps_ours_not.sum())
    print(
        f"  barrier violations (step × edge point × face, next configuration): "
        f"ours {int((ho < 0).sum())}, pink {int((hp < 0).sum())}, "
        f"ours where pink keeps it {n_bad} "
        f"(in {int(pink_keeps_ours_not.any(axis=(1, 2)).sum())} steps)"
    )
    # Joint limits are barriers too: pink keeps coordinate i inside, ours does not.
    xo, xp = checker.joint_excess(ours.Q[1:]), checker.joint_excess(pink_run.Q[1:])
    n_bad_joint = int(((xp == 0) & (xo > 0)).sum())
    print(
        f"  joint-limit violations (step × joint): ours {int((xo > 0).sum())}, "
        f"pink {int((xp > 0).sum())} (max {xp.max():.3g}), ours where pink keeps it "
        f"{n_bad_joint}; pink min margin {float(H_pink.min()) * 1e3:.3f} mm"
    )
    du = np.abs(ours.U - pink_run.U).max(axis=1)
    dq = np.abs(ours.Q - pink_run.Q).max()
    print(
        f"  agreement: max |q_ours − q_pink| {dq:.2e}, max |u_ours − u_pink| "
        f"{du.max():.2e}, steps with |Δu| > 1e-6: {int((du > 1e-6).sum())}"
    )
    print("  pink's formulation vs ours:")
    for d in warm[1].differences:
        print(f"    - {d}")
    failures = [f"only {ratios[name]:.1f}× faster than pink {name} (need {need:g}×)"
                for name, need in (("warm", MIN_SPEEDUP_WARM), ("cold", MIN_SPEEDUP_COLD))
                if ratios[name] < need]
    if n_bad or n_bad_joint:
        failures.append(f"{n_bad} polytope and {n_bad_joint} joint-limit barrier violations "
                        "where pink kept the barrier")
    for name, need in (("warm", MIN_SPEEDUP_WARM), ("cold", MIN_SPEEDUP_COLD)):
        print(f"  {'OK' if ratios[name] >= need else 'MISSED'}  ≥ {need:g}× pink {name}: "
              f"{ratios[name]:.1f}×")
    return failures


def _pink_version() -> str:
    from importlib.metadata import version

    return version("pin-pink")


if __name__ == "__main__":
    raise SystemExit(main())
