"""The filter's polytope step (the kernels' `QP2`, daqp through its C API, one record per result)
against the general path it replaced, the numpy fallback and quadprog.

`SafetyFilter.filter` takes the step for a `Polytope` and the general path (per-stage kernels,
daqp's Python API) for any other safe set: a subclass of Polytope takes the general path on the
same set, so the two are compared on one problem. The step must give the same result, bit for
bit, on both kernel implementations: statuses, conflicts, commands, rows, margins.
"""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from mobile_arm.config import Config
from mobile_arm.model.robot import MobileArm
from mobile_arm.safety import cbf, kernels, qp
from mobile_arm.safety.cbf import SafetyFilter, Status
from mobile_arm.safety.safe_sets import Polytope
from tests.reference.qp import reference

WIDE = Config(filter=dataclasses.replace(Config().filter, margin=0.02))  # conflicts occur


class GeneralPath(Polytope):
    """The same polytope, taken by `SafetyFilter.filter`'s general path."""


def general(S: Polytope) -> GeneralPath:
    """S itself (its arrays, not renormalised) as a GeneralPath."""
    g = object.__new__(GeneralPath)
    for f in dataclasses.fields(S):
        object.__setattr__(g, f.name, getattr(S, f.name))
    return g


def problems(robot: MobileArm, rng: np.random.Generator, n: int):
    """(q, u_p, polytope): random configurations (some at a joint limit, some outside one),
    polytopes with faces at the eroded edge points (some within the margin, some cutting a
    point off) and nominal commands up to 3× the velocity limits."""
    for _ in range(n):
        q = robot.random_configuration(rng, base_range=0.5)
        if rng.random() < 0.2:
            i = rng.integers(robot.nv)
            q[i] = robot.upper[i] + rng.uniform(-0.02, 0.001)
        P, r = robot.edge_points(q), robot.edge_radii
        A = rng.normal(size=(14, 3))
        A = np.vstack([np.eye(3), -np.eye(3), A / np.linalg.norm(A, axis=1, keepdims=True)])
        slack = np.where(rng.random(20) < 0.08, rng.uniform(-0.003, 0.04, 20),
                         rng.exponential(0.3, 20))
        b = np.max(P @ A.T + r[:, None], axis=0) + slack
        yield q, rng.normal(size=robot.nv) * robot.velocity_limit * rng.uniform(0, 3), \
            Polytope(A, b)


def outcome(res: cbf.FilterResult) -> dict:
    rows = None if res.rows is None else (res.rows.C, res.rows.d, res.rows.flat)
    return dict(u=res.u, status=res.status, conflict=res.conflict, n_rows=res.n_rows,
                solver=res.solver, note=res.solver_note, active=res.active, rows=rows,
                barriers=res.barriers, next_barriers=res.next_barriers)


def assert_identical(a: dict, b: dict, what: str, atol: float = 0.0) -> None:
    """The same outcome; arrays within atol (0: the same bits)."""
    for key in a:
        x, y = a[key], b[key]
        if key == "rows":
            assert (x is None) == (y is None), (what, key)
            for p, q in zip(x or (), y or (), strict=True):
                np.testing.assert_allclose(p, q, rtol=0, atol=atol, err_msg=f"{what}: {key}")
        elif isinstance(x, np.ndarray):
            np.testing.assert_allclose(x, y, rtol=0, atol=atol, err_msg=f"{what}: {key}")
        else:
            assert x == y, (what, key, x, y)


@pytest.fixture(params=kernels.IMPLEMENTATIONS)
def implementation(request: pytest.FixtureRequest):
    if request.param not in kernels.available():
        pytest.skip("the C kernels are not built here")
    before = kernels.IMPLEMENTATION
    kernels.use(request.param)
    yield request.param
    kernels.use(before)


def test_the_step_is_the_general_path_bit_for_bit(robot: MobileArm, implementation: str
                                                  ) -> None:
    f = SafetyFilter(robot, config=WIDE)
    seen: dict[str, int] = {}
    for i, (q, u_p, S) in enumerate(problems(robot, np.random.default_rng(5), 1500)):
        got = outcome(f.filter(q, u_p, S))
        want = outcome(f.filter(q, u_p, general(S)))
        assert_identical(got, want, f"problem {i} on {implementation}")
        branch = got["status"].name + next(
            (f" ({why})" for why in BRANCHES if why in (got["conflict"] or "")), "")
        seen[branch] = seen.get(branch, 0) + 1
    # every branch of the step was taken: both answers and every brake but the post-check's
    assert len(seen) == 7 and min(seen.values()) >= 10, seen  # NOMINAL, FILTERED, 5 brakes


