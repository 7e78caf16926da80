"""Export a scenario as an SSP 1.0 package (System Structure and Parameterization) and run one.

``export_ssp(scenario, "OUT.ssp", fmus)`` (CLI: ``modalcat export-ssp SCENARIO.toml OUT.ssp``)
serialises the system that ``modalcat run`` executes (:func:`cosim.system.wiring.open_system`: the same
components, parameters, connections and static start).  The zip holds

* ``SystemStructure.ssd``: one system with a component ``catenary`` (``ModalCatenary.fmu``)
  and one component per ``[[pantograph]]`` (named as in the scenario), their connectors, the
  connections, and per component one inline ``ssv:ParameterSet`` named
  :data:`PARAMETER_SET` (``initialValues``; names = FMU variable names) with every parameter and
  the start value of every coupling input; a ``DefaultExperiment`` (start 0, stop = the
  scenario's duration) with two annotations: the fixed step (``osp:FixedStepAlgorithm
  baseStepSize``, read by libcosim) and the algorithm (``org.modalcat.cosimulation``:
  ``<mc:CoSimulation algorithm="jacobi" stepSize=... scenarioMaster=... scenarioStepSize=...>``);
* ``resources/ModalCatenary.fmu``, ``resources/LumpedPantograph.fmu`` (shared by all built-in
  pantographs) and any contract-following or third-party pantograph FMU of the scenario.

Connections, for pantograph k = 1..n (the plain connections, fmu_*/contract.py)::

    P_k.x -> catenary.x_k     P_k.F_contact -> catenary.F_k     catenary.w_k -> P_k.w_wire

Parameters: catenary ``f_cutoff_hz``, ``n_pantographs``, the uplift window and, with a
``[catenary] file``, ``catenary_file``; pantographs ``speed_kmh``, ``x0``,
``internal_contact = true`` and the ``[pantograph.params]`` overrides.  Start values (the static
start of ``modalcat run``, computed at export through the FMUs): catenary ``x_k`` = x0 and
``F_k`` = the equilibrium contact force, pantograph ``w_wire`` = the wire's static height there.

Choices (documented in docs/use_in_your_tool.md):

* **Algorithm.** SSP tools step all components from the previous values (Jacobi).  A
  Gauss–Seidel scenario is exported as Jacobi at half its step, which matches its accuracy
  (:func:`jacobi_step`, whose warning the CLI prints).
* **Catenary file.** The FMU takes a *path* (relative paths resolve against the host's working
  directory, which is not the unpacked SSP).  The file is therefore copied next to the package,
  as ``OUT_catenary.toml``, and ``catenary_file`` is its absolute path: move both together and
  edit the path, or re-export.  The copy's first line is :data:`COPY_MARK`; an existing
  ``OUT_catenary.toml`` without it (the user's own file) is never replaced: the export is
  refused.  Package and copy are written to owner-tagged temporaries
  (``.NAME.tmp-<pid>.<host>-*``, those of killed exports removed by the next one) and renamed
  into place together, the copy first.  The built-in catenary needs nothing (no ``catenary_file``
  parameter is written, its start value "" applies).
* **Pantographs.** Built-in ones and FMUs following the LumpedPantograph.fmu contract export as
  above.  A third-party FMU with ``mode = "displacement_in"`` *and* a ``position`` output needs
  only plain connections (catenary.w_k -> its wire-height input, its force output -> F_k, its
  position -> x_k) and its mapped parameters; it is exported so.  Any other third-party
  pantograph needs something a plain connection cannot express (``force_in``: the master's
  contact law; no position output: the master's x = x0 + v·t) and is an InputError naming it.

Runners (one process each: pythonfmu FMUs share an interpreter, and an FMU freed by one tool
leaves its modules in ``sys.modules`` pointing to a deleted folder for the next one):

* :func:`run_with_libcosim` -- ``libcosimpy.CosimExecution.from_ssp_file``; libcosim applies the
  parameter bindings and takes the step from the OSP annotation.
* :func:`run_with_fmpy` -- ``fmpy.ssp.simulation.simulate_ssp``, which (fmpy 0.3.32) ignores the
  SSD's ParameterBindings, cannot set String variables, starts every connector at 0.0 (so the
  first step sees zeros on every input) and steps until ``time < stop_time`` with a float time
  sum.  The wrapper passes the bindings as its ``parameter_set`` (:func:`fmpy_parameter_set`),
  adds String support, starts the input connectors at the SSD's start values, and gives an exact
  number of steps (all for the duration of the call).  ``zero_start=True`` keeps fmpy's zeros;
  :func:`run_with_libcosim` can imitate them (``fmpy_start=True``).

``python -m cosim.ssp libcosim|fmpy OUT.ssp [--json FILE]`` runs a package with either tool and
prints the final values of every output connector.
"""
from __future__ import annotations

