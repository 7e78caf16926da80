"""One FMI 2.0 co-simulation FMU instance, through fmpy only (the "slave" of the master).

:class:`FmuSlave` wraps ``fmpy.fmi2.FMU2Slave``: it reads the modelDescription
(``fmpy.read_model_description``, after :func:`check_archive` bounded the archive from its zip
directory), unpacks the FMU (:func:`_unpack`, counting the bytes written; cached per FMU file
within the process and checked against the modelDescription's guid), instantiates it with a
logger callback that collects the slave's own log messages, and offers

* a name → :class:`Variable` map (value reference, type Real/Integer/Boolean/String, causality,
  variability, start) and :meth:`FmuSlave.check` to validate a variable's existence and causality;
* scalar access by name, :meth:`FmuSlave.set` / :meth:`FmuSlave.get` (set-up, not for the loop);
* the hot path: :meth:`FmuSlave.real_refs` precomputes a :class:`RealRefs` (ctypes value-reference
  array and value buffer, both allocated once); :meth:`FmuSlave.set_reals` /
  :meth:`FmuSlave.get_reals` then make exactly one FMI call each, with no dictionary look-up,
  string work or allocation; :meth:`FmuSlave.stepper` makes the three of a slave's macro step
  (fmi2SetReal, fmi2DoStep, fmi2GetReal) in one Python call;
* the lifecycle: ``setup_experiment``, ``enter_initialization_mode``,
  ``exit_initialization_mode``, ``do_step``, ``terminate``, ``close`` (terminate + free instance +
  release the extracted directory); usable as a context manager.

Errors: every failure (fmpy exception, FMI status >= discard, missing shared library, bad model
description) raises :class:`FmuError`, whose one-line message is::

    NAME at t=T s: MESSAGE

with ``MESSAGE`` the slave's own last log message emitted during the failing call (pythonfmu
reports the Python exception of the slave there) or, if the slave logged nothing, fmpy's message.
``T`` is the communication point of the failing ``do_step`` (or the current time for other calls).
Problems found before there is an instance (file missing, not an FMU, unknown variable, wrong
causality) have the form ``NAME (FILE): MESSAGE`` / ``NAME: variable 'v' ...``.

After an FMI ``fatal`` status no further FMI function is called on that instance (FMI 2.0 §2.1.3);
after ``error``/``discard`` only ``fmi2FreeInstance``.

Log messages: fmpy's variadic-formatting logger proxy has a single target per process, so one
process-wide logger receives every FMU's messages and hands each to its instance (told apart by the
``componentEnvironment`` pointer set in its callbacks, the instance name as a fallback).
``logging_on=True`` (default) is passed to fmi2Instantiate: pythonfmu reports a slave's exception
only then.

Process exit: loading an FMU installs :func:`cosim.process.exit_guard.install_exit_guard`, against the
pythonfmu 0.7 use-after-free at exit (docs/fmu_host.md).

Extracted FMUs live under one temporary directory per process (``modalcat-fmus-<pid>.<host>-*``,
removed by the next process once its owner is dead, see cosim.process.tempdirs), one
sub-directory per FMU file (keyed by absolute path, size and modification time, so a rebuilt FMU
is extracted afresh), shared by all instances of that FMU.  :func:`cleanup_extracted` removes it;
it is registered with :mod:`atexit` (a process that leaves through ``os._exit`` must call it
itself).
"""

from __future__ import annotations

import atexit
import collections
import ctypes
import difflib
import itertools
import os
import re
import shutil
import tempfile
import threading
import weakref
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from cosim.errors import OperationError
from cosim.process import tempdirs
from cosim.process.exit_guard import install_exit_guard

# fmpy (0.1-0.6 s to import) is imported in the functions that open an FMU: the master with
# mock slaves, the monolithic path and a study's client never pay for it.

__all__ = ["FmuError", "Variable", "RealRefs", "IntRefs", "FmuSlave", "cleanup_extracted",
           "pythonfmu_resources_problem",
           "CAUSALITIES", "uri_safe"]

CAUSALITIES = ("parameter", "calculatedParameter", "input", "output", "local", "independent")
_TYPES = ("Real", "Integer", "Boolean", "String")
_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


class FmuError(OperationError):
    """An FMU failed or was used wrongly.  One-line message naming the slave (and the time).

    Attributes: ``slave`` (instance name), ``time`` (float or None), ``variable`` (or None),
    ``status`` (FMI status of the failing call or None), ``detail`` (the message after the
    prefix).
    """

    def __init__(self, message: str, *, slave: str | None = None, time: float | None = None,
                 variable: str | None = None, status: int | None = None,
                 detail: str | None = None):
        message = " ".join(str(message).split())
        super().__init__(message)
        self.slave = slave
        self.time = time
        self.variable = variable
        self.status = status
        self.detail = detail if detail is not None else message


