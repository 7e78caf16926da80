/* fmu_catenary_kernel: the arithmetic of one catenary step (fmu_catenary/model.py,
 * CatenaryModel.step, probe and _shape_ext), each a single pass over the n eigenmodes instead
 * of several numpy calls.  The same formulas as the numpy code, which stays as the reference
 * (the tests compare the two to 1e-12 relative); only the order of the sums differs.
 *
 * Every array argument is a float64 buffer (float32: the screen's B32 and x32) whose last axis
 * is contiguous (rows may have any stride; vectors are 1-D); the Python side
 * (fmu_catenary/model.py) passes only arrays it made, of the shapes named here, so the checks
 * below only guard against a caller's bug (TypeError/ValueError, never a crash).  No numpy
 * headers: the buffer protocol only.  Built by setup.py; loaded by fmu_catenary/kernel.py.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdarg.h>
#include <string.h>

#define KERNEL_API 2    /* = fmu_catenary/kernel.py's API: it refuses a module of another */

typedef struct {
    Py_buffer view;
    Py_ssize_t rows, cols, stride;   /* stride of a row, in elements */
    double *data;
} Arr;

static void release(Arr *a, int n)
{
    for (int i = 0; i < n; i++)
        if (a[i].view.obj != NULL)
            PyBuffer_Release(&a[i].view);
}

/* a 1-D (rows = 1) or 2-D float64 buffer with a contiguous last axis; a 3-D one as 2-D
 * (rows = product of the leading axes) when its leading axes are contiguous too */
static int take_as(PyObject *obj, Arr *a, int writable, const char *name, const char *fmt)
{
    int flags = PyBUF_STRIDES | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &a->view, flags) < 0) {
        a->view.obj = NULL;
        return -1;
    }
    Py_buffer *v = &a->view;
    Py_ssize_t size = fmt[0] == 'f' ? 4 : 8;
    if (v->itemsize != size || v->format == NULL || strcmp(v->format, fmt) != 0
        || v->ndim < 1 || v->ndim > 3 || v->strides[v->ndim - 1] != size) {
        PyErr_Format(PyExc_TypeError, "%s: a %s array with a contiguous last axis", name,
                     size == 4 ? "float32" : "float64");
        return -1;
    }
    a->cols = v->shape[v->ndim - 1];
    a->rows = 1;
    a->stride = a->cols;
    if (v->ndim >= 2) {
        a->stride = v->strides[v->ndim - 2] / size;
        for (int d = 0; d < v->ndim - 1; d++)
            a->rows *= v->shape[d];
        if (v->ndim == 3 && v->strides[0] != v->shape[1] * v->strides[1]) {
            PyErr_Format(PyExc_TypeError, "%s: leading axes not contiguous", name);
            return -1;
        }
        if (v->strides[v->ndim - 2] % size) {
            PyErr_Format(PyExc_TypeError, "%s: misaligned rows", name);
            return -1;
        }
    }
    a->data = (double *)v->buf;       /* float32 data: cast back by the caller */
    return 0;
}

static int take(PyObject *obj, Arr *a, int writable, const char *name)
{
    return take_as(obj, a, writable, name, "d");
}

/* a contiguous 1-D buffer (float64, or float32 for fmt "f") */
static int vec_as(PyObject *obj, Arr *a, int writable, const char *name, const char *fmt)
{
    if (take_as(obj, a, writable, name, fmt) < 0)
        return -1;
    if (a->view.ndim != 1) {
        PyErr_Format(PyExc_TypeError, "%s: a 1-D array", name);
        return -1;
    }
    return 0;
}

static int vec(PyObject *obj, Arr *a, int writable, const char *name)
{
    return vec_as(obj, a, writable, name, "d");
}

static int need(int ok, const char *what)
{
    if (!ok)
        PyErr_Format(PyExc_ValueError, "fmu_catenary_kernel: %s", what);
    return ok;
}

/* x86-64 with GCC or clang on Linux: each hot loop also in an AVX + FMA clone, chosen at load
 * time by the CPU (the sums' rounding then differs at ~1e-16 relative from the default clone) */
#if defined(__x86_64__) && defined(__linux__) && (defined(__GNUC__) || defined(__clang__))
#define CLONES __attribute__((target_clones("fma", "default")))
#else
#define CLONES
#endif

