"""One description of a scenario's co-simulation system, shared by everything that runs or
exports it: ``modalcat run`` executes it (cosim/master.py), ``modalcat export-ssp`` serialises it
(cosim/ssp/export.py), so the two cannot diverge.

:func:`open_system` turns a :class:`cosim.inputs.scenario.Scenario` plus its FMUs into a
:class:`System`: the components (one open :class:`cosim.engine.fmu_slave.FmuSlave` each, with the parameters
set on it), the connections, the computed inputs (the master's contact law and position, for
third-party pantographs that need them), the signals to record, the position checks and the
static start.

System: one ModalCatenary instance (parameters catenary_file, f_cutoff_hz, n_pantographs and, if
the FMU has them, uplift_start_m / uplift_end_m = the analysis window) and one instance per
``[[pantograph]]``; pantograph k uses the catenary's x_k, F_k, w_k (fmu_catenary/contract.py).

* built-in (or an FMU following the LumpedPantograph.fmu contract, fmu_pantograph/contract.py):
  parameters ``[pantograph.params]`` plus speed_kmh, x0 and internal_contact = true; plain
  connections pant.x → cat.x_k, pant.F_contact → cat.F_k, cat.w_k → pant.w_wire.
* third party, mode "force_in": the master's contact law F = k_c·max(0, y_head − w_k)
  (k_c = 50 kN/m) from the FMU's displacement output and cat.w_k, set on the FMU's force input
  and on cat.F_k each macro step.
* third party, mode "displacement_in": plain connections cat.w_k → displacement input, force
  output → cat.F_k.
* ``[simulation] contact = "catenary"``: the catenary FMU solves the penalty contact
  (contact_on_catenary, with Jacobi extrapolate_heads): plain connections head height →
  cat.y_k (pant.y_head, or a force_in FMU's displacement output) and cat.F_contact_k_next → the
  pantograph's force input (the built-in pantograph with internal_contact = false, plus
  cat.w_k → pant.w_wire for its static start); the recorded force is cat.F_contact_k.
* third party positions: the mapped ``position`` output → cat.x_k, otherwise the master's
  x = x0 + v·t (t = the communication point t_n; t_n+1 in Gauss–Seidel, where the pantographs
  step before the catenary, as the built-in pantograph reports it).  ``mapping.speed`` /
  ``mapping.x0`` name the FMU's parameters that get the scenario's speed (km/h, or m/s when the
  FMU declares that unit) and x0_m.
Heights of every pantograph FMU are in the catenary's frame (relative to the nominal
contact-wire height, upward positive).

Every position output is checked after every step against x0 + v·t (:class:`PositionCheck`):
more than 1 mm off is an InputError naming the FMU, the variable and both values.

Static start (no start-up transient; cosim/static.py): the catenary leaves initialisation first
with x_k = x0 and the equilibrium forces F_k and reports w_k; each pantograph then leaves
initialisation pressed against that w_k with the same force.  :meth:`System.init_values` gives
these to the master (computed against the catenary instance in initialization mode);
:meth:`System.static_start` computes the same values before any run, for the SSP export.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from fmu_catenary import contract as cat_c
from fmu_pantograph import contract as lp_c

from cosim.engine.algorithms import algorithm
from cosim.engine.computed import ContactLaw, Position
from cosim.errors import InputError
from cosim.engine.fmu_slave import FmuError, FmuSlave
from cosim.system.static import check_pressing, equilibrium, force_in_static, static_state
from cosim.fmus.build import cached_fmus

__all__ = ["System", "PantographLink", "PositionCheck", "open_system", "fmu_path",
           "computed_by_master", "CATENARY_COMPONENT", "POSITION_TOLERANCE_M"]

#: Name of the catenary component (with "_" appended while a pantograph has that name).
CATENARY_COMPONENT = "catenary"
#: Largest difference between a pantograph FMU's position output and x0 + v·t [m].
POSITION_TOLERANCE_M = 1e-3


@dataclass
class PantographLink:
    """One pantograph of the system: its FMU instance and how it is coupled to contact point k."""
    name: str
    k: int                      # 1-based contact index on the catenary
    key: str                    # "[[pantograph]][k]"
    slave: Any
    kind: str                   # "internal" | "force_in" | "displacement_in"
    parameters: dict            # name -> value set before initialisation (also on probes)
    force: str = ""             # FMU variable of the contact force (input or output)
    disp: str = ""              # FMU variable of the head height (force_in) / wire height input
    position: str | None = None  # FMU output giving x, or None: x = x0 + v t by the master
    x0: float = 0.0
    k_c: float = lp_c.DEFAULT_CONTACT_STIFFNESS
    F_static: float = 0.0       # static contact force against a wire at height 0 [N]
    F_start: float = 0.0        # static contact force in equilibrium with the catenary [N]
    slope: float = 0.0          # internal / displacement_in: dF_static/dw [N/m] (probes)
    a: float = 0.0              # force_in: static head height at zero force [m]
    b: float = 0.0              # force_in: static compliance -dy/dF [m/N]
    static_init: str = ""

    @property
    def wire_input(self) -> str | None:
        """The FMU's wire-height input (None for force_in, which gets a force)."""
        return None if self.kind == "force_in" else self.disp


