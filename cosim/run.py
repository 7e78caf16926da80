"""From a scenario to its results: check, run (co-simulation or monolithic), evaluate, write.

Outputs go to a temporary sibling directory (``.NAME.tmp-<pid>.<host>-*``) that replaces the
output directory in one atomic exchange only when every file is written, so a failed run never
leaves something that looks like a result, and a reader sees the old or the new results, never a
mixture (cosim.tempdirs).  Signals: :func:`handle_signals` turns SIGINT/SIGTERM into
:class:`Interrupted`, raised once, and remembers the signal whatever code it lands in.
"""
from __future__ import annotations

import os
import shutil
import signal
import sys
import time
from pathlib import Path


from fmu_catenary import resources
from fmu_catenary.line import Line, extent, load_description
from fmu_pantograph import PantographInputError

from . import criteria, metrics, report, tempdirs
from .errors import InputError
from .results import n_steps_for
from .scenario import check_against_catenary


def check_scenario(scenario):
    """Every check before the run that needs more than the scenario file: wave speed, section
    bounds and duration, the built-in pantograph parameters, and the estimated memory
    (fmu_catenary.resources; every tension section of a line) against the limits.  Raises
    InputError naming the scenario file.  Returns the description: a catenary, or a line of
    tension sections (fmu_catenary.line)."""
    file = str(scenario.path)
    cat = load_description(scenario.catenary_file)
    start, end, wave_speed = extent(cat)
    check_against_catenary(scenario, wave_speed_mps=wave_speed,
                           section_start_m=start, section_end_m=end)
    from .monolithic import builtin_pantograph
    for k, p in enumerate(scenario.pantographs, start=1):
        if p.mapping is None:
            try:
                builtin_pantograph(p.params, scenario.simulation.speed_kmh)
            except PantographInputError as exc:   # "KEY = VALUE: reason"
                raise InputError(f"{file}: [[pantograph]][{k}].params.{exc}") from None
    sim = scenario.simulation
    duration = n_steps_for(scenario, end) * sim.macro_step_s
    sections = [s.catenary for s in cat.sections] if isinstance(cat, Line) else [cat]
    try:                      # a line's sections are all held at once: their memory summed
        resources.check(sections, sim.f_cutoff_hz, len(scenario.pantographs),
                        sim.macro_step_s, duration,
                        where=f"{file}: simulation.f_cutoff_hz = {sim.f_cutoff_hz!r}",
                        where_run=f"{file}: simulation.macro_step_s = {sim.macro_step_s!r}")
    except resources.ResourceError as exc:
        raise InputError(str(exc)) from None
    return cat


