"""The safety filter's per-tick kernels in numpy: the fallback of `_kernels.c`, same rules.

Same signatures (`_kernels.pyi`), same checks (C-contiguous float64 / int64 buffers, writable
outputs, every shape; a failure is the C kernels' ValueError text), same outputs written into
the caller's buffers, same NaN rules. Barrier values are bit-identical to the C kernels'; the
other sums run in numpy's order, so their values may differ in the last bits.
`mobile_arm.safety.kernels` chooses between the two.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import NDArray

    _F = NDArray[np.float64]
    _I = NDArray[np.int64]
_FLOAT, _INT = "d", "lq"  # buffer format characters of float64 and int64 items
_C1, _C2 = np.array([1, 2, 0]), np.array([2, 0, 1])  # p × c = p[_C1] c[_C2] − p[_C2] c[_C1]
_DTYPE = {"d": np.dtype(np.float64), "w": np.dtype(np.float64), "q": np.dtype(np.int64),
          "Q": np.dtype(np.int64)}


def _array(obj: Any, kind: str, name: str) -> np.ndarray:
    """obj (anything; refused unless it exports such a buffer) as the C kernels' `get_array`
    takes it: kind 'd' float64, 'w' writable float64, 'q' int64, 'Q' writable int64,
    C-contiguous, native byte order."""
    writable = kind in "wQ"
    if (type(obj) is np.ndarray and obj.dtype is _DTYPE[kind] and obj.flags.c_contiguous
            and (obj.flags.writeable or not writable)):
        return obj  # the common case, checked first
    a: np.ndarray | None
    try:
        a = obj if type(obj) is np.ndarray else np.asarray(memoryview(obj))
    except TypeError:
        a = None
    if a is None or not a.flags.c_contiguous or (writable and not a.flags.writeable):
        raise ValueError(f"{name}: need a C-contiguous{' writable' if writable else ''} array")
    chars = _FLOAT if kind in "dw" else _INT
    if a.dtype.itemsize != 8 or a.dtype.char not in chars or not a.dtype.isnative:
        fmt = a.data.format
        raise ValueError(f"{name}: need {'float64' if kind in 'dw' else 'int64'} items, got "
                         f"format {fmt[1:] if fmt[:1] in '<=@' else fmt}")
    return a


def _arrays(objs: tuple[object, ...], spec: str, names: tuple[str, ...]) -> list[np.ndarray]:
    return [_array(o, k, n) for o, k, n in zip(objs, spec, names, strict=True)]


def _dims(a: np.ndarray, ndim: int, d0: int, d1: int = -1) -> bool:
    """The C kernels' `dims`: ndim dimensions of sizes d0 (and d1); −1 matches any."""
    s = a.shape
    return a.ndim == ndim and d0 in (-1, s[0]) and (ndim < 2 or d1 in (-1, s[1]))


def _need(ok: bool, what: str) -> None:
    if not ok:
        raise ValueError(f"kernel: {what}")


def _rows_of(a: np.ndarray) -> int:
    return a.shape[0] if a.ndim else 0


def _lift(parents: np.ndarray, offsets: np.ndarray, nj: int) -> np.ndarray:
    """(k, 4 nj): row i holds (offsets_i, 1) in joint parents_i's four placement rows."""
    k = parents.size
    lift = np.zeros((k, nj, 4))
    lift[np.arange(k), parents] = np.column_stack((offsets, np.ones(k)))
    return lift.reshape(k, -1)


def _apply_lift(lift: np.ndarray, placements: np.ndarray, out: np.ndarray) -> None:
    """out (k, 3) = the edge points of `lift` (`_lift`) from placements (nj, 4, 3): one BLAS
    product, `MobileArm.positions`'s (QP2 and `edge_points` share it: the same bits)."""
    np.dot(lift, placements.reshape(-1, 3), out=out)


