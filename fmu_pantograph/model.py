"""Lumped-mass pantograph: parameters, TOML loader and a Newmark time stepper (numpy only).

Model (stage 1 = head, stage n = lowest stage, n = 2 or 3; heights y [m] upward positive,
relative to the nominal contact-wire height)::

    head    m1 y1'' = -F_contact - k1 (y1 - y2) - c1 (v1 - v2)
    2 stages (m3 = 0):
            m2 y2'' =  F_up + k1 (y1 - y2) + c1 (v1 - v2) - k2 y2 - c2 v2
    3 stages (m3 > 0): k2, c2 connect stage 2 to stage 3, k3, c3 connect stage 3 to the ground
            m3 y3'' =  F_up + k2 (y2 - y3) + c2 (v2 - v3) - k3 y3 - c3 v3

    F_up = F_static + c_aero * (speed_kmh / 3.6)**2     uplift on the lowest stage [N]

Conventions:
- F_contact >= 0 is the force of the wire on the head, pushing it DOWN (the reaction on the
  wire, upward positive, has the same value).
- Every spring is at rest at height 0 (the nominal contact-wire height); gravity is taken as
  balanced by the static uplift mechanism, so it does not appear: F_static is the net static
  uplift (what EN 50318 calls the static contact force when the ground spring is soft).
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from numbers import Real
from pathlib import Path

import numpy as np

from .contract import CORE_PARAMETERS, DEFAULT_CONTACT_STIFFNESS

BUILTIN_PANTOGRAPH = str(Path(__file__).with_name("data") / "en50318_2002.toml")

_FIELDS = CORE_PARAMETERS
_REQUIRED = ("m1", "k1", "c1", "m2", "k2", "c2", "F_static")
#: Plausible physics: upper bounds [SI, km/h], orders of magnitude beyond any pantograph
#: (docs/robustness.md, "Input limits"); above them a value is refused, not stepped into overflow.
_MAX = {"m1": 1e4, "m2": 1e4, "m3": 1e4, "k1": 1e9, "k2": 1e9, "k3": 1e9, "c1": 1e7, "c2": 1e7,
        "c3": 1e7, "F_static": 1e4, "c_aero": 1.0, "speed_kmh": 2000.0}


class PantographInputError(ValueError):
    """Bad pantograph description; one-line message naming file (if any), key and value (any
    whitespace run in it written as one space)."""

    def __init__(self, message=""):
        super().__init__(" ".join(str(message).split()))


def _err(source: str, key: str, value, reason: str) -> PantographInputError:
    prefix = f"{source}: " if source else ""
    return PantographInputError(f"{prefix}{key} = {value!r}: {reason}")


@dataclass(frozen=True, kw_only=True)
class PantographParams:
    """Lumped-mass pantograph parameters (SI units).

    m1 [kg], k1 [N/m], c1 [N s/m]: head, connected to stage 2 by k1, c1.
    m2, k2, c2: stage 2; k2, c2 connect it to the ground (car roof) when m3 = 0, else to stage 3.
    m3, k3, c3: optional stage 3 (m3 = 0: two stages), connected to the ground by k3, c3.
    F_static [N]: static uplift force on the lowest stage.
    c_aero [N s^2/m^2]: aerodynamic uplift F_aero = c_aero * v^2, v = speed_kmh / 3.6 [m/s].
    speed_kmh [km/h]: train speed, used only for the aerodynamic term.
    Springs are at rest at height 0; gravity is balanced by the uplift mechanism (not modelled).
    """

    m1: float
    k1: float
    c1: float
    m2: float
    k2: float
    c2: float
    m3: float = 0.0
    k3: float = 0.0
    c3: float = 0.0
    F_static: float
    c_aero: float = 0.0
    speed_kmh: float = 0.0

    @property
    def n_stages(self) -> int:
        return 3 if self.m3 > 0 else 2

    @property
    def F_uplift(self) -> float:
        """Total uplift on the lowest stage, F_static + c_aero v^2 [N]."""
        return self.F_static + self.c_aero * (self.speed_kmh / 3.6) ** 2

    def validate(self, source: str = "") -> "PantographParams":
        """Raise PantographInputError for a physically meaningless set; return self."""
        for key in _FIELDS:
            val = getattr(self, key)
            if isinstance(val, bool) or not isinstance(val, Real):
                raise _err(source, key, val, "must be a number")
            if not math.isfinite(val):
                raise _err(source, key, val, "must be finite")
        for key in ("m1", "m2"):
            if getattr(self, key) <= 0:
                raise _err(source, key, getattr(self, key), "mass must be > 0 kg")
        if self.m3 < 0:
            raise _err(source, "m3", self.m3, "mass must be >= 0 kg (0 = two stages)")
        for key in ("k1", "c1", "k2", "c2", "k3", "c3"):
            if getattr(self, key) < 0:
                unit = "N/m" if key[0] == "k" else "N s/m"
                raise _err(source, key, getattr(self, key), f"must be >= 0 {unit}")
        if self.k1 <= 0:
            raise _err(source, "k1", self.k1, "head spring must be > 0 N/m")
        if self.m3 > 0 and self.k2 <= 0:
            raise _err(source, "k2", self.k2, "must be > 0 N/m to connect stages 2 and 3")
        if self.m3 == 0:
            for key in ("k3", "c3"):
                if getattr(self, key) != 0:
                    raise _err(source, key, getattr(self, key), "given but m3 = 0 (two stages)")
        for key, unit in (("F_static", "N"), ("c_aero", "N s^2/m^2"), ("speed_kmh", "km/h")):
            if getattr(self, key) < 0:
                raise _err(source, key, getattr(self, key), f"must be >= 0 {unit}")
        for key in _FIELDS:
            if getattr(self, key) > _MAX[key]:
                raise _err(source, key, getattr(self, key), f"above the plausible {_MAX[key]:g} "
                           "(impossible physics)")
        return self

    def replace(self, **kw) -> "PantographParams":
        """dataclasses.replace, then validate(); unknown names raise PantographInputError."""
        for key in kw:
            if key not in _FIELDS:
                raise PantographInputError(
                    f"unknown pantograph parameter {key!r} (known: {', '.join(_FIELDS)})")
        return dataclasses.replace(self, **kw).validate()


def load_pantograph(path: str | Path | None = None) -> PantographParams:
    """Read a TOML file with a [pantograph] table; None or "" = the built-in EN 50318:2002 model."""
    if path is None or str(path) in ("", BUILTIN_PANTOGRAPH):
        src = BUILTIN_PANTOGRAPH                # shipped data, read inside the FMU too
        doc = tomllib.loads(Path(src).read_text(encoding="utf-8"))
    else:
        # a user's file: the bounded reader of the data files (standard library only; never
        # reached inside LumpedPantograph.fmu, which reads only its shipped data)
        from fmu_catenary.textfile import read_toml
        src = str(path)
        doc = read_toml(path, "file", PantographInputError)
    for key in doc:
        if key != "pantograph":
            raise _err(src, key, doc[key], "unknown key (expected a [pantograph] table only)")
    table = doc.get("pantograph")
    if not isinstance(table, dict):
        raise PantographInputError(f"{src}: missing [pantograph] table")
    for key, val in table.items():
        if key not in _FIELDS:
            raise _err(src, key, val, f"unknown key in [pantograph] (known: {', '.join(_FIELDS)})")
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            raise _err(src, key, val, "must be a number")
        try:
            table[key] = float(val)
        except OverflowError:             # an integer beyond the float range
            raise _err(src, key, val, "must be finite") from None
    for key in _REQUIRED:
        if key not in table:
            raise PantographInputError(f"{src}: {key}: missing in [pantograph]")
    return PantographParams(**table).validate(src)


def _chain(links: list[float]) -> np.ndarray:
    """Matrix of a chain of elements: links[i] joins stage i to stage i+1 (the last to ground)."""
    n = len(links)
    a = np.zeros((n, n))
    for i, k in enumerate(links):
        a[i, i] += k
        if i + 1 < n:
            a[i + 1, i + 1] += k
            a[i, i + 1] -= k
            a[i + 1, i] -= k
    return a


class LumpedPantograph:
    """Lumped-mass pantograph stepped with Newmark average acceleration (gamma = 1/2, beta = 1/4).

    Unconditionally stable and energy conserving for the undamped linear system. Forces are taken
    at the end of each step (implicit). State: y [m] stage heights, v [m/s], a [m/s^2]
    (index 0 = head). Attributes M, C, K: stage matrices [kg], [N s/m], [N/m].
    Initial state: y = v = 0, F_contact = 0; call set_static() for the usual start.

    A Newmark step is affine in the state: s1 = T s + F u for s = [y, v, a, 1]. ``step`` and
    ``predict`` apply T and u (built per dt from the Newmark formulas ``_free_of`` and
    ``_end_of``: one 7 x 7 product a step for two stages); ``reference = True`` steps with those
    formulas directly (the reference the tests compare with).
    """

    _CACHE_SIZE = 8
    reference = False

    def __init__(self, params: PantographParams):
        self.params = params.validate()
        p = params
        if p.n_stages == 3:
            masses, ks, cs = [p.m1, p.m2, p.m3], [p.k1, p.k2, p.k3], [p.c1, p.c2, p.c3]
        else:
            masses, ks, cs = [p.m1, p.m2], [p.k1, p.k2], [p.c1, p.c2]
        self.M = np.diag(np.array(masses, dtype=float))
        self.K = _chain(ks)
        self.C = _chain(cs)
        self._k_ground = float(ks[-1])
        n = self._n = len(masses)
        self._f_up = np.zeros(n)
        self._f_up[-1] = p.F_uplift
        self._e_head = np.zeros(n)
        self._e_head[0] = 1.0
        self._cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._affine_cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        self._F = 0.0
        self._set(np.zeros(n), np.zeros(n), None)
        self.time = 0.0  # [s], sum of the steps taken

    # --- properties -----------------------------------------------------------------------
    n_stages = property(lambda self: self._n, doc="2 or 3")
    y = property(lambda self: self._s[:self._n].copy(), doc="stage heights [m] (copy), head first")
    v = property(lambda self: self._s[self._n:2 * self._n].copy(), doc="stage velocities [m/s] (copy), head first")
    y_head = property(lambda self: float(self._s[0]), doc="head height [m]")
    v_head = property(lambda self: float(self._s[self._n]), doc="head velocity [m/s]")
    F_contact = property(lambda self: self._F, doc="last contact force on the head [N], >= 0 pushes down")
    F_uplift = property(lambda self: float(self._f_up[-1]), doc="uplift on the lowest stage [N]")

    # --- internals ------------------------------------------------------------------------
    def _set(self, y, v, a) -> None:
        """State y, v and a (None: from the equation of motion with the current force)."""
        n = self._n
        self._s = np.empty(3 * n + 1)
        self._s[:n], self._s[n:2 * n], self._s[3 * n] = y, v, 1.0
        self._s[2 * n:3 * n] = self._accel(self._s[:n], self._s[n:2 * n], self._F) if a is None else a
        self._predicted = None  # (dt, end state with F_contact = 0) of the last predict(), valid until the state changes

    def _accel(self, y, v, F):
        f = self._f_up - F * self._e_head - self.C @ v - self.K @ y
        return f / np.diag(self.M)

    def _matrices(self, dt: float):
        """(inverse of K_eff, response of y_end to a unit contact force) for this dt, cached."""
        hit = self._cache.get(dt)
        if hit is None:
            if not (math.isfinite(dt) and dt > 0):
                raise ValueError(f"dt = {dt!r}: must be a finite time step > 0 s")
            k_eff = self.K + (2.0 / dt) * self.C + (4.0 / dt**2) * self.M
            k_inv = np.linalg.inv(k_eff)  # 2x2 / 3x3 SPD: the inverse is the factorisation
            hit = (k_inv, -(k_inv @ self._e_head))
            if len(self._cache) >= self._CACHE_SIZE:
                self._cache.pop(next(iter(self._cache)))
            self._cache[dt] = hit
        return hit

    def _free_of(self, dt: float, y, v, a, f_up, k_inv=None):
        """Newmark: end-of-step heights with F_contact = 0 from y, v, a and the uplift f_up
        (vectors, or matrices of as many columns); k_inv: the inverse of K_eff (default: the
        cached one)."""
        k_inv = self._matrices(dt)[0] if k_inv is None else k_inv
        rhs = f_up + self.M @ ((4.0 / dt**2) * y + (4.0 / dt) * v + a) + self.C @ ((2.0 / dt) * y + v)
        return k_inv @ rhs

    @staticmethod
    def _end_of(dt: float, y, v, a, y1):
        """Newmark: end-of-step velocities and accelerations for the end heights y1."""
        dy = y1 - y
        return (2.0 / dt) * dy - v, (4.0 / dt**2) * dy - (4.0 / dt) * v - a

    def _affine(self, dt: float):
        """(T, u) with s1 = T s + F u for s = [y, v, a, 1], cached: _free_of and _end_of applied
        to the unit states, in extended precision (np.longdouble, with the inverse of K_eff
        refined by two Newton steps) and then rounded, so that the cancellations inside the
        Newmark formulas (v1 and a1 are differences of terms ~4/dt^2 larger) cost T nothing."""
        hit = self._affine_cache.get(dt)
        if hit is None:
            n, ld = self._n, np.longdouble
            k_inv = self._matrices(dt)[0].astype(ld)          # ValueError for a bad dt
            k_eff = self.K + (2.0 / dt) * self.C + (4.0 / dt**2) * self.M
            for _ in range(2):
                k_inv = k_inv @ (2.0 * np.eye(n, dtype=ld) - k_eff.astype(ld) @ k_inv)
            E = np.eye(3 * n + 1, dtype=ld)        # columns: the unit states (the last: uplift)
            y, v, a = E[:n], E[n:2 * n], E[2 * n:3 * n]
            y1 = self._free_of(dt, y, v, a, np.outer(self._f_up, E[3 * n]), k_inv)
            g, z = -(k_inv @ self._e_head), np.zeros(n, dtype=ld)
            u = np.concatenate([g, *self._end_of(dt, z, z, z, g), [0.0]])
            T = np.vstack([y1, *self._end_of(dt, y, v, a, y1), E[3 * n:]])
            hit = (T.astype(float), u.astype(float))
            if len(self._affine_cache) >= self._CACHE_SIZE:
                self._affine_cache.pop(next(iter(self._affine_cache)))
            self._affine_cache[dt] = hit
        return hit

    def _free(self, dt: float):
        """End-of-step state [y, v, a, 1] with F_contact = 0, and its response u to a unit
        contact force (u[0]: the head compliance)."""
        if not self.reference:
            T, u = self._affine(dt)
            return np.dot(T, self._s), u           # (np.dot: 0.15 us less than @ here, measured)
        n, s = self._n, self._s
        y, v, a = s[:n], s[n:2 * n], s[2 * n:3 * n]
        y1 = self._free_of(dt, y, v, a, self._f_up)
        g = self._matrices(dt)[1]
        z = np.zeros(n)
        return np.concatenate([y1, *self._end_of(dt, y, v, a, y1), [1.0]]), \
            np.concatenate([g, *self._end_of(dt, z, z, z, g), [0.0]])

    def _finish(self, dt: float, s_free: np.ndarray, u: np.ndarray, F: float) -> None:
        if self.reference:                 # the end state from the end heights
            n, s = self._n, self._s
            y1 = s_free[:n] + F * u[:n]
            s1 = np.concatenate([y1, *self._end_of(dt, s[:n], s[n:2 * n], s[2 * n:3 * n], y1), [1.0]])
        else:
            s1 = u * F
            s1 += s_free
        self._s, self._F = s1, float(F)
        self._predicted = None
        self.time += dt

    # --- public API -----------------------------------------------------------------------
    def head_compliance(self, dt: float) -> float:
        """d y_head(end of step) / d F_contact for one step of dt [m/N].

        Negative: a larger contact force (pushing the head down) lowers the head.
        """
        return float(self._matrices(float(dt))[1][0])

    def predict(self, dt: float) -> tuple[float, float]:
        """(head height at the end of a step of dt with F_contact = 0 [m], head_compliance [m/N]);
        the state is unchanged. The step is linear: y_head(F) = y_free + compliance * F."""
        dt = float(dt)
        s_free, u = self._free(dt)
        self._predicted = (dt, s_free, u)
        return float(s_free[0]), float(u[0])

    def step(self, dt: float, F_contact: float) -> None:
        """Advance dt [s] with the contact force F_contact [N] (>= 0 pushes the head down) at the
        end of the step."""
        F, dt = float(F_contact), float(dt)
        if not math.isfinite(F):
            raise ValueError(f"F_contact = {F_contact!r}: must be finite")
        pred = self._predicted
        s_free, u = pred[1:] if pred is not None and pred[0] == dt else self._free(dt)
        self._finish(dt, s_free, u, F)

    def step_internal(self, dt: float, w_wire: float, k_contact: float,
                      v_wire: float = 0.0) -> float:
        """Advance dt [s] with the penalty contact F = k_contact * max(0, y_head - w) solved exactly
        at the end of the step, against the wire there at w = w_wire + v_wire * dt: w_wire [m]
        the wire height under the head at the start of the step, v_wire [m/s] its rate of change
        along the head's path (0: the wire held at w_wire). Returns F [N]."""
        w, kc, dt = float(w_wire) + float(v_wire) * float(dt), float(k_contact), float(dt)
        if not math.isfinite(w):
            raise ValueError(f"w_wire = {w_wire!r}, v_wire = {v_wire!r}: must be finite")
        if not (math.isfinite(kc) and kc > 0):
            raise ValueError(f"k_contact = {k_contact!r}: must be finite and > 0 N/m")
        s_free, u = self._free(dt)
        # y1 = y_free + g F  and  F = kc (y1 - w)  =>  F = kc (y_free - w) / (1 - kc g)  (head: [0])
        y_free, g = float(s_free[0]), float(u[0])
        F = kc * (y_free - w) / (1.0 - kc * g)
        F = max(F, 0.0)  # head below the wire at the free end position: no contact, y = y_free
        self._finish(dt, s_free, u, F)
        return F

    def set_static(self, w_wire: float = 0.0, k_contact: float = DEFAULT_CONTACT_STIFFNESS) -> float:
        """Static equilibrium pressed against a rigid wire at w_wire [m] with the penalty contact
        k_contact [N/m]; velocities and accelerations 0. Returns the static F_contact [N]
        (0 if the free pantograph stays below the wire)."""
        w, kc = float(w_wire), float(k_contact)
        if not math.isfinite(w):
            raise ValueError(f"w_wire = {w_wire!r}: must be finite")
        if not (math.isfinite(kc) and kc > 0):
            raise ValueError(f"k_contact = {k_contact!r}: must be finite and > 0 N/m")
        e = self._e_head
        y = np.linalg.solve(self.K + kc * np.outer(e, e), self._f_up + kc * w * e)
        F = kc * (y[0] - w)
        if F < 0 and self._k_ground > 0:  # the wire is above the free equilibrium: no contact
            y, F = np.linalg.solve(self.K, self._f_up), 0.0
        n = self.n_stages
        self._F = max(float(F), 0.0)
        self._set(y, np.zeros(n), np.zeros(n))
        return self._F

    def get_state(self) -> dict:
        """JSON-serialisable state (plain lists/floats); set_state restores it exactly."""
        n, s = self._n, self._s.tolist()
        return {"y": s[:n], "v": s[n:2 * n], "a": s[2 * n:3 * n], "F_contact": self._F,
                "time": float(self.time)}

    def set_state(self, state: dict) -> None:
        """Restore a get_state() dict. "a" may be left out: it is then computed from the equation
        of motion with the given F_contact (default 0); "time" defaults to 0."""
        n = self.n_stages
        arrays = {}
        for key in ("y", "v", "a"):
            if key not in state:
                if key == "a":
                    continue
                raise ValueError(f"state: {key!r} missing")
            arr = np.array(state[key], dtype=float)
            if arr.shape != (n,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"state: {key} = {state[key]!r}: need {n} finite values")
            arrays[key] = arr
        self._F = float(state.get("F_contact", 0.0))
        self._set(arrays["y"], arrays["v"], arrays.get("a"))
        self.time = float(state.get("time", 0.0))
