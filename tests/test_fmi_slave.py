"""ModalCatenary.fmu and LumpedPantograph.fmu driven through fmpy (FMI 2.0 co-simulation).

The FMUs are built once per module (cosim.fmus.build.build_fmus) and driven with
fmpy.fmi2.FMU2Slave directly, with a logger callback that keeps the slave's messages.  Where the
catenary is not the point, a short 3-span catenary with modes to 20 Hz keeps the tests fast.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import threading
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException, calloc, free
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.validation import validate_fmu

from cosim.fmus.build import FMUS, PROBE_IN_FMU, build_fmus, cached_fmus, source_hash
from fmu_catenary import BUILTIN_CATENARY, CatenaryModel, load_catenary
from fmu_pantograph import LumpedPantograph as PantographCore
from fmu_pantograph import load_pantograph

ROOT = Path(__file__).resolve().parents[1]
F_CUT = 20.0      # Hz: modes kept in the fast tests
DT = 1e-3         # s: communication step
V = 250 / 3.6     # m/s
PROBE_IN_RESOURCES = PROBE_IN_FMU.removeprefix("resources/")
FMI_DISCARD, FMI_ERROR = 2, 3   # a refused call: fmi2Error (the loader's answer), never fatal


# --------------------------------------------------------------------------- helpers

def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def _dump_toml(doc: dict) -> str:
    """TOML text of {table: {key: scalar or list}} and {table: [ {..}, .. ]} (arrays of tables)."""
    out = []
    for table, body in doc.items():
        for entry in (body if isinstance(body, list) else [body]):
            out.append(f"[[{table}]]" if isinstance(body, list) else f"[{table}]")
            out += [f"{k} = {_toml_value(v)}" for k, v in entry.items()]
            out.append("")
    return "\n".join(out)


def write_catenary(path: Path, n_spans=3, **changes) -> Path:
    """The built-in catenary with n_spans spans and {"table.key": value} changes, as a file."""
    doc = tomllib.loads(Path(BUILTIN_CATENARY).read_text())
    doc["section"]["n_spans"] = n_spans
    for dotted, value in changes.items():
        table, key = dotted.split(".")
        doc[table][key] = value
    path.write_text(_dump_toml(doc))
    return path


class Fmu:
    """An extracted FMU: directory, model description, name -> variable."""

    def __init__(self, fmu_path: Path):
        self.path = fmu_path
        self.dir = extract(str(fmu_path))
        self.md = read_model_description(self.dir)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.identifier = self.md.coSimulation.modelIdentifier


class Slave:
    """One instance through fmpy.fmi2.FMU2Slave; messages holds the slave's (status, text)."""

    def __init__(self, fmu: Fmu, name: str, params: dict | None = None, inputs: dict | None = None,
                 start_time: float = 0.0):
        self.fmu, self.name = fmu, name
        self.messages: list[tuple[int, str]] = []

        def logger(env, instance, status, category, message):
            self.messages.append((int(status), message.decode("utf-8", "replace")))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._cb, self._logger = cb, logger
        self.s = FMU2Slave(guid=fmu.md.guid, unzipDirectory=fmu.dir,
                           modelIdentifier=fmu.identifier, instanceName=name)
        self.s.instantiate(callbacks=cb, loggingOn=True)
        self.t = start_time
        self.freed = False
        self.set(**(params or {}))
        self.s.setupExperiment(startTime=start_time)
        self.s.enterInitializationMode()
        self.set(**(inputs or {}))

    def set(self, **values):
        for name, value in values.items():
            v = self.fmu.vars[name]
            vr = [v.valueReference]
            {"Real": lambda: self.s.setReal(vr, [float(value)]),
             "Integer": lambda: self.s.setInteger(vr, [int(value)]),
             "Boolean": lambda: self.s.setBoolean(vr, [bool(value)]),
             "String": lambda: self.s.setString(vr, [str(value)])}[v.type]()

    def get(self, *names) -> list:
        out = []
        for name in names:
            v = self.fmu.vars[name]
            vr = [v.valueReference]
            out.append({"Real": self.s.getReal, "Integer": self.s.getInteger,
                        "Boolean": self.s.getBoolean}[v.type](vr)[0])
        return out

    def init(self):
        self.s.exitInitializationMode()
        return self

    def step(self, h=DT, **inputs):
        self.set(**inputs)
        self.s.doStep(self.t, h)
        self.t += h

    def errors(self) -> str:
        return " | ".join(m for s, m in self.messages if s == 3)

    def free(self):
        if not self.freed:
            self.s.freeInstance()
            self.freed = True


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    return build_fmus(tmp_path_factory.mktemp("fmus"))


@pytest.fixture(scope="module")
def cat_fmu(built):
    return Fmu(built["ModalCatenary"])


@pytest.fixture(scope="module")
def pan_fmu(built):
    return Fmu(built["LumpedPantograph"])


@pytest.fixture(scope="module")
def short_cat(tmp_path_factory):
    """3 spans, 0.5 permille presag (design height != 0 between the supports)."""
    return write_catenary(tmp_path_factory.mktemp("cat") / "short.toml",
                          **{"section.presag_per_span": 0.0005})