def edge_points(placements: _F, parents: _I, offsets: _F, out: _F, /) -> None:
    """out (k, 3): the placement of joint parents_i (placements (nj, 4, 3): rotation columns,
    then translation) applied to offsets (k, 3)_i, in this QP2's arithmetic (a BLAS product:
    the C kernels' fused multiply-adds may differ in the last bit)."""
    placements, parents, offsets, out = _arrays(
        (placements, parents, offsets, out), "dqdw", ("placements", "parents", "offsets", "out"))
    k, nj = parents.size, placements.size // 12
    _need(placements.size == 12 * nj and _dims(parents, 1, k) and _dims(offsets, 2, k, 3)
          and _dims(out, 2, k, 3) and bool(((parents >= 0) & (parents < nj)).all()),
          "edge_points: shapes")
    _apply_lift(_lift(parents, offsets, nj), placements, out)


def barriers(P: _F, A: _F, b: _F, radii: _F, out: _F, /) -> None:
    """out (k, m) = b_j − r_k − a_j·p_k for P (k, 3), A (m, 3), b (m,), radii (k,)."""
    P, A, b, radii, out = _arrays((P, A, b, radii, out), "ddddw",
                                  ("P", "A", "b", "radii", "out"))
    k, m = radii.size, b.size
    _need(_dims(P, 2, k, 3) and _dims(A, 2, m, 3) and _dims(b, 1, m) and _dims(radii, 1, k)
          and _dims(out, 2, k, m), "barriers: shapes")
    dot = P[:, :1] * A[:, 0]  # a_j·p_k summed in the C kernel's order: the same values
    dot += P[:, 1:2] * A[:, 1]
    dot += P[:, 2:3] * A[:, 2]
    np.subtract(b - radii[:, None], dot, out=out)


