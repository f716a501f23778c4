/* The safety filter's per-tick loops (QP2 rows, bounds and checks) in C, and the Newton loop of
 * IRIS's maximum-volume inscribed ellipsoid (`mvie`, called by mobile_arm.planning.regions).
 *
 * Each function does what a handful of small numpy calls did, in one pass over the data, and
 * writes into the caller's preallocated buffers: no allocation on the hot path. Arrays are
 * C-contiguous float64 (indices int64) of the documented shapes, each checked, so a wrong shape
 * is a ValueError, never a read or write out of bounds. The Python callers
 * (`mobile_arm.safety.cbf`, `mobile_arm.safety.safe_sets`, `mobile_arm.safety.qp`) document
 * the maths; they call through `mobile_arm.safety.kernels`, which uses the numpy fallback
 * `_numpy_kernels.py` (same rules) where this extension was not built. Stable ABI (3.11+).
 */
#define PY_SSIZE_T_CLEAN
#ifndef Py_LIMITED_API
#define Py_LIMITED_API 0x030B0000 /* the stable ABI of 3.11 (its first with the buffer protocol) */
#endif
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

typedef struct {
    Py_buffer view;
    Py_ssize_t n; /* number of items */
} Array;

/* Borrow obj's buffer as a C-contiguous array of 8-byte items of kind 'd' (double) or 'q'
 * (int64); writable if asked. Returns 0 with a Python error set on failure. */
static int get_array(PyObject *obj, Array *a, char kind, int writable, const char *name)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &a->view, flags) < 0) {
        PyErr_Format(PyExc_ValueError, "%s: need a C-contiguous%s array", name,
                     writable ? " writable" : "");
        return 0;
    }
    const char *f = a->view.format ? a->view.format : "B";
    if (*f == '<' || *f == '=' || *f == '@') f++;
    int ok = a->view.itemsize == 8 &&
             (kind == 'd' ? strcmp(f, "d") == 0 : (strcmp(f, "q") == 0 || strcmp(f, "l") == 0));
    if (!ok) {
        PyBuffer_Release(&a->view);
        PyErr_Format(PyExc_ValueError, "%s: need %s items, got format %s", name,
                     kind == 'd' ? "float64" : "int64", f);
        return 0;
    }
    a->n = a->view.len / 8;
    return 1;
}

/* Whether a has ndim dimensions of sizes d0 (and d1); a size of −1 matches any. */
static int dims(const Array *a, int ndim, Py_ssize_t d0, Py_ssize_t d1)
{
    const Py_ssize_t *shape = a->view.shape;
    if (a->view.ndim != ndim || !shape) return 0;
    return (d0 < 0 || shape[0] == d0) && (ndim < 2 || d1 < 0 || shape[1] == d1);
}

static Py_ssize_t rows_of(const Array *a) { return a->view.ndim ? a->view.shape[0] : 0; }

/* get_array for each of o[i] by spec[i]: 'd' float64, 'w' writable float64, 'q' int64,
 * 'Q' writable int64; names[i] for the error. Returns 0 (the ones got are released by the
 * caller's `release`) on the first failure. */
static int get_arrays(PyObject **o, Array *a, const char *spec, const char *const *names)
{
    for (int i = 0; spec[i]; i++) {
        char c = spec[i];
        if (!get_array(o[i], &a[i], c == 'd' || c == 'w' ? 'd' : 'q', c == 'w' || c == 'Q',
                       names[i]))
            return 0;
    }
    return 1;
}

static int need(int ok, const char *what)
{
    if (!ok) PyErr_Format(PyExc_ValueError, "kernel: %s", what);
    return ok;
}

#define D(a) ((double *)(a).view.buf)
#define Q(a) ((int64_t *)(a).view.buf)

static void release(Array *arrays, int n)
{
    for (int i = 0; i < n; i++)
        if (arrays[i].view.obj) PyBuffer_Release(&arrays[i].view);
}

/* out[i,j] = b_j − r_i − a_j·p_i for P (k,3), A (m,3), b (m,), r (k,); returns the smallest
 * value, NaN if any is NaN (+inf without values). */
static double barrier_values(const double *P, const double *A, const double *b, const double *r,
                             Py_ssize_t k, Py_ssize_t m, double *out)
{
    double low = INFINITY;
    for (Py_ssize_t i = 0; i < k; i++) {
        const double *p = P + 3 * i;
        for (Py_ssize_t j = 0; j < m; j++) {
            const double *n = A + 3 * j;
            double h = b[j] - r[i] - (n[0] * p[0] + n[1] * p[1] + n[2] * p[2]);
            out[i * m + j] = h;
            if (h < low || isnan(h)) low = h; /* a NaN sticks: nothing is < it */
        }
    }
    return low;
}

/* barriers(P (k,3), A (m,3), b (m,), radii (k,), out (k,m)): out[k,j] = b_j − r_k − a_j·p_k */
static PyObject *barriers(PyObject *self, PyObject *args)
{
    PyObject *o[5];
    Array a[5] = {0};
    if (!PyArg_ParseTuple(args, "OOOOO", &o[0], &o[1], &o[2], &o[3], &o[4])) return NULL;
    PyObject *result = NULL;
    if (!get_arrays(o, a, "ddddw", (const char *[]){"P", "A", "b", "radii", "out"})) goto done;
    Py_ssize_t k = a[3].n, m = a[2].n;
    if (!need(dims(&a[0], 2, k, 3) && dims(&a[1], 2, m, 3) && dims(&a[2], 1, m, -1) &&
                  dims(&a[3], 1, k, -1) && dims(&a[4], 2, k, m),
              "barriers: shapes"))
        goto done;
    barrier_values(D(a[0]), D(a[1]), D(a[2]), D(a[3]), k, m, D(a[4]));
    result = Py_NewRef(Py_None);
done:
    release(a, 5);
    return result;
}

/* Row i of out (n,nv), for the pair flat_i = k·m + j, is a_j·J_lin + (p_k × a_j)·J_ang (Jt
 * (nv,6): per joint the linear, then the angular Jacobian column). Returns 0 on a pair index
 * outside [0, k·m) (the rows before it are written). */
static int cbf_rows(const double *P, const double *Jt, const double *A, const int64_t *flat,
                    Py_ssize_t n, Py_ssize_t k, Py_ssize_t m, Py_ssize_t nv, double *out)
{
    for (Py_ssize_t i = 0; i < n; i++) {
        if (!(flat[i] >= 0 && flat[i] < k * m)) return 0;
        const double *p = P + 3 * (flat[i] / m), *c = A + 3 * (flat[i] % m);
        double x[3] = {p[1] * c[2] - p[2] * c[1], p[2] * c[0] - p[0] * c[2],
                       p[0] * c[1] - p[1] * c[0]};
        for (Py_ssize_t v = 0; v < nv; v++) {
            const double *j = Jt + 6 * v;
            out[i * nv + v] = c[0] * j[0] + c[1] * j[1] + c[2] * j[2] + x[0] * j[3] +
                              x[1] * j[4] + x[2] * j[5];
        }
    }
    return 1;
}

/* polytope_rows(P (k,3), Jt (nv,6), A (m,3), flat (n,), out (n,nv)): row i, for the pair
 * flat_i = k·m + j, is a_j·J_lin + (p_k × a_j)·J_ang (Jt = the joint Jacobian transposed:
 * linear, then angular, per joint). */
