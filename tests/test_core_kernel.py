"""The compiled kernel of the catenary step (fmu_catenary/kernel.c, the extension module
fmu_catenary_kernel built by ``pip install .``): built where a C compiler is, never used stale,
each of its functions equal to the numpy formulas it replaces, and wrong arrays refused with
an exception, never a crash. Its use inside the step is compared with the reference step in
tests/test_core_fast_paths.py."""
import shutil
import sys
import sysconfig
import types

import numpy as np
import pytest

from fmu_catenary import kernel as kernel_mod
from fmu_catenary.kernel import KERNEL

needs_kernel = pytest.mark.skipif(KERNEL is None, reason="fmu_catenary_kernel is not built")


def test_the_compiled_kernel_is_built_and_current():
    """`pip install .` builds the kernel wherever a C compiler is (setup.py: optional, for
    machines without one), from the kernel.c beside fmu_catenary/kernel.py."""
    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    if not any(shutil.which(c) for c in (cc, "cc", "gcc", "clang")):
        pytest.skip("no C compiler: the numpy code steps")
    assert KERNEL is not None, kernel_mod.STATUS
    assert kernel_mod.STATUS == "compiled" and KERNEL.API == kernel_mod.API


def test_a_stale_foreign_or_missing_kernel_is_not_used(monkeypatch):
    """A module built from another kernel.c, of another API, or none at all: None (numpy)."""
    good = KERNEL.SOURCE_SHA256 if KERNEL is not None else None
    cases = {"built from another kernel.c": types.SimpleNamespace(API=kernel_mod.API, SOURCE_SHA256="0" * 64),
             "API 99": types.SimpleNamespace(API=99, SOURCE_SHA256=good),
             "not built": None}                       # sys.modules[name] = None: ImportError
    for why, module in cases.items():
        monkeypatch.setitem(sys.modules, "fmu_catenary_kernel", module)
        mod, status = kernel_mod._load()
        assert mod is None and why.split()[0] in status, (why, status)


@needs_kernel
def test_each_kernel_function_equals_the_numpy_formula():
    """On random arrays (n = 1000 + a remainder, 1-3 contact points, strided rows as the line's
    shape lookups give them): the same numbers to 1e-13 of their scale."""
    rng = np.random.default_rng(5)
    k = KERNEL
    for n, n_p in ((1013, 1), (1248, 2), (37, 3)):
        X, C3, C4, bd = (rng.standard_normal(s) for s in ((4, n), (2, 3, n), (2, 4, n), (2, n)))
        wide = rng.standard_normal((n_p, n + 1))
        P, ws = wide[:, :n], wide[:, n].copy()             # rows of stride n + 1
        b1, F, ref = rng.standard_normal(n), rng.standard_normal(n_p), rng.standard_normal(n)

        def close(a, b):
            assert np.allclose(a, b, rtol=0, atol=1e-13 * max(1.0, np.abs(b).max()))

        Y = np.zeros((4, n))
        k.combine(C3, X, Y)
        close(Y[:2], np.einsum("ijn,jn->in", C3, X[:3]))
        w, Cpp = np.empty(n_p), np.empty((n_p, n_p))
        k.contact(P, Y[0], b1, ws, w, Cpp)
        close(w, P @ Y[0] + ws)
        close(Cpp, (P * b1) @ P.T)
        before = Y.copy()
        L = n // 6
        bound = k.forces(F, P, bd, Y, ref, L, 2.0, 3.0)
        close(Y[2], F @ P)
        close(Y[:2], before[:2] + bd * (F @ P))
        d = Y[0] - ref
        close(bound, 2.0 * np.linalg.norm(d[:L]) + 3.0 * np.linalg.norm(d[L:]))
        assert k.forces(F, P, bd, Y.copy(), ref, -1, 2.0, 3.0) == -1.0    # no proof asked
        X2, Y2 = X.copy(), np.zeros((4, n))
        k.given(F, P, C4, X2, Y2, ref, L, 1.0, 1.0)
        X2[3] = F @ P                                      # X[3]: scratch for the end force
        close(Y2[:2], np.einsum("ijn,jn->in", C4, X2))
        close(Y2[2], F @ P)
        Q = np.vstack([P, rng.standard_normal((7, n))])
        r, v = np.empty(len(Q)), np.empty(n_p)
        k.probe(Q, X[0], X[1], n_p, ws, r, v)
        close(r, Q @ X[0] + np.r_[ws, np.zeros(7)])
        close(v, P @ X[1])
        rows = rng.standard_normal((9, n))
        out = np.empty(n)
        t = float(rng.random())
        k.hermite(rows, 3, t, out)
        h = np.array([2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, -2 * t**3 + 3 * t**2, t**3 - t**2])
        close(out, h @ rows[3:7])
        if n_p == 1:               # given1: the Hermite row, given() and probe() in one call
            rows = rng.standard_normal((9, n + 1))
            A = rng.standard_normal((5, n))
            ext, out3 = np.empty(n + 1), np.full(3, np.nan)
            X3, Y3 = X.copy(), np.zeros((4, n))
            bound = k.given1(rows, 3, t, float(F[0]), C4, X3, Y3, ref, L, 2.0, 3.0, A, ext, out3)
            close(ext, h @ rows[3:7])
            p1 = ext[:n]
            X3[3] = F[0] * p1
            close(Y3[:2], np.einsum("ijn,jn->in", C4, X3))
            close(Y3[2], F[0] * p1)
            d = Y3[0] - ref
            close(bound, 2.0 * np.linalg.norm(d[:L]) + 3.0 * np.linalg.norm(d[L:]))
            close(out3, [p1 @ Y3[0] + ext[n], p1 @ Y3[1], (A @ Y3[0]).max()])
            out1 = np.empty(3)                  # no proof asked, no arms: the largest uplift 0
            assert k.given1(rows, 3, t, float(F[0]), C4, X.copy(), np.zeros((4, n)), ref, -1, 2.0,
                            3.0, A[:0], ext, out1) == -1.0
            close(out1, [out3[0], out3[1], 0.0])