@dataclass(frozen=True)
class Variable:
    """One model variable of an FMU's modelDescription."""
    name: str
    vr: int
    type: str            # "Real" | "Integer" | "Boolean" | "String" (Enumeration -> "Integer")
    causality: str       # "parameter" | "calculatedParameter" | "input" | "output" | "local" | ...
    variability: str     # "constant" | "fixed" | "tunable" | "discrete" | "continuous"
    initial: str | None = None
    start: str | None = None
    description: str | None = None
    unit: str | None = None


class _Refs:
    """Precomputed value references of one slave with their value buffer (RealRefs, IntRefs).

    ``names`` (tuple of str), ``vrs`` (numpy uint32), ``n``; ``values`` is a numpy view of the
    ctypes buffer passed to fmi2Get/Set<Type>.
    """

    __slots__ = ("names", "vrs", "n", "values", "_c_vrs", "_c_n", "_c_values")
    _CTYPE, _DTYPE = ctypes.c_double, np.float64

    def __init__(self, names: Sequence[str], vrs: Sequence[int], buffer: np.ndarray | None = None):
        self.names = tuple(names)
        self.n = len(self.names)
        self._c_vrs = (ctypes.c_uint * self.n)(*[int(v) for v in vrs])
        self._c_n = ctypes.c_size_t(self.n)
        self.vrs = np.frombuffer(self._c_vrs, dtype=np.uint32) if self.n else \
            np.zeros(0, dtype=np.uint32)
        if buffer is not None and self.n:   # the caller's memory: the FMU reads/writes it directly
            if not (buffer.dtype == self._DTYPE and buffer.shape == (self.n,)
                    and buffer.flags.c_contiguous and buffer.flags.writeable):
                raise ValueError(f"buffer: need a writeable contiguous {self._DTYPE.__name__} "
                                 f"array of {self.n} values")
            self._c_values = (self._CTYPE * self.n).from_buffer(buffer)
            self.values = buffer
        else:
            self._c_values = (self._CTYPE * self.n)()
            self.values = np.frombuffer(self._c_values, dtype=self._DTYPE) if self.n else \
                np.zeros(0, dtype=self._DTYPE)

    def __len__(self) -> int:
        return self.n

    def __repr__(self) -> str:
        return f"{type(self).__name__}({list(self.names)!r})"


class RealRefs(_Refs):
    """Real value references with a float64 buffer.  Build with :meth:`FmuSlave.real_refs`."""

    __slots__ = ()


class IntRefs(_Refs):
    """Integer value references with an int32 buffer.  Build with :meth:`FmuSlave.int_refs`."""

    __slots__ = ()
    _CTYPE, _DTYPE = ctypes.c_int, np.int32


# --------------------------------------------------------------------------- extraction cache

_lock = threading.Lock()
_root: str | None = None
_extracted: dict[tuple[str, int, int], list] = {}   # key -> [directory, users]


def uri_safe(path: str | os.PathLike) -> bool:
    """True if a pythonfmu 0.7 FMU unpacked under path can find its own files: the binary's
    fmi2Instantiate decodes only ``%20`` of the resource URI (``file:///...``), so a path holding
    any other character that a file URI percent-encodes (non-ASCII, ``%``, ``#``, ...) makes it
    crash before the FMU's code runs."""
    p = Path(path).absolute()
    return p.as_uri().replace("%20", " ") == "file://" + p.as_posix()


def _extract_root() -> str:
    """A new directory for extracted FMUs under the first usable temporary directory whose
    path an FMU can live in (``uri_safe``): $TMPDIR (tempfile's choice), else /tmp, /var/tmp."""
    for base in (tempfile.gettempdir(), "/tmp", "/var/tmp"):
        if uri_safe(base) and os.path.isdir(base) and os.access(base, os.W_OK | os.X_OK):
            tempdirs.remove_dead(base, "modalcat-fmus-")     # of killed earlier runs
            return str(tempdirs.make_dir(base, "modalcat-fmus-"))
    raise FmuError(f"no temporary directory to unpack FMUs into: {tempfile.gettempdir()!r} holds "
                   f"characters (non-ASCII, %, #) that pythonfmu FMUs cannot take in their "
                   f"resource path, and /tmp, /var/tmp are not writable; set TMPDIR to a plain path")


#: at most this many bytes unpacked from one FMU (its members' sizes summed) [B]
FMU_MAX_BYTES = 2 << 30
#: environment variable overriding FMU_MAX_BYTES, in MB
FMU_MAX_MB_ENV = "MODALCAT_FMU_MAX_MB"
#: at most this many members in one FMU, and this many bytes of modelDescription.xml
FMU_MAX_MEMBERS = 20_000
MODEL_DESCRIPTION_MAX_BYTES = 64 << 20