import datetime as _dt
import os
import tomllib
import zipfile
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Mapping
from xml.sax.saxutils import quoteattr

from fmu_catenary import contract as cat_c

from fmu_catenary.line import extent, is_line

from cosim.process import tempdirs
from cosim.errors import InputError
from cosim.inputs.scenario import Scenario, load_scenario
from cosim.inputs.tomlwrite import toml_dumps
from cosim.run.checks import check_scenario
from cosim.run.results import n_steps_for
from cosim.system.wiring import computed_by_master, open_system

__all__ = ["export_ssp", "jacobi_step", "SSD_NAMESPACES"]

SSD_NAMESPACES = {
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "mc": "urn:modalcat:ssp:cosimulation",
}
#: Name of every component's parameter set.  Tools that apply one parameter set by name (Ecos:
#: ``EcosSimulation.init(parameter_set=...)``) merge the sets of one name across components, so
#: one shared name applies them all; libcosim and fmpy (through fmpy_parameter_set) apply every
#: binding.
PARAMETER_SET = "initialValues"
#: The annotation type stating the co-simulation algorithm of the package.
ALGORITHM_ANNOTATION = "org.modalcat.cosimulation"
_FMU_MIME = "application/x-fmu-sharedlibrary"
_CAT_GLOBAL_OUTPUTS = (cat_c.UPLIFT_OUTPUT, "n_slack")     # recorded by the tools
_LP_EXTRA_OUTPUTS = ("y_head", "v_head", "F_contact")


# --------------------------------------------------------------------------- helpers

def _format(vtype: str, value: Any) -> str:
    if vtype == "Real":
        return repr(float(value))
    if vtype == "Integer":
        return str(int(value))
    if vtype == "Boolean":
        return "true" if value else "false"
    return str(value)


class _Component:
    def __init__(self, name: str, source: str, variables: dict[str, Any]):
        self.name, self.source, self.variables = name, source, variables
        self.connectors: list[tuple[str, str, str]] = []     # (name, kind, type)
        self.parameters: list[tuple[str, str, Any]] = []     # (name, type, value)

    def connector(self, name: str) -> None:
        if any(c[0] == name for c in self.connectors):
            return
        v = self.variables[name]
        self.connectors.append((name, v.causality, v.type))

    def parameter(self, name: str, value: Any) -> None:
        v = self.variables[name]
        self.parameters = [p for p in self.parameters if p[0] != name]
        self.parameters.append((name, v.type, value))

    def xml(self, indent: str) -> list[str]:
        i1, i2, i3 = indent + "  ", indent + "    ", indent + "      "
        out = [f'{indent}<ssd:Component name={quoteattr(self.name)} type="{_FMU_MIME}" '
               f'source={quoteattr(self.source)} implementation="CoSimulation">']
        out.append(f"{i1}<ssd:Connectors>")
        for name, kind, vtype in self.connectors:
            out.append(f'{i2}<ssd:Connector name={quoteattr(name)} kind="{kind}">'
                       f'<ssc:{vtype}/></ssd:Connector>')
        out.append(f"{i1}</ssd:Connectors>")
        if self.parameters:
            out += [f"{i1}<ssd:ParameterBindings>", f"{i2}<ssd:ParameterBinding>",
                    f"{i3}<ssd:ParameterValues>",
                    f'{i3}  <ssv:ParameterSet version="1.0" name="{PARAMETER_SET}">',
                    f"{i3}    <ssv:Parameters>"]
            for name, vtype, value in self.parameters:
                out.append(f"{i3}      <ssv:Parameter name={quoteattr(name)}><ssv:{vtype} "
                           f"value={quoteattr(_format(vtype, value))}/></ssv:Parameter>")
            out += [f"{i3}    </ssv:Parameters>", f"{i3}  </ssv:ParameterSet>",
                    f"{i3}</ssd:ParameterValues>", f"{i2}</ssd:ParameterBinding>",
                    f"{i1}</ssd:ParameterBindings>"]
        out.append(f"{indent}</ssd:Component>")
        return out