@pytest.fixture(scope="module")
def damped_cat(tmp_path_factory):
    """3 spans with strong mass-proportional damping (c = 10/s: the lowest mode, 0.83 Hz, is
    nearly critically damped, every mode decays at least like exp(-5 t))."""
    return write_catenary(tmp_path_factory.mktemp("cat") / "damped.toml",
                          **{"contact_wire.damping_alpha_per_s": 10.0,
                             "messenger.damping_alpha_per_s": 10.0})


def _close(a, b, rtol=1e-12):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = max(1e-300, float(np.max(np.abs(b))))
    np.testing.assert_allclose(a, b, rtol=rtol, atol=rtol * scale)


# --------------------------------------------------------------------------- packaging

def test_both_fmus_validate(built):
    for name, path in built.items():
        assert validate_fmu(str(path)) == [], name


def test_every_real_variable_has_a_defined_unit(built):
    """Every Real variable carries a unit, defined in UnitDefinitions by its SI base units (the
    one its description ends with), and `fmpy info` shows it in its Unit column."""
    base = {"m": {"m": 1}, "N": {"kg": 1, "m": 1, "s": -2}, "N/m": {"kg": 1, "s": -2},
            "km/h": {"m": 1, "s": -1}, "kg": {"kg": 1}, "Hz": {"s": -1}}
    for name, path in built.items():
        md = read_model_description(str(path))
        units = {u.name: u for u in md.unitDefinitions}
        for v in md.modelVariables:
            if v.type == "Real":
                assert v.unit in units and v.description.rstrip().endswith(f"[{v.unit}]"), v.name
        for unit, exps in base.items():
            if unit in units:
                bu = units[unit].baseUnit
                assert {k: getattr(bu, k) for k in ("kg", "m", "s") if getattr(bu, k)} == exps
        if "km/h" in units:
            assert units["km/h"].baseUnit.factor == pytest.approx(1 / 3.6, rel=1e-15)
        info = subprocess.run([sys.executable, "-m", "fmpy.cli", "info", str(path)],
                              capture_output=True, text=True)
        assert info.returncode == 0, info.stderr
        var, unit = ("w_wire", "m") if name == "LumpedPantograph" else ("F_1", "N")
        line = next(ln for ln in info.stdout.splitlines() if ln.split()[:1] == [var])
        assert line.split()[3] == unit, line


def test_fmu_contents_self_contained_and_unique(built):
    names = {}
    for name, path in built.items():
        with zipfile.ZipFile(path) as z:
            files = z.namelist()
            assert not [f for f in files if "__pycache__" in f or f.endswith(".pyc")], name
            res = [f[len("resources/"):] for f in files if f.startswith("resources/")]
            package, slave = FMUS[name]
            assert slave in res and z.read("resources/slavemodule.txt").decode() == slave[:-3]
            assert f"{package}/__init__.py" in res and f"{package}/data/en50318_2002.toml" in res
            # the slave module lives in its package; pythonfmu loads a short entry module
            assert f"{package}/{slave}" in res
            entry = z.read(f"resources/{slave}").decode()
            assert f"from {package}.{slave[:-3]} import {name}" in entry and len(
                entry.splitlines()) <= 6
            # shared, byte-identical in both: pythonfmu and the loader's probe (a script that
            # its name keeps from being imported)
            shared = [f for f in res if f.startswith("pythonfmu/") or f == PROBE_IN_RESOURCES]
            pyfmu = {f: z.read("resources/" + f) for f in shared}
            names[name] = ({f[:-3].replace("/", ".") for f in res
                            if f.endswith(".py") and f not in shared}, pyfmu)
        md = read_model_description(str(path))
        assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
        for v in md.modelVariables:
            assert v.description and v.description.rstrip().endswith("]"), (name, v.name)
    (cat_mods, cat_pyfmu), (pan_mods, pan_pyfmu) = names["ModalCatenary"], names["LumpedPantograph"]
    assert not cat_mods & pan_mods, cat_mods & pan_mods
    assert {m.split(".")[0] for m in cat_mods} == {"modalcatenary_slave", "fmu_catenary"}
    assert {m.split(".")[0] for m in pan_mods} == {"lumpedpantograph_slave", "fmu_pantograph"}
    assert cat_pyfmu == pan_pyfmu     # the one shared package is byte-identical


def test_contract_variables(cat_fmu, pan_fmu):
    def spec(fmu):
        return {n: (v.type, v.causality) for n, v in fmu.vars.items()}
    cat = spec(cat_fmu)
    assert cat["catenary_file"] == ("String", "parameter")
    assert cat["f_cutoff_hz"] == ("Real", "parameter")
    assert cat["n_pantographs"] == ("Integer", "parameter")
    assert cat["n_slack"] == ("Integer", "output") and cat["uplift_max"] == ("Real", "output")
    for k in range(1, 5):
        assert cat[f"x_{k}"] == cat[f"F_{k}"] == ("Real", "input")
        assert cat[f"w_{k}"] == cat[f"v_{k}"] == ("Real", "output")
    pan = spec(pan_fmu)
    for p in "m1 k1 c1 m2 k2 c2 m3 k3 c3 F_static c_aero speed_kmh x0 contact_stiffness".split():
        assert pan[p] == ("Real", "parameter"), p
    assert pan["internal_contact"] == ("Boolean", "parameter")
    assert pan["w_wire"] == pan["F_contact_in"] == ("Real", "input")
    for o in ("x", "y_head", "v_head", "F_contact"):
        assert pan[o] == ("Real", "output")
    assert float(pan_fmu.vars["contact_stiffness"].start) == 50e3


