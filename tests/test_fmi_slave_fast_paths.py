"""The co-simulation fast paths against their plain paths (issue 20).

The slaves' fast Real access (fmi_slave.fmi_support._accessor: once initialised, the attribute
names behind the value references of an fmi2GetReal / fmi2SetReal are kept, and the next call
with the same references reads or writes those attributes at once) against the per-variable
getters and setters (``SlaveSupport.FAST_PATHS = False``): the same values, bit for bit, under
any call order a foreign host may use, and the same co-simulated series.

The FMUs run in this process (pythonfmu's binary calls into this interpreter), so the Python
instance behind each FMU instance is at hand, and its class decides its path.
"""
from __future__ import annotations

import collections
import gc

import numpy as np
import pytest

from cosim.engine.fmu_slave import FmuSlave
from cosim.fmus.build import cached_fmus
from fmi_slave.fmi_support import SlaveSupport
from fmu_catenary.modalcatenary_slave import ModalCatenary  # the FMUs loaded here run these
from fmu_pantograph.lumpedpantograph_slave import LumpedPantograph

from conftest import scenario_toml, short_catenary_dict, write_toml

DT = 1e-3


def python_instance(slave: FmuSlave) -> SlaveSupport:
    """The Python object behind the FMU instance: the newest instance of its own class (one of
    this tree's SlaveSupport classes; after fmi2Reset, the new one)."""
    classes = {type(o) for o in gc.get_objects()
               if isinstance(o, SlaveSupport) and o.instance_name == slave.name}
    assert len(classes) == 1, "the FMU does not run this tree's fmi_support in this process"
    return classes.pop()._instance()


def catenary(path, name: str, fast: bool, catenary_file) -> tuple[FmuSlave, SlaveSupport]:
    s = FmuSlave(path, name)
    inst = python_instance(s)
    type(inst).FAST_PATHS = fast          # the instance's own class (one per instance)
    s.set("catenary_file", str(catenary_file))
    s.set("f_cutoff_hz", 20.0)
    return s, inst


def test_fast_real_access_reads_what_the_getters_read_in_any_call_order(tmp_path):
    """Two catenary instances, one on each path, take the same calls: reads before any step,
    inputs set after a read, reads without a step between them (the outputs stay those of the
    last step, the inputs read back are the new ones), steps with changed inputs, other and
    reordered sets of value references, fmi2GetFMUstate / fmi2SetFMUstate, fmi2Reset and a new
    initialisation. Every value read is the same on both, bit for bit; the fast instance did
    take its fast path and the plain one never did."""
    cat_file = write_toml(tmp_path / "short.toml", short_catenary_dict())
    path = cached_fmus()["ModalCatenary"]
    (a, fa), (b, fb) = (catenary(path, "fast", True, cat_file),
                        catenary(path, "plain", False, cat_file))
    outs = [n for n, v in a.variables.items() if v.causality == "output" and v.type == "Real"]
    ins = ["x_1", "F_1"]
    groups = [outs, ["w_1"], ["uplift_max", "w_1", "x_1"], ins, ins[::-1] + outs[:3]]

    def both(action):
        ra, rb = action(a), action(b)
        if ra is not None:
            assert np.array_equal(ra, rb, equal_nan=True), (ra, rb)
        return ra

    def read(names):
        return both(lambda s: s.get_reals(s.real_refs(names)).copy())

    def init():
        both(lambda s: s.setup_experiment(0.0))
        both(lambda s: s.enter_initialization_mode())
        both(lambda s: s.set_reals(s.real_refs(ins), np.array([5.0, 120.0])))
        both(lambda s: s.exit_initialization_mode())

    def step(t, x, F):
        both(lambda s: s.set_reals(s.real_refs(ins), np.array([x, F])))
        both(lambda s: s.do_step(t, DT))

    init()
    start = [read(g) for g in groups]                 # first reads: the plain path learns
    assert all(np.array_equal(r, read(g)) for r, g in zip(start, groups))
    both(lambda s: s.set_reals(s.real_refs(ins), np.array([5.07, 131.0])))
    after = read(outs + ins)                          # a set without a step: outputs as before
    assert np.array_equal(after[:len(outs)], start[0]) and list(after[-2:]) == [5.07, 131.0]
    t = 0.0
    for k in range(40):
        step(t, 5.0 + 70.0 * (k + 1) * DT, 120.0 + 60.0 * np.sin(0.3 * k))
        t += DT
        for g in groups[k % 3:]:
            read(g)
    state = a._fmu.getFMUstate(), b._fmu.getFMUstate()
    saved = read(outs)
    first = []
    for k in range(10):
        step(t + k * DT, 8.0 + 0.07 * k, 150.0 - k)
        first.append(read(outs))
    a._fmu.setFMUstate(state[0])
    b._fmu.setFMUstate(state[1])
    a._t = b._t = t
    assert np.array_equal(read(outs), saved)          # the restored outputs, not the cached
    for k in range(10):
        step(t + k * DT, 8.0 + 0.07 * k, 150.0 - k)
        assert np.array_equal(read(outs), first[k])
    assert fa._fast_get and fa._fast_set and not fb._fast_get and not fb._fast_set
    for s in (a, b):
        s._fmu.reset()
        s._t = 0.0
    fa, fb = python_instance(a), python_instance(b)  # reset: new Python instances
    for s in (a, b):
        s.set("catenary_file", str(cat_file))
        s.set("f_cutoff_hz", 20.0)
    init()
    assert all(np.array_equal(read(g), r) for g, r in zip(groups, start))
    step(0.0, 5.07, 131.0)
    read(outs)
    assert fa._fast_get and fa._fast_set and not fb._fast_get and not fb._fast_set
    for s in (a, b):
        s.close()