@needs_kernel
def test_the_kernel_screen_margin_is_the_float32_elongation_minus_its_threshold():
    """screen(): the smallest margin e32_j - thr_j (float32 sums of B32 . float32(eta[:K]),
    within the proof's own rounding bound of numpy's float32 product) and the candidates
    margin < 0; NaN for a state that float32 cannot hold."""
    rng = np.random.default_rng(6)
    nd, n, K = 45, 300, 225
    B32 = rng.standard_normal((nd, K)).astype(np.float32)
    ct = np.abs(rng.standard_normal((2, nd))) * 1e-3
    smin = rng.standard_normal(nd) * 0.1
    eta = rng.standard_normal(n)
    x32, flag = np.empty(K, dtype=np.float32), np.empty(nd)
    m = KERNEL.screen(eta, B32, ct, smin, x32, flag)
    e32 = (B32 @ eta[:K].astype(np.float32)).astype(float)
    thr = np.linalg.norm(eta[:K]) * ct[0] + np.linalg.norm(eta[K:]) * ct[1] + smin
    tol = 1.1 * (K + 3) * 2.0**-24 * np.linalg.norm(B32.astype(float), axis=1) * np.linalg.norm(eta[:K])
    margin = e32 - thr
    assert np.array_equal(x32, eta[:K].astype(np.float32))
    assert abs(m - margin.min()) <= 2 * tol.max()
    sure = np.abs(margin) > 2 * tol                    # away from 0 by more than the rounding
    assert np.array_equal(flag[sure] == 1.0, margin[sure] < 0)
    assert np.isnan(KERNEL.screen(np.full(n, 1e31), B32, ct, smin, x32, flag))
    assert np.isnan(KERNEL.screen(np.full(n, np.nan), B32, ct, smin, x32, flag))


