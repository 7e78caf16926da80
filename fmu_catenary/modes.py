"""Analytic eigenmodes of a tensioned Euler-Bernoulli beam clamped at both ends (seed Eqs. 4-7).

For rhoA w_tt - T w_xx + EI w_xxxx = 0 on 0 <= x <= l with w = w' = 0 at both ends, a mode is

    phi(x) = A1 cos(a x) + A2 sin(a x) + A3 exp(-b x) + A4 exp(-b (l - x)),

b^2 - a^2 = T/EI and a^2 b^2 = rhoA omega^2 / EI (Eq. 6). The decaying-exponential form of the
sinh/cosh pair of Eq. 5 keeps every term bounded for the long wires of a catenary (b l ~ 10^4).
Clamped-clamped characteristic equation (det of Eq. 7, divided by cosh(b l)):

    2 a b (sech(b l) - cos(a l)) + (b^2 - a^2) sin(a l) tanh(b l) = 0.

Modes are mass-normalised: integral of rhoA phi_i phi_j over the wire = delta_ij.
"""
from __future__ import annotations

import math

import numpy as np


def characteristic(a, l, T, EI):
    """Left side of the clamped-clamped characteristic equation at trig wavenumber ``a`` [1/m]."""
    a = np.asarray(a, dtype=float)
    b = np.sqrt(a * a + T / EI)
    bl = b * l
    sech = np.where(bl > 700, 0.0, 1.0 / np.cosh(np.minimum(bl, 700)))
    return 2 * a * b * (sech - np.cos(a * l)) + (b * b - a * a) * np.sin(a * l) * np.tanh(bl)