def _resource_name(path: Path, taken: dict[str, Path]) -> str:
    """resources/<file name>, made unique among the package's FMUs."""
    base, stem, n = path.name, path.stem, 1
    name = base
    while name in taken and taken[name] != path:
        n += 1
        name = f"{stem}_{n}{path.suffix}"
    taken[name] = path
    return name


def _load(scenario) -> Any:
    return scenario if isinstance(scenario, Scenario) else load_scenario(scenario)


# --------------------------------------------------------------------------- export

def jacobi_step(scenario) -> tuple[float, str | None]:
    """(macro step [s] of the exported Jacobi system, warning or None).

    SSP tools step every component from the previous values (Jacobi).  A Gauss–Seidel scenario
    is exported at half its step, which has its accuracy: the co-simulation error is first
    order in the step and Jacobi at h/2 matches Gauss–Seidel at h (docs/accuracy.md: actual
    minimum +2.36 % Jacobi 0.5 ms, +2.28 % Gauss–Seidel 1 ms)."""
    sim = scenario.simulation
    h = float(sim.macro_step_s)
    if sim.master != "gauss-seidel":
        return h, None
    return h / 2, (f"{scenario.path}: simulation.master = \"gauss-seidel\" at {h:g} s is "
                   f"exported as Jacobi at {h / 2:g} s (SSP tools step Jacobi; that step "
                   "matches its accuracy, docs/accuracy.md)")


def export_ssp(scenario, out_path: str | os.PathLike,
               fmus: Mapping[str, Any] | None = None) -> Path:
    """Write the scenario's system (cosim.system, as ``modalcat run`` builds it) as an SSP 1.0
    package at ``out_path`` (must end in ``.ssp``).

    ``scenario``: a :class:`cosim.inputs.scenario.Scenario` or the path of a scenario file.
    ``fmus``: {"ModalCatenary": path, "LumpedPantograph": path}; None = cosim.fmus.build.cached_fmus().
    Returns the absolute path of the package.  With a ``[catenary] file`` the catenary is copied
    to ``<OUT stem>_catenary.toml`` beside the package (see the module docstring).  The step is
    :func:`jacobi_step`'s (the caller shows its warning).

    Raises InputError (one line naming file, key, value) for a bad scenario, an output path that
    is not a writable ``.ssp`` file (tried before any work), a catenary copy in the way that the
    export did not write, and a pantograph that cannot be exported.
    """
    scenario = _load(scenario)
    out = Path(out_path).expanduser().absolute()
    if out.suffix.lower() != ".ssp":
        raise InputError.at(str(out_path), reason="the output must be an .ssp file (libcosim "
                            "recognises an SSP package by that extension)")
    if out.is_dir():
        raise InputError.at(str(out_path), reason="is a directory, not an .ssp file")
    if not out.parent.is_dir():
        raise InputError.at(str(out_path), reason=f"directory {out.parent} does not exist")
    catenary_copy = out.with_name(out.stem + "_catenary.toml") if scenario.catenary_file else None
    _check_copy_is_ours(catenary_copy, out_path)
    temps = _reserve(out, catenary_copy, out_path)      # writable: tried before any work
    try:
        _export(scenario, out, catenary_copy, fmus, temps)
    finally:
        for tmp in temps:
            if os.path.lexists(tmp):
                tmp.unlink()
    return out


#: first line of every catenary copy written by the export (a file without it is not replaced)
COPY_MARK = "# written by modalcat export-ssp"


