"""Input errors of the co-simulation master.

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

__all__ = ["InputError", "format_value"]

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