# --------------------------------------------------------------------------- FMU == core

PAN_PARAMS = dict(m1=8.1, k1=5000.0, c1=12.0, m2=14.0, k2=60.0, c2=80.0, F_static=110.0,
                  c_aero=0.002, speed_kmh=250.0, x0=12.5, contact_stiffness=60e3)


def _wire(i):
    t = i * DT
    return 0.01 * math.sin(2 * math.pi * 3.0 * t) + 0.002 * math.sin(2 * math.pi * 17.0 * t)


@pytest.mark.parametrize("internal", [True, False])
def test_pantograph_fmu_equals_core(pan_fmu, internal):
    fmu = Slave(pan_fmu, "pan", params=dict(PAN_PARAMS, internal_contact=internal),
                inputs={"w_wire": _wire(0)}).init()
    core_params = {k: v for k, v in PAN_PARAMS.items() if k not in ("x0", "contact_stiffness")}
    core = PantographCore(load_pantograph(None).replace(**core_params))
    kc = PAN_PARAMS["contact_stiffness"]
    core.set_static(w_wire=_wire(0), k_contact=kc)
    assert core.F_contact > 100
    names = ("x", "y_head", "v_head", "F_contact")
    got, want = [fmu.get(*names)], [[12.5, core.y_head, core.v_head, core.F_contact]]
    for i in range(1, 401):
        F_in = 110.0 + 30.0 * math.sin(0.05 * i)
        fmu.step(w_wire=_wire(i), F_contact_in=F_in)
        if internal:      # the wire extrapolated from the last two inputs (none before step 1)
            core.step_internal(DT, _wire(i), kc, 0.0 if i == 1 else (_wire(i) - _wire(i - 1)) / DT)
        else:
            core.step(DT, F_in)
        got.append(fmu.get(*names))
        want.append([12.5 + V * i * DT, core.y_head, core.v_head, core.F_contact])
    fmu.free()
    got, want = np.array(got), np.array(want)
    for j, name in enumerate(names):
        _close(got[:, j], want[:, j])
    assert np.ptp(want[:, 3]) > 10     # the force really varies


@pytest.mark.parametrize("extrapolate", [True, False])
def test_pantograph_meets_a_uniformly_rising_wire_where_it_is_at_the_end_of_the_step(pan_fmu,
                                                                                     extrapolate):
    """A wire rising at 0.2 m/s, handed over at the start of each step (as a Gauss–Seidel or
    Jacobi master does): with extrapolate_wire (default) the head meets it at its exact
    end-of-step height from the second step on (linear extrapolation is exact for a linear
    motion); with extrapolate_wire = false at the start-of-step height, one step behind."""
    rise = 0.2 * DT                                   # m per step
    fmu = Slave(pan_fmu, "pan", params={"internal_contact": True, "extrapolate_wire": extrapolate},
                inputs={"w_wire": 0.0}).init()
    core = PantographCore(load_pantograph(None))
    core.set_static(0.0, 50e3)
    for i in range(1, 301):
        fmu.step(w_wire=(i - 1) * rise)              # the wire at the start of the step
        core.step_internal(DT, (i if extrapolate and i > 1 else i - 1) * rise, 50e3)
        assert fmu.get("F_contact")[0] == pytest.approx(core.F_contact, rel=1e-11)
    fmu.free()


def test_pantograph_force_next_is_the_linear_extrapolation(pan_fmu):
    """F_contact_next = max(0, 2 F(t) - F(t - h)) after every step (the force extrapolated to
    the next communication point for a Jacobi master's catenary), F itself at the start; the
    wire lifted off the head, it stays at 0."""
    fmu = Slave(pan_fmu, "pan", params={"internal_contact": True}, inputs={"w_wire": _wire(0)}).init()
    F_prev, next_ = fmu.get("F_contact", "F_contact_next")
    assert next_ == F_prev > 100
    for i in range(1, 301):
        fmu.step(w_wire=_wire(i) if i < 250 else 0.5)     # from step 250 the wire is far above
        F, next_ = fmu.get("F_contact", "F_contact_next")
        assert next_ == max(0.0, 2.0 * F - F_prev)
        F_prev = F
    assert F == next_ == 0.0
    fmu.free()


def test_pantograph_starts_static_against_the_wire(pan_fmu):
    """No start-up spike: pressed against the wire at w_wire, the head stays put with its
    static force (internal contact, wire held still)."""
    w0 = 0.004
    fmu = Slave(pan_fmu, "pan", params={"internal_contact": True}, inputs={"w_wire": w0}).init()
    y0, F0 = fmu.get("y_head", "F_contact")
    assert F0 == PantographCore(load_pantograph(None)).set_static(w0, 50e3)   # ~118 N
    assert y0 - w0 == pytest.approx(F0 / 50e3, rel=1e-12)   # penetration = F / k_c
    for _ in range(200):
        fmu.step(w_wire=w0)
    y, v, F = fmu.get("y_head", "v_head", "F_contact")
    fmu.free()
    assert abs(F - F0) < 1e-9 * F0 and abs(y - y0) < 1e-12 and abs(v) < 1e-12