@dataclass
class System:
    """A scenario's co-simulation system (see the module docstring).  Close it after use."""
    scenario: Any
    ordering: str
    h: float                     # macro step [s]
    v: float                     # speed [m/s]
    catenary: Any                # FmuSlave of the catenary
    catenary_parameters: dict
    pantographs: list
    connections: list = field(default_factory=list)
    computed: list = field(default_factory=list)   # (Expr, [(slave, input), ...])
    signals: list = field(default_factory=list)    # for the Recorder
    signal_names: list = field(default_factory=list)
    uplift_window: bool = False
    has_uplift: bool = False
    slack_var: str | None = None
    contact: str = "pantograph"  # [simulation] contact: where the contact law is solved
    _start: dict = field(default_factory=dict)

    @property
    def file(self) -> str:
        return str(self.scenario.path)

    @property
    def slaves(self) -> list:
        return [self.catenary] + [p.slave for p in self.pantographs]

    @property
    def order(self) -> list[str] | None:
        """Stepping order: Gauss–Seidel steps the pantographs first (scenario order)."""
        if algorithm(self.ordering).sequential:
            return [p.name for p in self.pantographs] + [self.catenary.name]
        return None

    @property
    def init_order(self) -> list[str]:
        return [self.catenary.name] + [p.name for p in self.pantographs]

    def parameters(self) -> dict[str, dict]:
        """{component: {variable: value}}: every parameter (and input start value) set before
        initialisation, as the SSP's parameter set holds them."""
        out = {self.catenary.name: dict(self.catenary_parameters)}
        for p in self.pantographs:
            out[p.name] = dict(p.parameters)
        return out

    # ------------------------------------------------------------------ static start
    def _start_force(self, k: int) -> float:
        """Contact force k of the static start; computed (once) when the catenary is in
        initialization mode with its parameters set."""
        if not self._start:
            forces = equilibrium(self.catenary, self.pantographs)
            check_pressing(self.file, self.pantographs, forces)    # before any step
            for p, f in zip(self.pantographs, forces):
                self._start[p.k] = p.F_start = f
        return self._start[k]

    def init_values(self) -> dict:
        """{(slave, input): value or callable(master)}: the master's ``init_values``."""
        cat = self.catenary.name
        init: dict = {}
        for p in self.pantographs:
            k = p.k
            init[(cat, cat_c.x(k))] = p.x0
            init[(cat, cat_c.F(k))] = lambda master, k=k: self._start_force(k)
            if p.kind == "force_in":
                w_k = (cat, cat_c.w(k))
                init[(p.name, p.force)] = (lambda master, p=p, w_k=w_k:
                                           force_in_static(p, master.value(*w_k)))
        return init

    def static_start(self) -> dict[tuple[str, str], float]:
        """{(component, input): value} of every coupling input at the static start, computed
        now with the catenary instance (which is left in initialization mode: use the system
        for nothing else afterwards)."""
        cat = self.catenary
        cat.setup_experiment(0.0, None)
        cat.enter_initialization_mode()
        out = {}
        for p in self.pantographs:
            f = self._start_force(p.k)
            w = float(cat.get(cat_c.w(p.k)))
            out[(cat.name, cat_c.x(p.k))] = p.x0
            out[(cat.name, cat_c.F(p.k))] = f
            if p.kind == "force_in":
                out[(p.name, p.force)] = force_in_static(p, w)
            else:
                out[(p.name, p.wire_input)] = w
            if self.contact == "catenary":   # the head pressed into the wire by f / k_c
                out[(cat.name, cat_c.y(p.k))] = w + f / p.k_c
                out[(p.name, "F_contact_in" if p.kind == "internal" else p.force)] = f
        return out

    def close(self) -> None:
        for s in reversed(self.slaves):
            if s is not None:
                s.close()


