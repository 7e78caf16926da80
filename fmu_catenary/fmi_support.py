"""FMI plumbing shared by the two pythonfmu slaves (not part of the physics core).

`modalcat build` ships this file in each FMU under the FMU's own package (``fmu_catenary.
fmi_support`` / ``fmu_pantograph.fmi_support``), so FMUs sharing one interpreter share no module
(docs/architecture.md §4). It works around two defects of the pythonfmu 0.7.0 binary:

- handle_py_exception() drops its references to the instance, the class and the log queue when a
  Python exception reaches it, without forgetting them, and fmi2FreeInstance drops them again
  (double free). ``SlaveSupport._raise_to_host`` adds those three references before raising.
- The binary's static std::shared_ptr<PyState> is destroyed by exit() and then assigned again by
  the library destructor onLibraryUnload() (use after free: "corrupted double-linked list" at
  exit). The library cannot be unloaded before exit (it has STB_GNU_UNIQUE symbols, so glibc
  marks it NODELETE). ``hook_exit`` registers the library's own finalizePythonInterpreter() with
  __cxa_atexit after the library is loaded, so it runs before that static destructor and resets
  the pointer while it is still valid.

Errors the FMI way (what pythonfmu 0.7.0 can signal without corrupting the instance): a bad
parameter at exit_initialization_mode is logged with status error and raised (the host sees
fmi2Fatal); a bad input or step is logged and do_step returns False (fmi2Discard), state unchanged.
"""
from __future__ import annotations

import ctypes
import math
import os
import sys
import traceback

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Integer, Real

EXIT_HOOKED: set = set()  # binaries whose exit hook is registered (per process)


def hook_exit(model_identifier: str) -> None:
    """Register finalizePythonInterpreter() of every loaded copy of this FMU's binary with
    __cxa_atexit, once per copy; pin the copy (RTLD_NODELETE) so the hook stays valid."""
    if not sys.platform.startswith("linux"):
        return
    suffix = f"/{model_identifier}.so"
    try:
        with open("/proc/self/maps") as fh:
            paths = {line.split(None, 5)[-1].strip() for line in fh if line.rstrip().endswith(suffix)}
        libc = ctypes.CDLL(None)
        for path in sorted(paths - EXIT_HOOKED):
            lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_NODELETE | os.RTLD_LAZY)
            hook = ctypes.cast(lib.finalizePythonInterpreter, ctypes.c_void_p)
            libc.__cxa_atexit(hook, None, None)
            EXIT_HOOKED.add(path)
    except (OSError, AttributeError):
        pass  # not the pythonfmu 0.7 binary layout: nothing to hook


def describe(exc: BaseException) -> str:
    """One line: exception type, message and the innermost source line."""
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" ({tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}"


class HostError(RuntimeError):
    """Raised to the pythonfmu binary after the message was logged."""