static PyObject *polytope_rows(PyObject *self, PyObject *args)
{
    PyObject *o[5];
    Array a[5] = {0};
    if (!PyArg_ParseTuple(args, "OOOOO", &o[0], &o[1], &o[2], &o[3], &o[4])) return NULL;
    PyObject *result = NULL;
    if (!get_arrays(o, a, "dddqw", (const char *[]){"P", "Jt", "A", "flat", "out"})) goto done;
    Py_ssize_t k = rows_of(&a[0]), nv = rows_of(&a[1]), m = rows_of(&a[2]), n = a[3].n;
    if (!need(dims(&a[0], 2, k, 3) && dims(&a[1], 2, nv, 6) && dims(&a[2], 2, m, 3) &&
                  dims(&a[3], 1, n, -1) && dims(&a[4], 2, n, nv),
              "polytope_rows: shapes"))
        goto done;
    if (!need(cbf_rows(D(a[0]), D(a[1]), D(a[2]), Q(a[3]), n, k, m, nv, D(a[4])),
              "polytope_rows: pair index out of range"))
        goto done;
    result = Py_NewRef(Py_None);
done:
    release(a, 5);
    return result;
}

/* The pairs i·m + j with h_ij < reach_i, in order, written to flat; returns their count. */
static Py_ssize_t candidate_pairs(const double *h, const double *reach, Py_ssize_t k,
                                  Py_ssize_t m, int64_t *flat)
{
    Py_ssize_t n = 0;
    for (Py_ssize_t i = 0; i < k; i++)
        for (Py_ssize_t j = 0; j < m; j++)
            if (h[i * m + j] < reach[i]) flat[n++] = i * m + j;
    return n;
}

/* candidates(h (k,m), reach (k,), flat (≥ k·m,)) -> n: the pairs k·m + j with h_kj < reach_k,
 * in order, written to flat[:n]. */
static PyObject *candidates(PyObject *self, PyObject *args)
{
    PyObject *o[3];
    Array a[3] = {0};
    if (!PyArg_ParseTuple(args, "OOO", &o[0], &o[1], &o[2])) return NULL;
    PyObject *result = NULL;
    if (!get_arrays(o, a, "ddQ", (const char *[]){"h", "reach", "flat"})) goto done;
    Py_ssize_t k = a[1].n, m = a[0].view.ndim == 2 ? a[0].view.shape[1] : -1, n = 0;
    if (!need(dims(&a[0], 2, k, m) && dims(&a[1], 1, k, -1) && dims(&a[2], 1, -1, -1) &&
                  a[2].n >= a[0].n,
              "candidates: shapes"))
        goto done;
    n = candidate_pairs(D(a[0]), D(a[1]), k, m, Q(a[2]));
    result = PyLong_FromSsize_t(n);
done:
    release(a, 3);
    return result;
}

/* What `stack_rows` found: rows kept, the pair that cannot hold (−1: none), its d and reach. */
typedef struct {
    Py_ssize_t kept, worst;
    double worst_d, worst_reach;
} Stacked;

/* The barrier rows of `stack` (below) from C (n,nv) for the pairs flat[:n]; the wheel rows
 * follow when every row can hold. Returns 0 on a pair index outside [0, k·m). */
static int stack_rows(const double *C, int64_t *flat, Py_ssize_t n, const double *h,
                      Py_ssize_t k, Py_ssize_t m, const double *support, const double *v_max,
                      Py_ssize_t nv, double *rows, double *upper, const double *W,
                      const double *w_up, Py_ssize_t w, double gamma, double noise, double cy,
                      double sy, Stacked *out)
{
    Py_ssize_t kept = 0, worst = -1;
    double worst_slack = -noise, worst_d = 0.0, worst_reach = 0.0;
    for (Py_ssize_t i = 0; i < n; i++) {
        int64_t pair = flat[i];
        if (!(pair >= 0 && pair < k * m)) return 0;
        const double *c = C + i * nv, *s = support + (pair / m) * nv;
        double *row = rows + kept * nv;
        double reach = 0.0, norm2 = 0.0, d = gamma * h[pair];
        for (Py_ssize_t v = 0; v < nv; v++) {
            double x = c[v] * s[v];
            row[v] = x;
            reach += fabs(x) * v_max[v];
            norm2 += x * x;
        }
        if (reach + d < worst_slack) {
            worst_slack = reach + d;
            worst = pair, worst_d = d, worst_reach = reach;
        }
        if (reach > (d > noise ? d : noise)) { /* it can bind: keep it, unit norm */
            double inv = 1.0 / sqrt(norm2);
            for (Py_ssize_t v = 0; v < nv; v++) row[v] *= inv;
            upper[kept] = d * inv;
            flat[kept++] = pair;
        }
    }
    if (worst < 0) {
        double trig[3] = {cy, sy, 1.0};
        for (Py_ssize_t i = 0; i < w * nv; i++)
            rows[kept * nv + i] =
                trig[0] * W[i] + trig[1] * W[w * nv + i] + trig[2] * W[2 * w * nv + i];
        memcpy(upper + kept, w_up, (size_t)w * sizeof(double));
    }
    out->kept = kept, out->worst = worst, out->worst_d = worst_d, out->worst_reach = worst_reach;
    return 1;
}

/* stack(C (n,nv), flat (≥ n,), h (k,m), support (k,nv), v_max (nv,), rows (cap,nv),
 *       upper (cap,), W (3, w·nv), w_up (w,), *, gamma, noise, cos_yaw, sin_yaw)
 *   -> (kept, total, worst, worst_d, worst_reach)
 *
 * n and m come from the shapes of C and h. Barrier rows: c_i = C_i ∘ support_k
 * (k = flat_i // m), d_i = γ h[flat_i], reach_i = |c_i|·v_max. If some reach_i + d_i < −noise
 * the rows cannot hold: worst is the pair flat_i of the smallest reach_i + d_i (else −1), with
 * its d_i and reach_i. Rows with reach_i > max(d_i, noise) are written unit-norm to rows/upper
 * (c_i/‖c_i‖ ≤ d_i/‖c_i‖) and their pairs compacted into flat[:kept]; then the w wheel rows
 * (cos, sin, 1) · W and their bounds w_up follow, total = kept + w. */
static PyObject *stack(PyObject *self, PyObject *args, PyObject *kwargs)
{
    static char *keywords[] = {"C", "flat", "h", "support", "v_max", "rows", "upper", "W",
                               "w_up", "gamma", "noise", "cos_yaw", "sin_yaw", NULL};
    PyObject *o[9];
    double gamma, noise, cy, sy;
    Array a[9] = {0};
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "OOOOOOOOO$dddd", keywords, &o[0], &o[1],
                                     &o[2], &o[3], &o[4], &o[5], &o[6], &o[7], &o[8], &gamma,
                                     &noise, &cy, &sy))
        return NULL;
    PyObject *result = NULL;
    if (!get_arrays(o, a, "dQdddwwdd",
                    (const char *[]){"C", "flat", "h", "support", "v_max", "rows", "upper", "W",
                                     "w_up"}))
        goto done;
    Py_ssize_t nv = a[4].n, n = rows_of(&a[0]), k = rows_of(&a[3]), w = a[8].n;
    Py_ssize_t m = a[2].view.ndim == 2 ? a[2].view.shape[1] : -1;
    if (!need(dims(&a[0], 2, n, nv) && dims(&a[1], 1, -1, -1) && n <= a[1].n &&
                  dims(&a[2], 2, k, m) && dims(&a[3], 2, k, nv) && dims(&a[4], 1, nv, -1) &&
                  dims(&a[5], 2, -1, nv) && n + w <= rows_of(&a[5]) && dims(&a[6], 1, -1, -1) &&
                  n + w <= a[6].n && dims(&a[7], 2, 3, w * nv) && dims(&a[8], 1, w, -1),
              "stack: shapes"))
        goto done;
    Stacked s;
    if (!need(stack_rows(D(a[0]), Q(a[1]), n, D(a[2]), k, m, D(a[3]), D(a[4]), nv, D(a[5]),
                         D(a[6]), D(a[7]), D(a[8]), w, gamma, noise, cy, sy, &s),
              "stack: pair index out of range"))
        goto done;
    result = Py_BuildValue("nnndd", s.kept, s.kept + w, s.worst, s.worst_d, s.worst_reach);
