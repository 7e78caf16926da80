"""Checks before a run that need more than the scenario file: the catenary or line it names
(wave speed, section bounds, duration), the built-in pantograph parameters, the estimated memory,
the output directory, what ``--animate`` can show; and after it, the plausibility of the result
(contact lost on most of the window).  Every refusal is an InputError naming file, key, value."""
from __future__ import annotations

import os
from pathlib import Path


from fmu_catenary import resources
from fmu_catenary.line import Line, extent, load_description
from fmu_pantograph import PantographInputError

from cosim.process import tempdirs
from cosim.assess.evaluate import holds_support
from cosim.errors import InputError
from cosim.run.results import n_steps_for
from cosim.inputs.scenario import check_against_catenary
from cosim.run.monolithic import builtin_pantograph


def _check_pythonfmu_resources(file: str, k: int, fmu: str) -> None:
    """InputError if pantograph k's FMU is a pythonfmu FMU whose resources lack the slave
    module: loading it would crash the process (cosim.engine.fmu_slave)."""
    import zipfile

    from cosim.engine.fmu_slave import pythonfmu_resources_problem
    from cosim.inputs.scenario import BUILTIN
    if fmu == BUILTIN:
        return
    try:
        with zipfile.ZipFile(fmu) as z:
            problem = pythonfmu_resources_problem(z)
    except (OSError, zipfile.BadZipFile):
        return                      # not readable as an FMU: FmuSlave says so when it loads
    if problem is not None:
        raise InputError.at(file, f"[[pantograph]][{k}].fmu", reason=f"{fmu}: {problem}")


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
    for k, p in enumerate(scenario.pantographs, start=1):
        _check_pythonfmu_resources(file, k, p.fmu)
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
    _check_window_has_support(scenario, cat)
    return cat


def _check_window_has_support(scenario, cat) -> None:
    """InputError if the analysis window holds no registration arm: the uplift at the supports
    (one of the EN 50318 figures) has nothing to be taken over."""
    a = scenario.analysis
    if holds_support(cat.support_x, a.start_m, a.end_m):
        return
    xs = sorted(float(x) for x in cat.support_x)
    below = [x for x in xs if x < a.start_m]
    above = [x for x in xs if x > a.end_m]
    near = " and ".join(f"{x:g} m" for x in (below[-1:] + above[:1]))
    raise InputError.at(str(scenario.path), "analysis.end_m", a.end_m,
                        f"the analysis window {a.start_m:g}-{a.end_m:g} m holds no registration "
                        f"arm (the nearest at {near}), so the uplift at the supports has none "
                        "to be taken over: widen the window to include one")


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
    """Before the run: ``out_dir`` must be a directory or creatable, in a writable directory
    (a mount point: writable itself).  Creates its parents, removes the leftovers of dead runs
    beside it (tempdirs.repair_dir) and returns the absolute path, symbolic links resolved (the
    results replace the directory, never the user's link).  Raises InputError "FILE: KEY =
    VALUE: reason"."""
    out = Path(os.path.realpath(Path(out_dir).expanduser()))

    def bad(reason):
        return InputError.at(file, key, str(out_dir), reason)

    if os.path.lexists(out) and not out.is_dir():
        raise bad("exists and is not a directory")
    up = out if out.is_dir() and tempdirs.is_mount(out) else out.parent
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




def check_animation(scenario, cat) -> None:
    """Before the run: ``--animate`` draws the frames of a monolithic run of one catenary
    (cosim.output.animation), so a line of tension sections or a pantograph FMU is an
    InputError naming it."""
    file = str(scenario.path)
    if isinstance(cat, Line):
        raise InputError.at(file, "catenary.file", str(scenario.catenary_file),
                            "--animate draws one catenary section; this is a line of "
                            f"{len(cat.sections)} tension sections (run without --animate)")
    for k, p in enumerate(scenario.pantographs, start=1):
        if not p.is_builtin:
            raise InputError.at(file, f"[[pantograph]][{k}].fmu", p.fmu,
                                f"pantograph {p.name!r}: --animate draws a monolithic run, "
                                "which steps only the built-in pantograph, not an FMU (run "
                                "without --animate)")


#: exit status of a run that ran to its end but lost contact on most of the analysis window
LOST_CONTACT_EXIT = 4
#: more than this share of the window's samples without contact is no result [%]
MAX_LOSS_OF_CONTACT_PCT = 50.0


def lost_contact(figures, scenario) -> str | None:
    """After the run: None, or one line saying which pantograph lost contact on more than
    MAX_LOSS_OF_CONTACT_PCT of the analysis window (a pantograph that mostly flies is a wrong
    model or parameter, not a result to report as normal)."""
    a = scenario.analysis
    for fig in figures:
        loss = fig["loss_of_contact_pct"]
        if loss > MAX_LOSS_OF_CONTACT_PCT:
            return (f"{scenario.path}: pantograph {fig['name']!r} lost contact on {loss:.0f} % of "
                    f"the analysis window {a.start_m:g}-{a.end_m:g} m (mean contact force "
                    f"{fig['mean_N']:.1f} N): not a plausible result (more than "
                    f"{MAX_LOSS_OF_CONTACT_PCT:g} %); check the pantograph's parameters")
    return None
