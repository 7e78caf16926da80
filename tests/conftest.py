"""Shared fixtures: a short catenary (fast) built from the EN 50318 file's values."""
import copy
import tomllib
from pathlib import Path

import pytest

from fmu_catenary import BUILTIN_CATENARY

ROOT = Path(__file__).resolve().parents[1]


def en50318_dict():
    return tomllib.loads(Path(BUILTIN_CATENARY).read_text())


def short_catenary_dict(n_spans=3, overrides=None):
    """The EN 50318:2002 catenary cut to ``n_spans`` spans; overrides as {(table, key): value}."""
    d = copy.deepcopy(en50318_dict())
    d["section"]["n_spans"] = n_spans
    for (table, key), value in (overrides or {}).items():
        if value is None:
            d[table].pop(key, None)
        else:
            d[table][key] = value
    return d


def write_toml(path, d):
    """Write a nested dict of tables (scalars and lists only) as TOML."""
    def val(v):
        if isinstance(v, str):
            return '"' + v + '"'
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)
    lines = []
    for table, body in d.items():
        lines.append(f"[{table}]")
        lines += [f"{k} = {val(v)}" for k, v in body.items()]
        lines.append("")
    Path(path).write_text("\n".join(lines))
    return Path(path)


@pytest.fixture
def short_catenary_file(tmp_path):
    return write_toml(tmp_path / "short.toml", short_catenary_dict())


def en_scenario(speed):
    from cosim.scenario import load_scenario
    return load_scenario(ROOT / "scenarios" / f"en50318_2002_{speed}.toml")


@pytest.fixture(scope="session")
def en_monolithic():
    """{speed: (figures, acceptance)} of the monolithic reference for the shipped EN scenarios."""
    from cosim.monolithic import run_monolithic
    from cosim.run import evaluate
    return {speed: evaluate(run_monolithic(en_scenario(speed)), en_scenario(speed))
            for speed in (250, 300)}


def pantograph_static_law(params: dict) -> tuple[float, float]:
    """(F0 [N], k [N/m]) of the built-in pantograph with these overrides, from its core: static
    seats against a rigid wire at 0 and 1 cm (the law F = F0 - k w is linear while in contact)."""
    from fmu_pantograph import LumpedPantograph, load_pantograph
    core = LumpedPantograph(load_pantograph(None).replace(**params))
    f0 = core.set_static(0.0, 50e3)
    return f0, (f0 - core.set_static(0.01, 50e3)) / 0.01