/* GCC / clang vector types (unaligned): the sums below keep 16 partial sums in registers,
 * which the compiler then maps on SSE2 or AVX (the CLONES) */
typedef double v4d __attribute__((vector_size(32), aligned(8)));
typedef float v8f __attribute__((vector_size(32), aligned(4)));

static inline double hsum4(v4d a, v4d b, v4d c, v4d d)
{
    v4d s = (a + c) + (b + d);
    return (s[0] + s[2]) + (s[1] + s[3]);
}

/* a . b in sixteen partial sums (one sum would wait on each addition) */
CLONES static double dot(const double *a, const double *b, Py_ssize_t n)
{
    v4d s0 = {0}, s1 = {0}, s2 = {0}, s3 = {0};
    Py_ssize_t i = 0;
    for (; i + 16 <= n; i += 16) {
        s0 += *(const v4d *)(a + i) * *(const v4d *)(b + i);
        s1 += *(const v4d *)(a + i + 4) * *(const v4d *)(b + i + 4);
        s2 += *(const v4d *)(a + i + 8) * *(const v4d *)(b + i + 8);
        s3 += *(const v4d *)(a + i + 12) * *(const v4d *)(b + i + 12);
    }
    double t = 0.0;
    for (; i < n; i++)
        t += a[i] * b[i];
    return hsum4(s0, s1, s2, s3) + t;
}

/* sum_i a[i] b[i] c[i], likewise */
CLONES static double dot3(const double *a, const double *b, const double *c, Py_ssize_t n)
{
    v4d s0 = {0}, s1 = {0}, s2 = {0}, s3 = {0};
    Py_ssize_t i = 0;
    for (; i + 16 <= n; i += 16) {
        s0 += *(const v4d *)(a + i) * *(const v4d *)(b + i) * *(const v4d *)(c + i);
        s1 += *(const v4d *)(a + i + 4) * *(const v4d *)(b + i + 4) * *(const v4d *)(c + i + 4);
        s2 += *(const v4d *)(a + i + 8) * *(const v4d *)(b + i + 8) * *(const v4d *)(c + i + 8);
        s3 += *(const v4d *)(a + i + 12) * *(const v4d *)(b + i + 12) * *(const v4d *)(c + i + 12);
    }
    double t = 0.0;
    for (; i < n; i++)
        t += a[i] * b[i] * c[i];
    return hsum4(s0, s1, s2, s3) + t;
}

/* sum_i (a[i] - b[i])^2 over [lo, hi), likewise */
CLONES static double dist2(const double *a, const double *b, Py_ssize_t lo, Py_ssize_t hi)
{
    v4d s0 = {0}, s1 = {0}, s2 = {0}, s3 = {0};
    Py_ssize_t i = lo;
    for (; i + 16 <= hi; i += 16) {
        v4d d0 = *(const v4d *)(a + i) - *(const v4d *)(b + i);
        v4d d1 = *(const v4d *)(a + i + 4) - *(const v4d *)(b + i + 4);
        v4d d2 = *(const v4d *)(a + i + 8) - *(const v4d *)(b + i + 8);
        v4d d3 = *(const v4d *)(a + i + 12) - *(const v4d *)(b + i + 12);
        s0 += d0 * d0;
        s1 += d1 * d1;
        s2 += d2 * d2;
        s3 += d3 * d3;
    }
    double t = 0.0;
    for (; i < hi; i++)
        t += (a[i] - b[i]) * (a[i] - b[i]);
    return hsum4(s0, s1, s2, s3) + t;
}

/* The elementwise loops below are functions of their own, hot, with restrict pointers: inside
 * the callers GCC 12 took them for cold loops (after the argument checks) and did not vectorize
 * them, one element a cycle.  The callers pass disjoint buffers (disjoint()). */
#define LOOP CLONES __attribute__((hot, noinline)) static

/* y0, y1 = C[0:4] . (x0, x1, x2, f x3), C[4:8] . (...) and y2 = f x3 for i < n: the exact step
 * of the oscillators with the end-of-step modal force f x3 (C: 8 rows of stride cs) */
