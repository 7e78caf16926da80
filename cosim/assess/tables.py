"""From a scenario to its results: check, run (co-simulation or monolithic), evaluate, write.

Outputs go to a temporary sibling directory (``.NAME.tmp-<pid>.<host>-*``) that replaces the
output directory in one atomic exchange only when every file is written, so a failed run never
leaves something that looks like a result, and a reader sees the old or the new results, never a
mixture (cosim.process.tempdirs).  Signals: :func:`handle_signals` turns SIGINT/SIGTERM into
:class:`Interrupted`, raised once, and remembers the signal whatever code it lands in.
"""
from __future__ import annotations
from collections.abc import Mapping, Sequence

from cosim.assess.figures import FIGURE_LABELS, FIGURE_UNITS, FIGURES, in_range
from cosim.assess.criteria import format_criteria






def format_comparison(rows):
    lines = ["co-simulation against the monolithic reference",
             f"{'pantograph':12s} {'figure':16s} {'cosim':>10s} {'monolithic':>11s} {'diff':>9s} {'rel %':>8s}"]
    for r in rows:
        lines.append(f"{r['pantograph']:12s} {r['figure']:16s} {r['cosim']:10.3f} {r['monolithic']:11.3f} "
                     f"{r['difference']:9.3f} {100 * r['relative']:8.3f}")
    return "\n".join(lines)


def _fmt(v) -> str:
    try:
        return f"{float(v):.2f}"
    except (TypeError, ValueError):
        return str(v)


def format_table(pantograph_figures, acceptance=None) -> str:
    """Fixed-width text table of the figures for printing.

    ``pantograph_figures``: one figures mapping or a sequence of them (each optionally with a
    ``"name"``). ``acceptance``: ``None``, the :func:`evaluate_acceptance` dict or a list of
    :func:`acceptance_rows`. With ranges, every pantograph's value is marked OK/FAIL against
    them, and the overall verdict of ``acceptance`` (if a dict) closes the table.
    """
    if isinstance(pantograph_figures, Mapping):
        pants = [pantograph_figures]
    elif isinstance(pantograph_figures, Sequence) and not isinstance(pantograph_figures, str):
        pants = list(pantograph_figures)
    else:
        raise ValueError("pantograph_figures must be a mapping or a sequence of mappings")
    if not pants:
        raise ValueError("pantograph_figures is empty")

    if isinstance(acceptance, Mapping) and acceptance.get("kind") == "criteria":
        return format_table(pants) + "\n\n" + format_criteria(acceptance)
    rows = None
    title = None
    overall = None
    if isinstance(acceptance, Mapping):
        rows = acceptance.get("rows", [])
        title = f"{acceptance.get('standard', '?')} at {acceptance.get('speed_kmh', '?')} km/h"
        overall = acceptance.get("passed")
    elif acceptance is not None:
        rows = list(acceptance)
    ranges = {r["figure"]: (float(r["low"]), float(r["high"])) for r in rows} if rows else {}

    names = [str(p.get("name", f"pantograph {i + 1}")) for i, p in enumerate(pants)]
    w_fig = max(len(FIGURE_LABELS[k]) for k in FIGURES)
    w_val = max(10, *(len(n) for n in names))
    has_ranges = bool(ranges)

    header = f"{'figure':<{w_fig}}  {'unit':<4}"
    for n in names:
        header += f"  {n:>{w_val}}" + ("      " if has_ranges else "")
    if has_ranges:
        header += f"  {'range':>17}"
    lines = []
    if title:
        lines.append(title)
    lines += [header, "-" * len(header)]
    for key in FIGURES:
        line = f"{FIGURE_LABELS[key]:<{w_fig}}  {FIGURE_UNITS[key]:<4}"
        for p in pants:
            v = p.get(key)
            line += f"  {_fmt(v) if v is not None else '-':>{w_val}}"
            if has_ranges:
                if key in ranges and v is not None:
                    line += "  " + ("OK  " if in_range(v, *ranges[key]) else "FAIL")
                else:
                    line += "      "
        if has_ranges:
            rng = f"{_fmt(ranges[key][0])} .. {_fmt(ranges[key][1])}" if key in ranges else ""
            line += f"  {rng:>17}"
        lines.append(line.rstrip())
    if rows:
        n_ok = sum(1 for r in rows if r.get("passed"))
        verdict = ("PASSED" if overall else "FAILED") if overall is not None else (
            "PASSED" if n_ok == len(rows) else "FAILED")
        lines.append("-" * len(header))
        lines.append(f"acceptance: {verdict} ({n_ok}/{len(rows)} figures inside the ranges)")
    return "\n".join(lines)

