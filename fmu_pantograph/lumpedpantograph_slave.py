"""LumpedPantograph.fmu: FMI 2.0 co-simulation slave around the fmu_pantograph core (pythonfmu).

Thin adapter: registers the DESIGN.md §2 variables, copies inputs in, steps the core, copies
outputs out.  The core is built in exit_initialization_mode, after the master set the parameters.

Errors (what pythonfmu 0.7.0 can signal without corrupting the instance):
- bad parameter at exit_initialization_mode: the message (naming variable and value) is logged
  with status error, then an exception is raised; fmi2ExitInitializationMode returns fmi2Fatal.
- bad input, step size <= 0, communication point != the FMU's own time: logged with status error,
  do_step returns False, fmi2DoStep returns fmi2Discard; the state is unchanged.

Two defects of the pythonfmu 0.7.0 binary are worked around here (see docs/fmu_host.md):
- handle_py_exception() drops its references to the instance, the class and the log queue when a
  Python exception reaches it, without forgetting them, and fmi2FreeInstance drops them again
  (double free).  _raise_to_host() adds those three references before raising.
- The binary's static std::shared_ptr<PyState> is destroyed by exit() and then assigned again by
  the library destructor onLibraryUnload() (use after free: "corrupted double-linked list" at
  exit).  The library cannot be unloaded before exit (it has STB_GNU_UNIQUE symbols, so glibc
  marks it NODELETE).  _hook_exit() registers the library's own finalizePythonInterpreter() with
  __cxa_atexit after the library is loaded, so it runs before that static destructor and resets
  the pointer while it is still valid.
"""
from __future__ import annotations

import ctypes as _ctypes
import math
import os
import sys
import traceback

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

from fmu_pantograph import LumpedPantograph as _Core
from fmu_pantograph import PantographParams, load_pantograph

_EXIT_HOOKED: set = set()  # binaries of this FMU whose exit hook is registered (per process)


def _hook_exit(model_identifier: str) -> None:
    """Register finalizePythonInterpreter() of every loaded copy of this FMU's binary with
    __cxa_atexit, once per copy; pin the copy (RTLD_NODELETE) so the hook stays valid."""
    if not sys.platform.startswith("linux"):
        return
    suffix = f"/{model_identifier}.so"
    try:
        with open("/proc/self/maps") as fh:
            paths = {line.split(None, 5)[-1].strip() for line in fh if line.rstrip().endswith(suffix)}
        libc = _ctypes.CDLL(None)
        for path in sorted(paths - _EXIT_HOOKED):
            lib = _ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_NODELETE | os.RTLD_LAZY)
            hook = _ctypes.cast(lib.finalizePythonInterpreter, _ctypes.c_void_p)
            libc.__cxa_atexit(hook, None, None)
            _EXIT_HOOKED.add(path)
    except (OSError, AttributeError):
        pass  # not the pythonfmu 0.7 binary layout: nothing to hook


_STATE_KEY = "~lumpedpantograph core"  # not an identifier: never an attribute or variable name
_CORE_PARAMS = ("m1", "k1", "c1", "m2", "k2", "c2", "m3", "k3", "c3", "F_static", "c_aero",
                "speed_kmh")
_UNITS = {"m1": "kg", "k1": "N/m", "c1": "N s/m", "m2": "kg", "k2": "N/m", "c2": "N s/m",
          "m3": "kg", "k3": "N/m", "c3": "N s/m"}
_DOC = {
    "m1": "head mass (stage 1)", "k1": "head suspension stiffness, stage 1 to 2",
    "c1": "head suspension damping, stage 1 to 2", "m2": "stage 2 (frame) mass",
    "k2": "stage 2 stiffness (to ground if m3 = 0, else to stage 3)", "c2": "stage 2 damping",
    "m3": "stage 3 mass (0 = two stages)", "k3": "stage 3 stiffness to ground",
    "c3": "stage 3 damping to ground",
}


def _describe(exc: BaseException) -> str:
    """One line: exception type, message and the innermost source line."""
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" ({tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}"


class _HostError(RuntimeError):
    """Raised to the pythonfmu binary after the message was logged."""