def test_start_time_is_the_fmu_time(pan_fmu):
    """setupExperiment(startTime) sets the FMU's own time: steps must start there, and
    x = x0 + v (t - t_start)."""
    t0 = 2.5
    p = Slave(pan_fmu, "pan", params={"x0": 100.0, "speed_kmh": 360.0}, start_time=t0).init()
    assert p.get("x") == [100.0]
    with pytest.raises(FMICallException):
        p.s.doStep(0.0, DT)
    assert "currentCommunicationPoint = 0.0" in p.errors()
    for _ in range(10):
        p.step()
    assert p.get("x")[0] == pytest.approx(100.0 + 100.0 * 10 * DT, rel=1e-12)
    p.free()


def _cat_inputs(i, n, amp=25.0):
    """Positions (two pantographs 40 m apart, moving) and forces at step i [m], [N]."""
    x = [45.0 + V * i * DT + 40.0 * k for k in range(n)]
    F = [120.0 + amp * math.sin(0.03 * i + k) for k in range(n)]
    return x, F


@pytest.mark.parametrize("amp", [25.0, 400.0])   # 400 N: droppers slacken
def test_catenary_fmu_equals_core(cat_fmu, short_cat, amp):
    n = 2
    x0, F0 = _cat_inputs(0, n, amp)
    fmu = Slave(cat_fmu, "cat", params=dict(catenary_file=str(short_cat), f_cutoff_hz=F_CUT,
                                            n_pantographs=n),
                inputs={"x_1": x0[0], "x_2": x0[1], "F_1": F0[0], "F_2": F0[1]}).init()
    core = CatenaryModel(load_catenary(short_cat), F_CUT, n)
    core.set_static_contact(x0, F0)
    outs = ("w_1", "w_2", "v_1", "v_2", "uplift_max", "w_3", "w_4", "v_3", "v_4")

    def core_out(x):
        w, v = core.contact_height(x)
        return [*w, *v, max(core.support_uplift()), 0.0, 0.0, 0.0, 0.0]

    got, want, slack = [fmu.get(*outs)], [core_out(x0)], []
    for i in range(1, 301):
        x, F = _cat_inputs(i, n, amp)
        fmu.step(x_1=x[0], x_2=x[1], F_1=F[0], F_2=F[1])
        core.step(DT, x, F)
        got.append(fmu.get(*outs))
        want.append(core_out(x))
        slack.append((*fmu.get("n_slack", "n_slack_real"), core.n_slack))
    fmu.free()
    got, want = np.array(got), np.array(want)
    for j, name in enumerate(outs[:5]):
        _close(got[:, j], want[:, j])
    assert np.all(got[:, 5:] == 0.0)
    assert all(a == c and b == c for a, b, c in slack)   # the Real twin too
    assert any(c > 0 for _, _, c in slack) == (amp > 100.0)
    assert np.ptp(want[:, 0]) > 1e-3   # the wire really moves


def test_zero_force_holds_static_profile(cat_fmu, short_cat):
    """F = 0: the contact wire stays at its design height at every dropper (0.1 mm), 2 s."""
    model = CatenaryModel(load_catenary(short_cat), F_CUT, 4)
    xd = model.dropper_x
    design = model.design_profile(xd)
    assert np.ptp(design) > 0.01                  # presag: not a trivially flat profile
    fmu = Slave(cat_fmu, "cat", params=dict(catenary_file=str(short_cat), f_cutoff_hz=F_CUT,
                                            n_pantographs=4),
                inputs={f"x_{k}": xd[k - 1] for k in range(1, 5)}).init()
    worst, seen = 0.0, set()
    for i in range(1, 2001):
        idx = [(4 * i + k) % len(xd) for k in range(4)]
        fmu.step(**{f"x_{k + 1}": xd[j] for k, j in enumerate(idx)})
        w = fmu.get("w_1", "w_2", "w_3", "w_4")
        worst = max(worst, float(np.max(np.abs(np.array(w) - design[idx]))))
        seen.update(idx)
    uplift, n_slack = fmu.get("uplift_max", "n_slack")
    fmu.free()
    assert seen == set(range(len(xd)))
    assert worst < 1e-4
    assert abs(uplift) < 1e-9 and n_slack == 0


def test_constant_100N_gives_static_uplift(cat_fmu, damped_cat):
    """100 N held at mid-span from t = 0: after the transient has died out the uplift equals
    the core's static solution (and the elasticity is in the usual 0.2-0.6 mm/N range)."""
    model = CatenaryModel(load_catenary(damped_cat), F_CUT, 1)
    x_mid = 0.5 * (model.section_start_m + model.section_end_m)
    static = float(model.static_response([x_mid], [100.0])[0])
    fmu = Slave(cat_fmu, "cat", params=dict(catenary_file=str(damped_cat), f_cutoff_hz=F_CUT),
                inputs={"x_1": x_mid, "F_1": 0.0}).init()
    w0 = fmu.get("w_1")[0]
    h = 4e-3
    for i in range(1000):        # 4 s
        fmu.step(h, F_1=100.0)
    w, v, n_slack = fmu.get("w_1", "v_1", "n_slack")
    fmu.free()
    assert 0.02 < static < 0.06
    assert w - w0 == pytest.approx(static, rel=1e-4)
    assert abs(v) < 1e-5 and n_slack == 0


# --------------------------------------------------------------------------- instances

