"""Export a scenario as an SSP 1.0 package (System Structure and Parameterization) and run one.

``export_ssp(scenario, "OUT.ssp", fmus)`` (CLI: ``modalcat export-ssp SCENARIO.toml OUT.ssp``)
writes a zip holding

* ``SystemStructure.ssd``: one system with a component ``catenary`` (``ModalCatenary.fmu``)
  and one component per ``[[pantograph]]`` (named as in the scenario), their connectors, the
  connections, every parameter value (inline ``ssv:ParameterSet`` per component, names = FMU
  variable names), a ``DefaultExperiment`` (start 0, stop = the scenario's duration) and an OSP
  annotation with the fixed step (``osp:FixedStepAlgorithm baseStepSize``, read by libcosim);
* ``resources/ModalCatenary.fmu``, ``resources/LumpedPantograph.fmu`` (shared by all built-in
  pantographs) and any contract-following or third-party pantograph FMU of the scenario.

Connections, for pantograph k = 1..n (the plain connections of DESIGN.md §2)::

    P_k.x -> catenary.x_k     P_k.F_contact -> catenary.F_k     catenary.w_k -> P_k.w_wire

Parameters: catenary ``f_cutoff_hz``, ``n_pantographs`` and, with a ``[catenary] file``,
``catenary_file``; pantographs ``speed_kmh``, ``x0``, ``internal_contact = true`` and the
``[pantograph.params]`` overrides (what ``modalcat run`` sets).

Choices (documented in docs/use_in_your_tool.md):

* **Catenary file.** The FMU takes a *path* (relative paths resolve against the host's working
  directory, which is not the unpacked SSP).  The file is therefore copied next to the package,
  as ``OUT_catenary.toml``, and ``catenary_file`` is its absolute path: move both together and
  edit the path, or re-export.  The built-in catenary needs nothing (no ``catenary_file``
  parameter is written, its start value "" applies).
* **Pantographs.** Built-in ones and FMUs following the LumpedPantograph.fmu contract export as
  above.  A third-party FMU with ``mode = "displacement_in"`` *and* a ``position`` output needs
  only plain connections (catenary.w_k -> its wire-height input, its force output -> F_k, its
  position -> x_k) and its ``mapping.parameters``; it is exported so.  Any other third-party
  pantograph needs something a plain connection cannot express (``force_in``: the master's
  contact law; no position output: the master's x = x0 + v·t) and is an InputError naming it.
* **Start.** Plain masters leave initialisation without the static start of ``modalcat run``
  (there the catenary starts under the pantographs' static forces); expect a start-up transient
  at x0 (see examples/libcosim_en50318.py).  The scenario's ``master`` ordering is not exported:
  SSP has no such notion and both tools step all components from the previous values (Jacobi).

Runners (one process each: pythonfmu FMUs share an interpreter, and an FMU freed by one tool
leaves its modules in ``sys.modules`` pointing to a deleted folder for the next one):

* :func:`run_with_libcosim` -- ``libcosimpy.CosimExecution.from_ssp_file``; libcosim applies the
  parameter bindings and takes the step from the OSP annotation.
* :func:`run_with_fmpy` -- ``fmpy.ssp.simulation.simulate_ssp``, which (fmpy 0.3.32) ignores the
  SSD's ParameterBindings, cannot set String variables and steps until ``time < stop_time``
  with a float time sum.  The wrapper passes the bindings as its ``parameter_set``
  (:func:`fmpy_parameter_set`), adds String support for the duration of the call, and gives an
  exact number of steps.  It also feeds the first step with zeros on every input (fmpy's
  connector start value) where libcosim passes the outputs after initialisation; to compare the
  two, :func:`run_with_libcosim` can do the same (``fmpy_start=True``).

``python -m cosim.ssp libcosim|fmpy OUT.ssp [--json FILE]`` runs a package with either tool and
prints the final values of every output connector.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Mapping
from xml.sax.saxutils import quoteattr

from .errors import InputError

__all__ = ["export_ssp", "read_ssd_parameters", "fmpy_parameter_set", "run_with_fmpy",
           "run_with_libcosim", "CATENARY_COMPONENT", "SSD_NAMESPACES"]

CATENARY_COMPONENT = "catenary"
SSD_NAMESPACES = {
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
_FMU_MIME = "application/x-fmu-sharedlibrary"
_CAT_EXTRA_OUTPUTS = ("v_{k}",)          # per contact point, recorded by the tools
_CAT_GLOBAL_OUTPUTS = ("uplift_max", "n_slack")
_LP_EXTRA_OUTPUTS = ("y_head", "v_head")


# --------------------------------------------------------------------------- helpers

def _model_variables(path: str | os.PathLike) -> dict[str, Any]:
    from fmpy import read_model_description
    md = read_model_description(str(path), validate=False)
    return {v.name: v for v in md.modelVariables}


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
                    f'{i3}  <ssv:ParameterSet version="1.0" name={quoteattr(self.name)}>',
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
    from .scenario import Scenario, load_scenario
    return scenario if isinstance(scenario, Scenario) else load_scenario(scenario)


# --------------------------------------------------------------------------- export

def export_ssp(scenario, out_path: str | os.PathLike,
               fmus: Mapping[str, Any] | None = None) -> Path:
    """Write the scenario as an SSP 1.0 package at ``out_path`` (must end in ``.ssp``).

    ``scenario``: a :class:`cosim.scenario.Scenario` or the path of a scenario file.
    ``fmus``: {"ModalCatenary": path, "LumpedPantograph": path}; None = cosim.build.cached_fmus().
    Returns the absolute path of the package.  With a ``[catenary] file`` the catenary is copied
    to ``<OUT stem>_catenary.toml`` beside the package (see the module docstring).

    Raises InputError (one line naming file, key, value) for a bad scenario, an output path that
    is not a writable ``.ssp`` file, and a pantograph that cannot be exported.
    """
    from .master import _fmu_path
    from .results import n_steps_for
    from .run import check_scenario

    scenario = _load(scenario)
    out = Path(out_path).expanduser().absolute()
    if out.suffix.lower() != ".ssp":
        raise InputError.at(str(out_path), reason="the output must be an .ssp file (libcosim "
                            "recognises an SSP package by that extension)")
    if out.is_dir():
        raise InputError.at(str(out_path), reason="is a directory, not an .ssp file")
    if not out.parent.is_dir():
        raise InputError.at(str(out_path), reason=f"directory {out.parent} does not exist")
    cat_desc = check_scenario(scenario)         # wave speed, window inside the section
    if fmus is None:
        from .build import cached_fmus
        fmus = cached_fmus()
    file = str(scenario.path)
    sim = scenario.simulation
    n_p = len(scenario.pantographs)
    h = float(sim.macro_step_s)
    n_steps = n_steps_for(scenario, cat_desc.section_length_m)
    stop = n_steps * h

    resources: dict[str, Path] = {}
    cat_fmu = Path(_fmu_path(fmus, "ModalCatenary")).resolve()
    cat = _Component(CATENARY_COMPONENT, "resources/" + _resource_name(cat_fmu, resources),
                     _model_variables(cat_fmu))
    names = {p.name for p in scenario.pantographs}
    while cat.name in names:
        cat.name += "_"
    catenary_copy = None
    if scenario.catenary_file:
        catenary_copy = out.with_name(out.stem + "_catenary.toml")
        cat.parameter("catenary_file", str(catenary_copy))
    cat.parameter("f_cutoff_hz", float(sim.f_cutoff_hz))
    cat.parameter("n_pantographs", n_p)
    if {"uplift_start_m", "uplift_end_m"} <= set(cat.variables):
        cat.parameter("uplift_start_m", float(scenario.analysis.start_m))
        cat.parameter("uplift_end_m", float(scenario.analysis.end_m))

    components, connections = [cat], []
    lp_fmu = Path(_fmu_path(fmus, "LumpedPantograph")).resolve()
    lp_vars = None
    for k, p in enumerate(scenario.pantographs, start=1):
        key = f"[[pantograph]][{k}]"
        w_k, x_k, f_k = f"w_{k}", f"x_{k}", f"F_{k}"
        if p.mapping is None:
            path = lp_fmu if p.is_builtin else Path(p.fmu).resolve()
            variables = lp_vars if p.is_builtin and lp_vars is not None else None
            if variables is None:
                try:
                    variables = _model_variables(path)
                except Exception as exc:
                    raise InputError.at(file, f"{key}.fmu", p.fmu,
                                        f"cannot read the FMU's modelDescription: {exc}") from None
                if p.is_builtin:
                    lp_vars = variables
            missing = [v for v in ("x", "F_contact", "w_wire", "speed_kmh", "x0",
                                   "internal_contact") if v not in variables]
            if missing:
                raise InputError.at(file, f"{key}.fmu", p.fmu,
                                    f"pantograph {p.name!r}: not a LumpedPantograph.fmu-contract "
                                    f"FMU (no {', '.join(missing)}); a third-party FMU needs a "
                                    "[pantograph.mapping]")
            comp = _Component(p.name, "resources/" + _resource_name(path, resources), variables)
            comp.parameter("speed_kmh", float(sim.speed_kmh))
            comp.parameter("x0", float(p.x0_m))
            comp.parameter("internal_contact", True)
            for name, value in p.params.items():
                if name not in variables:
                    raise InputError.at(file, f"{key}.params.{name}", value,
                                        f"pantograph {p.name!r}: the FMU has no such parameter")
                comp.parameter(name, value)
            links = [(p.name, "x", cat.name, x_k), (p.name, "F_contact", cat.name, f_k),
                     (cat.name, w_k, p.name, "w_wire")]
            extra = [v for v in _LP_EXTRA_OUTPUTS if v in variables]
        else:
            m = p.mapping
            if m["mode"] != "displacement_in" or not m.get("position"):
                why = ("the master's contact law F = k_c*max(0, y_head - w) between its "
                       "displacement output and its force input" if m["mode"] == "force_in"
                       else "the master's position x = x0 + v*t (it has no position output)")
                raise InputError.at(file, f"{key}.mapping.mode", m["mode"],
                                    f"pantograph {p.name!r} cannot be exported: it needs {why}, "
                                    "which a plain SSP connection cannot express (exportable: "
                                    "built-in and LumpedPantograph-contract FMUs, and "
                                    "displacement_in FMUs with a position output)")
            path = Path(p.fmu).resolve()
            try:
                variables = _model_variables(path)
            except Exception as exc:
                raise InputError.at(file, f"{key}.fmu", p.fmu,
                                    f"cannot read the FMU's modelDescription: {exc}") from None
            for role, causality in (("displacement", "input"), ("force", "output"),
                                    ("position", "output")):
                name = m[role]
                v = variables.get(name)
                if v is None or v.causality != causality or v.type != "Real":
                    raise InputError.at(file, f"{key}.mapping.{role}", name,
                                        f"pantograph {p.name!r}: must be a Real {causality} of "
                                        f"{path.name}")
            comp = _Component(p.name, "resources/" + _resource_name(path, resources), variables)
            for name, value in (m.get("parameters") or {}).items():
                v = variables.get(name)
                if v is None or v.causality not in ("parameter", "input"):
                    raise InputError.at(file, f"{key}.mapping.parameters.{name}", value,
                                        f"pantograph {p.name!r}: not a parameter or input of "
                                        f"{path.name}")
                comp.parameter(name, value)
            links = [(p.name, m["position"], cat.name, x_k), (p.name, m["force"], cat.name, f_k),
                     (cat.name, w_k, p.name, m["displacement"])]
            extra = []
        for src, svar, dst, dvar in links:
            by_name = {c.name: c for c in components + [comp]}
            by_name[src].connector(svar)
            by_name[dst].connector(dvar)
            connections.append((src, svar, dst, dvar))
        for var in extra:
            comp.connector(var)
        for var in _CAT_EXTRA_OUTPUTS:
            if var.format(k=k) in cat.variables:
                cat.connector(var.format(k=k))
        components.append(comp)
    for var in _CAT_GLOBAL_OUTPUTS:
        if var in cat.variables:
            cat.connector(var)

    ssd = _ssd_text(scenario, components, connections, stop, h)
    tmp = Path(tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)[1])
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("SystemStructure.ssd", ssd)
            for name, path in resources.items():
                zf.write(path, "resources/" + name, compress_type=zipfile.ZIP_STORED)
        if catenary_copy is not None:
            shutil.copyfile(scenario.catenary_file, catenary_copy)
        os.replace(tmp, out)
    except OSError as exc:
        raise InputError.at(str(out_path), reason=f"cannot write the package: "
                            f"{exc.strerror or exc}") from None
    finally:
        if tmp.exists():
            tmp.unlink()
    return out


def _ssd_text(scenario, components, connections, stop: float, h: float) -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        tool = f"modalcat {version('modalcat')}"
    except PackageNotFoundError:
        tool = "modalcat"
    now = _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    sim = scenario.simulation
    desc = (f"{scenario.path.name}: {sim.speed_kmh:g} km/h, macro step {h:g} s, modes to "
            f"{sim.f_cutoff_hz:g} Hz, {len(scenario.pantographs)} pantograph(s); exported by "
            f"modalcat export-ssp")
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
              "    </ssd:Annotations>",
              "  </ssd:DefaultExperiment>",
              "</ssd:SystemStructureDescription>", ""]
    return "\n".join(lines)


# --------------------------------------------------------------------------- reading back

def read_ssd_parameters(ssp_path: str | os.PathLike) -> dict:
    """The package's experiment and parameter values, read back from its SystemStructure.ssd::

        {"start", "stop", "step", "components": {name: {"source", "parameters":
            {variable: typed value}, "connectors": {name: (kind, type)}}},
         "connections": [(start element, start connector, end element, end connector)]}
    """
    import xml.etree.ElementTree as ET
    with zipfile.ZipFile(ssp_path) as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    q = SSD_NAMESPACES
    out: dict[str, Any] = {"components": {}, "connections": []}
    exp = root.find("ssd:DefaultExperiment", q)
    out["start"] = float(exp.get("startTime", 0.0)) if exp is not None else 0.0
    out["stop"] = float(exp.get("stopTime")) if exp is not None and exp.get("stopTime") else None
    algo = root.find(".//osp:FixedStepAlgorithm", q)
    out["step"] = float(algo.get("baseStepSize")) if algo is not None else None
    for c in root.findall("ssd:System/ssd:Elements/ssd:Component", q):
        params = {}
        for p in c.findall(".//ssv:Parameter", q):
            for vtype, conv in (("Real", float), ("Integer", int),
                                ("Boolean", lambda s: s.strip().lower() in ("true", "1")),
                                ("String", str)):
                e = p.find(f"ssv:{vtype}", q)
                if e is not None:
                    params[p.get("name")] = conv(e.get("value"))
        connectors = {}
        for e in c.findall("ssd:Connectors/ssd:Connector", q):
            vtype = next((t for t in ("Real", "Integer", "Boolean", "String")
                          if e.find(f"ssc:{t}", q) is not None), None)
            connectors[e.get("name")] = (e.get("kind"), vtype)
        out["components"][c.get("name")] = {"source": c.get("source"), "parameters": params,
                                            "connectors": connectors}
    for e in root.findall("ssd:System/ssd:Connections/ssd:Connection", q):
        out["connections"].append((e.get("startElement"), e.get("startConnector"),
                                   e.get("endElement"), e.get("endConnector")))
    return out


def fmpy_parameter_set(ssp_path: str | os.PathLike):
    """The SSD's component parameter bindings as one ``fmpy.ssp.ssd.ParameterSet`` with
    hierarchical names ``component.variable`` and typed values: what
    ``fmpy.ssp.simulation.simulate_ssp(..., parameter_set=...)`` needs, because fmpy 0.3.32 does
    not apply the bindings itself (and would read "false" as true)."""
    from fmpy.ssp.ssd import Parameter, ParameterSet
    info = read_ssd_parameters(ssp_path)
    ps = ParameterSet(name="modalcat")
    for comp, c in info["components"].items():
        for name, value in c["parameters"].items():
            ps.parameters.append(Parameter(name=f"{comp}.{name}", value=value,
                                           type=type(value).__name__))
    return ps


# --------------------------------------------------------------------------- runners

def run_with_fmpy(ssp_path: str | os.PathLike, n_steps: int | None = None) -> dict:
    """Run the package with ``fmpy.ssp.simulation.simulate_ssp``; return
    {"t": list, "<component>.<connector>": list, ...} (one row per step, after the step).

    ``n_steps`` default: stop / step of the SSD.  See the module docstring for what this wrapper
    adds to fmpy 0.3.32 (parameter bindings, String parameters, an exact step count)."""
    import fmpy.ssp.simulation as fsim
    info = read_ssd_parameters(ssp_path)
    h = info["step"]
    if n_steps is None:
        n_steps = int(round((info["stop"] - info["start"]) / h))
    stop = info["start"] + (n_steps - 0.5) * h     # fmpy steps while time < stop_time
    original = fsim.set_value

    def set_value(component, name, value):
        variable = component.variables[name]
        if variable.type == "String":
            component.fmu.setString([variable.valueReference], [str(value)])
        else:
            original(component, name, value)

    fsim.set_value = set_value
    try:
        result = fsim.simulate_ssp(str(ssp_path), start_time=info["start"], stop_time=stop,
                                   step_size=h, parameter_set=fmpy_parameter_set(ssp_path))
    finally:
        fsim.set_value = original
    if len(result) != n_steps:
        raise RuntimeError(f"fmpy ran {len(result)} steps, expected {n_steps}")
    out = {"t": [float(t) + h for t in result["time"]]}   # fmpy records t_n, values at t_n+1
    for name in result.dtype.names[1:]:
        out[name] = [float(v) for v in result[name]]
    return out


def run_with_libcosim(ssp_path: str | os.PathLike, n_steps: int | None = None, *,
                      fmpy_start: bool = False) -> dict:
    """Run the package with libcosimpy (``CosimExecution.from_ssp_file``; step and parameters
    from the SSD); return {"t": list, "<component>.<connector>": list, ...} for every output
    connector, one row per step (after the step).

    ``fmpy_start=True``: feed the first step with zeros on every connected input, as fmpy's
    simulate_ssp does (an override manipulator during step 1), so the two tools can be
    compared sample by sample."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy._internal import get_last_error_message

    log_output_level(CosimLogLevel.WARNING)
    info = read_ssd_parameters(ssp_path)
    h = info["step"]
    if n_steps is None:
        n_steps = int(round((info["stop"] - info["start"]) / h))
    execution = CosimExecution.from_ssp_file(str(ssp_path))
    index = {s.name.decode(): s.index for s in execution.slave_infos()}
    refs = {name: {v.name.decode(): (v.reference, v.type) for v in execution.slave_variables(i)}
            for name, i in index.items()}
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    manipulator = None
    if fmpy_start:
        manipulator = CosimManipulator.create_override()
        execution.add_manipulator(manipulator)
        for _src, _svar, dst, dvar in info["connections"]:
            manipulator.slave_real_values(index[dst], [refs[dst][dvar][0]], [0.0])
    outputs = [(comp, name) for comp, c in info["components"].items()
               for name, (kind, _t) in c["connectors"].items() if kind == "output"]
    out: dict[str, list] = {"t": []}
    for comp, name in outputs:
        out[f"{comp}.{name}"] = []
    real, integer = CosimVariableType.REAL.value, CosimVariableType.INTEGER.value
    for n in range(1, n_steps + 1):
        if not execution.step(1):
            raise RuntimeError(f"libcosim step {n} failed: {get_last_error_message()}")
        if manipulator is not None and n == 1:
            for _src, _svar, dst, dvar in info["connections"]:
                manipulator.reset_variables(index[dst], CosimVariableType.REAL,
                                            [refs[dst][dvar][0]])
        out["t"].append(execution.status().current_time * 1e-9)
        for comp, name in outputs:
            vr, vtype = refs[comp][name]
            if vtype == real:
                value = observer.last_real_values(index[comp], [vr])[0]
            elif vtype == integer:
                value = observer.last_integer_values(index[comp], [vr])[0]
            else:
                raise RuntimeError(f"{comp}.{name}: only Real and Integer outputs are recorded")
            out[f"{comp}.{name}"].append(float(value))
    del observer, manipulator, execution
    return out


def _main(argv=None) -> int:
    import argparse
    parser = argparse.ArgumentParser(prog="python -m cosim.ssp",
                                     description="run an SSP package exported by modalcat")
    parser.add_argument("tool", choices=("libcosim", "fmpy"))
    parser.add_argument("ssp")
    parser.add_argument("--steps", type=int, help="number of steps (default: stop/step of the SSD)")
    parser.add_argument("--fmpy-start", action="store_true",
                        help="libcosim only: zeros on the inputs in step 1, as fmpy does")
    parser.add_argument("--json", help="write the series to this JSON file")
    args = parser.parse_args(argv)
    from .fmu_exit import install_exit_guard
    install_exit_guard()
    if args.tool == "fmpy":
        series = run_with_fmpy(args.ssp, args.steps)
    else:
        series = run_with_libcosim(args.ssp, args.steps, fmpy_start=args.fmpy_start)
    if args.json:
        Path(args.json).write_text(json.dumps(series))
    print(f"{args.tool}: {len(series['t'])} steps to t = {series['t'][-1]:.6g} s")
    for name, values in series.items():
        if name != "t":
            print(f"  {name} = {values[-1]:.12g}")
    return 0


if __name__ == "__main__":
    sys.exit(_main())