class BeamModes:
    """Mass-normalised clamped-clamped modes of one tensioned beam, up to ``f_cutoff_hz``.

    ``length_m`` [m], ``tension_N`` [N], ``EI_Nm2`` [N m^2] (> 0), ``mass_kg_per_m`` [kg/m].
    Attributes: ``a``, ``b`` wavenumbers [1/m], ``omega`` [rad/s], ``coef`` (n, 4) shape coefficients.
    """

    def __init__(self, length_m, tension_N, EI_Nm2, mass_kg_per_m, f_cutoff_hz):
        if EI_Nm2 <= 0:
            raise ValueError(f"EI_Nm2 = {EI_Nm2}: the beam modes need a bending stiffness > 0")
        self.l, self.T, self.EI, self.rhoA = float(length_m), float(tension_N), float(EI_Nm2), float(mass_kg_per_m)
        self.a = self._roots(2 * math.pi * f_cutoff_hz)
        self._derived()
        self.coef = self._shapes()

    @classmethod
    def restore(cls, length_m, tension_N, EI_Nm2, mass_kg_per_m, a, coef) -> "BeamModes":
        """The modes from their wavenumbers ``a`` and shape coefficients ``coef`` (a cached set-up)."""
        self = cls.__new__(cls)
        self.l, self.T, self.EI, self.rhoA = float(length_m), float(tension_N), float(EI_Nm2), float(mass_kg_per_m)
        self.a, self.coef = a, coef
        self._derived()
        return self

    def _derived(self):
        self.b = np.sqrt(self.a ** 2 + self.T / self.EI)
        self.omega = self.a * self.b * math.sqrt(self.EI / self.rhoA)

    @property
    def n(self) -> int:
        return len(self.a)

    def _roots(self, omega_max):
        l, T, EI, rhoA = self.l, self.T, self.EI, self.rhoA
        # a at omega_max from a^2 b^2 = rhoA w^2/EI, b^2 = a^2 + T/EI
        s = T / EI
        a_max = math.sqrt((-s + math.sqrt(s * s + 4 * rhoA * omega_max ** 2 / EI)) / 2)
        # roots are ~pi/l apart: sample 16 points per spacing and refine every sign change
        grid = np.linspace(1e-9, a_max * 1.0000001, int(a_max * l / math.pi * 16) + 64)
        g = characteristic(grid, l, T, EI)
        idx = np.nonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0)[0]
        # bisection of every bracket at once, until no midpoint lies strictly inside (1 ulp)
        lo, hi, s_lo = grid[idx], grid[idx + 1], np.sign(g[idx])
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if not np.any((mid > lo) & (mid < hi)):
                break
            left = np.sign(characteristic(mid, l, T, EI)) == s_lo
            lo, hi = np.where(left, mid, lo), np.where(left, hi, mid)
        roots = 0.5 * (lo + hi)
        return roots[roots <= a_max]

    def parity(self):
        """+1 / -1 per mode if phi_i(l - x) = +-phi_i(x) (checked at a few points to 1e-9 of the
        largest value), else None. Uniform clamped beams alternate even and odd."""
        x = self.l * np.array([0.1234, 0.2671, 0.3917, 0.4562])
        f, g = self.shapes_at(x), self.shapes_at(self.l - x)
        s = np.sign((f * g).sum(axis=1))
        if np.any(s == 0) or np.abs(g - s[:, None] * f).max(initial=0.0) > 1e-9 * np.abs(f).max(initial=0.0):
            return None
        return s

    def _shapes(self):
        l = self.l
        coef = np.empty((self.n, 4))
        for i, (a, b) in enumerate(zip(self.a, self.b)):
            e = math.exp(-b * l)
            ca, sa = math.cos(a * l), math.sin(a * l)
            F = np.array([[1.0, 0.0, 1.0, e],
                          [0.0, a, -b, b * e],
                          [ca, sa, e, 1.0],
                          [-a * sa, a * ca, -b * e, b]])
            coef[i] = np.linalg.svd(F)[2][-1]
        return coef / np.sqrt(self.rhoA * self._norm2(coef))[:, None]

    def _norm2(self, c):
        """Integral of phi^2 over [0, l] for every mode, in closed form."""
        a, b, l = self.a, self.b, self.l
        A1, A2, A3, A4 = c.T
        e, ca, sa = np.exp(-b * l), np.cos(a * l), np.sin(a * l)
        s2, c2 = np.sin(2 * a * l), np.cos(2 * a * l)
        r = a * a + b * b
        Ic = (b - e * (b * ca - a * sa)) / r          # integral of cos(a x) exp(-b x)
        Is = (a - e * (a * ca + b * sa)) / r          # integral of sin(a x) exp(-b x)
        Ie = (1 - e * e) / (2 * b)                    # integral of exp(-2 b x)
        return (A1 ** 2 * (l / 2 + s2 / (4 * a)) + A2 ** 2 * (l / 2 - s2 / (4 * a))
                + A1 * A2 * (1 - c2) / (2 * a) + (A3 ** 2 + A4 ** 2) * Ie + 2 * A3 * A4 * l * e
                + 2 * A1 * A3 * Ic + 2 * A2 * A3 * Is
                + 2 * A1 * A4 * (ca * Ic + sa * Is) + 2 * A2 * A4 * (sa * Ic - ca * Is))

    def _phi(self, c, a, b, x):
        a = np.atleast_1d(a)[:, None]
        b = np.atleast_1d(b)[:, None]
        x = np.atleast_1d(x)[None, :]
        return (c[:, 0:1] * np.cos(a * x) + c[:, 1:2] * np.sin(a * x)
                + c[:, 2:3] * np.exp(-b * x) + c[:, 3:4] * np.exp(-b * (self.l - x)))

    def shapes_at(self, x):
        """Mode shapes at wire coordinates ``x`` [m]: array (n_modes, len(x)); zero outside [0, l]."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        inside = (x >= 0) & (x <= self.l)
        xc = np.clip(x, 0, self.l)
        return self._phi(self.coef, self.a, self.b, xc) * inside[None, :]

    def slopes_at(self, x):
        """d(phi)/dx at ``x`` [1/m per modal unit]: array (n_modes, len(x))."""
        x = np.atleast_1d(np.asarray(x, dtype=float))[None, :]
        a, b, c = self.a[:, None], self.b[:, None], self.coef
        return (-c[:, 0:1] * a * np.sin(a * x) + c[:, 1:2] * a * np.cos(a * x)
                - c[:, 2:3] * b * np.exp(-b * x) + c[:, 3:4] * b * np.exp(-b * (self.l - x)))
