"""Adversarial review of the safety filter's kernels (safety/_kernels.c and its numpy fallback,
each kernel test on both) and their callers (`SafetyFilter`, `Polytope`, `QP2Solver`), from the
documented maths, with independent numpy and quadprog references.

Regressions (each fails on the first version of the kernels and passed on the numpy code
where the numpy code had the API):

- a `Polytope` whose normals A were given Fortran-ordered (a transpose, `np.asfortranarray`)
  keeps that layout, and the kernels refuse it: `barrier_values`, `cbf_rows` and so
  `SafetyFilter.filter` raised ValueError on a valid safe set;
- `Polytope.cbf_rows` raised ValueError for a strided (non-contiguous) array of pair indices;
- `violation(..., clip=True)` clips with fmin/fmax, which drop NaN: a NaN answer of a QP
  backend was clipped to its bound and accepted as "optimal" (the numpy code rejected it and
  fell back to the other backend), and NaN bounds were ignored, against the kernel's "NaN if
  any value is NaN";
- `inputs_ok` tests |u_i| ≤ 1000·v_max,i only, so on a joint without a velocity limit
  (Pinocchio's inf, e.g. a limitless continuous joint) an infinite nominal command passed the
  input check (the numpy code raised ValueError) and was filtered into a command;
- `stack` multiplies the number of points by the caller's face count unchecked: a huge count
  wraps around (signed overflow, undefined behaviour in C) and passes the shape check (the
  count now comes from h's shape);
- the kernels check only item counts, so arrays of the right size but the wrong shape (J in
  place of Jᵀ, a transposed output) were used as if laid out right.

The rest are strong checks that pass: a fuzz of every kernel in a subprocess (a crash is a
failed test) with guard-padded buffers (out-of-bounds writes change the guards, out-of-bounds
reads pull NaN guards into the outputs), empty sizes, and filter results that neither alias
the filter's buffers nor are disturbed by a second filter on the same robot.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import quadprog

from mobile_arm.config import Config
from mobile_arm.model.robot import MobileArm
from mobile_arm.safety import cbf, kernels, qp
from mobile_arm.safety.cbf import SafetyFilter, Status
from mobile_arm.safety.qp import NO_BOUND, QP2Solver
from mobile_arm.safety.safe_sets import Polytope

ROOT = Path(__file__).resolve().parents[2]
WIDE = Config(filter=dataclasses.replace(Config().filter, margin=0.02))


@pytest.fixture(scope="module")
def robot() -> MobileArm:
    return MobileArm.load()


@pytest.fixture(params=kernels.IMPLEMENTATIONS)
def K(request: pytest.FixtureRequest) -> ModuleType:
    """Each kernel implementation (C skipped, and said, where it was not built)."""
    if request.param not in kernels.available():
        pytest.skip("the C kernels are not built here")
    return kernels.module(request.param)


def _box_around(robot: MobileArm, q: np.ndarray, rng: np.random.Generator, extra: int = 6,
                slack: tuple[float, float] = (0.021, 0.08)) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals A (C-ordered) and offsets b of a polytope holding every edge-point ball at q
    with a random slack per face."""
    P, r = robot.edge_points(q), robot.edge_radii
    A = rng.normal(size=(extra, 3))
    A = np.vstack([np.eye(3), -np.eye(3), A / np.linalg.norm(A, axis=1, keepdims=True)])
    b = (P @ A.T + r[:, None]).max(axis=0) + rng.uniform(*slack, len(A))
    return A, b


def _barriers_reference(A, b, P, radii) -> np.ndarray:
    return b[None, :] - radii[:, None] - np.einsum("jd,kd->kj", A, P)


def _rows_reference(A, P, J, flat) -> np.ndarray:
    """a_j · (J_lin + J_ang × p_k): the normal speed of point k through face j per joint."""
    m = len(A)
    k, j = np.divmod(flat, m)
    velocity = J[None, :3, :] + np.cross(J[None, 3:, :], P[k][:, :, None], axis=1)
    return np.einsum("nd,ndv->nv", A[j], velocity)


