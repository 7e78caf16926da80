"""The scenario runner: ``modalcat run``'s co-simulation of a :class:`cosim.inputs.scenario.Scenario`.

Short by design: :func:`cosim.system.wiring.open_system` describes the system (components, parameters,
connections, computed inputs, static start), :class:`cosim.engine.master.Master` steps it, a
:class:`cosim.engine.observers.Recorder` records it, and this module turns the records into a
:class:`CosimResult`.  The engine's names are re-exported here for existing callers.
"""
from __future__ import annotations

import math
import time as _time
from collections.abc import Mapping
from typing import Any

import numpy as np

from fmu_catenary import contract as cat_c

from cosim.engine.master import Master
from cosim.engine.observers import Recorder
from cosim.errors import InputError
from cosim.run.results import RunResult, n_steps_for
from cosim.system.wiring import PositionCheck, open_system
from cosim.inputs.scenario import check_against_catenary

__all__ = ["CosimResult", "run_scenario_cosim", "DEFAULT_SECTION_END_M"]

DEFAULT_SECTION_END_M = cat_c.DEFAULT_SECTION_END_M


class CosimResult(RunResult):
    """Time series of a co-simulated scenario: a :class:`cosim.run.results.RunResult` (the type the
    monolithic reference returns, so the CLI treats both alike), samples at t_i = i·h.

    ``names`` (pantographs, scenario order); ``t`` (n,) [s]; ``x``, ``F``, ``w``, ``y_head``
    (n, P): position [m], contact force [N] (>= 0, pressing), contact-wire height at the contact
    point [m], head height [m] (NaN for a displacement-in pantograph, which does not report it);
    ``uplift`` (n, 1) [m]: the catenary FMU's ``uplift_max`` output — the largest
    registration-arm uplift over ALL arms of the section (the FMU has no per-arm outputs), given
    one column whose ``support_x`` is the centre of the analysis window so that the metrics code
    keeps it (see ``run["uplift_source"]``); (n, 0) if the FMU has no such output; ``n_slack``
    (n,) int (zeros if the FMU has no ``n_slack`` output); ``support_x``/``dropper_x`` empty
    unless given to run_scenario_cosim; ``run``: run information (see run_scenario_cosim), also
    available as ``info``.
    """

    @property
    def info(self) -> dict:
        return self.run

    @property
    def uplift_max(self) -> np.ndarray | None:
        """(n,) largest support uplift [m] reported by the catenary FMU, or None."""
        return self.uplift[:, 0] if self.uplift.shape[1] else None




def _check_coverage(system, planned: int) -> None:
    """Every pantograph must cross the whole analysis window within the planned steps (known
    before the run: positions are x0 + v·t, checked every step); InputError otherwise."""
    a = system.scenario.analysis
    end_t = planned * system.h
    for p in system.pantographs:
        reach = p.x0 + system.v * end_t
        if reach < a.end_m:
            raise InputError.at(system.file, f"{p.key}.x0_m", p.x0,
                                f"pantograph {p.name!r} reaches only x = {reach:.6g} m by the "
                                f"end of the run (t = {end_t:.6g} s), before analysis.end_m = "
                                f"{a.end_m!r}")