class PositionCheck:
    """Observer: every pantograph FMU's position output must be x0 + v·t within
    POSITION_TOLERANCE_M; otherwise an InputError naming the FMU, the variable and both values."""

    def __init__(self, system: System):
        self.file = system.file
        self.v = system.v
        self.links = [p for p in system.pantographs if p.position]
        self.signals = [(p.name, p.position) for p in self.links]
        self._checks: list = []

    def attach(self, master) -> None:
        self._checks = [(master.index_of(*s), p.x0, p) for s, p in zip(self.signals, self.links)]

    def start(self, planned_steps) -> None:
        pass

    def observe(self, n: int, t: float, values: np.ndarray) -> None:
        for i, x0, p in self._checks:
            x, expected = float(values[i]), x0 + self.v * t
            if not abs(x - expected) <= POSITION_TOLERANCE_M:     # NaN fails too
                raise InputError.at(self.file, f"{p.key}.fmu", p.slave.path,
                                    f"pantograph {p.name!r}: its position output "
                                    f"{p.position!r} is {x:.6g} m at t = {t:.6g} s, the "
                                    f"scenario's x0_m + v*t is {expected:.6g} m (set its speed "
                                    "and start position, e.g. with mapping.speed and mapping.x0)")


def computed_by_master(p, contact: str = "pantograph") -> str | None:
    """What scenario pantograph *p* needs the master to compute each step (None: plain
    connections suffice), as :func:`_wire` wires it; ``contact``: ``[simulation] contact``."""
    if p.mapping is None:
        return None
    if p.mapping["mode"] == "force_in" and contact == "pantograph":
        return ("the master's contact law F = k_c*max(0, y_head - w) between its displacement "
                "output and its force input")
    if not p.mapping.get("position"):
        return "the master's position x = x0 + v*t (it has no position output)"
    return None


# --------------------------------------------------------------------------- building

def fmu_path(fmus: Mapping, name: str) -> str:
    """Path of our FMU *name* ("ModalCatenary" / "LumpedPantograph") in ``fmus``."""
    for key in (name, {cat_c.MODEL: "catenary", lp_c.MODEL: "pantograph"}[name]):
        if key in fmus and fmus[key]:
            return str(fmus[key])
    raise ValueError(f"fmus: no {name!r} entry (give the path of {name}.fmu, e.g. from "
                     "cosim.fmus.build.cached_fmus())")


def _open(path: str, name: str, file: str, key: str, value: Any) -> FmuSlave:
    """FmuSlave for a user-given FMU; InputError (scenario file, key) if it cannot be loaded."""
    try:
        return FmuSlave(path, name)
    except FmuError as err:
        raise InputError.at(file, key, value, f"cannot load the FMU: {err}") from None


def _set_all(slave, parameters: dict, file: str, key_of) -> None:
    for var, value in parameters.items():
        try:
            slave.set(var, value)
        except FmuError as err:
            key = key_of(var)
            if key is None:
                raise
            raise InputError.at(file, key, value, err.detail) from None


def _contract_pantograph(k: int, p, scenario, fmus: Mapping) -> PantographLink:
    file, key = str(scenario.path), f"[[pantograph]][{k}]"
    if p.is_builtin:
        slave = FmuSlave(fmu_path(fmus, lp_c.MODEL), p.name)
    else:
        slave = _open(p.fmu, p.name, file, f"{key}.fmu", p.fmu)
    try:
        for names, causality in ((lp_c.PARAMETERS, "parameter"), (lp_c.INPUTS, "input"),
                                 (lp_c.OUTPUTS, "output")):
            for var in names:
                slave.check(var, causality)
    except FmuError as err:
        slave.close()
        if p.is_builtin:
            raise
        raise InputError.at(file, f"{key}.fmu", p.fmu,
                            f"not a LumpedPantograph.fmu-contract FMU ({err.detail}); a "
                            "third-party FMU needs a [pantograph.mapping]") from None
    parameters = {"speed_kmh": scenario.simulation.speed_kmh, "x0": p.x0_m,
                  "internal_contact": True, **p.params}
    link = PantographLink(name=p.name, k=k, key=key, slave=slave, kind="internal",
                          parameters=parameters, force="F_contact", disp="w_wire", position="x",
                          x0=p.x0_m, k_c=float(p.params.get("contact_stiffness",
                                                            lp_c.DEFAULT_CONTACT_STIFFNESS)))
    try:
        _set_all(slave, parameters, file,
                 lambda var: f"{key}.params.{var}" if var in p.params else None)
    except BaseException:
        slave.close()
        raise
    return link


