"""Co-simulation master: fixed-step coupling algorithm, observers, scenario runner.

libcosim-like split: the *slaves* (:class:`cosim.fmu.FmuSlave`, or any object with the same small
interface, see :class:`SlaveLike`) know nothing of each other; the *algorithm* (:class:`Master`)
moves values between them once per macro step; *observers* (:class:`Recorder`) look at the values
after every step; the *scenario* layer (:func:`run_scenario_cosim`) builds the system from a
:class:`cosim.scenario.Scenario`.

Time
    Fixed macro step ``h``; the master keeps the integer step count ``n`` and the time is always
    computed as ``t_n = n·h`` (never accumulated, so 10^5 steps of 1e-4 s end at exactly
    ``100000·1e-4``).  ``do_step(t_n, h)`` is called with that communication point.  The run
    starts at t = 0.

Values
    Every value the master moves is a Real.  A *connection* copies an output of one slave to an
    input of another.  A *computed input* (:class:`Expr`: the contact law :class:`ContactLaw`, the
    prescribed position :class:`Position`, any :class:`Function`) evaluates a function of slave
    outputs (and of t) and sets the result on one or several inputs.  After each slave's step
    its outputs of interest are read with one ``get_reals`` call into the master's value vector;
    before each step the slave's linked inputs are gathered from that vector and set with one
    ``set_reals`` call.

Orderings
    ``"jacobi"``: the inputs of all slaves are computed from the outputs at t_n, then every slave
    steps t_n → t_n+1 (in the given order), then all outputs are read.
    ``"gauss-seidel"``: the slaves are stepped one after the other in the given order; each takes
    its inputs from the freshest values: outputs at t_n+1 of the slaves already stepped in this
    macro step, at t_n of the others.  A computed input is evaluated for each destination slave
    when that slave is about to step (so in Gauss–Seidel the two ends of a contact force may see
    different values, as the ordering prescribes).

Initialisation (:meth:`Master.initialize`)
    setupExperiment and enterInitializationMode on every slave; read all outputs; then, slave by
    slave in the initialisation order: set its linked inputs from the current values (with
    ``init_values`` overriding — constants or callables ``f(master)`` evaluated at that moment),
    exitInitializationMode, read its outputs.  This lets a slave's static state depend on the
    outputs of the slaves initialised before it (the catenary first, then the pantographs pressed
    against the wire it computed).

Errors
    Any exception of a slave during a step (or initialisation) surfaces as
    :class:`cosim.fmu.FmuError` ``"NAME at t=T s: MESSAGE"`` with the slave's name and the
    communication point; an FmuError raised by the slave itself passes unchanged.  After an
    error the master refuses to step further.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Protocol

import numpy as np

from .fmu import FmuError
from .results import RunResult, n_steps_for

__all__ = [
    "SlaveLike", "Expr", "Function", "ContactLaw", "Position", "contact_force", "Recorder",
    "Master", "ORDERINGS", "CosimResult", "run_scenario_cosim", "DEFAULT_SECTION_END_M",
    "DEFAULT_CONTACT_STIFFNESS",
]

ORDERINGS = ("jacobi", "gauss-seidel")
#: Section end used when the catenary FMU has no ``section_end`` output [m] (the 10 x 60 m
#: EN 50318:2002 reference section).
DEFAULT_SECTION_END_M = 600.0
#: Contact stiffness of the penalty contact law when the scenario does not override it [N/m].
DEFAULT_CONTACT_STIFFNESS = 50e3


class SlaveLike(Protocol):
    """The interface the master uses (FmuSlave implements it; test mocks imitate it)."""
    name: str

    def check(self, variable: str, causality=None, type=None) -> Any: ...
    def real_refs(self, names: Sequence[str]) -> Any: ...
    def set_reals(self, refs: Any, values: np.ndarray) -> None: ...
    def get_reals(self, refs: Any) -> np.ndarray: ...
    def setup_experiment(self, start_time: float = 0.0, stop_time: float | None = None) -> None: ...
    def enter_initialization_mode(self) -> None: ...
    def exit_initialization_mode(self) -> None: ...
    def do_step(self, t: float, h: float) -> None: ...
    def terminate(self) -> None: ...


# --------------------------------------------------------------------------- computed inputs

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


def contact_force(y_head: float, w_wire: float, k_c: float) -> float:
    """Penalty contact law: ``F = k_c·max(0, y_head − w_wire)`` [N] (>= 0: pushes the head down
    and the wire up; 0 when the head is below the wire)."""
    d = y_head - w_wire
    return k_c * d if d > 0.0 else 0.0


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
        d = y_head - w_wire
        return self.k_c * d if d > 0.0 else 0.0


class Position(Expr):
    """Prescribed position ``x = x0 + v·(t + lead)`` [m] (no sources).

    ``lead = 0``: the position at the communication point t_n; ``lead = h``: at the end of the
    step (what a pantograph stepped before the catenary in Gauss–Seidel order reports)."""

    def __init__(self, x0: float, v: float, name: str = "x", lead: float = 0.0):
        self.x0, self.v, self.name, self.lead = float(x0), float(v), name, float(lead)
        self.sources = ()

    def __call__(self, t):
        return self.x0 + self.v * (t + self.lead)


# --------------------------------------------------------------------------- observers

class Recorder:
    """Records chosen values after initialisation (row 0, t = 0) and after every macro step.

    ``signals``: (slave, variable) pairs (any variable the slave can read: outputs, inputs,
    parameters) or :class:`Expr` instances (evaluated from the current values).  ``names``
    defaults to ``"slave.variable"`` / ``expr.name``.  Storage is a preallocated float array of
    ``capacity`` rows (default: the number of steps the master plans, see Master.initialize);
    it grows by doubling if the run goes further.

    After the run: ``rec.t`` (n_rows,) [s], ``rec.data`` (n_rows × n_signals), ``rec[name]``
    (one column), ``rec.as_dict()``.
    """

    def __init__(self, signals: Sequence, names: Sequence[str] | None = None,
                 capacity: int | None = None):
        self.signals = list(signals)
        if names is None:
            names = [s.name if isinstance(s, Expr) else f"{s[0]}.{s[1]}" for s in self.signals]
        if len(names) != len(self.signals):
            raise ValueError(f"names: {len(names)} given for {len(self.signals)} signals")
        self.names = list(names)
        self._col = {n: i for i, n in enumerate(self.names)}
        self._capacity = capacity
        self._rows = 0
        self._buf = np.zeros((0, len(self.signals)))
        self._tbuf = np.zeros(0)
        self._var_cols = np.zeros(0, dtype=np.intp)
        self._var_idx = np.zeros(0, dtype=np.intp)
        self._exprs: list = []

    # protocol used by Master
    def attach(self, master: "Master") -> None:
        var_cols, var_idx, exprs = [], [], []
        for col, s in enumerate(self.signals):
            if isinstance(s, Expr):
                exprs.append((col, s, np.array([master._index_of(*src) for src in s.sources],
                                               dtype=np.intp)))
            else:
                var_cols.append(col)
                var_idx.append(master._index_of(*s))
        self._var_cols = np.array(var_cols, dtype=np.intp)
        self._var_idx = np.array(var_idx, dtype=np.intp)
        self._contiguous = bool(len(var_cols) == len(self.signals))
        self._exprs = exprs

    def start(self, planned_steps: int | None) -> None:
        cap = self._capacity if self._capacity is not None else (planned_steps or 1023) + 1
        self._buf = np.zeros((max(int(cap), 1), len(self.signals)))
        self._tbuf = np.zeros(max(int(cap), 1))
        self._rows = 0

    def reserve(self, rows: int) -> None:
        """Make room for at least *rows* rows in total (avoids growing during the run)."""
        if rows > self._tbuf.shape[0]:
            buf = np.zeros((int(rows), self._buf.shape[1]))
            buf[: self._rows] = self._buf[: self._rows]
            tbuf = np.zeros(int(rows))
            tbuf[: self._rows] = self._tbuf[: self._rows]
            self._buf, self._tbuf = buf, tbuf

    def observe(self, n: int, t: float, values: np.ndarray) -> None:
        k = self._rows
        if k >= self._tbuf.shape[0]:
            self._grow()
        self._tbuf[k] = t
        row = self._buf[k]
        if self._contiguous:
            values.take(self._var_idx, out=row)
        else:
            row[self._var_cols] = values[self._var_idx]
            for col, expr, idx in self._exprs:
                row[col] = expr(t, *values[idx])
        self._rows = k + 1

    def _grow(self) -> None:
        self.reserve(max(2 * self._tbuf.shape[0], 16))

    # results
    @property
    def t(self) -> np.ndarray:
        return self._tbuf[: self._rows]

    @property
    def data(self) -> np.ndarray:
        return self._buf[: self._rows]

    def __getitem__(self, name: str) -> np.ndarray:
        return self._buf[: self._rows, self._col[name]]

    def as_dict(self) -> dict[str, np.ndarray]:
        return {n: self[n] for n in self.names}


# --------------------------------------------------------------------------- algorithm

def _reader(values: np.ndarray, get, refs, sl: slice | None):
    """Call without arguments that reads ``refs`` after a step into ``values[sl]`` (None if
    there is nothing to read); ``sl`` None: the refs' buffer is that slice already, so ``get``
    alone fills it."""
    if refs is None:
        return None
    if sl is None:
        return partial(get, refs)

    def read():
        values[sl] = get(refs)
    return read


@dataclass
class _Plan:
    """Per-slave precomputed data of the step loop."""
    slave: Any
    out_refs: Any = None       # refs of the Real variables read after each step (None: none)
    out_lo: int = 0            # their slice in the value vector
    out_hi: int = 0
    int_refs: Any = None       # refs of the Integer variables read after each step (None: none)
    int_lo: int = 0
    int_hi: int = 0
    in_names: list = field(default_factory=list)
    in_refs: Any = None        # refs of the linked inputs (None: nothing to set)
    in_buf: np.ndarray = None  # their values, filled every step (the refs' own buffer if any)
    gather: np.ndarray = None  # value-vector index per input slot (plain connections)
    exprs: list = field(default_factory=list)   # (slot, expr, source indices)
    out_shared: bool = False   # out_refs' buffer is the value-vector slice (no copy after get)
    step_refs: Any = None      # in_refs, in_buf, gather as the step loop uses them: refs whose
    step_buf: np.ndarray = None    # buffer is the value vector itself when the inputs are one
    step_gather: np.ndarray = None  # run of it (then step_gather is None: nothing to gather)


class Master:
    """Fixed-step co-simulation master over a list of slaves (see the module docstring).

    Parameters
    ----------
    slaves : the slaves (unique ``name``), also the default stepping order.
    step_size : macro step h [s], > 0.
    connections : (src slave, src output, dst slave, dst input) tuples.
    computed : (Expr, targets) pairs, targets a list of (dst slave, dst input).
    ordering : "jacobi" or "gauss-seidel".
    order : slave names in stepping order (default: the order of ``slaves``).
    observers : e.g. Recorder instances.
    progress : optional ``progress(fraction)`` (0 < fraction <= 1 of the steps of a
        :meth:`run`), called every ~1 % of the steps and at the end.
    reads : extra (slave, variable) pairs to keep up to date in the value vector (for
        :meth:`value` and ``init_values`` callables).
    """

    def __init__(self, slaves: Sequence, step_size: float, *,
                 connections: Iterable[tuple[str, str, str, str]] = (),
                 computed: Iterable[tuple[Expr, Sequence[tuple[str, str]]]] = (),
                 ordering: str = "jacobi", order: Sequence[str] | None = None,
                 observers: Iterable = (), progress: Callable[[float], Any] | None = None,
                 reads: Iterable[tuple[str, str]] = ()):
        h = float(step_size)
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"step_size = {step_size!r}: must be a finite time > 0 s")
        if ordering not in ORDERINGS:
            raise ValueError(f"ordering = {ordering!r}: must be one of {', '.join(ORDERINGS)}")
        self.slaves = list(slaves)
        if not self.slaves:
            raise ValueError("slaves: at least one slave is needed")
        self._by_name: dict[str, Any] = {}
        for s in self.slaves:
            if s.name in self._by_name:
                raise ValueError(f"slaves: two slaves named {s.name!r}")
            self._by_name[s.name] = s
        self.h = h
        self.ordering = ordering
        if order is None:
            order = [s.name for s in self.slaves]
        order = list(order)
        if sorted(order) != sorted(self._by_name):
            raise ValueError(f"order = {order!r}: must name every slave exactly once")
        self.order = order
        self.connections = [tuple(c) for c in connections]
        self.computed = [(e, [tuple(t) for t in targets]) for e, targets in computed]
        self.observers = list(observers)
        self.progress = progress
        self._n = 0
        self._failed: BaseException | None = None
        self._initialized = False
        self._build(list(reads))

    # ------------------------------------------------------------------- set-up
    def _slave(self, name: str):
        try:
            return self._by_name[name]
        except KeyError:
            raise ValueError(f"no slave named {name!r} (slaves: "
                             f"{', '.join(self._by_name)})") from None

    def _build(self, reads: list) -> None:
        read_vars: dict[str, list[str]] = {s.name: [] for s in self.slaves}
        int_vars: dict[str, list[str]] = {s.name: [] for s in self.slaves}

        def want(slave: str, var: str, causality=None) -> None:
            s = self._slave(slave)
            v = s.check(var, causality)
            vtype = getattr(v, "type", "Real")        # mocks may return a plain name
            if vtype == "Integer":
                if var not in int_vars[slave]:
                    int_vars[slave].append(var)
            elif vtype == "Real":
                if var not in read_vars[slave]:
                    read_vars[slave].append(var)
            else:
                raise ValueError(f"{slave}.{var} is {vtype}: the master reads Real and Integer "
                                 "variables only")

        inputs: dict[str, dict[str, Any]] = {s.name: {} for s in self.slaves}

        def target(slave: str, var: str, source) -> None:
            s = self._slave(slave)
            s.check(var, "input")
            if var in inputs[slave]:
                raise ValueError(f"input {slave}.{var} is the target of two links")
            inputs[slave][var] = source

        for src, svar, dst, dvar in self.connections:
            want(src, svar, "output")
            target(dst, dvar, (src, svar))
        for expr, targets in self.computed:
            if not isinstance(expr, Expr):
                raise TypeError(f"computed: {expr!r} is not an Expr")
            for src, svar in expr.sources:
                want(src, svar, "output")
            if not targets:
                raise ValueError(f"computed: {expr.name} has no target")
            for dst, dvar in targets:
                target(dst, dvar, expr)
        for slave, var in reads:
            want(slave, var)
        for obs in self.observers:
            for sig in getattr(obs, "signals", ()):
                if isinstance(sig, Expr):
                    for src, svar in sig.sources:
                        want(src, svar)
                else:
                    want(*sig)

        # value vector layout: one contiguous slice per slave
        self._yindex: dict[tuple[str, str], int] = {}
        plans: dict[str, _Plan] = {}
        k = 0
        for s in self.slaves:
            names = read_vars[s.name]
            p = _Plan(slave=s, out_lo=k, out_hi=k + len(names))
            for var in names:
                self._yindex[(s.name, var)] = k
                k += 1
            ints = int_vars[s.name]
            p.int_lo, p.int_hi = k, k + len(ints)
            if ints:
                p.int_refs = s.int_refs(ints)
            for var in ints:
                self._yindex[(s.name, var)] = k
                k += 1
            plans[s.name] = p
        self._values = np.zeros(max(k, 1))   # never empty: gather slots of Exprs read [0]
        for s in self.slaves:
            p = plans[s.name]
            names = read_vars[s.name]
            if names and getattr(s, "refs_share_buffers", False):
                # fmi2GetReal writes straight into the value vector
                p.out_refs = s.real_refs(names, buffer=self._values[p.out_lo:p.out_hi])
                p.out_shared = True
            elif names:
                p.out_refs = s.real_refs(names)
        for s in self.slaves:
            p = plans[s.name]
            names = list(inputs[s.name])
            p.in_names = names
            if names:
                p.in_refs = s.real_refs(names)
                buf = getattr(p.in_refs, "values", None)   # an FmuSlave RealRefs: fill in place
                ok = isinstance(buf, np.ndarray) and buf.shape == (len(names),)
                p.in_buf = buf if ok and buf.dtype == np.float64 else np.zeros(len(names))
                gather = np.zeros(len(names), dtype=np.intp)
                for slot, var in enumerate(names):
                    src = inputs[s.name][var]
                    if isinstance(src, Expr):
                        idx = np.array([self._yindex[x] for x in src.sources], dtype=np.intp)
                        p.exprs.append((slot, src, idx))
                    else:
                        gather[slot] = self._yindex[src]
                p.gather = gather
                p.step_refs, p.step_buf, p.step_gather = p.in_refs, p.in_buf, gather
                run = gather[0] + np.arange(len(names))
                if not p.exprs and getattr(s, "refs_share_buffers", False) and \
                        np.array_equal(gather, run):
                    # the inputs are one run of the value vector: in the step loop fmi2SetReal
                    # reads them from it (initialisation keeps in_refs, whose buffer is private)
                    view = self._values[run[0]:run[0] + len(names)]
                    p.step_refs, p.step_buf, p.step_gather = \
                        s.real_refs(names, buffer=view), view, None
        self._plans = [plans[name] for name in self.order]
        self._plan_by_name = plans
        for obs in self.observers:
            if hasattr(obs, "attach"):
                obs.attach(self)

    def _index_of(self, slave: str, var: str) -> int:
        try:
            return self._yindex[(slave, var)]
        except KeyError:
            raise ValueError(f"{slave}.{var} is not read by the master "
                             "(add it to reads or to an observer)") from None

    # ------------------------------------------------------------------- state
    @property
    def n(self) -> int:
        """Macro steps done."""
        return self._n

    @property
    def time(self) -> float:
        """Current time t = n·h [s]."""
        return self._n * self.h

    def value(self, slave: str, var: str) -> float:
        """Current value of a variable the master reads (after the last step / exit of init)."""
        return float(self._values[self._index_of(slave, var)])

    @property
    def values(self) -> dict[tuple[str, str], float]:
        return {key: float(self._values[i]) for key, i in self._yindex.items()}

    # ------------------------------------------------------------------- helpers (loop)
    def _fill_inputs(self, p: _Plan, t: float, init: Mapping | None = None) -> None:
        values = self._values
        buf = p.in_buf
        values.take(p.gather, out=buf)
        for slot, expr, idx in p.exprs:
            buf[slot] = expr(t, *values[idx])
        if init:
            name = p.slave.name
            for slot, var in enumerate(p.in_names):
                if (name, var) in init:
                    v = init[(name, var)]
                    buf[slot] = float(v(self) if callable(v) else v)

    def _read(self, p: _Plan) -> None:
        if p.out_refs is not None:
            self._values[p.out_lo:p.out_hi] = p.slave.get_reals(p.out_refs)
        if p.int_refs is not None:
            self._values[p.int_lo:p.int_hi] = p.slave.get_integers(p.int_refs)

    def _wrap(self, exc: BaseException, slave, t: float) -> FmuError:
        if isinstance(exc, FmuError):
            return exc
        name = getattr(slave, "name", "?") if slave is not None else "master"
        detail = " ".join(str(exc).split()) or type(exc).__name__
        return FmuError(f"{name} at t={t:.6f} s: {detail}", slave=name, time=t, detail=detail)

    # ------------------------------------------------------------------- initialisation
    def initialize(self, *, planned_steps: int | None = None,
                   init_values: Mapping[tuple[str, str], Any] | None = None,
                   init_order: Sequence[str] | None = None,
                   parameters: Mapping[tuple[str, str], Any] | None = None) -> None:
        """Initialise every slave (see the module docstring) and record row 0.

        ``planned_steps``: number of macro steps that will be run (sets stopTime = n·h and the
        recorders' capacity).  ``init_values``: {(slave, input): value or callable(master)}
        overriding the linked inputs of that slave at its exit of initialisation (and setting
        unlinked inputs, which are then set by name).  ``init_order``: slave names, default the
        stepping order.  ``parameters``: {(slave, variable): value} set by name (``slave.set``)
        before setupExperiment / enterInitializationMode.
        """
        if self._initialized:
            raise RuntimeError("initialize() was already called")
        init = dict(init_values or {})
        order = list(init_order) if init_order is not None else list(self.order)
        if sorted(order) != sorted(self._by_name):
            raise ValueError(f"init_order = {order!r}: must name every slave exactly once")
        stop = planned_steps * self.h if planned_steps else None
        slave = None
        try:
            for (sname, var), value in (parameters or {}).items():
                slave = self._slave(sname)
                slave.set(var, value)
            for slave in self.slaves:
                slave.setup_experiment(0.0, stop)
            for slave in self.slaves:
                slave.enter_initialization_mode()
            for p in self._plans:
                slave = p.slave
                self._read(p)
            for name in order:
                p = self._plan_by_name[name]
                slave = p.slave
                if p.in_refs is not None:
                    self._fill_inputs(p, 0.0, init)
                    slave.set_reals(p.in_refs, p.in_buf)
                for (sname, var), v in init.items():   # unlinked inputs given a start value
                    if sname == name and var not in p.in_names:
                        slave.set(var, float(v(self) if callable(v) else v))
                slave.exit_initialization_mode()
                self._read(p)
        except Exception as exc:
            self._failed = exc
            raise self._wrap(exc, slave, 0.0) from None
        self._initialized = True
        for obs in self.observers:
            if hasattr(obs, "start"):
                obs.start(planned_steps)
            obs.observe(0, 0.0, self._values)

    # ------------------------------------------------------------------- stepping
    def step(self, n_steps: int = 1) -> None:
        """Advance ``n_steps`` macro steps (no progress callback)."""
        self._advance(int(n_steps), None, 0, 0)

    def run(self, n_steps: int) -> None:
        """Advance ``n_steps`` macro steps, calling the progress callback every ~1 %."""
        n_steps = int(n_steps)
        if n_steps < 0:
            raise ValueError(f"n_steps = {n_steps}: must be >= 0")
        every = max(1, n_steps // 100)
        self._advance(n_steps, self.progress, every, n_steps)
        if self.progress is not None:
            self.progress(1.0)

    def _advance(self, n_steps: int, progress, every: int, total: int) -> None:
        if self._failed is not None:
            raise FmuError(f"master at t={self.time:.6f} s: a slave failed before, "
                           f"cannot continue ({self._failed})")
        if not self._initialized:
            raise RuntimeError("call initialize() before stepping")
        h = self.h
        values = self._values
        observers = [o.observe for o in self.observers]
        # per slave, in stepping order, its bound methods and buffers fetched once: (plan,
        # set_reals or None, input refs, gather, input buffer, exprs, do_step, read Reals or
        # None, read Integers or None); the reads are calls without arguments
        calls = [(p, p.slave.set_reals if p.in_refs is not None else None, p.step_refs,
                  p.step_gather, p.step_buf, p.exprs, p.slave.do_step,
                  _reader(values, p.slave.get_reals, p.out_refs,
                          None if p.out_shared else slice(p.out_lo, p.out_hi)),
                  _reader(values, getattr(p.slave, "get_integers", None), p.int_refs,
                          slice(p.int_lo, p.int_hi))) for p in self._plans]
        take = values.take
        jacobi = self.ordering == "jacobi"
        n = self._n
        end = n + n_steps
        done = 0
        countdown = every
        p = None
        t = n * h
        try:
            while n < end:
                t = n * h
                for p, set_in, in_refs, gather, buf, exprs, do_step, read, read_int in calls:
                    if set_in is not None:
                        if gather is not None:
                            take(gather, out=buf)
                            for slot, expr, idx in exprs:
                                buf[slot] = expr(t, *values[idx])
                        set_in(in_refs, buf)
                    if jacobi:
                        continue            # every input is set before any slave steps
                    do_step(t, h)
                    if read is not None:
                        read()
                    if read_int is not None:
                        read_int()
                if jacobi:
                    for p, _, _, _, _, _, do_step, read, read_int in calls:
                        do_step(t, h)
                        if read is not None:
                            read()
                        if read_int is not None:
                            read_int()
                n += 1
                self._n = n
                p = None
                t1 = n * h
                for observe in observers:
                    observe(n, t1, values)
                if progress is not None:
                    done += 1
                    countdown -= 1
                    if countdown == 0:
                        countdown = every
                        progress(done / total)
        except Exception as exc:
            self._failed = exc
            raise self._wrap(exc, p.slave if p is not None else None, t) from None

    # ------------------------------------------------------------------- end
    def terminate(self) -> None:
        """fmi2Terminate on every slave (errors of slaves that already failed are ignored)."""
        first = None
        for s in self.slaves:
            try:
                s.terminate()
            except Exception as exc:  # keep terminating the others
                if first is None and self._failed is None:
                    first = self._wrap(exc, s, self.time)
        if first is not None:
            raise first


# --------------------------------------------------------------------------- scenario runner

#: Reference force of the second static probe of a force-input pantograph [N].
_PROBE_FORCE_N = 100.0
_PROBE_HEIGHT_M = 0.05     # second wire height of the static probes of a force-output pantograph
#: Variables of the LumpedPantograph.fmu contract (DESIGN §2) the runner uses.
_LP_PARAMETERS = ("m1", "k1", "c1", "m2", "k2", "c2", "m3", "k3", "c3", "F_static", "speed_kmh",
                  "x0", "contact_stiffness", "internal_contact")
_LP_INPUTS = ("w_wire", "F_contact_in")
_LP_OUTPUTS = ("x", "y_head", "v_head", "F_contact")
_CAT_PARAMETERS = ("catenary_file", "f_cutoff_hz", "n_pantographs")


class CosimResult(RunResult):
    """Time series of a co-simulated scenario: a :class:`cosim.results.RunResult` (the type the
    monolithic reference returns, so the CLI treats both alike), samples at t_i = i·h.

    ``names`` (pantographs, scenario order); ``t`` (n,) [s]; ``x``, ``F``, ``w``, ``y_head``
    (n, P): position [m], contact force [N] (>= 0, pressing), contact-wire height at the contact
    point [m], head height [m] (NaN for a displacement-in pantograph, which does not report it);
    ``uplift`` (n, 1) [m]: the catenary FMU's ``uplift_max`` output — the largest
    registration-arm uplift over ALL arms of the section (the FMU has no per-arm outputs), given
    one column whose ``support_x`` is the centre of the analysis window so that the metrics code
    keeps it (see ``run["uplift_source"]``); (n, 0) if the FMU has no such output; ``n_slack``
    (n,) int (zeros if the FMU has no ``n_slack`` output); ``support_x``/``dropper_x`` empty
    unless given to run_scenario_cosim; ``run``: run information (see run_scenario_cosim), also
    available as ``info``.
    """

    @property
    def info(self) -> dict:
        return self.run

    @property
    def uplift_max(self) -> np.ndarray | None:
        """(n,) largest support uplift [m] reported by the catenary FMU, or None."""
        return self.uplift[:, 0] if self.uplift.shape[1] else None

    def pantograph(self, k: int) -> dict[str, np.ndarray]:
        """The series of pantograph k (0-based): t, x, F, w, y_head."""
        return {"t": self.t, "x": self.x[:, k], "F": self.F[:, k], "w": self.w[:, k],
                "y_head": self.y_head[:, k]}


@dataclass
class _Pant:
    name: str
    k: int                      # 1-based contact index on the catenary
    key: str                    # "[[pantograph]][k]"
    slave: Any
    kind: str                   # "internal" | "force_in" | "displacement_in"
    parameters: dict            # name -> value set before initialisation (also on probes)
    force: str = ""             # FMU variable of the contact force (input or output)
    disp: str = ""              # FMU variable of the head height (force_in) / wire height input
    position: str | None = None  # FMU output giving x, or None: x = x0 + v t by the master
    x0: float = 0.0
    k_c: float = DEFAULT_CONTACT_STIFFNESS
    F_static: float = 0.0       # static contact force against a wire at height 0 [N]
    F_start: float = 0.0        # static contact force in equilibrium with the catenary [N]
    slope: float = 0.0          # internal / displacement_in: dF_static/dw [N/m] (probes)
    a: float = 0.0              # force_in: static head height at zero force [m]
    b: float = 0.0              # force_in: static compliance -dy/dF [m/N]
    static_init: str = ""


def _input_error(file: str, key: str, value: Any, reason: str):
    from .errors import InputError
    return InputError.at(file, key, value, reason)


def _fmu_path(fmus: Mapping, name: str) -> str:
    for key in (name, {"ModalCatenary": "catenary", "LumpedPantograph": "pantograph"}[name]):
        if key in fmus and fmus[key]:
            return str(fmus[key])
    raise ValueError(f"fmus: no {name!r} entry (give the path of {name}.fmu, e.g. from "
                     "cosim.build.cached_fmus())")


def _open(path: str, name: str, file: str, key: str, value: Any):
    """FmuSlave for a user-given FMU; InputError (scenario file, key) if it cannot be loaded."""
    from .fmu import FmuSlave
    try:
        return FmuSlave(path, name)
    except FmuError as err:
        raise _input_error(file, key, value, f"cannot load the FMU: {err}") from None


def _probe(p: _Pant, inp: str, value: float, out: str) -> float:
    """Static output *out* of a fresh instance of p's FMU initialised with input *inp* = value."""
    from .fmu import FmuSlave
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


def _static_state(p: _Pant) -> None:
    """Static law of pantograph p pressed against a wire at height w, from probe instances of
    its FMU: F_static(w) = F_static + slope·w (force output; probes at w = 0 and 5 cm) or, for
    force_in, the linear law y_static(F) = a − b·F with the master's contact law."""
    once = bool(getattr(p.slave, "can_instantiate_once", False))
    if p.kind in ("internal", "displacement_in"):
        inp, out = ("w_wire", "F_contact") if p.kind == "internal" else (p.disp, p.force)
        if once:
            p.F_static = float(p.parameters.get("F_static", 0.0)) if p.kind == "internal" else 0.0
            p.static_init = "parameter" if p.kind == "internal" else "none"
        else:
            p.F_static = _probe(p, inp, 0.0, out)
            p.slope = (_probe(p, inp, _PROBE_HEIGHT_M, out) - p.F_static) / _PROBE_HEIGHT_M
            p.static_init = "probe"
    else:   # force_in: y(F) from two probes, then F = k_c (y(F) - w) solved for w = 0
        if once:
            p.a, p.b, p.F_static, p.static_init = 0.0, 0.0, 0.0, "none"
            return
        y0 = _probe(p, p.force, 0.0, p.disp)
        y1 = _probe(p, p.force, _PROBE_FORCE_N, p.disp)
        p.a, p.b = y0, (y0 - y1) / _PROBE_FORCE_N
        p.F_static, p.static_init = _force_in_static(p, 0.0), "probe"


def _static_law(p: _Pant) -> tuple[float, float]:
    """(f0 [N], s [N/m]): pantograph p's static law F = max(0, f0 + s·w) against a wire at
    height w (F_static whatever w if its FMU could not be probed)."""
    if p.static_init in ("parameter", "none"):
        return p.F_static, 0.0
    if p.kind == "force_in":
        return _force_in_law(p)
    return p.F_static, p.slope


def _static_force(p: _Pant, w: float) -> float:
    """Static contact force [N] of pantograph p pressed against a wire at height w [m]."""
    f0, s = _static_law(p)
    return max(0.0, f0 + s * w)


def _equilibrium(cat, pants: list, tol_N: float = 1e-9, max_iter: int = 20) -> list[float]:
    """Static contact forces F_k in equilibrium: each pantograph's static law at the catenary's
    static height w_k(F), with the catenary in initialization mode (its outputs are the static
    state for the inputs set so far).

    The catenary's static heights are linear in the forces, w = w0 + C·F (droppers linear in
    statics), and so are the pantographs' laws while in contact, F = f0 + s·w: w0 and C come
    from n + 1 evaluations and F from one linear solve, then checked (and refined by fixed-point
    rounds for a law that is not linear, e.g. a pantograph that leaves the wire). The forces with
    the smallest residual are returned. A catenary FMU whose outputs do not follow its inputs
    before initialisation ends gives C = 0: the laws at its reported heights."""
    n = len(pants)
    for p in pants:
        cat.set(f"x_{p.k}", p.x0)

    def heights(F) -> np.ndarray:
        for p, f in zip(pants, F):
            cat.set(f"F_{p.k}", float(f))
        return np.array([float(cat.get(f"w_{p.k}")) for p in pants])

    w0 = heights(np.zeros(n))
    C = np.column_stack([(heights(_PROBE_FORCE_N * np.eye(n)[j]) - w0) / _PROBE_FORCE_N
                         for j in range(n)])
    f0, slope = np.array([_static_law(p) for p in pants]).T
    try:
        F = np.maximum(np.linalg.solve(np.eye(n) - slope[:, None] * C, f0 + slope * w0), 0.0)
    except np.linalg.LinAlgError:
        F = f0
    best, best_res = F, math.inf
    for _ in range(max_iter):
        new = np.array([_static_force(p, w) for p, w in zip(pants, heights(F))])
        res = float(np.max(np.abs(new - F)))
        if res < best_res:
            best, best_res = F, res
        if res <= tol_N:
            break
        F = new
    return [float(f) for f in best]


def _force_in_law(p: _Pant) -> tuple[float, float]:
    """(f0, s) of a linear force-input pantograph (y = a − b·F) pressed against a wire at w by
    the master's contact law: F = k_c (a − w)/(1 + k_c b) = f0 + s·w."""
    denominator = 1.0 + p.k_c * p.b
    s = -p.k_c / denominator if denominator > 0 else -p.k_c
    return -s * p.a, s


def _force_in_static(p: _Pant, w: float) -> float:
    """Static contact force of a linear force-input pantograph pressed against a wire at w."""
    f0, s = _force_in_law(p)
    return max(0.0, f0 + s * w)


def _setup_pantograph(k: int, p, scenario, fmus: Mapping) -> _Pant:
    file = str(scenario.path)
    key = f"[[pantograph]][{k}]"
    sim = scenario.simulation
    if p.mapping is None:
        if p.is_builtin:
            from .fmu import FmuSlave
            slave = FmuSlave(_fmu_path(fmus, "LumpedPantograph"), p.name)
        else:
            slave = _open(p.fmu, p.name, file, f"{key}.fmu", p.fmu)
        try:
            for var in _LP_PARAMETERS:
                slave.check(var, "parameter")
            for var in _LP_INPUTS:
                slave.check(var, "input")
            for var in _LP_OUTPUTS:
                slave.check(var, "output")
        except FmuError as err:
            slave.close()
            if p.is_builtin:
                raise
            raise _input_error(file, f"{key}.fmu", p.fmu,
                               f"not a LumpedPantograph.fmu-contract FMU ({err.detail}); a "
                               "third-party FMU needs a [pantograph.mapping]") from None
        parameters = {"speed_kmh": sim.speed_kmh, "x0": p.x0_m, "internal_contact": True}
        parameters.update(p.params)
        pant = _Pant(name=p.name, k=k, key=key, slave=slave, kind="internal",
                     parameters=parameters, force="F_contact", disp="y_head", position="x",
                     x0=p.x0_m, k_c=float(p.params.get("contact_stiffness",
                                                       DEFAULT_CONTACT_STIFFNESS)))
        for var, value in parameters.items():
            try:
                slave.set(var, value)
            except FmuError as err:
                slave.close()
                if var in p.params:
                    raise _input_error(file, f"{key}.params.{var}", value, err.detail) from None
                raise
        return pant

    m = p.mapping
    slave = _open(p.fmu, p.name, file, f"{key}.fmu", p.fmu)
    mode = m["mode"]
    roles = ({"force": "input", "displacement": "output"} if mode == "force_in"
             else {"force": "output", "displacement": "input"})
    if m.get("position"):
        roles["position"] = "output"
    try:
        for role, causality in roles.items():
            name = m[role]
            try:
                slave.check(name, causality, type="Real")
            except FmuError as err:
                what = {"force": "contact force", "displacement": "head displacement"
                        if mode == "force_in" else "wire height", "position": "position x"}[role]
                raise _input_error(file, f"{key}.mapping.{role}", name,
                                   f"{err.detail} (mode {mode!r}: the {what} is the FMU's "
                                   f"{causality})") from None
        parameters = dict(m.get("parameters") or {})
        for name, value in parameters.items():
            try:
                slave.check(name, ("parameter", "input"))
                slave.set(name, value)
            except FmuError as err:
                raise _input_error(file, f"{key}.mapping.parameters.{name}", value,
                                   err.detail) from None
    except BaseException:
        slave.close()
        raise
    return _Pant(name=p.name, k=k, key=key, slave=slave, kind=mode, parameters=parameters,
                 force=m["force"], disp=m["displacement"], position=m.get("position") or None,
                 x0=p.x0_m)


def run_scenario_cosim(scenario, fmus: Mapping[str, Any] | None = None, progress=None, *,
                       ordering: str | None = None, support_x=None,
                       dropper_x=None) -> CosimResult:
    """Co-simulate a :class:`cosim.scenario.Scenario` through its FMUs and return the series.

    ``fmus``: {"ModalCatenary": path, "LumpedPantograph": path} ("catenary"/"pantograph" are
    accepted as keys too); None = cosim.build.cached_fmus() (built on first use).
    ``progress(fraction)`` is called every ~1 % of the macro steps.  ``ordering`` overrides
    ``scenario.simulation.master``.  ``support_x`` / ``dropper_x`` [m] (from the catenary
    description, if the caller has it) are only passed through to the result for the report.

    System: one ModalCatenary instance (parameters catenary_file, f_cutoff_hz, n_pantographs)
    and one instance per ``[[pantograph]]``; pantograph k uses the catenary's x_k, F_k, w_k.

    * built-in (or an FMU following the LumpedPantograph.fmu contract): parameters from
      ``[pantograph.params]`` plus speed_kmh, x0 and internal_contact = true; plain connections
      pant.x → cat.x_k, pant.F_contact → cat.F_k, cat.w_k → pant.w_wire.
    * third party, mode "force_in": the master's contact law F = k_c·max(0, y_head − w_k)
      (k_c = 50 kN/m) from the FMU's displacement output and cat.w_k, set on the FMU's force
      input and on cat.F_k each macro step.
    * third party, mode "displacement_in": plain connections cat.w_k → displacement input, force
      output → cat.F_k.
    * third party positions: the mapped ``position`` output → cat.x_k, otherwise the master's
      x = x0 + v·t (t = the communication point t_n; t_n+1 in Gauss–Seidel, where the pantographs
      step before the catenary, as the built-in pantograph reports it).
    Heights of every pantograph FMU are in the catenary's frame (relative to the nominal
    contact-wire height, upward positive), as DESIGN §2 states.

    Orderings: "jacobi"; "gauss-seidel" steps the pantographs first (in scenario order), then the
    catenary, which thus gets the end-of-step positions and forces.

    Initialisation (no start-up spike): the static law of each pantograph pressed against a
    wire at height w is found from throw-away *probe* instances of its FMU (built-in: exit
    initialisation with w_wire = 0 and 5 cm and read F_contact, F(w) is linear;
    displacement_in: likewise with its wire height input; force_in: head height at 0 N and at
    100 N, which gives its linear static law y = a − b·F and F = k_c (a − w)/(1 + k_c b)).  The
    contact forces in static equilibrium with the catenary follow from one linear solve against
    the catenary in initialization mode (its outputs are the static state for the inputs set so
    far, linear in the forces), checked and refined by fixed-point rounds (_equilibrium).  The catenary leaves initialisation first, with x_k = x0
    and those forces, and reports w_k; each pantograph then leaves initialisation pressed
    against that w_k, with the same force.  An FMU that can be instantiated only once per
    process is not probed (the built-in contract's F_static parameter, or 0 N, is used; a
    start-up transient follows).

    Duration: ``simulation.duration_s``, else until the leading pantograph (largest x0) reaches
    the end of the section: the catenary FMU's output ``section_end`` [m] if it has one, else
    DEFAULT_SECTION_END_M = 600 m (the EN 50318:2002 reference section).  Steps:
    cosim.results.n_steps_for (floor(duration / macro_step_s), as the monolithic reference).
    If the catenary FMU has outputs ``section_start``, ``section_end`` and ``wave_speed`` [m/s],
    cosim.scenario.check_against_catenary is applied.  If it has parameters ``uplift_start_m``
    and ``uplift_end_m``, they are set to the analysis window (its ``uplift_max`` output is then
    meant to cover only the arms in that window).

    ``run`` (alias ``info``): wall_s (the stepping loop), init_s (loading + initialisation), simulated_s,
    real_time_factor (simulated_s / wall_s: > 1 is faster than real time), macro_step_s,
    macro_steps, master, modes_contact_wire / modes_messenger (the catenary FMU's outputs
    ``n_modes_contact`` / ``n_modes_messenger``, None if it has none), section_end_m,
    section_end_source ("fmu" | "default" | "duration"), pantographs (per pantograph: kind,
    static_init, F_static_N), fmus (paths), uplift_source.

    Errors: a problem with a user-given FMU or mapping raises cosim.errors.InputError naming the
    scenario file, the key (``[[pantograph]][k].mapping.force`` …) and the variable; a failing
    slave during the run raises FmuError "NAME at t=T s: MESSAGE".  Every instance is freed.
    """
    from .fmu import FmuSlave

    if fmus is None:
        from .build import cached_fmus
        fmus = cached_fmus()
    t_start = _time.perf_counter()
    sim = scenario.simulation
    file = str(scenario.path)
    ordering = ordering or sim.master
    if ordering not in ORDERINGS:
        raise ValueError(f"ordering = {ordering!r}: must be one of {', '.join(ORDERINGS)}")
    h = float(sim.macro_step_s)
    v = float(sim.speed_mps)
    names = [p.name for p in scenario.pantographs]
    cat_name = "catenary"
    while cat_name in names:
        cat_name += "_"
    gs = ordering == "gauss-seidel"
    opened: list = []
    try:
        cat = FmuSlave(_fmu_path(fmus, "ModalCatenary"), cat_name)
        opened.append(cat)
        n_p = len(scenario.pantographs)
        for var in _CAT_PARAMETERS:
            cat.check(var, "parameter")
        for k in range(1, n_p + 1):
            cat.check(f"x_{k}", "input")
            cat.check(f"F_{k}", "input")
            cat.check(f"w_{k}", "output")
        cat.set("catenary_file", scenario.catenary_file or "")
        cat.set("f_cutoff_hz", float(sim.f_cutoff_hz))
        cat.set("n_pantographs", n_p)
        uplift_window = all(cat.has(v, "parameter") for v in ("uplift_start_m", "uplift_end_m"))
        if uplift_window:   # optional: the FMU restricts uplift_max to the analysis window
            cat.set("uplift_start_m", float(scenario.analysis.start_m))
            cat.set("uplift_end_m", float(scenario.analysis.end_m))

        pants: list[_Pant] = []
        for k, p in enumerate(scenario.pantographs, start=1):
            pant = _setup_pantograph(k, p, scenario, fmus)
            opened.append(pant.slave)
            pants.append(pant)
        for pant in pants:
            _static_state(pant)

        start: dict[int, float] = {}

        def start_force(k: int) -> float:
            """Contact force k of the static start; computed when the catenary's inputs are set
            at initialisation (it is then in initialization mode, see _equilibrium)."""
            if not start:
                for pant, f in zip(pants, _equilibrium(cat, pants)):
                    start[pant.k] = pant.F_start = f
            return start[k]

        connections, computed, init = [], [], {}
        signals, sig_names = [], []
        for pant in pants:
            k, pn = pant.k, pant.name
            w_k = (cat_name, f"w_{k}")
            init[(cat_name, f"x_{k}")] = pant.x0
            init[(cat_name, f"F_{k}")] = lambda master, k=k: start_force(k)
            if pant.kind == "internal":
                connections += [(pn, "x", cat_name, f"x_{k}"),
                                (pn, "F_contact", cat_name, f"F_{k}"),
                                (cat_name, f"w_{k}", pn, "w_wire")]
                x_sig, f_sig, y_sig = (pn, "x"), (pn, "F_contact"), (pn, "y_head")
            else:
                if pant.position:
                    connections.append((pn, pant.position, cat_name, f"x_{k}"))
                    x_sig = (pn, pant.position)
                else:
                    computed.append((Position(pant.x0, v, name=f"x_{k}", lead=h if gs else 0.0),
                                     [(cat_name, f"x_{k}")]))
                    x_sig = Position(pant.x0, v, name=f"x_{k}")
                if pant.kind == "force_in":
                    law = ContactLaw((pn, pant.disp), w_k, k_c=pant.k_c, name=f"F_{k}")
                    computed.append((law, [(pn, pant.force), (cat_name, f"F_{k}")]))
                    init[(pn, pant.force)] = (lambda master, pant=pant, w_k=w_k:
                                              _force_in_static(pant, master.value(*w_k)))
                    f_sig, y_sig = law, (pn, pant.disp)
                else:
                    connections += [(cat_name, f"w_{k}", pn, pant.disp),
                                    (pn, pant.force, cat_name, f"F_{k}")]
                    f_sig, y_sig = (pn, pant.force), None
            for kind, sig in (("x", x_sig), ("F", f_sig), ("w", w_k), ("y", y_sig)):
                if sig is not None:
                    signals.append(sig)
                    sig_names.append(f"{kind}_{k}")
        has_uplift = cat.has("uplift_max", "output")
        if has_uplift:
            signals.append((cat_name, "uplift_max"))
            sig_names.append("uplift_max")
        # the Real twin is read in the same fmi2GetReal as w_k (one FMI call less per step)
        slack_var = next((name for name, vtype in (("n_slack_real", "Real"), ("n_slack", "Integer"))
                          if cat.has(name, "output") and cat.variables[name].type == vtype), None)
        has_slack = slack_var is not None
        if has_slack:
            signals.append((cat_name, slack_var))
            sig_names.append("n_slack")
        rec = Recorder(signals, sig_names)

        section_end, source = DEFAULT_SECTION_END_M, "default"
        planned = None
        if sim.duration_s is not None:
            planned = n_steps_for(scenario, section_end)
        slaves = [cat] + [pant.slave for pant in pants]
        order = [pant.name for pant in pants] + [cat_name] if gs else None
        master = Master(slaves, h, connections=connections, computed=computed,
                        ordering=ordering, order=order, observers=[rec], progress=progress)
        master.initialize(planned_steps=planned, init_values=init,
                          init_order=[cat_name] + [pant.name for pant in pants])

        extra = {name: cat.get(name) for name in ("section_start", "section_end", "wave_speed",
                                                  "n_modes_contact", "n_modes_messenger")
                 if cat.has(name, "output") or cat.has(name, "calculatedParameter")}
        if "section_end" in extra:
            section_end, source = float(extra["section_end"]), "fmu"
        if {"section_start", "section_end", "wave_speed"} <= set(extra):
            from .scenario import check_against_catenary
            check_against_catenary(scenario, wave_speed_mps=float(extra["wave_speed"]),
                                   section_start_m=float(extra["section_start"]),
                                   section_end_m=float(extra["section_end"]))
        if planned is None:
            lead = max(range(len(pants)), key=lambda i: pants[i].x0)
            if not pants[lead].x0 < section_end:
                raise _input_error(file, f"[[pantograph]][{lead + 1}].x0_m", pants[lead].x0,
                                   f"not before the section end {section_end:.6g} m")
            planned = n_steps_for(scenario, section_end)
        else:
            source = "duration"
        rec.reserve(planned + 1)
        init_s = _time.perf_counter() - t_start

        t0 = _time.perf_counter()
        master.run(planned)
        wall = _time.perf_counter() - t0
        master.terminate()

        data = rec.as_dict()
        n_rows = rec.t.shape[0]
        nan = np.full(n_rows, np.nan)

        def cols(prefix):
            return np.column_stack([data.get(f"{prefix}_{pant.k}", nan) for pant in pants])

        a = scenario.analysis
        if has_uplift:
            uplift = data["uplift_max"].copy()[:, None]
            uplift_x = np.array([0.5 * (a.start_m + a.end_m)])
            uplift_source = ("catenary FMU output uplift_max over the registration arms in the "
                             "analysis window" if uplift_window else
                             "catenary FMU output uplift_max: the largest uplift over all "
                             "registration arms of the section, not only those in the window")
        else:
            uplift, uplift_x, uplift_source = np.zeros((n_rows, 0)), np.zeros(0), None

        simulated = master.time
        info = {
            "wall_s": wall, "init_s": init_s, "simulated_s": simulated,
            "real_time_factor": simulated / wall if wall > 0 else math.inf,
            "macro_step_s": h, "macro_steps": master.n, "master": ordering,
            "modes_contact_wire": _int_or_none(extra.get("n_modes_contact")),
            "modes_messenger": _int_or_none(extra.get("n_modes_messenger")),
            "section_end_m": section_end, "section_end_source": source,
            "pantographs": [{"name": pant.name, "kind": pant.kind,
                             "static_init": pant.static_init, "F_static_N": pant.F_start}
                            for pant in pants],
            "fmus": {s.name: s.path for s in slaves},
            "uplift_source": uplift_source,
        }
        n_slack = (data["n_slack"].astype(int) if has_slack else np.zeros(n_rows, dtype=int))
        return CosimResult(
            names=[pant.name for pant in pants],
            support_x=uplift_x if has_uplift else np.asarray(support_x if support_x is not None
                                                             else (), dtype=float),
            dropper_x=np.asarray(dropper_x if dropper_x is not None else (), dtype=float),
            t=rec.t.copy(), x=cols("x"), F=cols("F"), w=cols("w"), y_head=cols("y"),
            uplift=uplift, n_slack=n_slack, run=info)
    finally:
        for s in reversed(opened):
            s.close()


def _int_or_none(value):
    return None if value is None else int(value)
