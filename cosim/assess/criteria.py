"""Acceptance standards as data files, ``cosim/assess/data/*.toml``, and their one evaluation.

Two shapes of file, one model (:class:`CriteriaSet`) and one evaluation
(:func:`evaluate_criteria`):

* ``kind = "criteria"`` (EN 50367 / TSI ENE: ``tsi_ene_ac.toml``, ``tsi_ene_dc3kv.toml``):
  ``[parameters]`` (line data such as the steady-arm free space, overridable from the scenario's
  ``[acceptance]`` table; ``placeholders`` names those whose shipped value is a placeholder) and
  ``[[criterion]]`` tables, each limiting one figure of :data:`cosim.assess.figures.FIGURES` by a
  ``low`` and/or ``high`` bound that may depend on the speed (``poly``), on another figure
  (``figure`` x ``factor``) or on a parameter.  They apply at any speed (each within its speed
  range) and to every pantograph.  The format is described in ``tsi_ene_ac.toml``.
* ``kind = "ranges"`` (validation ranges, ``en50318_2002.toml``): ``[ranges.SPEED] figure =
  [low, high]`` (inclusive), read as one criterion per figure and speed that exists only at
  that speed; the set is defined at those speeds only and for ``n_pantographs`` pantographs.

Either may list ``[[expected_deviation]]`` tables (figure, speed_kmh, value_low, value_high,
reason): a documented miss, still reported outside its limit but marked as expected, which does
not fail ``modalcat run --strict`` while its value stays in [value_low, value_high].
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from cosim.assess.figures import FIGURE_LABELS, FIGURES

__all__ = ["CriteriaSet", "criteria_sets", "find_set", "evaluate_criteria", "bound_value",
           "case_error", "verdict", "within", "limit_text", "VERDICTS"]

DIRECTORY = Path(__file__).parent / "data"   # the shipped sets
_BOUND_KEYS = {"poly", "figure", "parameter", "factor", "value", "strict"}
#: ``acceptance["verdict"]``: every applicable row inside; only documented, expected deviations
#: outside (passes ``--strict``); some other row outside.
VERDICTS = ("passed", "expected deviations only", "failed")
_SPEED_TOL_KMH = 1e-9


@dataclass(frozen=True)
class CriteriaSet:
    name: str
    aliases: tuple
    system: str
    parameters: dict
    criteria: tuple      # of dicts: id, label, figure, low, high, speed_* keys, source, confirmed
    file: str
    kind: str = "criteria"         # or "ranges"
    speeds_kmh: tuple = ()         # non-empty: the set is defined at these speeds only [km/h]
    n_pantographs: int | None = None   # the set is defined for this many pantographs only
    placeholders: tuple = ()       # parameters whose shipped value is a placeholder
    expected: tuple = ()           # expected deviations (dicts)


def _range_criteria(data: dict, path: Path) -> list:
    """``[ranges.SPEED] figure = [low, high]`` as criteria that exist at that speed only."""
    crit = []
    for speed, ranges in data.get("ranges", {}).items():
        for figure, (low, high) in ranges.items():
            crit.append({"id": figure, "label": FIGURE_LABELS.get(figure, figure),
                         "figure": figure, "low": {"value": float(low)},
                         "high": {"value": float(high)}, "speed_kmh": float(speed),
                         "source": data.get("source", ""), "confirmed": True})
    return crit


def _load(path: Path) -> CriteriaSet:
    """Read and check one set file (a broken shipped file is a programming error)."""
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    crit = [dict(c) for c in data.get("criterion", ())] + _range_criteria(data, path)
    for c in crit:
        if c["figure"] not in FIGURES:
            raise ValueError(f"{path}: criterion {c['id']!r}: unknown figure {c['figure']!r}")
        for side in ("low", "high"):
            b = c.get(side)
            if b is not None and (set(b) - _BOUND_KEYS or b.get("figure", FIGURES[0]) not in FIGURES):
                raise ValueError(f"{path}: criterion {c['id']!r}: bad {side} bound {b!r}")
    params = dict(data.get("parameters", {}))
    expected = tuple(dict(d) for d in data.get("expected_deviation", ()))
    if not set(data.get("placeholders", ())) <= set(params) or any(
            d["figure"] not in FIGURES or not d.get("reason") for d in expected):
        raise ValueError(f"{path}: bad placeholders or expected_deviation")
    return CriteriaSet(name=data["name"], aliases=tuple(data.get("aliases", ())),
                       system=data.get("system", ""), parameters=params,
                       criteria=tuple(crit), file=str(path), kind=data.get("kind", "criteria"),
                       speeds_kmh=tuple(sorted(float(s) for s in data.get("ranges", {}))),
                       n_pantographs=data.get("n_pantographs"),
                       placeholders=tuple(data.get("placeholders", ())), expected=expected)


_SETS: dict | None = None


def criteria_sets() -> dict[str, CriteriaSet]:
    """{name or alias: set} of every shipped set file."""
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


def _same_speed(a: float, b: float) -> bool:
    return abs(float(a) - float(b)) < _SPEED_TOL_KMH


def case_error(cset: CriteriaSet, speed_kmh: float, n_pantographs: int) -> tuple[str, str] | None:
    """Why ``cset`` cannot assess this case, as (what is wrong: "speed" | "pantographs",
    message), or None when it can."""
    if cset.speeds_kmh and not any(_same_speed(speed_kmh, s) for s in cset.speeds_kmh):
        return "speed", (f"{cset.name} gives acceptance ranges only at "
                         + " and ".join(f"{s:g}" for s in cset.speeds_kmh) + " km/h")
    if cset.n_pantographs is not None and n_pantographs != cset.n_pantographs:
        return "pantographs", (f"its ranges are for {cset.n_pantographs} pantograph, the case "
                               f"has {n_pantographs}")
    return None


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


def within(value, low, high, strict_low: bool = False, strict_high: bool = False) -> bool:
    """Whether a finite ``value`` lies within the bounds (None: unbounded on that side)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return False
    return (math.isfinite(v) and (low is None or (v > low if strict_low else v >= low))
            and (high is None or (v < high if strict_high else v <= high)))