def test_instances_are_independent(cat_fmu, pan_fmu, short_cat, damped_cat):
    """Two catenaries and two pantographs with different parameters, stepped interleaved in one
    process, each give what its own core gives."""
    cats = [Slave(cat_fmu, "catA", params=dict(catenary_file=str(short_cat), f_cutoff_hz=F_CUT),
                  inputs={"x_1": 50.0, "F_1": 100.0}).init(),
            Slave(cat_fmu, "catB", params=dict(catenary_file=str(damped_cat), f_cutoff_hz=15.0),
                  inputs={"x_1": 70.0, "F_1": 140.0}).init()]
    cores = [CatenaryModel(load_catenary(short_cat), F_CUT, 1),
             CatenaryModel(load_catenary(damped_cat), 15.0, 1)]
    cores[0].set_static_contact([50.0], [100.0])
    cores[1].set_static_contact([70.0], [140.0])
    pans = [Slave(pan_fmu, "panA", params={"internal_contact": True}, inputs={"w_wire": 0.0}).init(),
            Slave(pan_fmu, "panB", params={"internal_contact": True, "m1": 9.0, "F_static": 90.0},
                  inputs={"w_wire": 0.0}).init()]
    ref = load_pantograph(None)
    pcores = [PantographCore(ref), PantographCore(ref.replace(m1=9.0, F_static=90.0))]
    for p in pcores:
        p.set_static(0.0, 50e3)
    for i in range(1, 101):
        for k, (c, core) in enumerate(zip(cats, cores)):
            x, F = 50.0 + 20.0 * k + V * i * DT, 100.0 + 40.0 * k + 10 * math.sin(0.1 * i)
            c.step(x_1=x, F_1=F)
            core.step(DT, [x], [F])
            w_core = core.contact_height([x])[0][0]
            assert c.get("w_1")[0] == pytest.approx(w_core, rel=1e-12, abs=1e-15)
        for k, (p, core) in enumerate(zip(pans, pcores)):
            w = 0.003 * math.sin(0.05 * i + k)
            p.step(w_wire=w)
            rate = 0.0 if i == 1 else (w - 0.003 * math.sin(0.05 * (i - 1) + k)) / DT
            core.step_internal(DT, w, 50e3, rate)
            assert p.get("F_contact")[0] == pytest.approx(core.F_contact, rel=1e-12)
    assert cats[0].get("w_1") != cats[1].get("w_1") and pans[0].get("y_head") != pans[1].get("y_head")
    for s in cats + pans:
        s.free()


def test_many_instantiate_free_cycles(pan_fmu, cat_fmu, short_cat):
    for i in range(200):
        p = Slave(pan_fmu, f"p{i}", params={"internal_contact": True, "F_static": 100.0 + i % 7},
                  inputs={"w_wire": 0.0}).init()
        p.step(w_wire=0.0)
        assert p.get("F_contact")[0] == pytest.approx(100.0 + i % 7, rel=0.03)  # k2: ~1 %
        p.s.terminate()
        p.free()
    for i in range(4):
        c = Slave(cat_fmu, f"c{i}", params=dict(catenary_file=str(short_cat), f_cutoff_hz=F_CUT),
                  inputs={"x_1": 60.0, "F_1": 0.0}).init()
        c.step(x_1=60.0, F_1=0.0)
        c.s.terminate()
        c.free()


# --------------------------------------------------------------------------- FMU state

def _run(slave, inputs, h=DT):
    out = []
    for vals in inputs:
        slave.step(h, **vals)
        out.append(slave.get(*slave.outputs))
    return out


@pytest.mark.parametrize("which", ["ModalCatenary", "LumpedPantograph"])
def test_get_step_set_step_is_exact(which, cat_fmu, pan_fmu, short_cat):
    if which == "ModalCatenary":
        s = Slave(cat_fmu, "cat", params=dict(catenary_file=str(short_cat), f_cutoff_hz=F_CUT),
                  inputs={"x_1": 40.0, "F_1": 120.0}).init()
        s.outputs = ("w_1", "v_1", "uplift_max", "n_slack")
        inputs = [{"x_1": 40.0 + V * i * DT, "F_1": 120.0 + 30 * math.sin(0.2 * i)}
                  for i in range(1, 121)]
    else:
        s = Slave(pan_fmu, "pan", params={"internal_contact": True}, inputs={"w_wire": 0.0}).init()
        s.outputs = ("x", "y_head", "v_head", "F_contact")
        inputs = [{"w_wire": 0.004 * math.sin(0.2 * i)} for i in range(1, 121)]
    _run(s, inputs[:40])
    t_saved = s.t
    state = s.s.getFMUstate()
    first = _run(s, inputs[40:])
    s.s.setFMUstate(state)
    s.t = t_saved
    second = _run(s, inputs[40:])
    assert first == second                     # bit for bit
    blob = s.s.serializeFMUstate(state)
    s.s.freeFMUstate(state)
    json.loads(blob.decode())                  # JSON, as pythonfmu serialises it
    restored = s.s.deSerializeFMUstate(blob)
    s.s.setFMUstate(restored)
    s.t = t_saved
    assert _run(s, inputs[40:]) == first
    s.s.freeFMUstate(restored)
    s.free()