LOOP void step4(const double *restrict C, Py_ssize_t cs, const double *restrict x0,
                  const double *restrict x1, const double *restrict x2, const double *restrict x3,
                  double f, double *restrict y0, double *restrict y1, double *restrict y2,
                  Py_ssize_t n)
{
    for (Py_ssize_t i = 0; i < n; i++) {
        double fp = f * x3[i];
        y0[i] = C[i] * x0[i] + C[cs + i] * x1[i] + C[2 * cs + i] * x2[i] + C[3 * cs + i] * fp;
        y1[i] = C[4 * cs + i] * x0[i] + C[5 * cs + i] * x1[i] + C[6 * cs + i] * x2[i] + C[7 * cs + i] * fp;
        y2[i] = fp;
    }
}

/* y0, y1 = C[0:3] . (x0, x1, x2), C[3:6] . (...) for i < n (C: 6 rows of stride cs) */
LOOP void combine3(const double *restrict C, Py_ssize_t cs, const double *restrict x0,
                     const double *restrict x1, const double *restrict x2, double *restrict y0,
                     double *restrict y1, Py_ssize_t n)
{
    for (Py_ssize_t i = 0; i < n; i++) {
        y0[i] = C[i] * x0[i] + C[cs + i] * x1[i] + C[2 * cs + i] * x2[i];
        y1[i] = C[3 * cs + i] * x0[i] + C[4 * cs + i] * x1[i] + C[5 * cs + i] * x2[i];
    }
}

/* out = h0 q[0] + h1 q[s] + h2 q[2 s] + h3 q[3 s] for i < n: a cubic Hermite row */
LOOP void hermite_row(const double *restrict q, Py_ssize_t s, double t, double *restrict out,
                        Py_ssize_t n)
{
    double t2 = t * t, t3 = t2 * t;
    double h0 = 2 * t3 - 3 * t2 + 1, h1 = t3 - 2 * t2 + t, h2 = -2 * t3 + 3 * t2, h3 = t3 - t2;
    for (Py_ssize_t j = 0; j < n; j++)
        out[j] = h0 * q[j] + h1 * q[s + j] + h2 * q[2 * s + j] + h3 * q[3 * s + j];
}

/* the bytes an array spans */
static void span(const Arr *a, const char **lo, const char **hi)
{
    Py_ssize_t size = a->view.itemsize;
    *lo = (const char *)a->data;
    *hi = *lo + (a->rows > 0 ? ((a->rows - 1) * a->stride + a->cols) * size : 0);
}

/* true if the written array w shares no byte with any of the k arrays after it */
static int disjoint(const Arr *w, int k, ...)
{
    const char *wl, *wh;
    span(w, &wl, &wh);
    va_list ap;
    va_start(ap, k);
    int ok = 1;
    for (int i = 0; i < k && ok; i++) {
        const char *l, *h;
        span(va_arg(ap, const Arr *), &l, &h);
        ok = wh <= l || h <= wl;
    }
    va_end(ap);
    return ok;
}

/* combine(C, X, Y): Y[i] = sum_{j<3} C[i, j] X[j] for i = 0, 1: the exact step of every
 * eigen-oscillator without the end-of-step forces; C (2, 3, n), X (>= 3, n), Y (>= 2, n) */
CLONES static PyObject *combine(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Arr a[3] = {{{0}}};
    PyObject *res = NULL;
    if (!need(nargs == 3, "combine(C, X, Y)"))
        return NULL;
    if (take(args[0], &a[0], 0, "C") || take(args[1], &a[1], 0, "X") || take(args[2], &a[2], 1, "Y"))
        goto done;
    Py_ssize_t n = a[1].cols;
    if (!need(a[0].rows == 6 && a[0].cols == n && a[1].rows >= 3 && a[2].rows >= 2 && a[2].cols == n,
              "combine: shapes") || !need(disjoint(&a[2], 2, &a[0], &a[1]), "combine: Y overlaps C or X"))
        goto done;
    Py_ssize_t cs = a[0].stride, xs = a[1].stride;
    combine3(a[0].data, cs, a[1].data, a[1].data + xs, a[1].data + 2 * xs, a[2].data,
             a[2].data + a[2].stride, n);
    res = Py_NewRef(Py_None);
done:
    release(a, 3);
    return res;
}

/* contact(P, eta, b1, ws, w, Cpp): w[k] = P[k] . eta + ws[k] and Cpp[k, l] = sum_i P[k, i]
 * b1[i] P[l, i], the free end-of-step heights and the compliance of the contact points;
 * P (np, n), eta (n), b1 (n), ws (np), w (np), Cpp (np, np) */
