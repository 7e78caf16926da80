"""FMI plumbing shared by the two pythonfmu slaves (not part of the physics core).

`modalcat build` ships this file in each FMU under the FMU's own package (``fmu_catenary.
fmi_support`` / ``fmu_pantograph.fmi_support``), so FMUs sharing one interpreter share no module
(docs/architecture.md §4). It works around defects of the
pythonfmu 0.7.0 binary (pythonfmu-export, PySlaveInstance.cpp and fmi2.cpp):

- Every Python exception that reaches the binary is answered with fmi2Fatal, and before that
  ``handle_py_exception`` drops its references to the instance, the class and the log queue
  without forgetting them, so the next call (or fmi2FreeInstance) uses freed memory.
  ``SlaveSupport._raise_to_host`` adds those three references before raising: the instance stays
  usable and the message is logged (status error) every time.
- fmi2DeSerializeFMUstate and the state serialisation call class methods: the class has to know
  its instance to report an error, so every instance gets its own subclass (:func:`entry`).
- fmi2SetString with a value that is not UTF-8 passes a list holding a NULL item, with the
  decoding error still pending, so that attribute look-ups fail: ``set_string`` is an instance
  attribute (found even then) that checks the list for NULL items before touching it.
- findClass() executes the slave module's text again for every instance and releases a reference
  to the module's dictionary that it never took. The entry module pythonfmu loads is therefore a
  three-line file (:func:`entry`) that creates no classes and takes that reference back; the
  instance holds no reference cycle (getters hold a weak reference), so fmi2FreeInstance frees it
  at once, without waiting for the garbage collector.
- The binary's static std::shared_ptr<PyState> is destroyed by exit() and then assigned again by
  the library destructor onLibraryUnload() (use after free: "corrupted double-linked list" at
  exit). The library cannot be unloaded before exit (it has STB_GNU_UNIQUE symbols, so glibc
  marks it NODELETE). ``hook_exit`` registers the library's own finalizePythonInterpreter() with
  __cxa_atexit after the library is loaded, so it runs before that static destructor and resets
  the pointer while it is still valid.
- fmi2Instantiate decodes only ``%20`` of the resource URI, so an FMU unpacked under a path with
  other percent-encoded characters (non-ASCII, ``%``, ``#``) cannot find its own files and the
  binary crashes before any Python code of the FMU runs: nothing here can help; unpack such FMUs
  under a plain path (``cosim.engine.fmu_slave`` does).

The FMI 2.0 state machine is enforced here: fmi2SetupExperiment and
fmi2EnterInitializationMode only once, before initialisation; after
fmi2ExitInitializationMode only inputs may be set. A step size outside [STEP_MIN_S, STEP_MAX_S]
and a step past the stopTime given to fmi2SetupExperiment are refused.

Errors the FMI way (what pythonfmu 0.7.0 can signal without corrupting the instance): a bad
parameter at exit_initialization_mode, a call out of order or a value the FMU cannot take is
logged with status error and raised (pythonfmu answers fmi2Fatal; the FMUs' native loader,
cosim/fmus/loader.c, turns that into fmi2Error; the instance stays usable); a bad input or step
is logged and do_step returns False (fmi2Discard), the state unchanged. Every refusal adds one
to the output ``n_errors`` (the last row of each contract table).
"""
from __future__ import annotations

import ctypes
import json
import math
import operator
import os
import re
import sys
import traceback
import weakref
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, String

EXIT_HOOKED: set = set()  # binaries whose exit hook is registered (per process)

STEP_MIN_S, STEP_MAX_S = 1e-7, 1.0   # communication step sizes accepted by both FMUs [s]
F_MAX_N = 1e4   # largest |contact force| accepted as an input [N]: 50x a pantograph's static force

#: units of the FMUs' Real variables (the "[unit]" that ends each description, also the FMI unit
#: name): SI base-unit exponents and factor (value in SI units = factor * value)
UNITS = {"m": ({"m": 1}, 1.0), "m/s": ({"m": 1, "s": -1}, 1.0),
         "N": ({"kg": 1, "m": 1, "s": -2}, 1.0), "N/m": ({"kg": 1, "s": -2}, 1.0),
         "N s/m": ({"kg": 1, "s": -1}, 1.0), "kg": ({"kg": 1}, 1.0), "Hz": ({"s": -1}, 1.0),
         "s": ({"s": 1}, 1.0), "km/h": ({"m": 1, "s": -1}, 1 / 3.6),
         "N s2/m2": ({"kg": 1, "m": -1}, 1.0), "-": ({}, 1.0)}