def _check_copy_is_ours(copy: Path | None, out_path) -> None:
    """InputError if ``copy`` exists and is not a catenary copy written by the export (the
    user's own file: never replaced)."""
    if copy is None or not os.path.lexists(copy):
        return
    try:
        with open(copy, "rb") as fh:
            ours = copy.is_file() and not copy.is_symlink() and fh.readline().startswith(
                COPY_MARK.encode())
    except OSError:
        ours = False
    if not ours:
        raise InputError.at(str(out_path), reason=f"{copy} exists and was not written by "
                            "modalcat export-ssp (the package's catenary copy goes there and "
                            "would replace it): move it or give the package another name")


def _reserve(out: Path, copy: Path | None, out_path) -> list[Path]:
    """The temporary files of the package and of the catenary copy beside them
    (``.NAME.tmp-<pid>.<host>-*``, those of killed exports removed first); InputError if the
    directory cannot be written."""
    temps = []
    try:
        for target in (out, copy) if copy is not None else (out,):
            tempdirs.remove_dead(out.parent, f".{target.name}.tmp-")
            temps.append(tempdirs.make_file(out.parent, f".{target.name}.tmp-"))
    except OSError as exc:
        for tmp in temps:
            tmp.unlink()
        raise InputError.at(str(out_path), reason=f"cannot write in {out.parent}: "
                            f"{exc.strerror or exc}") from None
    return temps


