"""The safety filter's kernels, both implementations (the C extension safety/_kernels.c and its
numpy fallback safety/_numpy_kernels.py): each against independent references of the same maths
(plain Python loops, numpy expressions written another way) on seeded random data, the two
against each other, their refusal of wrong shapes, layouts and dtypes, and the choice between
them (`mobile_arm.safety.kernels`)."""

from __future__ import annotations

import ast
import inspect
import math
import os
import subprocess
import sys
from fractions import Fraction
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from mobile_arm.safety import _numpy_kernels, kernels

ROOT = Path(__file__).resolve().parents[2]
NOISE = 1e-12


@pytest.fixture(params=kernels.IMPLEMENTATIONS)
def K(request: pytest.FixtureRequest) -> ModuleType:
    """Each kernel implementation (C skipped, and said, where it was not built)."""
    if request.param not in kernels.available():
        pytest.skip("the C kernels are not built here")
    return kernels.module(request.param)


def _random_rows(rng: np.random.Generator, k: int, m: int, nv: int):
    h = rng.uniform(-0.05, 0.3, (k, m))
    C = rng.normal(size=(k * m, nv))
    C[rng.random(k * m) < 0.1] *= 1e-14  # rows that move (almost) nothing
    support = (rng.random((k, nv)) < 0.7).astype(float)
    v_max = rng.uniform(0.2, 2.0, nv)
    return h, C, support, v_max


