"""Studies: many variants of one scenario (grids, one-at-a-time sensitivity, Monte Carlo
contact-wire geometry), run on Dask, assessed against EN 50318 ranges or an EN 50367 / TSI ENE
criteria set (cosim/assess/data/).

A study file (TOML; paths relative to it; unknown keys are an error)::

    [study]
    scenario = "../scenarios/en50318_2002_250.toml"   # base scenario (required)
    mode = "grid"            # "grid": every combination of the [[vary]] values;
                             # "one-at-a-time": the base, then each [[vary]] alone
    monolithic = false       # step the cores directly instead of the FMUs (--monolithic too)

    [acceptance]             # optional: replaces the base scenario's [acceptance] table
    standard = "TSI ENE AC"

    [[vary]]                 # any number
    key = "simulation.speed_kmh"     # dotted scenario key, or a list of keys varied together
    values = [200, 250, 300]         # or start = 200, stop = 320, step = 10 (stop included)

    [monte_carlo]            # optional: contact-wire height errors at the droppers
    samples = 20             # per grid point
    seed = 1                 # sample s uses numpy.random.default_rng([seed, s])
    height_sigma_mm = 10.0   # Gaussian sigma of the height at every dropper [mm]
    # height_profile_csv = "profile.csv"  # instead: a measured profile, columns x [m] and
    #                                     # height [mm] (relative to the nominal height),
    #                                     # interpolated at the droppers; one sample, no seed

    [output]
    dir = "results/NAME"     # default results/<study file stem>, relative to the working dir

Keys: the dotted keys of :mod:`cosim.inputs.overrides` (``simulation.speed_kmh``,
``pantograph.N.params.X``, ``catenary.TABLE.KEY``, ...).  The height errors go to
the catenary's ``droppers.height_offsets_m`` (the dead-load initialisation then finds the dropper
lengths that give that profile).

Every variant becomes a scenario file of its own, ``DIR/variants/<id>/scenario.toml`` (with
``catenary.toml`` when the catenary differs from the built-in one): ``modalcat run`` on it gives
the figures of its row.  A finished variant is kept as ``DIR/variants/<id>/result.json`` (written
atomically), so a rerun of an interrupted study runs only what is missing; a failed variant is
run again.  Results: ``study.csv``, ``study.json``, ``study.png`` in DIR (formats:
docs/studies.md).
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from fmu_catenary.textfile import read_text

from cosim.errors import InputError
from cosim.inputs.overrides import base_tables, read_toml, set_path
from cosim.inputs.tomlwrite import toml_dumps


_STUDY_TABLES = ("study", "acceptance", "vary", "monte_carlo", "output")


_STUDY_KEYS = ("scenario", "mode", "monolithic", "name")


_VARY_KEYS = ("key", "values", "start", "stop", "step")


_MC_KEYS = ("samples", "seed", "height_sigma_mm", "height_profile_csv")


MODES = ("grid", "one-at-a-time")


MAX_VARIANTS = 100_000


@dataclass(frozen=True)
class Variant:
    """One case of a study. ``values``: varied key -> value; ``sample``/``seed``: Monte Carlo
    sample index and study seed (None without Monte Carlo); the TOML texts are what runs."""
    index: int
    id: str
    values: dict
    sample: int | None
    seed: int | None
    scenario_toml: str
    catenary_toml: str | None
    monolithic: bool
    steps: int = 0        # macro steps it runs (what it costs, to schedule the longest first)

    def spec(self) -> dict:
        return {"id": self.id, "scenario_toml": self.scenario_toml,
                "catenary_toml": self.catenary_toml, "monolithic": self.monolithic}


@dataclass(frozen=True)
class Study:
    path: Path
    name: str
    scenario: Path
    mode: str
    keys: list            # column names of the varied keys (linked keys joined by " + ")
    monte_carlo: dict | None
    standard: str | None
    out_dir: Path
    variants: list = field(default_factory=list)

    @property
    def kind(self) -> str:
        """"speed_sweep" (only the speed varies), "monte_carlo" or "parameters"."""
        if self.monte_carlo:
            return "monte_carlo"
        if self.keys == ["simulation.speed_kmh"]:
            return "speed_sweep"
        return "parameters"


def _allowed(file: str, where: str, table, allowed) -> dict:
    """``table`` as a dict of only ``allowed`` keys, else InputError."""
    if not isinstance(table, dict):
        raise InputError.at(file, where, table, "must be a table")
    for k, v in table.items():
        if k not in allowed:
            raise InputError.at(file, f"{where}.{k}", v, "unknown key (allowed: " + ", ".join(allowed) + ")")
    return table


def _string(file: str, key: str, value) -> str:
    if not isinstance(value, str) or not value.strip():
        raise InputError.at(file, key, value, "must be a non-empty string")
    return value


def _number(file, key, value, *, integer=False, positive=False, nonnegative=False):
    ok = isinstance(value, int if integer else (int, float)) and not isinstance(value, bool)
    try:
        ok = ok and math.isfinite(float(value))
    except OverflowError:                 # an integer beyond the float range
        ok = False
    if not ok:
        raise InputError.at(file, key, value, "must be " + ("an integer" if integer else "a finite number"))
    if positive and value <= 0:
        raise InputError.at(file, key, value, "must be > 0")
    if nonnegative and value < 0:
        raise InputError.at(file, key, value, "must be >= 0")
    return value


def _scalar(value) -> bool:
    """A value a variant may set: a finite number, a boolean or a string."""
    if isinstance(value, float):
        return math.isfinite(value)
    return isinstance(value, (bool, int, str))


def _values(file: str, where: str, t: dict) -> list:
    """The values of one [[vary]]: ``values`` (numbers, booleans, strings or flat lists of them)
    or start/stop/step (stop included), at most MAX_VARIANTS of them."""
    if "values" in t:
        if set(t) & {"start", "stop", "step"}:
            raise InputError.at(file, where + ".values", t["values"], "give values or start/stop/step, not both")
        vals = t["values"]
        if not isinstance(vals, list) or not vals:
            raise InputError.at(file, where + ".values", vals, "must be a non-empty list")
        for v in vals:
            if not (_scalar(v) or isinstance(v, list) and all(_scalar(x) for x in v)):
                raise InputError.at(file, where + ".values", v, "must be a finite number, a boolean, "
                                    "a string or a list of them")
        return vals
    for k in ("start", "stop", "step"):
        if k not in t:
            raise InputError.at(file, where + "." + k, reason="missing (give values or start, stop, step)")
    start, stop = (_number(file, f"{where}.{k}", t[k]) for k in ("start", "stop"))
    step = _number(file, where + ".step", t["step"], positive=True)
    span = (float(stop) - float(start)) / float(step)
    if not -1e-9 <= span < MAX_VARIANTS:        # also an overflow to inf: counted, not built
        raise InputError.at(file, where + ".stop", stop, "gives no values" if span < 0 else
                            f"gives more than {MAX_VARIANTS} values")
    n = int(math.floor(span + 1e-9)) + 1
    integer = all(isinstance(t[k], int) for k in ("start", "stop", "step"))
    return [start + i * step if integer else float(start + i * step) for i in range(n)]


def _axes(file: str, vary) -> list:
    """The [[vary]] tables -> [(column, keys, values, where)]."""
    if not isinstance(vary, list) or not all(isinstance(t, dict) for t in vary):
        raise InputError.at(file, "vary", vary, "must be an array of tables [[vary]]")
    axes = []
    for i, t in enumerate(vary):
        where = f"vary[{i + 1}]"
        _allowed(file, where, t, _VARY_KEYS)
        keys = t.get("key")
        keys = [keys] if isinstance(keys, str) else keys
        if not isinstance(keys, list) or not keys or not all(isinstance(k, str) and k for k in keys):
            raise InputError.at(file, where + ".key", t.get("key"), "must be a dotted key or a list of them")
        axes.append((" + ".join(keys), keys, _values(file, where, t), where))
    return axes


def _points(file: str, mode: str, axes: list, samples: int) -> list:
    """The cases, as {column: value} dicts: counted first, built only within MAX_VARIANTS."""
    sizes = [len(a[2]) for a in axes]
    n = math.prod(sizes) if mode == "grid" else 1 + sum(sizes)
    if n * samples > MAX_VARIANTS:
        raise InputError.at(file, "vary", n * samples, f"more than {MAX_VARIANTS} variants")
    if mode == "grid":
        return [dict(zip([a[0] for a in axes], combo)) for combo in itertools.product(*[a[2] for a in axes])]
    return [{}] + [{a[0]: v} for a in axes for v in a[2]]


def _monte_carlo(file: str, path: Path, mc, line: bool) -> dict | None:
    """The checked [monte_carlo] table (None without one)."""
    if mc is None:
        return None
    _allowed(file, "monte_carlo", mc, _MC_KEYS)
    if line:
        raise InputError.at(file, "monte_carlo", mc, "the base scenario's catenary file is a line "
                            "(several tension sections): Monte Carlo height errors are for one "
                            "catenary section")
    if ("height_sigma_mm" in mc) == ("height_profile_csv" in mc):
        raise InputError.at(file, "monte_carlo", mc, "give height_sigma_mm or height_profile_csv")
    if "height_sigma_mm" in mc:
        return {"samples": _number(file, "monte_carlo.samples", mc.get("samples", 1), integer=True, positive=True),
                "seed": _number(file, "monte_carlo.seed", mc.get("seed", 0), integer=True, nonnegative=True),
                "height_sigma_mm": _number(file, "monte_carlo.height_sigma_mm", mc["height_sigma_mm"], nonnegative=True)}
    csv = _string(file, "monte_carlo.height_profile_csv", mc["height_profile_csv"])
    return {"samples": 1, "seed": None, "height_profile_csv": str(_resolve(file, "monte_carlo.height_profile_csv",
                                                                             path.parent, csv))}


def _read_profile(csv_path: Path):
    """Measured height profile (CSV: x [m], height [mm]; an optional header line, # comments)
    -> (x [m], height [mm]) arrays; InputError naming the CSV file and line."""
    import numpy as np
    text = read_text(csv_path, "height profile CSV", InputError)
    rows, first = [], True
    for n, ln in enumerate(text.splitlines(), start=1):
        if not ln.strip() or ln.lstrip().startswith("#"):
            continue
        cells = ln.split(",")
        try:
            row = [float(c) for c in cells]
        except ValueError:
            row = None
        if row is None and first:
            first = False
            continue                          # the header
        first = False
        if row is None or len(row) != 2 or not all(map(math.isfinite, row)):
            raise InputError.at(str(csv_path), f"line {n}", ln.strip(), "must be two finite numbers "
                                "x [m], height [mm]")
        rows.append(row)
    data = np.array(rows, dtype=float).reshape(-1, 2)
    if len(data) < 2:
        raise InputError.at(str(csv_path), reason="needs at least 2 rows x [m], height [mm]")
    if np.any(np.diff(data[:, 0]) <= 0):
        raise InputError.at(str(csv_path), reason="x must increase from row to row")
    return data[:, 0], data[:, 1]


def _profile_offsets(file: str, profile, dropper_x) -> list:
    """The measured profile interpolated at the droppers -> offsets [m]."""
    import numpy as np
    x, h = profile
    dx = np.asarray(dropper_x, dtype=float)
    if dx.min() < x[0] or dx.max() > x[-1]:
        raise InputError.at(file, "monte_carlo.height_profile_csv", "",
                            f"covers x = {x[0]:g}..{x[-1]:g} m, the droppers {dx.min():g}..{dx.max():g} m")
    return [float(v) for v in np.interp(dx, x, h) / 1000.0]


def _resolve(file: str, key: str, folder: Path, value: str) -> Path:
    try:
        return (folder / Path(value).expanduser()).resolve()
    except (OSError, RuntimeError, ValueError) as exc:   # a NUL byte, an unknown ~user, a loop
        raise InputError.at(file, key, value, f"not a usable path: {exc}") from None


def _base(file: str, path: Path, st: dict, data: dict):
    """The base scenario (checked; its raw tables to edit, [acceptance] replaced) and its
    catenary: (scenario path, scenario dict, catenary path or None, catenary dict)."""
    from cosim.inputs.scenario import load_scenario

    base_path = _resolve(file, "study.scenario", path.parent, _string(file, "study.scenario", st["scenario"]))
    load_scenario(base_path)                    # the base itself must be valid
    base, base_cat, cat_path = base_tables(base_path)   # variants are written elsewhere
    if "acceptance" in data:              # checked with each variant
        if not isinstance(data["acceptance"], dict):
            raise InputError.at(file, "acceptance", data["acceptance"], "must be a table")
        base["acceptance"] = data["acceptance"]
    return base_path, base, cat_path, base_cat


def _variant_id(index: int, scen: dict, cat_text: str | None, mono: bool) -> str:
    """``NNNN-<hash>``: the index and a hash of what the variant runs."""
    h = hashlib.sha256((toml_dumps(scen) + (cat_text or "") + str(mono)).encode()).hexdigest()[:10]
    return f"{index:04d}-{h}"


def _variant(file, index, point, sample, axes, base, base_cat, cat_path, mc, profile, mono, out, tmp):
    """Variant ``index`` (a grid point, a Monte Carlo sample), written and checked in ``tmp``
    as `modalcat run` would read it; InputError naming the variant otherwise."""
    import numpy as np
    from fmu_catenary import CatenaryInputError, catenary_from_dict
    from fmu_catenary.line import extent
    from fmu_pantograph import PantographInputError
    from cosim.inputs.scenario import load_scenario
    from cosim.run.checks import check_scenario
    from cosim.run.results import n_steps_for

    scen, cat = json.loads(json.dumps(base)), json.loads(json.dumps(base_cat))
    custom_cat = cat_path is not None
    axis_of = {a[0]: a for a in axes}
    for col, value in point.items():
        _, keys, _, where = axis_of[col]
        for key in keys:
            custom_cat |= set_path(file, where + ".key", scen, cat, key, value)
    vdir = None
    try:
        if mc:
            dropper_x = catenary_from_dict(cat, "catenary.toml").dropper_x
            if profile is not None:
                offsets = _profile_offsets(file, profile, dropper_x)
            else:
                rng = np.random.default_rng([mc["seed"], sample])
                offsets = [float(v) for v in rng.normal(0.0, mc["height_sigma_mm"] * 1e-3, len(dropper_x))]
            cat["droppers"]["height_offsets_m"] = offsets
            custom_cat = True
        if custom_cat:
            scen["catenary"] = {"file": "catenary.toml"}
        cat_text = toml_dumps(cat) if custom_cat else None
        scen.pop("output", None)
        vid = _variant_id(index, scen, cat_text, mono)
        # `modalcat run` on the variant's file writes beside it
        scen["output"] = {"dir": str(out.resolve() / "variants" / vid / "run")}
        scen_text = toml_dumps(scen)
        vdir = Path(tmp) / vid
        vdir.mkdir()
        (vdir / "scenario.toml").write_text(scen_text)
        if cat_text:
            (vdir / "catenary.toml").write_text(cat_text)
        scenario = load_scenario(vdir / "scenario.toml")
        steps = n_steps_for(scenario, extent(check_scenario(scenario))[1])
    except (InputError, CatenaryInputError, PantographInputError) as exc:
        msg = str(exc).replace(str(vdir) + os.sep, "") if vdir else str(exc)
        raise InputError(f"{file}: variant {point or 'base'}"
                         f"{'' if sample is None else f' sample {sample}'}: {msg}") from None
    return Variant(index=index, id=vid, values=point, sample=sample,
                   seed=mc.get("seed") if mc else None, scenario_toml=scen_text,
                   catenary_toml=cat_text, monolithic=mono, steps=steps)


def _study_table(file: str, data: dict, monolithic: bool | None):
    """The checked [study] table -> (table, mode, monolithic)."""
    for k, v in data.items():
        if k not in _STUDY_TABLES:
            raise InputError.at(file, k, v, "unknown table (allowed: " + ", ".join(_STUDY_TABLES) + ")")
    st = data.get("study")
    if not isinstance(st, dict) or "scenario" not in st:
        raise InputError.at(file, "study.scenario", reason="missing (the base scenario file)")
    _allowed(file, "study", st, _STUDY_KEYS)
    mode = st.get("mode", "grid")
    if mode not in MODES:
        raise InputError.at(file, "study.mode", mode, "must be one of " + ", ".join(MODES))
    mono = st.get("monolithic", False)
    if not isinstance(mono, bool):
        raise InputError.at(file, "study.monolithic", mono, "must be true or false")
    if "name" in st:
        _string(file, "study.name", st["name"])
    return st, mode, mono if monolithic is None else monolithic


def _out_dir(file: str, data: dict, path: Path, out_dir) -> Path:
    if out_dir:
        return Path(out_dir)
    table = _allowed(file, "output", data.get("output", {}), ("dir",))
    return Path(_string(file, "output.dir", table.get("dir", f"results/{path.stem}")))


def load_study(path, *, monolithic: bool | None = None, out_dir=None) -> Study:
    """Read a study file and build (and check) every variant; raise InputError on bad input.
    Every file is read within the bounds of fmu_catenary.textfile; the number of variants is
    counted before any is built."""
    from fmu_catenary.line import is_line
    path = Path(path).expanduser().resolve()
    file = str(path)
    data = read_toml(path, "study file")
    st, mode, mono = _study_table(file, data, monolithic)
    out = _out_dir(file, data, path, out_dir)
    base_path, base, cat_path, base_cat = _base(file, path, st, data)
    axes = _axes(file, data.get("vary", []))
    mc = _monte_carlo(file, path, data.get("monte_carlo"), is_line(base_cat))
    points = _points(file, mode, axes, mc["samples"] if mc else 1)
    profile = _read_profile(Path(mc["height_profile_csv"])) if mc and mc.get("height_profile_csv") else None
    samples = range(mc["samples"]) if mc else [None]
    with tempfile.TemporaryDirectory(prefix="modalcat_study_check_") as tmp:
        variants = [_variant(file, i, point, sample, axes, base, base_cat, cat_path, mc, profile,
                             mono, out, tmp)
                    for i, (point, sample) in enumerate(itertools.product(points, samples))]
    acc = base.get("acceptance") or {}
    return Study(path=path, name=str(st.get("name", path.stem)), scenario=base_path, mode=mode,
                 keys=[a[0] for a in axes], monte_carlo=mc, standard=acc.get("standard"),
                 out_dir=out, variants=variants)
