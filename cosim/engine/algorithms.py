"""Coupling algorithms: how one macro step moves values between the slaves.

A registry maps the names the scenario files and the CLI use (``[simulation] master``,
``--master``) to classes; ``ORDERINGS`` lists them. A new algorithm subclasses
:class:`CouplingAlgorithm` and is added with :func:`register`.

The master hands ``macro_step`` one tuple per slave, in stepping order (see
``cosim.engine.master.Master._advance``): ``(plan, set_inputs or None, input refs, gather
indices or None, input buffer, computed inputs, do_step, read Reals or None, read Integers or
None, stepper or None)``; a stepper ``(t, h)`` sets the inputs from the input buffer, steps and
reads the Reals in one call (``FmuSlave.stepper``); ``current`` names the plan being worked on
when a slave fails.
"""
from __future__ import annotations

__all__ = ["CouplingAlgorithm", "Jacobi", "GaussSeidel", "ALGORITHMS", "ORDERINGS", "register",
           "algorithm", "fill_inputs", "set_inputs"]


class CouplingAlgorithm:
    """One fixed-step macro step t_n -> t_n + h over the slaves."""
    name = ""
    #: True: a slave takes the end-of-step outputs of the slaves stepped before it in the macro
    #: step (what a pantograph stepped first reports, the catenary then sees); False: every
    #: slave takes the outputs at t_n.
    sequential = False
    #: True: macro_step uses the slaves' steppers (set, step and read in one call) if given
    steppers = False

    def __init__(self):
        self.current = None

    def macro_step(self, calls, t: float, h: float, take, values) -> None:  # pragma: no cover
        raise NotImplementedError


def fill_inputs(gather, buf, exprs, t: float, take, values) -> None:
    """Gather a slave's linked inputs from the value vector into its input buffer (computed
    inputs evaluated at t)."""
    take(gather, out=buf)
    for slot, expr, idx in exprs:
        buf[slot] = expr(t, *values[idx])


def set_inputs(call, t: float, take, values) -> None:
    """Gather a slave's linked inputs (fill_inputs) and set them with one fmi2SetReal."""
    _, set_in, in_refs, gather, buf, exprs, *_ = call
    if set_in is not None:
        if gather is not None:
            fill_inputs(gather, buf, exprs, t, take, values)
        set_in(in_refs, buf)


class Jacobi(CouplingAlgorithm):
    """The inputs of all slaves from the outputs at t_n, then every slave steps t_n -> t_n+1
    (in the given order), then all outputs are read."""
    name = "jacobi"

    def macro_step(self, calls, t, h, take, values):
        for call in calls:
            self.current = call[0]
            set_inputs(call, t, take, values)
        for p, _, _, _, _, _, do_step, read, read_int, _ in calls:
            self.current = p
            do_step(t, h)
            if read is not None:
                read()
            if read_int is not None:
                read_int()


class GaussSeidel(CouplingAlgorithm):
    """The slaves one after the other in the given order, each from the freshest values: the
    outputs at t_n+1 of the slaves already stepped in this macro step, at t_n of the others."""
    name = "gauss-seidel"
    sequential = True
    steppers = True

    def macro_step(self, calls, t, h, take, values):
        for call in calls:
            p, set_in, in_refs, gather, buf, exprs, do_step, read, read_int, stepper = call
            self.current = p
            if stepper is not None:         # set, step and read in one call
                if gather is not None:
                    fill_inputs(gather, buf, exprs, t, take, values)
                stepper(t, h)
            else:
                set_inputs(call, t, take, values)
                do_step(t, h)
                if read is not None:
                    read()
            if read_int is not None:
                read_int()


ALGORITHMS: dict[str, type[CouplingAlgorithm]] = {}


def register(cls: type[CouplingAlgorithm]) -> type[CouplingAlgorithm]:
    """Add a coupling algorithm under its ``name`` (a class decorator)."""
    if not (isinstance(cls.name, str) and cls.name):
        raise ValueError(f"{cls!r}: a coupling algorithm needs a name")
    ALGORITHMS[cls.name] = cls
    return cls


for _cls in (Jacobi, GaussSeidel):
    register(_cls)
ORDERINGS = tuple(ALGORITHMS)


def algorithm(name: str) -> CouplingAlgorithm:
    """A new instance of the algorithm registered as ``name``; ValueError naming the known ones."""
    try:
        return ALGORITHMS[name]()
    except (KeyError, TypeError):
        raise ValueError(f"ordering = {name!r}: must be one of {', '.join(ALGORITHMS)}") from None