class LumpedPantograph(Fmi2Slave):
    """Lumped-mass pantograph (2 or 3 stages, Newmark), optionally with the penalty contact inside."""

    author = "modalcat"
    description = ("Lumped-mass pantograph (stage 1 = head), Newmark average acceleration; "
                   "heights relative to the nominal contact-wire height, upward positive")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        ref = load_pantograph(None)
        for name in _CORE_PARAMS:
            setattr(self, name, float(getattr(ref, name)))
        self.x0 = 0.0
        self.contact_stiffness = 50e3
        self.internal_contact = False
        self.w_wire = 0.0
        self.F_contact_in = 0.0
        self.x = 0.0
        self.y_head = 0.0
        self.v_head = 0.0
        self.F_contact = 0.0
        self._core = None
        self._t_start = 0.0
        self._time = 0.0

        def par(name, doc, unit):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.fixed,
                                        description=f"{doc} [{unit}]"))

        for name in _CORE_PARAMS[:9]:
            par(name, _DOC[name], _UNITS[name])
        par("F_static", "static uplift force on the lowest stage", "N")
        par("c_aero", "aerodynamic uplift coefficient, F = c_aero v^2 on the lowest stage",
            "N s2/m2")
        par("speed_kmh", "train speed, x = x0 + v t", "km/h")
        par("x0", "position along the section at the start time", "m")
        par("contact_stiffness", "penalty contact stiffness k_c (also used for the static start)",
            "N/m")
        self.register_variable(Boolean(
            "internal_contact", causality=Fmi2Causality.parameter,
            variability=Fmi2Variability.fixed,
            description="true: F_contact = k_c max(0, y_head - w_wire) solved in the step; "
                        "false: F_contact = F_contact_in [-]"))
        self.register_variable(Real(
            "w_wire", causality=Fmi2Causality.input,
            description="contact-wire height under the head, upward positive [m]"))
        self.register_variable(Real(
            "F_contact_in", causality=Fmi2Causality.input,
            description="contact force on the head at the end of the step (>= 0 pushes the head "
                        "down), used when internal_contact = false [N]"))
        for name, doc in (("x", "position along the section, x0 + v t [m]"),
                          ("y_head", "head height, upward positive [m]"),
                          ("v_head", "head vertical velocity, upward positive [m/s]"),
                          ("F_contact", "contact force between head and wire at the end of the "
                                        "step (>= 0: pressing) [N]")):
            self.register_variable(Real(name, causality=Fmi2Causality.output,
                                        initial=Fmi2Initial.exact, description=doc))
        _hook_exit(self.modelName)

    # --- FMI plumbing ---------------------------------------------------------------------
    def _log_error(self, msg: str) -> None:
        # hosts (fmpy's logger proxy, C hosts) treat the message as a printf format
        self.log(msg.replace("%", "%%"), Fmi2Status.error)

    def _raise_to_host(self, msg: str):
        """Log msg, then raise to the binary, which answers fmi2Fatal (see module docstring)."""
        self._log_error(msg)
        for obj in (self, type(self), self.log_queue):
            _ctypes.pythonapi.Py_IncRef(_ctypes.py_object(obj))
        raise _HostError(msg.replace("%", "%%"))

    def setup_experiment(self, start_time=0.0, stop_time=None, tolerance=None):
        try:
            self._t_start = self._time = float(start_time)
        except Exception as exc:  # never let an exception reach the binary unprepared
            self._raise_to_host(f"setup_experiment: start_time = {start_time!r}: {exc}")

    def exit_initialization_mode(self):
        try:
            msg = self._build()
        except Exception as exc:
            msg = f"exit_initialization_mode: {_describe(exc)}"
        if msg is not None:
            self._raise_to_host(msg)

    def _build(self) -> str | None:
        """Build the core from the parameters and set it static against w_wire; None or a message."""
        values = {}
        for name in _CORE_PARAMS:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                return f"parameter {name} = {v!r}: must be a finite number"
            values[name] = float(v)
        try:
            params = PantographParams(**values).validate()
        except ValueError as exc:
            return f"parameter {exc}"
        kc = self.contact_stiffness
        if not (isinstance(kc, (int, float)) and math.isfinite(kc) and kc > 0):
            return f"parameter contact_stiffness = {kc!r}: must be finite and > 0 N/m"
        if not (isinstance(self.x0, (int, float)) and math.isfinite(self.x0)):
            return f"parameter x0 = {self.x0!r}: must be finite"
        if not math.isfinite(self.w_wire):
            return f"input w_wire = {self.w_wire!r}: must be finite"
        core = _Core(params)
        core.set_static(w_wire=float(self.w_wire), k_contact=float(kc))
        self._core = core
        self._outputs()
        return None

    def _outputs(self) -> None:
        core = self._core
        self.y_head = core.y_head
        self.v_head = core.v_head
        self.F_contact = float(core.F_contact)
        self.x = float(self.x0) + float(self.speed_kmh) / 3.6 * (self._time - self._t_start)

    def do_step(self, current_time, step_size):
        try:
            msg = self._check_step(current_time, step_size)
            if msg is None:
                t, dt = float(current_time), float(step_size)
                if self.internal_contact:
                    self._core.step_internal(dt, float(self.w_wire), float(self.contact_stiffness))
                else:
                    self._core.step(dt, float(self.F_contact_in))
                self._time = t + dt
                self._outputs()
                return True
        except Exception as exc:  # a core failure must not reach the binary as an exception
            msg = f"do_step at t = {current_time!r} s: {_describe(exc)}"
        self._log_error(msg)
        return False

    def _check_step(self, t, dt) -> str | None:
        if self._core is None:
            return "do_step called before exit_initialization_mode succeeded"
        if not (math.isfinite(dt) and dt > 0):
            return f"step size communicationStepSize = {dt!r}: must be finite and > 0 s"
        tol = 1e-9 * max(1.0, abs(self._time))
        if not (math.isfinite(t) and abs(t - self._time) <= tol):
            return (f"communication point currentCommunicationPoint = {t!r} s does not match "
                    f"the FMU time {self._time!r} s")
        for name in ("w_wire", "F_contact_in"):
            v = getattr(self, name)
            if not math.isfinite(v):
                return f"input {name} = {v!r}: must be finite"
        return None

    # --- FMU state ------------------------------------------------------------------------
    def _get_fmu_state(self):
        try:
            state = super()._get_fmu_state()
            state[_STATE_KEY] = {
                "core": None if self._core is None else self._core.get_state(),
                "time": self._time, "t_start": self._t_start}
            return state
        except Exception as exc:
            self._raise_to_host(f"fmi2GetFMUstate: {_describe(exc)}")

    def _set_fmu_state(self, state):
        try:
            state = dict(state)
            extra = state.pop(_STATE_KEY, None)
            if not isinstance(extra, dict):
                raise ValueError("not a LumpedPantograph state")
            super()._set_fmu_state(state)
            self._time, self._t_start = float(extra["time"]), float(extra["t_start"])
            if extra["core"] is None:
                self._core = None
            else:
                values = {name: float(getattr(self, name)) for name in _CORE_PARAMS}
                if self._core is None or self._core.params != PantographParams(**values):
                    self._core = _Core(PantographParams(**values).validate())
                self._core.set_state(extra["core"])
        except Exception as exc:
            self._raise_to_host(f"fmi2SetFMUstate: {_describe(exc)}")


def _guarded(name: str):
    """Fmi2Slave.<name> that logs and reports a bad call (e.g. a value reference of the wrong
    type) instead of letting the exception reach the binary unprepared."""
    base = getattr(Fmi2Slave, name)

    def method(self, *args):
        try:
            return base(self, *args)
        except Exception as exc:
            self._raise_to_host(f"{name}: {_describe(exc)}")

    method.__name__ = method.__qualname__ = name
    return method


for _name in ("get_real", "get_integer", "get_boolean", "get_string",
              "set_real", "set_integer", "set_boolean", "set_string"):
    setattr(LumpedPantograph, _name, _guarded(_name))
