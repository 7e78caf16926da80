"""The exceptions of ModalCat, and how the ``modalcat`` command ends on each.

Bad input, exit status 2 (one line on stderr naming file, key and value)::

    ValueError
    ├── InputError                        (here) scenario, study, command line, FMU file
    ├── fmu_catenary.CatenaryInputError   catenary or line file, f_cutoff_hz
    │   └── fmu_catenary.ResourceError    the model would exceed the mode or memory limit
    └── fmu_pantograph.PantographInputError   pantograph file or parameter

The cores' errors cannot derive from :class:`InputError` (the cores import nothing of ``cosim``,
and each FMU ships only its own core): the CLI catches the three as ``cosim.cli.BAD_INPUT``.

A step that failed, exit status 1 (:class:`OperationError`; the CLI prints it on one line)::

    RuntimeError
    └── OperationError                    (here)
        ├── cosim.engine.fmu_slave.FmuError   an FMU call failed or an FMU was used wrongly
        └── cosim.fmus.build.BuildError       pythonfmu could not build the FMUs

Others: ``cosim.process.signals.Interrupted`` (a ``KeyboardInterrupt``: SIGINT or SIGTERM,
exit status 128 + signal number); ``cosim.process.tempdirs.OutputBusy`` (an ``OSError``: another
run writes the output directory, reported as an InputError on the output key);
``fmi_slave.fmi_support.HostError`` stays inside the FMUs (the host sees an FMI status).

Every problem with a user-supplied file (scenario, catenary, pantograph, FMU) is raised as
:class:`InputError`, a ``ValueError`` whose ``str`` is exactly one line::

    FILE: KEY = VALUE: reason

``KEY`` is the dotted key inside the file (``simulation.speed_kmh``, ``[[pantograph]][2].x0_m``,
``[[pantograph]][1].params.m1``; array entries are counted from 1) and ``VALUE`` the offending value
as written in TOML (strings quoted).  When there is no key (file missing, TOML syntax error) the
message is ``FILE: reason``; when the value is absent (a required key is missing) it is
``FILE: KEY: reason``.  The CLI prints ``str(err)`` on stderr and exits with status 2.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["InputError", "OperationError", "format_value"]

_MISSING = object()
_MAX_VALUE_CHARS = 80


def format_value(value: Any) -> str:
    """Render *value* the way it would be written in TOML, on one line, shortened if long."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, str):
        text = '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    elif isinstance(value, float):
        if math.isnan(value):
            text = "nan"
        elif math.isinf(value):
            text = "inf" if value > 0 else "-inf"
        else:
            text = repr(value)
    elif isinstance(value, dict):
        text = "{" + ", ".join(f"{k} = {format_value(v)}" for k, v in value.items()) + "}"
    elif isinstance(value, (list, tuple)):
        text = "[" + ", ".join(format_value(v) for v in value) + "]"
    else:
        text = str(value)
    text = " ".join(text.split())  # one line, whatever the value holds
    if len(text) > _MAX_VALUE_CHARS:
        text = text[: _MAX_VALUE_CHARS - 3] + "..."
    return text


class InputError(ValueError):
    """Bad user input: one line naming the file, the key and the value.

    Attributes ``file``, ``key``, ``value`` and ``reason`` keep the parts (``key`` and ``value`` may
    be ``None`` / absent; ``has_value`` tells which).  Build it with :meth:`at`.
    """

    def __init__(self, message: str, *, file: str | None = None, key: str | None = None,
                 value: Any = None, has_value: bool = False, reason: str | None = None):
        message = " ".join(str(message).split())
        super().__init__(message)
        self.file = file
        self.key = key
        self.value = value
        self.has_value = has_value
        self.reason = reason if reason is not None else message

    @classmethod
    def at(cls, file: Any, key: str | None = None, value: Any = _MISSING,
           reason: str = "invalid value") -> "InputError":
        """``InputError.at(file, key, value, reason)`` → "FILE: KEY = VALUE: reason".

        Leave out *value* (or pass *key* = None) for the shorter forms described in the module
        docstring.
        """
        file_s = str(file)
        has_value = value is not _MISSING and key is not None
        parts = [file_s]
        if key is not None:
            parts.append(f"{key} = {format_value(value)}" if has_value else key)
        parts.append(reason)
        return cls(": ".join(parts), file=file_s, key=key,
                   value=value if has_value else None, has_value=has_value, reason=reason)


class OperationError(RuntimeError):
    """A step failed for a reason other than bad input (an FMU call, the FMU build): exit
    status 1 in the CLI, which prints the message naming what failed on one line."""