CLONES static PyObject *contact(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Arr a[6] = {{{0}}};
    PyObject *res = NULL;
    if (!need(nargs == 6, "contact(P, eta, b1, ws, w, Cpp)"))
        return NULL;
    if (take(args[0], &a[0], 0, "P") || vec(args[1], &a[1], 0, "eta") || vec(args[2], &a[2], 0, "b1")
        || vec(args[3], &a[3], 0, "ws") || vec(args[4], &a[4], 1, "w") || take(args[5], &a[5], 1, "Cpp"))
        goto done;
    Py_ssize_t np_ = a[0].rows, n = a[0].cols;
    if (!need(a[1].cols == n && a[2].cols == n && a[3].rows * a[3].cols == np_
              && a[4].rows * a[4].cols == np_ && a[5].rows * a[5].cols == np_ * np_, "contact: shapes"))
        goto done;
    const double *eta = a[1].data, *b1 = a[2].data;
    Py_ssize_t ws_step = a[3].rows > 1 ? a[3].stride : 1, w_step = a[4].rows > 1 ? a[4].stride : 1;
    for (Py_ssize_t k = 0; k < np_; k++) {
        const double *pk = a[0].data + k * a[0].stride;
        a[4].data[k * w_step] = dot(pk, eta, n) + a[3].data[k * ws_step];
        for (Py_ssize_t l = 0; l <= k; l++) {
            const double *pl = a[0].data + l * a[0].stride;
            double s = dot3(pk, b1, pl, n);
            Py_ssize_t cs = a[5].rows > 1 ? a[5].stride : np_;
            a[5].data[k * cs + l] = a[5].data[l * cs + k] = s;
        }
    }
    res = Py_NewRef(Py_None);
done:
    release(a, 6);
    return res;
}

/* load(F, P, out): out = sum_k F[k] P[k], the modal load of the contact forces; F (np), P (np, n) */
static int load(const Arr *F, const Arr *P, double *out)
{
    Py_ssize_t np_ = P->rows, n = P->cols, fs = F->rows > 1 ? F->stride : 1;
    if (!need(np_ >= 1 && F->rows * F->cols == np_, "forces: shapes"))
        return -1;
    const double *p0 = P->data;
    double f0 = F->data[0];
    for (Py_ssize_t i = 0; i < n; i++)
        out[i] = f0 * p0[i];
    for (Py_ssize_t k = 1; k < np_; k++) {
        const double *pk = P->data + k * P->stride;
        double fk = F->data[k * fs];
        for (Py_ssize_t i = 0; i < n; i++)
            out[i] += fk * pk[i];
    }
    return 0;
}

/* the reference proof of _limit_candidates: b_L ||d[:L]|| + b_H ||d[L:]||, d = eta - ref */
static double ref_bound(const double *eta, const double *ref, Py_ssize_t n, Py_ssize_t L, double bL, double bH)
{
    return sqrt(dist2(eta, ref, 0, L)) * bL + sqrt(dist2(eta, ref, L, n)) * bH;
}

/* forces(F, P, bd, Y, ref, L, bL, bH) -> bound: Y[2] = sum_k F[k] P[k], Y[0:2] += bd * Y[2]
 * (the end-of-step forces' share of the step), then the reference proof of the new eta = Y[0]
 * against ref (split at L; -1.0 when L < 0).  F (np), P (np, n), bd (2, n), Y (>= 3, n), ref (n) */
CLONES static PyObject *forces(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Arr a[5] = {{{0}}};
    PyObject *res = NULL;
    if (!need(nargs == 8, "forces(F, P, bd, Y, ref, L, bL, bH)"))
        return NULL;
    Py_ssize_t L = PyLong_AsSsize_t(args[5]);
    double bL = PyFloat_AsDouble(args[6]), bH = PyFloat_AsDouble(args[7]);
    if (PyErr_Occurred())
        return NULL;
    if (vec(args[0], &a[0], 0, "F") || take(args[1], &a[1], 0, "P") || take(args[2], &a[2], 0, "bd")
        || take(args[3], &a[3], 1, "Y") || vec(args[4], &a[4], 0, "ref"))
        goto done;
    Py_ssize_t n = a[1].cols;
    if (!need(a[2].rows == 2 && a[2].cols == n && a[3].rows >= 3 && a[3].cols == n
              && a[4].cols == n && L <= n, "forces: shapes"))
        goto done;
    double *Y0 = a[3].data, *Y1 = Y0 + a[3].stride, *Y2 = Y1 + a[3].stride;
    if (load(&a[0], &a[1], Y2) < 0)
        goto done;
    const double *b0 = a[2].data, *b1 = a[2].data + a[2].stride;
    for (Py_ssize_t i = 0; i < n; i++) {
        Y0[i] += b0[i] * Y2[i];
        Y1[i] += b1[i] * Y2[i];
    }
    res = PyFloat_FromDouble(L < 0 ? -1.0 : ref_bound(Y0, a[4].data, n, L, bL, bH));
done:
    release(a, 5);
    return res;
}