BRANCHES = ("outside its limits", "is outside (", "must move back", "no joint moves it",
            "cannot all hold")


def test_the_post_check_brakes_as_the_general_path(robot: MobileArm, implementation: str,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """FK at q + u dt made to see the base 0.3 m off (in both paths): the post-check brakes."""
    f = SafetyFilter(robot, config=WIDE)
    cases = list(problems(robot, np.random.default_rng(12), 300))  # (on the true FK)
    shift = np.zeros(robot.nv)
    shift[robot.index("base_x")] = 0.3
    update = robot.update_positions
    monkeypatch.setattr(f, "_update_positions", lambda q: update(q + shift))
    braked = 0
    for i, (q, u_p, S) in enumerate(cases):
        got = outcome(f.filter(q, u_p, S))
        assert_identical(got, outcome(f.filter(q, u_p, general(S))), f"problem {i}")
        braked += got["status"] == Status.BRAKE_POSTCHECK
        if got["status"] == Status.BRAKE_POSTCHECK:
            assert "would leave the set at q + u dt" in got["conflict"]
            assert got["next_barriers"].min() < 0 and not got["u"].any()
    assert braked > 50


@pytest.mark.parametrize("core", ["Sandybridge", "SkylakeX", "Haswell"])
def test_every_blas_kernel_gives_the_same_bits(core: str) -> None:
    """The bit-for-bit test above in a Python whose OpenBLAS runs the kernels of `core`
    (ignored by another BLAS; a CPU without the core's instructions gets OpenBLAS's fallback):
    both paths compute the edge points by the kernels' `edge_points` arithmetic, never by a
    BLAS product whose rounding depends on the machine."""
    env = dict(os.environ, OPENBLAS_CORETYPE=core, PYTHONPATH=str(Path(__file__).parents[2]))
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-x",
         f"{__file__}::test_the_step_is_the_general_path_bit_for_bit"],
        capture_output=True, text=True, env=env, timeout=600, cwd=Path(__file__).parents[2])
    assert run.returncode == 0, run.stdout[-3000:]


def test_both_paths_place_the_edge_points_by_the_kernel(robot: MobileArm, implementation: str
                                                        ) -> None:
    """QP2's edge points (the record's P, P_next) are `kernels.edge_points` of the joint
    placements, bit for bit, and the general path's are the same (its barriers)."""
    f = SafetyFilter(robot)
    S = Polytope.from_box(np.full(3, -100.0), np.full(3, 100.0))
    rng = np.random.default_rng(11)
    k = len(robot.edge_names)
    for _ in range(200):
        q = robot.random_configuration(rng, base_range=2.0)
        res = f.filter(q, np.zeros(robot.nv), S)
        robot.update_positions(q)
        P = np.empty((k, 3))
        kernels.edge_points(robot.placements, robot.edge_parents, robot.edge_offsets, P)
        np.testing.assert_array_equal(res._given_sets().P, P)
        np.testing.assert_array_equal(res._given_sets().P_next, P)  # u = 0
        np.testing.assert_array_equal(f.filter(q, np.zeros(robot.nv), general(S)).barriers,
                                      S.barrier_values(P, robot.edge_radii))
        np.testing.assert_allclose(P, robot.positions(q), rtol=0, atol=1e-15)


def test_the_c_step_and_the_numpy_step_agree(robot: MobileArm) -> None:
    """The same statuses, conflicts and kept rows; values within 1e-12 (the two kernels sum a
    row's reach and norm in different orders, so of two rows that tie to the last bit, e.g.
    two corners of the camera box at one face, a conflict may name either)."""
    if "C" not in kernels.available():
        pytest.skip("the C kernels are not built here")
    before = kernels.IMPLEMENTATION
    try:
        results = {}
        for name in kernels.IMPLEMENTATIONS:
            kernels.use(name)
            f = SafetyFilter(robot, config=WIDE)
            results[name] = [outcome(f.filter(*p))
                             for p in problems(robot, np.random.default_rng(6), 800)]
    finally:
        kernels.use(before)
    for i, (c, n) in enumerate(zip(results["C"], results["numpy"], strict=True)):
        for res in (c, n):
            res["conflict"] = re.sub(r"edge point \S+ /", "edge point /", res["conflict"] or "")
        assert_identical(c, n, f"problem {i}", atol=1e-12)