def _mapped_pantograph(k: int, p, scenario, fmus: Mapping) -> PantographLink:
    file, key = str(scenario.path), f"[[pantograph]][{k}]"
    m = p.mapping
    slave = _open(p.fmu, p.name, file, f"{key}.fmu", p.fmu)
    mode = m["mode"]
    roles = ({"force": "input", "displacement": "output"} if mode == "force_in"
             else {"force": "output", "displacement": "input"})
    if m.get("position"):
        roles["position"] = "output"
    what = {"force": "contact force", "position": "position x",
            "displacement": "head displacement" if mode == "force_in" else "wire height"}
    try:
        for role, causality in roles.items():
            try:
                slave.check(m[role], causality, type="Real")
            except FmuError as err:
                raise InputError.at(file, f"{key}.mapping.{role}", m[role],
                                    f"{err.detail} (mode {mode!r}: the {what[role]} is the "
                                    f"FMU's {causality})") from None
        parameters = {}
        speed = scenario.simulation.speed_kmh
        for role, value in (("speed", speed), ("x0", p.x0_m)):
            name = m.get(role)
            if name:
                try:
                    var = slave.check(name, ("parameter", "input"), type="Real")
                except FmuError as err:
                    raise InputError.at(file, f"{key}.mapping.{role}", name, err.detail) from None
                parameters[name] = value / 3.6 if role == "speed" and var.unit == "m/s" else value
        parameters.update(m.get("parameters") or {})
        for name in m.get("parameters") or {}:
            try:
                slave.check(name, ("parameter", "input"))
            except FmuError as err:
                raise InputError.at(file, f"{key}.mapping.parameters.{name}",
                                    parameters[name], err.detail) from None
        _set_all(slave, parameters, file, lambda var: f"{key}.mapping.parameters.{var}")
    except BaseException:
        slave.close()
        raise
    return PantographLink(name=p.name, k=k, key=key, slave=slave, kind=mode,
                          parameters=parameters, force=m["force"], disp=m["displacement"],
                          position=m.get("position") or None, x0=p.x0_m)


def open_system(scenario, fmus: Mapping[str, Any] | None = None, *,
                ordering: str | None = None) -> System:
    """Open every FMU of the scenario, set its parameters, and wire the system (see the module
    docstring).  ``fmus``: {"ModalCatenary": path, "LumpedPantograph": path} (or "catenary" /
    "pantograph"); None = cosim.fmus.build.cached_fmus().  ``ordering`` overrides
    ``scenario.simulation.master``.  Raises InputError for a problem with a user-given FMU or
    mapping; every instance is closed then."""
    if fmus is None:
        fmus = cached_fmus()
    sim = scenario.simulation
    ordering = ordering or sim.master
    sequential = algorithm(ordering).sequential    # ValueError naming the known ones
    names = [p.name for p in scenario.pantographs]
    cat_name = CATENARY_COMPONENT
    while cat_name in names:
        cat_name += "_"
    cat = FmuSlave(fmu_path(fmus, cat_c.MODEL), cat_name)
    system = System(scenario=scenario, ordering=ordering, h=float(sim.macro_step_s),
                    v=float(sim.speed_mps), catenary=cat, catenary_parameters={},
                    pantographs=[], contact=sim.contact)
    try:
        n_p = len(scenario.pantographs)
        for var in cat_c.PARAMETERS:
            cat.check(var, "parameter")
        for k in range(1, n_p + 1):
            cat.check(cat_c.x(k), "input")
            cat.check(cat_c.F(k), "input")
            cat.check(cat_c.w(k), "output")
        params = {"catenary_file": scenario.catenary_file or "",
                  "f_cutoff_hz": float(sim.f_cutoff_hz), "n_pantographs": n_p}
        system.uplift_window = all(cat.has(v, "parameter") for v in cat_c.UPLIFT_WINDOW)
        if system.uplift_window:   # the FMU restricts uplift_max to the analysis window
            params.update(zip(cat_c.UPLIFT_WINDOW, (float(scenario.analysis.start_m),
                                                    float(scenario.analysis.end_m))))
        if sim.contact == "catenary":      # the contact law in the catenary FMU
            for var in cat_c.CONTACT_PARAMETERS + (cat_c.EXTRAPOLATE_HEADS,):
                cat.check(var, "parameter")
            params.update({"contact_on_catenary": True,
                           "contact_stiffness": float(scenario.pantographs[0].params.get(
                               "contact_stiffness", lp_c.DEFAULT_CONTACT_STIFFNESS)),
                           cat_c.EXTRAPOLATE_HEADS: not sequential})
        system.catenary_parameters = params
        _set_all(cat, params, system.file, lambda var: None)
        for k, p in enumerate(scenario.pantographs, start=1):
            make = _contract_pantograph if p.mapping is None else _mapped_pantograph
            system.pantographs.append(make(k, p, scenario, fmus))
        for link in system.pantographs:
            static_state(link)      # the static law: a contract pantograph with its own contact
            if sim.contact == "catenary" and link.kind == "internal":
                link.parameters["internal_contact"] = False   # then it takes the force
                link.slave.set("internal_contact", False)
        _wire(system)
    except BaseException:
        system.close()
        raise
    return system