/* given(F, P, C, X, Y, ref, L, bL, bH) -> bound: the step with the end-of-step forces given:
 * X[3] = sum_k F[k] P[k], Y[0:2] = sum_{j<4} C[:, j] X[j], Y[2] = X[3], then the reference proof
 * of Y[0] as in forces().  C (2, 4, n), X (4, n), Y (>= 3, n).  X[3] is scratch (the next
 * step's start force is Y[2]): with one contact point it is not written */
CLONES static PyObject *given(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Arr a[6] = {{{0}}};
    PyObject *res = NULL;
    if (!need(nargs == 9, "given(F, P, C, X, Y, ref, L, bL, bH)"))
        return NULL;
    Py_ssize_t L = PyLong_AsSsize_t(args[6]);
    double bL = PyFloat_AsDouble(args[7]), bH = PyFloat_AsDouble(args[8]);
    if (PyErr_Occurred())
        return NULL;
    if (vec(args[0], &a[0], 0, "F") || take(args[1], &a[1], 0, "P") || take(args[2], &a[2], 0, "C")
        || take(args[3], &a[3], 1, "X") || take(args[4], &a[4], 1, "Y") || vec(args[5], &a[5], 0, "ref"))
        goto done;
    Py_ssize_t n = a[1].cols, xs = a[3].stride, cs = a[2].stride;
    if (!need(a[2].rows == 8 && a[2].cols == n && a[3].rows == 4 && a[3].cols == n
              && a[4].rows >= 3 && a[4].cols == n && a[5].cols == n && L <= n, "given: shapes")
        || !need(disjoint(&a[4], 4, &a[1], &a[2], &a[3], &a[5]) && disjoint(&a[3], 3, &a[0], &a[1], &a[2]),
                 "given: Y or X overlaps another array"))
        goto done;
    double *X = a[3].data, *Y0 = a[4].data, *Y1 = Y0 + a[4].stride, *Y2 = Y1 + a[4].stride;
    const double *C = a[2].data, *X0 = X, *X1 = X + xs, *X2 = X + 2 * xs;
    if (a[1].rows == 1 && a[0].cols == 1)            /* one point: its load formed on the way */
        step4(C, cs, X0, X1, X2, a[1].data, a[0].data[0], Y0, Y1, Y2, n);
    else {
        double *X3 = X + 3 * xs;
        if (load(&a[0], &a[1], X3) < 0)
            goto done;
        step4(C, cs, X0, X1, X2, X3, 1.0, Y0, Y1, Y2, n);
    }
    res = PyFloat_FromDouble(L < 0 ? -1.0 : ref_bound(Y0, a[5].data, n, L, bL, bH));
done:
    release(a, 6);
    return res;
}

/* probe(Q, eta, deta, np, ws, r, v): r[k] = Q[k] . eta (+ ws[k] for k < np), v[k] = Q[k] . deta
 * for k < np: the contact heights and rates, then the uplifts at the arms of Q's other rows */
