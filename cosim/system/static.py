"""The static start: the contact forces and heights of every pantograph in static equilibrium
with the catenary, found through the FMUs themselves (no physics core is imported).

Each pantograph's static law against a wire at height w, ``F = max(0, f0 + s·w)``, comes from
throw-away *probe* instances of its FMU (:func:`static_state`): a force-output pantograph
(built-in contract or ``displacement_in``) is initialised against w = 0 and 5 cm and its force
read (the law is linear); a ``force_in`` one is initialised with 0 N and 100 N and its head height
read, which gives y = a − b·F and, with the penalty contact, F = k_c (a − w)/(1 + k_c b).  An FMU
that can be instantiated only once per process is not probed: the contract's ``F_static``
parameter (or 0 N) is used.

:func:`equilibrium` then solves the joint equilibrium against the catenary in initialization
mode (its outputs are then the static state for the inputs set so far, linear in the forces).
The pantograph records (:class:`cosim.system.wiring.PantographLink`) carry the results.
"""
from __future__ import annotations

import math

import numpy as np

from fmu_catenary import contract as cat_contract
from cosim.engine.fmu_slave import FmuSlave

__all__ = ["static_state", "static_force", "equilibrium", "force_in_static", "check_pressing",
           "PROBE_FORCE_N", "PROBE_HEIGHT_M"]

#: Reference force of the second static probe of a force-input pantograph [N].
PROBE_FORCE_N = 100.0
#: Second wire height of the static probes of a force-output pantograph [m].
PROBE_HEIGHT_M = 0.05


def _probe(p, inp: str, value: float, out: str) -> float:
    """Static output *out* of a fresh instance of p's FMU initialised with input *inp* = value."""
    s = FmuSlave(p.slave.path, f"{p.name}~static-probe")
    try:
        for var, val in p.parameters.items():
            s.set(var, val)
        s.setup_experiment(0.0, None)
        s.enter_initialization_mode()
        s.set(inp, float(value))
        s.exit_initialization_mode()
        return float(s.get(out))
    finally:
        s.close()


def static_state(p) -> None:
    """Static law of pantograph p pressed against a wire at height w, from probe instances of
    its FMU: F_static(w) = F_static + slope·w (force output; probes at w = 0 and 5 cm) or, for
    force_in, the linear law y_static(F) = a − b·F with the penalty contact law."""
    once = p.slave.can_instantiate_once
    if p.kind in ("internal", "displacement_in"):
        inp, out = ("w_wire", "F_contact") if p.kind == "internal" else (p.disp, p.force)
        if once:
            p.F_static = float(p.parameters.get("F_static", 0.0)) if p.kind == "internal" else 0.0
            p.static_init = "parameter" if p.kind == "internal" else "none"
        else:
            p.F_static = _probe(p, inp, 0.0, out)
            p.slope = (_probe(p, inp, PROBE_HEIGHT_M, out) - p.F_static) / PROBE_HEIGHT_M
            p.static_init = "probe"
    else:   # force_in: y(F) from two probes, then F = k_c (y(F) - w) solved for w = 0
        if once:
            p.a, p.b, p.F_static, p.static_init = 0.0, 0.0, 0.0, "none"
            return
        y0 = _probe(p, p.force, 0.0, p.disp)
        y1 = _probe(p, p.force, PROBE_FORCE_N, p.disp)
        p.a, p.b = y0, (y0 - y1) / PROBE_FORCE_N
        p.F_static, p.static_init = force_in_static(p, 0.0), "probe"


def _static_law(p) -> tuple[float, float]:
    """(f0 [N], s [N/m]): pantograph p's static law F = max(0, f0 + s·w) against a wire at
    height w (F_static whatever w if its FMU could not be probed)."""
    if p.static_init in ("parameter", "none"):
        return p.F_static, 0.0
    if p.kind == "force_in":
        return _force_in_law(p)
    return p.F_static, p.slope


def static_force(p, w: float) -> float:
    """Static contact force [N] of pantograph p pressed against a wire at height w [m]."""
    f0, s = _static_law(p)
    return max(0.0, f0 + s * w)


def equilibrium(cat, pants: list, tol_N: float = 1e-9, max_iter: int = 20) -> list[float]:
    """Static contact forces F_k in equilibrium: each pantograph's static law at the catenary's
    static height w_k(F), with the catenary in initialization mode (its outputs are the static
    state for the inputs set so far).  Leaves the catenary's inputs at x_k = x0 and the returned
    forces.

    The catenary's static heights are linear in the forces, w = w0 + C·F (droppers linear in
    statics), and so are the pantographs' laws while in contact, F = f0 + s·w: w0 and C come
    from n + 1 evaluations and F from one linear solve, then checked (and refined by fixed-point
    rounds for a law that is not linear, e.g. a pantograph that leaves the wire). The forces with
    the smallest residual are returned. A catenary FMU whose outputs do not follow its inputs
    before initialisation ends gives C = 0: the laws at its reported heights."""
    n = len(pants)
    for p in pants:
        cat.set(cat_contract.x(p.k), p.x0)

    def heights(F) -> np.ndarray:
        for p, f in zip(pants, F):
            cat.set(cat_contract.F(p.k), float(f))
        return np.array([float(cat.get(cat_contract.w(p.k))) for p in pants])

    w0 = heights(np.zeros(n))
    C = np.column_stack([(heights(PROBE_FORCE_N * np.eye(n)[j]) - w0) / PROBE_FORCE_N
                         for j in range(n)])
    f0, slope = np.array([_static_law(p) for p in pants]).T
    try:
        F = np.maximum(np.linalg.solve(np.eye(n) - slope[:, None] * C, f0 + slope * w0), 0.0)
    except np.linalg.LinAlgError:
        F = f0
    best, best_res = F, math.inf
    for _ in range(max_iter):
        new = np.array([static_force(p, w) for p, w in zip(pants, heights(F))])
        res = float(np.max(np.abs(new - F)))
        if res < best_res:
            best, best_res = F, res
        if res <= tol_N:
            break
        F = new
    heights(best)
    return [float(f) for f in best]


def check_pressing(file: str, pants: list, forces: list[float]) -> None:
    """Before stepping: every pantograph whose static law is known (probed, or its F_static
    parameter) must press the wire in static equilibrium, F > 0; else an InputError naming it
    (a pantograph that does not touch the wire at rest gives no meaningful run: typically a
    wrong parameter of its FMU, such as its own contact-mode switch)."""
    from cosim.errors import InputError
    for p, f in zip(pants, forces):
        if p.static_init in ("probe", "parameter") and not f > 0.0:
            how = ("probes of its FMU" if p.static_init == "probe" else "its F_static parameter")
            raise InputError.at(file, p.key, reason=(
                f"pantograph {p.name!r} presses the wire with a static contact force of {f:g} N "
                f"in equilibrium ({how}): it must be > 0 N; check its parameters (uplift force, "
                "contact mode) and its mapping"))


def _force_in_law(p) -> tuple[float, float]:
    """(f0, s) of a linear force-input pantograph (y = a − b·F) pressed against a wire at w by
    the penalty contact law: F = k_c (a − w)/(1 + k_c b) = f0 + s·w."""
    denominator = 1.0 + p.k_c * p.b
    s = -p.k_c / denominator if denominator > 0 else -p.k_c
    return -s * p.a, s


def force_in_static(p, w: float) -> float:
    """Static contact force of a linear force-input pantograph pressed against a wire at w."""
    f0, s = _force_in_law(p)
    return max(0.0, f0 + s * w)