def test_the_step_answers_quadprogs_optimum(robot: MobileArm) -> None:
    f = SafetyFilter(robot, config=WIDE)
    filtered = 0
    for q, u_p, S in problems(robot, np.random.default_rng(7), 1500):
        res = f.filter(q, u_p, S)
        if res.status not in (Status.NOMINAL, Status.FILTERED):
            continue
        ref, why = reference(robot, f, q, u_p, S)
        assert ref is not None, why
        np.testing.assert_allclose(res.u, ref, atol=1e-6, rtol=0)
        if res.status == Status.NOMINAL:
            np.testing.assert_array_equal(res.u, u_p)
        filtered += res.status == Status.FILTERED
        assert res.solver == ("daqp" if res.status == Status.FILTERED else "")
    assert filtered > 300


def test_a_qp_daqps_c_api_leaves_goes_to_the_solver(robot: MobileArm,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """An answer of daqp's C API that fails the step's check (here: every one, the tolerance
    below 0) is the solver's to give, with its fallbacks: the same answers."""
    rng = np.random.default_rng(8)
    cases = list(problems(robot, rng, 300))
    want = [outcome(SafetyFilter(robot, config=WIDE).filter(*c)) for c in cases]
    monkeypatch.setattr(cbf, "FEASIBLE_TOL", -1.0)
    f = SafetyFilter(robot, config=WIDE)
    for i, (c, w) in enumerate(zip(cases, want, strict=True)):
        assert_identical(outcome(f.filter(*c)), w, f"problem {i}")


def test_daqps_c_api_is_used_only_for_the_release_it_mirrors(monkeypatch: pytest.MonkeyPatch
                                                            ) -> None:
    if "C" not in kernels.available():
        pytest.skip("the C kernels are not built here: no C API is used")
    qp.daqp_c_api.cache_clear()
    try:
        monkeypatch.setattr(qp.metadata, "version", lambda name: qp.DAQP_C_ABI[0])
        assert qp.daqp_c_api() is not None  # the release mirrored (installed here)
        for other in ("0.12.0", "0.11.1", "0.10.3"):  # a patch release may move a field too
            monkeypatch.setattr(qp.metadata, "version", lambda name, v=other: v)
            qp.daqp_c_api.cache_clear()
            assert qp.daqp_c_api() is None
    finally:
        monkeypatch.undo()
        qp.daqp_c_api.cache_clear()


def test_daqps_c_api_is_used_only_if_it_answers_as_its_python_api(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The self-test at first use: one QP through the structs `_kernels.c` mirrors and through
    daqp's Python API; a C API that answers otherwise (a moved field) is not used."""
    if "C" not in kernels.available():
        pytest.skip("the C kernels are not built here")
    c_kernels = kernels.module("C")
    solve = c_kernels._daqp_solve
    H, f, A, upper, lower = qp._abi_test_qp()
    x = np.zeros(2)
    assert solve(qp.daqp_c_api(), H, f, A, upper, lower, x) == qp.OPTIMAL
    np.testing.assert_allclose(x, [0.8, 0.35], rtol=0, atol=1e-12)  # the known optimum

    def off_by(dx: float, flag: int):
        def wrong(*args: np.ndarray) -> int:
            code = solve(*args)
            args[-1][0] += dx
            return flag if code == qp.OPTIMAL else code
        return wrong

    try:
        for dx, flag in ((1e-9, qp.OPTIMAL), (0.0, qp.INFEASIBLE)):
            monkeypatch.setattr(c_kernels, "_daqp_solve", off_by(dx, flag))
            qp.daqp_c_api.cache_clear()
            assert qp.daqp_c_api() is None, (dx, flag)
        monkeypatch.setattr(c_kernels, "_daqp_solve", off_by(0.0, qp.OPTIMAL))
        qp.daqp_c_api.cache_clear()
        assert qp.daqp_c_api() is not None
    finally:
        monkeypatch.undo()
        qp.daqp_c_api.cache_clear()


def test_a_proxqp_filter_never_calls_daqp(robot: MobileArm) -> None:
    config = dataclasses.replace(WIDE, filter=dataclasses.replace(WIDE.filter, solver="proxqp"))
    f = SafetyFilter(robot, config=config)
    solvers = {f.filter(*p).solver for p in problems(robot, np.random.default_rng(9), 200)}
    assert solvers == {"", "proxqp"}


def test_results_outlive_the_next_step(robot: MobileArm) -> None:
    """A result's record is its own: the next step (same buffers) changes nothing in it."""
    f = SafetyFilter(robot, config=WIDE)
    cases = list(problems(robot, np.random.default_rng(10), 60))
    first = [f.filter(*c) for c in cases]
    again = [outcome(f.filter(*c)) for c in cases]
    for i, (a, b) in enumerate(zip(first, again, strict=True)):
        assert_identical(outcome(a), b, f"problem {i}")


def test_bad_input_is_refused_as_before(robot: MobileArm) -> None:
    f = SafetyFilter(robot)
    S = Polytope.from_box(np.array([-5.0, -5.0, -1.0]), np.array([5.0, 5.0, 3.0]))
    q, u = robot.neutral(), np.zeros(robot.nv)
    assert f.filter(list(q), list(u), S).status == Status.NOMINAL  # converted, as before
    for bad_q, bad_u, match in ((q[:-1], u, "q must have shape"), (q, u[:-1], "u_nominal"),
                                (np.r_[q[:-1], np.nan], u, "finite"),
                                (q, np.r_[u[:-1], 1e9], "exceeds")):
        with pytest.raises(ValueError, match=match):
            f.filter(bad_q, bad_u, S)


def test_qp2_checks_its_buffers(robot: MobileArm, implementation: str) -> None:
    f = SafetyFilter(robot)
    S = Polytope.from_box(np.array([-5.0, -5.0, -1.0]), np.array([5.0, 5.0, 3.0]))
    step = f._buffers(S.n_faces).qp2
    with pytest.raises(ValueError, match="no step before it"):
        step.finish()
    q, u = robot.neutral(), np.zeros(robot.nv)
    for bad_q, bad_u in ((q[:-1], u), (q.astype(np.float32), u), (q, np.full(robot.nv, np.inf)),
                         (list(q), u)):
        assert step.run(bad_q, bad_u, S.A, S.b) == (kernels.BAD_INPUT, None)
    code, record = step.run(q, u, S.A, S.b)
    assert code == kernels.NOMINAL and isinstance(record, bytearray)
    with pytest.raises(ValueError, match=r"QP2\.run: shapes"):  # 7 faces for a 6-face buffer
        step.run(q, u, np.vstack([S.A, S.A[:1]]), np.r_[S.b, S.b[:1]])
    with pytest.raises(ValueError, match=r"QP2\.run: shapes"):  # A (m, 2)
        step.run(q, u, np.ascontiguousarray(S.A[:, :2]), S.b)
    with pytest.raises(ValueError, match="C-contiguous"):
        step.run(q, u, np.asfortranarray(S.A), S.b)
    with pytest.raises(ValueError, match="no step before it"):  # a failed run leaves no step
        step.finish()
    with pytest.raises(ValueError, match="QP2: shapes"):
        kernels.QP2(*_qp2_arguments(f, S.n_faces, flat=np.zeros(3, dtype=np.int64)))
    with pytest.raises(ValueError, match="must be callable"):
        kernels.QP2(*_qp2_arguments(f, S.n_faces, update_motion=None))


def test_an_fk_error_reaches_the_caller(robot: MobileArm, implementation: str,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    f = SafetyFilter(robot)

    def broken(q: np.ndarray) -> None:
        raise RuntimeError("FK failed")

    monkeypatch.setattr(f, "_update_positions", broken)
    S = Polytope.from_box(np.array([-5.0, -5.0, -1.0]), np.array([5.0, 5.0, 3.0]))
    with pytest.raises(RuntimeError, match="FK failed"):
        f.filter(robot.neutral(), np.zeros(robot.nv), S)


def _qp2_arguments(f: SafetyFilter, n_faces: int, **replace: object) -> list:
    """QP2's arguments as `SafetyFilter` passes them, some replaced by name."""
    robot, nv, k = f.robot, f.robot.nv, len(f.robot.edge_names)
    pairs, w = k * n_faces, len(f._wheel_up)
    named = dict(
        placements=robot.placements, Jt=robot.jacobian_columns, parents=robot.edge_parents,
        offsets=robot.edge_offsets, eroded=f._eroded, radii=robot.edge_radii, reach=f._reach_h,
        support=f._support, v_max=f.v_max, g_lo=f._g_lo, g_hi=f._g_hi, limit=f._max_nominal,
        W=f._wheels, w_up=f._wheel_up, q=np.zeros(nv), u_p=np.zeros(nv), u=np.zeros(nv),
        q_next=np.zeros(nv), P=np.zeros((k, 3)), P_next=np.zeros((k, 3)), h=np.zeros(pairs),
        cand=np.zeros((pairs, nv)), flat=np.zeros(pairs, dtype=np.int64),
        rows=np.zeros((pairs + w, nv)), upper=np.zeros(nv + pairs + w),
        lower=np.zeros(nv + pairs + w), gamma=f.gamma, joint_gamma=f.joint_gamma, slack=1e-9,
        noise=1e-12, dt=f.dt, yaw_index=2, locked_yaw=0.0, feasible_tol=1e-9, primal_tol=1e-9,
        update_motion=robot.update_motion, update_positions=robot.update_positions, daqp=None)
    named.update(replace)
    return list(named.values())


QP2_FUZZ = textwrap.dedent("""
    import os
    import numpy as np
    from mobile_arm.model.robot import MobileArm
    from mobile_arm.safety import kernels
    from mobile_arm.safety.cbf import ROW_NOISE, SafetyFilter
    from mobile_arm.safety.qp import daqp_c_api
    from mobile_arm.safety.safe_sets import Polytope
    kernels.use(os.environ["KERNELS"])
    robot = MobileArm.load()
    f = SafetyFilter(robot)
    rng = np.random.default_rng(7)
    PAD = 8
    def padded(shape, dtype=float):
        n = int(np.prod(shape))
        big = np.full(n + 2 * PAD, np.nan if dtype is float else -7).astype(dtype)
        return big, big[PAD:PAD + n].reshape(shape)
    def intact(big):
        g = np.concatenate((big[:PAD], big[-PAD:]))
        return bool(np.isnan(g).all()) if big.dtype == float else bool((g == -7).all())
    nv, k = robot.nv, len(robot.edge_names)
    compared = 0
    for m in (1, 6, 20):
        pairs, w = k * m, len(f._wheel_up)
        shapes = dict(q=(nv,), u_p=(nv,), u=(nv,), q_next=(nv,), P=(k, 3), P_next=(k, 3),
                      h=(pairs,), cand=(pairs, nv), flat=(pairs,), rows=(pairs + w, nv),
                      upper=(nv + pairs + w,), lower=(nv + pairs + w,))
        bufs = {n: padded(s, np.int64 if n == "flat" else float) for n, s in shapes.items()}
        bufs["lower"][1][:] = -1e30
        step = kernels.QP2(
            robot.placements, robot.jacobian_columns, robot.edge_parents, robot.edge_offsets,
            f._eroded, robot.edge_radii, f._reach_h, f._support, f.v_max, f._g_lo, f._g_hi,
            f._max_nominal, f._wheels, f._wheel_up, *(b[1] for b in bufs.values()), f.gamma,
            f.joint_gamma, f._joint_slack, ROW_NOISE, f.dt, robot.index("base_yaw"),
            robot.locked_yaw, 1e-9, 1e-9, robot.update_motion, robot.update_positions,
            daqp_c_api())
        for it in range(300):
            q = robot.random_configuration(rng, base_range=0.5)
            P = robot.edge_points(q)
            A = rng.normal(size=(m, 3))
            A /= np.linalg.norm(A, axis=1, keepdims=True)
            if m >= 6:
                A[:6] = np.vstack([np.eye(3), -np.eye(3)])
            b = (P @ A.T + robot.edge_radii[:, None]).max(axis=0) + rng.uniform(-0.01, 0.1, m)
            u_p = rng.normal(size=nv) * robot.velocity_limit * 2
            code, record = step.run(q, u_p, np.ascontiguousarray(A), b)
            if code == kernels.CALLER_QP:  # the filter's solver, then finish
                r = step.info()[1]
                sol = f.solver.project_stacked(bufs["u_p"][1], bufs["rows"][1][:r],
                                               bufs["upper"][1][:nv + r],
                                               bufs["lower"][1][:nv + r], nv)
                if sol.status != "optimal":
                    continue
                bufs["u"][1][:] = sol.x
                bufs["q_next"][1][:] = sol.x * f.dt + bufs["q"][1]
                record = step.finish()
            assert all(intact(big) for big, _ in bufs.values()), (m, it, code)
            if record is not None:
                try:
                    S = Polytope(A, b)
                except ValueError:
                    continue  # unbounded: the step does not need it bounded, the filter does
                want = f.filter(q, u_p, S)
                got = np.frombuffer(record, count=nv)
                assert np.abs(got - want.u).max() <= 1e-9, (m, it)
                compared += 1
    assert compared > 200, compared
    print("qp2 fuzz ok", compared)
""")


@pytest.mark.parametrize("name", kernels.IMPLEMENTATIONS)
def test_qp2_never_touches_memory_outside_its_buffers(name: str) -> None:
    """Guard-padded buffers (NaN or −7 either side) through 900 steps of 1, 6 and 20 faces, in
    a subprocess (a crash is a failed test): the guards stay, the answers are the filter's."""
    if name not in kernels.available():
        pytest.skip("the C kernels are not built here")
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).parents[2]), KERNELS=name)
    run = subprocess.run([sys.executable, "-c", QP2_FUZZ], capture_output=True, text=True,
                         env=env, timeout=300)
    assert run.returncode == 0 and "qp2 fuzz ok" in run.stdout, (run.returncode,
                                                                  run.stderr[-2000:])