def test_catenary_solves_the_joint_static_equilibrium_of_unset_inputs(cat_fmu, short_cat):
    """Two contact points whose x_k, F_k are not set before exitInitializationMode: the catenary
    starts at x0_k under the forces of the laws F_static_k - k_static_k w_k, in equilibrium with
    its own static heights (the law holds at the reported heights to 1e-9 N), and its state is
    the one of an instance given those forces and positions as inputs (the wire to 1e-12 m); a
    pantograph whose law cannot reach the wire lifted by its neighbour 1 m away gets F_2 = 0."""
    law = {"x0_1": 50.0, "F_static_1": 118.0, "k_static_1": 49.0,
           "x0_2": 110.0, "F_static_2": 90.0, "k_static_2": 2000.0}
    a = Slave(cat_fmu, "law", params={"catenary_file": str(short_cat), "f_cutoff_hz": F_CUT,
                                      "n_pantographs": 2, **law}).init()
    x1, x2, F1, F2, w1, w2 = a.get("x_1", "x_2", "F_1", "F_2", "w_1", "w_2")
    assert (x1, x2) == (50.0, 110.0)
    assert F1 == pytest.approx(118.0 - 49.0 * w1, abs=1e-9)
    assert F2 == pytest.approx(90.0 - 2000.0 * w2, abs=1e-9) and F2 > 0
    b = Slave(cat_fmu, "given", params={"catenary_file": str(short_cat), "f_cutoff_hz": F_CUT,
                                        "n_pantographs": 2},
              inputs={"x_1": x1, "x_2": x2, "F_1": F1, "F_2": F2}).init()
    _close(b.get("w_1", "w_2"), [w1, w2])
    c = Slave(cat_fmu, "weak", params={"catenary_file": str(short_cat), "f_cutoff_hz": F_CUT,
                                       "n_pantographs": 2, **law, "x0_2": 51.0,
                                       "F_static_2": 1.0}).init()
    F1c, F2c, w1c, w2c = c.get("F_1", "F_2", "w_1", "w_2")
    assert F2c == 0.0 and 1.0 - 2000.0 * w2c < 0     # lifted above its reach by pantograph 1
    assert F1c == pytest.approx(118.0 - 49.0 * w1c, abs=1e-9)
    for s in (a, b, c):
        s.free()


def test_lone_pantograph_rests_in_static_equilibrium(pan_fmu):
    """Run alone with its defaults (nothing set, nothing connected), the pantograph rests pressed
    against a rigid wire at the nominal height for 1 s: head height and contact force stay the
    core's static ones (before: internal_contact was false, so F_contact_in = 0 and the head
    rose to F_static/k2 = 2.4 m)."""
    p = Slave(pan_fmu, "lone").init()
    core = PantographCore(load_pantograph(None))
    F0 = core.set_static(0.0, 50e3)
    for _ in range(1000):
        p.step()
    y, F = p.get("y_head", "F_contact")
    assert F == pytest.approx(F0, rel=1e-9) and 100.0 < F < 120.0
    assert y == pytest.approx(core.y_head, abs=1e-12) and abs(y) < 0.01
    p.free()


def test_reset_gives_a_fresh_instance_with_default_parameters(pan_fmu):
    p = Slave(pan_fmu, "pan", params={"internal_contact": False, "F_static": 90.0}).init()
    p.step()
    p.s.reset()
    assert p.get("F_static", "internal_contact") == [120.0, 1]
    p.set(internal_contact=True, F_static=100.0)
    p.s.setupExperiment(startTime=0.0)
    p.s.enterInitializationMode()
    p.s.exitInitializationMode()
    p.t = 0.0
    p.step()
    core = PantographCore(load_pantograph(None).replace(F_static=100.0))
    core.set_static(0.0, 50e3)
    core.step_internal(DT, 0.0, 50e3)
    assert p.get("F_contact") == [core.F_contact]
    p.free()


# --------------------------------------------------------------------------- errors

def _init_error(slave):
    with pytest.raises(FMICallException) as info:
        slave.init()
    return info.value.status


@pytest.mark.parametrize("params, expect", [
    ({"catenary_file": "/no/such/catenary.toml"}, ["catenary_file", "/no/such/catenary.toml"]),
    ({"n_pantographs": 5}, ["n_pantographs = 5"]),
    ({"n_pantographs": 0}, ["n_pantographs = 0"]),
    ({"f_cutoff_hz": -3.0}, ["f_cutoff_hz = -3.0"]),
])
def test_catenary_bad_parameter(cat_fmu, params, expect):
    s = Slave(cat_fmu, "cat", params=params)
    assert _init_error(s) == FMI_ERROR
    for text in expect:
        assert text in s.errors(), s.messages
    s.free()


