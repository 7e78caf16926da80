"""Modal catenary core (numpy/scipy only; no FMI).

Model (seed §2-§6). Contact wire and messenger are clamped-clamped tensioned beams described by
their analytic modes up to the cutoff (``modes.BeamModes``); the contact wire runs over the section
plus ``extra_spans`` at each end, the messenger over the section. Discrete elements couple them:

- droppers: springs between messenger and contact wire, pre-tensioned by the dead loads T0 of
  Eqs. 18-19 so the contact wire takes its design profile (presag included); in compression they
  follow the configured law: ``linear``, ``none`` (slack at zero tension) or ``buckling`` (linear
  down to -F_b = -pi^2 EI_d / L^2, then constant -F_b: seed §3.1, Fig. 3);
- registration arms: springs of Eq. 14 stiffness with 1/3 of the arm mass on the contact wire;
- masts: stiff springs holding the messenger at the interior supports (its ends are clamped);
- stitch wires (optional): tensioned beams around the interior supports, tied to the messenger,
  carrying the droppers within their length (seed §3.3);
- lumped clamp and dropper masses.

Numerics. With every dropper linear the catenary is linear: M q'' + C q' + K q = f with M, K the
wire modal matrices plus the low-rank element terms. Its generalized eigenproblem is solved once,
so the linear catenary is a set of independent oscillators eta_i (classical damping: the diagonal
of the projected damping). Each time step integrates them exactly for forces linear in time over
the step (first-order hold), which is unconditionally stable. The moving contact forces enter
through the eigenmode shapes along the contact wire, tabulated on a grid and interpolated by cubic
Hermite (values and slopes); the tables are built per span of the grid when first needed and only
the few spans around the pantographs are kept, so memory grows with the section length, not with
its square; a span's table is stored in the set-up cache, so a later run reads it instead of
building it. A dropper at its compression limit adds a corrective force pair; the
set of such droppers is found by an active-set iteration on the END-of-step state, so the dropper
states always agree with the state they produce (no energy pumping). Whether any dropper is at
its limit is first decided by a cheap screen with a proven error bound (``_limit_candidates``:
a Cauchy-Schwarz bound of the change since the last screened state, else the lowest 3/4 of the
eigenmodes in float32 and a Cauchy-Schwarz bound for the rest), and only its candidates are
checked in float64.

Set-up. The modes, dead loads and eigenmodes are computed once per catenary content and cutoff
and cached (``setup_cache``: in the process and on disk). The eigenproblem K v = lambda M v is
reduced to a standard one by M^(-1/2) = I + Q D Q^T where M is the identity plus the low-rank
lumped masses (no stitch wires), and solved by LAPACK's MRRR driver (``evr``); a catenary
symmetric about its middle splits it into its even and odd halves. The set-up may run with
several BLAS threads, stepping runs with one (``threads``).

Coordinates: ``x`` is along the section [m] (0 = first support). Heights are upward positive,
relative to the nominal contact-wire height; ``contact_height`` includes the static profile.
"""
from __future__ import annotations

import importlib
import math
import sys
import time
from collections import OrderedDict

import numpy as np
import scipy.linalg

from . import setup_cache, threads
from .contract import DEFAULT_F_CUTOFF_HZ
from .description import Catenary, CatenaryInputError
from .kernel import KERNEL
from .modes import BeamModes
from .resources import check as check_resources


def _solve(A, b):
    """np.linalg.solve(A, b); for one unknown b / A, the same number without LAPACK's call."""
    return b / A[0, 0] if len(b) == 1 else np.linalg.solve(A, b)


def _find_c_einsum():
    """numpy's C einsum without the Python wrapper of np.einsum (which costs ~1 us a call, a
    fifth of the step's product); np.einsum where numpy has it under neither name."""
    for name in ("numpy._core.multiarray", "numpy.core.multiarray"):
        try:
            return importlib.import_module(name).c_einsum
        except (ImportError, AttributeError):
            pass
    return np.einsum


c_einsum = _find_c_einsum()


def expm_stack(A):
    """Matrix exponentials of a stack of small matrices (n, k, k): scaling and squaring with a
    degree-20 Taylor polynomial, each matrix scaled to a norm <= 1 (truncation < 1e-19).
    Batched numpy, so thousands of 4x4 blocks take milliseconds."""
    norm = np.abs(A).sum(axis=2).max(axis=1)
    s = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300)))).astype(int)
    X = A / (2.0 ** s)[:, None, None]
    eye = np.broadcast_to(np.eye(A.shape[1]), A.shape)
    E = eye + X / 20.0
    for j in range(19, 0, -1):                  # Horner: I + X/1 (I + X/2 (... (I + X/20)))
        E = eye + (X @ E) / j
    for k in range(int(s.max(initial=0))):
        sel = s > k
        E[sel] = E[sel] @ E[sel]
    return E


SYMMETRY_TOL = 1e-10  # even-odd coupling / stiffness scale below which a catenary counts as symmetric
KERNEL_RANK_TOL = 1e-15  # relative singular-value cut of the table kernels (entry error ~1e-13)
TABLE_DX_M = 0.2  # grid spacing of the contact-wire shape tables [m] (cubic Hermite: error ~(k dx)^4/384)


def _positions(x) -> np.ndarray:
    """Contact positions as a 1-D float array [m]."""
    x = np.asarray(x, dtype=float)
    return x if x.ndim == 1 else x.reshape(-1)


#: dropper_step_ratio below which the droppers' slack state at the end of a step is unique
STEP_RATIO_MAX = 1.0


def dropper_step_ratio(B_drop, b1, k) -> float:
    """The largest eigenvalue of K = k B diag(b1) B^T [-]: the dropper stiffness k [N/m] times
    the droppers' compliance over one step (B: dropper elongations per eigen-coordinate; b1:
    end displacement of each eigen-oscillator per unit end force in the step, first-order hold).
    The slack droppers at the end of a step solve a linear complementarity problem with the
    matrix I - K; below 1 it is positive definite and the answer unique (the active set of
    ``CatenaryModel._active_set`` finds it), at 1 or above it may have several or none."""
    nd, n = B_drop.shape
    if not nd:
        return 0.0
    K = np.zeros((nd, nd))
    for lo in range(0, n, 64):              # in slices of modes: small temporaries (no peak)
        Bb = B_drop[:, lo:lo + 64] * np.sqrt(np.maximum(b1[lo:lo + 64], 0.0))  # b1 > 0 (1 - sinc)
        K += Bb @ Bb.T
    return float(k * np.linalg.eigvalsh(K)[-1])


def design_profile(section, x):
    """Design height of the contact wire at section positions x [m]: parabolic presag per span,
    plus the support rises (``section.support_rise_mm``) interpolated linearly between supports."""
    x = np.asarray(x, dtype=float)
    u = np.mod(x, section.span_length_m) / section.span_length_m
    h = -section.presag_per_span * section.span_length_m * 4 * u * (1 - u)
    if section.support_rise_mm:
        supports = section.span_length_m * np.arange(section.n_spans + 1)
        h = h + 1e-3 * np.interp(x, supports, section.support_rise_mm)
    return h


def eigen_low_rank_mass(w2, U, k, m):
    """Eigenpairs (lambda, Phi) of K Phi = M Phi diag(lambda), Phi^T M Phi = I, for
    K = diag(w2) + U diag(k) U^T and M = I + U diag(m) U^T (m >= 0, few nonzero: rank r).

    M^(-1/2) = I + Q D Q^T (Q: n x r), so A = M^(-1/2) K M^(-1/2) costs O(n^2 r) and the
    standard problem goes to LAPACK's MRRR driver ('evr'), the fastest here (the generalised
    'gvd' takes ~1.6x as long)."""
    n = len(w2)
    K = (U * k) @ U.T
    K.flat[::n + 1] += w2
    im = np.nonzero(m)[0]
    Q, R = np.linalg.qr(U[:, im] * np.sqrt(m[im]))
    mu, V = np.linalg.eigh(R @ R.T)
    Q = Q @ V
    d = 1.0 / np.sqrt(1.0 + np.maximum(mu, 0.0)) - 1.0     # M^(-1/2) = I + Q diag(d) Q^T
    KQ = K @ Q
    Y = KQ * d + 0.5 * Q @ ((d[:, None] * (Q.T @ KQ)) * d)
    K += Y @ Q.T                                             # A = K + Y Q^T + Q Y^T
    K += Q @ Y.T
    del KQ, Y
    lam, Phi = scipy.linalg.eigh(K, driver="evr", overwrite_a=True, check_finite=False)
    del K
    Phi += Q @ (d[:, None] * (Q.T @ Phi))                   # back to K v = lambda M v
    return lam, Phi


