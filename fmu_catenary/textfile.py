"""Bounded reading of the text inputs (catenary, line, scenario, study TOML, profile CSV).

Standard library only: the catenary core and the master (cosim.inputs, cosim.study) read every
data file through here. A data file is read only if it is a regular file of at most
:data:`MAX_TEXT_BYTES`; at most that many bytes (+1) are ever read, so a device (``/dev/zero``),
a FIFO, a directory or a huge file is refused at once, without reading it. A TOML document
nested deeper than :data:`MAX_TOML_DEPTH` (arrays, tables) is refused too: ModalCat's files
nest at most 6 levels, and deeper ones exhaust tomllib's recursion.

Errors are raised as ``error(message)`` with a one-line ``message`` "FILE: reason", so each
reader raises its own documented error class.
"""
from __future__ import annotations

import os
import stat
import tomllib

#: Largest text input read [bytes]: 16 MiB (a 1000-span catenary with a height offset at every
#: dropper is about 0.2 MB; a measured profile at 0.1 m over 100 km about 2 MB).
MAX_TEXT_BYTES = 16 * 2**20
#: Deepest nesting of tables and arrays accepted in a TOML data file.
MAX_TOML_DEPTH = 16


def read_text(path, what: str, error) -> str:
    """The UTF-8 text of the regular file ``path`` (a ``what`` file, e.g. "catenary file"),
    read without following it past :data:`MAX_TEXT_BYTES`; ``error(message)`` otherwise."""
    file = str(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise error(f"{file}: cannot read {what}: it does not exist (not found)") from None
    except OSError as exc:
        raise error(f"{file}: cannot read {what}: {exc.strerror or exc}") from None
    try:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise error(f"{file}: is a directory, not a {what}")
        if not stat.S_ISREG(info.st_mode):
            raise error(f"{file}: not a regular file (a device, FIFO or socket), not read as a {what}")
        if info.st_size > MAX_TEXT_BYTES:
            raise error(f"{file}: {info.st_size} bytes, more than the {_limit()} a {what} may have")
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read(MAX_TEXT_BYTES + 1)
    except OSError as exc:
        raise error(f"{file}: cannot read {what}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if len(data) > MAX_TEXT_BYTES:       # a file growing while read, or a /proc-like file
        raise error(f"{file}: more than the {_limit()} a {what} may have")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{file}: not UTF-8 text: {exc}") from None


def read_toml(path, what: str, error) -> dict:
    """:func:`read_text`, parsed as TOML and checked by :func:`check_depth`."""
    return parse_toml(read_text(path, what, error), str(path), error)


def parse_toml(text: str, file: str, error) -> dict:
    """``tomllib.loads(text)`` with every failure (syntax, nesting, an integer of more digits
    than Python converts) as ``error("FILE: reason")``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{file}: TOML syntax error: {exc}") from None
    except RecursionError:
        raise error(f"{file}: TOML nested too deeply (more than {MAX_TOML_DEPTH} levels)") from None
    except ValueError as exc:            # e.g. an integer beyond sys.get_int_max_str_digits()
        raise error(f"{file}: TOML value not readable: {exc}") from None
    check_depth(data, file, error)
    return data


def check_depth(data, file: str, error) -> None:
    """``error`` if tables and arrays in ``data`` nest deeper than :data:`MAX_TOML_DEPTH`
    (iterative: any depth is checked without recursion)."""
    todo = [(data, 1)]
    while todo:
        value, depth = todo.pop()
        if depth > MAX_TOML_DEPTH:
            raise error(f"{file}: TOML nested too deeply (more than {MAX_TOML_DEPTH} levels)")
        items = value.values() if isinstance(value, dict) else value
        todo.extend((v, depth + 1) for v in items if isinstance(v, (dict, list)))


def _limit() -> str:
    return f"{MAX_TEXT_BYTES // 2**20} MiB"
