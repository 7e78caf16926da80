"""The generic co-simulation step engine: fixed-step coupling algorithm, computed inputs,
observers.  It knows nothing of catenaries or pantographs (cosim/system/wiring.py describes those).

libcosim-like split: the *slaves* (:class:`cosim.engine.fmu_slave.FmuSlave`, or any object with the same small
interface, see :class:`SlaveLike`) know nothing of each other; the *algorithm* (:class:`Master`)
moves values between them once per macro step; *observers* (:class:`Observer`, e.g.
:class:`Recorder`) look at the values after every step.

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
    ``set_reals`` call.  In Gauss–Seidel a slave with a ``stepper`` (FmuSlave) is set, stepped
    and read by that one Python call, the same three FMI calls (``Master.STEPPERS = False``:
    the plain calls).

Orderings (coupling algorithms: cosim.engine.algorithms, a registry of classes)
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
    :class:`cosim.engine.fmu_slave.FmuError` ``"NAME at t=T s: MESSAGE"`` with the slave's name and the
    communication point; an FmuError raised by the slave itself (or an InputError of an
    observer) passes unchanged.  After an error the master refuses to step further.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Protocol

import numpy as np


from cosim.errors import InputError
from cosim.engine.algorithms import algorithm
from cosim.engine.computed import Expr
from cosim.engine.fmu_slave import FmuError

__all__ = ["SlaveLike", "Master"]


class SlaveLike(Protocol):
    """The interface the master uses (FmuSlave implements it; test mocks imitate it).

    ``check`` returns the variable's description, whose ``type`` is "Real", "Integer", ...;
    ``refs_share_buffers``: True if ``real_refs(names, buffer=view)`` makes refs whose value
    buffer is that view (fmi2GetReal then writes into it, fmi2SetReal reads from it). Optional:
    ``stepper(in_refs, out_refs)`` -> ``step(t, h)`` doing set_reals, do_step and get_reals
    from and into the refs' buffers (used where the Reals are read into the value vector)."""
    name: str
    refs_share_buffers: bool

    def check(self, variable: str, causality=None, type=None) -> Any: ...
    def real_refs(self, names: Sequence[str], buffer: np.ndarray | None = None) -> Any: ...
    def int_refs(self, names: Sequence[str]) -> Any: ...
    def set_reals(self, refs: Any, values: np.ndarray) -> None: ...
    def get_reals(self, refs: Any) -> np.ndarray: ...
    def get_integers(self, refs: Any) -> np.ndarray: ...
    def set(self, name: str, value: Any) -> None: ...
    def setup_experiment(self, start_time: float = 0.0, stop_time: float | None = None) -> None: ...
    def enter_initialization_mode(self) -> None: ...
    def exit_initialization_mode(self) -> None: ...
    def do_step(self, t: float, h: float) -> None: ...
    def terminate(self) -> None: ...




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
    ordering : a coupling algorithm's name (cosim.engine.algorithms.ORDERINGS: "jacobi",
        "gauss-seidel").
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
        self.algorithm = algorithm(ordering)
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
        read_vars, int_vars, inputs = self._wanted(reads)
        plans = self._layout(read_vars, int_vars)
        for s in self.slaves:
            self._plan_inputs(plans[s.name], inputs[s.name])
        self._plans = [plans[name] for name in self.order]
        self._plan_by_name = plans
        for obs in self.observers:
            obs.attach(self)

    def _wanted(self, reads: list):
        """({slave: Real variables read}, {slave: Integer variables read}, {slave: {input:
        source (slave, output) or Expr}}) of the connections, computed inputs, reads and
        observers, each checked against the slave's model description."""
        read_vars: dict[str, list[str]] = {s.name: [] for s in self.slaves}
        int_vars: dict[str, list[str]] = {s.name: [] for s in self.slaves}

        def want(slave: str, var: str, causality=None) -> None:
            s = self._slave(slave)
            vtype = s.check(var, causality).type
            if vtype not in ("Integer", "Real"):
                raise ValueError(f"{slave}.{var} is {vtype}: the master reads Real and Integer "
                                 "variables only")
            names = (int_vars if vtype == "Integer" else read_vars)[slave]
            if var not in names:
                names.append(var)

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
            for sig in obs.signals:
                for src in (sig.sources if isinstance(sig, Expr) else [sig]):
                    want(*src)
        return read_vars, int_vars, inputs

    def _layout(self, read_vars: dict, int_vars: dict) -> dict:
        """The value vector, one contiguous slice per slave (its Reals, then its Integers), and
        a plan per slave with the refs that read them after each step."""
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
            if names and s.refs_share_buffers:
                # fmi2GetReal writes straight into the value vector
                p.out_refs = s.real_refs(names, buffer=self._values[p.out_lo:p.out_hi])
                p.out_shared = True
            elif names:
                p.out_refs = s.real_refs(names)
        return plans

    def _plan_inputs(self, p: _Plan, inputs: dict) -> None:
        """The refs, buffer and gather indices of a slave's linked inputs."""
        s, names = p.slave, list(inputs)
        p.in_names = names
        if not names:
            return
        p.in_refs = s.real_refs(names)
        # refs that share buffers are filled in place (their ``values``)
        p.in_buf = p.in_refs.values if s.refs_share_buffers else np.zeros(len(names))
        gather = np.zeros(len(names), dtype=np.intp)
        for slot, var in enumerate(names):
            src = inputs[var]
            if isinstance(src, Expr):
                idx = np.array([self._yindex[x] for x in src.sources], dtype=np.intp)
                p.exprs.append((slot, src, idx))
            else:
                gather[slot] = self._yindex[src]
        p.gather = gather
        p.step_refs, p.step_buf, p.step_gather = p.in_refs, p.in_buf, gather
        run = gather[0] + np.arange(len(names))
        if not p.exprs and s.refs_share_buffers and np.array_equal(gather, run):
            # the inputs are one run of the value vector: in the step loop fmi2SetReal reads
            # them from it (initialisation keeps in_refs, whose buffer is private)
            view = self._values[run[0]:run[0] + len(names)]
            p.step_refs, p.step_buf, p.step_gather = s.real_refs(names, buffer=view), view, None

    def index_of(self, slave: str, var: str) -> int:
        """Index of slave.var in the array of values the master reads (ValueError if it does not
        read it)."""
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
        return float(self._values[self.index_of(slave, var)])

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
        if isinstance(exc, (FmuError, InputError)):   # already names what failed
            return exc
        name = slave.name if slave is not None else "master"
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

    #: False: the step loop sets, steps and reads each slave through set_reals, do_step and
    #: get_reals (the reference path the tests compare the steppers with)
    STEPPERS = True

    def _stepper(self, p: _Plan):
        """The slave's stepper (FmuSlave.stepper) for the step loop, or None (plain calls): it
        needs the Reals read straight into the value vector."""
        make = getattr(p.slave, "stepper", None)
        if not (self.STEPPERS and self.algorithm.steppers) or make is None or (
                p.out_refs is not None and not p.out_shared):
            return None
        return make(p.step_refs if p.in_refs is not None else None, p.out_refs)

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
        # None, read Integers or None, stepper or None); the reads are calls without arguments
        calls = [(p, p.slave.set_reals if p.in_refs is not None else None, p.step_refs,
                  p.step_gather, p.step_buf, p.exprs, p.slave.do_step,
                  _reader(values, p.slave.get_reals, p.out_refs,
                          None if p.out_shared else slice(p.out_lo, p.out_hi)),
                  _reader(values, p.slave.get_integers, p.int_refs,
                          slice(p.int_lo, p.int_hi)), self._stepper(p)) for p in self._plans]
        take = values.take
        macro_step = self.algorithm.macro_step
        n = self._n
        end = n + n_steps
        done = 0
        countdown = every
        t = n * h
        try:
            while n < end:
                t = n * h
                macro_step(calls, t, h, take, values)
                n += 1
                self._n = n
                self.algorithm.current = None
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
            p = self.algorithm.current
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