def table_grid(l, span_length_m):
    """(grid points, spacing [m], rows of a block) of the shape tables over a wire of length l."""
    n = max(1, round(l / TABLE_DX_M)) + 1
    dx = l / (n - 1)
    return n, dx, max(2, round(span_length_m / dx))


LONG_SETUP_S = 2.0   # a set-up expected or found to be longer shows its stages on a terminal
LONG_EIGEN_N = 1700  # coordinates from which the eigenproblem alone takes about that long (2 cores)


class SetupProgress:
    """Stages of a set-up: to ``callback(stage, fraction)`` if given, else one line each on
    stderr when it is a terminal and the set-up is expected or found to take > LONG_SETUP_S."""

    def __init__(self, callback=None):
        self.callback, self.t0, self.shown = callback, time.perf_counter(), False

    def __call__(self, stage: str, fraction: float, expect_long: bool = False) -> None:
        if self.callback is not None:
            self.callback(stage, fraction)
            return
        elapsed = time.perf_counter() - self.t0
        if (self.shown or expect_long or elapsed > LONG_SETUP_S) and sys.stderr.isatty():
            self.shown = True
            sys.stderr.write(f"modalcat: catenary set-up {100 * fraction:3.0f} % ({elapsed:5.1f} s): {stage}\n")
            sys.stderr.flush()


