"""Computed inputs of the step engine: values a master evaluates from slave outputs (and t)
and sets on slave inputs -- the contact law, the prescribed position, any function."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable


from fmu_pantograph.contract import DEFAULT_CONTACT_STIFFNESS, penalty_force



class Expr:
    """A value computed by the master from slave outputs and the time.

    ``sources``: tuple of (slave name, variable) read before the evaluation;
    ``__call__(t, *values)`` returns the value (float).  ``name`` labels it in a Recorder.
    """
    sources: tuple[tuple[str, str], ...] = ()
    name: str = "expr"

    def __call__(self, t: float, *values: float) -> float:  # pragma: no cover - abstract
        raise NotImplementedError


class Function(Expr):
    """``Function(fn, sources, name)``: value = fn(t, *source values)."""

    def __init__(self, fn: Callable[..., float], sources: Iterable[tuple[str, str]] = (),
                 name: str = "function"):
        self.fn = fn
        self.sources = tuple(tuple(s) for s in sources)
        self.name = name

    def __call__(self, t, *values):
        return self.fn(t, *values)


#: The penalty contact law F = k_c·max(0, y_head − w_wire) [N] (fmu_pantograph.contract).
contact_force = penalty_force


class ContactLaw(Expr):
    """The master's contact element for force-input pantographs:
    ``F = k_c·max(0, y_head − w_wire)`` from the pantograph's head height output ``head`` and the
    catenary's wire height output ``wire`` (each a (slave, variable) pair)."""

    def __init__(self, head: tuple[str, str], wire: tuple[str, str],
                 k_c: float = DEFAULT_CONTACT_STIFFNESS, name: str = "contact_force"):
        if not (math.isfinite(k_c) and k_c > 0):
            raise ValueError(f"k_c = {k_c!r}: contact stiffness must be finite and > 0 N/m")
        self.head, self.wire, self.k_c = tuple(head), tuple(wire), float(k_c)
        self.sources = (self.head, self.wire)
        self.name = name

    def __call__(self, t, y_head, w_wire):
        return penalty_force(y_head, w_wire, self.k_c)


class Position(Expr):
    """Prescribed position ``x = x0 + v·(t + lead)`` [m] (no sources).

    ``lead = 0``: the position at the communication point t_n; ``lead = h``: at the end of the
    step (what a pantograph stepped before the catenary in Gauss–Seidel order reports)."""

    def __init__(self, x0: float, v: float, name: str = "x", lead: float = 0.0):
        self.x0, self.v, self.name, self.lead = float(x0), float(v), name, float(lead)
        self.sources = ()

    def __call__(self, t):
        return self.x0 + self.v * (t + self.lead)

