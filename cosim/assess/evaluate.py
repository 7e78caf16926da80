"""From a run's series to its figures and verdict: the EN 50318 figures of every pantograph
over the analysis window (and over each window of a line), the acceptance of the scenario's
standard, and the co-simulation error against the monolithic reference."""
from __future__ import annotations

import numpy as np

from fmu_catenary.line import Line

from cosim.assess import figures as metrics
from cosim.assess.standards import evaluate_acceptance


def evaluate(result, scenario):
    """EN 50318 figures per pantograph and the acceptance verdict (None without a standard)."""
    a = scenario.analysis
    figures = []
    for k, name in enumerate(result.names):
        fig = metrics.contact_figures(result.t, result.x[:, k], result.F[:, k],
                                      start_m=a.start_m, end_m=a.end_m, lowpass_hz=a.lowpass_hz)
        in_window = (result.x[:, k] >= a.start_m) & (result.x[:, k] <= a.end_m)
        fig["uplift_max_mm"] = metrics.uplift_max_mm(result.uplift, support_x=result.support_x,
                                                     start_m=a.start_m, end_m=a.end_m,
                                                     time_mask=in_window if len(result.names) > 1 else None)
        figures.append({"name": name, **{key: fig[key] for key in metrics.FIGURES}})
    acc = scenario.acceptance
    acceptance = (evaluate_acceptance(figures, acc.standard, scenario.simulation.speed_kmh,
                                      acc.parameters) if acc.standard else None)
    return figures, acceptance


def evaluate_series(t, x, F, uplift=None, *, start_m: float, end_m: float,
                    lowpass_hz: float = 20.0, standard: str | None = None,
                    speed_kmh: float | None = None, names=None, parameters=None):
    """Assess recorded contact forces with ModalCat's own method (docs/evaluation.md), whatever
    tool produced them: the same figures and acceptance as a run gives.

    ``t`` (n,) [s] uniform; ``x`` and ``F`` (n,) or (n, k) [m], [N] per pantograph; ``uplift``
    None or (n,) [m]: the largest steady-arm uplift over the supports of the window at each
    instant (taken over the whole record for one pantograph, over the instants the pantograph
    is inside the window for several, as a run does); without it the uplift figure is None and
    an uplift criterion fails. ``names`` default P1, P2, ... Returns (figures per pantograph,
    acceptance or None); ValueError as :func:`cosim.assess.figures.contact_figures` and
    :func:`cosim.assess.standards.evaluate_acceptance`.
    """
    x2 = np.asarray(x, dtype=float).reshape(len(t), -1)
    F2 = np.asarray(F, dtype=float).reshape(len(t), -1)
    if x2.shape != F2.shape:
        raise ValueError(f"x has {x2.shape[1]} pantograph columns but F has {F2.shape[1]}")
    names = list(names) if names is not None else [f"P{k + 1}" for k in range(F2.shape[1])]
    figures = []
    for k, name in enumerate(names):
        fig = metrics.contact_figures(t, x2[:, k], F2[:, k], start_m=start_m, end_m=end_m,
                                      lowpass_hz=lowpass_hz)
        in_window = (x2[:, k] >= start_m) & (x2[:, k] <= end_m)
        fig["uplift_max_mm"] = None if uplift is None else metrics.uplift_max_mm(
            uplift, time_mask=in_window if len(names) > 1 else None)
        figures.append({"name": name, **{key: fig[key] for key in metrics.FIGURES}})
    acceptance = (evaluate_acceptance(figures, standard, speed_kmh, parameters)
                  if standard else None)
    return figures, acceptance


def line_windows(line, analysis):
    """Analysis windows of a line, clipped to the scenario's window: each overlap, and each
    section between its overlaps (its running part). [(name, start_m, end_m)] in line order."""
    if not isinstance(line, Line):
        return []
    out = []
    for i, s in enumerate(line.sections):
        lo = line.overlaps[i - 1].end_m if i > 0 else s.start_m
        hi = line.overlaps[i].start_m if i < len(line.overlaps) else s.end_m
        out.append((f"section {s.name}", lo, hi))
        if i < len(line.overlaps):
            o = line.overlaps[i]
            out.append((f"overlap {s.name}-{line.sections[o.second].name}", o.start_m, o.end_m))
    clipped = [(n, max(a, analysis.start_m), min(b, analysis.end_m)) for n, a, b in out]
    return [(n, a, b) for n, a, b in clipped if b > a]


def window_figures(result, scenario, line):
    """The figures of every pantograph over each window of :func:`line_windows` (metrics.json
    "windows"). Uplift needs the per-arm record of a monolithic run; else it is None."""
    per_arm = result.run.get("uplift_source") is None and result.uplift.shape[1] == len(result.support_x)
    windows = []
    for name, lo, hi in line_windows(line, scenario.analysis):
        pants = []
        for k, pname in enumerate(result.names):
            fig = metrics.contact_figures(result.t, result.x[:, k], result.F[:, k], start_m=lo,
                                          end_m=hi, lowpass_hz=scenario.analysis.lowpass_hz)
            in_window = (result.x[:, k] >= lo) & (result.x[:, k] <= hi)
            fig["uplift_max_mm"] = (metrics.uplift_max_mm(result.uplift, support_x=result.support_x,
                                                          start_m=lo, end_m=hi, time_mask=in_window)
                                    if per_arm and holds_support(result.support_x, lo, hi) else None)
            pants.append({"name": pname, **{key: fig[key] for key in metrics.FIGURES}})
        windows.append({"name": name, "start_m": lo, "end_m": hi, "pantographs": pants})
    return windows or None


def holds_support(support_x, lo: float, hi: float) -> bool:
    """Does the window [lo, hi] m hold a registration arm (else it has no uplift figure)?"""
    sx = np.asarray(support_x, dtype=float)
    return bool(((sx >= lo) & (sx <= hi)).any())


def compare(cosim_figs, mono_figs):
    """Co-simulation error against the monolithic reference, per pantograph and figure."""
    rows = []
    for c, m in zip(cosim_figs, mono_figs):
        for key in ("mean_N", "std_N", "max_N", "min_N", "stat_max_N", "stat_min_N", "uplift_max_mm"):
            diff = c[key] - m[key]
            rel = diff / abs(m[key]) if m[key] else float("nan")
            rows.append({"pantograph": c["name"], "figure": key, "cosim": c[key], "monolithic": m[key],
                         "difference": diff, "relative": rel})
    return rows