def check_output(out_dir, file, key):
    """Before the run: ``out_dir`` must be a directory or creatable, in a writable directory.
    Creates its parents, removes the leftovers of dead runs beside it (tempdirs.repair_dir) and
    returns the absolute path.  Raises InputError "FILE: KEY = VALUE: reason"."""
    out = Path(os.path.abspath(Path(out_dir).expanduser()))

    def bad(reason):
        return InputError.at(file, key, str(out_dir), reason)

    if os.path.lexists(out) and not out.is_dir():
        raise bad("exists and is not a directory")
    up = out.parent
    while not os.path.lexists(up):
        up = up.parent
    if not up.is_dir():
        raise bad(f"is under {up}, which is not a directory")
    try:
        tempdirs.make_dir(up, ".modalcat-probe-").rmdir()
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise bad(f"cannot write in {up}: {exc.strerror or exc}") from None
    tempdirs.repair_dir(out)
    return out


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived (``signum``); exit status 128 + signum."""

    def __init__(self, signum):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class _Signals:
    received: int | None = None
    armed = True


def handle_signals(armed: bool = True) -> dict:
    """SIGINT and SIGTERM: remember the first one and raise Interrupted once, where the main
    thread runs (``armed``), or only remember it (during the final clean-up).  Returns the
    previous handlers {signal: handler}."""
    _Signals.armed = armed
    if armed:
        _Signals.received = None

    def on_signal(signum, frame):
        if _Signals.received is None:
            _Signals.received = signum
            if _Signals.armed:
                raise Interrupted(signum)

    return {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}


def received_signal() -> int | None:
    """The signal received since handle_signals(), or None."""
    return _Signals.received


def raise_if_interrupted() -> None:
    """Raise Interrupted if a signal came (in case the code it landed in swallowed it: an FMU
    reports a Python exception as a failed call)."""
    if _Signals.received is not None:
        raise Interrupted(_Signals.received)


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
    acceptance = None
    acc = scenario.acceptance
    if acc.standard:
        cset = criteria.find_set(acc.standard)
        if cset is not None:
            acceptance = criteria.evaluate_criteria(figures, cset, scenario.simulation.speed_kmh,
                                                    acc.parameters)
        else:
            acceptance = metrics.evaluate_acceptance(figures[0], acc.standard,
                                                     scenario.simulation.speed_kmh)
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
                                    if per_arm else None)
            pants.append({"name": pname, **{key: fig[key] for key in metrics.FIGURES}})
        windows.append({"name": name, "start_m": lo, "end_m": hi, "pantographs": pants})
    return windows or None


def write_outputs(out_dir, result, scenario, figures, acceptance, plot=True, catenary=None,
                  windows=None):
    """metrics.json, timeseries.csv and report.png, replacing ``out_dir`` atomically.
    ``catenary`` (the loaded description) gives the support and dropper lines of the plot; by
    default they are the result's own (the co-simulation knows only the uplift it observed); a
    line also gives its section ends and overlaps. ``windows``: window_figures() or None."""
    out_dir = Path(os.path.abspath(out_dir))
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = tempdirs.make_dir(out_dir.parent, f".{out_dir.name}.tmp-")
    try:
        report.write_metrics_json(tmp / "metrics.json", figures, acceptance, result.run, windows)
        cols = {"t_s": result.t}
        for k in range(len(result.names)):
            i = k + 1
            cols.update({f"x_{i}_m": result.x[:, k], f"F_{i}_N": result.F[:, k],
                         f"w_{i}_m": result.w[:, k], f"y_head_{i}_m": result.y_head[:, k]})
        cols["uplift_max_m"] = result.uplift.max(axis=1)
        cols["n_slack"] = result.n_slack.astype(float)
        report.write_timeseries_csv(tmp / "timeseries.csv", cols)
        if plot:
            a = scenario.analysis
            pants = [{"name": n, "x_m": result.x[:, k], "F_N": result.F[:, k],
                      "F_filtered_N": metrics.lowpass_filter(result.t, result.F[:, k], a.lowpass_hz),
                      "w_m": result.w[:, k], "figures": figures[k]}
                     for k, n in enumerate(result.names)]
            sx, dx = ((catenary.support_x, catenary.dropper_x) if catenary is not None
                      else (result.support_x, result.dropper_x))
            report.write_report_png(tmp / "report.png", pants, support_x=sx,
                                    dropper_x=dx, window_m=(a.start_m, a.end_m),
                                    uplift_m=_window_uplift(result, a), acceptance=acceptance,
                                    title=f"{scenario.path.name}: {result.run.get('master')}",
                                    parameters=run_parameters(scenario, result),
                                    **_line_marks(catenary))
        raise_if_interrupted()
        tempdirs.replace_dir(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def _window_uplift(result, analysis):
    """Uplift [m] per sample: the maximum over the steady arms in the analysis window (the
    co-simulation's catenary FMU reports that maximum already, as its one column)."""
    import numpy as np
    u, sx = result.uplift, np.asarray(result.support_x, dtype=float)
    if u.shape[1] == 0:
        return None
    if u.shape[1] == len(sx):
        inside = (sx >= analysis.start_m) & (sx <= analysis.end_m)
        if inside.any():
            u = u[:, inside]
    return u.max(axis=1)


def run_parameters(scenario, result) -> dict:
    """What a report sheet states about the run: {label: text}."""
    import importlib.metadata
    sim, a = scenario.simulation, scenario.analysis
    try:
        version = importlib.metadata.version("modalcat")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    pants = "; ".join(
        f"{p.name}: {'built-in' if p.is_builtin else Path(p.fmu).name}"
        + (" " + ", ".join(f"{k}={v:g}" for k, v in p.params.items()) if p.params else "")
        + f" from x0={p.x0_m:g} m" for p in scenario.pantographs)
    return {"speed": f"{sim.speed_kmh:g} km/h",
            "catenary": Path(scenario.catenary_file).name if scenario.catenary_file
            else "built-in EN 50318:2002 reference",
            "pantograph": pants,
            "step": f"{sim.macro_step_s * 1e3:g} ms ({result.run.get('master')}"
                    + ("; contact solved in the catenary" if result.run.get("contact") == "catenary"
                       else "") + ")",
            "cut-off": f"modes to {sim.f_cutoff_hz:g} Hz",
            "filter": f"low-pass {a.lowpass_hz:g} Hz; window {a.start_m:g}-{a.end_m:g} m",
            "ModalCat": version}


def _line_marks(desc):
    """Section ends and overlaps of a line for the report (nothing for one catenary)."""
    if not isinstance(desc, Line):
        return {}
    return {"section_ends_m": sorted({x for s in desc.sections for x in (s.start_m, s.end_m)}),
            "overlaps_m": [(o.start_m, o.end_m) for o in desc.overlaps]}


class Progress:
    """A one-line progress bar on stderr (only on a terminal, and only after 2 s); raises
    Interrupted if a signal came."""

    def __init__(self, label, stream=None):
        stream = sys.stderr if stream is None else stream     # the stderr of now, not of import
        self.label, self.stream, self.t0 = label, stream, time.perf_counter()
        self.enabled = hasattr(stream, "isatty") and stream.isatty()
        self.shown = False

    def __call__(self, fraction):
        raise_if_interrupted()
        if not self.enabled or time.perf_counter() - self.t0 < 2.0:
            return
        n = int(30 * fraction)
        self.stream.write(f"\r{self.label} [{'#' * n}{'.' * (30 - n)}] {100 * fraction:5.1f} %")
        self.stream.flush()
        self.shown = True

    def done(self):
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()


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


def format_comparison(rows):
    lines = ["co-simulation against the monolithic reference",
             f"{'pantograph':12s} {'figure':16s} {'cosim':>10s} {'monolithic':>11s} {'diff':>9s} {'rel %':>8s}"]
    for r in rows:
        lines.append(f"{r['pantograph']:12s} {r['figure']:16s} {r['cosim']:10.3f} {r['monolithic']:11.3f} "
                     f"{r['difference']:9.3f} {100 * r['relative']:8.3f}")
    return "\n".join(lines)