def test_catenary_malformed_file(cat_fmu, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[section]\nn_spans = = 3\n")
    s = Slave(cat_fmu, "cat", params={"catenary_file": str(bad)})
    assert _init_error(s) == FMI_ERROR
    assert "catenary_file" in s.errors() and str(bad) in s.errors() and "TOML" in s.errors()
    s.free()
    wrong = write_catenary(tmp_path / "wrong.toml", **{"contact_wire.tension_N": -5.0})
    s = Slave(cat_fmu, "cat", params={"catenary_file": str(wrong)})
    assert _init_error(s) == FMI_ERROR
    assert "tension_N" in s.errors() and "-5.0" in s.errors()
    s.free()


@pytest.mark.parametrize("params, expect", [
    ({"m1": -7.2}, "m1 = -7.2"),
    ({"k1": float("nan")}, "k1 = nan"),
    ({"contact_stiffness": 0.0}, "contact_stiffness = 0.0"),
    ({"m3": 2.0, "k3": -1.0}, "k3 = -1.0"),
])
def test_pantograph_bad_parameter(pan_fmu, params, expect):
    s = Slave(pan_fmu, "pan", params=params)
    assert _init_error(s) == FMI_ERROR
    assert expect in s.errors(), s.messages
    s.free()


def test_step_errors_are_reported_and_recoverable(cat_fmu, pan_fmu, short_cat):
    c = Slave(cat_fmu, "cat", params=dict(catenary_file=str(short_cat), f_cutoff_hz=F_CUT),
              inputs={"x_1": 40.0, "F_1": 0.0}).init()
    p = Slave(pan_fmu, "pan", inputs={"w_wire": 0.0}).init()
    cases = [
        (c, dict(h=0.0), "communicationStepSize = 0.0"),
        (c, dict(h=-1e-3), "communicationStepSize = -0.001"),
        (c, dict(t=0.5), "currentCommunicationPoint = 0.5"),
        (c, dict(F_1=float("nan")), "F_1 = nan"),
        (c, dict(x_1=float("inf")), "x_1 = inf"),
        (c, dict(x_1=1e6), ("1000000.0", "outside")),  # outside the catenary: core message
        (p, dict(w_wire=float("-inf")), "w_wire = -inf"),
        (p, dict(F_contact_in=float("nan")), "F_contact_in = nan"),
        (p, dict(h=float("nan")), "communicationStepSize = nan"),
    ]
    for slave, case, expect in cases:
        good = {k: v for k, v in (("x_1", 40.0), ("F_1", 0.0)) if slave is c} or \
               {"w_wire": 0.0, "F_contact_in": 0.0}
        before = list(slave.messages)
        bad = dict(good, **{k: v for k, v in case.items() if k not in ("h", "t")})
        slave.set(**bad)
        with pytest.raises(FMICallException) as info:
            slave.s.doStep(case.get("t", slave.t), case.get("h", DT))
        assert info.value.status == FMI_DISCARD
        new = [m for s, m in slave.messages[len(before):] if s == 3]
        expect = (expect,) if isinstance(expect, str) else expect
        assert new and all(e in new[-1] for e in expect), (expect, new)
        slave.step(**good)                        # the state is unchanged: stepping goes on
    assert all(math.isfinite(v) for v in c.get("w_1", "v_1") + p.get("y_head", "v_head"))
    assert p.t == pytest.approx(len([1 for s, _, _ in cases if s is p]) * DT)
    c.free()
    p.free()


def test_failed_instance_can_be_freed_and_process_survives(pan_fmu, cat_fmu):
    """After a refused initialisation (fmi2Error) many times over, freeing works, other instances work
    and the interpreter is intact (the binary's double release is compensated)."""
    import gc
    for i in range(30):
        s = Slave(pan_fmu, f"bad{i}", params={"m2": -1.0})
        assert _init_error(s) == FMI_ERROR
        s.free()
        gc.collect()
    c = Slave(cat_fmu, "badcat", params={"n_pantographs": 9})
    assert _init_error(c) == FMI_ERROR
    c.free()
    gc.collect()
    ok = Slave(pan_fmu, "ok", params={"internal_contact": True}).init()
    ok.step()
    assert ok.get("F_contact")[0] > 0
    ok.free()


def test_wrong_type_value_reference_is_an_error_not_a_crash(cat_fmu):
    s = Slave(cat_fmu, "cat", params={"f_cutoff_hz": F_CUT, "catenary_file": ""})
    vr_file = cat_fmu.vars["catenary_file"].valueReference
    with pytest.raises(FMICallException) as info:
        s.s.getReal([vr_file])                      # a String asked for as Real
    assert info.value.status == FMI_ERROR
    assert "get_real" in s.errors() and "not of type Real" in s.errors()
    s.free()


# --------------------------------------------------------------------------- build cache

def test_cached_fmus_builds_once_and_is_race_safe(tmp_path):
    results, errors = [], []

    def worker():
        try:
            results.append(cached_fmus(tmp_path))
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=worker) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert results[0] == results[1]
    final = tmp_path / source_hash()
    assert set(results[0]) == set(FMUS)
    assert all(p.parent == final and p.is_file() for p in results[0].values())
    assert sorted(p.name for p in tmp_path.iterdir()) == [final.name]   # no temporary leftovers
    mtimes = {p: p.stat().st_mtime_ns for p in results[0].values()}
    assert cached_fmus(tmp_path) == results[0]
    assert {p: p.stat().st_mtime_ns for p in results[0].values()} == mtimes   # reused, not rebuilt


def test_cache_keeps_the_most_recently_used_builds(tmp_path):
    """Old builds are removed after a new one (KEEP_BUILDS kept, by last use); anything that
    is not a build of ours stays."""
    from cosim.fmus.build import KEEP_BUILDS, _prune
    builds = []
    for i in range(KEEP_BUILDS + 2):
        d = tmp_path / f"{i:020x}"
        d.mkdir()
        (d / "ModalCatenary.fmu").write_bytes(b"x")
        os.utime(d, (1000.0 + i, 1000.0 + i))
        builds.append(d)
    os.utime(builds[0], (5000.0, 5000.0))                     # the oldest build, used last
    foreign = tmp_path / ("f" * 20)
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")                # not only FMUs: not ours
    (tmp_path / ".0123.tmp").mkdir()                          # a build in progress
    removed = _prune(tmp_path)
    assert sorted(removed) == builds[1:3]
    assert all(d.exists() for d in [builds[0], *builds[3:], foreign, tmp_path / ".0123.tmp"])