done:
    release(a, 9);
    return result;
}

/* The largest excess of lo ≤ [x; A x] ≤ up (A (mA,nx)); NaN if any value is NaN, −inf with no
 * bound at all. With clip, x is first clipped in place to its simple bounds. */
static double excess(const double *A, const double *up, const double *lo, double *x,
                     Py_ssize_t nx, Py_ssize_t mA, int clip)
{
    double worst = -INFINITY;
    int nan = 0;
    for (Py_ssize_t i = 0; clip && i < nx; i++) /* a NaN stays NaN (and the answer NaN) */
        if (!isnan(x[i])) x[i] = fmin(fmax(x[i], lo[i]), up[i]);
    for (Py_ssize_t i = 0; i < nx + mA; i++) {
        double v = 0.0; /* x_i, or row i − n of A times x */
        if (i < nx)
            v = x[i];
        else
            for (Py_ssize_t j = 0; j < nx; j++) v += A[(i - nx) * nx + j] * x[j];
        double e = fmax(v - up[i], lo[i] - v);
        nan |= isnan(v) || isnan(up[i]) || isnan(lo[i]);
        if (e > worst) worst = e;
    }
    return nan ? NAN : worst;
}

/* violation(A (mA,n), upper (n+mA,), lower (n+mA,), x (n,), clip) -> float: the largest excess
 * of lower ≤ [x; A x] ≤ upper (daqp's stacked bounds: the first n are simple bounds on x);
 * NaN if any value is NaN, −inf with no bound at all. With clip, x is first clipped in place
 * to its simple bounds (x must then be writable). */
static PyObject *violation(PyObject *self, PyObject *args)
{
    PyObject *o[4];
    int clip;
    Array a[4] = {0};
    if (!PyArg_ParseTuple(args, "OOOOp", &o[0], &o[1], &o[2], &o[3], &clip)) return NULL;
    PyObject *result = NULL;
    if (!get_arrays(o, a, clip ? "dddw" : "dddd", (const char *[]){"A", "upper", "lower", "x"}))
        goto done;
    Py_ssize_t nx = a[3].n, mA = rows_of(&a[0]);
    if (!need(dims(&a[0], 2, mA, mA ? nx : -1) && dims(&a[1], 1, nx + mA, -1) &&
                  dims(&a[2], 1, nx + mA, -1) && dims(&a[3], 1, nx, -1),
              "violation: shapes"))
        goto done;
    result = PyFloat_FromDouble(excess(D(a[0]), D(a[1]), D(a[2]), D(a[3]), nx, mA, clip));
done:
    release(a, 4);
    return result;
}

/* lb = max(g_lo − γ q, −v_max), ub = min(g_hi − γ q, v_max) over n joints; returns the first
 * joint outside its limits (see `bounds`), or −1. */
static Py_ssize_t joint_bounds(const double *q, const double *g_lo, const double *g_hi,
                               double gamma, const double *v_max, double slack, Py_ssize_t n,
                               double *lb, double *ub)
{
    Py_ssize_t outside = -1;
    for (Py_ssize_t i = 0; i < n; i++) {
        double l = g_lo[i] - gamma * q[i], u = g_hi[i] - gamma * q[i];
        if (outside < 0 && !(l <= slack && u >= -slack)) outside = i;
        lb[i] = l > -v_max[i] ? l : -v_max[i];
        ub[i] = u < v_max[i] ? u : v_max[i];
    }
    return outside;
}

/* bounds(q (n,), g_lo (n,), g_hi (n,), joint_gamma, v_max (n,), slack, lb (n,), ub (n,)) -> i:
 * lb = max(g_lo − γ q, −v_max), ub = min(g_hi − γ q, v_max) (g = γ · joint limits); i is the
 * first joint outside its limits (g_lo − γ q > slack or g_hi − γ q < −slack, NaN included),
 * or −1. */
static PyObject *bounds(PyObject *self, PyObject *args)
{
    PyObject *o[6];
    double gamma, slack;
    Array a[6] = {0};
    if (!PyArg_ParseTuple(args, "OOOdOdOO", &o[0], &o[1], &o[2], &gamma, &o[3], &slack, &o[4],
                          &o[5]))
        return NULL;
    PyObject *result = NULL;
    if (!get_arrays(o, a, "ddddww", (const char *[]){"q", "g_lo", "g_hi", "v_max", "lb", "ub"}))
        goto done;
    Py_ssize_t n = a[0].n;
    int ok = 1;
    for (int i = 0; i < 6; i++) ok &= dims(&a[i], 1, n, -1);
    if (!need(ok, "bounds: shapes"))
        goto done;
    result = PyLong_FromSsize_t(
        joint_bounds(D(a[0]), D(a[1]), D(a[2]), gamma, D(a[3]), slack, n, D(a[4]), D(a[5])));
done:
    release(a, 6);
    return result;
}

/* Every q_i and u_i finite and every |u_i| ≤ limit_i. */
static int finite_within(const double *q, const double *u, const double *limit, Py_ssize_t n)
{
    int ok = 1;
    for (Py_ssize_t i = 0; ok && i < n; i++)
        ok = isfinite(q[i]) && isfinite(u[i]) && fabs(u[i]) <= limit[i];
    return ok;
}

/* inputs_ok(q (n,), u (n,), limit (n,)) -> bool: every q_i and u_i finite and every
 * |u_i| ≤ limit_i (False on NaN, and on a wrong shape). */
static PyObject *inputs_ok(PyObject *self, PyObject *args)
{
    PyObject *o[3];
    Array a[3] = {0};
    if (!PyArg_ParseTuple(args, "OOO", &o[0], &o[1], &o[2])) return NULL;
    PyObject *result = NULL;
    if (!get_arrays(o, a, "ddd", (const char *[]){"q", "u", "limit"})) goto done;
    Py_ssize_t n = a[0].n;
    int ok = dims(&a[0], 1, n, -1) && dims(&a[1], 1, n, -1) && dims(&a[2], 1, n, -1) &&
             finite_within(D(a[0]), D(a[1]), D(a[2]), n);
    result = PyBool_FromLong(ok);
done:
    release(a, 3);
    return result;
}

/* Solve the n×n system M x = r in place by Gaussian elimination with partial pivoting (M is
 * destroyed, x overwrites r; k right-hand sides, r (n,k) row-major). Returns 0 if singular. */