def test_cosimulated_series_are_the_same_on_the_fast_and_the_plain_paths(tmp_path, monkeypatch):
    """A one-pantograph co-simulation (Gauss-Seidel and Jacobi) through the FMUs on the plain
    paths (every slave through its getters and setters and its checked do_step, the master
    through set_reals, do_step and get_reals) gives the same time series as on the fast paths
    (the slaves' fast Real access and their _step_fast; in Gauss-Seidel the master's
    FmuSlave.stepper), bit for bit; each run took the paths it was given."""
    from cosim.engine.master import Master
    from cosim.inputs.scenario import load_scenario
    from cosim.run.cosimulation import run_scenario_cosim

    write_toml(tmp_path / "cat.toml", short_catenary_dict())
    fmus = cached_fmus()
    learned, steppers = [], []   # per _learn call: a fast entry kept?; steppers made
    plain_learn, plain_stepper = SlaveSupport._learn, FmuSlave.stepper
    fast_steps = collections.Counter()     # steps taken by each slave class's _step_fast
    for cls in (ModalCatenary, LumpedPantograph):
        def counted(self, t, dt, __step=cls._step_fast, __name=cls.__name__):
            taken = __step(self, t, dt)
            fast_steps[__name] += taken
            return taken
        monkeypatch.setattr(cls, "_step_fast", counted)

    def learn(self, is_get, vrs):
        plain_learn(self, is_get, vrs)
        learned.append(bool(self._fast_get or self._fast_set))

    def stepper(self, in_refs, out_refs):
        steppers.append(self.name)
        return plain_stepper(self, in_refs, out_refs)
    monkeypatch.setattr(SlaveSupport, "_learn", learn)
    monkeypatch.setattr(FmuSlave, "stepper", stepper)
    for master in ("gauss-seidel", "jacobi"):
        (tmp_path / "s.toml").write_text(scenario_toml(duration_s="0.6", end_m="40.0",
                                                       master=master))
        runs = {}
        for fast in (True, False):
            monkeypatch.setattr(SlaveSupport, "FAST_PATHS", fast)
            monkeypatch.setattr(Master, "STEPPERS", fast)
            learned.clear()
            steppers.clear()
            fast_steps.clear()
            runs[fast] = run_scenario_cosim(load_scenario(tmp_path / "s.toml"), fmus)
            assert any(learned) is fast
            assert dict(+fast_steps) == ({"ModalCatenary": 600, "LumpedPantograph": 600} if fast else {})
            assert len(steppers) == (2 if fast and master == "gauss-seidel" else 0)
        a, b = runs[True], runs[False]
        assert len(a.t) == 601
        for name in ("t", "x", "F", "w", "y_head", "uplift", "n_slack"):
            assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name


def test_a_failing_step_is_reported_alike_by_the_stepper_and_the_plain_calls(tmp_path,
                                                                          monkeypatch):
    """A catenary given a contact force beyond its input limit from the 8th step on refuses
    that step (fmi2Discard): the master's FmuError names the slave, the communication point
    and the slave's own message, the same on both paths, and the master stops there."""
    from cosim.engine.computed import Function, Position
    from cosim.engine.fmu_slave import FmuError
    from cosim.engine.master import Master

    cat_file = write_toml(tmp_path / "short.toml", short_catenary_dict())
    messages = {}
    for fast in (True, False):
        monkeypatch.setattr(Master, "STEPPERS", fast)
        s = FmuSlave(cached_fmus()["ModalCatenary"], "cat")
        s.set("catenary_file", str(cat_file))
        s.set("f_cutoff_hz", 20.0)
        m = Master([s], DT, ordering="gauss-seidel", reads=[("cat", "w_1")], computed=[
            (Position(5.0, 70.0, lead=DT), [("cat", "x_1")]),
            (Function(lambda t: 120.0 if t < 6.5 * DT else 2e4, name="F"), [("cat", "F_1")])])
        m.initialize(planned_steps=20)
        with pytest.raises(FmuError) as info:
            m.run(20)
        messages[fast] = str(info.value)
        assert m.n == 7
        s.close()
    assert messages[True] == messages[False]
    assert messages[True].startswith("cat at t=0.007000 s: ") and "F_1 = 20000.0" in messages[True]