CLONES static PyObject *probe(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Arr a[6] = {{{0}}};
    PyObject *res = NULL;
    if (!need(nargs == 7, "probe(Q, eta, deta, np, ws, r, v)"))
        return NULL;
    Py_ssize_t np_ = PyLong_AsSsize_t(args[3]);
    if (np_ == -1 && PyErr_Occurred())
        return NULL;
    if (take(args[0], &a[0], 0, "Q") || vec(args[1], &a[1], 0, "eta") || vec(args[2], &a[2], 0, "deta")
        || vec(args[4], &a[3], 0, "ws") || vec(args[5], &a[4], 1, "r") || vec(args[6], &a[5], 1, "v"))
        goto done;
    Py_ssize_t nq = a[0].rows, n = a[0].cols;
    if (a[0].view.ndim == 1)
        nq = 1;
    if (!need(a[1].cols == n && a[2].cols == n && np_ >= 0 && np_ <= nq && a[3].rows * a[3].cols == np_
              && a[4].rows * a[4].cols == nq && a[5].rows * a[5].cols == np_, "probe: shapes"))
        goto done;
    Py_ssize_t ws_step = a[3].rows > 1 ? a[3].stride : 1;
    for (Py_ssize_t k = 0; k < nq; k++) {
        const double *q = a[0].data + k * a[0].stride;
        a[4].data[k] = dot(q, a[1].data, n) + (k < np_ ? a[3].data[k * ws_step] : 0.0);
        if (k < np_)
            a[5].data[k] = dot(q, a[2].data, n);
    }
    res = Py_NewRef(Py_None);
done:
    release(a, 6);
    return res;
}

/* given1(rows, r, t, f, C, X, Y, ref, L, bL, bH, A, ext, out) -> bound: the co-simulation
 * step of one contact point in one call: ext = the Hermite row of rows at (r, t) as hermite()
 * (ext[:n] the shapes P at x, ext[n] the static height there), then given() with F = [f] and
 * P = ext[:n], then probe() of the new state: out = [P . Y[0] + ext[n], P . Y[1], max_j A[j] .
 * Y[0] (0.0 without rows)], the contact height, its rate and the largest uplift at the arms
 * (valid unless a slack step follows).  rows (>= r + 4, n + 1), C (2, 4, n), X (4, n), Y (>= 3,
 * n), ref (n), A (na, n) (na >= 0), ext (n + 1), out (3) */
CLONES static PyObject *given1(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Arr a[8] = {{{0}}};
    PyObject *res = NULL;
    if (!need(nargs == 14, "given1(rows, r, t, f, C, X, Y, ref, L, bL, bH, A, ext, out)"))
        return NULL;
    Py_ssize_t r = PyLong_AsSsize_t(args[1]), L = PyLong_AsSsize_t(args[8]);
    double t = PyFloat_AsDouble(args[2]), f = PyFloat_AsDouble(args[3]);
    double bL = PyFloat_AsDouble(args[9]), bH = PyFloat_AsDouble(args[10]);
    if (PyErr_Occurred())
        return NULL;
    if (take(args[0], &a[0], 0, "rows") || take(args[4], &a[1], 0, "C") || take(args[5], &a[2], 1, "X")
        || take(args[6], &a[3], 1, "Y") || vec(args[7], &a[4], 0, "ref") || take(args[11], &a[5], 0, "A")
        || vec(args[12], &a[6], 1, "ext") || vec(args[13], &a[7], 1, "out"))
        goto done;
    Py_ssize_t n = a[2].cols, s = a[0].stride, cs = a[1].stride, xs = a[2].stride;
    Py_ssize_t na = a[5].view.ndim == 1 ? 1 : a[5].rows;
    if (!need(r >= 0 && r + 4 <= a[0].rows && a[0].cols == n + 1 && a[1].rows == 8 && a[1].cols == n
              && a[2].rows == 4 && a[3].rows >= 3 && a[3].cols == n && a[4].cols == n && L <= n
              && (na == 0 || a[5].cols == n) && a[6].cols == n + 1 && a[7].cols == 3, "given1: shapes")
        || !need(disjoint(&a[3], 6, &a[0], &a[1], &a[2], &a[4], &a[5], &a[6])
                 && disjoint(&a[6], 5, &a[0], &a[1], &a[2], &a[4], &a[5])
                 && disjoint(&a[7], 7, &a[0], &a[1], &a[2], &a[3], &a[4], &a[5], &a[6]),
                 "given1: Y, ext or out overlaps another array"))
        goto done;
    double *p = a[6].data;
    hermite_row(a[0].data + r * s, s, t, p, n + 1);
    double *Y0 = a[3].data, *Y1 = Y0 + a[3].stride, *Y2 = Y1 + a[3].stride;
    step4(a[1].data, cs, a[2].data, a[2].data + xs, a[2].data + 2 * xs, p, f, Y0, Y1, Y2, n);
    double up = 0.0;
    for (Py_ssize_t j = 0; j < na; j++) {
        double u = dot(a[5].data + j * a[5].stride, Y0, n);
        if (j == 0 || u > up)
            up = u;
    }
    a[7].data[0] = dot(p, Y0, n) + p[n];
    a[7].data[1] = dot(p, Y1, n);
    a[7].data[2] = up;
    res = PyFloat_FromDouble(L < 0 ? -1.0 : ref_bound(Y0, a[4].data, n, L, bL, bH));
done:
    release(a, 8);
    return res;
}