QP2_MISUSE = textwrap.dedent("""
    import os
    import numpy as np
    from mobile_arm.model.robot import MobileArm
    from mobile_arm.safety import cbf, kernels
    from mobile_arm.safety.safe_sets import Polytope
    kernels.use(os.environ["KERNELS"])
    QP2 = kernels.QP2

    def refused(what, call):
        try:
            call()
        except RuntimeError as e:
            print(what, "refused:", e, flush=True)
        else:
            print(what, "ran", flush=True)

    bare = QP2.__new__(QP2)  # never initialised
    refused("bare run", lambda: bare.run(np.zeros(0), np.zeros(0), np.eye(3), np.ones(3)))
    refused("bare finish", bare.finish)
    robot = MobileArm.load()
    arguments = []
    kernels.QP2 = lambda *a: (arguments.extend(a), QP2(*a))[1]
    f = cbf.SafetyFilter(robot)
    S = Polytope.from_box(np.full(3, -5.0), np.full(3, 5.0))
    q, u = robot.neutral(), np.zeros(robot.nv)
    print("first", f.filter(q, u, S).status.name, flush=True)
    step = f._last.qp2
    bad = {"format": [np.zeros(3)] * 26 + arguments[26:],  # parents of floats
           "shapes": arguments[:22] + [np.zeros(3, dtype=np.int64)] + arguments[23:]}
    for why, args in bad.items():
        try:
            step.__init__(*args)
        except ValueError as e:
            print(why, "init failed:", e, flush=True)
        refused(why + " run", lambda: f.filter(q, u, S))
        refused(why + " finish", step.finish)
    step.__init__(*arguments)
    print("again", f.filter(q, u, S).status.name, flush=True)
""")


