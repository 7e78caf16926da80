"""A TOML writer for the parsed-TOML dicts ModalCat writes back (study variants, the SSP
export's self-contained line file): tables, arrays of tables, scalars and lists."""
from __future__ import annotations

import json
import math

__all__ = ["toml_dumps"]


_BARE = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-")


def _toml_string(s: str) -> str:
    """A TOML basic string: JSON's escapes are TOML's; non-ASCII text stays as it is (a JSON
    surrogate pair is no TOML escape) and DEL, which JSON leaves, is escaped."""
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")


def _toml_key(k: str) -> str:
    return k if k and all(c in _BARE for c in k) else _toml_string(k)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write the non-finite number {v!r}")
        return repr(v)
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise ValueError(f"cannot write {type(v).__name__} {v!r} as TOML")


def toml_dumps(d: dict, _prefix: str = "") -> str:
    """TOML text of a parsed-TOML dict (tables, arrays of tables, scalars, lists); floats are
    written with repr, so ``tomllib.loads(toml_dumps(d)) == d`` exactly."""
    lines, tables, arrays = [], [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            arrays.append((k, v))
        else:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in tables:
        name = _prefix + _toml_key(k)
        out += f"\n[{name}]\n" + toml_dumps(v, name + ".")
    for k, items in arrays:
        name = _prefix + _toml_key(k)
        for item in items:
            out += f"\n[[{name}]]\n" + toml_dumps(item, name + ".")
    return out
