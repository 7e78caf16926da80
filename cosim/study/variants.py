"""Studies: many variants of one scenario (grids, one-at-a-time sensitivity, Monte Carlo
contact-wire geometry), run on Dask, assessed against EN 50318 ranges or an EN 50367 / TSI ENE
criteria set (cosim/criteria/).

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


def _number(file, key, value, *, integer=False, positive=False, nonnegative=False):
    ok = isinstance(value, int if integer else (int, float)) and not isinstance(value, bool)
    if not ok or not math.isfinite(value):
        raise InputError.at(file, key, value, "must be " + ("an integer" if integer else "a finite number"))
    if positive and value <= 0:
        raise InputError.at(file, key, value, "must be > 0")
    if nonnegative and value < 0:
        raise InputError.at(file, key, value, "must be >= 0")
    return value


def _values(file: str, where: str, t: dict) -> list:
    """The values of one [[vary]]: ``values`` or start/stop/step (stop included)."""
    if "values" in t:
        if set(t) & {"start", "stop", "step"}:
            raise InputError.at(file, where + ".values", t["values"], "give values or start/stop/step, not both")
        vals = t["values"]
        if not isinstance(vals, list) or not vals:
            raise InputError.at(file, where + ".values", vals, "must be a non-empty list")
        return vals
    for k in ("start", "stop", "step"):
        if k not in t:
            raise InputError.at(file, where + "." + k, reason="missing (give values or start, stop, step)")
    start, stop = (_number(file, f"{where}.{k}", t[k]) for k in ("start", "stop"))
    step = _number(file, where + ".step", t["step"], positive=True)
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    if n < 1 or n > MAX_VARIANTS:
        raise InputError.at(file, where + ".stop", stop, f"gives {n} values")
    integer = all(isinstance(t[k], int) for k in ("start", "stop", "step"))
    return [start + i * step if integer else float(start + i * step) for i in range(n)]


def _profile_offsets(file: str, csv_path: Path, dropper_x) -> list:
    """Measured height profile (CSV: x [m], height [mm]; an optional header line, # comments)
    interpolated at the droppers -> offsets [m]."""
    import numpy as np
    key = "monte_carlo.height_profile_csv"
    try:
        lines = [ln for ln in csv_path.read_text(encoding="utf-8").splitlines()
                 if ln.strip() and not ln.lstrip().startswith("#")]
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError.at(file, key, str(csv_path), f"cannot read: {exc}") from None
    rows = []
    for n, ln in enumerate(lines):
        try:
            rows.append([float(c) for c in ln.split(",")])
        except ValueError:
            if n == 0:
                continue                      # header
            raise InputError.at(file, key, str(csv_path), f"line {ln!r} is not two numbers") from None
    data = np.array(rows, dtype=float) if rows else np.zeros((0, 2))
    if data.ndim != 2 or data.shape[1] != 2 or len(data) < 2 or not np.all(np.isfinite(data)):
        raise InputError.at(file, key, str(csv_path),
                            "needs two finite columns x [m], height [mm] and at least 2 rows")
    x, h = data[:, 0], data[:, 1]
    if np.any(np.diff(x) <= 0):
        raise InputError.at(file, key, str(csv_path), "x must increase")
    dx = np.asarray(dropper_x, dtype=float)
    if dx.min() < x[0] or dx.max() > x[-1]:
        raise InputError.at(file, key, str(csv_path),
                            f"covers x = {x[0]:g}..{x[-1]:g} m, the droppers {dx.min():g}..{dx.max():g} m")
    return [float(v) for v in np.interp(dx, x, h) / 1000.0]


def load_study(path, *, monolithic: bool | None = None, out_dir=None) -> Study:
    """Read a study file and build (and check) every variant; raise InputError on bad input."""
    import numpy as np
    from fmu_catenary import CatenaryInputError
    from fmu_pantograph import PantographInputError
    from fmu_catenary.line import extent
    from cosim.run.results import n_steps_for
    from cosim.run.checks import check_scenario
    from cosim.inputs.scenario import load_scenario

    path = Path(path).expanduser().resolve()
    file = str(path)
    data = read_toml(path, "study file")
    for k, v in data.items():
        if k not in _STUDY_TABLES:
            raise InputError.at(file, k, v, "unknown table (allowed: " + ", ".join(_STUDY_TABLES) + ")")
    st = data.get("study")
    if not isinstance(st, dict) or "scenario" not in st:
        raise InputError.at(file, "study.scenario", reason="missing (the base scenario file)")
    for k, v in st.items():
        if k not in _STUDY_KEYS:
            raise InputError.at(file, "study." + k, v, "unknown key (allowed: " + ", ".join(_STUDY_KEYS) + ")")
    mode = st.get("mode", "grid")
    if mode not in MODES:
        raise InputError.at(file, "study.mode", mode, "must be one of " + ", ".join(MODES))
    mono = bool(st.get("monolithic", False)) if monolithic is None else monolithic
    base_path = (path.parent / st["scenario"]).resolve()
    load_scenario(base_path)                    # the base itself must be valid
    base, base_cat, cat_path = base_tables(base_path)   # variants are written elsewhere
    if "acceptance" in data:
        base["acceptance"] = data["acceptance"]

    vary = data.get("vary", [])
    if not isinstance(vary, list) or not all(isinstance(t, dict) for t in vary):
        raise InputError.at(file, "vary", vary, "must be an array of tables [[vary]]")
    axes = []
    for i, t in enumerate(vary):
        where = f"vary[{i + 1}]"
        for k, v in t.items():
            if k not in _VARY_KEYS:
                raise InputError.at(file, f"{where}.{k}", v, "unknown key (allowed: " + ", ".join(_VARY_KEYS) + ")")
        keys = t.get("key")
        keys = [keys] if isinstance(keys, str) else keys
        if not keys or not all(isinstance(k, str) and k for k in keys):
            raise InputError.at(file, where + ".key", t.get("key"), "must be a dotted key or a list of them")
        axes.append((" + ".join(keys), keys, _values(file, where, t), where))

    mc = data.get("monte_carlo")
    if mc is not None:
        for k, v in mc.items():
            if k not in _MC_KEYS:
                raise InputError.at(file, "monte_carlo." + k, v, "unknown key (allowed: " + ", ".join(_MC_KEYS) + ")")
        if ("height_sigma_mm" in mc) == ("height_profile_csv" in mc):
            raise InputError.at(file, "monte_carlo", mc, "give height_sigma_mm or height_profile_csv")
        if "height_sigma_mm" in mc:
            mc = {"samples": _number(file, "monte_carlo.samples", mc.get("samples", 1), integer=True, positive=True),
                  "seed": _number(file, "monte_carlo.seed", mc.get("seed", 0), integer=True, nonnegative=True),
                  "height_sigma_mm": _number(file, "monte_carlo.height_sigma_mm", mc["height_sigma_mm"], nonnegative=True)}
        else:
            csv_path = (path.parent / str(mc["height_profile_csv"])).resolve()
            mc = {"samples": 1, "seed": None, "height_profile_csv": str(csv_path)}

    # the cases: (values per axis, sample)
    if mode == "grid":
        points = [dict(zip([a[0] for a in axes], combo)) for combo in itertools.product(*[a[2] for a in axes])]
    else:
        points = [{}] + [{a[0]: v} for a in axes for v in a[2]]
    samples = range(mc["samples"]) if mc else [None]
    if len(points) * len(samples) > MAX_VARIANTS:
        raise InputError.at(file, "vary", len(points) * len(samples), f"more than {MAX_VARIANTS} variants")

    out = Path(out_dir) if out_dir else Path((data.get("output") or {}).get("dir", f"results/{path.stem}"))
    variants = []
    with tempfile.TemporaryDirectory(prefix="modalcat_study_check_") as tmp:
        for point, sample in itertools.product(points, samples):
            scen, cat = json.loads(json.dumps(base)), json.loads(json.dumps(base_cat))
            custom_cat = cat_path is not None
            axis_of = {a[0]: a for a in axes}
            for col, value in point.items():
                _, keys, _, where = axis_of[col]
                for key in keys:
                    custom_cat |= set_path(file, where + ".key", scen, cat, key, value)
            if mc:
                dropper_x = [i * cat["section"]["span_length_m"] + x for i in range(cat["section"]["n_spans"])
                             for x in cat["droppers"]["positions_m"]]
                if "height_profile_csv" in mc:
                    offsets = _profile_offsets(file, Path(mc["height_profile_csv"]), dropper_x)
                else:
                    rng = np.random.default_rng([mc["seed"], sample])
                    offsets = [float(v) for v in rng.normal(0.0, mc["height_sigma_mm"] * 1e-3, len(dropper_x))]
                cat["droppers"]["height_offsets_m"] = offsets
                custom_cat = True
            if custom_cat:
                scen["catenary"] = {"file": "catenary.toml"}
            cat_text = toml_dumps(cat) if custom_cat else None
            scen.pop("output", None)
            h = hashlib.sha256((toml_dumps(scen) + (cat_text or "") + str(mono)).encode()).hexdigest()[:10]
            vid = f"{len(variants):04d}-{h}"
            # `modalcat run` on the variant's file writes beside it
            scen["output"] = {"dir": str(out.resolve() / "variants" / vid / "run")}
            scen_text = toml_dumps(scen)
            vdir = Path(tmp) / vid
            vdir.mkdir()
            (vdir / "scenario.toml").write_text(scen_text)
            if cat_text:
                (vdir / "catenary.toml").write_text(cat_text)
            try:
                scenario = load_scenario(vdir / "scenario.toml")
                steps = n_steps_for(scenario, extent(check_scenario(scenario))[1])
            except (InputError, CatenaryInputError, PantographInputError) as exc:
                msg = str(exc).replace(str(vdir) + os.sep, "")
                raise InputError(f"{file}: variant {point or 'base'}"
                                 f"{'' if sample is None else f' sample {sample}'}: {msg}") from None
            variants.append(Variant(index=len(variants), id=vid, values=point, sample=sample,
                                    seed=mc.get("seed") if mc else None, scenario_toml=scen_text,
                                    catenary_toml=cat_text, monolithic=mono, steps=steps))
    acc = base.get("acceptance") or {}
    return Study(path=path, name=str(st.get("name", path.stem)), scenario=base_path, mode=mode,
                 keys=[a[0] for a in axes], monte_carlo=mc, standard=acc.get("standard"),
                 out_dir=out, variants=variants)

