"""Dotted-key overrides of a scenario file: the keys of a study's ``[[vary]]`` and of
``modalcat run --set KEY=VALUE``.

Keys: ``simulation.*``, ``analysis.*``, ``acceptance.*`` as in a scenario;
``pantograph.params.X`` / ``pantograph.x0_m`` (every pantograph) or ``pantograph.N.params.X``
(the N-th, from 1); ``catenary.TABLE.KEY`` edits the catenary description (the scenario's file,
or the built-in one), e.g. ``catenary.contact_wire.tension_N``.  Values are checked where the
changed file is read (:func:`cosim.inputs.scenario.load_scenario`), as if written in it.
"""
from __future__ import annotations

import contextlib
import dataclasses
import shutil
import tempfile
import tomllib
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from fmu_catenary import BUILTIN_CATENARY, CatenaryInputError, textfile
from fmu_catenary.line import is_line

from cosim.errors import InputError, format_value
from cosim.inputs.scenario import load_scenario
from cosim.inputs.tomlwrite import toml_dumps
from cosim.process import tempdirs

__all__ = ["parse_assignment", "set_path", "read_toml", "base_tables", "overridden"]

#: prefix of the temporary directory holding an overridden scenario while it runs
TEMP_PREFIX = "modalcat-set-"


def parse_assignment(text: str, where: str = "--set") -> tuple[str, Any]:
    """``KEY=VALUE`` of the command line -> (key, value); VALUE is read as a TOML value
    (``300``, ``1e-3``, ``true``, ``[1, 2]``, ``"x"``), and as a bare string when it is none
    (``gauss-seidel``)."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise InputError.at("<command line>", where, text, "must be KEY=VALUE "
                            "(a dotted scenario key, e.g. simulation.speed_kmh=300)")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError, ValueError):   # nested too deep, an int too long
        value = raw.strip()
    return key, value


def set_path(file: str, where: str, scen: dict, cat: dict, key: str, value) -> bool:
    """Apply one dotted key to the raw scenario / catenary dicts; True if it is a catenary key."""
    parts = key.split(".")
    if parts[0] == "catenary":
        if len(parts) != 3:
            raise InputError.at(file, where, key, "catenary keys are catenary.TABLE.KEY")
        if is_line(cat):
            raise InputError.at(file, where, key, "the scenario's catenary file is a line: "
                                "change its tension sections' own catenary files instead")
        table = cat.setdefault(parts[1], {})
        if not isinstance(table, dict):
            raise InputError.at(file, where, key, f"catenary table {parts[1]!r} is not a table")
        table[parts[2]] = value
        return True
    if parts[0] == "pantograph":
        pants = scen.get("pantograph", [])
        rest = parts[1:]
        if rest and rest[0].isdecimal():          # (isdigit holds for "²", which int refuses)
            n = int(rest[0])
            if not 1 <= n <= len(pants):
                raise InputError.at(file, where, key, f"the base scenario has {len(pants)} pantograph(s)")
            pants, rest = [pants[n - 1]], rest[1:]
        if not rest or len(rest) > 2 or len(rest) == 2 and rest[0] != "params":
            raise InputError.at(file, where, key, "pantograph keys are pantograph[.N].KEY or pantograph[.N].params.KEY")
        for p in pants:
            (p.setdefault("params", {}) if len(rest) == 2 else p)[rest[-1]] = value
        return False
    if len(parts) != 2 or not isinstance(scen.get(parts[0], {}), dict):
        raise InputError.at(file, where, key, "must be TABLE.KEY (simulation.speed_kmh, ...)")
    scen.setdefault(parts[0], {})[parts[1]] = value
    return False


def read_toml(path: Path, what: str) -> dict:
    """The parsed TOML file ``path``, read within the input limits (fmu_catenary.textfile:
    a regular file, size, nesting); InputError naming it if missing, unreadable or not TOML."""
    return textfile.read_toml(path, what, InputError)


def base_tables(path: Path) -> tuple[dict, dict, Path | None]:
    """The raw tables of a (valid) scenario file to edit and write elsewhere: (scenario without
    its ``[catenary]`` table and with absolute pantograph FMU paths, the raw catenary
    description it names, that file's absolute path or None for the built-in catenary)."""
    path = Path(path).resolve()
    scen = read_toml(path, "scenario file")
    cat_file = (scen.pop("catenary", None) or {}).get("file")
    cat_path = None if cat_file in (None, "builtin") else (path.parent / cat_file).resolve()
    for p in scen.get("pantograph", []):
        if p.get("fmu", "builtin") != "builtin":
            p["fmu"] = str((path.parent / p["fmu"]).resolve())
    cat = read_toml(cat_path or Path(BUILTIN_CATENARY), "catenary file")
    return scen, cat, cat_path


@contextlib.contextmanager
def overridden(path, overrides: Mapping[str, Any], *, where: str = "--set") -> Iterator:
    """The scenario of file ``path`` with ``overrides`` {dotted key: value} applied, valid while
    the ``with`` block runs (the changed files are temporary until then).  Its ``path``, output
    directory and error messages stay those of the file; a bad key or value raises an
    InputError naming the file, the change and the reason."""
    base = load_scenario(path)                     # the file itself must be valid
    if not overrides:
        yield base
        return
    scen, cat, cat_path = base_tables(base.path)
    custom_cat = False
    for key, value in overrides.items():
        custom_cat |= set_path(str(base.path), where, scen, cat, key, value)
    changes = f"(with {where} " + ", ".join(f"{k}={format_value(v)}" for k, v in overrides.items()) + ")"
    tmp = tempdirs.make_dir(tempfile.gettempdir(), TEMP_PREFIX)
    try:
        if custom_cat:
            (tmp / "catenary.toml").write_text(toml_dumps(cat), encoding="utf-8")
        if custom_cat or cat_path is not None:
            scen["catenary"] = {"file": "catenary.toml" if custom_cat else str(cat_path)}
        scen.setdefault("output", {}).setdefault("dir", base.output.dir)
        (tmp / "scenario.toml").write_text(toml_dumps(scen), encoding="utf-8")
        try:
            scenario = load_scenario(tmp / "scenario.toml")
            yield dataclasses.replace(scenario, path=base.path)
        except (InputError, CatenaryInputError) as exc:   # name the files the user knows
            text = (str(exc).replace(str(tmp / "scenario.toml"), f"{base.path} {changes}")
                    .replace(str(tmp / "catenary.toml"), f"{cat_path or BUILTIN_CATENARY} {changes}"))
            if text == str(exc):
                raise
            raise type(exc)(text) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