_UNIT_RE = re.compile(r"\[([^\[\]]*)\]\s*$")
_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}   # FMI 2.0 names

INSTANTIATED, INITIALIZATION, INITIALIZED, TERMINATED = (
    "instantiated", "initialization mode", "initialized", "terminated")


def hook_exit(model_identifier: str) -> None:
    """Register finalizePythonInterpreter() of every loaded copy of this FMU's binary with
    __cxa_atexit, once per copy; pin the copy (RTLD_NODELETE) so the hook stays valid."""
    if not sys.platform.startswith("linux"):
        return
    # pythonfmu's binary: <id>.so, or <id>_pythonfmu.so behind the native loader (which has
    # no finalizePythonInterpreter)
    suffixes = (f"/{model_identifier}.so", f"/{model_identifier}_pythonfmu.so")
    try:
        with open("/proc/self/maps") as fh:
            maps = fh.read()          # a line: address perms offset dev inode path
        paths = set()
        for suffix in suffixes:       # only the lines holding a suffix are split (str.find)
            at = maps.find(suffix + "\n")
            while at >= 0:
                line = maps[maps.rfind("\n", 0, at) + 1:at + len(suffix)]
                paths.add(line.split(None, 5)[-1].strip())
                at = maps.find(suffix + "\n", at + 1)
        libc = ctypes.CDLL(None)
    except OSError:
        return
    for path in sorted(paths - EXIT_HOOKED):
        try:
            lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_NODELETE | os.RTLD_LAZY)
            hook = ctypes.cast(lib.finalizePythonInterpreter, ctypes.c_void_p)
        except (OSError, AttributeError):
            continue  # the loader, or not the pythonfmu 0.7 binary layout: nothing to hook
        libc.__cxa_atexit(hook, None, None)
        EXIT_HOOKED.add(path)


def entry(slave_class: type, namespace: dict) -> None:
    """Body of the module that pythonfmu loads (``modalcat build`` writes it): publish a fresh
    subclass of slave_class, under its name, for the instance about to be created; take back the
    reference to namespace (the module's dictionary) that findClass() releases; drop the
    duplicates of the resource folder that the binary adds to sys.path for every instance."""
    ctypes.pythonapi.Py_IncRef(ctypes.py_object(namespace))
    namespace[slave_class.__name__] = type(slave_class)(
        slave_class.__name__, (slave_class,), {"__module__": namespace["__name__"]})
    sys.path[:] = list(dict.fromkeys(sys.path))


def describe(exc: BaseException) -> str:
    """One line: exception type, message and the innermost source line."""
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" ({tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}"