def _expected(cset: CriteriaSet, figure: str, speed_kmh: float, value: float) -> dict | None:
    """The documented deviation this row's miss is, or None."""
    for d in cset.expected:
        if (d["figure"] == figure and _same_speed(d["speed_kmh"], speed_kmh)
                and d["value_low"] <= value <= d["value_high"]):
            return d
    return None


def _row(c: dict, figs: dict, v: float, params: dict, cset: CriteriaSet, overridden) -> dict:
    if c["figure"] not in figs:
        raise ValueError(f"figures lack {c['figure']!r} needed for {cset.name} acceptance")
    value = None if figs[c["figure"]] is None else float(figs[c["figure"]])   # None: not known
    lo_b, hi_b = c.get("low"), c.get("high")
    low = bound_value(lo_b, v, figs, params) if lo_b else None
    high = bound_value(hi_b, v, figs, params) if hi_b else None
    applicable = _applies(c, v)
    ok = (within(value, low, high, bool(lo_b and lo_b.get("strict")),
                 bool(hi_b and hi_b.get("strict"))) if applicable else None)
    dev = _expected(cset, c["figure"], v, value) if ok is False else None
    placeholder = any(b and b.get("parameter") in cset.placeholders
                      and b["parameter"] not in overridden for b in (lo_b, hi_b))
    return {"figure": c["figure"], "value": value, "low": low, "high": high, "passed": ok,
            "criterion": c["id"], "label": c.get("label", c["id"]),
            "pantograph": figs.get("name"), "applicable": applicable,
            "strict_low": bool(lo_b and lo_b.get("strict")),
            "strict_high": bool(hi_b and hi_b.get("strict")),
            "source": c.get("source", ""), "confirmed": bool(c.get("confirmed")),
            "placeholder": placeholder, "expected_deviation": dev is not None,
            "deviation_reason": dev["reason"] if dev else None}


def verdict(rows) -> str:
    """One of :data:`VERDICTS` for a list of rows."""
    missed = [r for r in rows if r["applicable"] and not r["passed"]]
    if not missed:
        return VERDICTS[0]
    return VERDICTS[1] if all(r["expected_deviation"] for r in missed) else VERDICTS[2]


def evaluate_criteria(pantograph_figures: list, cset: CriteriaSet, speed_kmh: float,
                      parameters: dict | None = None) -> dict:
    """The ``acceptance`` object of metrics.json for a set (either kind).

    ``pantograph_figures``: one figures dict per pantograph (with ``"name"``). Returns
    ``{"standard", "speed_kmh", "passed", "rows", "kind", "verdict", "parameters", "file"}``;
    one row per criterion and pantograph: ``{"figure", "value", "low", "high", "passed",
    "criterion", "label", "pantograph", "applicable", "strict_low", "strict_high", "source",
    "confirmed", "placeholder", "expected_deviation", "deviation_reason"}`` (low/high None where
    unbounded; a row that does not apply at this speed has applicable false, passed None and
    does not count; a criterion of a ranges set that exists at another speed only is left out).
    ``passed``: all applicable rows pass; ``verdict``: see :data:`VERDICTS`.
    """
    params = {**cset.parameters, **(parameters or {})}
    v = float(speed_kmh)
    rows = [_row(c, figs, v, params, cset, parameters or {})
            for figs in pantograph_figures for c in cset.criteria
            if "speed_kmh" not in c or _same_speed(c["speed_kmh"], v)]
    return {"standard": cset.name, "speed_kmh": v, "kind": cset.kind,
            "passed": all(r["passed"] for r in rows if r["applicable"]),
            "verdict": verdict(rows), "parameters": params, "file": Path(cset.file).name,
            "rows": rows}


def limit_text(row: dict) -> str:
    """A row's limit: ``"50.00 .. 70.00"`` for an inclusive range, else ``">= a, < b"``."""
    lo, hi = row["low"], row["high"]
    if lo is not None and hi is not None and not row.get("strict_low") and not row.get("strict_high"):
        return f"{lo:.2f} .. {hi:.2f}"
    parts = []
    if lo is not None:
        parts.append(f"{'>' if row.get('strict_low') else '>='} {lo:.2f}")
    if hi is not None:
        parts.append(f"{'<' if row.get('strict_high') else '<='} {hi:.2f}")
    return ", ".join(parts)