def fmu_max_bytes() -> int:
    """FMU_MAX_BYTES, or $MODALCAT_FMU_MAX_MB megabytes."""
    text = os.environ.get(FMU_MAX_MB_ENV, "")
    try:
        value = float(text)
    except ValueError:
        return FMU_MAX_BYTES
    return int(value * 1e6) if 0 < value < 1e12 else FMU_MAX_BYTES


def check_archive(path: str) -> str | None:
    """None, or why the FMU file cannot be read or unpacked safely, from its zip directory
    alone (nothing is decompressed): not a zip, more than FMU_MAX_MEMBERS members, a member
    name that is absolute or climbs with ``..``, more than fmu_max_bytes() unpacked, or a
    modelDescription.xml above MODEL_DESCRIPTION_MAX_BYTES."""
    infos = _members(path)
    return infos if isinstance(infos, str) else _archive_problem(infos)


def _members(path: str):
    """The zip directory of the FMU file (its ZipInfo list), or why it is not a zip."""
    try:
        with zipfile.ZipFile(path) as zf:
            return zf.infolist()
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        return f"not a valid FMU (not a zip archive): {exc}"


def _archive_problem(infos) -> str | None:
    """check_archive's verdict on a zip directory."""
    from cosim.process.files import unsafe_member
    if len(infos) > FMU_MAX_MEMBERS:
        return f"{len(infos)} members, more than the limit of {FMU_MAX_MEMBERS}"
    limit, total = fmu_max_bytes(), 0
    for info in infos:
        if unsafe_member(info.filename):
            return f"member {info.filename!r} would be unpacked outside the FMU's folder"
        if info.filename == "modelDescription.xml" and info.file_size > MODEL_DESCRIPTION_MAX_BYTES:
            return (f"modelDescription.xml of {info.file_size / 1e6:.0f} MB, more than "
                    f"{MODEL_DESCRIPTION_MAX_BYTES / 1e6:.0f} MB")
        total += info.file_size
    if total > limit:
        return (f"unpacks to {total / 1e6:.0f} MB, more than the limit of {limit / 1e6:.0f} MB "
                f"(${FMU_MAX_MB_ENV})")
    return None


def _unpack(path: str, target: str) -> None:
    """Unpack the FMU into ``target``, counting the bytes actually written (a member may
    decompress to more than its header says): OSError past fmu_max_bytes()."""
    import zipfile
    limit, written = fmu_max_bytes(), 0
    with zipfile.ZipFile(path) as zf:
        for info in zf.infolist():
            dest = os.path.join(target, *info.filename.split("/"))
            if info.is_dir():
                os.makedirs(dest, exist_ok=True)
                continue
            os.makedirs(os.path.dirname(dest), exist_ok=True)
            with zf.open(info) as src, open(dest, "wb") as dst:
                while chunk := src.read(1 << 20):
                    written += len(chunk)
                    if written > limit:
                        raise OSError(f"unpacks to more than the limit of {limit / 1e6:.0f} MB "
                                      f"(${FMU_MAX_MB_ENV})")
                    dst.write(chunk)


def _unpacked_guid(directory: str) -> str | None:
    """The guid of the unpacked modelDescription.xml in ``directory`` (its root element's)."""
    import xml.etree.ElementTree as ET
    try:
        for _event, element in ET.iterparse(os.path.join(directory, "modelDescription.xml"),
                                            events=("start",)):
            return element.get("guid")
    except (OSError, ET.ParseError):
        return None
    return None


def _extract(path: str, guid: str | None = None) -> tuple[tuple[str, int, int], str]:
    """Extracted directory for the FMU file *path* (cached); counts one more user.  With
    ``guid`` (of the modelDescription read from the file), a cached directory holding another
    FMU is unpacked afresh, and a fresh one holding another FMU (the file was replaced
    meanwhile) is an OSError."""
    global _root
    st = os.stat(path)
    key = (os.path.realpath(path), st.st_size, st.st_mtime_ns)
    with _lock:
        hit = _extracted.get(key)
        if hit is not None and os.path.isdir(hit[0]) and (
                guid is None or _unpacked_guid(hit[0]) == guid):
            hit[1] += 1
            return key, hit[0]
        if _root is None or not os.path.isdir(_root):
            _root = _extract_root()
        stem = re.sub(r"[^A-Za-z0-9_.-]", "_", Path(path).stem)   # keep the path uri_safe
        target = str(tempdirs.make_dir(_root, stem + "-"))
        try:
            _unpack(path, target)
            found = _unpacked_guid(target)
            if guid is not None and found != guid:
                raise OSError(f"its modelDescription guid is {found!r} once unpacked, not "
                              f"{guid!r} as read (the file changed while it was loaded)")
        except BaseException:
            shutil.rmtree(target, ignore_errors=True)
            raise
        _extracted[key] = [target, 1]
        return key, target


def _release(key) -> None:
    with _lock:
        hit = _extracted.get(key)
        if hit is not None and hit[1] > 0:
            hit[1] -= 1   # the directory stays cached for the next instance of this FMU