class SlaveSupport(Fmi2Slave):
    """Fmi2Slave with error reporting, step checks and a state save that keeps the core state.

    Subclasses set ``STATE_KEY`` (not an identifier, so never an attribute or variable name) and
    implement ``_advance(dt)``, ``_outputs()``, ``_ready()`` (initialisation succeeded),
    ``_core_state() -> dict`` and ``_restore_core(extra: dict)``; ``_time`` is the FMU time [s].
    """

    STATE_KEY = "~core"
    _initializing = False

    def enter_initialization_mode(self):
        self._initializing = True

    def _output_getter(self, name: str):
        """Getter of an output. In initialization mode it first calls ``_init_outputs()``, so a
        master that exchanges values before exitInitializationMode (libcosim does) sees the
        static start for the parameters and inputs set so far; errors wait for exit."""
        def get():
            if self._initializing:
                try:
                    self._init_outputs()
                except Exception:  # reported by exit_initialization_mode
                    pass
            return getattr(self, name)
        return get

    def _log_error(self, msg: str) -> None:
        # hosts (fmpy's logger proxy, C hosts) treat the message as a printf format
        self.log(msg.replace("%", "%%"), Fmi2Status.error)

    def _raise_to_host(self, msg: str):
        """Log msg, then raise to the binary, which answers fmi2Fatal (see module docstring)."""
        self._log_error(msg)
        for obj in (self, type(self), self.log_queue):
            ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
        raise HostError(msg.replace("%", "%%"))

    def do_step(self, current_time, step_size):
        """Check, then ``_advance(dt)`` the core and copy its ``_outputs()``; a failure is logged
        and answered with False (fmi2Discard), the state unchanged."""
        try:
            msg = self._check_step(current_time, step_size)
            if msg is None:
                t, dt = float(current_time), float(step_size)
                self._advance(dt)
                self._time = t + dt
                self._outputs()
                return True
        except Exception as exc:  # a core failure must not reach the binary as an exception
            msg = f"do_step at t = {current_time!r} s: {describe(exc)}"
        self._log_error(msg)
        return False

    def _check_step(self, t, dt) -> str | None:
        """None, or why do_step(t, dt) cannot be taken (subclasses add their input checks)."""
        return self._check_time(t, dt)

    def _check_time(self, t, dt) -> str | None:
        """None, or why a do_step(t, dt) cannot be taken."""
        now = self._time
        if 0.0 < dt < math.inf and abs(t - now) <= 1e-9 * max(1.0, abs(now)) and self._ready():
            return None                     # the usual case, in one test (NaN fails it too)
        if not self._ready():
            return "do_step called before exit_initialization_mode succeeded"
        if not (math.isfinite(dt) and dt > 0):
            return f"step size communicationStepSize = {dt!r}: must be finite and > 0 s"
        tol = 1e-9 * max(1.0, abs(self._time))
        if not (math.isfinite(t) and abs(t - self._time) <= tol):
            return (f"communication point currentCommunicationPoint = {t!r} s does not match "
                    f"the FMU time {self._time!r} s")
        return None

    def _get_fmu_state(self):
        try:
            state = super()._get_fmu_state()
            state[self.STATE_KEY] = self._core_state()
            return state
        except Exception as exc:
            self._raise_to_host(f"fmi2GetFMUstate: {describe(exc)}")

    def _set_fmu_state(self, state):
        try:
            state = dict(state)
            extra = state.pop(self.STATE_KEY, None)
            if not isinstance(extra, dict):
                raise ValueError(f"not a {type(self).__name__} state")
            super()._set_fmu_state(state)
            self._restore_core(extra)
        except Exception as exc:
            self._raise_to_host(f"fmi2SetFMUstate: {describe(exc)}")


def _guarded(name: str):
    """Fmi2Slave.<name> that logs and reports a bad call (e.g. a value reference of the wrong
    type) instead of letting the exception reach the binary unprepared."""
    base = getattr(Fmi2Slave, name)

    def method(self, *args):
        try:
            return base(self, *args)
        except Exception as exc:
            self._raise_to_host(f"{name}: {describe(exc)}")

    method.__name__ = method.__qualname__ = name
    return method


def _fast(name: str, vtype, is_get: bool):
    """Fmi2Slave.<name> with the getters/setters of the variables of type ``vtype`` looked up
    in a table built on first use (the base method does an isinstance test and an attribute
    lookup per value: a measurable share of a macro step). A value reference that is not in the
    table (wrong type, unknown) goes to the base method, which raises the TypeError the host
    sees; any failure is logged and reported as by ``_guarded``."""
    base = getattr(Fmi2Slave, name)
    table = f"_fast_{name}"
    conv = float if vtype is Real else int

    def method(self, *args):
        try:
            fns = self.__dict__.get(table)
            if fns is None:
                fns = {vr: (v.getter if is_get else v.setter) for vr, v in self.vars.items()
                       if isinstance(v, vtype)}
                self.__dict__[table] = fns
            try:
                if is_get:
                    return [conv(fns[vr]()) for vr in args[0]]
                for vr, value in zip(*args):
                    fns[vr](value)
                return None
            except KeyError:
                return base(self, *args)
        except Exception as exc:
            self._raise_to_host(f"{name}: {describe(exc)}")

    method.__name__ = method.__qualname__ = name
    return method


for _name in ("get_boolean", "get_string", "set_boolean", "set_string", "set_integer"):
    setattr(SlaveSupport, _name, _guarded(_name))
SlaveSupport.get_real = _fast("get_real", Real, True)
SlaveSupport.set_real = _fast("set_real", Real, False)
SlaveSupport.get_integer = _fast("get_integer", Integer, True)