# -- layouts the Python callers must accept ---------------------------------------------------
def test_polytope_with_fortran_ordered_normals_is_a_valid_safe_set(robot: MobileArm) -> None:
    rng = np.random.default_rng(3)
    f = SafetyFilter(robot, config=WIDE)
    for _ in range(5):
        q = robot.random_configuration(rng, base_range=0.3)
        A, b = _box_around(robot, q, rng)
        S_c, S_f = Polytope(A, b), Polytope(np.asfortranarray(A), b)
        P = robot.edge_points(q)
        np.testing.assert_allclose(S_f.barrier_values(P, robot.edge_radii),
                                   _barriers_reference(S_c.A, S_c.b, P, robot.edge_radii),
                                   rtol=0, atol=1e-13)
        J = np.asarray(robot.motion(q)[1]).copy()
        flat = np.arange(len(P) * len(b))
        np.testing.assert_allclose(S_f.cbf_rows(P, J, flat), _rows_reference(S_c.A, P, J, flat),
                                   rtol=0, atol=1e-13)
        u_p = rng.uniform(-1.5, 1.5, robot.nv) * robot.velocity_limit
        want, got = f.filter(q, u_p, S_c), f.filter(q, u_p, S_f)
        assert got.status == want.status and got.conflict == want.conflict
        np.testing.assert_allclose(got.u, want.u, rtol=0, atol=1e-12)


def test_cbf_rows_take_strided_pair_indices(robot: MobileArm) -> None:
    rng = np.random.default_rng(4)
    q = robot.random_configuration(rng, base_range=0.3)
    A, b = _box_around(robot, q, rng)
    S = Polytope(A, b)
    P = robot.edge_points(q)
    J = np.asarray(robot.motion(q)[1]).copy()
    pairs = np.arange(len(P) * len(b), dtype=np.int64)
    for flat in (pairs[::3], pairs[::-2], np.stack([pairs, pairs])[:, 5:40][1]):
        np.testing.assert_allclose(S.cbf_rows(P, J, flat), _rows_reference(S.A, P, J, flat),
                                   rtol=0, atol=1e-13)
    # Points, radii and Jacobians in any layout or float type give the same values.
    P_f = np.asfortranarray(P)
    np.testing.assert_allclose(S.barrier_values(P_f, robot.edge_radii[::-1][::-1]),
                               _barriers_reference(S.A, S.b, P, robot.edge_radii), atol=1e-13)
    np.testing.assert_allclose(S.cbf_rows(P_f, np.asfortranarray(J), pairs[:30]),
                               _rows_reference(S.A, P, J, pairs[:30]), atol=1e-13)


# -- NaN must never pass a check ---------------------------------------------------------------
def _qp_case():
    """min ‖x − t‖² s.t. x_0 ≤ 0.5, |x| ≤ 1: optimum (0.5, 0.2, 0)."""
    C = np.array([[1.0, 0.0, 0.0]])
    upper = np.array([1.0, 1.0, 1.0, 0.5])
    lower = np.array([-1.0, -1.0, -1.0, -NO_BOUND])
    return np.array([0.9, 0.2, 0.0]), C, upper, lower


def test_violation_is_nan_when_any_value_is_nan(K: ModuleType) -> None:
    _, C, upper, lower = _qp_case()
    for clip in (False, True):
        x = np.array([0.0, np.nan, 0.0])
        assert np.isnan(K.violation(C, upper, lower, x, clip)), clip
    x = np.zeros(3)
    for bounds, i in ((upper, 3), (upper, 1), (lower, 0)):
        bad = bounds.copy()
        bad[i] = np.nan
        args = (bad, lower) if bounds is upper else (upper, bad)
        assert np.isnan(K.violation(C, *args, x, False)), (i, bounds is upper)


