"""Scenario files: what to simulate, how, and what to report.

A scenario is a TOML file, read with :mod:`tomllib` and validated once, here, into frozen
dataclasses.  Every problem raises :class:`cosim.errors.InputError` whose one-line message names the
file, the dotted key and the offending value.  Unknown tables and keys are errors, not ignored.
No FMI here; the variable names come from the FMUs' contract modules.

File format (all keys; units in the key names)::

    [simulation]
    speed_kmh    = 250.0        # required, > 0            train speed [km/h]
    macro_step_s = 0.5e-3       # default 0.5e-3, 1e-7..1  co-simulation communication step [s]
    f_cutoff_hz  = 60.0         # default 60, > 0          highest catenary mode kept [Hz]
    duration_s   = 2.0          # optional, > 0            default: until the first pantograph
                                #                          reaches the end of the section (a longer
                                #                          duration is refused)
    master       = "jacobi"     # "jacobi" | "gauss-seidel"
    contact      = "pantograph" # where the penalty contact law is solved: "pantograph" (each
                                # pantograph FMU against the wire height w_k, or the master for a
                                # force_in FMU) or "catenary" (the catenary FMU, against every
                                # wire reached: exact in overlaps; docs/lines.md)

    [catenary]                  # optional table
    file = "my_catenary.toml"   # relative to the scenario file; omit the table (or write
                                # "builtin") for the built-in EN 50318:2002 catenary

    [[pantograph]]              # 1 to 4 tables; numbered from 1 in error messages
    name = "P1"                 # default "P<k>"; unique; letters, digits, _ . -
    fmu  = "builtin"            # "builtin" or a path to an FMU, relative to the scenario file
    x0_m = 0.0                  # start position along the section [m]
    [pantograph.params]         # overrides of the built-in pantograph parameters (SI units):
    F_static = 120.0            # m1 k1 c1 m2 k2 c2 m3 k3 c3 F_static c_aero contact_stiffness
    [pantograph.mapping]        # only for third-party FMUs (see below)

    [analysis]                  # statistics window and filter
    start_m = 240.0             # [m] section coordinate where the window starts
    end_m = 360.0               # [m] where it ends, > start_m
    lowpass_hz = 20.0           # [Hz] low-pass of the contact force before the statistics, > 0

    [acceptance]                # optional table
    standard = "EN 50318:2002"  # compare with the ranges of this standard, or assess with a
                                # criteria set of cosim/assess/data/ ("TSI ENE AC", ...)
    steady_arm_free_space_mm = 120.0  # criteria sets only: overrides of the set's [parameters]

    [output]
    dir = "results/NAME"        # relative to the current working directory

Third-party pantograph FMUs (``fmu`` a path) describe their variables in ``[pantograph.mapping]``:

- ``mode = "force_in"``: the FMU takes the contact force and returns the head displacement;
  ``force`` names its force *input*, ``displacement`` its head-displacement *output*.
- ``mode = "displacement_in"``: the FMU takes the wire height and returns the force;
  ``displacement`` names its wire-height *input*, ``force`` its contact-force *output*.
- ``position`` (optional): name of an FMU output giving x [m]; otherwise x = x0_m + v·t.  The
  master checks it against x0_m + v·t after every step (more than 1 mm off is an error).
- ``speed`` (optional): name of the FMU's speed parameter [km/h], set to ``speed_kmh``.
- ``x0`` (optional): name of the FMU's start-position parameter [m], set to ``x0_m``.
- ``parameters`` (optional table): FMU variable name → value, set before initialisation.

Only the shape of the mapping is checked here; whether the variables exist with the right
causality is checked against the FMU's modelDescription by the FMU loader.  An ``fmu`` path without
a mapping means an FMU following the ``LumpedPantograph.fmu`` contract (fmu_pantograph/contract.py); ``params``
overrides apply to it as to the built-in one.  ``params`` together with ``mapping`` is an error
(third-party parameters go in ``mapping.parameters``).

Choices made here (documented defaults):

- ``[analysis]`` missing (or its ``start_m``/``end_m`` missing) with the built-in catenary: the
  window is 240–360 m, spans 5–6 of the 10-span 0–600 m EN 50318:2002 section (docs/architecture.md §3), and
  ``lowpass_hz`` 20.  With a ``[catenary] file`` the window must be given: that default is only
  meaningful for the built-in section.
- ``[output] dir`` missing: ``results/<scenario file stem>``.  Output directories, given or default,
  are relative to the current working directory of the run (not to the scenario file), so that
  the shipped ``scenarios/*.toml`` write into the git-ignored ``results/`` of the checkout.
- ``[acceptance] standard = "EN 50318:2002"`` requires one pantograph and a speed of 250 or 300 km/h:
  the standard's reference ranges exist only for that case.  A criteria set of
  :mod:`cosim.assess.criteria` (EN 50367 / TSI ENE: ``"TSI ENE AC"``, ``"TSI ENE DC 3kV"``) applies at
  any speed and to every pantograph; the other keys of ``[acceptance]`` override the set's
  ``[parameters]`` (numbers).
- Every pantograph must start at or before ``analysis.start_m`` (otherwise its statistics would
  cover only part of the window), and when ``duration_s`` is given every pantograph must reach
  ``analysis.end_m`` within it (x0_m + v·duration_s ≥ end_m).

Checks that need the catenary (speed below the wave speed, window inside the section) cannot be
made here; the caller makes them once the catenary is loaded, with :func:`check_against_catenary`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fmu_catenary.contract import DEFAULT_F_CUTOFF_HZ, N_MAX
from fmu_catenary.textfile import read_toml
from fmu_pantograph.contract import DEFAULT_CONTACT_STIFFNESS, OVERRIDABLE

from cosim.errors import InputError
from cosim.inputs.defaults import DEFAULT_ANALYSIS_END_M, DEFAULT_ANALYSIS_START_M, DEFAULT_LOWPASS_HZ
from cosim.assess.criteria import case_error, criteria_sets

__all__ = [
    "Simulation", "Pantograph", "Analysis", "Acceptance", "Output", "Scenario",
    "load_scenario", "check_against_catenary",
    "PANTOGRAPH_PARAM_KEYS", "MASTERS", "CONTACT_SIDES", "MAPPING_MODES",
    "DEFAULT_ANALYSIS_START_M", "DEFAULT_ANALYSIS_END_M", "DEFAULT_LOWPASS_HZ", "MAX_PANTOGRAPHS",
    "MACRO_STEP_BOUNDS_S",
]

MAX_PANTOGRAPHS = N_MAX
MASTERS = ("jacobi", "gauss-seidel")
#: Where the contact law is solved ([simulation] contact).
CONTACT_SIDES = ("pantograph", "catenary")
MAPPING_MODES = ("force_in", "displacement_in")
#: Overridable parameters of the built-in pantograph (SI units).  Masses, stiffnesses and dampings
#: must be >= 0 (m1 and contact_stiffness > 0); the pantograph core makes the full check.
PANTOGRAPH_PARAM_KEYS = OVERRIDABLE
_NONNEGATIVE_PARAMS = ("m2", "m3", "k1", "k2", "k3", "c1", "c2", "c3")
_POSITIVE_PARAMS = ("m1", "contact_stiffness")
DEFAULT_MACRO_STEP_S = 0.5e-3
#: Accepted macro steps [s], the step bounds the FMUs accept (finer steps resolve nothing the
#: modes below any affordable cutoff carry; coarser ones miss the dropper spacing at speed).
MACRO_STEP_BOUNDS_S = (1e-7, 1.0)
#: Plausible physics (docs/robustness.md, "Input limits"): above these a value is refused before
#: any work (the memory estimate then refuses what the machine cannot hold).
MAX_F_CUTOFF_HZ = 1e4
MAX_CONTACT_STIFFNESS = 1e9     # [N/m]; 50 kN/m is usual
BUILTIN = "builtin"
_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")

_TOP_KEYS = ("simulation", "catenary", "pantograph", "analysis", "acceptance", "output")
_SIMULATION_KEYS = ("speed_kmh", "macro_step_s", "f_cutoff_hz", "duration_s", "master", "contact")
_CATENARY_KEYS = ("file",)
_PANTOGRAPH_KEYS = ("name", "fmu", "x0_m", "params", "mapping")
_MAPPING_KEYS = ("mode", "force", "displacement", "position", "speed", "x0", "parameters")
_ANALYSIS_KEYS = ("start_m", "end_m", "lowpass_hz")
_ACCEPTANCE_KEYS = ("standard",)
_OUTPUT_KEYS = ("dir",)


# --------------------------------------------------------------------------- dataclasses

@dataclass(frozen=True)
class Simulation:
    """``[simulation]``.  ``duration_s = None``: run until the first pantograph reaches the end of
    the catenary section, nothing more (the caller computes it from the catenary).

    Note: whether ``speed_mps`` is below the catenary's wave speed cannot be checked here; the
    caller checks it (:func:`check_against_catenary`) once the catenary is loaded.
    """
    speed_kmh: float
    macro_step_s: float = DEFAULT_MACRO_STEP_S
    f_cutoff_hz: float = DEFAULT_F_CUTOFF_HZ
    duration_s: float | None = None
    master: str = "jacobi"
    contact: str = "pantograph"

    @property
    def speed_mps(self) -> float:
        """Train speed [m/s]."""
        return self.speed_kmh / 3.6


@dataclass(frozen=True)
class Pantograph:
    """One ``[[pantograph]]``.  ``fmu`` is ``"builtin"`` or an absolute path (resolved relative to
    the scenario file).  ``params`` overrides built-in parameters (keys in
    :data:`PANTOGRAPH_PARAM_KEYS`).  ``mapping`` (third-party FMUs only) is ``None`` or a dict with
    keys ``mode``, ``force``, ``displacement``, ``position`` (str or None) and ``parameters``
    (dict, possibly empty)."""
    name: str
    fmu: str = BUILTIN
    x0_m: float = 0.0
    params: dict[str, float] = field(default_factory=dict)
    mapping: dict[str, Any] | None = None

    @property
    def is_builtin(self) -> bool:
        return self.fmu == BUILTIN


@dataclass(frozen=True)
class Analysis:
    """``[analysis]``: the statistics window [start_m, end_m] (section coordinates, m) and the
    low-pass cut-off [Hz] applied to the contact force first."""
    start_m: float
    end_m: float
    lowpass_hz: float = DEFAULT_LOWPASS_HZ


@dataclass(frozen=True)
class Acceptance:
    """``[acceptance]``: ``standard`` is None (no acceptance check) or the name of a standard of
    cosim/assess/data (cosim.assess.criteria); ``parameters`` override the set's parameters."""
    standard: str | None = None
    parameters: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Output:
    """``[output]``: ``dir`` as written (default ``results/<scenario stem>``), relative to the
    current working directory of the run."""
    dir: str


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.  ``path`` is the absolute path of the scenario file;
    ``catenary_file`` an absolute path or None for the built-in EN 50318:2002 catenary."""
    path: Path
    simulation: Simulation
    catenary_file: str | None
    pantographs: list[Pantograph]
    analysis: Analysis
    acceptance: Acceptance
    output: Output

    @property
    def speed_mps(self) -> float:
        """Train speed [m/s] (the wave-speed check is the caller's, see check_against_catenary)."""
        return self.simulation.speed_mps


# --------------------------------------------------------------------------- reader helpers

_REQUIRED = object()


class _Reader:
    def __init__(self, file: str, directory: Path):
        self.file = file
        self.dir = directory

    def error(self, key: str | None, value: Any = ..., reason: str = "invalid value") -> InputError:
        if value is ...:
            return InputError.at(self.file, key, reason=reason)
        return InputError.at(self.file, key, value, reason)

    def keys(self, table: dict, allowed: tuple[str, ...], prefix: str) -> None:
        for key, value in table.items():
            if key not in allowed:
                raise self.error(prefix + key, value,
                                 "unknown key (allowed: " + ", ".join(allowed) + ")")

    def table(self, parent: dict, key: str, prefix: str, header: str) -> dict | None:
        if key not in parent:
            return None
        value = parent[key]
        if not isinstance(value, dict):
            raise self.error(prefix + key, value, f"must be a table {header}")
        return value

    def _lookup(self, table: dict, key: str, prefix: str, default: Any) -> tuple[bool, Any]:
        """(True, the value) if ``key`` is in ``table``, else (False, default); an InputError
        for a missing required key."""
        if key in table:
            return True, table[key]
        if default is _REQUIRED:
            raise self.error(prefix + key, reason="missing (required)")
        return False, default

    def number(self, table: dict, key: str, prefix: str, default: Any = _REQUIRED, *,
               positive: bool = False, nonnegative: bool = False, most: float | None = None) -> Any:
        name = prefix + key
        found, value = self._lookup(table, key, prefix, default)
        if not found:
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(name, value, "must be a number")
        try:
            number = float(value)
        except OverflowError:
            number = math.inf
        if not math.isfinite(number):
            raise self.error(name, value, "must be a finite number")
        if positive and number <= 0.0:
            raise self.error(name, value, "must be > 0")
        if nonnegative and number < 0.0:
            raise self.error(name, value, "must be >= 0")
        if most is not None and number > most:
            raise self.error(name, value, f"above the plausible {most:g} (impossible physics)")
        return number

    def string(self, table: dict, key: str, prefix: str, default: Any = _REQUIRED, *,
               choices: tuple[str, ...] | None = None) -> Any:
        name = prefix + key
        found, value = self._lookup(table, key, prefix, default)
        if not found:
            return value
        if not isinstance(value, str):
            raise self.error(name, value, "must be a string")
        if choices is not None and value not in choices:
            raise self.error(name, value, "must be one of " + ", ".join(f'"{c}"' for c in choices))
        if not value.strip():
            raise self.error(name, value, "must not be empty")
        return value

    def path(self, key: str, value: str, relative_to: Path | None) -> Path:
        """``value`` as a path (``~`` expanded; relative to ``relative_to`` unless None);
        an InputError for one the system cannot use (a NUL byte, an unknown ~user, too long)."""
        try:
            path = Path(value).expanduser()
            if relative_to is not None:
                path = (relative_to / path).resolve()
            path.exists()                 # raises for a name too long
            return path
        except (OSError, RuntimeError, ValueError) as exc:
            raise self.error(key, value, f"not a usable path: {exc}") from None

    def existing_path(self, key: str, value: str) -> str:
        path = self.path(key, value, self.dir)
        if not path.exists():
            raise self.error(key, value, f"file not found: {path}")
        return str(path)


# --------------------------------------------------------------------------- loader

def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file; raise InputError on any problem (see module doc).
    The file is read within the bounds of :mod:`fmu_catenary.textfile` (size, nesting)."""
    file = str(path)
    abs_path = Path(path).expanduser().resolve()
    data = read_toml(Path(path).expanduser(), "scenario file", InputError)

    r = _Reader(file, abs_path.parent)
    r.keys(data, _TOP_KEYS, "")

    simulation = _simulation(r, data)
    catenary_file = _catenary(r, data)
    pantographs = _pantographs(r, data)
    analysis = _analysis(r, data, simulation, catenary_file)
    acceptance = _acceptance(r, data, simulation, pantographs)
    output = _output(r, data, abs_path)

    if simulation.contact == "catenary":
        _check_catenary_contact(r, pantographs)
    for k, p in enumerate(pantographs, start=1):
        key = f"[[pantograph]][{k}].x0_m"
        if p.x0_m > analysis.start_m:
            raise r.error(key, p.x0_m, f"starts after analysis.start_m = {analysis.start_m!r}; "
                          "the pantograph would miss part of the analysis window")
        if simulation.duration_s is not None:
            reach = p.x0_m + simulation.speed_mps * simulation.duration_s
            if reach < analysis.end_m:
                raise r.error("simulation.duration_s", simulation.duration_s,
                              f"too short: pantograph {p.name!r} reaches only x = {reach:.6g} m, "
                              f"before analysis.end_m = {analysis.end_m!r}")

    return Scenario(path=abs_path, simulation=simulation, catenary_file=catenary_file,
                    pantographs=pantographs, analysis=analysis, acceptance=acceptance,
                    output=output)


def _check_catenary_contact(r: _Reader, pantographs) -> None:
    """contact = "catenary": every pantograph gives a head height (a force_in mapping or the
    contract's y_head) and all share one contact stiffness (the catenary FMU has one)."""
    stiffness = {}
    for k, p in enumerate(pantographs, start=1):
        if p.mapping is not None and p.mapping["mode"] != "force_in":
            raise r.error(f"[[pantograph]][{k}].mapping.mode", p.mapping["mode"],
                          'simulation.contact = "catenary" needs pantographs that take the force '
                          'and give the head height (mode "force_in")')
        stiffness[k] = p.params.get("contact_stiffness", DEFAULT_CONTACT_STIFFNESS)
    if len(set(stiffness.values())) > 1:
        k = next(k for k, v in stiffness.items() if v != stiffness[1])
        raise r.error(f"[[pantograph]][{k}].params.contact_stiffness", stiffness[k],
                      f'simulation.contact = "catenary" solves every contact with one stiffness; '
                      f'pantograph 1 has {stiffness[1]!r} N/m')


def _simulation(r: _Reader, data: dict) -> Simulation:
    t = r.table(data, "simulation", "", "[simulation]")
    if t is None:
        raise r.error("simulation", reason="missing table [simulation] (speed_kmh is required)")
    p = "simulation."
    r.keys(t, _SIMULATION_KEYS, p)
    return Simulation(
        speed_kmh=r.number(t, "speed_kmh", p, positive=True),
        macro_step_s=_macro_step(r, t, p),
        f_cutoff_hz=r.number(t, "f_cutoff_hz", p, DEFAULT_F_CUTOFF_HZ, positive=True,
                             most=MAX_F_CUTOFF_HZ),
        duration_s=r.number(t, "duration_s", p, None, positive=True),
        master=r.string(t, "master", p, "jacobi", choices=MASTERS),
        contact=r.string(t, "contact", p, "pantograph", choices=CONTACT_SIDES),
    )


def _macro_step(r: _Reader, t: dict, p: str) -> float:
    h = r.number(t, "macro_step_s", p, DEFAULT_MACRO_STEP_S, positive=True)
    lo, hi = MACRO_STEP_BOUNDS_S
    if not lo <= h <= hi:
        raise r.error(p + "macro_step_s", t["macro_step_s"],
                      f"must be within [{lo:g}, {hi:g}] s (the step bounds of the FMUs)")
    return h


def _catenary(r: _Reader, data: dict) -> str | None:
    t = r.table(data, "catenary", "", "[catenary]")
    if t is None:
        return None
    r.keys(t, _CATENARY_KEYS, "catenary.")
    value = r.string(t, "file", "catenary.", None)
    if value is None or value == BUILTIN:
        return None
    return r.existing_path("catenary.file", value)


def _pantographs(r: _Reader, data: dict) -> list[Pantograph]:
    raw = data.get("pantograph", [])
    if not isinstance(raw, list) or not all(isinstance(e, dict) for e in raw):
        raise r.error("[[pantograph]]", raw,
                      "must be an array of tables, written [[pantograph]] (double brackets)")
    if not 1 <= len(raw) <= MAX_PANTOGRAPHS:
        raise r.error("[[pantograph]]", len(raw),
                      f"{len(raw)} [[pantograph]] tables; 1 to {MAX_PANTOGRAPHS} are supported")
    result: list[Pantograph] = []
    seen: dict[str, int] = {}
    for k, t in enumerate(raw, start=1):
        p = f"[[pantograph]][{k}]."
        r.keys(t, _PANTOGRAPH_KEYS, p)
        name = r.string(t, "name", p, f"P{k}")
        if not _NAME_RE.match(name):
            raise r.error(p + "name", name,
                          "use letters, digits, '_', '.', '-' (it names output columns)")
        if name in seen:
            raise r.error(p + "name", name, f"duplicate of [[pantograph]][{seen[name]}].name")
        seen[name] = k

        fmu_value = r.string(t, "fmu", p, BUILTIN)
        fmu = BUILTIN if fmu_value == BUILTIN else r.existing_path(p + "fmu", fmu_value)
        x0_m = r.number(t, "x0_m", p, 0.0)

        params_t = r.table(t, "params", p, f"[pantograph.params] (in {p[:-1]})")
        mapping_t = r.table(t, "mapping", p, f"[pantograph.mapping] (in {p[:-1]})")
        if mapping_t is not None and fmu == BUILTIN:
            raise r.error(p + "mapping", mapping_t,
                          'only for third-party FMUs; the pantograph has fmu = "builtin"')
        if mapping_t is not None and params_t is not None:
            raise r.error(p + "params", params_t, "not used with a [pantograph.mapping] "
                          "third-party FMU; put its parameters in mapping.parameters")
        params = _params(r, params_t, p + "params.") if params_t is not None else {}
        mapping = _mapping(r, mapping_t, p + "mapping.") if mapping_t is not None else None
        result.append(Pantograph(name=name, fmu=fmu, x0_m=x0_m, params=params, mapping=mapping))
    return result


def _params(r: _Reader, t: dict, p: str) -> dict[str, float]:
    r.keys(t, PANTOGRAPH_PARAM_KEYS, p)
    out: dict[str, float] = {}
    for key in t:
        out[key] = r.number(t, key, p, positive=key in _POSITIVE_PARAMS,
                            most=MAX_CONTACT_STIFFNESS if key == "contact_stiffness" else None,
                            nonnegative=key in _NONNEGATIVE_PARAMS)
    return out


def _mapping(r: _Reader, t: dict, p: str) -> dict[str, Any]:
    r.keys(t, _MAPPING_KEYS, p)
    mode = r.string(t, "mode", p, choices=MAPPING_MODES)
    force = r.string(t, "force", p)
    displacement = r.string(t, "displacement", p)
    names = {"force": force, "displacement": displacement}
    optional = {key: r.string(t, key, p, None) for key in ("position", "speed", "x0")}
    names.update({key: name for key, name in optional.items() if name is not None})
    seen: dict[str, str] = {}
    for key, name in names.items():
        if name in seen:
            raise r.error(p + key, name, f"same FMU variable as {p}{seen[name]}")
        seen[name] = key
    parameters: dict[str, Any] = {}
    pt = r.table(t, "parameters", p, "(FMU variable name = value)")
    for name, value in (pt or {}).items():
        key = f"{p}parameters.{name}"
        if isinstance(value, float) and not math.isfinite(value):
            raise r.error(key, value, "must be a finite number")
        if not isinstance(value, (bool, int, float, str)):
            raise r.error(key, value, "must be a number, boolean or string")
        if not name.strip():
            raise r.error(key, value, "empty FMU variable name")
        if name in seen:
            raise r.error(key, value, f"{name!r} is mapped as {p}{seen[name]}, not a parameter")
        parameters[name] = value
    return {"mode": mode, "force": force, "displacement": displacement, **optional,
            "parameters": parameters}


def _analysis(r: _Reader, data: dict, sim: Simulation, catenary_file: str | None) -> Analysis:
    t = r.table(data, "analysis", "", "[analysis]") or {}
    p = "analysis."
    r.keys(t, _ANALYSIS_KEYS, p)
    if catenary_file is None:
        start = r.number(t, "start_m", p, DEFAULT_ANALYSIS_START_M)
        end = r.number(t, "end_m", p, DEFAULT_ANALYSIS_END_M)
    else:
        why = ("missing; required with a [catenary] file (the 240-360 m default is for the "
               "built-in section)")
        for key in ("start_m", "end_m"):
            if key not in t:
                raise r.error(p + key, reason=why)
        start = r.number(t, "start_m", p)
        end = r.number(t, "end_m", p)
    if end <= start:
        raise r.error(p + "end_m", t.get("end_m", end),
                      f"must be > analysis.start_m = {start!r}")
    lowpass = r.number(t, "lowpass_hz", p, DEFAULT_LOWPASS_HZ, positive=True)
    nyquist = 0.5 / sim.macro_step_s
    if lowpass >= nyquist:
        raise r.error(p + "lowpass_hz", t.get("lowpass_hz", lowpass),
                      f"must be below the Nyquist frequency 0.5/simulation.macro_step_s = "
                      f"{nyquist:.6g} Hz")
    return Analysis(start_m=start, end_m=end, lowpass_hz=lowpass)


def _acceptance(r: _Reader, data: dict, sim: Simulation,
                pantographs: list[Pantograph]) -> Acceptance:
    t = r.table(data, "acceptance", "", "[acceptance]")
    if t is None:
        return Acceptance(None)
    p = "acceptance."
    standard = r.string(t, "standard", p, None)
    cset = criteria_sets().get(standard) if standard else None
    r.keys(t, _ACCEPTANCE_KEYS + (tuple(cset.parameters) if cset else ()), p)
    if standard is None:
        return Acceptance(None)
    if cset is None:
        raise r.error(p + "standard", standard, "unknown standard (known: "
                      + ", ".join(f'"{s}"' for s in criteria_sets()) + ")")
    problem = case_error(cset, sim.speed_kmh, len(pantographs))
    if problem is not None and problem[0] == "speed":
        raise r.error("simulation.speed_kmh", sim.speed_kmh,
                      problem[1] + "; remove [acceptance] for other speeds")
    if problem is not None:
        raise r.error(p + "standard", standard, problem[1] + "; remove [acceptance]")
    params = {key: r.number(t, key, p, positive=True) for key in t if key != "standard"}
    return Acceptance(standard, params)


def _output(r: _Reader, data: dict, abs_path: Path) -> Output:
    t = r.table(data, "output", "", "[output]") or {}
    r.keys(t, _OUTPUT_KEYS, "output.")
    directory = r.string(t, "dir", "output.", f"results/{abs_path.stem}")
    target = r.path("output.dir", directory, None)
    if target.exists() and not target.is_dir():
        raise r.error("output.dir", directory, "exists and is not a directory")
    return Output(dir=directory)


# --------------------------------------------------------------------------- catenary checks

def check_against_catenary(scenario: Scenario, *, wave_speed_mps: float,
                           section_start_m: float, section_end_m: float) -> None:
    """Checks that need the catenary, made by the caller once it is loaded.

    Raises InputError (naming the scenario file) if the speed is not below the contact wire's wave
    speed, if the analysis window is not inside [section_start_m, section_end_m], if a
    pantograph starts outside the section, or if ``duration_s`` takes a pantograph past the
    section end.
    """
    file = str(scenario.path)
    sim = scenario.simulation
    if sim.speed_mps >= wave_speed_mps:
        raise InputError.at(file, "simulation.speed_kmh", sim.speed_kmh,
                            f"not below the contact-wire wave speed {wave_speed_mps:.6g} m/s "
                            f"({wave_speed_mps * 3.6:.6g} km/h)")
    a = scenario.analysis
    if a.start_m < section_start_m:
        raise InputError.at(file, "analysis.start_m", a.start_m,
                            f"before the section start {section_start_m:.6g} m")
    if a.end_m > section_end_m:
        raise InputError.at(file, "analysis.end_m", a.end_m,
                            f"after the section end {section_end_m:.6g} m")
    for k, p in enumerate(scenario.pantographs, start=1):
        if not section_start_m <= p.x0_m < section_end_m:
            raise InputError.at(file, f"[[pantograph]][{k}].x0_m", p.x0_m,
                                f"outside the section [{section_start_m:.6g}, "
                                f"{section_end_m:.6g}) m")
    if sim.duration_s is not None:
        lead = max(p.x0_m for p in scenario.pantographs)
        reach = lead + sim.speed_mps * sim.duration_s
        if reach > section_end_m * (1 + 1e-12):
            raise InputError.at(file, "simulation.duration_s", sim.duration_s,
                                f"runs past the section: the leading pantograph would reach "
                                f"x = {reach:.6g} m > section end {section_end_m:.6g} m (at most "
                                f"{(section_end_m - lead) / sim.speed_mps:.6g} s)")
