"""Text tables of the figures and their acceptance (one format for every standard), and of
the co-simulation error against the monolithic reference."""
from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence

from cosim.assess.criteria import limit_text, verdict, within
from cosim.assess.figures import FIGURE_LABELS, FIGURE_UNITS, FIGURES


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


def _pantographs(pantograph_figures) -> list:
    if isinstance(pantograph_figures, Mapping):
        pants = [pantograph_figures]
    elif isinstance(pantograph_figures, Sequence) and not isinstance(pantograph_figures, str):
        pants = list(pantograph_figures)
    else:
        raise ValueError("pantograph_figures must be a mapping or a sequence of mappings")
    if not pants:
        raise ValueError("pantograph_figures is empty")
    return pants


def _rows_of(rows, name: str) -> list:
    """The applicable rows that judge pantograph ``name``: its own, else those of no pantograph."""
    own = [r for r in rows if r.get("pantograph") == name]
    return [r for r in (own or [r for r in rows if r.get("pantograph") is None])
            if r.get("applicable", True)]


def row_mark(row, value=None) -> str:
    """OK / FAIL / XFAIL (outside, a documented and expected deviation) of a row, or of
    ``value`` judged by the row's limits (a column the row was not computed for)."""
    if value is None:
        ok = row["passed"]
    else:
        ok = within(value, row["low"], row["high"], row.get("strict_low", False),
                    row.get("strict_high", False))
    if ok:
        return "OK"
    return "XFAIL" if value is None and row.get("expected_deviation") else "FAIL"


def figure_marks(rows, name: str, figs: Mapping) -> dict:
    """{figure: mark} of one pantograph: the worst mark of the applicable rows on each figure."""
    order = {"OK": 0, "XFAIL": 1, "FAIL": 2}
    out = {}
    for r in _rows_of(rows, name):
        own = r.get("pantograph") == name or figs.get(r["figure"]) == r["value"]
        mark = row_mark(r) if own else row_mark(r, figs.get(r["figure"]))
        if order[mark] >= order.get(out.get(r["figure"]), -1):
            out[r["figure"]] = mark
    return out


def _limit_notes(r) -> str:
    return (" [p]" if r.get("placeholder") else "") + ("" if r.get("confirmed", True) else " [u]")


def figure_limits(rows) -> dict:
    """{figure: limit text} over the applicable rows: the numbers where they are the same for
    every pantograph, else the criterion's label; several criteria joined by "; "."""
    per = {}
    for r in rows:
        if r.get("applicable", True):
            per.setdefault(r["figure"], {}).setdefault(r.get("criterion", r["figure"]), []).append(r)
    out = {}
    for figure, crits in per.items():
        texts = []
        for rs in crits.values():
            numbers = {limit_text(r) for r in rs}
            texts.append((numbers.pop() if len(numbers) == 1 else rs[0].get("label", ""))
                         + _limit_notes(rs[0]))
        out[figure] = "; ".join(texts)
    return out


def verdict_lines(acceptance, rows) -> list:
    """The closing lines of a table: the verdict, the expected deviations and the notes."""
    app = [r for r in rows if r.get("applicable", True)]
    n_ok = sum(1 for r in app if r.get("passed"))
    v = acceptance.get("verdict") if isinstance(acceptance, Mapping) else verdict(
        [dict(r, applicable=r.get("applicable", True),
              expected_deviation=r.get("expected_deviation", False)) for r in rows])
    expected = [r for r in app if r.get("expected_deviation")]
    lines = [f"acceptance: {'PASSED' if v == 'passed' else 'FAILED'} "
             f"({n_ok}/{len(app)} inside their limits)"
             + (f"; {len(expected)} outside as documented and expected (XFAIL): passes --strict"
                if v == "expected deviations only" else "")]
    for r in expected:
        unit = FIGURE_UNITS.get(r["figure"], "")
        lines += textwrap.wrap(f"XFAIL: {r.get('label', r['figure'])} {_fmt(r['value'])} {unit} "
                               f"outside {limit_text(r)} {unit}, as documented and expected: "
                               f"{r['deviation_reason']}", width=96, subsequent_indent="  ")
    where = f" (see {acceptance['file']})" if isinstance(acceptance, Mapping) and "file" in acceptance else ""
    params = acceptance.get("parameters", {}) if isinstance(acceptance, Mapping) else {}
    held = sorted({p for r in app if r.get("placeholder") for p in params})
    if held:
        lines.append("[p] limit from a placeholder value (" + ", ".join(
            f"{p} = {params[p]:g}" for p in held) + "): give the line's value in [acceptance]")
    if any(not r.get("confirmed", True) for r in app):
        lines.append(f"[u] limit not confirmed against its source{where}")
    skipped = dict.fromkeys(r.get("label", r["figure"]) for r in rows if not r.get("applicable", True))
    if skipped:
        lines.append("not applicable at this speed: " + "; ".join(skipped))
    return lines