def test_a_nan_answer_of_a_backend_is_rejected_not_clipped(monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    t, C, upper, lower = _qp_case()
    monkeypatch.setitem(qp._SOLVE, "daqp", lambda *a: (np.array([0.5, np.nan, 0.0]), ""))
    sol = QP2Solver("daqp").project_stacked(t, C, upper, lower, 3)
    assert sol.status == "optimal"
    np.testing.assert_allclose(sol.x, [0.5, 0.2, 0.0], atol=1e-9)
    assert sol.solver == "proxqp" and "daqp" in sol.note, sol


def test_filter_does_not_return_a_clipped_nan_answer(robot: MobileArm,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """A backend fault (one NaN coordinate reported as optimal) must hand the QP to the other
    backend: the filter's command stays the optimum. Clipped, the NaN joint ran at its velocity
    bound (|Δu| up to 1.45 rad/s), as FILTERED. (The fault is injected into daqp's Python
    route: without daqp's C API the polytope step hands every QP to it.)"""
    rng = np.random.default_rng(11)
    monkeypatch.setattr(cbf, "daqp_c_api", lambda: None)
    f = SafetyFilter(robot, config=WIDE)
    real = qp._SOLVE["daqp"]
    checked = 0
    while checked < 2:
        q = robot.random_configuration(rng, base_range=0.3)
        S = Polytope(*_box_around(robot, q, rng, slack=(0.0205, 0.03)))
        u_p = rng.uniform(-2, 2, robot.nv) * robot.velocity_limit
        want = f.filter(q, u_p, S)
        if want.status != Status.FILTERED:
            continue
        checked += 1
        for i in range(robot.nv):

            def broken(*args, i=i):
                x, why = real(*args)
                x = x.copy()
                x[i] = np.nan
                return x, why

            with monkeypatch.context() as mp:
                mp.setitem(qp._SOLVE, "daqp", broken)
                got = f.filter(q, u_p, S)
            assert got.status == Status.FILTERED, (i, got.status, got.conflict)
            assert got.solver == "proxqp" and "daqp" in got.solver_note, (i, got.solver)
            np.testing.assert_allclose(got.u, want.u, rtol=0, atol=1e-7, err_msg=f"joint {i}")


def test_infinite_nominal_is_refused_on_a_joint_without_velocity_limit() -> None:
    full = MobileArm.load()
    model = full.model
    v = model.velocityLimit.copy()
    j6 = full.index("joint6")
    v[j6] = np.inf  # Pinocchio's value for a joint with no velocity limit
    model.velocityLimit = v
    names = [n for n in full.edge_names if not n.startswith(("tool", "J6"))]  # j6 moves none
    robot = MobileArm(model, full.config, edge_frames=names, edge_radii=np.zeros(len(names)))
    f = SafetyFilter(robot)
    assert np.isfinite(f.margin)
    q = robot.neutral()
    P = robot.edge_points(q)
    S = Polytope.from_box(P.min(axis=0) - 0.2, P.max(axis=0) + 0.2)
    for bad in (np.inf, -np.inf, np.nan):
        u = np.zeros(robot.nv)
        u[j6] = bad
        # The input check itself (`filter` runs it first; accepted, an infinite target then
        # keeps the QP backends busy for ~45 s before a "FILTERED" answer).
        with pytest.raises(ValueError, match="u_nominal"):
            f._check_input(q, u)
    u = np.zeros(robot.nv)
    u[j6] = np.nan
    with pytest.raises(ValueError, match="u_nominal"):
        f.filter(q, u, S)


# -- wrong sizes and shapes are refused ----------------------------------------------------------
def test_stack_has_no_face_count_to_overflow(K: ModuleType) -> None:
    """Regression (first version): `stack` took the face count m as an argument and multiplied
    it by the number of points unchecked, so m = 2⁶² + 1 wrapped k·m around to h.size and
    passed the shape check. m now comes from h's shape (k·m = h.size): a pair beyond h is
    refused, whatever the caller passes."""
    k, nv = 4, 3
    h = np.full((k, 1), -1.0)
    rows, upper, W, w_up = np.zeros((k, nv)), np.zeros(k), np.zeros((3, 0)), np.zeros(0)
    flat = np.array([0, 1, 2, 2**62 + 1], dtype=np.int64)
    with pytest.raises(ValueError, match="out of range"):
        K.stack(np.ones((k, nv)), flat, h, np.ones((k, nv)), np.ones(nv), rows, upper, W, w_up,
                gamma=10.0, noise=1e-12, cos_yaw=1.0, sin_yaw=0.0)
    with pytest.raises(TypeError):
        K.stack(np.ones((k, nv)), k, flat, h, 2**62 + 1, np.ones((k, nv)), 10.0, np.ones(nv),
                1e-12, rows, upper, W, w_up, 1.0, 0.0)


def _permuted_shape_calls(K: ModuleType):
    k, m, nv, n = 4, 2, 5, 3
    P, A, b, r = np.zeros((k, 3)), np.eye(3)[:m], np.ones(m), np.zeros(k)
    flat = np.arange(n, dtype=np.int64)
    return {
        "barriers out (m, k)": lambda: K.barriers(P, A, b, r, np.empty((m, k))),
        "polytope_rows J for Jt": lambda: K.polytope_rows(P, np.zeros((6, nv)), A, flat,
                                                          np.empty((n, nv))),
        "polytope_rows out (nv, n)": lambda: K.polytope_rows(
            P, np.zeros((nv, 6)), A, flat, np.empty((nv, n))),
    }


@pytest.mark.parametrize("case", list(_permuted_shape_calls(kernels)))
def test_kernels_refuse_right_size_wrong_shape(K: ModuleType, case: str) -> None:
    with pytest.raises(ValueError):
        _permuted_shape_calls(K)[case]()


def test_empty_sizes_match_numpy(K: ModuleType) -> None:
    rng = np.random.default_rng(0)
    for k, m, nv in ((0, 3, 4), (3, 0, 4), (3, 2, 0), (0, 0, 0)):
        P, A = rng.normal(size=(k, 3)), rng.normal(size=(m, 3))
        b, r = rng.normal(size=m), rng.normal(size=k)
        out = np.empty((k, m))
        assert K.barriers(P, A, b, r, out) is None
        np.testing.assert_array_equal(out, _barriers_reference(A, b, P, r))
        rows = np.empty((0, nv))
        K.polytope_rows(P, np.zeros((nv, 6)), A, np.zeros(0, np.int64), rows)
        flat = np.zeros(k * m, np.int64)
        assert K.candidates(np.zeros((k, m)), np.ones(k), flat) == k * m
        x = rng.normal(size=nv)
        up = np.concatenate((np.ones(nv), np.ones(m)))
        v = K.violation(np.zeros((m, nv)), up, -up, x, False)
        ref = np.max(np.abs(np.concatenate((x, np.zeros(m)))) - 1.0, initial=-np.inf)
        assert v == ref
        lb, ub = np.empty(nv), np.empty(nv)
        assert K.bounds(x, -np.ones(nv), np.ones(nv), 1.0, np.ones(nv), 0.0, lb, ub) == (
            -1 if np.all(np.abs(x) <= 1) else int(np.argmax(np.abs(x) > 1)))
        assert K.inputs_ok(x, x, np.abs(x))


FUZZ = textwrap.dedent("""
    import numpy as np
    import os
    from mobile_arm.safety import kernels
    K = kernels.module(os.environ["KERNELS"])
    rng = np.random.default_rng(20240601)
    PAD = 8
    def buf(shape, dtype=float, values=None):
        n = int(np.prod(shape))
        big = np.full(n + 2 * PAD, np.nan) if dtype is float else np.full(n + 2 * PAD, -7)
        big = big.astype(dtype)
        core = big[PAD:PAD + n]
        if values is not None:
            core[:] = np.asarray(values, dtype=dtype).reshape(-1)
        return big, core.reshape(shape)
    def intact(big):
        g = np.concatenate((big[:PAD], big[-PAD:]))
        return bool(np.isnan(g).all()) if big.dtype == float else bool((g == -7).all())
    def wrong(a):
        c = rng.integers(6)
        if c == 0: return a.astype(np.float32)
        if c == 1: return np.repeat(a, 2, axis=-1)[..., ::2] if a.ndim and a.size > 1 else a
        if c == 2:
            a = a.copy(); a.setflags(write=False); return a
        if c == 3: return a.astype(a.dtype.newbyteorder(">"))
        if c == 4: return a.tolist()
        return a.reshape(-1)[:-1] if a.size else np.zeros(1)
    def attempt(fn, *args):
        try:
            return fn(*args)
        except (ValueError, TypeError) as e:
            return e
    scalars = dict(gamma=10.0, noise=1e-12, cos_yaw=0.6, sin_yaw=0.8)
    for it in range(1500):
        k, m, nv = (int(x) for x in rng.integers(0, 5, 3))
        bP, P = buf((k, 3), values=rng.normal(size=(k, 3)))
        bA, A = buf((m, 3), values=rng.normal(size=(m, 3)))
        bb, b = buf((m,), values=rng.normal(size=m))
        br, r = buf((k,), values=rng.normal(size=k))
        bo, out = buf((k, m), values=np.zeros((k, m)))
        assert K.barriers(P, A, b, r, out) is None and intact(bo) and not np.isnan(out).any()
        args = [P, A, b, r, out]; j = int(rng.integers(5)); args[j] = wrong(args[j])
        attempt(K.barriers, *args)
        bJ, Jt = buf((nv, 6), values=rng.normal(size=(nv, 6)))
        fv = rng.integers(-2, k * m + 2, int(rng.integers(0, 6)))
        bf, fl = buf((len(fv),), np.int64, fv)
        bR, R = buf((len(fv), nv), values=np.zeros((len(fv), nv)))
        res = attempt(K.polytope_rows, P, Jt, A, fl, R)
        good = bool(((fv >= 0) & (fv < k * m)).all())
        assert (res is None) == good and intact(bR)
        assert not good or not np.isnan(R).any()
        args = [P, Jt, A, fl, R]; j = int(rng.integers(5)); args[j] = wrong(args[j])
        attempt(K.polytope_rows, *args)
        bh, h = buf((k, m), values=rng.normal(size=(k, m)))
        bre, reach = buf((k,), values=rng.normal(size=k))
        bc, cand = buf((k * m,), np.int64, np.zeros(k * m))
        n = K.candidates(h, reach, cand)
        assert intact(bc) and (cand[:n] == np.flatnonzero(h < reach[:, None])).all()
        w = int(rng.choice([0, 8]))
        sel = np.sort(rng.choice(k * m, int(rng.integers(0, k * m + 1)), replace=False))
        if len(sel) and rng.random() < 0.2:
            sel[-1] = rng.choice([-1, k * m, 2**40])
        nn = len(sel)
        bC, C = buf((nn, nv), values=rng.normal(size=(nn, nv)))
        bF, F = buf((max(nn, 1),), np.int64, np.r_[sel, np.zeros(max(nn, 1) - nn)])
        bs, sup = buf((k, nv), values=rng.random((k, nv)) < 0.7)
        bv, vm = buf((nv,), values=rng.uniform(0.1, 2, nv))
        bRo, Ro = buf((nn + w, nv), values=np.zeros((nn + w, nv)))
        bU, U = buf((nn + w,), values=np.zeros(nn + w))
        bW, W = buf((3, w * nv), values=rng.normal(size=(3, w * nv)))
        bw, wu = buf((w,), values=np.ones(w))
        nC = int(rng.integers(0, nn + 3))  # sometimes a C whose rows are not flat's
        C_arg = C if rng.random() < 0.9 else buf((nC, nv), values=rng.normal(size=(nC, nv)))[1]
        res = attempt(lambda *a: K.stack(*a, **scalars), C_arg, F, h, sup, vm, Ro, U, W, wu)
        assert intact(bRo) and intact(bU) and intact(bF)
        if isinstance(res, tuple) and res[2] < 0:
            assert not np.isnan(Ro[:res[1]]).any() and not np.isnan(U[:res[1]]).any()
        args = [C, F, h, sup, vm, Ro, U, W, wu]
        j = int(rng.integers(len(args))); args[j] = wrong(args[j])
        attempt(lambda *a: K.stack(*a, **scalars), *args)
        mA = int(rng.integers(0, 5))
        bM, M = buf((mA, nv), values=rng.normal(size=(mA, nv)))
        bu, up = buf((nv + mA,), values=rng.uniform(0.5, 1.5, nv + mA))
        bl, lo = buf((nv + mA,), values=-rng.uniform(0.5, 1.5, nv + mA))
        bx, x = buf((nv,), values=rng.normal(size=nv))
        v = K.violation(M, up, lo, x, bool(rng.random() < 0.5))
        assert isinstance(v, float) and not np.isnan(v) and intact(bx)
        args = [M, up, lo, x, True]; j = int(rng.integers(4)); args[j] = wrong(args[j])
        attempt(K.violation, *args)
        ins = [buf((nv,), values=rng.normal(size=nv)) for _ in range(4)]
        outs = [buf((nv,)) for _ in range(2)]
        i = K.bounds(ins[0][1], ins[1][1], ins[2][1], 3.0, np.abs(ins[3][1]), 1e-9,
                     outs[0][1], outs[1][1])
        assert -1 <= i < max(nv, 1) and intact(outs[0][0]) and intact(outs[1][0])
        assert not np.isnan(outs[0][1]).any() and not np.isnan(outs[1][1]).any()
        args = [ins[0][1], ins[1][1], ins[2][1], 3.0, ins[3][1], 1e-9, outs[0][1], outs[1][1]]
        j = int(rng.choice([0, 1, 2, 4, 6, 7])); args[j] = wrong(args[j])
        attempt(K.bounds, *args)
        assert isinstance(K.inputs_ok(ins[0][1], ins[1][1], np.abs(ins[2][1])), bool)
        args = [ins[0][1], ins[1][1], ins[2][1]]; j = int(rng.integers(3))
        args[j] = wrong(args[j])
        attempt(K.inputs_ok, *args)
    print("fuzz ok")
""")


@pytest.mark.parametrize("name", kernels.IMPLEMENTATIONS)
def test_kernel_fuzz_never_crashes_nor_touches_memory_outside_its_buffers(name: str) -> None:
    if name not in kernels.available():
        pytest.skip("the C kernels are not built here")
    env = dict(os.environ, PYTHONPATH=str(ROOT), KERNELS=name)
    run = subprocess.run([sys.executable, "-c", FUZZ], capture_output=True, text=True,
                         env=env, timeout=120)
    assert run.returncode == 0 and "fuzz ok" in run.stdout, (run.returncode, run.stderr[-2000:])


# -- results stay what they were ----------------------------------------------------------------
def _snapshot(res) -> dict:
    rows = None if res.rows is None else (res.rows.C.copy(), res.rows.d.copy(),
                                          res.rows.flat.copy())
    return dict(u=res.u.copy(), status=res.status, conflict=res.conflict, n_rows=res.n_rows,
                active=list(res.active), margins=res.margins.copy(),
                next_margins=res.next_margins.copy(), barriers=res.barriers.copy(), rows=rows)


def _assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if key == "rows":
            assert (a[key] is None) == (b[key] is None), key
            if a[key] is not None:
                for x, y in zip(a[key], b[key], strict=True):
                    np.testing.assert_array_equal(x, y)
        elif isinstance(a[key], np.ndarray):
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        else:
            assert a[key] == b[key], key


def _quadprog(robot: MobileArm, f: SafetyFilter, q, u_p, S: Polytope) -> np.ndarray | None:
    """QP2 with every row, unpruned, from Pinocchio frame Jacobians (not the filter's)."""
    P, Jk = robot.edge_points(q), robot.edge_jacobians(q)
    h = S.b[None] - P @ S.A.T - (robot.edge_radii + f.margin)[:, None]
    G = np.einsum("md,kdn->kmn", S.A, Jk).reshape(-1, robot.nv)
    g = f.gamma * h.reshape(-1)
    norm = np.linalg.norm(G, axis=1)
    if np.any((norm < 1e-12) & (g < 0)):
        return None
    G, g = G[norm >= 1e-12] / norm[norm >= 1e-12, None], g[norm >= 1e-12] / norm[norm >= 1e-12]
    v = robot.velocity_limit
    lo = np.maximum(-v, -f.joint_gamma * (q - robot.lower))
    hi = np.minimum(v, f.joint_gamma * (robot.upper - q))
    rows, ups = [G, np.eye(robot.nv), -np.eye(robot.nv)], [g, hi, -lo]
    M = robot.base_velocity_map(q)
    W = f.mecanum.matrix @ M
    rows += [W, -W]
    ups += [np.full(4, f.mecanum.max_wheel_speed)] * 2
    try:
        return quadprog.solve_qp(np.eye(robot.nv), u_p, -np.vstack(rows).T, -np.concatenate(ups),
                                 0)[0]
    except ValueError:
        return None


def test_held_results_survive_later_calls_of_two_filters_on_one_robot(robot: MobileArm) -> None:
    rng = np.random.default_rng(8)
    solvers = ("daqp", "proxqp")
    configs = [dataclasses.replace(WIDE, filter=dataclasses.replace(WIDE.filter, solver=s))
               for s in solvers]
    filters = [SafetyFilter(robot, config=c) for c in configs]
    held, statuses = [], set()
    for it in range(60):
        f = filters[it % 2]
        q = robot.random_configuration(rng, base_range=0.3)
        S = Polytope(*_box_around(robot, q, rng, slack=(0.0, 0.06)))
        u_p = rng.uniform(-2, 2, robot.nv) * robot.velocity_limit * rng.choice([0.02, 1.0])
        res = f.filter(q, u_p, S)
        statuses.add(res.status)
        held.append((res, it % 2, q, u_p, S))
        if res.status in (Status.NOMINAL, Status.FILTERED):
            ref = _quadprog(robot, f, q, u_p, S)
            if ref is not None:
                np.testing.assert_allclose(res.u, ref, rtol=0, atol=1e-6)
    assert {Status.NOMINAL, Status.FILTERED} <= statuses, statuses
    # Each result, read only now (its lazy fields computed after every later call), equals the
    # result of a fresh filter on the same problem.
    for res, i, q, u_p, S in held:
        fresh = SafetyFilter(robot, config=configs[i]).filter(q, u_p, S)
        _assert_same(_snapshot(res), _snapshot(fresh))
        if res.rows is not None:  # the rows are unit rows the answer satisfies
            np.testing.assert_allclose(np.linalg.norm(res.rows.C, axis=1), 1.0, atol=1e-12)
            assert np.all(res.rows.C @ res.u <= res.rows.d + 1e-9)


def test_filter_on_numpy_kernels_equals_the_filter_on_c_kernels(robot: MobileArm) -> None:
    """The fallback is the same filter: same statuses and conflicts, |Δu| ≤ 1e-12."""
    if "C" not in kernels.available():
        pytest.skip("the C kernels are not built here")
    rng = np.random.default_rng(21)
    f, before = SafetyFilter(robot, config=WIDE), kernels.IMPLEMENTATION
    statuses = set()
    try:
        for _ in range(80):
            q = robot.random_configuration(rng, base_range=0.3)
            S = Polytope(*_box_around(robot, q, rng, slack=(0.0, 0.06)))
            u_p = rng.uniform(-2, 2, robot.nv) * robot.velocity_limit * rng.choice([0.02, 1.0])
            results = []
            for name in kernels.IMPLEMENTATIONS:
                kernels.use(name)
                results.append(f.filter(q, u_p, S))
            c, n = results
            statuses.add(c.status)
            assert (c.status, c.conflict, c.n_rows) == (n.status, n.conflict, n.n_rows)
            np.testing.assert_allclose(n.u, c.u, rtol=0, atol=1e-12)
    finally:
        kernels.use(before)
    assert {Status.NOMINAL, Status.FILTERED} <= statuses, statuses