def check_value(kind: str, name: str, value, low: float, high: float, unit: str) -> str | None:
    """None, or why the number ``kind name = value`` is not finite or not in [low, high]."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return f"{kind} {name} = {value!r}: must be a finite number"
    if not low <= value <= high:
        return f"{kind} {name} = {value!r} {unit}: outside the accepted range [{low:g}, {high:g}] {unit}"
    return None


def unit_of(description: str) -> str:
    """The unit key of UNITS that ends a variable description ("... [m]")."""
    m = _UNIT_RE.search(description or "")
    if not m or m.group(1).strip() not in UNITS:
        raise ValueError(f"description {description!r} does not end with a known [unit]")
    return m.group(1).strip()


def _null_items(values) -> list[int]:
    """Indices of the NULL items of a list filled by C code (reading one from Python crashes)."""
    if type(values) is not list or not values:
        return []
    ptr = ctypes.sizeof(ctypes.c_void_p)
    items = ctypes.c_void_p.from_address(id(values) + 3 * ptr).value   # PyListObject.ob_item
    return [i for i in range(len(values))
            if not ctypes.c_void_p.from_address(items + i * ptr).value]


class HostError(RuntimeError):
    """Raised to the pythonfmu binary after the message was logged."""


class _SetString:
    """``set_string`` as an instance attribute: see the module docstring (fmi2SetString)."""

    __slots__ = ("slave",)

    def __init__(self, slave):
        self.slave = weakref.ref(slave)

    def __call__(self, vrs, values):
        slave = self.slave()
        try:
            bad = _null_items(values)
            msg = (f"set_string: value {bad[0] + 1} of {len(values)} (valueReference "
                   f"{vrs[bad[0]]}) is not valid UTF-8") if bad else None
        except Exception as exc:   # a decoding error still pending in the binary
            msg = f"set_string: {describe(exc)}"
        if msg is not None:
            slave._raise_to_host(msg)
        return SlaveSupport.set_string(slave, vrs, values)


class SlaveSupport(Fmi2Slave):
    """Fmi2Slave with the FMI 2.0 state machine, error reporting, step and input checks, units,
    and a state save that keeps the core state.

    Subclasses set ``STATE_KEY`` (not an identifier, so never an attribute or variable name) and
    implement ``_initialize() -> str | None`` (start at exit_initialization_mode: None or why
    not), ``_advance(dt)``, ``_outputs()``, ``_ready()`` (initialisation succeeded),
    ``_check_inputs() -> str | None`` (the inputs a step takes: None or why not),
    ``_core_state() -> dict`` and ``_restore_core(extra: dict)``; ``_time`` is the FMU time and
    ``_t_start`` the start time [s]. Every Real variable's description ends with its unit.
    """

    STATE_KEY = "~core"
    _instance = None     # weak reference to the newest instance of the class (class methods)
    #: False: the plain reference paths the tests compare the fast ones with: every
    #: fmi2GetReal / fmi2SetReal through the per-variable getters and setters (see _accessor),
    #: and the subclasses' general code where they keep a special case
    FAST_PATHS = True

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        type(self)._instance = weakref.ref(self)
        self.set_string = _SetString(self)
        self._mode = INSTANTIATED
        self._tables: dict = {}
        # fast Real access once initialised (_accessor): tuple of value references -> what
        # reads (writes) their attributes; only names are kept, never values
        self._fast_get: dict = {}
        self._fast_set: dict = {}
        self._set_early: set = set()   # value references set before exitInitializationMode
        self._time = self._t_start = 0.0
        self.n_errors = 0              # calls refused since fmi2Instantiate (output n_errors)
        self._t_stop = math.inf    # stopTime of fmi2SetupExperiment, with the time tolerance

    def register_variable(self, var, nested: bool = True):
        """Fmi2Slave.register_variable with getter and setter holding a weak reference to the
        instance (no reference cycle: the instance is freed by fmi2FreeInstance)."""
        ref, name = weakref.ref(self), var.local_name
        if var.getter is None:
            var.getter = _plain(lambda: getattr(ref(), name), name)
        if (var.setter is None and hasattr(self, name)
                and var.variability != Fmi2Variability.constant):
            var.setter = _plain(lambda value: setattr(ref(), name, value), name)
        super().register_variable(var, nested=False)

    def register_table(self, rows, getters: dict) -> None:
        """Register the variables of a contract table in its order, so that a variable's value
        reference is its row index. rows: (name, causality, variability, type, unit, start,
        description) with FMI 2.0 names (the contract modules' ``variables()``); the attribute
        ``name`` starts at ``start`` (None: the slave has set it), the description ends with
        "[unit]", outputs are initial = exact; getters: name -> getter, where not the attribute.
        Variability "continuous", FMI's default, is left out of the model description."""
        for name, causality, variability, vtype, unit, start, description in rows:
            if start is not None:
                setattr(self, name, start)
            self.register_variable(_TYPES[vtype](
                name, causality=Fmi2Causality[causality], getter=getters.get(name),
                variability=None if variability == "continuous" else Fmi2Variability[variability],
                initial=Fmi2Initial.exact if causality == "output" else None,
                description=f"{description} [{unit}]"))

    def to_xml(self, model_options: dict = dict()) -> Element:   # noqa: B006 (base signature)
        """The model description, with a unit on every Real variable, UnitDefinitions, and the
        calculated parameters as InitialUnknowns."""
        root = super().to_xml(model_options)
        used = {}
        for var, node in zip(self.vars.values(), root.find("ModelVariables")):
            if isinstance(var, Real):
                name = unit_of(var.description)
                node.find("Real").set("unit", name)
                used[name] = UNITS[name]
        defs = Element("UnitDefinitions")
        for name, (exponents, factor) in sorted(used.items()):
            base = {k: str(v) for k, v in exponents.items()}
            if factor != 1.0:
                base["factor"] = repr(factor)
            SubElement(SubElement(defs, "Unit", name=name), "BaseUnit", base)
        root.insert(list(root).index(root.find("CoSimulation")) + 1, defs)
        calculated = [i for i, var in enumerate(self.vars.values(), start=1)
                      if var.causality == Fmi2Causality.calculatedParameter]
        if calculated:
            unknowns = SubElement(root.find("ModelStructure"), "InitialUnknowns")
            for index in calculated:
                SubElement(unknowns, "Unknown", index=str(index))
        return root

    # --- FMI 2.0 state machine ---------------------------------------------------------------
    def _require(self, mode: str, call: str) -> None:
        if self._mode != mode:
            self._raise_to_host(
                f"{call} called with the instance {self._mode}: FMI 2.0 allows it only "
                f"{'after fmi2Instantiate' if mode == INSTANTIATED else 'in initialization mode'}"
                f" (to start again, use fmi2Reset or a new instance)")

    def _was_set(self, name: str) -> bool:
        """True if the host set variable ``name`` before fmi2ExitInitializationMode."""
        return any(v.name == name for vr, v in self.vars.items() if vr in self._set_early)

    def _set_mode(self, mode: str) -> None:
        self._mode = mode
        self._tables.clear()   # setters after initialisation: inputs only
        self._fast_get.clear()
        self._fast_set.clear()

    def setup_experiment(self, start_time=0.0, stop_time=None, tolerance=None):
        self._require(INSTANTIATED, "fmi2SetupExperiment")
        msg = check_value("argument", "startTime", start_time, -1e12, 1e12, "s")
        if msg is None and stop_time is not None:
            msg = check_value("argument", "stopTime", stop_time, float(start_time), 1e12, "s")
        if msg is not None:
            self._raise_to_host(f"fmi2SetupExperiment: {msg}")
        self._t_start = self._time = float(start_time)
        if stop_time is not None:
            self._t_stop = float(stop_time) + 1e-9 * max(1.0, abs(float(stop_time)))

    def enter_initialization_mode(self):
        self._require(INSTANTIATED, "fmi2EnterInitializationMode")
        self._set_mode(INITIALIZATION)

    def exit_initialization_mode(self):
        self._require(INITIALIZATION, "fmi2ExitInitializationMode")
        try:
            msg = self._initialize()
        except Exception as exc:
            msg = f"exit_initialization_mode: {describe(exc)}"
        if msg is not None:
            self._raise_to_host(msg)
        self._set_mode(INITIALIZED)

    def terminate(self):
        self._set_mode(TERMINATED)

    def _output_getter(self, name: str):
        """Getter of an output. In initialization mode it first calls ``_init_outputs()``, so a
        master that exchanges values before exitInitializationMode (libcosim does) sees the
        static start for the parameters and inputs set so far; errors wait for exit."""
        ref = weakref.ref(self)

        def get():
            slave = ref()
            if slave._mode == INITIALIZATION:
                try:
                    slave._init_outputs()
                except Exception:  # reported by exit_initialization_mode
                    pass
            return getattr(slave, name)
        return _plain(get, name)

    # --- errors -------------------------------------------------------------------------------
    def _log_error(self, msg: str) -> None:
        """Log a refusal (status error) and count it in n_errors."""
        self.n_errors += 1
        # hosts (fmpy's logger proxy, C hosts) treat the message as a printf format
        self.log(msg.replace("%", "%%"), Fmi2Status.error)

    def _raise_to_host(self, msg: str):
        """Log msg, then raise to the binary, which answers fmi2Fatal (see module docstring)."""
        self._log_error(msg)
        for obj in (self, type(self), self.log_queue):
            ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
        raise HostError(msg.replace("%", "%%"))

    @classmethod
    def _class_error(cls, msg: str):
        """_raise_to_host for the class methods the binary calls (state serialisation)."""
        slave = cls._instance() if cls._instance is not None else None
        if slave is None:
            raise HostError(msg)
        slave._raise_to_host(msg)

    # --- stepping -----------------------------------------------------------------------------
    def do_step(self, current_time, step_size):
        """Check, then ``_advance(dt)`` the core and copy its ``_outputs()``; a failure is logged
        and answered with False (fmi2Discard), the state unchanged. A subclass's ``_step_fast``
        may take the usual step at once."""
        try:
            if self._step_fast(current_time, step_size):
                return True
            msg = self._check_time(current_time, step_size) or self._check_inputs()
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

    def _check_inputs(self) -> str | None:
        """None, or why the current inputs cannot be taken by a step (subclasses check theirs)."""
        return None

    def _step_fast(self, t, dt) -> bool:
        """The usual step taken at once (True), or False: do_step's checked path takes it. A
        subclass's version checks what that path checks (``_usual_time`` and its inputs) and
        gives the same results; raising is do_step's failure, as in ``_advance``."""
        return False

    def _usual_time(self, t, dt) -> bool:
        """The usual case of a do_step(t, dt) in one test (NaN fails it too): a step size within
        the limits from the FMU's time, before the stopTime, once initialised."""
        now = self._time
        return (STEP_MIN_S <= dt <= STEP_MAX_S and abs(t - now) <= 1e-9 * max(1.0, abs(now))
                and t + dt <= self._t_stop and self._mode == INITIALIZED and self._ready())

    def _check_time(self, t, dt) -> str | None:
        """None, or why a do_step(t, dt) cannot be taken."""
        if self._usual_time(t, dt):
            return None
        if self._mode != INITIALIZED or not self._ready():
            return f"do_step called with the instance {self._mode}: only after " \
                   f"fmi2ExitInitializationMode succeeded and before fmi2Terminate"
        msg = check_value("step size", "communicationStepSize", dt, STEP_MIN_S, STEP_MAX_S, "s")
        if msg is not None:
            return msg
        tol = 1e-9 * max(1.0, abs(self._time))
        if not (math.isfinite(t) and abs(t - self._time) <= tol):
            return (f"communication point currentCommunicationPoint = {t!r} s does not match "
                    f"the FMU time {self._time!r} s")
        if not t + dt <= self._t_stop:
            return (f"a step from t = {t!r} s by {dt!r} s ends past the stopTime given to "
                    "fmi2SetupExperiment")
        return None

    # --- FMU state ----------------------------------------------------------------------------
    def _get_fmu_state(self):
        try:
            state = super()._get_fmu_state()
            state[self.STATE_KEY] = {"mode": self._mode, "core": self._core_state()}
            return state
        except Exception as exc:
            self._raise_to_host(f"fmi2GetFMUstate: {describe(exc)}")

    def _set_fmu_state(self, state):
        try:
            state = dict(state)
            extra = state.pop(self.STATE_KEY, None)
            if not (isinstance(extra, dict) and isinstance(extra.get("core"), dict)
                    and extra.get("mode") in (INSTANTIATED, INITIALIZATION, INITIALIZED,
                                              TERMINATED)):
                raise ValueError(f"not a {type(self).__name__} state")
            n_errors = self.n_errors   # a count of this instance's refusals: not rolled back
            super()._set_fmu_state(state)
            self.n_errors = n_errors
            self._restore_core(extra["core"])
            self._set_mode(extra["mode"])
        except Exception as exc:
            self._raise_to_host(f"fmi2SetFMUstate: {describe(exc)}")

    @classmethod
    def _fmu_state_to_bytes(cls, state) -> bytes:
        try:
            return json.dumps(state).encode("utf-8")
        except Exception as exc:
            cls._class_error(f"fmi2SerializeFMUstate: {describe(exc)}")

    @classmethod
    def _fmu_state_from_bytes(cls, data: bytes):
        try:
            state = json.loads(bytes(data).decode("utf-8"))
            if not (isinstance(state, dict) and isinstance(state.get(cls.STATE_KEY), dict)):
                raise ValueError(f"not a {cls.__name__} state")
            return state
        except Exception as exc:
            cls._class_error(f"fmi2DeSerializeFMUstate: {len(data)} bytes that are not a "
                             f"serialized {cls.__name__} state: {describe(exc)}")

    # --- value access -------------------------------------------------------------------------
    def _table(self, vtype, is_get: bool) -> dict:
        """valueReference -> getter (or setter) of the variables of type vtype that may be read
        (written) now: after initialisation only inputs may be written (FMI 2.0)."""
        locked = self._mode in (INITIALIZED, TERMINATED)
        return {vr: v.getter if is_get else v.setter for vr, v in self.vars.items()
                if isinstance(v, vtype) and (is_get or (v.setter is not None and (
                    not locked or v.causality == Fmi2Causality.input)))}

    def _learn(self, is_get: bool, vrs) -> None:
        """Remember how to access the Real variables vrs directly as attributes, if their getters
        (setters) are plain (:func:`_plain`) and the instance is initialised: the next access to
        the same value references then skips the per-variable getter calls."""
        if not (self.FAST_PATHS and vrs and self._mode in (INITIALIZED, TERMINATED)):
            return
        names = []
        for vr in vrs:
            fn = self._tables[(Real, is_get)].get(vr)
            name = getattr(fn, "attribute", None)
            if name is None or hasattr(type(self), name):    # not a plain instance attribute
                return
            names.append(name)
        if is_get:
            self._fast_get[tuple(vrs)] = (operator.attrgetter(*names), len(names) == 1)
        else:
            self._fast_set[tuple(vrs)] = tuple(names)

    def _refused(self, vtype, is_get: bool, vrs) -> str:
        """Why one of the value references vrs cannot be read (written) now."""
        for vr in vrs:
            var = self.vars.get(vr)
            if var is None:
                return f"valueReference {vr} does not exist"
            if not isinstance(var, vtype):
                return f"valueReference {vr} ({var.name}) is not of type {vtype.__name__}"
            if not is_get and var.setter is None:
                return f"{var.name} cannot be set"
            if not is_get and var.causality != Fmi2Causality.input:
                return (f"{var.name} is a {var.variability.name} {var.causality.name}: FMI 2.0 "
                        f"allows setting it only before fmi2ExitInitializationMode, and the "
                        f"instance is {self._mode}")
        return f"valueReferences {list(vrs)!r}"


def _plain(fn, attribute: str):
    """Mark the getter (setter) fn as one that only reads (writes) the instance attribute
    ``attribute`` once the instance is initialised, so _accessor may access it directly."""
    fn.attribute = attribute
    return fn


def _accessor(name: str, vtype, is_get: bool):
    """Fmi2Slave.<name> through a table of getters (setters) built on first use per mode (the
    base method does an isinstance test and an attribute lookup per value: a measurable share of
    a macro step). A value reference that may not be used now is refused with a message; any
    failure is logged and reported to the host (``_raise_to_host``), no value being set.

    Real variables, once initialised: the value references of a successful call are remembered
    (``_learn``) with the attribute names behind their plain getters (setters); the next call
    with the same references reads (writes) those attributes at once, one attrgetter for a
    read. The same values as through the getters, in any call order: only the names are
    cached, and the cache is emptied at every change of mode (fmi2SetFMUstate included)."""
    conv = {Real: float, Integer: int, Boolean: bool, String: str}[vtype]
    key = (vtype, is_get)

    def method(self, *args):
        try:
            fns = self._tables.get(key)
            if fns is None:
                fns = self._tables[key] = self._table(vtype, is_get)
            try:
                if is_get:
                    values = [conv(fns[vr]()) for vr in args[0]]
                else:
                    setters = [fns[vr] for vr in args[0]]
            except KeyError:
                raise ValueError(self._refused(vtype, is_get, args[0])) from None
            if not is_get:
                for setter, value in zip(setters, args[1]):
                    setter(value)
                if self._mode in (INSTANTIATED, INITIALIZATION):
                    self._set_early.update(args[0])
            if vtype is Real:
                self._learn(is_get, args[0])
            return values if is_get else None
        except Exception as exc:
            self._raise_to_host(f"{name}: {describe(exc)}")

    if vtype is Real and is_get:
        def fast(self, vrs):
            hit = self._fast_get.get(tuple(vrs))
            if hit is not None:
                getter, single = hit
                try:
                    return [float(getter(self))] if single else list(map(float, getter(self)))
                except Exception:
                    pass          # reported by the plain path
            return method(self, vrs)
    elif vtype is Real:
        def fast(self, vrs, values):
            names = self._fast_set.get(tuple(vrs))
            if names is None:
                return method(self, vrs, values)
            vars(self).update(zip(names, values))     # _learn: plain instance attributes
            return None
    else:
        fast = method
    fast.__name__ = fast.__qualname__ = method.__name__ = method.__qualname__ = name
    return fast


for _vtype in (Real, Integer, Boolean, String):
    _t = _vtype.__name__.lower()
    setattr(SlaveSupport, f"get_{_t}", _accessor(f"get_{_t}", _vtype, True))
    setattr(SlaveSupport, f"set_{_t}", _accessor(f"set_{_t}", _vtype, False))