static int gauss(double *M, double *r, Py_ssize_t n, Py_ssize_t k)
{
    for (Py_ssize_t c = 0; c < n; c++) {
        Py_ssize_t p = c;
        for (Py_ssize_t i = c + 1; i < n; i++)
            if (fabs(M[i * n + c]) > fabs(M[p * n + c])) p = i;
        if (!(fabs(M[p * n + c]) > 0.0)) return 0;
        if (p != c) {
            for (Py_ssize_t j = 0; j < n; j++) {
                double t = M[c * n + j]; M[c * n + j] = M[p * n + j]; M[p * n + j] = t;
            }
            for (Py_ssize_t j = 0; j < k; j++) {
                double t = r[c * k + j]; r[c * k + j] = r[p * k + j]; r[p * k + j] = t;
            }
        }
        for (Py_ssize_t i = c + 1; i < n; i++) {
            double f = M[i * n + c] / M[c * n + c];
            if (f == 0.0) continue;
            for (Py_ssize_t j = c; j < n; j++) M[i * n + j] -= f * M[c * n + j];
            for (Py_ssize_t j = 0; j < k; j++) r[i * k + j] -= f * r[c * k + j];
        }
    }
    for (Py_ssize_t c = n - 1; c >= 0; c--)
        for (Py_ssize_t j = 0; j < k; j++) {
            double v = r[c * k + j];
            for (Py_ssize_t i = c + 1; i < n; i++) v -= M[c * n + i] * r[i * k + j];
            r[c * k + j] = v / M[c * n + c];
        }
    return 1;
}

/* E = (Aᵀ diag(y) A)⁻¹ for A (m,n), n ≤ 3, written to E (n,n); work (2n²). Returns 0 if
 * singular. */
static int weighted_inverse(const double *A, const double *y, Py_ssize_t m, Py_ssize_t n,
                            double *E, double *work)
{
    double *M = work;
    for (Py_ssize_t i = 0; i < n * n; i++) M[i] = 0.0, E[i] = (i % (n + 1)) == 0;
    for (Py_ssize_t r = 0; r < m; r++)
        for (Py_ssize_t i = 0; i < n; i++)
            for (Py_ssize_t j = 0; j < n; j++) M[i * n + j] += y[r] * A[r * n + i] * A[r * n + j];
    return gauss(M, E, n, n);
}

/* mvie(A (m,n), E (n,n), x (n,), tol, max_steps) -> steps: the primal-dual Newton method of
 * `mobile_arm.planning.regions` for the maximum-volume ellipsoid {x + E^½ u : ‖u‖ ≤ 1} in
 * {x : A x ≤ 1} (0 strictly inside, n ≤ 3): weights y start uniform at the ball through the
 * nearest face, slacks z at max(0.1, 1 − t h); every step solves the Newton system
 * K dy = −F1, G dy − A dx = −F2 − F3/y (m×m, then n×n) and keeps 1 − A x, y, z positive; it stops
 * when the residual is below tol with μ ≤ 1e-13, or after max_steps. E and x are NaN if a
 * system was singular. */
static PyObject *mvie(PyObject *self, PyObject *args)
{
    PyObject *o[3];
    double tol;
    int max_steps;
    Array a[3] = {0};
    if (!PyArg_ParseTuple(args, "OOOdi", &o[0], &o[1], &o[2], &tol, &max_steps)) return NULL;
    PyObject *result = NULL;
    double *mem = NULL;
    if (!get_arrays(o, a, "dww", (const char *[]){"A", "E", "x"})) goto done;
    Py_ssize_t m = rows_of(&a[0]), n = a[2].n, N = n + m, steps = 0;
    if (!need(n >= 1 && n <= 3 && m >= 1 && dims(&a[0], 2, m, n) && dims(&a[1], 2, n, n) &&
                  dims(&a[2], 1, n, -1),
              "mvie: shapes"))
        goto done;
    const double *A = D(a[0]);
    double *E = D(a[1]), *x = D(a[2]);
    mem = PyMem_Malloc(sizeof(double) *
                      (size_t)(8 * m + m * n + m * m + N * N + N + 4 * n * n + 4 * n));
    if (!mem) {
        PyErr_NoMemory();
        goto done;
    }
    double *y = mem, *z = y + m, *h = z + m, *slack = h + m, *F2 = slack + m, *F3 = F2 + m;
    double *dz = F3 + m, *ones = dz + m, *AE = ones + m, *Qm = AE + m * n, *J = Qm + m * m;
    double *rhs = J + N * N, *work = rhs + N + n * n + n, F1[3];
    int ok = 1;
    for (Py_ssize_t i = 0; i < m; i++) ones[i] = 1.0;
    for (Py_ssize_t i = 0; i < n; i++) x[i] = 0.0;
    ok = weighted_inverse(A, ones, m, n, E, work);
    double t = INFINITY;
    for (Py_ssize_t i = 0; ok && i < m; i++) {
        double q = 0.0;
        for (Py_ssize_t j = 0; j < n; j++)
            for (Py_ssize_t l = 0; l < n; l++) q += A[i * n + j] * E[j * n + l] * A[i * n + l];
        h[i] = sqrt(q);
        if (1.0 / h[i] < t) t = 1.0 / h[i];
    }
    for (Py_ssize_t i = 0; ok && i < m; i++) {
        y[i] = 1.0 / (t * t);
        z[i] = fmax(0.1, 1.0 - t * h[i]);
    }
    while (ok && steps < max_steps) {
        ok = weighted_inverse(A, y, m, n, E, work);
        if (!ok) break;
        double gap = 0.0, residual = 0.0;
        for (Py_ssize_t i = 0; i < m; i++) {
            double s = 1.0;
            for (Py_ssize_t j = 0; j < n; j++) {
                double v = 0.0;
                for (Py_ssize_t l = 0; l < n; l++) v += A[i * n + l] * E[l * n + j];
                AE[i * n + j] = v;
                s -= A[i * n + j] * x[j];
            }
            slack[i] = s;
        }
        for (Py_ssize_t i = 0; i < m; i++)
            for (Py_ssize_t j = 0; j < m; j++) {
                double v = 0.0;
                for (Py_ssize_t l = 0; l < n; l++) v += AE[i * n + l] * A[j * n + l];
                Qm[i * m + j] = v;
            }
        for (Py_ssize_t i = 0; i < m; i++) h[i] = sqrt(Qm[i * m + i]), gap += y[i] * z[i];
        gap /= (double)m;
        double mu = fmax(fmin(0.5, gap) * gap, 1e-14);
        for (Py_ssize_t j = 0; j < n; j++) {
            F1[j] = 0.0;
            for (Py_ssize_t i = 0; i < m; i++) F1[j] += A[i * n + j] * y[i] * h[i];
            residual = fmax(residual, fabs(F1[j]));
        }
        for (Py_ssize_t i = 0; i < m; i++) {
            F2[i] = slack[i] - h[i] - z[i];
            F3[i] = y[i] * z[i] - mu;
            residual = fmax(residual, fmax(fabs(F2[i]), fabs(F3[i])));
        }
        if (residual < tol && mu <= 1e-13) break;
        if (isnan(residual)) {
            ok = 0;
            break;
        }
        steps++;
        /* G = D + diag(z/y), D_ij = Q_ij² / 2h_i; K_kj = a_jk h_j − Σ_i a_ik y_i D_ij;
         * W = G⁻¹ [A, −F2 − F3/y] (m, n+1), dx = (K W_A)⁻¹ (−F1 − K W_r), dy = W (dx, 1) */
        Py_ssize_t w = n + 1;
        double *G = J, *W = J + m * m, *KW = rhs;
        for (Py_ssize_t i = 0; i < m; i++)
            for (Py_ssize_t j = 0; j < m; j++)
                G[i * m + j] = Qm[i * m + j] * Qm[i * m + j] / (2.0 * h[i]);
        for (Py_ssize_t k = 0; k < n; k++)
            for (Py_ssize_t j = 0; j < m; j++) {
                double v = 0.0;
                for (Py_ssize_t i = 0; i < m; i++) v += A[i * n + k] * y[i] * G[i * m + j];
                AE[j * n + k] = A[j * n + k] * h[j] - v; /* AE holds Kᵀ from here */
            }
        for (Py_ssize_t i = 0; i < m; i++) {
            G[i * m + i] += z[i] / y[i];
            for (Py_ssize_t k = 0; k < n; k++) W[i * w + k] = A[i * n + k];
            W[i * w + n] = -F2[i] - F3[i] / y[i];
        }
        ok = gauss(G, W, m, w);
        if (!ok) break;
        for (Py_ssize_t k = 0; k < n; k++)
            for (Py_ssize_t c = 0; c < w; c++) {
                double v = 0.0;
                for (Py_ssize_t j = 0; j < m; j++) v += AE[j * n + k] * W[j * w + c];
                KW[k * w + c] = v;
            }
        double KA[9], dxs[3];
        for (Py_ssize_t k = 0; k < n; k++) {
            for (Py_ssize_t c = 0; c < n; c++) KA[k * n + c] = KW[k * w + c];
            dxs[k] = -F1[k] - KW[k * w + n];
        }
        ok = gauss(KA, dxs, n, 1);
        if (!ok) break;
        for (Py_ssize_t i = 0; i < m; i++) {
            double v = W[i * w + n];
            for (Py_ssize_t k = 0; k < n; k++) v += W[i * w + k] * dxs[k];
            rhs[n + i] = v;
        }
        for (Py_ssize_t k = 0; k < n; k++) rhs[k] = dxs[k];
        const double *dx = rhs, *dy = rhs + n;
        double bound = INFINITY;
        for (Py_ssize_t i = 0; i < m; i++) {
            double ds = 0.0;
            for (Py_ssize_t k = 0; k < n; k++) ds -= A[i * n + k] * dx[k];
            dz[i] = (-F3[i] - z[i] * dy[i]) / y[i];
            if (ds < 0) bound = fmin(bound, -slack[i] / ds);
            if (dy[i] < 0) bound = fmin(bound, -y[i] / dy[i]);
            if (dz[i] < 0) bound = fmin(bound, -z[i] / dz[i]);
        }
        double alpha = fmin(1.0, fmax(0.95, 1.0 - residual) * bound);
        for (Py_ssize_t k = 0; k < n; k++) x[k] += alpha * dx[k];
        for (Py_ssize_t i = 0; i < m; i++) y[i] += alpha * dy[i], z[i] += alpha * dz[i];
    }
    if (ok) ok = weighted_inverse(A, y, m, n, E, work);
    if (!ok) {
        for (Py_ssize_t i = 0; i < n * n; i++) E[i] = NAN;
        for (Py_ssize_t i = 0; i < n; i++) x[i] = NAN;
    }
    result = PyLong_FromSsize_t(steps);
done:
    PyMem_Free(mem);
    release(a, 3);
    return result;
}