static inline float hsum8(v8f a, v8f b)
{
    v8f s = a + b;
    return ((s[0] + s[4]) + (s[1] + s[5])) + ((s[2] + s[6]) + (s[3] + s[7]));
}

/* out[r] = B[r] . x for r < rows (<= 4; row stride bs) in float32, sixteen partial sums a row,
 * four rows a pass (x read once) */
CLONES static void rows_dot32(const float *B, Py_ssize_t bs, int rows, const float *x, Py_ssize_t K,
                              float *out)
{
    const float *b[4];
    for (int r = 0; r < 4; r++)
        b[r] = B + (r < rows ? r : 0) * bs;     /* fewer rows: row 0 again, not stored */
    v8f s0 = {0}, s1 = {0}, s2 = {0}, s3 = {0}, t0 = {0}, t1 = {0}, t2 = {0}, t3 = {0};
    Py_ssize_t i = 0;
    for (; i + 16 <= K; i += 16) {
        v8f xa = *(const v8f *)(x + i), xb = *(const v8f *)(x + i + 8);
        s0 += *(const v8f *)(b[0] + i) * xa;
        t0 += *(const v8f *)(b[0] + i + 8) * xb;
        s1 += *(const v8f *)(b[1] + i) * xa;
        t1 += *(const v8f *)(b[1] + i + 8) * xb;
        s2 += *(const v8f *)(b[2] + i) * xa;
        t2 += *(const v8f *)(b[2] + i + 8) * xb;
        s3 += *(const v8f *)(b[3] + i) * xa;
        t3 += *(const v8f *)(b[3] + i + 8) * xb;
    }
    float e[4] = {hsum8(s0, t0), hsum8(s1, t1), hsum8(s2, t2), hsum8(s3, t3)};
    for (int r = 0; r < rows; r++) {
        float t = 0.0f;
        for (Py_ssize_t k = i; k < K; k++)
            t += b[r][k] * x[k];
        out[r] = e[r] + t;
    }
}

/* screen(eta, B32, ct, smin, x32, hit) -> m: the screen proper of _limit_candidates.  With K =
 * len(x32): x32 = float32(eta[:K]); e32_j = B32[j] . x32 (float32 sums); thr_j = ||eta[:K]||
 * ct[0, j] + ||eta[K:]|| ct[1, j] + smin[j]; margin_j = e32_j - thr_j (float64); hit[j] =
 * margin_j < 0 (a candidate); m = min_j margin_j, NaN when ||eta|| >= 1e30 or is not finite
 * (float32 could overflow: every dropper is then a candidate).  B32 (nd, K) float32, ct (2, nd),
 * smin (nd), x32 (K) float32, hit (nd) float64 (1.0 / 0.0) */
