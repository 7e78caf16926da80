"""The public Python API: :func:`run` a scenario, :func:`evaluate` any contact force.

``modalcat run`` (cosim/cli.py) goes through :func:`run_loaded` too, so a script, a notebook
and the command give the same figures bit for bit.  Units: SI (s, m, N), uplift in mm in the
figures, speeds in km/h.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from fmu_catenary import CatenaryInputError
from fmu_catenary.line import build_model, load_description

from cosim.assess import evaluate as assess
from cosim.assess.tables import format_comparison, format_table
from cosim.inputs.overrides import overridden
from cosim.inputs.scenario import (DEFAULT_ANALYSIS_END_M, DEFAULT_ANALYSIS_START_M,
                                   DEFAULT_LOWPASS_HZ, Scenario)
from cosim.engine.fmu_slave import FmuError
from cosim.output.progress import Progress
from cosim.output.results_dir import check_owned, run_report, write_outputs
from cosim.run.checks import check_output, check_scenario
from cosim.run.cosimulation import run_scenario_cosim
from cosim.run.monolithic import check_monolithic, run_monolithic
from cosim.run.results import RunResult

__all__ = ["Result", "Assessment", "run", "run_loaded", "evaluate"]


@dataclass(frozen=True, repr=False)
class Result:
    """What a run gives.

    ``figures``: one dict per pantograph, ``{"name", "mean_N", "std_N", "stat_max_N",
    "stat_min_N", "max_N", "min_N", "uplift_max_mm", "loss_of_contact_pct"}`` (the
    ``pantographs`` of metrics.json); ``acceptance``: the verdict ``{"standard", "speed_kmh",
    "passed", "rows"}`` (None when the scenario names no standard); ``windows``: the figures per
    overlap and section of a line (None for one catenary); ``series``: the time series
    (:class:`cosim.run.results.RunResult`, one sample per macro step); ``comparison``: rows
    against the monolithic reference (``compare_monolithic=True`` only).
    """
    scenario: Scenario
    figures: list
    acceptance: dict | None
    series: RunResult
    windows: list | None = None
    comparison: list | None = None
    catenary: Any = field(default=None, repr=False)   # the loaded catenary or line description

    @property
    def passed(self) -> bool | None:
        """The acceptance verdict (None without a standard)."""
        return None if self.acceptance is None else bool(self.acceptance["passed"])

    def __repr__(self) -> str:
        figs = "; ".join(f"{f['name']}: mean {f['mean_N']:.2f} N, sigma {f['std_N']:.2f} N"
                         for f in self.figures)
        verdict = "" if self.acceptance is None else f", {self.acceptance['standard']} passed={self.passed}"
        return f"<Result {self.scenario.path.name} ({self.info.get('master')}): {figs}{verdict}>"

    @property
    def t(self) -> np.ndarray:
        """(n,) time [s]."""
        return self.series.t

    @property
    def x(self) -> np.ndarray:
        """(n, pantographs) position along the section [m]."""
        return self.series.x

    @property
    def F(self) -> np.ndarray:
        """(n, pantographs) raw contact force [N], upward on the wire."""
        return self.series.F

    @property
    def w(self) -> np.ndarray:
        """(n, pantographs) contact-wire height at the contact [m], upward from nominal."""
        return self.series.w

    @property
    def y_head(self) -> np.ndarray:
        """(n, pantographs) pantograph head height [m]."""
        return self.series.y_head

    @property
    def uplift(self) -> np.ndarray:
        """(n, columns) support uplift [m]: one column per registration arm at ``support_x``
        (monolithic), or one column, the largest over the arms in the window (co-simulation)."""
        return self.series.uplift

    @property
    def support_x(self) -> np.ndarray:
        """Position of each ``uplift`` column [m] (the window centre for the co-simulation's)."""
        return self.series.support_x

    @property
    def info(self) -> dict:
        """The ``run`` object of metrics.json (wall_s, macro_step_s, master, ...)."""
        return self.series.run

    def summary(self) -> str:
        """The text ``modalcat run`` prints: the figures and verdict, per window, the
        comparison with the monolithic reference, and one line on the run."""
        parts = [format_table(self.figures, self.acceptance)]
        for w in self.windows or ():
            parts.append(f"\n{w['name']}: {w['start_m']:g} - {w['end_m']:g} m\n"
                         + format_table(w["pantographs"]))
        if self.comparison:
            parts.append(format_comparison(self.comparison))
        r = self.info
        parts.append(f"{r['master']}: {r['simulated_s']:.3f} s simulated in {r['wall_s']:.2f} s "
                     f"({r['real_time_factor']:.1f}x real time), {r['macro_steps']} steps of "
                     f"{r['macro_step_s'] * 1e3:g} ms")
        return "\n".join(parts)

    def plot(self):
        """The report sheet of report.png as a matplotlib ``Figure`` (force, wire height and
        uplift against position, the figures against their ranges)."""
        return run_report(self.series, self.scenario, self.figures, self.acceptance,
                          self.catenary, self.windows)

    def write(self, out_dir, *, plot: bool = True, animation=None) -> Path:
        """Write metrics.json, timeseries.csv, (``plot``) report.png and (``animation``, a
        callable writing a GIF to the path it is given) animation.gif into ``out_dir``,
        replacing it atomically; returns its absolute path.  A directory holding anything but
        ModalCat's own results is refused (InputError), nothing lost."""
        out = check_output(str(out_dir), "<Python>", "out")
        check_owned(out, "<Python>", "out", out_dir)
        return write_outputs(out, self.series, self.scenario, self.figures, self.acceptance,
                             plot=plot, catenary=self.catenary, windows=self.windows,
                             animation=animation)


def run(scenario, *, set: Mapping[str, Any] | None = None, monolithic: bool = False,
        compare_monolithic: bool = False, master: str | None = None, out=None) -> Result:
    """Run a scenario and assess it.

    ``scenario``: a scenario TOML file (path) or a loaded :class:`cosim.inputs.scenario.Scenario`.
    ``set``: {dotted key: value} changes of the file, as ``modalcat run --set`` and the ``key``
    of a study's ``[[vary]]`` (``{"simulation.speed_kmh": 300, "catenary.contact_wire.tension_N":
    22e3}``). ``monolithic``: step the physics cores directly (the reference, built-in
    pantographs only) instead of the FMUs; ``compare_monolithic``: both, the co-simulation
    assessed and compared. ``master``: "jacobi" or "gauss-seidel" instead of the scenario's
    ``simulation.master``. ``out``: also write the results directory there.
    Raises :class:`cosim.errors.InputError` (a ``ValueError``, one line naming file, key and
    value) on bad input, before any work.
    """
    if isinstance(scenario, Scenario):
        if set:
            raise ValueError("set= changes a scenario file: pass its path, not a loaded Scenario")
        result = run_loaded(scenario, monolithic=monolithic,
                            compare_monolithic=compare_monolithic, master=master)
    else:
        with overridden(scenario, set or {}, where="set") as loaded:
            result = run_loaded(loaded, monolithic=monolithic,
                                compare_monolithic=compare_monolithic, master=master)
    if out is not None:
        result.write(out)
    return result


def run_loaded(scenario: Scenario, *, monolithic: bool = False, compare_monolithic: bool = False,
               master: str | None = None, catenary=None) -> Result:
    """:func:`run` for a loaded scenario; ``catenary``: its description if already checked
    (:func:`cosim.run.checks.check_scenario`), else checked here."""

    cat = check_scenario(scenario) if catenary is None else catenary
    runs = {}
    if monolithic or compare_monolithic:
        check_monolithic(scenario)      # built-in pantographs only, refused before any work
        bar = Progress("monolithic")
        runs["monolithic"] = run_monolithic(scenario, progress=bar)
        bar.done()
    if not monolithic:
        bar = Progress("co-simulation")
        try:
            runs["cosim"] = run_scenario_cosim(scenario, progress=bar, support_x=cat.support_x,
                                               dropper_x=cat.dropper_x, ordering=master)
        except FmuError as exc:
            cause = _catenary_input_error(exc, scenario)
            if cause is not None:
                raise cause from None
            raise
        bar.done()
    series = runs["monolithic" if monolithic else "cosim"]
    figures, acceptance = assess.evaluate(series, scenario)
    comparison = None
    if compare_monolithic:
        mono_figures, _ = assess.evaluate(runs["monolithic"], scenario)
        comparison = assess.compare(figures, mono_figures)
        series.run["compare_monolithic"] = comparison
        series.run["monolithic_wall_s"] = runs["monolithic"].run["wall_s"]
    return Result(scenario=scenario, figures=figures, acceptance=acceptance, series=series,
                  windows=assess.window_figures(series, scenario, cat), comparison=comparison,
                  catenary=cat)


def _catenary_input_error(exc, scenario):
    """The catenary FMU failed: the core's own one-line reason if the catenary description is
    the cause (a bad catenary, refused by its set-up at t = 0, or droppers too stiff for the
    macro step, refused when they first reach their limit: the same messages as on the
    monolithic path), else None."""
    if not (exc.slave or "").startswith("catenary"):
        return None
    try:
        model = build_model(load_description(scenario.catenary_file),
                            scenario.simulation.f_cutoff_hz, len(scenario.pantographs))
        model.check_step(scenario.simulation.macro_step_s)
    except CatenaryInputError as cause:
        return cause
    return None


@dataclass(frozen=True)
class Assessment:
    """The figures of recorded contact forces and their verdict (see :func:`evaluate`)."""
    figures: list
    acceptance: dict | None

    @property
    def passed(self) -> bool | None:
        return None if self.acceptance is None else bool(self.acceptance["passed"])

    def table(self) -> str:
        """The fixed-width table ``modalcat run`` prints."""
        return format_table(self.figures, self.acceptance)


def evaluate(t, x, F, *, uplift_m=None, standard: str | None = None,
             speed_kmh: float | None = None, start_m: float = DEFAULT_ANALYSIS_START_M,
             end_m: float = DEFAULT_ANALYSIS_END_M, lowpass_hz: float = DEFAULT_LOWPASS_HZ,
             parameters: Mapping[str, float] | None = None, names=None) -> Assessment:
    """Assess contact forces from any tool with ModalCat's own method (docs/evaluation.md);
    ``modalcat evaluate`` is the same for a CSV file.

    ``t`` (n,) [s] uniform time grid; ``x``, ``F`` (n,) or (n, pantographs): position [m] and
    raw contact force [N]; ``uplift_m`` None or (n,) [m], the largest support uplift over the
    registration arms in the window (without it the uplift figure is None and fails a
    standard). Window ``start_m <= x <= end_m`` [m], low-pass ``lowpass_hz`` [Hz].
    ``standard``: None (figures only), "EN 50318:2002" (``speed_kmh`` 250 or 300) or a criteria
    set ("TSI ENE AC", ...; ``parameters`` override the set's). ``names``: P1, P2, ... by
    default. Raises ValueError for arrays, window or standard that do not fit.
    """
    figures, acceptance = assess.evaluate_series(
        t, x, F, uplift_m, start_m=start_m, end_m=end_m, lowpass_hz=lowpass_hz,
        standard=standard, speed_kmh=speed_kmh, names=names, parameters=dict(parameters or {}))
    return Assessment(figures=figures, acceptance=acceptance)
