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


def scenario_toml(*, macro_step_s="1e-3", f_cutoff_hz="20.0", duration_s="1.2", F_static="120.0",
                  start_m="20.0", end_m="80.0", catenary="cat.toml", master=None, output_dir=None):
    """Text of a one-pantograph test scenario at 250 km/h (values as written into the TOML)."""
    lines = ["[simulation]", "speed_kmh = 250.0", f"macro_step_s = {macro_step_s}",
             f"f_cutoff_hz = {f_cutoff_hz}", f"duration_s = {duration_s}"]
    lines += [f'master = "{master}"'] if master else []
    lines += ["[catenary]", f'file = "{catenary}"', "[[pantograph]]", 'name = "P1"', "x0_m = 0.0",
              "[pantograph.params]", f"F_static = {F_static}", "[analysis]",
              f"start_m = {start_m}", f"end_m = {end_m}"]
    lines += ["[output]", f'dir = "{output_dir}"'] if output_dir else []
    return "\n".join(lines) + "\n"


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh, empty set-up cache for the test (disk and memory): the folder of its entries."""
    from fmu_catenary import setup_cache
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.delenv("MODALCAT_SETUP_CACHE", raising=False)
    setup_cache.clear_memory()
    yield tmp_path / "cache" / "modalcat" / "setup"
    setup_cache.clear_memory()


@pytest.fixture
def short_catenary_file(tmp_path):
    return write_toml(tmp_path / "short.toml", short_catenary_dict())


def en_scenario(speed):
    from cosim.inputs.scenario import load_scenario
    return load_scenario(ROOT / "scenarios" / f"en50318_2002_{speed}.toml")


@pytest.fixture(scope="session")
def en_monolithic():
    """{speed: (figures, acceptance)} of the monolithic reference for the shipped EN scenarios."""
    from cosim.run.monolithic import run_monolithic
    from cosim.assess.evaluate import evaluate
    return {speed: evaluate(run_monolithic(en_scenario(speed)), en_scenario(speed))
            for speed in (250, 300)}


@pytest.fixture(scope="session")
def en_cosim_250():
    """(figures, acceptance) of ``modalcat run`` (through the FMUs, the scenario's own master) on
    the shipped EN 50318:2002 scenario at 250 km/h."""
    from cosim.fmus.build import cached_fmus
    from cosim.run.cosimulation import run_scenario_cosim
    from cosim.assess.evaluate import evaluate
    return evaluate(run_scenario_cosim(en_scenario(250), cached_fmus()), en_scenario(250))


def pantograph_static_law(params: dict) -> tuple[float, float]:
    """(F0 [N], k [N/m]) of the built-in pantograph with these overrides, from its core: static
    seats against a rigid wire at 0 and 1 cm (the law F = F0 - k w is linear while in contact)."""
    from fmu_pantograph import LumpedPantograph, load_pantograph
    core = LumpedPantograph(load_pantograph(None).replace(**params))
    f0 = core.set_static(0.0, 50e3)
    return f0, (f0 - core.set_static(0.01, 50e3)) / 0.01