CLONES static PyObject *screen(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Arr a[6] = {{{0}}};
    PyObject *res = NULL;
    if (!need(nargs == 6, "screen(eta, B32, ct, smin, x32, hit)"))
        return NULL;
    if (vec(args[0], &a[0], 0, "eta") || take_as(args[1], &a[1], 0, "B32", "f") || take(args[2], &a[2], 0, "ct")
        || vec(args[3], &a[3], 0, "smin") || vec_as(args[4], &a[4], 1, "x32", "f") || vec(args[5], &a[5], 1, "hit"))
        goto done;
    Py_ssize_t n = a[0].cols, nd = a[1].rows, K = a[4].cols;
    if (a[1].view.ndim == 1)
        nd = 1;
    if (!need(K >= 1 && K <= n && a[1].cols == K && a[2].rows == 2 && a[2].cols == nd && a[3].cols == nd
              && a[5].cols == nd && nd >= 1, "screen: shapes"))
        goto done;
    const double *eta = a[0].data;
    double n0 = sqrt(dot(eta, eta, K)), n1 = sqrt(dot(eta + K, eta + K, n - K));
    double m = NAN;
    if (n0 + n1 < 1e30) {
        float *x = (float *)a[4].data;
        for (Py_ssize_t i = 0; i < K; i++)
            x[i] = (float)eta[i];
        const float *B = (const float *)a[1].data;
        const double *c0 = a[2].data, *c1 = a[2].data + a[2].stride, *smin = a[3].data;
        m = INFINITY;
        float e32[4];
        for (Py_ssize_t j0 = 0; j0 < nd; j0 += 4) {          /* four rows a pass: x read once */
            int rows = nd - j0 < 4 ? (int)(nd - j0) : 4;
            rows_dot32(B + j0 * a[1].stride, a[1].stride, rows, x, K, e32);
            for (int r = 0; r < rows; r++) {
                Py_ssize_t j = j0 + r;
                double thr = n0 * c0[j] + n1 * c1[j] + smin[j];
                double margin = (double)e32[r] - thr;
                a[5].data[j] = margin < 0.0 ? 1.0 : 0.0;
                if (margin < m)
                    m = margin;
            }
        }
    }
    res = PyFloat_FromDouble(m);
done:
    release(a, 6);
    return res;
}

/* hermite(rows, r, t, out): out = h0 rows[r] + h1 rows[r+1] + h2 rows[r+2] + h3 rows[r+3], the
 * cubic Hermite weights of t in [0, 1] on the table rows (value, slope*dx, value, slope*dx) */
CLONES static PyObject *hermite(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    Arr a[2] = {{{0}}};
    PyObject *res = NULL;
    if (!need(nargs == 4, "hermite(rows, r, t, out)"))
        return NULL;
    Py_ssize_t r = PyLong_AsSsize_t(args[1]);
    double t = PyFloat_AsDouble(args[2]);
    if (PyErr_Occurred())
        return NULL;
    if (take(args[0], &a[0], 0, "rows") || vec(args[3], &a[1], 1, "out"))
        goto done;
    Py_ssize_t n = a[0].cols;
    if (!need(r >= 0 && r + 4 <= a[0].rows && a[1].cols == n && a[1].rows == 1, "hermite: shapes"))
        goto done;
    if (!need(disjoint(&a[1], 1, &a[0]), "hermite: out overlaps rows"))
        goto done;
    hermite_row(a[0].data + r * a[0].stride, a[0].stride, t, a[1].data, n);
    res = Py_NewRef(Py_None);
done:
    release(a, 2);
    return res;
}

static PyMethodDef methods[] = {
    {"combine", (PyCFunction)(void (*)(void))combine, METH_FASTCALL, "Y[0:2] = sum_j C[:, j] X[j] (3 terms)"},
    {"contact", (PyCFunction)(void (*)(void))contact, METH_FASTCALL, "free heights w and compliance Cpp"},
    {"forces", (PyCFunction)(void (*)(void))forces, METH_FASTCALL, "end-of-step forces into Y; reference bound"},
    {"given", (PyCFunction)(void (*)(void))given, METH_FASTCALL, "the step with forces given; reference bound"},
    {"probe", (PyCFunction)(void (*)(void))probe, METH_FASTCALL, "contact heights, rates and uplifts"},
    {"given1", (PyCFunction)(void (*)(void))given1, METH_FASTCALL, "one contact point: shapes, step, probe"},
    {"screen", (PyCFunction)(void (*)(void))screen, METH_FASTCALL, "the float32 dropper screen"},
    {"hermite", (PyCFunction)(void (*)(void))hermite, METH_FASTCALL, "cubic Hermite row of the tables"},
    {NULL, NULL, 0, NULL}
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "fmu_catenary_kernel",
    "The arithmetic of one catenary step in C (see fmu_catenary/kernel.py).", -1, methods
};

PyMODINIT_FUNC PyInit_fmu_catenary_kernel(void)
{
    PyObject *m = PyModule_Create(&module);
#ifndef KERNEL_SOURCE_SHA256
#define KERNEL_SOURCE_SHA256 ""
#endif
    if (m != NULL && (PyModule_AddIntConstant(m, "API", KERNEL_API) < 0
                      || PyModule_AddStringConstant(m, "SOURCE_SHA256", KERNEL_SOURCE_SHA256) < 0)) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