/* -- QP2: the filter's step for a polytope in one object ---------------------------------------
 *
 * QP2(placements, Jt, parents, offsets, eroded, radii, reach, support, v_max, g_lo, g_hi, limit,
 *     W, w_up, q, u_p, u, q_next, P, P_next, h, cand, flat, rows, upper, lower, gamma,
 *     joint_gamma, slack, noise, dt, yaw_index, locked_yaw, feasible_tol, primal_tol,
 *     update_motion, update_positions, daqp)
 * holds the buffers of one SafetyFilter and one number of faces m for its lifetime (the first 14
 * read, the rest written; `mobile_arm.safety.cbf` documents each) and the robot's FK callables
 * (`MobileArm.update_motion`, `update_positions`: Pinocchio writes the placements and Jt read
 * here). Per tick:
 *
 *   run(q, u_p, A, b) -> (code, record | None)
 *       q, u_p copied to their buffers (float64 (nv,), finite, |u_p| ≤ limit; else BAD_INPUT,
 *       nothing done); update_motion(q); the edge points P_k = placement of joint parents_k
 *       applied to offsets_k; h = barriers of the eroded points; the joint bounds; the candidate
 *       pairs, their rows, the stack; the NOMINAL test, else daqp's answer; u and
 *       q_next = u dt + q; update_positions(q_next); the edge points P_next and their barriers
 *       (true radii): the record [u (nv), P (k,3), P_next (k,3), rows kept (kept,nv), their
 *       bounds (kept,), float64; their pairs (kept,), int64], None if one is negative (or NaN).
 *       Codes: 0 NOMINAL, 1 FILTERED (with the record or None), 2 an edge point outside,
 *       3 a joint outside, 4 a row that cannot hold, 5 the QP is the caller's (daqp absent, not
 *       optimal, or its answer fails the check), 6 BAD_INPUT
 *   finish() -> record | None   after the caller solved the QP (code 5) and wrote u, q_next:
 *       update_positions(q_next) and the check, as run's end
 *   info() -> (kept, total, worst, worst_d, worst_reach, joint) of the last run
 *
 * `daqp` is (address of daqp_quadprog, address of daqp_default_settings) from daqp's extension
 * module, or None: daqp is then the caller's (code 5). The structs below are daqp 0.11's
 * (types.h, api.h); `mobile_arm.safety.qp` passes the addresses only for that version. */
typedef struct {
    int n, m, ms;
    double *H, *f, *A, *bupper, *blower;
    int *sense, *break_points;
    int nh, problem_type;
} DAQPProblem;

typedef struct {
    double primal_tol, dual_tol, zero_tol, pivot_tol, progress_tol;
    int cycle_tol, iter_limit;
    double fval_bound, eps_prox, eta_prox, rho_soft, rel_subopt, abs_subopt, sing_tol,
        refactor_tol, time_limit, w_soft;
    int eq_reduction, presolve;
} DAQPSettings;

typedef struct {
    double *x, *lam, fval, soft_slack;
    int exitflag, iter, nodes;
    double solve_time, setup_time;
} DAQPResult;

typedef void (*daqp_quadprog_fn)(DAQPResult *, DAQPProblem *, DAQPSettings *);
typedef void (*daqp_settings_fn)(DAQPSettings *);

enum { PLACE, JT, PARENT, OFFSET, ERODED, RADII, REACH, SUPPORT, VMAX, GLO, GHI, LIMIT, WROWS,
       WUP, QB, UP, UB, QNEXT, PB, PNEXT, HB, CAND, FLAT, ROWS, UPPER, LOWER, N_BUFFERS };
enum { NOMINAL, FILTERED, OUTSIDE, JOINT, ROW, CALLER_QP, BAD_INPUT };

typedef struct {
    PyObject_HEAD
    Array a[N_BUFFERS];
    Array set[2]; /* A, b of the last solve (held until the next one) */
    Py_ssize_t k, nv, nj, w, m, pairs, joint;
    double gamma, joint_gamma, slack, noise, dt, locked_yaw, feasible_tol;
    Py_ssize_t yaw_index;
    Stacked stacked;
    PyObject *motion, *positions; /* the caller's FK: update_motion(q), update_positions(q) */
    PyObject *at_q, *at_q_next;    /* their arguments: (q,), (q_next,) */
    daqp_quadprog_fn quadprog;
    DAQPSettings settings;
    double *H, *f, *x, *lam; /* daqp's: identity (nv,nv), −u_p, answer, multipliers */
    int *sense;
    int ready; /* 1 after an __init__ that succeeded; run and finish refuse to run without it */
} QP2;

