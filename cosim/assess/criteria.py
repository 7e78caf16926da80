"""Assessment criteria sets (EN 50367 / TSI ENE) as data files: ``cosim/criteria/*.toml``.

A set has a ``name`` (what ``[acceptance] standard`` names; ``aliases`` too), ``[parameters]``
(line data such as the steady-arm free space, overridable from the scenario's ``[acceptance]``
table) and ``[[criterion]]`` tables, each limiting one figure of :data:`cosim.assess.figures.FIGURES`
by a ``low`` and/or ``high`` bound that may depend on the speed (``poly``), on another figure
(``figure`` × ``factor``) or on a parameter.  The file format is described in
``tsi_ene_ac.toml``.  Unlike the EN 50318 validation ranges, criteria apply at any speed (each
within its speed range) and to every pantograph.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from cosim.assess.figures import FIGURES

__all__ = ["CriteriaSet", "criteria_sets", "find_set", "evaluate_criteria", "bound_value", "format_criteria"]

DIRECTORY = Path(__file__).parent / "data"   # the shipped criteria sets
_BOUND_KEYS = {"poly", "figure", "parameter", "factor", "value", "strict"}


@dataclass(frozen=True)
class CriteriaSet:
    name: str
    aliases: tuple
    system: str
    parameters: dict
    criteria: tuple      # of dicts: id, label, figure, low, high, speed_above_kmh, speed_max_kmh,
                         # source, confirmed
    file: str


def _load(path: Path) -> CriteriaSet:
    """Read and check one criteria file (a broken shipped file is a programming error)."""
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    crit = []
    for c in data["criterion"]:
        if c["figure"] not in FIGURES:
            raise ValueError(f"{path}: criterion {c['id']!r}: unknown figure {c['figure']!r}")
        for side in ("low", "high"):
            b = c.get(side)
            if b is not None and (set(b) - _BOUND_KEYS or b.get("figure", FIGURES[0]) not in FIGURES):
                raise ValueError(f"{path}: criterion {c['id']!r}: bad {side} bound {b!r}")
        crit.append(dict(c))
    return CriteriaSet(name=data["name"], aliases=tuple(data.get("aliases", ())),
                       system=data.get("system", ""), parameters=dict(data.get("parameters", {})),
                       criteria=tuple(crit), file=str(path))


_SETS: dict | None = None


def criteria_sets() -> dict[str, CriteriaSet]:
    """{name or alias: set} of every shipped criteria file."""
    global _SETS
    if _SETS is None:
        sets = {}
        for path in sorted(DIRECTORY.glob("*.toml")):
            s = _load(path)
            for n in (s.name, *s.aliases):
                sets[n] = s
        _SETS = sets
    return _SETS


def find_set(name: str) -> CriteriaSet | None:
    return criteria_sets().get(name)


def bound_value(bound: dict, speed_kmh: float, figures: dict, parameters: dict) -> float:
    """The value of one bound [unit of its figure] at speed_kmh [km/h]."""
    factor = float(bound.get("factor", 1.0))
    if "poly" in bound:
        return factor * sum(c * speed_kmh ** i for i, c in enumerate(bound["poly"]))
    if "figure" in bound:
        return factor * float(figures[bound["figure"]])
    if "parameter" in bound:
        return factor * float(parameters[bound["parameter"]])
    return factor * float(bound["value"])


_SPEED_TESTS = {"speed_above_kmh": lambda v, b: v > b, "speed_from_kmh": lambda v, b: v >= b,
                "speed_below_kmh": lambda v, b: v < b, "speed_max_kmh": lambda v, b: v <= b}


def _applies(c: dict, speed_kmh: float) -> bool:
    """Whether criterion c applies at speed_kmh (its speed_* keys, all of them)."""
    return all(test(speed_kmh, c[key]) for key, test in _SPEED_TESTS.items() if key in c)


def evaluate_criteria(pantograph_figures: list, cset: CriteriaSet, speed_kmh: float,
                      parameters: dict | None = None) -> dict:
    """The ``acceptance`` object of metrics.json for a criteria set.

    ``pantograph_figures``: one figures dict per pantograph (with ``"name"``). Returns
    ``{"standard", "speed_kmh", "passed", "rows", "kind": "criteria", "parameters", "file"}``;
    one row per criterion and pantograph: ``{"figure", "value", "low", "high", "passed",
    "criterion", "label", "pantograph", "applicable", "strict_low", "strict_high", "source",
    "confirmed"}`` (low/high None where unbounded; a row that does not apply at this speed has
    applicable false, passed None and does not count). ``passed``: all applicable rows pass.
    """
    params = {**cset.parameters, **(parameters or {})}
    v = float(speed_kmh)
    rows = []
    for figs in pantograph_figures:
        for c in cset.criteria:
            value = float(figs[c["figure"]])
            lo_b, hi_b = c.get("low"), c.get("high")
            low = bound_value(lo_b, v, figs, params) if lo_b else None
            high = bound_value(hi_b, v, figs, params) if hi_b else None
            applicable = _applies(c, v)
            ok = None
            if applicable:
                ok = math.isfinite(value)
                if low is not None:
                    ok = ok and (value > low if lo_b.get("strict") else value >= low)
                if high is not None:
                    ok = ok and (value < high if hi_b.get("strict") else value <= high)
            rows.append({"figure": c["figure"], "value": value, "low": low, "high": high,
                         "passed": ok, "criterion": c["id"], "label": c.get("label", c["id"]),
                         "pantograph": figs.get("name"), "applicable": applicable,
                         "strict_low": bool(lo_b and lo_b.get("strict")),
                         "strict_high": bool(hi_b and hi_b.get("strict")),
                         "source": c.get("source", ""), "confirmed": bool(c.get("confirmed"))})
    return {"standard": cset.name, "speed_kmh": v, "kind": "criteria",
            "passed": all(r["passed"] for r in rows if r["applicable"]),
            "parameters": params, "file": Path(cset.file).name, "rows": rows}


def _limit(row: dict) -> str:
    parts = []
    if row["low"] is not None:
        parts.append(f"{'>' if row['strict_low'] else '>='} {row['low']:.2f}")
    if row["high"] is not None:
        parts.append(f"{'<' if row['strict_high'] else '<='} {row['high']:.2f}")
    return ", ".join(parts)


def format_criteria(acceptance: dict) -> str:
    """Text table of an :func:`evaluate_criteria` result."""
    lines = [f"{acceptance['standard']} at {acceptance['speed_kmh']:g} km/h"]
    head = f"{'criterion':40s} {'pantograph':10s} {'value':>9s} {'limit':>16s}  result"
    lines += [head, "-" * len(head)]
    n_ok = n_app = 0
    for r in acceptance["rows"]:
        lim = _limit(r)
        res = "n/a" if not r["applicable"] else ("OK" if r["passed"] else "FAIL")
        n_app += r["applicable"]
        n_ok += bool(r["passed"])
        mark = "" if r["confirmed"] else " *"
        lines.append(f"{r['label'] + mark:40s} {str(r['pantograph']):10s} {r['value']:9.2f} "
                     f"{lim:>16s}  {res}")
    lines.append("-" * len(head))
    lines.append(f"assessment: {'PASSED' if acceptance['passed'] else 'FAILED'} "
                 f"({n_ok}/{n_app} applicable criteria met)")
    if not all(r["confirmed"] for r in acceptance["rows"]):
        lines.append(f"* value not confirmed against its source (see {acceptance['file']})")
    return "\n".join(lines)
