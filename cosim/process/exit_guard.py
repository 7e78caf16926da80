"""Process-exit guard for pythonfmu 0.7 FMU binaries loaded into this (Python) process.

The cause (pythonfmu-export, PySlaveInstance.cpp, as shipped in pythonfmu 0.7.0): the binary keeps
``static std::shared_ptr<PyState> pyState``.  At exit() the C++ runtime first destroys that static
(it was registered with __cxa_atexit when the library was loaded), then ``_dl_fini`` runs the
library destructor ``onLibraryUnload()``, which does ``pyState = nullptr`` on the destroyed object:
it releases the already freed control block a second time (valgrind: "Invalid read of size 4 in
finalizePythonInterpreter ... inside a block of size 128 free'd").  Usually harmless, but when the
freed block has been reused by then, the decrement corrupts the heap and glibc aborts ("corrupted
double-linked list", rc 134).  dlclose() never runs the destructor earlier: the library has
STB_GNU_UNIQUE symbols, so glibc makes it NODELETE.

The fix is to reset ``pyState`` while it is still alive, by calling the binary's exported
``finalizePythonInterpreter()`` before the static destructors run.  Our own FMUs do this
themselves, for any host (fmi_slave/fmi_support.py: the slave modules register that function
with __cxa_atexit when instantiated; the FMU cannot import this module).  In a Python process,
:func:`install_exit_guard` covers every other pythonfmu FMU, however it was loaded (FmuSlave,
which installs it, plain fmpy, libcosimpy): at interpreter exit it calls
``finalizePythonInterpreter()`` of every loaded shared library that exports it.  That is safe in a Python host: the interpreter was started by the
host, so the binary's PyState has nothing to finalise (its worker thread ended long ago).
No ``os._exit`` is needed.
"""
from __future__ import annotations

import atexit
import ctypes
import os
import sys

__all__ = ["install_exit_guard", "reset_pythonfmu_binaries"]

_installed = False


def _mapped_libraries() -> list[str]:
    """Paths of the shared objects mapped into this process (Linux)."""
    paths = set()
    try:
        with open("/proc/self/maps") as fh:
            for line in fh:
                parts = line.split(None, 5)
                if len(parts) == 6 and ".so" in parts[5]:
                    paths.add(parts[5].strip())
    except OSError:
        pass
    return sorted(paths)


def reset_pythonfmu_binaries() -> int:
    """Call finalizePythonInterpreter() of every loaded pythonfmu binary; return how many.

    Only libraries that export both that function and fmi2Instantiate are touched."""
    count = 0
    for path in _mapped_libraries():
        try:
            lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
            fn = lib.finalizePythonInterpreter
            lib.fmi2Instantiate  # noqa: B018 - only FMU binaries
        except (OSError, AttributeError):
            continue
        fn.restype, fn.argtypes = None, []
        fn()
        count += 1
    return count


def install_exit_guard() -> None:
    """Make this process's exit safe with pythonfmu 0.7 FMU binaries (idempotent; Linux only).

    Call it once in any program that loads pythonfmu FMUs by other means than cosim.engine.fmu_slave (the
    ``modalcat`` CLI may call it too; it costs nothing)."""
    global _installed
    if _installed or not sys.platform.startswith("linux"):
        return
    atexit.register(reset_pythonfmu_binaries)
    _installed = True