# --------------------------------------------------------------------------- process exit

_CHILD = r"""
import sys
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
cat_dir, pan_dir, cat_file = sys.argv[1:4]
slaves = []
for d, params in ((cat_dir, None), (pan_dir, None), (pan_dir, None)):
    md = read_model_description(d)
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=f"i{len(slaves)}")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s.instantiate()
    if d == cat_dir:
        s.setString([vr["catenary_file"]], [cat_file])
        s.setReal([vr["f_cutoff_hz"]], [10.0])
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    for k in range(20):
        s.doStep(k * 1e-3, 1e-3)
    slaves.append(s)
for s in slaves[:-1]:          # the last one is left alive: a host may exit without freeing
    s.terminate()
    s.freeInstance()
print("done", flush=True)
"""


def test_no_abort_at_exit_over_50_processes(cat_fmu, pan_fmu, tmp_path):
    """pythonfmu 0.7's binary used to read freed memory at exit (docs/fmu_host.md); the FMUs now hook
    finalizePythonInterpreter before the static destructors.  50 fresh interpreters that load
    both FMUs, step, free and exit must all end with rc 0 and no heap-corruption message."""
    cat_file = write_catenary(tmp_path / "tiny.toml", n_spans=1)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    args = [sys.executable, "-c", _CHILD, cat_fmu.dir, pan_fmu.dir, str(cat_file)]
    failures, done = [], 0
    for batch in range(25):                       # 2 at a time: the machine has 2 cores
        procs = [subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                                  text=True) for _ in range(2)]
        for proc in procs:
            out, err = proc.communicate(timeout=120)
            done += 1
            bad_words = ("corrupted", "double free", "free():", "Segmentation", "Aborted")
            if proc.returncode != 0 or "done" not in out or any(w in err for w in bad_words):
                failures.append((proc.returncode, err[-500:]))
    assert done == 50
    assert not failures, failures


def _without_exit_hook(fmu: Fmu, dest: Path) -> Path:
    """A copy of the extracted FMU whose slave does not register the exit hook."""
    shutil.copytree(fmu.dir, dest)
    package, module = FMUS[fmu.identifier]
    slave = dest / "resources" / package / module
    text = slave.read_text()
    assert text.count("hook_exit(self.modelName)") == 1
    slave.write_text(text.replace("hook_exit(self.modelName)", "pass"))
    return dest


_GUARD_CHILD = r"""
import sys
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
if sys.argv[1] == "guard":
    from cosim.process.exit_guard import install_exit_guard
    install_exit_guard()
for i, d in enumerate(sys.argv[2:]):
    md = read_model_description(d)
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=f"p{i}")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    for k in range(10):
        s.doStep(k * 1e-3, 1e-3)
    s.terminate()
    s.freeInstance()
if sys.argv[1] == "count":
    from cosim.process.exit_guard import reset_pythonfmu_binaries
    print("reset", reset_pythonfmu_binaries())
print("done", flush=True)
"""


def test_exit_hook_registered_and_guard_finds_binaries(pan_fmu, tmp_path):
    plain = _without_exit_hook(pan_fmu, tmp_path / "plain")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, "-c", _GUARD_CHILD, "count", pan_fmu.dir, str(plain)],
                         env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "reset 2" in out.stdout, (out.stdout, out.stderr[-1000:])
    p = Slave(pan_fmu, "hooked").init()          # in this process: the slave hooked its binary
    hooked = sys.modules["fmu_pantograph.fmi_support"].EXIT_HOOKED
    lib = os.path.realpath(Path(pan_fmu.dir) / "binaries" / "linux64"
                           / "LumpedPantograph_pythonfmu.so")    # behind the native loader
    assert lib in {os.path.realpath(h) for h in hooked}
    p.free()


@pytest.mark.slow
@pytest.mark.skipif(not shutil.which("valgrind"), reason="valgrind not available")
@pytest.mark.parametrize("how", ["fmu_hook", "guard"])
def test_exit_reads_no_freed_memory_under_valgrind(pan_fmu, tmp_path, how):
    """The use after free at exit is deterministic under valgrind (it does not always abort):
    without a fix every loaded binary reads its freed PyState block in onLibraryUnload."""
    if how == "fmu_hook":        # two copies of the FMU as built: two binaries in the process
        shutil.copytree(pan_fmu.dir, tmp_path / "copy")
        dirs, mode = [pan_fmu.dir, str(tmp_path / "copy")], "plain"
    else:                        # two copies without the in-FMU hook, cosim.process.exit_guard instead
        dirs = [str(_without_exit_hook(pan_fmu, tmp_path / n)) for n in ("a", "b")]
        mode = "guard"
    env = dict(os.environ, PYTHONMALLOC="malloc",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run(["valgrind", "--error-limit=no", sys.executable, "-c", _GUARD_CHILD,
                           mode, *dirs], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0 and "done" in proc.stdout, proc.stderr[-2000:]
    freed = [line for line in proc.stderr.splitlines() if "free'd" in line]
    assert not freed, "\n".join(freed)