def cleanup_extracted() -> None:
    """Remove the process's directory of extracted FMUs (all of it).  Call only when no FmuSlave
    is open any more (registered with atexit)."""
    global _root
    with _lock:
        root, _root = _root, None
        _extracted.clear()
    if root is not None:
        shutil.rmtree(root, ignore_errors=True)


atexit.register(cleanup_extracted)


# --------------------------------------------------------------------------- log dispatch

# fmpy's logger proxy (fmpy.logging.addLoggerProxy, which formats the variadic message) keeps ONE
# static target function for the whole process: the logger registered last receives the messages
# of every FMU.  So there is one process-wide Python logger, and each instance is told apart by
# its componentEnvironment (a small integer key set in its callbacks), with the instance name as
# a fallback.
_sinks: dict[int, "weakref.ref"] = {}
_sink_ids = itertools.count(1)
_logger_cfunc = None


def _dispatch(env, instance, status, category, message) -> None:   # called from C: never raise
    try:
        ref = _sinks.get(int(env or 0))
        slave = ref() if ref is not None else None
        if slave is None and instance:
            name = instance.decode("utf-8", "replace")
            for r in list(_sinks.values()):
                s = r()
                if s is not None and s.name == name:
                    slave = s
        if slave is None:
            return
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        slave._log.append((int(status), text))
        slave._n_logged += 1
    except Exception:
        pass


def _process_logger():
    global _logger_cfunc
    if _logger_cfunc is None:
        from fmpy.fmi2 import fmi2CallbackLoggerTYPE
        _logger_cfunc = fmi2CallbackLoggerTYPE(_dispatch)
    return _logger_cfunc


def _register_sink(slave) -> int:
    key = next(_sink_ids)
    _sinks[key] = weakref.ref(slave)
    return key


def _unregister_sink(key) -> None:
    if key is not None:
        _sinks.pop(key, None)


# --------------------------------------------------------------------------- raw calls

_C_TRUE = ctypes.c_int(1)                # fmi2True (noSetFMUStatePriorToCurrentPoint)
_BARE = ctypes.CFUNCTYPE(ctypes.c_int)   # int f(...): arguments passed as ctypes objects as-is
_BARE_GIL = ctypes.PYFUNCTYPE(ctypes.c_int)   # the same, called with the GIL held


def _raw_function(fmu, name: str, keep_gil: bool = False):
    """The C function *name* of fmpy's loaded FMU (as fmpy prototyped it: returns the int
    status), re-bound without argtypes so ctypes skips its per-argument conversion (~0.5 us a
    call; every caller passes ctypes objects of the exact C types), or fmpy's checked wrapper
    method (raises FMICallException) as a fallback. ``keep_gil``: call without releasing the
    GIL, for FMUs that run Python themselves (pythonfmu: every call takes the GIL at once, so
    releasing it first only costs a hand-over, ~0.15 us a call)."""
    f = getattr(fmu, "_functions", {}).get(name) if fmu.fmiCallLogger is None else None
    if f is None or getattr(f, "argtypes", None) is None or f.restype is not ctypes.c_int:
        return getattr(fmu, name)
    return (_BARE_GIL if keep_gil else _BARE)(ctypes.cast(f, ctypes.c_void_p).value)


def _closed(*args):
    raise RuntimeError("the FMU instance is closed")


def _status_exception(function: str, status: int) -> Exception:
    from fmpy.fmi1 import FMICallException
    return FMICallException(function=function, status=int(status))


# --------------------------------------------------------------------------- the slave

_PYFMU_RE = re.compile(r"^\s*(?:Fatal py exception encountered|py exception encountered)?:?\s*"
                       r"\[(\w+)\]\s*PyObject_CallMethod\s*(.*)$", re.S)


def _clean_log(message: str) -> str:
    """One line; pythonfmu's 'Fatal py exception encountered: [doStep] PyObject_CallMethod\\n
    'msg'' becomes "'msg' (in doStep)"."""
    m = _PYFMU_RE.match(message)
    if m and m.group(2).strip():
        message = f"{m.group(2).strip()} (in {m.group(1)})"
    return " ".join(message.split())


_PYTHONFMU_RE = re.compile(rb'generationTool\s*=\s*"PythonFMU')