def _wire(system: System) -> None:
    """Connections, computed inputs and recorded signals of the system."""
    cat, h, v = system.catenary.name, system.h, system.v
    gs = algorithm(system.ordering).sequential    # pantographs stepped before the catenary
    signals, names = system.signals, system.signal_names
    for p in system.pantographs:
        k, pn = p.k, p.name
        w_k, x_k, F_k = (cat, cat_c.w(k)), (cat, cat_c.x(k)), (cat, cat_c.F(k))
        if p.position:
            system.connections.append((pn, p.position, *x_k))
            x_sig: Any = (pn, p.position)
        else:
            system.computed.append((Position(p.x0, v, name=f"x_{k}", lead=h if gs else 0.0),
                                    [x_k]))
            x_sig = Position(p.x0, v, name=f"x_{k}")
        y_sig: Any
        if system.contact == "catenary":   # head height in, the catenary's force out
            head = "y_head" if p.kind == "internal" else p.disp
            force_in = "F_contact_in" if p.kind == "internal" else p.force
            system.connections += [(pn, head, cat, cat_c.y(k)),
                                   (cat, cat_c.F_contact(k, "_next"), pn, force_in)]
            if p.kind == "internal":       # its static start height (not used while stepping)
                system.connections.append((*w_k, pn, p.disp))
            f_sig, y_sig = (cat, cat_c.F_contact(k)), (pn, head)
        elif p.kind == "force_in":
            law = ContactLaw((pn, p.disp), w_k, k_c=p.k_c, name=f"F_{k}")
            system.computed.append((law, [(pn, p.force), F_k]))
            f_sig, y_sig = law, (pn, p.disp)
        else:   # Jacobi: the catenary steps from t with the force extrapolated to t + h
            force = (lp_c.FORCE_NEXT if not gs and p.kind == "internal"
                     and p.slave.has(lp_c.FORCE_NEXT, "output") else p.force)
            system.connections += [(pn, force, *F_k), (*w_k, pn, p.disp)]
            f_sig = (pn, p.force)
            y_sig = (pn, "y_head") if p.kind == "internal" else None
        for kind, sig in (("x", x_sig), ("F", f_sig), ("w", w_k), ("y", y_sig)):
            if sig is not None:
                signals.append(sig)
                names.append(f"{kind}_{k}")
    c = system.catenary
    system.has_uplift = c.has(cat_c.UPLIFT_OUTPUT, "output")
    if system.has_uplift:
        signals.append((cat, cat_c.UPLIFT_OUTPUT))
        names.append("uplift_max")
    # the Real twin is read in the same fmi2GetReal as w_k (one FMI call less per step)
    system.slack_var = next((name for name, vtype in cat_c.SLACK_OUTPUTS
                             if c.has(name, "output") and c.variables[name].type == vtype), None)
    if system.slack_var is not None:
        signals.append((cat, system.slack_var))
        names.append("n_slack")