static void qp2_release_set(QP2 *self)
{
    release(self->set, 2);
    memset(self->set, 0, sizeof(self->set));
}

static void qp2_dealloc(PyObject *obj)
{
    QP2 *self = (QP2 *)obj;
    PyTypeObject *type = Py_TYPE(obj);
    release(self->a, N_BUFFERS);
    qp2_release_set(self);
    Py_CLEAR(self->motion);
    Py_CLEAR(self->positions);
    Py_CLEAR(self->at_q);
    Py_CLEAR(self->at_q_next);
    PyMem_Free(self->H);
    PyMem_Free(self->sense);
    freefunc free_ = (freefunc)PyType_GetSlot(type, Py_tp_free);
    free_(obj);
    Py_DECREF(type);
}

static int qp2_init(PyObject *obj, PyObject *args, PyObject *kwargs)
{
    QP2 *self = (QP2 *)obj;
    PyObject *o[N_BUFFERS], *daqp;
    self->ready = 0; /* until every check below passed: a failed __init__ leaves no QP2 */
    static const char *const names[N_BUFFERS] = {
        "placements", "Jt", "parents", "offsets", "eroded", "radii", "reach", "support",
        "v_max", "g_lo", "g_hi", "limit", "W", "w_up", "q", "u_p", "u", "q_next", "P",
        "P_next", "h", "cand", "flat", "rows", "upper", "lower"};
    if (kwargs && PyDict_Size(kwargs)) {
        PyErr_SetString(PyExc_TypeError, "QP2 takes positional arguments only");
        return -1;
    }
    release(self->a, N_BUFFERS);
    memset(self->a, 0, sizeof(self->a));
    PyObject *motion, *positions;
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOOOOOOOOOOOOOOOdddddndddOOO", &o[0], &o[1], &o[2],
                          &o[3], &o[4], &o[5], &o[6], &o[7], &o[8], &o[9], &o[10], &o[11],
                          &o[12], &o[13], &o[14], &o[15], &o[16], &o[17], &o[18], &o[19],
                          &o[20], &o[21], &o[22], &o[23], &o[24], &o[25], &self->gamma,
                          &self->joint_gamma, &self->slack, &self->noise, &self->dt,
                          &self->yaw_index, &self->locked_yaw, &self->feasible_tol,
                          &self->settings.primal_tol, &motion, &positions, &daqp))
        return -1;
    if (!need(PyCallable_Check(motion) && PyCallable_Check(positions),
              "QP2: update_motion and update_positions must be callable"))
        return -1;
    Py_CLEAR(self->motion);
    Py_CLEAR(self->positions);
    self->motion = Py_NewRef(motion), self->positions = Py_NewRef(positions);
    double primal_tol = self->settings.primal_tol;
    if (!get_arrays(o, self->a, "ddqdddddddddddwwwwwwwwQwww", names)) return -1;
    Array *a = self->a;
    Py_ssize_t k = a[PARENT].n, nv = a[VMAX].n, w = a[WUP].n, nj = a[PLACE].n / 12;
    Py_ssize_t pairs = a[FLAT].n;
    int ok = a[PLACE].n == 12 * nj && dims(&a[JT], 2, nv, 6) && dims(&a[PARENT], 1, k, -1) &&
             dims(&a[OFFSET], 2, k, 3) && dims(&a[SUPPORT], 2, k, nv) &&
             dims(&a[WROWS], 2, 3, w * nv) && dims(&a[FLAT], 1, -1, -1) &&
             dims(&a[CAND], 2, pairs, nv) && dims(&a[ROWS], 2, pairs + w, nv) &&
             dims(&a[PB], 2, k, 3) && dims(&a[PNEXT], 2, k, 3) && a[HB].n == pairs &&
             a[UPPER].n == nv + pairs + w && a[LOWER].n == nv + pairs + w && nv >= 1 && k >= 1 &&
             pairs % k == 0 && self->yaw_index < nv;
    for (int i = ERODED; i <= REACH; i++) ok &= dims(&a[i], 1, k, -1);
    for (int i = VMAX; i <= LIMIT; i++) ok &= dims(&a[i], 1, nv, -1);
    for (int i = QB; i <= QNEXT; i++) ok &= dims(&a[i], 1, nv, -1);
    for (Py_ssize_t i = 0; ok && i < k; i++) ok = Q(a[PARENT])[i] >= 0 && Q(a[PARENT])[i] < nj;
    if (!need(ok, "QP2: shapes")) return -1;
    self->k = k, self->nv = nv, self->nj = nj, self->w = w, self->pairs = pairs;
    Py_CLEAR(self->at_q);
    Py_CLEAR(self->at_q_next);
    self->at_q = PyTuple_Pack(1, o[QB]), self->at_q_next = PyTuple_Pack(1, o[QNEXT]);
    if (!self->at_q || !self->at_q_next) return -1;
    self->quadprog = NULL;
    if (daqp != Py_None) {
        unsigned long long solve_at, settings_at;
        if (!PyArg_ParseTuple(daqp, "KK", &solve_at, &settings_at)) return -1;
        if (solve_at && settings_at) {
            self->quadprog = (daqp_quadprog_fn)(uintptr_t)solve_at;
            ((daqp_settings_fn)(uintptr_t)settings_at)(&self->settings);
            self->settings.primal_tol = primal_tol;
        }
    }
    Py_ssize_t m_all = nv + pairs + w;
    PyMem_Free(self->H);
    PyMem_Free(self->sense);
    self->H = PyMem_Calloc((size_t)(nv * nv + 2 * nv + m_all), sizeof(double));
    self->sense = PyMem_Calloc((size_t)m_all, sizeof(int));
    if (!self->H || !self->sense) {
        PyErr_NoMemory();
        return -1;
    }
    self->f = self->H + nv * nv, self->x = self->f + nv, self->lam = self->x + nv;
    for (Py_ssize_t i = 0; i < nv; i++) self->H[i * nv + i] = 1.0;
    self->ready = 1;
    return 0;
}

/* 1 if self was initialised; else 0 with a RuntimeError set (no buffers to run on). */
static int qp2_ready(const QP2 *self, const char *what)
{
    if (!self->ready)
        PyErr_Format(PyExc_RuntimeError, "%s: this QP2 is not initialised (its __init__ did "
                     "not complete)", what);
    return self->ready;
}

/* Copy q and u_p to the buffers if they are float64 (nv,), finite and |u_p| ≤ limit; 1 if so,
 * 0 (nothing copied, no error set) for anything else. */
static int qp2_inputs(QP2 *self, PyObject *q, PyObject *u_p)
{
    PyObject *o[2] = {q, u_p};
    Array in[2] = {0};
    int ok = get_arrays(o, in, "dd", (const char *[]){"q", "u_p"});
    if (!ok) PyErr_Clear();
    Py_ssize_t nv = self->nv;
    ok = ok && dims(&in[0], 1, nv, -1) && dims(&in[1], 1, nv, -1) &&
         finite_within(D(in[0]), D(in[1]), D(self->a[LIMIT]), nv);
    if (ok) {
        memcpy(D(self->a[QB]), D(in[0]), (size_t)nv * sizeof(double));
        memcpy(D(self->a[UP]), D(in[1]), (size_t)nv * sizeof(double));
    }
    release(in, 2);
    return ok;
}