def format_table(pantograph_figures, acceptance=None) -> str:
    """Fixed-width text table of the figures for printing, for every standard alike.

    ``pantograph_figures``: one figures mapping or a sequence of them (each optionally with a
    ``"name"``). ``acceptance``: ``None``, the :func:`cosim.assess.standards.evaluate_acceptance`
    dict or a list of its rows. With rows, every pantograph's value is marked OK / FAIL / XFAIL
    (outside, a documented and expected deviation) against the applicable limits on that
    figure (a column without rows of its own is judged by the numbers of the rows of no
    pantograph), the limits are listed, and the verdict and notes close the table.
    """
    pants = _pantographs(pantograph_figures)
    rows = list(acceptance.get("rows", []) if isinstance(acceptance, Mapping) else acceptance or [])
    names = [str(p.get("name", f"pantograph {i + 1}")) for i, p in enumerate(pants)]
    marks = [figure_marks(rows, n, p) for n, p in zip(names, pants)]
    limits = figure_limits(rows)
    w_fig = max(len(FIGURE_LABELS[k]) for k in FIGURES)
    w_val = max(10, *(len(n) for n in names))
    w_lim = max([17, *(len(t) for t in limits.values())])
    w_mark = 7 if rows else 0

    header = f"{'figure':<{w_fig}}  {'unit':<4}" + "".join(f"  {n:>{w_val}}" + " " * w_mark
                                                          for n in names)
    header += f"  {'limit':>{w_lim}}" if rows else ""
    lines = []
    if isinstance(acceptance, Mapping):
        lines.append(f"{acceptance.get('standard', '?')} at {_fmt_speed(acceptance.get('speed_kmh'))} km/h"
                     + (f" ({acceptance['file']})" if "file" in acceptance else ""))
    lines += [header, "-" * len(header)]
    for key in FIGURES:
        line = f"{FIGURE_LABELS[key]:<{w_fig}}  {FIGURE_UNITS[key]:<4}"
        for p, m in zip(pants, marks):
            v = p.get(key)
            line += f"  {_fmt(v) if v is not None else '-':>{w_val}}"
            line += f"  {m.get(key, ''):<5}" if rows else ""
        line += f"  {limits.get(key, ''):>{w_lim}}" if rows else ""
        lines.append(line.rstrip())
    if rows:
        lines.append("-" * len(header))
        lines += verdict_lines(acceptance, rows)
    return "\n".join(lines)


def _fmt_speed(v) -> str:
    try:
        return f"{float(v):g}"
    except (TypeError, ValueError):
        return str(v)


def failed_criteria(acceptance, expected: bool = False) -> list[str]:
    """The criteria an acceptance misses (``pantograph:criterion`` where there are several
    pantographs): those that fail --strict, or with ``expected`` the documented, expected
    deviations only."""
    if not acceptance:
        return []
    rows = acceptance["rows"]
    several = len({r.get("pantograph") for r in rows}) > 1
    return list(dict.fromkeys(
        (f"{r['pantograph']}:" if several else "") + str(r.get("criterion", r["figure"]))
        for r in rows if r.get("applicable", True) and not r["passed"]
        and bool(r.get("expected_deviation")) == expected))


def verdict_cell(acceptance) -> str:
    """Short verdict naming what failed: ``PASS``, ``FAIL std_max,loss_of_contact``,
    ``XFAIL min_N`` (only documented, expected deviations outside), ``-`` (no standard)."""
    if not acceptance:
        return "-"
    failed = failed_criteria(acceptance)
    if failed:
        return "FAIL " + ",".join(failed)
    expected = failed_criteria(acceptance, expected=True)
    return "XFAIL " + ",".join(expected) if expected else "PASS"