def polytope_rows(P: _F, Jt: _F, A: _F, flat: _I, out: _F, /) -> None:
    """out (n, nv): row i, for the pair flat_i = k·m + j, is a_j·J_lin + (p_k × a_j)·J_ang,
    from P (k, 3), Jt (nv, 6) (the joint Jacobian transposed), A (m, 3)."""
    P, Jt, A, flat, out = _arrays((P, Jt, A, flat, out), "dddqw",
                                  ("P", "Jt", "A", "flat", "out"))
    k, nv, m, n = _rows_of(P), _rows_of(Jt), _rows_of(A), flat.size
    _need(_dims(P, 2, k, 3) and _dims(Jt, 2, nv, 6) and _dims(A, 2, m, 3) and _dims(flat, 1, n)
          and _dims(out, 2, n, nv), "polytope_rows: shapes")
    _need(bool(((flat >= 0) & (flat < k * m)).all()), "polytope_rows: pair index out of range")
    p, c = P[flat // max(m, 1)], A[flat % max(m, 1)]
    p_x_c = p[:, _C1] * c[:, _C2] - p[:, _C2] * c[:, _C1]
    np.matmul(np.concatenate((c, p_x_c), axis=1), Jt.T, out=out)


def candidates(h: _F, reach: _F, flat: _I, /) -> int:
    """Write the pairs k·m + j with h_kj < reach_k, in order, to flat[:n]; return n."""
    h, reach, flat = _arrays((h, reach, flat), "ddQ", ("h", "reach", "flat"))
    k, m = reach.size, h.shape[1] if h.ndim == 2 else -1
    _need(_dims(h, 2, k, m) and _dims(reach, 1, k) and _dims(flat, 1, -1)
          and flat.size >= h.size, "candidates: shapes")
    pairs = np.flatnonzero(h < reach[:, None])
    flat[: len(pairs)] = pairs
    return len(pairs)


def stack(
    C: _F, flat: _I, h: _F, support: _F, v_max: _F, rows: _F, upper: _F, W: _F, w_up: _F, *,
    gamma: float, noise: float, cos_yaw: float, sin_yaw: float,
) -> tuple[int, int, int, float, float]:
    """QP2's barrier rows (C (n, nv) for the pairs flat[:n] of h (k, m)), judged, unit-norm and
    stacked with the wheel rows: `_kernels.c`'s `stack`, the rules in `mobile_arm.safety.cbf`.
    Returns (kept, total, worst pair or −1, its d, its reach)."""
    C, flat, h, support, v_max, rows, upper, W, w_up = _arrays(
        (C, flat, h, support, v_max, rows, upper, W, w_up), "dQdddwwdd",
        ("C", "flat", "h", "support", "v_max", "rows", "upper", "W", "w_up"))
    nv, n, k, w = v_max.size, _rows_of(C), _rows_of(support), w_up.size
    m = h.shape[1] if h.ndim == 2 else -1
    _need(_dims(C, 2, n, nv) and _dims(flat, 1, -1) and n <= flat.size and _dims(h, 2, k, m)
          and _dims(support, 2, k, nv) and _dims(v_max, 1, nv) and _dims(rows, 2, -1, nv)
          and n + w <= _rows_of(rows) and _dims(upper, 1, -1) and n + w <= upper.size
          and _dims(W, 2, 3, w * nv) and _dims(w_up, 1, w), "stack: shapes")
    pairs = flat[:n].copy()
    _need(bool(((pairs >= 0) & (pairs < k * m)).all()), "stack: pair index out of range")
    c = C * support[pairs // max(m, 1)]
    d = gamma * h.reshape(-1)[pairs]
    reach = np.abs(c) @ v_max
    slack = reach + d
    failing = np.where(slack < -noise, slack, np.inf)  # NaN never fails (nor is kept below)
    keep = np.flatnonzero(reach > np.where(d > noise, d, noise))
    kept = len(keep)
    inv = 1.0 / np.sqrt(np.einsum("ij,ij->i", c[keep], c[keep]))
    rows[:kept] = c[keep] * inv[:, None]
    upper[:kept] = d[keep] * inv
    flat[:kept] = pairs[keep]
    if n and failing.min() < np.inf:
        i = int(np.argmin(failing))
        return kept, kept + w, int(pairs[i]), float(d[i]), float(reach[i])
    rows.reshape(-1)[kept * nv : (kept + w) * nv] = cos_yaw * W[0] + sin_yaw * W[1] + W[2]
    upper[kept : kept + w] = w_up
    return kept, kept + w, -1, 0.0, 0.0


def violation(A: _F, upper: _F, lower: _F, x: _F, clip: bool, /) -> float:
    """Largest excess of lower ≤ [x; A x] ≤ upper (the first n bounds are simple bounds on x);
    NaN if any value is NaN, −inf with no bound. With clip, x is first clipped in place to its
    simple bounds (a NaN stays NaN)."""
    A, upper, lower, x = _arrays((A, upper, lower, x), "dddw" if clip else "dddd",
                                 ("A", "upper", "lower", "x"))
    nx, mA = x.size, _rows_of(A)
    _need(_dims(A, 2, mA, nx if mA else -1) and _dims(upper, 1, nx + mA)
          and _dims(lower, 1, nx + mA) and _dims(x, 1, nx), "violation: shapes")
    if clip:
        np.copyto(x, np.fmin(np.fmax(x, lower[:nx]), upper[:nx]), where=~np.isnan(x))
    v = np.concatenate((x, A @ x)) if mA else x
    if np.isnan(v).any() or np.isnan(upper).any() or np.isnan(lower).any():
        return float("nan")
    return float(np.max(np.maximum(v - upper, lower - v), initial=-np.inf))


def bounds(
    q: _F, g_lo: _F, g_hi: _F, gamma: float, v_max: _F, slack: float, lb: _F, ub: _F, /
) -> int:
    """lb = max(g_lo − γ q, −v_max), ub = min(g_hi − γ q, v_max); returns the first joint
    outside its limits (g_lo − γ q > slack or g_hi − γ q < −slack, NaN included), or −1."""
    q, g_lo, g_hi, v_max, lb, ub = _arrays((q, g_lo, g_hi, v_max, lb, ub), "ddddww",
                                           ("q", "g_lo", "g_hi", "v_max", "lb", "ub"))
    n = q.size
    _need(all(_dims(a, 1, n) for a in (q, g_lo, g_hi, v_max, lb, ub)), "bounds: shapes")
    gq = gamma * q
    lo, hi = g_lo - gq, g_hi - gq
    outside = np.flatnonzero(~((lo <= slack) & (hi >= -slack)))
    lb[:] = np.where(lo > -v_max, lo, -v_max)
    ub[:] = np.where(hi < v_max, hi, v_max)
    return int(outside[0]) if len(outside) else -1


def inputs_ok(q: _F, u: _F, limit: _F, /) -> bool:
    """Every q_i and u_i finite and every |u_i| ≤ limit_i (False on NaN and on a wrong shape)."""
    q, u, limit = _arrays((q, u, limit), "ddd", ("q", "u", "limit"))
    n = q.size
    if not (_dims(q, 1, n) and _dims(u, 1, n) and _dims(limit, 1, n)):
        return False
    return bool(np.isfinite(q).all() and np.isfinite(u).all() and (np.abs(u) <= limit).all())


def mvie(A: _F, E: _F, x: _F, tol: float, max_steps: int, /) -> int:
    """Newton steps of the maximum-volume ellipsoid {x + E^½ u : ‖u‖ ≤ 1} in {x : A x ≤ 1}
    (A (m, n), n ≤ 3, 0 strictly inside): E (n, n) and x (n,) are written (NaN if a system was
    singular); returns the steps taken. `mobile_arm.planning.regions` documents the method."""
    A, E, x = _arrays((A, E, x), "dww", ("A", "E", "x"))
    m, n = _rows_of(A), x.size
    _need(1 <= n <= 3 and m >= 1 and _dims(A, 2, m, n) and _dims(E, 2, n, n) and _dims(x, 1, n),
          "mvie: shapes")
    try:
        E[:], x[:], steps = _mvie(A, tol, max_steps)
    except np.linalg.LinAlgError:
        E[:], x[:], steps = np.nan, np.nan, 0
    return steps


def _mvie(A: np.ndarray, tol: float, max_steps: int) -> tuple[np.ndarray, np.ndarray, int]:
    m, n = A.shape
    x = np.zeros(n)
    y = np.ones(m)
    h = np.sqrt(np.einsum("mi,ij,mj->m", A, np.linalg.inv(A.T @ A), A))
    t = float(np.min(1.0 / h))
    y /= t * t  # the ellipsoid of these weights touches the nearest face
    z = np.maximum(0.1, 1.0 - t * h)
    AT = A.T.copy()
    diagonal = np.arange(m) * (m + 1)
    steps = 0
    while steps < max_steps:
        slack = 1.0 - A @ x
        AE = A @ np.linalg.inv((AT * y) @ A)
        Q = AE @ AT
        h = np.sqrt(Q.flat[diagonal])
        yz = y * z
        gap = float(yz.mean())
        mu = max(min(0.5, gap) * gap, 1e-14)
        F1, F2, F3 = AT @ (y * h), slack - h - z, yz - mu
        residual = float(np.abs(np.concatenate([F1, F2, F3])).max())
        if residual < tol and mu <= 1e-13:
            break
        if np.isnan(residual):
            raise np.linalg.LinAlgError("NaN residual")
        steps += 1
        D = Q * Q / (2.0 * h[:, None])
        K = AT * h - (AT * y) @ D  # ∂F1/∂y
        D.flat[diagonal] += z / y  # G = D + diag(z/y)
        W = np.linalg.solve(D, np.column_stack([A, -F2 - F3 / y]))  # dy = W (dx, 1)
        KW = K @ W
        dx = np.linalg.solve(KW[:, :n], -F1 - KW[:, n])
        dy = W[:, :n] @ dx + W[:, n]
        dz = (-F3 - z * dy) / y
        v, dv = np.concatenate([slack, y, z]), np.concatenate([-A @ dx, dy, dz])
        shrink = dv < 0
        bound = float(np.min(-v[shrink] / dv[shrink])) if shrink.any() else np.inf
        alpha = min(1.0, max(0.95, 1.0 - residual) * bound)
        x += alpha * dx
        y += alpha * dy
        z += alpha * dz
    return np.linalg.inv(A.T @ (A * y[:, None])), x, steps


NOMINAL, FILTERED, OUTSIDE, JOINT, ROW, CALLER_QP, BAD_INPUT = range(7)  # QP2.run's codes


class QP2:
    """The C kernels' `QP2` (its doc in `_kernels.c`): the filter's step for a polytope over
    buffers held for its lifetime, in numpy. It never solves the QP itself: `run` returns
    CALLER_QP where the C kernels call daqp's C API (`daqp` is accepted and unused). One that
    was not initialised, or whose last `__init__` failed, refuses to run (RuntimeError)."""

    _ready = False  # True after an __init__ that succeeded

    def __init__(
        self, placements: _F, Jt: _F, parents: _I, offsets: _F, eroded: _F, radii: _F,
        reach: _F, support: _F, v_max: _F, g_lo: _F, g_hi: _F, limit: _F, W: _F, w_up: _F,
        q: _F, u_p: _F, u: _F, q_next: _F, P: _F, P_next: _F, h: _F, cand: _F, flat: _I,
        rows: _F, upper: _F, lower: _F, gamma: float, joint_gamma: float, slack: float,
        noise: float, dt: float, yaw_index: int, locked_yaw: float, feasible_tol: float,
        primal_tol: float, update_motion: Callable[[_F], object],
        update_positions: Callable[[_F], object], daqp: tuple[int, int] | None, /,
    ) -> None:
        self._ready = False
        names = ("placements", "Jt", "parents", "offsets", "eroded", "radii", "reach", "support",
                 "v_max", "g_lo", "g_hi", "limit", "W", "w_up", "q", "u_p", "u", "q_next", "P",
                 "P_next", "h", "cand", "flat", "rows", "upper", "lower")
        arrays = _arrays((placements, Jt, parents, offsets, eroded, radii, reach, support, v_max,
                          g_lo, g_hi, limit, W, w_up, q, u_p, u, q_next, P, P_next, h, cand, flat,
                          rows, upper, lower), "ddqddddddddddd" + "wwwwwwwwQwww", names)
        (self._place, self._Jt, self._parents, self._offsets, self._eroded, self._radii,
         self._reach, self._support, self._v_max, self._g_lo, self._g_hi, self._limit, self._W,
         self._w_up, self._q, self._u_p, self._u, self._q_next, self._P, self._P_next, self._h,
         self._cand, self._flat, self._rows, self._upper, self._lower) = arrays
        k, nv, w, pairs = self._parents.size, self._v_max.size, self._w_up.size, self._flat.size
        nj = self._place.size // 12
        ok = (self._place.size == 12 * nj and _dims(self._Jt, 2, nv, 6)
              and _dims(self._parents, 1, k) and _dims(self._offsets, 2, k, 3)
              and _dims(self._support, 2, k, nv) and _dims(self._W, 2, 3, w * nv)
              and _dims(self._cand, 2, pairs, nv) and _dims(self._rows, 2, pairs + w, nv)
              and _dims(self._P, 2, k, 3) and _dims(self._P_next, 2, k, 3)
              and self._h.size == pairs and self._upper.size == self._lower.size == nv + pairs + w
              and nv >= 1 and k >= 1 and pairs % k == 0 and yaw_index < nv
              and all(_dims(a, 1, k) for a in (self._eroded, self._radii, self._reach))
              and all(_dims(a, 1, nv) for a in (self._v_max, self._g_lo, self._g_hi, self._limit,
                                                self._q, self._u_p, self._u, self._q_next))
              and bool(((self._parents >= 0) & (self._parents < nj)).all()))
        _need(ok, "QP2: shapes")
        _need(callable(update_motion) and callable(update_positions),
              "QP2: update_motion and update_positions must be callable")
        self._motion, self._positions = update_motion, update_positions
        self._k, self._nv, self._w, self._pairs = k, nv, w, pairs
        self._gamma, self._joint_gamma, self._slack, self._noise = gamma, joint_gamma, slack, noise
        self._dt, self._yaw_index, self._locked_yaw = dt, yaw_index, locked_yaw
        self._m, self._info = 0, (0, 0, -1, 0.0, 0.0, -1)
        self._lift = _lift(self._parents, self._offsets, nj)
        self._set: tuple[np.ndarray, np.ndarray] | None = None
        self._ready = True

    def _check_ready(self, what: str) -> None:
        if not self._ready:
            raise RuntimeError(f"{what}: this QP2 is not initialised (its __init__ did not "
                               "complete)")

    def _inputs(self, q: Any, u_p: Any) -> bool:
        """Copy q and u_p (float64 (nv,), finite, |u_p| ≤ limit) to the buffers; False (nothing
        copied) for anything else."""
        try:
            q, u_p = _arrays((q, u_p), "dd", ("q", "u_p"))
        except ValueError:
            return False
        nv = self._nv
        if not (_dims(q, 1, nv) and _dims(u_p, 1, nv) and inputs_ok(q, u_p, self._limit)):
            return False
        self._q[:], self._u_p[:] = q, u_p
        return True

    def run(self, q: Any, u_p: Any, A: _F, b: _F, /) -> tuple[int, bytearray | None]:
        """The step for (q, u_p, A, b): (code, the record or None)."""
        self._check_ready("QP2.run")
        if not self._inputs(q, u_p):
            return BAD_INPUT, None
        self._motion(self._q)
        code = self._solve(A, b)
        return code, self.finish() if code == NOMINAL else None

    def _solve(self, A: _F, b: _F) -> int:
        """QP2 after FK at q: NOMINAL (u = u_p, q_next written), OUTSIDE, JOINT, ROW or
        CALLER_QP (the buffers hold the stacked QP)."""
        self._set = None  # until A and b pass
        A, b = _arrays((A, b), "dd", ("A", "b"))
        k, nv, m = self._k, self._nv, b.size
        _need(m >= 1 and _dims(A, 2, m, 3) and _dims(b, 1, m) and k * m == self._pairs,
              "QP2.run: shapes")
        self._set, self._m, self._info = (A, b), m, (0, 0, -1, 0.0, 0.0, -1)
        P, h = self._P, self._h.reshape(k, m)
        _apply_lift(self._lift, self._place, P)
        barriers(P, A, b, self._eroded, h)
        if not np.minimum.reduce(h, None) >= 0:
            h_r = np.empty_like(h)
            barriers(P, A, b, self._radii, h_r)
            if not np.minimum.reduce(h_r, None) >= 0:
                return OUTSIDE
        lb, ub = self._lower[:nv], self._upper[:nv]
        joint = bounds(self._q, self._g_lo, self._g_hi, self._joint_gamma, self._v_max,
                       self._slack, lb, ub)
        if joint >= 0:
            self._info = (0, 0, -1, 0.0, 0.0, joint)
            return JOINT
        n = candidates(h, self._reach, self._flat)
        polytope_rows(P, self._Jt, A, self._flat[:n], self._cand[:n])
        yaw = self._locked_yaw if self._yaw_index < 0 else float(self._q[self._yaw_index])
        kept, r, worst, d, reach = stack(
            self._cand[:n], self._flat, h, self._support, self._v_max, self._rows,
            self._upper[nv:], self._W, self._w_up, gamma=self._gamma, noise=self._noise,
            cos_yaw=math.cos(yaw), sin_yaw=math.sin(yaw))
        self._info = (kept, r, worst, d, reach, -1)
        if worst >= 0:
            return ROW
        if not violation(self._rows[:r], self._upper[: nv + r], self._lower[: nv + r],
                         self._u_p, False) <= 0.0:  # NaN included
            return CALLER_QP
        self._u[:] = self._u_p
        np.multiply(self._u, self._dt, out=self._q_next)
        self._q_next += self._q
        return NOMINAL

    def finish(self) -> bytearray | None:
        """FK at q_next, then None if an edge point's barrier is negative (or NaN), else the
        record [u, P, P_next, rows kept, their bounds (float64), their pairs (int64)]."""
        self._check_ready("QP2.finish")
        _need(self._set is not None, "QP2.finish: no step before it")
        A, b = self._set  # type: ignore[misc]
        self._positions(self._q_next)
        _apply_lift(self._lift, self._place, self._P_next)
        h = np.empty((self._k, self._m))
        barriers(self._P_next, A, b, self._radii, h)
        if not np.minimum.reduce(h, None) >= 0:
            return None
        kept = self._info[0]
        parts = (self._u, self._P, self._P_next, self._rows[:kept], self._upper[self._nv :][:kept])
        return bytearray(b"".join(p.tobytes() for p in parts) + self._flat[:kept].tobytes())

    def info(self) -> tuple[int, int, int, float, float, int]:
        """(kept, total, worst, worst_d, worst_reach, joint) of the last solve."""
        return self._info