/* P (k,3): edge point i at the placement of joint parents_i (12 doubles per joint: rotation
 * columns, then translation) applied to offsets_i: R t + p in fused multiply-adds, in order.
 * QP2 and the module's `edge_points` (the filter's general path) both compute the points here,
 * so the two paths see the same bits on every machine. */
static void place_points(const double *place, const int64_t *parent, const double *offset,
                         Py_ssize_t k, double *P)
{
    for (Py_ssize_t i = 0; i < k; i++) {
        const double *M = place + 12 * parent[i], *t = offset + 3 * i;
        for (int c = 0; c < 3; c++)
            P[3 * i + c] = fma(t[2], M[6 + c], fma(t[1], M[3 + c], t[0] * M[c])) + M[9 + c];
    }
}

static void edge_points(const QP2 *self, double *P)
{
    place_points(D(self->a[PLACE]), Q(self->a[PARENT]), D(self->a[OFFSET]), self->k, P);
}

/* The smallest barrier b_j − r_i − a_j·p_i (NaN if one is NaN), nothing stored. */
static double lowest_barrier(const double *P, const double *A, const double *b,
                             const double *r, Py_ssize_t k, Py_ssize_t m)
{
    double low = INFINITY;
    for (Py_ssize_t i = 0; i < k; i++)
        for (Py_ssize_t j = 0; j < m; j++) {
            const double *n = A + 3 * j, *p = P + 3 * i;
            double h = b[j] - r[i] - (n[0] * p[0] + n[1] * p[1] + n[2] * p[2]);
            if (h < low || isnan(h)) low = h;
        }
    return low;
}

/* The step after FK at q (the module's doc): a code, or −1 with an error set. */
static int qp2_solve(QP2 *self, PyObject *A_obj, PyObject *b_obj)
{
    PyObject *o[2] = {A_obj, b_obj};
    qp2_release_set(self);
    if (!get_arrays(o, self->set, "dd", (const char *[]){"A", "b"})) {
        qp2_release_set(self);
        return -1;
    }
    Array *a = self->a;
    Py_ssize_t k = self->k, nv = self->nv, w = self->w, m = self->set[1].n;
    if (!need(m >= 1 && dims(&self->set[0], 2, m, 3) && dims(&self->set[1], 1, m, -1) &&
                  k * m == self->pairs,
              "QP2.run: shapes")) {
        qp2_release_set(self);
        return -1;
    }
    self->m = m;
    self->stacked = (Stacked){0, -1, 0.0, 0.0};
    self->joint = -1;
    const double *A = D(self->set[0]), *b = D(self->set[1]), *q = D(a[QB]), *up = D(a[UP]);
    double *P = D(a[PB]), *h = D(a[HB]), *lower = D(a[LOWER]), *upper = D(a[UPPER]);
    double *rows = D(a[ROWS]), *u = D(a[UB]);
    int64_t *flat = Q(a[FLAT]);
    edge_points(self, P);
    if (!(barrier_values(P, A, b, D(a[ERODED]), k, m, h) >= 0) &&
        !(lowest_barrier(P, A, b, D(a[RADII]), k, m) >= 0))
        return OUTSIDE;
    self->joint = joint_bounds(q, D(a[GLO]), D(a[GHI]), self->joint_gamma, D(a[VMAX]),
                               self->slack, nv, lower, upper);
    if (self->joint >= 0) return JOINT;
    Py_ssize_t n = candidate_pairs(h, D(a[REACH]), k, m, flat);
    cbf_rows(P, D(a[JT]), A, flat, n, k, m, nv, D(a[CAND])); /* pairs < k·m by construction */
    double yaw = self->yaw_index >= 0 ? q[self->yaw_index] : self->locked_yaw;
    stack_rows(D(a[CAND]), flat, n, h, k, m, D(a[SUPPORT]), D(a[VMAX]), nv, rows, upper + nv,
               D(a[WROWS]), D(a[WUP]), w, self->gamma, self->noise, cos(yaw), sin(yaw),
               &self->stacked);
    if (self->stacked.worst >= 0) return ROW;
    Py_ssize_t r = self->stacked.kept + w;
    int status = NOMINAL;
    if (excess(rows, upper, lower, (double *)up, nv, r, 0) <= 0.0) {
        memcpy(u, up, (size_t)nv * sizeof(double));
    } else {
        if (!self->quadprog) return CALLER_QP;
        for (Py_ssize_t i = 0; i < nv; i++) self->f[i] = -up[i];
        memset(self->sense, 0, (size_t)(nv + r) * sizeof(int));
        DAQPProblem problem = {(int)nv, (int)(nv + r), (int)nv, self->H, self->f, rows, upper,
                               lower, self->sense, NULL, 0, 0};
        DAQPResult result = {self->x, self->lam, 0, 0, 0, 0, 0, 0, 0};
        self->quadprog(&result, &problem, &self->settings);
        if (result.exitflag != 1 ||
            !(excess(rows, upper, lower, self->x, nv, r, 1) <= self->feasible_tol))
            return CALLER_QP;
        memcpy(u, self->x, (size_t)nv * sizeof(double));
        status = FILTERED;
    }
    double *q_next = D(a[QNEXT]);
    for (Py_ssize_t i = 0; i < nv; i++) q_next[i] = u[i] * self->dt + q[i];
    return status;
}

/* FK at q_next by the caller's update_positions, then the check (the module's doc): the record,
 * None when it fails, or NULL with an error set. */
static PyObject *qp2_post(QP2 *self)
{
    Array *a = self->a;
    PyObject *done = PyObject_Call(self->positions, self->at_q_next, NULL);
    if (!done) return NULL;
    Py_DECREF(done);
    Py_ssize_t k = self->k, nv = self->nv, kept = self->stacked.kept;
    double *P_next = D(a[PNEXT]);
    edge_points(self, P_next);
    if (!(lowest_barrier(P_next, D(self->set[0]), D(self->set[1]), D(a[RADII]), k, self->m) >=
          0))
        Py_RETURN_NONE;
    Py_ssize_t n = nv + 6 * k + kept * (nv + 2);
    PyObject *record = PyByteArray_FromStringAndSize(NULL, n * (Py_ssize_t)sizeof(double));
    if (!record) return NULL;
    char *out = PyByteArray_AsString(record);
    size_t at = 0;
#define PUT(src, count, size)                                                                     \
    do {                                                                                          \
        memcpy(out + at, (src), (size_t)(count) * (size));                                        \
        at += (size_t)(count) * (size);                                                           \
    } while (0)
    PUT(D(a[UB]), nv, sizeof(double));
    PUT(D(a[PB]), 3 * k, sizeof(double));
    PUT(P_next, 3 * k, sizeof(double));
    PUT(D(a[ROWS]), kept * nv, sizeof(double));
    PUT(D(a[UPPER]) + nv, kept, sizeof(double));
    PUT(Q(a[FLAT]), kept, sizeof(int64_t));
#undef PUT
    return record;
}

static PyObject *qp2_run(PyObject *obj, PyObject *const *args, Py_ssize_t nargs)
{
    QP2 *self = (QP2 *)obj;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "QP2.run takes (q, u_p, A, b)");
        return NULL;
    }
    if (!qp2_ready(self, "QP2.run")) return NULL;
    if (!qp2_inputs(self, args[0], args[1])) return Py_BuildValue("iO", BAD_INPUT, Py_None);
    PyObject *done = PyObject_Call(self->motion, self->at_q, NULL);
    if (!done) return NULL;
    Py_DECREF(done);
    int code = qp2_solve(self, args[2], args[3]);
    if (code < 0) return NULL;
    if (code != NOMINAL && code != FILTERED) return Py_BuildValue("iO", code, Py_None);
    PyObject *record = qp2_post(self);
    if (!record) return NULL;
    return Py_BuildValue("iN", code, record);
}