def run_scenario_cosim(scenario, fmus: Mapping[str, Any] | None = None, progress=None, *,
                       ordering: str | None = None, support_x=None,
                       dropper_x=None) -> CosimResult:
    """Co-simulate a :class:`cosim.inputs.scenario.Scenario` through its FMUs and return the series.

    ``fmus``: {"ModalCatenary": path, "LumpedPantograph": path} ("catenary"/"pantograph" are
    accepted as keys too); None = cosim.fmus.build.cached_fmus() (built on first use).
    ``progress(fraction)`` is called every ~1 % of the macro steps.  ``ordering`` overrides
    ``scenario.simulation.master``.  ``support_x`` / ``dropper_x`` [m] (from the catenary
    description, if the caller has it) are only passed through to the result for the report.
    The system (wiring, static start, position checks) is cosim.system's.

    Duration: ``simulation.duration_s``, else until the leading pantograph (largest x0) reaches
    the end of the section: the catenary FMU's output ``section_end`` [m] if it has one, else
    DEFAULT_SECTION_END_M = 600 m.  Steps: cosim.run.results.n_steps_for (floor(duration /
    macro_step_s), as the monolithic reference).  A pantograph that would not cross the whole
    analysis window is refused before stepping.  If the catenary FMU has outputs
    ``section_start``, ``section_end`` and ``wave_speed`` [m/s],
    cosim.inputs.scenario.check_against_catenary is applied.

    ``run`` (alias ``info``): wall_s (the stepping loop), init_s (loading + initialisation),
    simulated_s, real_time_factor (simulated_s / wall_s: > 1 is faster than real time),
    macro_step_s, macro_steps, master, modes_contact_wire / modes_messenger (the catenary FMU's
    outputs ``n_modes_contact`` / ``n_modes_messenger``, None if it has none), section_end_m,
    section_end_source ("fmu" | "default" | "duration"), pantographs (per pantograph: kind,
    static_init, F_static_N), fmus (paths), uplift_source.

    Errors: a problem with a user-given FMU, mapping or position raises cosim.errors.InputError
    naming the scenario file and key; a failing slave during the run raises FmuError
    "NAME at t=T s: MESSAGE".  Every instance is freed.
    """
    t_start = _time.perf_counter()
    sim = scenario.simulation
    system = open_system(scenario, fmus, ordering=ordering)
    try:
        cat, pants = system.catenary, system.pantographs
        rec = Recorder(system.signals, system.signal_names)
        planned = None
        if sim.duration_s is not None:
            planned = n_steps_for(scenario, DEFAULT_SECTION_END_M)
        master = Master(system.slaves, system.h, connections=system.connections,
                        computed=system.computed, ordering=system.ordering, order=system.order,
                        observers=[rec, PositionCheck(system)], progress=progress)
        master.initialize(planned_steps=planned, init_values=system.init_values(),
                          init_order=system.init_order)

        extra = {name: cat.get(name) for name in cat_c.SECTION_OUTPUTS
                 if cat.has(name, "output") or cat.has(name, "calculatedParameter")}
        section_end, source = DEFAULT_SECTION_END_M, "default"
        if "section_end" in extra:
            section_end, source = float(extra["section_end"]), "fmu"
        if {"section_start", "section_end", "wave_speed"} <= set(extra):
            check_against_catenary(scenario, wave_speed_mps=float(extra["wave_speed"]),
                                   section_start_m=float(extra["section_start"]),
                                   section_end_m=float(extra["section_end"]))
        if planned is None:
            lead = max(pants, key=lambda p: p.x0)
            if not lead.x0 < section_end:
                raise InputError.at(system.file, f"{lead.key}.x0_m", lead.x0,
                                    f"not before the section end {section_end:.6g} m")
            planned = n_steps_for(scenario, section_end)
        else:
            source = "duration"
        _check_coverage(system, planned)
        rec.reserve(planned + 1)
        init_s = _time.perf_counter() - t_start

        t0 = _time.perf_counter()
        master.run(planned)
        wall = _time.perf_counter() - t0
        master.terminate()
        return _result(system, rec, master, wall, init_s, section_end, source, extra,
                       support_x, dropper_x)
    finally:
        system.close()


def _result(system, rec, master, wall, init_s, section_end, source, extra, support_x,
            dropper_x) -> CosimResult:
    pants = system.pantographs
    data = rec.as_dict()
    n_rows = rec.t.shape[0]
    nan = np.full(n_rows, np.nan)

    def cols(prefix):
        return np.column_stack([data.get(f"{prefix}_{p.k}", nan) for p in pants])

    a = system.scenario.analysis
    if system.has_uplift:
        uplift = data["uplift_max"].copy()[:, None]
        uplift_x = np.array([0.5 * (a.start_m + a.end_m)])
        uplift_source = ("catenary FMU output uplift_max over the registration arms in the "
                         "analysis window" if system.uplift_window else
                         "catenary FMU output uplift_max: the largest uplift over all "
                         "registration arms of the section, not only those in the window")
    else:
        uplift, uplift_x, uplift_source = np.zeros((n_rows, 0)), np.zeros(0), None
    simulated = master.time
    info = {
        "wall_s": wall, "init_s": init_s, "simulated_s": simulated,
        "real_time_factor": simulated / wall if wall > 0 else math.inf,
        "macro_step_s": system.h, "macro_steps": master.n, "master": system.ordering,
        "contact": system.contact,
        "modes_contact_wire": _int_or_none(extra.get("n_modes_contact")),
        "modes_messenger": _int_or_none(extra.get("n_modes_messenger")),
        "section_end_m": section_end, "section_end_source": source,
        "pantographs": [{"name": p.name, "kind": p.kind, "static_init": p.static_init,
                         "F_static_N": p.F_start} for p in pants],
        "fmus": {s.name: s.path for s in system.slaves},
        "uplift_source": uplift_source,
    }
    n_slack = (data["n_slack"].astype(int) if system.slack_var is not None
               else np.zeros(n_rows, dtype=int))
    return CosimResult(
        names=[p.name for p in pants],
        support_x=uplift_x if system.has_uplift else np.asarray(
            support_x if support_x is not None else (), dtype=float),
        dropper_x=np.asarray(dropper_x if dropper_x is not None else (), dtype=float),
        t=rec.t.copy(), x=cols("x"), F=cols("F"), w=cols("w"), y_head=cols("y"),
        uplift=uplift, n_slack=n_slack, run=info)


def _int_or_none(value):
    return None if value is None else int(value)