@needs_kernel
def test_the_kernel_refuses_wrong_arrays_with_an_exception_not_a_crash():
    """Wrong dtype, shape, layout, a read-only output, too few arguments, an output sharing
    memory with an input: TypeError, ValueError or BufferError, and the process goes on."""
    k, n = KERNEL, 64
    X, Y, C3 = np.zeros((4, n)), np.zeros((4, n)), np.zeros((2, 3, n))
    ro = np.zeros((4, n))
    ro.flags.writeable = False
    bad = [lambda: k.combine(C3.astype(np.float32), X, Y),
           lambda: k.combine(C3, X[:2], Y),
           lambda: k.combine(C3, X, Y[:, :10]),
           lambda: k.combine(C3, X, ro),
           lambda: k.combine(C3, np.asfortranarray(X), Y),
           lambda: k.combine(C3, X),
           lambda: k.combine(C3, [1.0, 2.0], Y),
           lambda: k.hermite(np.zeros((3, n)), 0, 0.5, np.empty(n)),    # 4 rows needed
           lambda: k.hermite(np.zeros((9, n)), -1, 0.5, np.empty(n)),
           lambda: k.hermite(np.zeros((9, n)), 0, 0.5, np.empty((1, n))),  # a vector is 1-D
           lambda: k.probe(np.zeros((3, n)), X[0], X[1], 1, np.zeros(1), np.empty(6)[::2], np.empty(1)),
           lambda: k.probe(np.zeros((3, n)), X[0], X[1], 4, np.zeros(4), np.empty(3), np.empty(4)),
           lambda: k.forces(np.zeros(2), np.zeros((1, n)), np.zeros((2, n)), Y, X[0], 3, 1.0, 1.0),
           lambda: k.forces(np.zeros(0), np.zeros((0, n)), np.zeros((2, n)), Y, X[0], 3, 1.0, 1.0),
           lambda: k.given(np.zeros(1), np.zeros((1, n)), np.zeros((2, 4, n)), X, Y, X[0], n + 1, 1.0, 1.0),
           lambda: k.given(np.zeros(1), np.zeros((1, n)), np.zeros((2, 4, n)), X, Y, X[0], "3", 1.0, 1.0),
           lambda: k.screen(X[0], np.zeros((5, 10), dtype=np.float32), np.zeros((2, 5)), np.zeros(5),
                            np.empty(10), np.empty(5)),                 # x32 not float32
           lambda: k.given1(np.zeros((9, n)), 0, 0.5, 1.0, np.zeros((2, 4, n)), X, Y, X[0], 3,   # rows: n + 1
                            1.0, 1.0, np.zeros((2, n)), np.empty(n + 1), np.empty(3)),
           lambda: k.given1(np.zeros((9, n + 1)), 6, 0.5, 1.0, np.zeros((2, 4, n)), X, Y, X[0], 3,
                            1.0, 1.0, np.zeros((2, n)), np.empty(n + 1), np.empty(3)),
           lambda: k.given1(np.zeros((9, n + 1)), 0, 0.5, 1.0, np.zeros((2, 4, n)), X, Y, X[0], 3,
                            1.0, 1.0, np.zeros((2, n - 1)), np.empty(n + 1), np.empty(3)),
           lambda: k.given1(np.zeros((9, n + 1)), 0, 0.5, 1.0, np.zeros((2, 4, n)), X, Y, X[0], 3,
                            1.0, 1.0, np.zeros((2, n)), np.empty(n + 1), np.empty(2)),
           lambda: k.given1(np.zeros((9, n + 1)), 0, 0.5, 1.0, np.zeros((2, 4, n)), X, ro, X[0], 3,
                            1.0, 1.0, np.zeros((2, n)), np.empty(n + 1), np.empty(3)),
           # outputs overlapping inputs (the loops assume disjoint buffers): refused
           lambda: k.combine(C3, X, X[1:]),
           lambda: k.given(np.zeros(1), np.zeros((1, n)), np.zeros((2, 4, n)), X, X, Y[0], 3, 1.0, 1.0),
           lambda: k.given(np.zeros(2), X[2:4], np.zeros((2, 4, n)), X, Y, np.zeros(n), 3, 1.0,
                           1.0),                                       # P holds X[3], the scratch
           lambda: k.given1(np.zeros((9, n + 1)), 0, 0.5, 1.0, np.zeros((2, 4, n)), X, Y, Y[1], 3,
                            1.0, 1.0, np.zeros((2, n)), np.empty(n + 1), np.empty(3)),
           lambda: k.given1(np.zeros((9, n + 1)), 0, 0.5, 1.0, np.zeros((2, 4, n)), X, Y, np.zeros(n), 3,
                            1.0, 1.0, np.zeros((2, n)), np.empty(n + 1), Y[0, :3]),    # out in Y
           lambda: k.hermite(ro9 := np.zeros((9, n)), 0, 0.5, ro9[5])]
    for call in bad:
        with pytest.raises((TypeError, ValueError, BufferError)):
            call()
