"""Run an exported SSP package in another master: fmpy's SSP runner or libcosim.

Both tools unpack the package and the FMUs in it; libcosim (0.0.6) writes a member named
``../x`` outside its folder.  :func:`check_members` refuses, before either tool sees the
package, a member name that is absolute or climbs with ``..``, in the package and in every FMU
it holds.
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET
import zipfile
from typing import Any

from cosim.errors import InputError
from cosim.process.files import unsafe_member
from cosim.ssp.export import SSD_NAMESPACES


def check_members(ssp_path: str | os.PathLike) -> None:
    """InputError naming the package and the member if a member of the package, or of an FMU
    in it, has an absolute name or one with a ``..`` component (or the file is no zip)."""
    where = str(ssp_path)
    try:
        with zipfile.ZipFile(ssp_path) as zf:
            for info in zf.infolist():
                if unsafe_member(info.filename):
                    raise InputError.at(where, reason=f"member {info.filename!r} would be "
                                        "unpacked outside the package's folder: refused")
                if info.filename.lower().endswith(".fmu") and not info.is_dir():
                    with zf.open(info) as fh, zipfile.ZipFile(fh) as fmu:   # seekable
                        bad = [n for n in fmu.namelist() if unsafe_member(n)]
                    if bad:
                        raise InputError.at(where, reason=f"{info.filename}: member {bad[0]!r} "
                                            "would be unpacked outside the FMU's folder: "
                                            "refused")
    except (zipfile.BadZipFile, OSError) as exc:
        raise InputError.at(where, reason=f"not a readable SSP package (zip): {exc}") from None


def read_ssd_parameters(ssp_path: str | os.PathLike) -> dict:
    """The package's experiment and parameter values, read back from its SystemStructure.ssd::

        {"start", "stop", "step", "components": {name: {"source", "parameters":
            {variable: typed value}, "connectors": {name: (kind, type)}}},
         "connections": [(start element, start connector, end element, end connector)]}
    """
    with zipfile.ZipFile(ssp_path) as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    q = SSD_NAMESPACES
    out: dict[str, Any] = {"components": {}, "connections": []}
    exp = root.find("ssd:DefaultExperiment", q)
    out["start"] = float(exp.get("startTime", 0.0)) if exp is not None else 0.0
    out["stop"] = float(exp.get("stopTime")) if exp is not None and exp.get("stopTime") else None
    algo = root.find(".//osp:FixedStepAlgorithm", q)
    out["step"] = float(algo.get("baseStepSize")) if algo is not None else None
    cs = root.find(".//mc:CoSimulation", q)
    out["algorithm"] = dict(cs.attrib) if cs is not None else None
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
    from fmpy.ssp.ssd import Parameter, ParameterSet   # here: fmpy takes 0.1-0.6 s to import
    info = read_ssd_parameters(ssp_path)
    ps = ParameterSet(name="modalcat")
    for comp, c in info["components"].items():
        for name, value in c["parameters"].items():
            ps.parameters.append(Parameter(name=f"{comp}.{name}", value=value,
                                           type=type(value).__name__))
    return ps


def check_package_fmus(ssp_path: str | os.PathLike) -> None:
    """Raise InputError naming the package and the FMU when a pythonfmu FMU in it lacks
    resources/slavemodule.txt or the module it names (its binary would crash the process)."""
    from cosim.engine.fmu_slave import pythonfmu_resources_problem
    from cosim.errors import InputError
    with zipfile.ZipFile(ssp_path) as zf:
        for entry in zf.namelist():
            if not entry.endswith(".fmu"):
                continue
            with zf.open(entry) as fh, zipfile.ZipFile(fh) as fmu:   # seekable, not read whole
                problem = pythonfmu_resources_problem(fmu)
            if problem is not None:
                raise InputError.at(ssp_path, entry, reason=problem)


def run_with_fmpy(ssp_path: str | os.PathLike, n_steps: int | None = None, *,
                  zero_start: bool = False) -> dict:
    """Run the package with ``fmpy.ssp.simulation.simulate_ssp``; return
    {"t": list, "<component>.<connector>": list, ...} (one row per step, after the step).

    ``n_steps`` default: stop / step of the SSD.  See the module docstring for what this wrapper
    adds to fmpy 0.3.32 (parameter bindings, String parameters, start values on the input
    connectors unless ``zero_start``, an exact step count)."""
    import fmpy.ssp.simulation as fsim   # here: fmpy takes 0.1-0.6 s to import
    check_members(ssp_path)
    check_package_fmus(ssp_path)
    info = read_ssd_parameters(ssp_path)
    starts = {(comp, name): value for comp, c in info["components"].items()
              for name, value in c["parameters"].items()
              if c["connectors"].get(name, ("",))[0] == "input"}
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

    instantiate = fsim.instantiate_fmu

    def instantiate_fmu(component, *args, **kwargs):
        instantiate(component, *args, **kwargs)
        for connector in component.connectors:   # fmpy set them all to 0.0 before
            if not zero_start and (component.name, connector.name) in starts:
                connector.value = starts[(component.name, connector.name)]

    fsim.set_value, fsim.instantiate_fmu = set_value, instantiate_fmu
    try:
        result = fsim.simulate_ssp(str(ssp_path), start_time=info["start"], stop_time=stop,
                                   step_size=h, parameter_set=fmpy_parameter_set(ssp_path))
    finally:
        fsim.set_value, fsim.instantiate_fmu = original, instantiate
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
    # here: libcosimpy is an optional (test) dependency, and it segfaults in a process that
    # has loaded ecospy: only this function loads it
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy._internal import get_last_error_message

    log_output_level(CosimLogLevel.WARNING)
    check_members(ssp_path)
    check_package_fmus(ssp_path)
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