def _export(scenario, out: Path, catenary_copy: Path | None, fmus, temps: list[Path]) -> None:
    """Build the package into ``temps[0]`` (and the catenary copy into ``temps[1]``), then put
    both in place, the copy first: a package is never seen without its catenary."""
    cat_desc = check_scenario(scenario)         # wave speed, window inside the section
    file = str(scenario.path)
    for k, p in enumerate(scenario.pantographs, start=1):
        why = computed_by_master(p, scenario.simulation.contact)
        if why is not None:
            raise InputError.at(file, f"[[pantograph]][{k}].mapping.mode", p.mapping["mode"],
                                f"pantograph {p.name!r} cannot be exported: it needs {why}, "
                                "which a plain SSP connection cannot express (exportable: "
                                "built-in and LumpedPantograph-contract FMUs, and "
                                "displacement_in FMUs with a position output)")
    h, _warning = jacobi_step(scenario)
    stop = n_steps_for(scenario, extent(cat_desc)[1]) * float(scenario.simulation.macro_step_s)

    system = open_system(scenario, fmus, ordering="jacobi")
    try:
        components, resources = _components(system, catenary_copy)
        for (comp, var), value in system.static_start().items():
            components[comp].parameter(var, value)
    finally:
        system.close()

    ssd = _ssd_text(scenario, list(components.values()), system.connections, stop, h)
    try:
        with zipfile.ZipFile(temps[0], "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("SystemStructure.ssd", ssd)
            for name, path in resources.items():
                zf.write(path, "resources/" + name, compress_type=zipfile.ZIP_STORED)
        if catenary_copy is not None:
            temps[1].write_text(_catenary_copy_text(Path(scenario.catenary_file), out),
                                encoding="utf-8")
            _check_copy_is_ours(catenary_copy, out)    # not made by the user meanwhile
            os.replace(temps[1], catenary_copy)
        os.replace(temps[0], out)
    except OSError as exc:
        raise InputError.at(str(out), reason=f"cannot write the package: "
                            f"{exc.strerror or exc}") from None


def _catenary_copy_text(src: Path, out: Path) -> str:
    """The scenario's catenary file as copied next to the package, marked by COPY_MARK. A line
    file is made self-contained: every section's ``file`` (relative to the line file, so no
    longer found from the copy's directory) becomes its catenary tables inline
    (``[tension_section.catenary]``)."""
    text = src.read_text(encoding="utf-8")
    data = tomllib.loads(text)
    if not is_line(data):
        return f"{COPY_MARK} for {out.name} from {src.name}; the next export replaces it\n" + text
    for section in data["tension_section"]:
        f = section.get("file")
        if isinstance(f, str) and f != "builtin":
            path = Path(f).expanduser()
            path = path if path.is_absolute() else src.parent / path
            section["catenary"] = tomllib.loads(path.read_text(encoding="utf-8"))
            del section["file"]
    return (f"{COPY_MARK} for {out.name} from {src.name}, section files inline; the next "
            "export replaces it\n" + toml_dumps(data))


def _components(system, catenary_copy: Path | None) -> tuple[dict, dict]:
    """({name: _Component} with connectors and parameters, {resource name: FMU path})."""
    resources: dict[str, Path] = {}
    components: dict[str, _Component] = {}
    for slave in system.slaves:
        path = Path(slave.path).resolve()
        components[slave.name] = _Component(slave.name, "resources/" +
                                            _resource_name(path, resources), slave.variables)
    for comp, params in system.parameters().items():
        for name, value in params.items():
            if name == "catenary_file" and comp == system.catenary.name:
                if catenary_copy is None:
                    continue            # the built-in catenary: the start value "" applies
                value = str(catenary_copy)
            components[comp].parameter(name, value)
    for src, svar, dst, dvar in system.connections:
        components[src].connector(svar)
        components[dst].connector(dvar)
    cat = components[system.catenary.name]
    for p in system.pantographs:
        if p.kind == "internal":
            for var in _LP_EXTRA_OUTPUTS:
                components[p.name].connector(var)
        if cat_c.v(p.k) in cat.variables:
            cat.connector(cat_c.v(p.k))
        if system.contact == "catenary":     # the contact force is the catenary's output
            cat.connector(cat_c.F_contact(p.k))
    for var in _CAT_GLOBAL_OUTPUTS:
        if var in cat.variables:
            cat.connector(var)
    return components, resources


def _ssd_text(scenario, components, connections, stop: float, h: float) -> str:
    """The SystemStructure.ssd text: the system, a DefaultExperiment with the step (OSP
    annotation, read by libcosim) and the algorithm (modalcat annotation: Jacobi at h, and the
    scenario's own master and step)."""
    try:
        tool = f"modalcat {version('modalcat')}"
    except PackageNotFoundError:
        tool = "modalcat"
    now = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    sim = scenario.simulation
    desc = (f"{scenario.path.name}: {sim.speed_kmh:g} km/h, Jacobi co-simulation (every "
            f"component steps from the values after the previous step) at a fixed step of "
            f"{h:g} s, starting in static equilibrium, modes to {sim.f_cutoff_hz:g} Hz, "
            f"{len(scenario.pantographs)} pantograph(s); exported by modalcat export-ssp")
    ns = " ".join(f'xmlns:{k}="{v}"' for k, v in SSD_NAMESPACES.items())
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<ssd:SystemStructureDescription {ns} version="1.0" '
             f'name={quoteattr(scenario.path.stem)} generationTool={quoteattr(tool)} '
             f'generationDateAndTime="{now}">',
             f'  <ssd:System name={quoteattr(scenario.path.stem)} description={quoteattr(desc)}>',
             "    <ssd:Elements>"]
    for comp in components:
        lines += comp.xml("      ")
    lines += ["    </ssd:Elements>", "    <ssd:Connections>"]
    for src, svar, dst, dvar in connections:
        lines.append(f"      <ssd:Connection startElement={quoteattr(src)} "
                     f"startConnector={quoteattr(svar)} endElement={quoteattr(dst)} "
                     f"endConnector={quoteattr(dvar)}/>")
    lines += ["    </ssd:Connections>", "  </ssd:System>",
              f'  <ssd:DefaultExperiment startTime="0.0" stopTime="{stop!r}">',
              "    <ssd:Annotations>",
              '      <ssc:Annotation type="com.opensimulationplatform">',
              f'        <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="{h!r}"/>'
              "</osp:Algorithm>",
              "      </ssc:Annotation>",
              f'      <ssc:Annotation type="{ALGORITHM_ANNOTATION}">',
              f'        <mc:CoSimulation algorithm="jacobi" stepSize="{h!r}" '
              f'scenarioMaster="{sim.master}" scenarioStepSize="{float(sim.macro_step_s)!r}" '
              'start="static equilibrium"/>',
              "      </ssc:Annotation>",
              "    </ssd:Annotations>",
              "  </ssd:DefaultExperiment>",
              "</ssd:SystemStructureDescription>", ""]
    return "\n".join(lines)