class _Setup:
    """The modal set-up of a catenary: wire modes, elements, dead loads and the eigenmodes of the
    linear catenary. ``arrays()`` returns what ``CatenaryModel`` needs (what the cache stores)."""

    def __init__(self, cat: Catenary, f_cutoff_hz: float, progress: SetupProgress):
        s, cw, mw = cat.section, cat.contact_wire, cat.messenger
        self.cat, self.f_cutoff_hz = cat, f_cutoff_hz
        self.offset = s.extra_spans * s.span_length_m
        progress("wire modes", 0.0)
        self.contact = BeamModes(cat.section_length_m + 2 * self.offset, cw.tension_N, cw.EI_Nm2,
                                 cw.mass_kg_per_m, f_cutoff_hz)
        self.messenger = BeamModes(cat.section_length_m, mw.tension_N, mw.EI_Nm2,
                                   mw.mass_kg_per_m, f_cutoff_hz)
        self.support_x = np.array(cat.support_x, dtype=float)
        self.dropper_x = np.array(cat.dropper_x, dtype=float)
        progress("droppers, arms, masts", 0.05)
        self._assemble()
        progress("dead loads", 0.07)
        self._static()
        n = self.contact.n + self.n_up
        progress(f"eigenmodes of {n} coordinates", 0.15, expect_long=n >= LONG_EIGEN_N)
        self._eigen()
        progress("shape-table kernels", 0.97)
        self._kernels(span_length_m=s.span_length_m)
        progress("done", 1.0)

    def _kernels(self, span_length_m):
        """Truncated SVDs of the table kernels cos(a_i xi_k), sin(a_i xi_k) on a block's grid
        (``CatenaryModel._table_block``): U^T (r x n_c) and V Sigma (rows x r) of each."""
        _, dx, B = table_grid(self.contact.l, span_length_m)
        xi = (np.arange(B + 1) - B / 2) * dx
        for name, K in (("c", np.cos(np.outer(self.contact.a, xi))), ("s", np.sin(np.outer(self.contact.a, xi)))):
            u, sv, vt = np.linalg.svd(K, full_matrices=False)
            r = int(np.count_nonzero(sv > KERNEL_RANK_TOL * sv[0]))
            setattr(self, f"kernel_U{name}", u[:, :r].T.copy())
            setattr(self, f"kernel_V{name}", vt[:r].T * sv[:r])

    def arrays(self) -> dict:
        keep = ("T0", "F_buckle", "q_static_c", "q_static_u", "design_height", "arm_reactions_N",
                "dropper_length_m", "eig_omega", "eig_c", "B_drop", "B_arm", "c_drop", "el_k",
                "el_c", "el_m", "i_arm", "i_drop", "shape_coef", "kernel_Uc", "kernel_Vc", "kernel_Us",
                "kernel_Vs")
        return {"contact_a": self.contact.a, "contact_coef": self.contact.coef,
                "messenger_a": self.messenger.a, "messenger_coef": self.messenger.coef,
                "weight_contact_N": np.array(self.weight_contact_N),
                **{k: getattr(self, k) for k in keep}}

    # ------------------------------------------------------------------ assembly
    def _pc(self, x):
        """Contact-wire modal shapes at section positions x: (nc, len(x))."""
        return self.contact.shapes_at(np.asarray(x, dtype=float) + self.offset)

    def _upper(self):
        """The wires the droppers hang from: the messenger and the stitch wires (seed §3.3).

        A stitch wire is a tensioned beam of its own clamped modes plus its two end heights r_a,
        r_b (linear shapes), tied to the messenger by stiff springs at both ends; it hangs at
        every interior support, and the droppers within its length hang from it. Sets the base
        mass/stiffness matrices, the per-coordinate wire damping and the gravity load of these
        coordinates, and ``self._stitch`` = [(x_a, x_b, modes, first index)].
        """
        cat, g = self.cat, self.cat.section.gravity_mps2
        mw, nm = cat.messenger, self.messenger.n
        sizes, self._stitch = [nm], []
        st = cat.stitch_wires
        if len(st) > 1:
            raise CatenaryInputError(f"{cat.source}: stitch_wire: give at most one [[stitch_wire]] "
                                     f"(it hangs at every interior support), got {len(st)}")
        for xs in (self.support_x[1:-1] if st else []):
            sw = st[0]
            modes = BeamModes(sw.length_m, sw.tension_N, sw.EI_Nm2, sw.mass_kg_per_m, self.f_cutoff_hz)
            self._stitch.append((xs - sw.length_m / 2, xs + sw.length_m / 2, modes, sum(sizes)))
            sizes.append(modes.n + 2)
        n_up = sum(sizes)
        M, K = np.eye(n_up), np.zeros((n_up, n_up))
        K[:nm, :nm] = np.diag(self.messenger.omega ** 2)
        c = np.zeros(n_up)
        c[:nm] = mw.damping_alpha_per_s + mw.damping_beta_s * self.messenger.omega ** 2
        f = np.zeros(n_up)
        f[:nm] = -g * mw.mass_kg_per_m * self._wire_integral(self.messenger, 0.0, cat.section_length_m)
        xg, wg = np.polynomial.legendre.leggauss(16)
        for xa, xb, modes, o in self._stitch:
            sw, ns, l = st[0], modes.n, modes.l
            ia, ib = o + ns, o + ns + 1
            edges = np.linspace(0, l, 8 * ns + 2)
            xq = ((edges[1:] - edges[:-1])[:, None] * (xg + 1) / 2 + edges[:-1, None]).ravel()
            wq = ((edges[1:] - edges[:-1])[:, None] * wg / 2).ravel()
            Sq = modes.shapes_at(xq) * wq
            rho = sw.mass_kg_per_m
            K[o:o + ns, o:o + ns] = np.diag(modes.omega ** 2)
            M[o:o + ns, ia] = M[ia, o:o + ns] = rho * Sq @ (1 - xq / l)
            M[o:o + ns, ib] = M[ib, o:o + ns] = rho * Sq @ (xq / l)
            M[ia, ia] = M[ib, ib] = rho * l / 3
            M[ia, ib] = M[ib, ia] = rho * l / 6
            K[ia, ia] = K[ib, ib] = sw.tension_N / l
            K[ia, ib] = K[ib, ia] = -sw.tension_N / l
            c[o:o + ns] = mw.damping_alpha_per_s + mw.damping_beta_s * modes.omega ** 2
            c[[ia, ib]] = mw.damping_alpha_per_s
            f[o:o + ns] = -g * rho * Sq.sum(axis=1)
            f[[ia, ib]] = -g * rho * l / 2
        self._M_up, self._K_up, self._c_up, self._f_up = M, K, c, f
        self.n_up = n_up

    def _messenger_vec(self, x):
        v = np.zeros(self.n_up)
        v[:self.messenger.n] = self.messenger.shapes_at([x])[:, 0]
        return v

    def _upper_vec(self, x):
        """Height of the wire a dropper at section position x hangs from, per upper coordinate."""
        for xa, xb, modes, o in self._stitch:
            if xa < x < xb:
                v = np.zeros(self.n_up)
                u = (x - xa) / modes.l
                v[o:o + modes.n] = modes.shapes_at([x - xa])[:, 0]
                v[o + modes.n], v[o + modes.n + 1] = 1 - u, u
                return v
        return self._messenger_vec(x)

    def _assemble(self):
        """Element vectors U (n, L) with stiffness k, damping c and mass m per element."""
        cat, nc = self.cat, self.contact.n
        self._upper()
        self.n = nc + self.n_up
        d, ra, sp = cat.droppers, cat.registration_arms, cat.supports
        cols, k, c, m, kinds = [], [], [], [], []

        def add(vc, vu, kk, cc, mm, kind):
            cols.append(np.concatenate([vc, vu])); k.append(kk); c.append(cc); m.append(mm); kinds.append(kind)

        zc, zu = np.zeros(nc), np.zeros(self.n_up)
        Pa = self._pc(self.support_x)
        for j in range(len(self.support_x)):        # registration arms on the contact wire
            add(Pa[:, j], zu, cat.registration_arm_stiffness(), 0.0, ra.mass_fraction * ra.mass_kg, "arm")
        for x in self.support_x[1:-1]:               # masts (messenger ends are clamped)
            add(zc, self._messenger_vec(x), sp.messenger_stiffness_N_per_m,
                sp.messenger_damping_Ns_per_m, 0.0, "mast")
        for xa, xb, modes, o in self._stitch:        # stitch-wire ends tied to the messenger
            for x, i in ((xa, o + modes.n), (xb, o + modes.n + 1)):
                v = -self._messenger_vec(x)
                v[i] += 1.0
                add(zc, v, cat.stitch_wires[0].connection_stiffness_N_per_m, 0.0, 0.0, "stitch")
        Pd_c = self._pc(self.dropper_x)
        Pd_u = np.array([self._upper_vec(x) for x in self.dropper_x]).T
        for j in range(len(self.dropper_x)):         # droppers: elongation = w_upper - w_c
            add(-Pd_c[:, j], Pd_u[:, j], d.stiffness_N_per_m, d.damping_Ns_per_m, 0.0, "dropper")
        m_cc, m_cm = d.clamp_mass_contact_kg + d.mass_kg / 2, d.clamp_mass_messenger_kg + d.mass_kg / 2
        for j in range(len(self.dropper_x)):         # lumped clamp + half-dropper masses
            if m_cc > 0:
                add(Pd_c[:, j], zu, 0.0, 0.0, m_cc, "clamp")
            if m_cm > 0:
                add(zc, Pd_u[:, j], 0.0, 0.0, m_cm, "clamp")
        self.U = np.array(cols).T
        self.el_k, self.el_c, self.el_m = np.array(k), np.array(c), np.array(m)
        kinds = np.array(kinds)
        self._kinds = kinds
        self.i_arm = np.nonzero(kinds == "arm")[0]
        self.i_drop = np.nonzero(kinds == "dropper")[0]
        self._Pd_c, self._Pd_u = Pd_c, Pd_u

    def _wire_integral(self, modes: BeamModes, lo, hi):
        """Integral of each mode shape over [lo, hi] (wire coordinates) [m per modal unit]."""
        a, b, c, l = modes.a, modes.b, modes.coef, modes.l

        def prim(x):
            return (c[:, 0] * np.sin(a * x) / a - c[:, 1] * np.cos(a * x) / a
                    - c[:, 2] * np.exp(-b * x) / b + c[:, 3] * np.exp(-b * (l - x)) / b)
        return prim(hi) - prim(lo)

    def _static(self):
        """Dead-load initialisation (Eqs. 18-19) and the static state of all wires."""
        cat, s, d = self.cat, self.cat.section, self.cat.droppers
        g, cw = s.gravity_mps2, cat.contact_wire
        nc = self.contact.n
        # contact wire: stiffness = modal + registration arms; gravity over the section only (seed §9)
        k_arm = cat.registration_arm_stiffness()
        Pa = self.U[:nc, self.i_arm]
        Kc = np.diag(self.contact.omega ** 2) + k_arm * Pa @ Pa.T
        m_cc = d.clamp_mass_contact_kg + d.mass_kg / 2
        fg = (-g * cw.mass_kg_per_m * self._wire_integral(self.contact, self.offset, self.offset + cat.section_length_m)
              - g * m_cc * self._Pd_c.sum(axis=1))
        rise = np.asarray(s.support_rise_mm, dtype=float) * 1e-3
        if len(rise):                         # arms clamped at the raised heights (overlaps)
            fg = fg + k_arm * Pa @ rise
        Kc_fac = scipy.linalg.cho_factor(Kc)
        flex = self._Pd_c.T @ scipy.linalg.cho_solve(Kc_fac, self._Pd_c)      # Eq. 18 (inverse)
        y_g = self._Pd_c.T @ scipy.linalg.cho_solve(Kc_fac, fg)
        self.design_height = design_profile(s, self.dropper_x)
        if d.height_offsets_m:                                               # geometry errors
            self.design_height = self.design_height + np.asarray(d.height_offsets_m)
        self.T0 = np.linalg.solve(flex, self.design_height - y_g)               # Eq. 19
        self.q_static_c = scipy.linalg.cho_solve(Kc_fac, fg + self._Pd_c @ self.T0)
        # messenger and stitch wires: gravity, clamp weights and the dead loads pulling down;
        # masts and stitch ties as stiff springs
        m_cm = d.clamp_mass_messenger_kg + d.mass_kg / 2
        up = np.nonzero(np.isin(self._kinds, ["mast", "stitch"]))[0]
        Uu = self.U[nc:, up]
        Ku = self._K_up + (Uu * self.el_k[up]) @ Uu.T
        fu = self._f_up - self._Pd_u @ (self.T0 + g * m_cm)
        self.q_static_u = np.linalg.solve(Ku, fu)
        self.weight_contact_N = g * (cw.mass_kg_per_m * cat.section_length_m + m_cc * len(self.dropper_x))
        self.arm_reactions_N = -k_arm * (Pa.T @ self.q_static_c - (rise if len(rise) else 0.0))
        w_c = self._Pd_c.T @ self.q_static_c
        w_u = self._Pd_u.T @ self.q_static_u
        self.dropper_length_m = s.encumbrance_m + w_u - w_c
        bad = np.nonzero(self.dropper_length_m <= 0.05)[0]
        if len(bad):
            j = bad[0]
            raise CatenaryInputError(
                f"{cat.source}: droppers at x = {self.dropper_x[j]:.2f} m: static length "
                f"{self.dropper_length_m[j]:.3f} m <= 0.05 m (messenger sag exceeds section.encumbrance_m = "
                f"{s.encumbrance_m})")
        if d.compression == "linear":
            self.F_buckle = np.full(len(self.T0), np.inf)
        elif d.compression == "none":
            self.F_buckle = np.zeros(len(self.T0))
        else:
            self.F_buckle = math.pi ** 2 * d.bending_stiffness_Nm2 / self.dropper_length_m ** 2


    def _eigen(self):
        """Eigenmodes of the linear catenary (all droppers linear), mass-normalised.

        K and M are the wire modal matrices plus the element terms. Without stitch wires K is
        diagonal plus the element springs and M the identity plus the lumped masses, and
        ``eigen_low_rank_mass`` solves it. A catenary symmetric about its middle (the wire
        modes alternate even and odd about it; every element has its mirror image) does not
        couple the even and odd wire modes, so the problem splits exactly into two of half
        the size: a quarter of the work. With stitch wires: scipy's generalised solver."""
        U, nc = self.U, self.contact.n
        n = U.shape[0]
        if not self._stitch:
            w2 = np.concatenate([self.contact.omega, self.messenger.omega]) ** 2
            groups = [np.arange(n)]
            pc, pm = self.contact.parity(), self.messenger.parity()
            if pc is not None and pm is not None:
                p = np.concatenate([pc, pm])
                even, odd = np.nonzero(p > 0)[0], np.nonzero(p < 0)[0]
                coupling = max(np.abs((U[even] * self.el_k) @ U[odd].T).max(initial=0.0),
                               np.abs((U[even] * self.el_m) @ U[odd].T).max(initial=0.0))
                if coupling <= SYMMETRY_TOL * max(w2.max(), np.abs(U).max() ** 2 * self.el_k.max()):
                    groups = [even, odd]
            parts = [eigen_low_rank_mass(w2[g], U[g], self.el_k, self.el_m) for g in groups]
            lam = np.concatenate([part[0] for part in parts])
            order = np.argsort(lam, kind="stable")
            column = np.empty(n, dtype=int)
            column[order] = np.arange(n)                  # sorted position of each eigenvalue
            lam, Phi, start = lam[order], np.zeros((n, n)), 0
            for g, (lam_g, Z) in zip(groups, parts):
                Phi[np.ix_(g, column[start:start + len(g)])] = Z
                start += len(g)
            del parts, Z
        else:
            K = (U * self.el_k) @ U.T
            K.flat[:nc * (n + 1):n + 1] += self.contact.omega ** 2
            K[nc:, nc:] += self._K_up
            M = (U * self.el_m) @ U.T
            M.flat[:nc * (n + 1):n + 1] += 1.0
            M[nc:, nc:] += self._M_up
            lam, Phi = scipy.linalg.eigh(K, M, overwrite_a=True, overwrite_b=True, check_finite=False)
            del K, M
        cw = self.cat.contact_wire
        c_wire = np.concatenate([cw.damping_alpha_per_s + cw.damping_beta_s * self.contact.omega ** 2,
                                 self._c_up])
        UP = U.T @ Phi                                          # element deformation per eigenmode
        self.eig_omega = np.sqrt(np.maximum(lam, 0.0))
        self.eig_c = np.einsum("i,ij,ij->j", c_wire, Phi, Phi) + (self.el_c[:, None] * UP ** 2).sum(axis=0)
        self.B_drop = np.ascontiguousarray(UP[self.i_drop])     # (n_droppers, n)
        self.B_arm = np.ascontiguousarray(UP[self.i_arm])       # (n_arms, n)
        self.c_drop = self.el_c[self.i_drop]
        # contact-wire modal coordinates of every eigenmode, then of the static state
        self.shape_coef = np.empty((nc, n + 1))
        self.shape_coef[:, :n] = Phi[:nc]
        self.shape_coef[:, n] = self.q_static_c