def pythonfmu_resources_problem(fmu: zipfile.ZipFile) -> str | None:
    """None, or what the resources of *fmu*, when pythonfmu made it, lack (None for any other
    FMU, and for one whose modelDescription is missing or beyond MODEL_DESCRIPTION_MAX_BYTES:
    FmuSlave refuses those itself).  pythonfmu 0.7's binary crashes the host process, before
    any message, when ``resources/slavemodule.txt`` or the slave module it names is missing;
    so look before loading one."""
    try:
        info = fmu.getinfo("modelDescription.xml")
    except KeyError:
        return None
    if info.file_size > MODEL_DESCRIPTION_MAX_BYTES or not _PYTHONFMU_RE.search(fmu.read(info)):
        return None
    names = set(fmu.namelist())
    fix = "its binary would crash this process; rebuild the FMU (pythonfmu build)"
    if "resources/slavemodule.txt" not in names:
        return f"a pythonfmu FMU without resources/slavemodule.txt: {fix}"
    lines = fmu.read("resources/slavemodule.txt").decode("utf-8", "replace").splitlines()
    module = lines[0].strip() if lines else ""
    if not module or f"resources/{module}.py" not in names:
        return (f"resources/slavemodule.txt names the slave module {module!r}, but "
                f"resources/{module}.py is not in the FMU: {fix}")
    return None


#: the checked modelDescriptions of the FMU files read so far, by (real path, size, mtime, the
#: name, CRC-32 and size of every member): another instance of the same file reads its zip
#: directory, not its XML again
_DESCRIPTIONS: collections.OrderedDict = collections.OrderedDict()
DESCRIPTIONS_KEPT = 16


def _description(path: str, label: str):
    """(modelDescription, {name: Variable}) of the FMU file ``path``, checked (FmuError naming
    ``label`` otherwise): a safe zip (check_archive), a valid FMI 2.0 co-simulation model
    description with a guid, a pythonfmu FMU with its resources. Kept for the file as it is:
    a file replaced, touched or with any member changed is read again."""
    from fmpy import read_model_description

    st = os.stat(path)
    infos = _members(path)
    why = infos if isinstance(infos, str) else None
    key = None if why else (os.path.realpath(path), st.st_size, st.st_mtime_ns,
                            tuple((i.filename, i.CRC, i.file_size) for i in infos))
    with _lock:
        hit = _DESCRIPTIONS.get(key)
        if hit is not None:
            _DESCRIPTIONS.move_to_end(key)
            return hit
    why = why or _archive_problem(infos)      # before fmpy reads any member
    if why is not None:
        raise FmuError(f"{label} ({path}): {why}", slave=label)
    try:
        md = read_model_description(path, validate=True)
    except Exception as exc:  # fmpy raises plain Exceptions / lxml / zipfile errors
        raise FmuError(f"{label} ({path}): not a valid FMU: {exc}", slave=label) from None
    if md.fmiVersion != "2.0":
        raise FmuError(f"{label} ({path}): FMI version {md.fmiVersion}, "
                       "only FMI 2.0 is supported", slave=label)
    if md.coSimulation is None:
        kind = "a Model Exchange FMU" if md.modelExchange is not None else "no <CoSimulation>"
        raise FmuError(f"{label} ({path}): not a co-simulation FMU ({kind}): ModalCat "
                       "co-simulates, it needs an FMI 2.0 co-simulation FMU", slave=label)
    if not (md.guid or "").strip():
        raise FmuError(f"{label} ({path}): the modelDescription has no guid", slave=label)
    if str(md.generationTool or "").startswith("PythonFMU"):
        with zipfile.ZipFile(path) as z:
            problem = pythonfmu_resources_problem(z)
        if problem is not None:
            raise FmuError(f"{label} ({path}): {problem}", slave=label)
    variables: dict[str, Variable] = {}
    for v in md.modelVariables:
        vtype = "Integer" if v.type == "Enumeration" else v.type
        variables[v.name] = Variable(
            name=v.name, vr=int(v.valueReference), type=vtype,
            causality=v.causality or "local", variability=v.variability or "continuous",
            initial=v.initial, start=v.start, description=v.description,
            unit=v.unit or (v.declaredType.unit if v.declaredType is not None else None))
    with _lock:
        _DESCRIPTIONS[key] = (md, variables)
        while len(_DESCRIPTIONS) > DESCRIPTIONS_KEPT:
            _DESCRIPTIONS.popitem(last=False)
    return md, variables


