"""The results directory of a run: metrics.json, timeseries.csv and report.png, replacing the
output directory atomically (cosim.process.tempdirs)."""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from fmu_catenary.line import Line

from cosim.assess.figures import lowpass_filter
from cosim.output.files import write_metrics_json, write_timeseries_csv
from cosim.output.report import ReportSheet, report_figure, write_report_png
from cosim.process import tempdirs
from cosim.process.signals import raise_if_interrupted
from cosim.version import installed_version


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
        write_metrics_json(tmp / "metrics.json", figures, acceptance, result.run, windows)
        cols = {"t_s": result.t}
        for k in range(len(result.names)):
            i = k + 1
            cols.update({f"x_{i}_m": result.x[:, k], f"F_{i}_N": result.F[:, k],
                         f"w_{i}_m": result.w[:, k], f"y_head_{i}_m": result.y_head[:, k]})
        cols["uplift_max_m"] = result.uplift.max(axis=1)
        cols["n_slack"] = result.n_slack.astype(float)
        write_timeseries_csv(tmp / "timeseries.csv", cols)
        if plot:
            write_report_png(tmp / "report.png", _report_sheet(result, scenario, figures, acceptance,
                                                             catenary, windows))
        raise_if_interrupted()
        tempdirs.replace_dir(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def run_report(result, scenario, figures, acceptance, catenary=None, windows=None):
    """The figure of report.png (a matplotlib ``Figure``); arguments as :func:`write_outputs`."""
    return report_figure(_report_sheet(result, scenario, figures, acceptance, catenary, windows))


def _report_sheet(result, scenario, figures, acceptance, catenary, windows) -> ReportSheet:
    """What the report sheet of a run shows (cosim.output.report.ReportSheet)."""
    a = scenario.analysis
    pants = [{"name": n, "x_m": result.x[:, k], "F_N": result.F[:, k],
              "F_filtered_N": lowpass_filter(result.t, result.F[:, k], a.lowpass_hz),
              "w_m": result.w[:, k], "figures": figures[k]}
             for k, n in enumerate(result.names)]
    sx, dx = ((catenary.support_x, catenary.dropper_x) if catenary is not None
              else (result.support_x, result.dropper_x))
    return ReportSheet(pants, window_m=(a.start_m, a.end_m), uplift_m=_window_uplift(result, a),
                       support_x=sx, dropper_x=dx, acceptance=acceptance,
                       title=f"{scenario.path.name}: {result.run.get('master')}",
                       parameters=run_parameters(scenario, result),
                       windows=[(w["name"], w["start_m"], w["end_m"]) for w in windows or ()],
                       **_line_marks(catenary))


def _window_uplift(result, analysis):
    """Uplift [m] per sample: the maximum over the steady arms in the analysis window (the
    co-simulation's catenary FMU reports that maximum already, as its one column)."""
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
    sim, a = scenario.simulation, scenario.analysis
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
            "ModalCat": installed_version()}


def _line_marks(desc):
    """Section ends and overlaps of a line for the report (nothing for one catenary)."""
    if not isinstance(desc, Line):
        return {}
    return {"section_ends_m": sorted({x for s in desc.sections for x in (s.start_m, s.end_m)}),
            "overlaps_m": [(o.start_m, o.end_m) for o in desc.overlaps]}