def _stack_by_loops(C, flat, h, support, gamma, v_max):
    """The documented row rules, one row at a time in plain Python: c = C_i ∘ support_k,
    d = γ h_kj, reach = Σ|c|·v_max; ("worst", pair, d, reach) of the smallest reach + d below
    −noise, else ("rows", pairs, unit rows, bounds) of the rows with reach > max(d, noise)."""
    m = h.shape[1]
    worst, kept = None, []
    for i, pair in enumerate(int(p) for p in flat):
        c = [float(x) * float(s) for x, s in zip(C[i], support[pair // m], strict=True)]
        d = gamma * float(h[pair // m, pair % m])
        reach = sum(abs(x) * v for x, v in zip(c, v_max, strict=True))
        if reach + d < -NOISE and (worst is None or reach + d < worst[2] + worst[3]):
            worst = ("worst", pair, d, reach)
        if reach > max(d, NOISE):
            norm = math.sqrt(sum(x * x for x in c))
            kept.append((pair, [x / norm for x in c], d / norm))
    if worst is not None:
        return worst
    rows = np.array([r for _, r, _ in kept]).reshape(-1, len(v_max))
    return "rows", [p for p, _, _ in kept], rows, np.array([u for _, _, u in kept])


def _stack(K, C, flat, h, support, gamma, v_max, W, w_up, yaw):
    n, nv = len(flat), len(v_max)
    flat_buf = np.zeros(h.size, dtype=np.int64)
    flat_buf[:n] = flat
    rows = np.full((n + len(w_up), nv), np.nan)
    upper = np.full(n + len(w_up), np.nan)
    out = K.stack(np.ascontiguousarray(C[:n]), flat_buf, h, support, v_max, rows, upper, W, w_up,
                  gamma=gamma, noise=NOISE, cos_yaw=np.cos(yaw), sin_yaw=np.sin(yaw))
    return out, flat_buf, rows, upper


def _stack_case(seed: int):
    rng = np.random.default_rng(seed)
    k, m, nv = rng.integers(1, 30), rng.integers(1, 25), rng.integers(1, 10)
    h, C_all, support, v_max = _random_rows(rng, k, m, nv)
    if seed % 2:  # nobody inside the margin: no row can fail
        h = np.abs(h)
    flat = np.sort(rng.choice(k * m, rng.integers(0, k * m + 1), replace=False)).astype(np.int64)
    W = rng.normal(size=(3, 8 * nv))
    w_up = rng.uniform(0.5, 1.0, 8)
    yaw, gamma = rng.uniform(-np.pi, np.pi), rng.uniform(1.0, 50.0)
    return C_all[: len(flat)], flat, h, support, gamma, v_max, W, w_up, yaw


@pytest.mark.parametrize("seed", range(40))
def test_stack_follows_the_row_rules(K: ModuleType, seed: int) -> None:
    C, flat, h, support, gamma, v_max, W, w_up, yaw = _stack_case(seed)
    (kept, total, worst, d, reach), flat_out, rows, upper = _stack(
        K, C, flat, h, support, gamma, v_max, W, w_up, yaw
    )
    ref = _stack_by_loops(C, flat, h, support, gamma, v_max)
    if ref[0] == "worst":
        assert (worst, d, reach) == pytest.approx(ref[1:], rel=1e-12, abs=1e-15)
        return
    assert worst == -1
    _, ref_flat, ref_rows, ref_d = ref
    assert kept == len(ref_flat) and total == kept + 8
    np.testing.assert_array_equal(flat_out[:kept], ref_flat)
    np.testing.assert_allclose(rows[:kept], ref_rows, rtol=0, atol=1e-13)
    np.testing.assert_allclose(upper[:kept], ref_d, rtol=1e-13, atol=1e-15)
    trig = np.array([np.cos(yaw), np.sin(yaw), 1.0])
    np.testing.assert_allclose(rows[kept:total].reshape(-1), trig @ W, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(upper[kept:total], w_up)


@pytest.mark.parametrize("seed", range(40))
def test_c_and_numpy_stack_agree(seed: int) -> None:
    if "C" not in kernels.available():
        pytest.skip("the C kernels are not built here")
    case = _stack_case(seed)
    (c_out, c_flat, c_rows, c_up), (n_out, n_flat, n_rows, n_up) = (
        _stack(kernels.module(name), *case) for name in kernels.IMPLEMENTATIONS)
    assert c_out[:3] == n_out[:3]
    assert c_out[3:] == pytest.approx(n_out[3:], rel=1e-14, abs=1e-15)
    total = c_out[1] if c_out[2] < 0 else c_out[0]
    np.testing.assert_array_equal(c_flat[: c_out[0]], n_flat[: n_out[0]])
    np.testing.assert_allclose(c_rows[:total], n_rows[:total], rtol=0, atol=1e-14)
    np.testing.assert_allclose(c_up[: c_out[0]], n_up[: n_out[0]], rtol=1e-14, atol=1e-15)


def test_stack_names_the_pair_of_the_worst_row_even_after_compaction(K: ModuleType) -> None:
    # Rows 0-2 are kept (compacted in place over flat); the failing one comes last.
    nv = 2
    h = np.array([[0.01, 0.01, 0.01, -1.0]])
    C = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])
    flat = np.arange(4, dtype=np.int64)
    out, *_ = _stack(K, C, flat, h, np.ones((1, nv)), 10.0, np.ones(nv), np.zeros((3, 0)),
                     np.zeros(0), 0.0)
    assert out[2] == 3 and out[3] == pytest.approx(-10.0) and out[4] == pytest.approx(1.0)


def test_stack_takes_its_counts_from_the_shapes(K: ModuleType) -> None:
    """n is C's row count and m h's column count: a C with more rows than flat holds pairs,
    or an h whose rows are not the support's, is refused."""
    h, support, v_max = np.zeros((2, 3)), np.ones((2, 2)), np.ones(2)
    rows, upper, W, w_up = np.zeros((8, 2)), np.zeros(8), np.zeros((3, 0)), np.zeros(0)
    scalars = dict(gamma=1.0, noise=NOISE, cos_yaw=1.0, sin_yaw=0.0)
    for C, flat, hh in ((np.ones((7, 2)), np.zeros(6, np.int64), h),
                        (np.ones((1, 2)), np.zeros(6, np.int64), np.zeros((3, 2)))):
        with pytest.raises(ValueError, match="stack: shapes"):
            K.stack(C, flat, hh, support, v_max, rows, upper, W, w_up, **scalars)
    with pytest.raises(TypeError):  # the scalars are keyword-only
        K.stack(np.ones((1, 2)), np.zeros(6, np.int64), h, support, v_max, rows, upper, W, w_up,
                1.0, NOISE, 1.0, 0.0)


@pytest.mark.parametrize("seed", range(10))
def test_barriers_rows_and_candidates(K: ModuleType, seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    k, m, nv = 29, int(rng.integers(1, 30)), 9
    P = rng.normal(size=(k, 3))
    A = rng.normal(size=(m, 3))
    A /= np.linalg.norm(A, axis=1, keepdims=True)
    b, radii = rng.uniform(0.5, 2.0, m), rng.uniform(0.0, 0.1, k)
    h = np.empty((k, m))
    K.barriers(P, A, b, radii, h)
    np.testing.assert_allclose(h, b - radii[:, None] - np.einsum("jd,kd->kj", A, P), rtol=0,
                               atol=1e-14)

    J = rng.normal(size=(6, nv))
    flat = rng.choice(k * m, 50).astype(np.int64)
    rows = np.empty((50, nv))
    K.polytope_rows(P, np.ascontiguousarray(J.T), A, flat, rows)
    pk, a = P[flat // m], A[flat % m]
    velocity = J[:3][None] + np.cross(J[3:].T[None], pk[:, None, :]).transpose(0, 2, 1)
    np.testing.assert_allclose(rows, np.einsum("ni,niv->nv", a, velocity), atol=1e-13)

    reach = rng.uniform(0.0, 1.5, k)
    out = np.full(k * m, -7, dtype=np.int64)
    n = K.candidates(h, reach, out)
    assert list(out[:n]) == [i * m + j for i in range(k) for j in range(m) if h[i, j] < reach[i]]


def _random_placements(rng: np.random.Generator, nj: int, k: int):
    """(placements (nj, 4, 3): rotation columns, then translation; parents (k,); offsets)."""
    R = np.linalg.qr(rng.normal(size=(nj, 3, 3)))[0]
    place = np.concatenate((R.transpose(0, 2, 1), rng.normal(size=(nj, 1, 3))), axis=1)
    return (np.ascontiguousarray(place), rng.integers(0, nj, k).astype(np.int64),
            rng.normal(scale=0.3, size=(k, 3)))


def _fma(a: float, b: float, c: float) -> float:
    """a b + c rounded once (a fused multiply-add), exactly."""
    return float(Fraction(a) * Fraction(b) + Fraction(c))


@pytest.mark.parametrize("seed", range(5))
def test_edge_points_place_the_offsets(K: ModuleType, seed: int) -> None:
    rng = np.random.default_rng(300 + seed)
    place, parents, offsets = _random_placements(rng, 11, 37)
    out = np.full((37, 3), np.nan)
    K.edge_points(place, parents, offsets, out)
    M = place[parents]
    want = np.einsum("kic,ki->kc", M[:, :3], offsets) + M[:, 3]
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-15)


def test_c_edge_points_are_fused_multiply_adds_on_any_machine() -> None:
    """The C kernels' arithmetic, R t + p as fma(t₂, R₂, fma(t₁, R₁, t₀ R₀)) + p, against
    exact rational arithmetic: the same bits whatever the CPU or BLAS (QP2 and the filter's
    general path share it)."""
    if "C" not in kernels.available():
        pytest.skip("the C kernels are not built here")
    rng = np.random.default_rng(9)
    place, parents, offsets = _random_placements(rng, 7, 200)
    out = np.empty((200, 3))
    kernels.module("C").edge_points(place, parents, offsets, out)
    for i, (j, t) in enumerate(zip(parents, offsets, strict=True)):
        M = place[j]
        for c in range(3):
            want = _fma(t[2], M[2, c], _fma(t[1], M[1, c], float(t[0] * M[0, c]))) + M[3, c]
            assert out[i, c] == want, (i, c)


def test_edge_points_refuse_bad_buffers(K: ModuleType) -> None:
    place, parents, offsets = _random_placements(np.random.default_rng(1), 3, 4)
    out = np.empty((4, 3))
    for bad in (np.array([0, 1, 3, 0]), np.array([0, -1, 0, 0])):  # no joint 3, no joint −1
        with pytest.raises(ValueError, match="edge_points: shapes"):
            K.edge_points(place, bad.astype(np.int64), offsets, out)
    with pytest.raises(ValueError, match="edge_points: shapes"):
        K.edge_points(place, parents, offsets, np.empty((3, 3)))
    with pytest.raises(ValueError, match="edge_points: shapes"):
        K.edge_points(place.reshape(-1)[:-1], parents, offsets, out)
    with pytest.raises(ValueError, match="parents: need int64 items"):
        K.edge_points(place, parents.astype(float), offsets, out)
    out.setflags(write=False)
    with pytest.raises(ValueError, match="out: need a C-contiguous writable array"):
        K.edge_points(place, parents, offsets, out)


def test_violation_and_clip(K: ModuleType) -> None:
    rng = np.random.default_rng(7)
    n, mA = 5, 6
    A = rng.normal(size=(mA, n))
    upper = np.concatenate((np.full(n, 0.5), rng.uniform(0, 1, mA)))
    lower = np.concatenate((np.full(n, -0.5), np.full(mA, -1e30)))
    for _ in range(50):
        x = rng.uniform(-1, 1, n)
        v = np.concatenate((x, A @ x))
        ref = np.maximum(v - upper, lower - v).max()
        assert K.violation(A, upper, lower, x, False) == pytest.approx(ref, abs=1e-14)
        xc = x.copy()
        clipped = np.clip(x, -0.5, 0.5)
        ref_c = np.maximum(A @ clipped - upper[n:], -np.inf).max()
        ref_c = max(ref_c, np.maximum(clipped - 0.5, -0.5 - clipped).max())
        assert K.violation(A, upper, lower, xc, True) == pytest.approx(ref_c, abs=1e-14)
        np.testing.assert_array_equal(xc, clipped)
    x = np.zeros(n)
    x[2] = np.nan
    assert np.isnan(K.violation(A, upper, lower, x, False))
    assert K.violation(np.zeros((0, 0)), np.zeros(0), np.zeros(0), np.zeros(0), False) == -np.inf
    assert K.violation(np.zeros((0, 0)), np.ones(2), -np.ones(2), np.full(2, 3.0), False) == 2.0


def test_bounds_and_inputs(K: ModuleType) -> None:
    q = np.array([0.0, 1.0, -1.0, 2.0])
    lo, hi, v, g = np.full(4, -1.5), np.full(4, 1.5), np.array([1.0, 2.0, 3.0, 4.0]), 10.0
    lb, ub = np.empty(4), np.empty(4)
    i = K.bounds(q, g * lo, g * hi, g, v, 1e-8, lb, ub)
    assert i == 3  # 2.0 > 1.5: the first joint past its limits
    np.testing.assert_allclose(lb, np.maximum(g * (lo - q), -v))
    np.testing.assert_allclose(ub, np.minimum(g * (hi - q), v))
    q[3] = 0.0
    assert K.bounds(q, g * lo, g * hi, g, v, 1e-8, lb, ub) == -1
    q[1] = np.nan
    assert K.bounds(q, g * lo, g * hi, g, v, 1e-8, lb, ub) == 1
    limit = np.ones(3)
    assert K.inputs_ok(np.zeros(3), np.array([1.0, -1.0, 0.0]), limit)
    assert not K.inputs_ok(np.zeros(3), np.array([1.0, np.nan, 0.0]), limit)
    assert not K.inputs_ok(np.array([0.0, np.inf, 0.0]), np.zeros(3), limit)
    assert not K.inputs_ok(np.zeros(3), np.array([0.0, 0.0, -1.5]), limit)
    assert not K.inputs_ok(np.zeros(3), np.zeros(2), limit)


def test_bad_buffers_are_refused_not_read_past(K: ModuleType) -> None:
    P, A, b, r = np.zeros((4, 3)), np.eye(3), np.ones(3), np.zeros(4)
    with pytest.raises(ValueError, match="shapes"):
        K.barriers(P, A, b, r, np.empty((4, 2)))
    with pytest.raises(ValueError, match="P: need a C-contiguous array"):
        K.barriers(np.zeros((3, 4)).T, A, b, r, np.empty((4, 3)))
    with pytest.raises(ValueError, match="P: need a C-contiguous array"):
        K.barriers(P.tolist(), A, b, r, np.empty((4, 3)))
    with pytest.raises(ValueError, match="need float64 items, got format f"):
        K.barriers(P.astype(np.float32), A, b, r, np.empty((4, 3)))
    with pytest.raises(ValueError, match="need float64 items, got format >d"):
        K.barriers(P.astype(">f8"), A, b, r, np.empty((4, 3)))
    with pytest.raises(ValueError, match="out: need a C-contiguous writable array"):
        out = np.empty((4, 3))
        out.setflags(write=False)
        K.barriers(P, A, b, r, out)
    with pytest.raises(ValueError, match="out of range"):
        K.polytope_rows(P, np.zeros((2, 6)), A, np.array([12], dtype=np.int64), np.empty((1, 2)))
    with pytest.raises(ValueError, match="int64"):
        K.candidates(np.zeros((4, 3)), np.zeros(4), np.zeros(12, dtype=np.int32))
    with pytest.raises(ValueError, match="shapes"):  # flat too short for every pair
        K.candidates(np.zeros((4, 3)), np.ones(4), np.zeros(11, dtype=np.int64))
    h = np.zeros((1, 2))
    with pytest.raises(ValueError, match="out of range"):
        _stack(K, np.ones((1, 2)), np.array([5]), h, np.ones((1, 2)), 1.0, np.ones(2),
               np.zeros((3, 0)), np.zeros(0), 0.0)


# -- the choice of implementation ---------------------------------------------------------------
def _signatures(tree: ast.Module) -> dict[str, str]:
    """Public functions and classes (their __init__ and public methods, as Class.method)."""
    def signature(f: ast.FunctionDef) -> str:
        return ast.unparse(f.args) + " -> " + ast.unparse(f.returns)  # type: ignore[arg-type]

    out = {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and not node.name.startswith("_"):
            out[node.name] = signature(node)
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            out |= {f"{node.name}.{f.name}": signature(f) for f in node.body
                    if isinstance(f, ast.FunctionDef)
                    and (f.name == "__init__" or not f.name.startswith("_"))}
    return out


def test_the_fallback_has_the_stubs_signatures() -> None:
    stub = _signatures(ast.parse((ROOT / "mobile_arm/safety/_kernels.pyi").read_text()))
    fallback = _signatures(ast.parse(inspect.getsource(_numpy_kernels)))
    assert stub == fallback
    bound = {name for name in vars(kernels) if callable(getattr(kernels, name))
             and getattr(kernels, name).__module__ in ("mobile_arm.safety._numpy_kernels",
                                                       "mobile_arm.safety._kernels")}
    assert {name.split(".")[0] for name in stub} == bound


def _in_fresh_python(code: str, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT), **env}, timeout=120)


def test_the_environment_variable_chooses_the_kernels() -> None:
    code = "from mobile_arm.safety import kernels; print(kernels.IMPLEMENTATION, kernels.stack)"
    run = _in_fresh_python(code, MOBILE_ARM_KERNELS="numpy")
    assert run.returncode == 0 and run.stdout.startswith("numpy <function stack"), run.stderr
    run = _in_fresh_python(code, MOBILE_ARM_KERNELS="fast")
    assert run.returncode != 0
    assert "MOBILE_ARM_KERNELS='fast': expected 'c', 'numpy' or 'auto'" in run.stderr
    if "C" in kernels.available():
        for value in ("", "auto", "C"):
            run = _in_fresh_python(code, MOBILE_ARM_KERNELS=value)
            assert run.stdout.startswith("C <built-in function stack>"), (value, run.stderr)


def test_without_the_c_extension_the_fallback_is_chosen_and_c_refused() -> None:
    # A meta-path finder that hides the extension, as on an install without a C compiler.
    hide = ("import sys\n"
            "class Hide:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name == 'mobile_arm.safety._kernels':\n"
            "            raise ImportError('not built')\n"
            "sys.meta_path.insert(0, Hide())\n")
    run = _in_fresh_python(hide + "from mobile_arm.safety import kernels\n"
                           "print(kernels.IMPLEMENTATION, kernels.available())",
                           MOBILE_ARM_KERNELS="auto")  # not the suite's own choice
    assert run.returncode == 0 and run.stdout.strip() == "numpy ('numpy',)", run.stderr
    run = _in_fresh_python(hide + "from mobile_arm.safety import kernels", MOBILE_ARM_KERNELS="c")
    assert run.returncode != 0 and "the C kernels (mobile_arm/safety/_kernels.c) are not built" \
        in run.stderr


def test_use_switches_every_caller() -> None:
    before = kernels.IMPLEMENTATION
    try:
        for name in kernels.available():
            kernels.use(name)
            assert name == kernels.IMPLEMENTATION
            assert kernels.stack is kernels.module(name).stack
    finally:
        kernels.use(before)
    with pytest.raises(ValueError, match="kernels 'fortran': expected one of"):
        kernels.use("fortran")


def test_version_names_the_kernels_in_use(capsys: pytest.CaptureFixture[str]) -> None:
    from mobile_arm.cli import main

    before = kernels.IMPLEMENTATION
    try:
        for name in kernels.available():
            kernels.use(name)
            with pytest.raises(SystemExit) as e:
                main(["--version"])
            assert e.value.code == 0
            assert capsys.readouterr().out.strip().endswith(f" (kernels: {name})")
    finally:
        kernels.use(before)