static PyObject *qp2_finish(PyObject *obj, PyObject *Py_UNUSED(ignored))
{
    QP2 *self = (QP2 *)obj;
    if (!qp2_ready(self, "QP2.finish")) return NULL;
    if (!need(self->set[0].view.obj != NULL, "QP2.finish: no step before it")) return NULL;
    return qp2_post(self);
}

static PyObject *qp2_info(PyObject *obj, PyObject *Py_UNUSED(ignored))
{
    QP2 *self = (QP2 *)obj;
    Stacked s = self->stacked;
    return Py_BuildValue("nnnddn", s.kept, s.kept + self->w, s.worst, s.worst_d, s.worst_reach,
                         self->joint);
}

static PyMethodDef qp2_methods[] = {
    {"run", (PyCFunction)(void (*)(void))qp2_run, METH_FASTCALL,
     "The step for (q, u_p, A, b): (code, the record or None)."},
    {"finish", qp2_finish, METH_NOARGS, "After the caller's QP: the check; the record or None."},
    {"info", qp2_info, METH_NOARGS, "(kept, total, worst, worst_d, worst_reach, joint)."},
    {NULL, NULL, 0, NULL},
};

static PyType_Slot qp2_slots[] = {
    {Py_tp_dealloc, qp2_dealloc},
    {Py_tp_init, qp2_init},
    {Py_tp_new, PyType_GenericNew},
    {Py_tp_methods, qp2_methods},
    {Py_tp_doc, "The safety filter's step for a polytope (see mobile_arm/safety/_kernels.c)."},
    {0, NULL},
};

static PyType_Spec qp2_spec = {"mobile_arm.safety._kernels.QP2", sizeof(QP2), 0,
                               Py_TPFLAGS_DEFAULT, qp2_slots};

/* edge_points(placements (nj,4,3), parents (k,), offsets (k,3), out (k,3)): out_i = the
 * placement of joint parents_i (rotation columns, then translation) applied to offsets_i, in
 * QP2's arithmetic (`place_points`). */
static PyObject *edge_points_of(PyObject *self, PyObject *args)
{
    PyObject *o[4];
    Array a[4] = {0};
    if (!PyArg_ParseTuple(args, "OOOO", &o[0], &o[1], &o[2], &o[3])) return NULL;
    PyObject *result = NULL;
    if (!get_arrays(o, a, "dqdw", (const char *[]){"placements", "parents", "offsets", "out"}))
        goto done;
    Py_ssize_t k = a[1].n, nj = a[0].n / 12;
    int ok = a[0].n == 12 * nj && dims(&a[1], 1, k, -1) && dims(&a[2], 2, k, 3) &&
             dims(&a[3], 2, k, 3);
    for (Py_ssize_t i = 0; ok && i < k; i++) ok = Q(a[1])[i] >= 0 && Q(a[1])[i] < nj;
    if (!need(ok, "edge_points: shapes")) goto done;
    place_points(D(a[0]), Q(a[1]), D(a[2]), k, D(a[3]));
    result = Py_NewRef(Py_None);
done:
    release(a, 4);
    return result;
}

/* _daqp_solve(daqp, H (n,n), f (n,), A (m,n), upper (n+m,), lower (n+m,), x (n,)) -> flag:
 * x = argmin ½ xᵀHx + fᵀx s.t. lower ≤ [x; A x] ≤ upper (the first n simple bounds) by daqp's C
 * API at the addresses `daqp` (QP2's argument), through the structs QP2 passes it, with daqp's
 * default settings: the self-test of those structs (`mobile_arm.safety.qp.daqp_c_api`). daqp
 * may write to every array it is given. */
static PyObject *daqp_solve(PyObject *self, PyObject *args)
{
    PyObject *o[6];
    Array a[6] = {0};
    unsigned long long solve_at, settings_at;
    if (!PyArg_ParseTuple(args, "(KK)OOOOOO", &solve_at, &settings_at, &o[0], &o[1], &o[2],
                          &o[3], &o[4], &o[5]))
        return NULL;
    PyObject *result = NULL;
    int *sense = NULL;
    double *lam = NULL;
    if (!get_arrays(o, a, "wwwwww", (const char *[]){"H", "f", "A", "upper", "lower", "x"}))
        goto done;
    Py_ssize_t n = a[1].n, m = rows_of(&a[2]);
    if (!need(n >= 1 && dims(&a[0], 2, n, n) && dims(&a[2], 2, m, m ? n : -1) &&
                  dims(&a[3], 1, n + m, -1) && dims(&a[4], 1, n + m, -1) &&
                  dims(&a[5], 1, n, -1) && solve_at && settings_at,
              "_daqp_solve: shapes"))
        goto done;
    sense = PyMem_Calloc((size_t)(n + m), sizeof(int));
    lam = PyMem_Calloc((size_t)(n + m), sizeof(double));
    if (!sense || !lam) {
        PyErr_NoMemory();
        goto done;
    }
    DAQPSettings settings;
    ((daqp_settings_fn)(uintptr_t)settings_at)(&settings);
    DAQPProblem problem = {(int)n, (int)(n + m), (int)n, D(a[0]), D(a[1]), D(a[2]), D(a[3]),
                           D(a[4]), sense, NULL, 0, 0};
    DAQPResult answer = {D(a[5]), lam, 0, 0, 0, 0, 0, 0, 0};
    ((daqp_quadprog_fn)(uintptr_t)solve_at)(&answer, &problem, &settings);
    result = PyLong_FromLong(answer.exitflag);
done:
    PyMem_Free(sense);
    PyMem_Free(lam);
    release(a, 6);
    return result;
}

static PyMethodDef methods[] = {
    {"edge_points", edge_points_of, METH_VARARGS, "Edge points from the joint placements."},
    {"barriers", barriers, METH_VARARGS, "out[k, j] = b_j − r_k − a_j·p_k (polytope barriers)."},
    {"polytope_rows", polytope_rows, METH_VARARGS, "CBF rows a_j·J_lin + (p_k × a_j)·J_ang."},
    {"candidates", candidates, METH_VARARGS, "Pairs with h_kj < reach_k; returns their count."},
    {"stack", (PyCFunction)(void (*)(void))stack, METH_VARARGS | METH_KEYWORDS,
     "Mask, judge, normalise and stack QP2's rows."},
    {"violation", violation, METH_VARARGS, "Largest excess of lower ≤ [x; A x] ≤ upper."},
    {"bounds", bounds, METH_VARARGS, "Velocity bounds ∩ joint-limit barriers."},
    {"inputs_ok", inputs_ok, METH_VARARGS, "Finite q and |u| within its limit."},
    {"_daqp_solve", daqp_solve, METH_VARARGS, "One QP by daqp's C API (its ABI self-test)."},
    {"mvie", mvie, METH_VARARGS, "Maximum-volume inscribed ellipsoid, Newton steps."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "mobile_arm.safety._kernels",
    "The safety filter's per-tick loops in C (see mobile_arm/safety/_kernels.c).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__kernels(void)
{
    PyObject *mod = PyModule_Create(&module), *type = NULL;
    if (mod && (type = PyType_FromSpec(&qp2_spec)) && PyModule_AddObject(mod, "QP2", type) == 0)
        return mod;
    Py_XDECREF(type);
    Py_XDECREF(mod);
    return NULL;
}
