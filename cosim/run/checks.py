"""From a scenario to its results: check, run (co-simulation or monolithic), evaluate, write.

Outputs go to a temporary sibling directory (``.NAME.tmp-<pid>.<host>-*``) that replaces the
output directory in one atomic exchange only when every file is written, so a failed run never
leaves something that looks like a result, and a reader sees the old or the new results, never a
mixture (cosim.process.tempdirs).  Signals: :func:`handle_signals` turns SIGINT/SIGTERM into
:class:`Interrupted`, raised once, and remembers the signal whatever code it lands in.
"""
from __future__ import annotations

import os
from pathlib import Path


from fmu_catenary import resources
from fmu_catenary.line import Line, extent, load_description
from fmu_pantograph import PantographInputError

from cosim.process import tempdirs
from cosim.errors import InputError
from cosim.run.results import n_steps_for
from cosim.inputs.scenario import check_against_catenary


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
    from cosim.run.monolithic import builtin_pantograph
    for k, p in enumerate(scenario.pantographs, start=1):
        if p.mapping is None:
            try:
                builtin_pantograph(p.params, scenario.simulation.speed_kmh)
            except PantographInputError as exc:   # "KEY = VALUE: reason"
                raise InputError(f"{file}: [[pantograph]][{k}].params.{exc}") from None
    sim = scenario.simulation
    duration = n_steps_for(scenario, end) * sim.macro_step_s
    sections = [s.catenary for s in cat.sections] if isinstance(cat, Line) else [cat]
    try:                      # a line's sections are all held at once (resources.estimate_line)
        resources.check(sections, sim.f_cutoff_hz, len(scenario.pantographs),
                        sim.macro_step_s, duration,
                        where=f"{file}: simulation.f_cutoff_hz = {sim.f_cutoff_hz!r}",
                        where_run=f"{file}: simulation.macro_step_s = {sim.macro_step_s!r}",
                        reached=_reached(cat, scenario, duration) if isinstance(cat, Line) else None)
    except resources.ResourceError as exc:
        raise InputError(str(exc)) from None
    return cat


def _reached(line, scenario, duration_s: float) -> list:
    """Per tension section: does a pantograph reach it during the run (from the rearmost x0
    to the foremost x0 + speed * duration, a span of margin each way)?"""
    x0 = [p.x0_m for p in scenario.pantographs]
    lo, hi = min(x0), max(x0) + scenario.simulation.speed_mps * duration_s
    out = []
    for s in line.sections:
        sec = s.catenary.section
        margin = (sec.extra_spans + 1) * sec.span_length_m
        out.append(s.start_m - margin <= hi and s.end_m + margin >= lo)
    return out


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