@pytest.mark.parametrize("name", kernels.IMPLEMENTATIONS)
def test_a_qp2_never_initialised_or_whose_init_failed_refuses_to_run(name: str) -> None:
    """In a subprocess (a crash is a failed test): a QP2 made without __init__, or whose
    re-__init__ failed (at the buffers' formats, at their shapes), raises RuntimeError from
    run and finish, never reads the buffers it let go; a successful __init__ restores it."""
    if name not in kernels.available():
        pytest.skip("the C kernels are not built here")
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).parents[2]), KERNELS=name)
    run = subprocess.run([sys.executable, "-c", QP2_MISUSE], capture_output=True, text=True,
                         env=env, timeout=120)
    assert run.returncode == 0, (run.returncode, run.stdout, run.stderr[-2000:])
    lines = run.stdout.splitlines()
    not_ready = "this QP2 is not initialised (its __init__ did not complete)"
    assert lines[0] == f"bare run refused: QP2.run: {not_ready}"
    assert lines[1] == f"bare finish refused: QP2.finish: {not_ready}"
    assert lines[2] == "first NOMINAL" and lines[-1] == "again NOMINAL"
    assert lines[3] == "format init failed: parents: need int64 items, got format d"
    assert lines[6] == "shapes init failed: kernel: QP2: shapes"
    for i, why in ((4, "format"), (7, "shapes")):
        assert lines[i] == f"{why} run refused: QP2.run: {not_ready}"
        assert lines[i + 1] == f"{why} finish refused: QP2.finish: {not_ready}"
    assert len(lines) == 10