class FmuSlave:
    """One instance of an FMI 2.0 co-simulation FMU (see the module docstring).

    ``FmuSlave(path, name=None, logging_on=True)`` reads the model description, extracts the FMU
    (cached) and instantiates it; ``name`` (default: the model identifier) is the instance name
    used in every error message.  Raises FmuError if the file is not a usable FMI 2.0
    co-simulation FMU.
    """

    def __init__(self, path: str | os.PathLike, name: str | None = None, *,
                 logging_on: bool = True):
        self.path = str(path)
        self._fmu = None
        self._component = None
        self._key = None
        self._state = "new"
        self._t = 0.0
        self._log: collections.deque = collections.deque(maxlen=200)
        self._n_logged = 0        # messages received so far
        self._n_seen = 0          # messages already used for an error
        label = name or Path(self.path).stem
        if not os.path.isfile(self.path):
            raise FmuError(f"{label} ({self.path}): FMU file not found", slave=label)
        md, variables = _description(self.path, label)
        self.model_description = md
        self.model_identifier = md.coSimulation.modelIdentifier
        self.name = name or self.model_identifier
        self.model_name = md.modelName
        self.generation_tool = md.generationTool
        self.guid = md.guid
        self.can_instantiate_once = bool(md.coSimulation.canBeInstantiatedOnlyOncePerProcess)
        self.variables = dict(variables)
        self._instantiate(logging_on)

    # ----------------------------------------------------------------------- lifecycle
    def _instantiate(self, logging_on: bool) -> None:
        from fmpy.fmi1 import calloc, free
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE,
                               fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions)

        try:
            self._key, unzipdir = _extract(self.path, self.guid)
        except Exception as exc:
            raise FmuError(f"{self.name} ({self.path}): cannot extract the FMU: {exc}",
                           slave=self.name) from None
        self.unzip_dir = unzipdir

        name_ = self.name
        self._env = _register_sink(self)
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = _process_logger()
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        callbacks.componentEnvironment = self._env
        try:
            from fmpy.logging import addLoggerProxy
            addLoggerProxy(ctypes.byref(callbacks))   # formats the variadic message
        except Exception:
            pass
        self._callbacks = callbacks          # keep the C callbacks alive
        try:
            fmu = FMU2Slave(guid=self.guid, unzipDirectory=unzipdir,
                            modelIdentifier=self.model_identifier, instanceName=name_)
        except Exception as exc:
            _release(self._key)
            _unregister_sink(self._env)
            self._key = None
            raise FmuError(f"{self.name} ({self.path}): cannot load the FMU binary: {exc}",
                           slave=self.name) from None
        self._fmu = fmu
        install_exit_guard()        # pythonfmu 0.7 binaries: exit safely (cosim/process/exit_guard.py)
        try:
            fmu.instantiate(callbacks=callbacks, loggingOn=bool(logging_on))
        except Exception as exc:
            self._state = "failed"
            err = self._error(exc, 0.0)
            self.close()
            raise err from None
        self._component = fmu.component
        self._c_component = ctypes.c_void_p(fmu.component)   # for the hot-path calls
        # hot path: the C functions as fmpy loaded and prototyped them (argtypes/restype set in
        # fmpy's _loadFunctions), called directly; the status is checked here.  Falls back to
        # fmpy's checked wrappers if that layout is not there.
        # a pythonfmu binary is single-threaded and enters Python on every call: keep the GIL
        gil = str(self.generation_tool or "").startswith("PythonFMU")
        self._c_set_real = _raw_function(fmu, "fmi2SetReal", gil)
        self._c_get_real = _raw_function(fmu, "fmi2GetReal", gil)
        self._c_do_step = _raw_function(fmu, "fmi2DoStep", gil)
        self._c_get_integer = _raw_function(fmu, "fmi2GetInteger", gil)
        self._state = "instantiated"

    def setup_experiment(self, start_time: float = 0.0, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        self._call("setupExperiment", self._fmu.setupExperiment, tolerance=tolerance,
                   startTime=float(start_time), stopTime=stop_time)
        self._t = float(start_time)

    def enter_initialization_mode(self) -> None:
        self._call("enterInitializationMode", self._fmu.enterInitializationMode)
        self._state = "initializing"

    def exit_initialization_mode(self) -> None:
        self._call("exitInitializationMode", self._fmu.exitInitializationMode)
        self._state = "stepping"

    def do_step(self, t: float, h: float) -> None:
        """fmi2DoStep(t, h).  Raises FmuError "NAME at t=T s: MESSAGE" on failure."""
        try:
            status = self._c_do_step(self._c_component, ctypes.c_double(t), ctypes.c_double(h),
                                     _C_TRUE)
        except Exception as exc:
            raise self._error(exc, t) from None
        if status > 1:   # fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending
            raise self._error(_status_exception("fmi2DoStep", status), t) from None
        self._t = t + h

    def terminate(self) -> None:
        if self._state == "stepping":
            self._call("terminate", self._fmu.terminate)
            self._state = "terminated"

    def close(self) -> None:
        """Terminate (if still running and healthy), free the instance, release the extracted
        directory.  Idempotent; never raises for an instance that already failed."""
        fmu, self._fmu = self._fmu, None
        try:
            if fmu is not None and self._component is not None:
                if self._state == "stepping":
                    try:
                        fmu.terminate()
                    except Exception:
                        self._state = "failed"
                if self._state != "fatal":
                    try:
                        fmu.freeInstance()      # fmi2FreeInstance + unload the library
                    except Exception:
                        pass
            elif fmu is not None:
                try:
                    fmu.freeLibrary()
                except Exception:
                    pass
        finally:
            self._component = None
            # the hot-path C functions point into the (maybe unloaded) library: cut them off
            self._c_do_step = self._c_set_real = self._c_get_real = self._c_get_integer = _closed
            _unregister_sink(getattr(self, "_env", None))
            if self._state != "fatal":
                self._state = "closed"
            if self._key is not None:
                _release(self._key)
                self._key = None

    def __enter__(self) -> "FmuSlave":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            if self._fmu is not None:
                self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        return f"FmuSlave({self.name!r}, {self.path!r}, state={self._state})"

    @property
    def time(self) -> float:
        """Current communication time [s] (end of the last successful step)."""
        return self._t

    @property
    def log_messages(self) -> list[tuple[str, str]]:
        """The slave's log messages received so far (the last 200): (status, message)."""
        return [(_STATUS[s] if 0 <= s < len(_STATUS) else str(s), m) for s, m in self._log]

    # ----------------------------------------------------------------------- variables
    def check(self, variable: str, causality: str | Iterable[str] | None = None,
              type: str | None = None) -> Variable:
        """The Variable *variable*; FmuError if it does not exist, or its causality is not
        *causality* (a name or several), or its type is not *type*."""
        v = self.variables.get(variable)
        if v is None:
            close = difflib.get_close_matches(variable, list(self.variables), n=3)
            hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
            want = f" (expected an {causality} variable)" if isinstance(causality, str) else ""
            detail = (f"variable {variable!r} not found in {Path(self.path).name} "
                      f"(model {self.model_name}){want}{hint}")
            raise FmuError(f"{self.name}: {detail}", slave=self.name, variable=variable,
                           detail=detail)
        if causality is not None:
            allowed = (causality,) if isinstance(causality, str) else tuple(causality)
            if v.causality not in allowed:
                detail = (f"variable {variable!r} of {Path(self.path).name} has causality "
                          f"{v.causality!r}, expected " + " or ".join(repr(a) for a in allowed))
                raise FmuError(f"{self.name}: {detail}", slave=self.name, variable=variable,
                               detail=detail)
        if type is not None and v.type != type:
            detail = f"variable {variable!r} of {Path(self.path).name} is {v.type}, expected {type}"
            raise FmuError(f"{self.name}: {detail}", slave=self.name, variable=variable,
                           detail=detail)
        return v

    def has(self, variable: str, causality: str | None = None) -> bool:
        v = self.variables.get(variable)
        return v is not None and (causality is None or v.causality == causality)

    #: real_refs accepts ``buffer`` (the master then shares its value vector with the FMI calls)
    refs_share_buffers = True

    def real_refs(self, names: Sequence[str], buffer: np.ndarray | None = None) -> RealRefs:
        """Precompute the Real value references of *names* (FmuError if one is not Real).
        ``buffer``: a float64 array of len(names) (e.g. a slice of the caller's value vector)
        that fmi2GetReal writes into and fmi2SetReal reads from, instead of a private one."""
        vrs = [self.check(n, type="Real").vr for n in names]
        return RealRefs(names, vrs, buffer)

    def set_reals(self, refs, values) -> None:
        """Set the Real variables *refs* (a RealRefs, or value references) to *values*."""
        if type(refs) is not RealRefs:
            refs = RealRefs([str(v) for v in refs], refs)
        buf = refs.values
        if values is not buf:
            buf[:] = values
        try:
            status = self._c_set_real(self._c_component, refs._c_vrs, refs._c_n, refs._c_values)
        except Exception as exc:
            raise self._error(exc, self._t) from None
        if status > 1:
            raise self._error(_status_exception("fmi2SetReal", status), self._t) from None

    def get_reals(self, refs) -> np.ndarray:
        """Values of the Real variables *refs*.  With a RealRefs the result is its buffer
        (``refs.values``), overwritten by the next call: copy it to keep it."""
        if type(refs) is not RealRefs:
            refs = RealRefs([str(v) for v in refs], refs)
        try:
            status = self._c_get_real(self._c_component, refs._c_vrs, refs._c_n, refs._c_values)
        except Exception as exc:
            raise self._error(exc, self._t) from None
        if status > 1:
            raise self._error(_status_exception("fmi2GetReal", status), self._t) from None
        return refs.values

    def stepper(self, in_refs: RealRefs | None, out_refs: RealRefs | None):
        """A call ``step(t, h)`` for a step loop: ``set_reals(in_refs, in_refs.values)``,
        ``do_step(t, h)``, ``get_reals(out_refs)`` (None: skipped), with their errors, in one
        Python call. The values go from and to the refs' own buffers."""
        c_double = ctypes.c_double
        ins = None if in_refs is None else (in_refs._c_vrs, in_refs._c_n, in_refs._c_values)
        outs = None if out_refs is None else (out_refs._c_vrs, out_refs._c_n,
                                              out_refs._c_values)

        def step(t: float, h: float) -> None:
            comp = self._c_component
            what, when = "fmi2SetReal", self._t
            try:
                if ins is not None:
                    status = self._c_set_real(comp, *ins)
                    if status > 1:
                        raise _status_exception(what, status)
                what, when = "fmi2DoStep", t
                status = self._c_do_step(comp, c_double(t), c_double(h), _C_TRUE)
                if status > 1:
                    raise _status_exception(what, status)
                self._t = when = t + h
                if outs is not None:
                    what = "fmi2GetReal"
                    status = self._c_get_real(comp, *outs)
                    if status > 1:
                        raise _status_exception(what, status)
            except Exception as exc:
                raise self._error(exc, when) from None
        return step

    def int_refs(self, names: Sequence[str]) -> IntRefs:
        """Precompute the Integer value references of *names* (FmuError if one is not Integer)."""
        return IntRefs(names, [self.check(n, type="Integer").vr for n in names])

    def get_integers(self, refs: IntRefs) -> np.ndarray:
        """Values of the Integer variables *refs* (the IntRefs buffer, overwritten next call)."""
        try:
            status = self._c_get_integer(self._c_component, refs._c_vrs, refs._c_n,
                                         refs._c_values)
        except Exception as exc:
            raise self._error(exc, self._t) from None
        if status > 1:
            raise self._error(_status_exception("fmi2GetInteger", status), self._t) from None
        return refs.values

    def set(self, name: str, value: Any) -> None:
        """Set one variable by name (any type; for parameters and start values)."""
        v = self.check(name)
        if v.causality in ("output", "calculatedParameter", "independent") or \
                v.variability == "constant":
            raise FmuError(f"{self.name}: variable {name!r} of {Path(self.path).name} has "
                           f"causality {v.causality!r} (variability {v.variability!r}), "
                           "expected a parameter or an input: it cannot be set",
                           slave=self.name, variable=name)
        fmu = self._fmu
        try:
            if v.type == "Real":
                fmu.setReal([v.vr], [float(value)])
            elif v.type == "Integer":
                if isinstance(value, bool) or int(value) != value:
                    raise TypeError(f"{value!r} is not an integer")
                fmu.setInteger([v.vr], [int(value)])
            elif v.type == "Boolean":
                if not isinstance(value, (bool, np.bool_)) and value not in (0, 1):
                    raise TypeError(f"{value!r} is not a boolean")
                fmu.setBoolean([v.vr], [bool(value)])
            elif v.type == "String":
                if not isinstance(value, str):
                    raise TypeError(f"{value!r} is not a string")
                fmu.setString([v.vr], [value])
            else:
                raise TypeError(f"unsupported type {v.type}")
        except (TypeError, ValueError) as exc:
            raise FmuError(f"{self.name}: cannot set {name!r} ({v.type}) to {value!r}: {exc}",
                           slave=self.name, variable=name) from None
        except Exception as exc:
            raise self._error(exc, self._t, variable=name) from None

    def get(self, name: str) -> Any:
        """Value of one variable by name (float, int, bool or str)."""
        v = self.check(name)
        fmu = self._fmu
        try:
            if v.type == "Real":
                return float(fmu.getReal([v.vr])[0])
            if v.type == "Integer":
                return int(fmu.getInteger([v.vr])[0])
            if v.type == "Boolean":
                return bool(fmu.getBoolean([v.vr])[0])
            raw = fmu.getString([v.vr])[0]
            return raw.decode("utf-8") if isinstance(raw, bytes) else str(raw)
        except Exception as exc:
            raise self._error(exc, self._t, variable=name) from None

    # ----------------------------------------------------------------------- errors
    def _call(self, what: str, fn, *args, **kwargs):
        if self._fmu is None:
            raise FmuError(f"{self.name} at t={self._t:.6f} s: {what} on a closed instance",
                           slave=self.name, time=self._t)
        try:
            return fn(*args, **kwargs)
        except Exception as exc:
            raise self._error(exc, self._t) from None

    def _error(self, exc: Exception, t: float, variable: str | None = None) -> FmuError:
        """Map an fmpy exception to FmuError, preferring the slave's own new log message."""
        status = getattr(exc, "status", None)
        if status == 4:
            self._state = "fatal"
        elif self._state != "fatal":
            self._state = "failed"
        detail = None
        new = min(self._n_logged - self._n_seen, len(self._log))
        if new > 0:
            recent = list(self._log)[-new:]
            bad = [m for s, m in recent if s >= 2] or [m for _, m in recent]
            # pythonfmu adds its own generic "Fatal py exception encountered: ..." after the
            # slave's specific message: prefer the slave's
            specific = [m for m in bad if not _PYFMU_RE.match(m)]
            detail = _clean_log((specific or bad)[-1])
            if detail.startswith(self.name + ": "):     # the slave named itself already
                detail = detail[len(self.name) + 2:]
        self._n_seen = self._n_logged
        if not detail:
            detail = " ".join(str(exc).split()) or type(exc).__name__
        return FmuError(f"{self.name} at t={t:.6f} s: {detail}", slave=self.name, time=t,
                        variable=variable, status=status, detail=detail)