_NO_SHAPES = (None, None, None)     # CatenaryModel._at's cache, empty

class CatenaryModel:
    """The catenary of ``cat`` with modes up to ``f_cutoff_hz``, serving ``n_pantographs`` (1-4).

    The set-up comes from ``setup_cache`` when the same catenary and cutoff were set up before
    (``setup_source``: "memory", "disk", "built" or "built, not stored"); ``progress(stage,
    fraction)`` receives the stages of a set-up that is computed (default: lines on a terminal
    when it takes more than about 2 s)."""

    def __init__(self, cat: Catenary, f_cutoff_hz: float = DEFAULT_F_CUTOFF_HZ, n_pantographs: int = 1, *,
                 progress=None):
        if not (isinstance(n_pantographs, int) and 1 <= n_pantographs <= 4):
            raise CatenaryInputError(f"n_pantographs = {n_pantographs!r}: must be an integer 1-4")
        if not (math.isfinite(f_cutoff_hz) and f_cutoff_hz > 0):
            raise CatenaryInputError(f"f_cutoff_hz = {f_cutoff_hz!r}: must be finite and > 0 Hz")
        check_resources(cat, f_cutoff_hz, n_pantographs)   # ResourceError before any allocation
        try:
            step_threads, setup_threads = threads.step_threads(), threads.setup_threads()
        except ValueError as exc:
            raise CatenaryInputError(str(exc)) from None
        self.cat, self.f_cutoff_hz, self.n_pantographs = cat, float(f_cutoff_hz), n_pantographs
        s, cw, mw = cat.section, cat.contact_wire, cat.messenger
        self.offset = s.extra_spans * s.span_length_m        # section x -> contact-wire coordinate
        self.section_start_m, self.section_end_m = 0.0, cat.section_length_m
        self.wave_speed_mps = cw.wave_speed_mps
        self.support_x = np.array(cat.support_x, dtype=float)
        self.dropper_x = np.array(cat.dropper_x, dtype=float)

        def build():
            with threads.limited(setup_threads):
                return _Setup(cat, self.f_cutoff_hz, SetupProgress(progress)).arrays()
        self._setup_key = setup_cache.setup_key(cat, self.f_cutoff_hz)
        arrays, self.setup_source = setup_cache.load_or_build(self._setup_key, build)
        self.contact = BeamModes.restore(cat.section_length_m + 2 * self.offset, cw.tension_N, cw.EI_Nm2,
                                         cw.mass_kg_per_m, arrays["contact_a"], arrays["contact_coef"])
        self.messenger = BeamModes.restore(cat.section_length_m, mw.tension_N, mw.EI_Nm2,
                                           mw.mass_kg_per_m, arrays["messenger_a"], arrays["messenger_coef"])
        self.n_modes_contact, self.n_modes_messenger = self.contact.n, self.messenger.n
        for name, value in arrays.items():
            if not name.startswith(("contact_", "messenger_")):
                setattr(self, name, value)
        self.weight_contact_N = float(arrays["weight_contact_N"])
        self.n = len(self.eig_omega)
        threads.pin(step_threads)
        self._init_tables()
        self._coef_cache = {}
        self._columns = {}          # dt -> {dropper: its column of K} (_dropper_columns)
        self._steps_ok = set()      # step sizes check_step accepted [s]
        self.reset()
        self._init_screen()

    def design_profile(self, x):
        """Design height of the contact wire at section positions x [m] (module function)."""
        return design_profile(self.cat.section, x)

    # ------------------------------------------------------------------ shape tables
    def _init_tables(self):
        """Grid of the contact-wire shape tables, cut into blocks of about one span each
        (``table_grid``); blocks are built when first needed, the least recent dropped (or taken
        from, and offered to, the other models of this set-up: ``setup_cache.share_tables``)."""
        self._grid_n, self.grid_dx, self._block_rows = table_grid(self.contact.l, self.cat.section.span_length_m)
        self._n_blocks = -(-(self._grid_n - 1) // self._block_rows)
        self._blocks = OrderedDict()            # block index -> (rows, 2, n + 1), least recent first
        self._shared_blocks = setup_cache.shared_tables(self._setup_key)
        self._max_blocks = self.n_pantographs + 2   # a pantograph reads one block at a time
        self._last = (None, None)               # (block, its rows as (2 rows, n + 1)) of the last lookup
        self._x_exp = 40.0 / float(self.contact.b.min(initial=np.inf))   # exp(-b x) < 5e-18 beyond [m]
        self._V = np.hstack([self.kernel_Vc, self.kernel_Vs])   # (B + 1, r): grid side of both kernels

    def _table_block(self, b):
        """Rows b*B ... b*B + B of the tables (B rows a block; the last row is the next block's
        first): eigenmode shapes and slopes*dx along the contact wire, then the static profile.
        Taken from the other models of this set-up (``setup_cache.share_tables``), else from the
        disk cache (``setup_cache.read_table``), else built and stored there."""
        spare = None
        if len(self._blocks) >= self._max_blocks:           # drop the least recent (reused)
            spare = self._blocks.popitem(last=False)[1]
            spare = spare if spare.flags.writeable else None
        blk = None if self._shared_blocks is None else self._shared_blocks.get(b)
        if blk is None:
            blk = setup_cache.read_table(self._setup_key, b, self._block_shape(b), out=spare)
            if blk is None:
                blk = self._build_block(b)
                setup_cache.write_table(self._setup_key, b, blk)
            if self._shared_blocks is not None:
                setup_cache.share_table(self._setup_key, b, blk)
        self._blocks[b] = blk
        return blk

    def _block_shape(self, b):
        return (min(self._block_rows, self._grid_n - 1 - b * self._block_rows) + 1, 2, self.n + 1)

    def _build_block(self, b):
        lo, cw, dx = b * self._block_rows, self.contact, self.grid_dx
        blk = np.empty(self._block_shape(b))
        rows = blk.shape[0]
        if lo * dx < self._x_exp or (lo + rows - 1) * dx > cw.l - self._x_exp or rows < self._block_rows + 1:
            xg = np.arange(lo, lo + rows) * dx   # near the wire ends: the modes themselves
            blk[:, 0] = cw.shapes_at(xg).T @ self.shape_coef
            blk[:, 1] = (cw.slopes_at(xg).T @ self.shape_coef) * dx
        else:
            xc = (lo + self._block_rows / 2) * dx
            ca, sa = np.cos(cw.a * xc), np.sin(cw.a * xc)
            alpha = cw.coef[:, 0] * ca + cw.coef[:, 1] * sa     # phi_i = alpha cos(a xi) + beta sin(a xi)
            beta = cw.coef[:, 1] * ca - cw.coef[:, 0] * sa
            W = np.vstack([self.kernel_Uc * alpha, self.kernel_Us * beta,                  # values
                           self.kernel_Uc * (cw.a * beta), self.kernel_Us * (-cw.a * alpha)])  # slopes
            G = W @ self.shape_coef
            r = self._V.shape[1]
            blk[:, 0] = self._V @ G[:r]
            blk[:, 1] = (self._V @ G[r:]) * dx
        return blk

    def _shape_ext(self, x) -> np.ndarray:
        """(n + 1,): contact-wire height per eigen-coordinate at x, then the static height
        (cubic Hermite on the table rows around x)."""
        rows, r, t = self._rows_at(x)
        if self.kernel is not None and not self.reference:
            out = np.empty(self.n + 1)
            self.kernel.hermite(rows, r, t, out)
            return out
        t2 = t * t
        t3 = t2 * t
        h = np.array((2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + t, -2 * t3 + 3 * t2, t3 - t2))
        return np.dot(h, rows[r:r + 4])

    def _rows_at(self, x):
        """(rows, r, t): the table rows around x [m] (rows[r:r + 4]: value and slope*dx at the
        grid points g and g + 1, a view of the shape-table block) and x's place t in [0, 1]
        between them; ValueError outside the contact wire."""
        xw = float(x) + self.offset
        if not (0.0 <= xw <= self.contact.l):              # also NaN and inf
            raise ValueError(f"x = {float(x)!r} m: outside the contact wire "
                             f"[{-self.offset:g}, {self.contact.l - self.offset:g}] m")
        u = xw / self.grid_dx
        g = min(int(u), self._grid_n - 2)
        t = u - g
        b = min(g // self._block_rows, self._n_blocks - 1)
        last_b, rows = self._last
        if b != last_b:                        # else: the most recent block already
            blk = self._blocks.get(b)
            if blk is None:
                blk = self._table_block(b)
            else:
                self._blocks.move_to_end(b)
            rows = blk.reshape(-1, self.n + 1)  # a view: row 2 r + k = blk[r, k]
            self._last = (b, rows)
        return rows, 2 * (g - b * self._block_rows), t

    def shape_at(self, x) -> np.ndarray:
        """Contact-wire height per eigenmode coordinate at section position x: (n,)."""
        return self._shape_ext(x)[:self.n]

    def static_height(self, x) -> float:
        """Static contact-wire height at section position x [m] (design profile + sag)."""
        return float(self._shape_ext(x)[self.n])

    # ------------------------------------------------------------------ time stepping
    def reset(self):
        """Back to the static equilibrium at t = 0 with no contact force."""
        self.time = 0.0
        # eta, deta, modal force at the start of the step, and a row for the end-of-step force
        self._X = np.zeros((4, self.n))
        self._Y = np.zeros((4, self.n))                      # the next state (step)
        self._bd_f = np.zeros((2, self.n))
        self.g_slack = np.zeros(len(self.i_drop))
        self._limit = self.T0 + self.F_buckle                # tension margin above the limit [N]
        self._tol = -1e-9 * (1.0 + np.abs(self.T0))
        k = self.cat.droppers.stiffness_N_per_m
        self._e_min = (self._tol - self._limit) / k          # elongation below which a dropper is at its limit
        self._at_cache = _NO_SHAPES
        self._probe_cache = (None, None)
        self._arm_cache = (None, None)            # (arms, their B_arm rows): _arm_rows
        self._given1_out = np.empty(3)
        self._any_slack = False

    def _init_screen(self):
        """Arrays and buffers of the dropper screen (``_limit_candidates``)."""
        nd = len(self.i_drop)
        K = self._screen_k = max(1, 3 * self.n // 4)
        self._screen_B = self.B_drop[:, :K].astype(np.float32)
        self._screen_ct = np.stack([1.1 * (K + 3) * 2.0 ** -24 * np.linalg.norm(self.B_drop[:, :K], axis=1),
                                    1.001 * np.linalg.norm(self.B_drop[:, K:], axis=1)])
        self._screen_min = self._e_min + 1e-30
        self._screen_nrm = np.empty(2)
        self._screen_all = np.arange(nd)
        self._screen_none = np.zeros(0, dtype=int)
        self._screen_x = np.empty(K, dtype=np.float32)
        self._screen_e = np.empty(nd, dtype=np.float32)
        self._screen_thr = np.empty(nd)
        self._screen_hit = np.empty(nd, dtype=bool)
        self._screen_flag = np.empty(nd)                 # the kernel's candidates (1.0)
        # the reference of the first proof: eta_r, its margin (< 0: none) and the norm bounds
        L = self._ref_k = max(1, self.n // 6)
        self._ref_b = (1.001 * float(np.linalg.norm(self.B_drop[:, :L], axis=1).max(initial=0.0)),
                       1.001 * float(np.linalg.norm(self.B_drop[:, L:], axis=1).max(initial=0.0)))
        self._ref_eta = np.empty(self.n)
        self._ref_d = np.empty(self.n)
        self._ref_dL, self._ref_dH = self._ref_d[:L], self._ref_d[L:]
        self._ref_m = -1.0

    eta = property(lambda self: self._X[0].copy(), doc="eigen-coordinates of the motion about the static state")
    deta = property(lambda self: self._X[1].copy(), doc="their rates")

    def _at(self, x):
        """(shapes P (n_p, n), static heights (n_p,)) at positions x [m] (a sequence), cached for
        the last x: by value, and a tuple (immutable) also by identity, which is what a slave
        passes to step() and then probe()."""
        cache = self._at_cache                  # (last positions as a tuple, P, ws)
        if x is not cache[0]:
            xs = x if type(x) is tuple else tuple(_positions(x).tolist())
            if xs != cache[0]:
                if len(xs) == 1:
                    ext = self._shape_ext(xs[0])
                    cache = (xs, ext[None, :self.n], ext[self.n:])
                else:
                    ext = np.array([self._shape_ext(xk) for xk in xs])
                    cache = (xs, ext[:, :self.n], ext[:, self.n].copy())
            elif xs is x:
                cache = (x, *cache[1:])         # the same values: hit by identity next time
            self._at_cache = cache
        return cache[1], cache[2]

    def _coefficients(self, dt):
        """Exact first-order-hold step of every eigen-oscillator for this dt: (Cf (2, 4, n), b1, d1)
        with [eta, deta](end) = Cf . [eta, deta, f_start, f_end] and b1, d1 = Cf[:, 3]."""
        hit = self._coef_cache.get(dt)
        if hit is None:
            n = self.n
            # state [eta, deta, f, df/dt]; balanced by D = diag(1/w, 1, w, w) so every block has
            # a norm ~ max(w dt, 1), which keeps the scaling-and-squaring round-off at ~1e-15
            w = self.eig_omega
            A = np.zeros((n, 4, 4))
            A[:, 0, 1] = w * dt
            A[:, 1, 0] = -w * dt
            A[:, 1, 1] = -self.eig_c * dt
            A[:, 1, 2] = w * dt
            A[:, 2, 3] = 1.0
            E = expm_stack(A)
            d = np.stack([1 / w, np.ones(n), w, w], axis=1)
            E = E * d[:, :, None] / d[:, None, :]      # back to x1 = Phi x0 + G0 f0 + G1 (f1 - f0)
            Cf = np.empty((2, 4, n))
            Cf[0, 0], Cf[0, 1], Cf[0, 2], Cf[0, 3] = E[:, 0, 0], E[:, 0, 1], E[:, 0, 2] - E[:, 0, 3], E[:, 0, 3]
            Cf[1, 0], Cf[1, 1], Cf[1, 2], Cf[1, 3] = E[:, 1, 0], E[:, 1, 1], E[:, 1, 2] - E[:, 1, 3], E[:, 1, 3]
            hit = (Cf, Cf[0, 3].copy(), Cf[1, 3].copy(), np.ascontiguousarray(Cf[:, :3]),
                   np.ascontiguousarray(Cf[:, 3]))
            if len(self._coef_cache) > 8:
                self._coef_cache.clear()
            self._coef_cache[dt] = hit
        return hit

    def dropper_step_ratio(self, dt) -> float:
        """:func:`dropper_step_ratio` of these droppers in a step dt [s]."""
        return dropper_step_ratio(self.B_drop, self._coefficients(float(dt))[1],
                                  self.cat.droppers.stiffness_N_per_m)

    def check_step(self, dt) -> None:
        """CatenaryInputError if the droppers are too stiff for steps of dt [s] (their
        :func:`dropper_step_ratio` >= 1), naming the stiffness and the longest step that can be
        taken (to 0.4 %; the ratio also depends on k through the modes, so no stiffness is
        named). Nothing to check without droppers. A step checks it when droppers reach their
        limit (only then is the slack state solved); the monolithic run before its first step."""
        dt = float(dt)
        if dt in self._steps_ok or not len(self.i_drop):
            return
        k = self.cat.droppers.stiffness_N_per_m      # trace(K) >= its largest eigenvalue: the
        col2 = c_einsum("ij,ij->j", self.B_drop, self.B_drop)     # usual case, without a
        ratio = k * float(np.dot(self._coefficients(dt)[1], col2))  # matrix product
        if ratio >= STEP_RATIO_MAX:
            ratio = self.dropper_step_ratio(dt)
        if ratio < STEP_RATIO_MAX:
            if len(self._steps_ok) > 64:
                self._steps_ok.clear()
            self._steps_ok.add(dt)
            return
        lo, hi = 0.0, dt                     # the longest step below the bound (bisection, ~1 %)
        for _ in range(8):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self.dropper_step_ratio(mid) < STEP_RATIO_MAX else (lo, mid)
        raise CatenaryInputError(
            f"{self.cat.source}: droppers.stiffness_N_per_m = {k:g}: too stiff for steps of "
            f"{dt * 1e3:g} ms: a dropper's stiffness times its compliance over one step is "
            f"{ratio:.3g} (must be < {STEP_RATIO_MAX:g}), so which droppers slacken by the end "
            f"of a step has no unique answer; take steps of at most {lo * 1e3:.3g} ms "
            "(simulation.macro_step_s) or softer droppers")

    reference = False   # True: every step by the plain reference code (tests compare the two)
    kernel = KERNEL     # the compiled step (fmu_catenary.kernel), or None: the numpy code below

    def step(self, dt, x, F=None, contact=None):
        """Advance by dt [s]; returns the end-of-step contact forces [N].

        x: end-of-step contact positions [m] (one per pantograph). F: end-of-step upward forces
        on the contact wire [N]. Instead of F, ``contact(w_free, C) -> F`` may solve the forces
        implicitly, given that the end-of-step contact heights are w_free + C @ F (monolithic
        coupling). Forces vary linearly over the step from their previous values.

        The same operations as ``_step_reference`` (the reference the tests compare with), into
        buffers: the end state is written into a second state array, which then becomes the
        state, so a step copies at most one row and allocates little.
        """
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt = {dt!r} s: must be finite and > 0")
        if self.reference:
            return self._step_reference(dt, x, F, contact)
        coef = self._coefficients(dt)
        P, ws = self._at(x)
        if self.kernel is not None:
            return self._step_kernel(dt, coef, P, ws, F, contact)
        Cf, b1, d1, Cf3, bd = coef
        X, Y = self._X, self._Y
        Pb1 = Cpp = w_free = None
        if contact is None:                                   # forces given (FMU)
            F = np.asarray(F, dtype=float).reshape(len(P))
            np.dot(F, P, out=X[3])
            new = c_einsum("ijn,jn->in", Cf, X, out=Y[:2])     # [eta, deta] at the end of the step
            Y[2] = X[3]
        else:                                                 # forces solved with the step
            new = c_einsum("ijn,jn->in", Cf3, X[:3], out=Y[:2])    # end forces excluded
            Pb1 = np.multiply(P, b1)
            Cpp = np.dot(Pb1, P.T)
            w_free = np.dot(P, new[0])
            w_free += ws
            F = np.asarray(contact(w_free, Cpp), dtype=float)
            fP = np.dot(F, P, out=Y[2])
            new += np.multiply(bd, fP, out=self._bd_f)
        return self._end_step(dt, self._limit_candidates(new[0]), F, P, Pb1, Cpp, w_free, contact)

    def _end_step(self, dt, maybe, F, P, Pb1, Cpp, w_free, contact):
        """The end of a buffered step whose end state, without slack droppers, is in self._Y:
        the slack step if one of the candidate droppers ``maybe`` is beyond its limit, else Y
        becomes the state. Returns the contact forces."""
        X, Y = self._X, self._Y
        if len(maybe) and (self.B_drop[maybe] @ Y[0] < self._e_min[maybe]).any():
            e = self.B_drop @ Y[0]                            # droppers at their limit
            if Pb1 is None and contact is not None:
                Pb1 = np.multiply(P, self._coefficients(dt)[1])
            return self._slack_step(dt, e, F, P, Pb1, Cpp, w_free, contact)
        self._X, self._Y = Y, X
        if self._any_slack:
            self.g_slack[:] = 0.0
            self._any_slack = False
        self.time += dt
        return F

    def _step_kernel(self, dt, coef, P, ws, F, contact):
        """``step``'s numpy code in the compiled kernel: its products, and the reference proof
        of ``_limit_candidates``, each one pass over the modes (coef: ``_coefficients(dt)``)."""
        Cf, b1, d1, Cf3, bd = coef
        X, Y, k = self._X, self._Y, self.kernel
        L = self._ref_k if self._ref_m > 0.0 else -1          # the reference proof, if one holds
        Cpp = w_free = None
        if contact is None:                                   # forces given (FMU)
            F = np.asarray(F, dtype=float).reshape(len(P))
            bound = k.given(F, P, Cf, X, Y, self._ref_eta, L, *self._ref_b)
        else:                                                 # forces solved with the step
            k.combine(Cf3, X, Y)                              # end forces excluded
            n_p = len(P)
            w_free, Cpp = np.empty(n_p), np.empty((n_p, n_p))
            k.contact(P, Y[0], b1, ws, w_free, Cpp)
            F = np.asarray(contact(w_free, Cpp), dtype=float)
            bound = k.forces(F, P, bd, Y, self._ref_eta, L, *self._ref_b)
        maybe = self._screen_none if 0.0 <= bound < self._ref_m else self._limit_candidates(Y[0], proven=True)
        return self._end_step(dt, maybe, F, P, None, Cpp, w_free, contact)

    def step_probe(self, dt, x, f, arms):
        """``step(dt, (x,), (f,))`` then ``probe((x,), arms)``: one contact point at x [m], its
        end-of-step force f [N] given (a co-simulation step); returns (w [m], v [m/s], the
        largest uplift at the arms [m], 0.0 without arms). With the kernel, one call does the
        shapes at x, the step and the probe of the new state, which stands unless a dropper
        reaches its limit (the screen then has candidates; a slack step may follow, and the
        probe is taken again); without the kernel, the two calls."""
        dt = float(dt)
        k = self.kernel
        if k is None or self.reference or not (math.isfinite(dt) and dt > 0):
            xs = (x,)
            self.step(dt, xs, (f,))
            return self.probe_one(xs, arms)
        Cf = self._coefficients(dt)[0]
        rows, r, t = self._rows_at(x)
        n, X, Y, out = self.n, self._X, self._Y, self._given1_out
        ext = np.empty(n + 1)
        m = self._ref_m
        bound = k.given1(rows, r, t, f, Cf, X, Y, self._ref_eta, self._ref_k if m > 0.0 else -1,
                         *self._ref_b, self._arm_rows(arms), ext, out)
        if 0.0 <= bound < m or not len(maybe := self._limit_candidates(Y[0], proven=True)):
            self._at_cache = _NO_SHAPES                     # every dropper within its law: the
            self._end_step(dt, self._screen_none, None, None, None, None, None, None)  # probe
            return out[0], out[1], out[2]                                             # stands
        xs, P, F = (float(x),), ext[None, :n], np.array([float(f)])
        self._at_cache = (xs, P, ext[n:])
        self._end_step(dt, maybe, F, P, None, None, None, None)
        return self.probe_one(xs, arms)

    def _limit_candidates(self, eta, proven=False) -> np.ndarray:
        """Indices of the droppers that may be at their compression limit in state eta (e = B
        eta < e_min); every other dropper is proven within its law, cheaply (the caller checks
        the candidates in float64). Two proofs, the first one first:

        - Against the reference state eta_r (the last screened state without candidates) and a
          margin m_r proven for it (e_j(eta_r) - e_min_j > m_r >= 0 for every j): e_j(eta) =
          e_j(eta_r) + B_j d, d = eta - eta_r, and split at the L = n/6 lowest eigenmodes,
          |B_j d| <= ||B_jL|| ||d_L|| + ||B_jH|| ||d_H|| (Cauchy-Schwarz). With b_L = 1.001
          max_j ||B_jL|| and b_H likewise (the 0.1 % covers the round-off of d and of the norms,
          ~1e-13 relative), b_L ||d_L|| + b_H ||d_H|| < m_r gives |B_j d| < m_r for every j:
          no candidate, and no product with B. In the EN 50318 run it decides 4 steps of 5.
        - The screen proper: the elongations are split at the K = 3n/4 lowest eigenmodes: e_j =
          B_jK eta_K + B_jT eta_T. The first part is computed in float32 (within c_j ||eta_K||,
          c_j = 1.1 (K + 3) 2^-24 ||B_jK||: rounding of B, eta and the K-term sum), the second
          bounded by ||B_jT|| ||eta_T|| (Cauchy-Schwarz), so e32_j >= thr_j = e_min_j + c_j
          ||eta_K|| + ||B_jT|| ||eta_T|| (+ 1e-30 m for underflow) proves e_j >= e_min_j, with
          e_j - e_min_j > e32_j - thr_j (a float64 difference, exact to 2^-53 relative, which
          the 1.001 above covers): the smallest, if >= 0, is m_r of eta as the next reference.
          The lowest modes carry the motion; K = 3n/4 (3/8 of the float64 B's memory read)
          keeps the margin tight enough that a reference lasts about five steps in the EN 50318
          run (K = n/3: three; measured).

        A NaN or infinite eta passes neither (every dropper is a candidate)."""
        m_ref = self._ref_m
        if m_ref > 0.0 and not proven:          # proven: the kernel tried the first proof
            np.subtract(eta, self._ref_eta, out=self._ref_d)
            dL, dH = self._ref_dL, self._ref_dH
            if math.sqrt(np.dot(dL, dL)) * self._ref_b[0] + math.sqrt(np.dot(dH, dH)) * self._ref_b[1] < m_ref:
                return self._screen_none
        if self.kernel is not None:                           # the same screen in C
            m = self.kernel.screen(eta, self._screen_B, self._screen_ct, self._screen_min,
                                   self._screen_x, self._screen_flag)
            if math.isnan(m):                                 # float32 could overflow
                self._ref_m = -1.0
                return self._screen_all
            self._ref_m = m
            if m >= 0.0:
                self._ref_eta[...] = eta
                return self._screen_none
            return self._screen_flag.nonzero()[0]
        K = self._screen_k
        nrm = self._screen_nrm
        nrm[0] = math.sqrt(np.dot(eta[:K], eta[:K]))
        nrm[1] = math.sqrt(np.dot(eta[K:], eta[K:]))
        if not nrm[0] + nrm[1] < 1e30:                        # float32 could overflow (or NaN)
            self._ref_m = -1.0
            return self._screen_all
        x32 = self._screen_x
        x32[...] = eta[:K]
        e32 = np.dot(self._screen_B, x32, out=self._screen_e)
        thr = np.dot(nrm, self._screen_ct, out=self._screen_thr)  # c_j ||eta_K|| + t_j ||eta_T||
        thr += self._screen_min
        margin = np.subtract(e32, thr, out=thr)               # proven e_j - e_min_j > margin_j
        self._ref_m = m = float(margin.min())
        if m >= 0.0:                                          # eta: the next reference
            self._ref_eta[...] = eta
            return self._screen_none
        return np.less(margin, 0.0, out=self._screen_hit).nonzero()[0]   # 1-D: no ravel

    def _step_reference(self, dt, x, F, contact):
        """``step`` as plainly written: the reference of the buffered ``step``."""
        Cf, b1, d1, Cf3, bd = self._coefficients(dt)
        P, ws = self._at(x)
        X, B = self._X, self.B_drop
        Pb1 = Cpp = w_free = None
        if contact is None:                                   # forces given (FMU)
            F = np.asarray(F, dtype=float).reshape(len(P))
            np.dot(F, P, out=X[3])
            new = np.einsum("ijn,jn->in", Cf, X)               # [eta, deta] at the end of the step
        else:                                                 # forces solved with the step
            free = np.einsum("ijn,jn->in", Cf3, X[:3])         # end forces excluded
            Pb1 = P * b1
            Cpp = Pb1 @ P.T
            w_free = P @ free[0] + ws
            F = np.asarray(contact(w_free, Cpp), dtype=float)
            np.dot(F, P, out=X[3])
            new = free + bd * X[3]
        e = B @ new[0]
        if (e < self._e_min).any():                           # droppers at their limit
            return self._slack_step(dt, e, F, P, Pb1, Cpp, w_free, contact)
        X[0], X[1], X[2] = new[0], new[1], X[3]
        if self._any_slack:
            self.g_slack[:] = 0.0
            self._any_slack = False
        self.time += dt
        return F

    def _slack_step(self, dt, e, F, P, Pb1, Cpp, w_free, contact):
        """End of a step in which droppers reach their compression limit: the state is still
        that of the start, e the dropper elongations of the uncorrected end state. Finds the
        active set and writes the corrected end state."""
        Cf, b1, d1, Cf3, bd = self._coefficients(dt)
        X, B, k = self._X, self.B_drop, self.cat.droppers.stiffness_N_per_m
        m0 = self._limit + k * e                              # tension margins above the limits
        free = np.einsum("ijn,jn->in", Cf3, X[:3])
        resolve = None
        if contact is not None:
            Cdp = k * (B @ Pb1.T)
            margin_free = m0 - Cdp @ F

            def resolve(S, g):
                """Contact forces and dropper margins given the corrective tensions g of S."""
                Fc = np.asarray(contact(w_free - (g @ Cdp[S]) / k, Cpp), dtype=float)
                return Fc, margin_free + Cdp @ Fc
        self.check_step(dt)     # droppers too stiff for dt: no unique slack state (CatenaryInputError)
        S, g, F = self._active_set(dt, m0, F, resolve)
        fP = F @ P - g @ B[S]
        X[0], X[1], X[2] = free[0] + b1 * fP, free[1] + d1 * fP, fP
        self.g_slack[:] = 0.0
        self.g_slack[S] = g
        self._any_slack = len(S) > 0
        self.time += dt
        return F

    def _dropper_columns(self, dt, S):
        """K[:, S] with K = k B diag(b1) B^T (n_drop, n_drop): the change of every dropper's
        tension margin [N] per unit corrective tension [N] of the droppers S over a step dt.
        Computed as written with ``reference``, else column by column, each kept per dt
        (a dropper that slackens once slackens again; at most 512 columns a dt)."""
        B, k, b1 = self.B_drop, self.cat.droppers.stiffness_N_per_m, self._coefficients(dt)[1]
        if self.reference:
            return k * (B @ (b1 * B[S]).T)
        cols = self._columns.setdefault(dt, {})
        if len(cols) + len(S) > 512 or len(self._columns) > 8:
            self._columns.clear()
            cols = self._columns.setdefault(dt, {})
        for j in S.tolist():
            if j not in cols:
                cols[j] = k * (B @ (b1 * B[j]))
        return np.stack([cols[j] for j in S.tolist()], axis=1)

    def _active_set(self, dt, m0, F, resolve):
        """Droppers at their compression limit at the END of the step and their corrective
        tensions g >= 0 (so that their tension is exactly the limit), by active-set iteration.
        m0: tension margins above the limit without correction [N]. ``resolve(S, g)`` (or None)
        re-solves the contact forces for the corrective tensions g of S. Returns (S, g, F)."""
        S, g = np.zeros(0, dtype=int), np.zeros(0)
        viol = np.nonzero(m0 < self._tol)[0].tolist()
        if not viol:
            return S, g, F
        for _ in range(60):
            S = np.array(sorted(set(S[g > 0].tolist()).union(viol)), dtype=int)
            KS = self._dropper_columns(dt, S)
            A = KS[S] - np.eye(len(S))
            g = _solve(A, m0[S])                                 # margin_S(g) = -g
            if resolve is not None:
                F, m0 = resolve(S, g)
                g = _solve(A, m0[S])
            margin = m0 - KS @ g
            active = set(S.tolist())
            viol = [j for j in np.nonzero(margin < self._tol)[0].tolist() if j not in active]
            if not viol and np.all(g > 0):
                return S, g, F
        raise RuntimeError(f"t = {self.time:.6f} s: dropper active set did not converge")

    def set_static_contact(self, x, F):
        """Static equilibrium (droppers linear) with constant upward forces F [N] at positions x [m]:
        the state a pantograph pressed against the wire starts from (no start-up transient)."""
        P = np.array([self.shape_at(xk) for xk in np.atleast_1d(x)])
        f = P.T @ np.asarray(F, dtype=float).reshape(len(P))
        self._X = np.stack([f / self.eig_omega ** 2, np.zeros(self.n), f, np.zeros(self.n)])
        self.g_slack = np.zeros(len(self.i_drop))
        self._any_slack = False

    def static_compliance(self, x):
        """(w0 [m], C [m/N]) at positions x: static contact-wire heights without contact forces
        and the static compliance matrix, w = w0 + C·F for upward forces F at x (droppers
        linear, as in set_static_contact)."""
        P, ws = self._at(tuple(float(xk) for xk in np.atleast_1d(x)))
        return np.array(ws, dtype=float), (P / self.eig_omega ** 2) @ P.T

    # ------------------------------------------------------------------ outputs
    def contact_height(self, x):
        """(w [m], v [m/s]) of the contact wire at section positions x (static profile included)."""
        P, ws = self._at(x)
        return np.dot(P, self._X[0]) + ws, np.dot(P, self._X[1])   # (not one matrix product: probe)

    def contact_height_each(self, x):
        """[(w [m], v [m/s])] per position of x, each as contact_height((x_k,)) gives it (the same
        one-row products, bit for bit), from one lookup of the shapes at x (kept for a tuple:
        a line passes the positions its step gave the section)."""
        P, ws = self._at(x)
        X0, X1 = self._X[0], self._X[1]
        out = []
        for j in range(len(P)):
            row = P[j:j + 1]
            out.append((float((np.dot(row, X0) + ws[j:j + 1])[0]), float(np.dot(row, X1)[0])))
        return out

    eta_view = property(lambda self: self._X[0], doc="eta without a copy (read only: the state)")

    def support_uplift(self, arms=None):
        """Dynamic uplift of the contact wire at the registration arms [m] (w - w_static): all of
        them, or those of the index array ``arms`` (numbered along support_x)."""
        B = self.B_arm if arms is None else self.B_arm[np.asarray(arms, dtype=int)]
        return B @ self._X[0]

    def probe(self, x, arms):
        """(w, v) = contact_height(x) and support_uplift(arms), the heights and uplifts from one
        matrix-vector product: the per-step outputs of a co-simulation slave. ``arms``: an index
        array kept by the caller (the stacked shape rows are cached for that array object and
        the last x)."""
        P, ws = self._at(x)
        key, Q = self._probe_cache
        if key is None or key[0] is not P or key[1] is not arms:
            if key is None or key[1] is not arms or len(Q) != len(P) + len(arms):
                Q = np.empty((len(P) + len(arms), self.n))
                Q[len(P):] = self._arm_rows(arms)
            Q[:len(P)] = P
            self._probe_cache = ((P, arms), Q)
        X, n_p = self._X, len(P)
        if self.kernel is not None and not self.reference:
            r, v = np.empty(len(Q)), np.empty(n_p)
            self.kernel.probe(Q, X[0], X[1], n_p, ws, r, v)
            return r[:n_p], v, r[n_p:]
        r = np.dot(Q, X[0])     # matrix-vector products: with the rates as a second column
        w = r[:n_p]             # it would be a matrix product, which copies Q first (5x the work)
        w += ws
        return w, np.dot(P, X[1]), r[n_p:]

    def probe_one(self, x, arms):
        """``probe`` of one contact point: (w [m], v [m/s], the largest uplift at the arms [m],
        0.0 without arms), as floats."""
        w, v, up = self.probe(x, arms)
        return float(w[0]), float(v[0]), max(up.tolist(), default=0.0)

    def _arm_rows(self, arms) -> np.ndarray:
        """The rows of B_arm of the index array ``arms`` (kept for that array object)."""
        key, A = self._arm_cache
        if key is not arms:
            A = np.ascontiguousarray(self.B_arm[np.asarray(arms, dtype=int)])
            self._arm_cache = (arms, A)
        return A

    @property
    def n_slack(self) -> int:
        """Droppers at their compression limit now."""
        return int(np.count_nonzero(self.g_slack)) if self._any_slack else 0

    def static_response(self, x, F):
        """Static height change [m] at section positions x under constant upward forces F [N] at
        x (all droppers linear)."""
        P = np.array([self.shape_at(xk) for xk in np.atleast_1d(x)])
        lam = self.eig_omega ** 2
        return P @ ((P.T @ np.asarray(F, dtype=float)) / lam)

    def energy(self):
        """Mechanical energy of the motion about the static state [J]: kinetic + potential of the
        linear catenary, minus 1/2 k (e - e*)^2 for every dropper compressed beyond its limit
        e* = -(T0 + F_b)/k (its actual potential grows linearly there, not quadratically)."""
        k = self.cat.droppers.stiffness_N_per_m
        e = self.B_drop @ self._X[0]
        beyond = np.minimum(e + (self.T0 + self.F_buckle) / k, 0.0)
        eta, deta = self._X[0], self._X[1]
        return 0.5 * float(deta @ deta + (self.eig_omega ** 2 * eta) @ eta - k * beyond @ beyond)

    def get_state(self) -> dict:
        """JSON-serialisable state; ``set_state`` restores it exactly."""
        return {"time": self.time, "eta": self.eta.tolist(), "deta": self.deta.tolist(),
                "f0": self._X[2].tolist(), "g_slack": self.g_slack.tolist()}

    def set_state(self, state: dict) -> None:
        n = self.n
        arrs = {}
        for key, size in (("eta", n), ("deta", n), ("f0", n), ("g_slack", len(self.i_drop))):
            a = np.array(state[key], dtype=float)
            if a.shape != (size,):
                raise ValueError(f"state[{key!r}]: expected {size} values, got {a.shape}")
            arrs[key] = a
        self.time = float(state["time"])
        self._X = np.stack([arrs["eta"], arrs["deta"], arrs["f0"], np.zeros(n)])
        self.g_slack = arrs["g_slack"]
        self._any_slack = bool(np.any(self.g_slack))
