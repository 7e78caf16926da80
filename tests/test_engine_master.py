"""The co-simulation master against mock slaves (no FMUs), and FmuSlave on a third-party FMU.

The mocks implement the small slave interface the master uses (name, check, real_refs,
set_reals, get_reals, setup_experiment, enter/exit_initialization_mode, do_step, terminate, set)
and log every call, so orderings and the values each slave sees can be asserted exactly.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.engine.fmu_slave import FmuError
from cosim.engine.computed import ContactLaw, Function, Position, contact_force
from cosim.engine.master import Master
from cosim.engine.observers import Recorder

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


# --------------------------------------------------------------------------- mock slaves

class _Var:
    """What check() returns: the variable's name and type."""

    def __init__(self, name, type):
        self.name, self.type = name, type


class MockSlave:
    """A slave with named Real inputs/outputs held in a dict; ``step_fn(self, t, h)`` updates the
    outputs from the inputs.  Every call is appended to ``log`` (shared between slaves)."""

    def __init__(self, name, inputs=(), outputs=(), step_fn=None, log=None, start=None):
        self.name = name
        self.causality = {v: "input" for v in inputs}
        self.causality.update({v: "output" for v in outputs})
        self.v = {var: 0.0 for var in self.causality}
        self.v.update(start or {})
        self.step_fn = step_fn
        self.log = log if log is not None else []
        self.steps = []          # communication points received

    refs_share_buffers = False

    def check(self, variable, causality=None, type=None):
        if variable not in self.causality:
            raise FmuError(f"{self.name}: variable {variable!r} not found", slave=self.name,
                           variable=variable)
        allowed = (causality,) if isinstance(causality, str) else causality
        if allowed is not None and self.causality[variable] not in allowed:
            raise FmuError(f"{self.name}: variable {variable!r} has causality "
                           f"{self.causality[variable]!r}, expected {causality!r}",
                           slave=self.name, variable=variable)
        return _Var(variable, "Real")

    def real_refs(self, names, buffer=None):
        return tuple(names)

    def int_refs(self, names):
        return tuple(names)

    def get_integers(self, refs):
        return np.array([self.v[name] for name in refs], dtype=float)

    def set_reals(self, refs, values):
        for name, value in zip(refs, values):
            self.v[name] = float(value)
            self.log.append(("set", self.name, name, float(value)))

    def get_reals(self, refs):
        return np.array([self.v[name] for name in refs])

    def set(self, name, value):
        self.v[name] = value

    def setup_experiment(self, start_time=0.0, stop_time=None):
        self.log.append(("setup", self.name, start_time, stop_time))

    def enter_initialization_mode(self):
        self.log.append(("enter", self.name))

    def exit_initialization_mode(self):
        self.log.append(("exit", self.name))

    def do_step(self, t, h):
        self.log.append(("step", self.name, t))
        self.steps.append(t)
        if self.step_fn is not None:
            self.step_fn(self, t, h)

    def terminate(self):
        self.log.append(("terminate", self.name))


def _pair(log):
    """Slaves A and B: y_A <- 10 u_A + 1, y_B <- 10 u_B + 2 at every step."""
    def fa(s, t, h):
        s.v["y"] = 10 * s.v["u"] + 1

    def fb(s, t, h):
        s.v["y"] = 10 * s.v["u"] + 2
    a = MockSlave("A", ["u"], ["y"], fa, log)
    b = MockSlave("B", ["u"], ["y"], fb, log)
    return a, b


CROSS = [("A", "y", "B", "u"), ("B", "y", "A", "u")]


# --------------------------------------------------------------------------- orderings

def test_jacobi_order_and_values():
    log = []
    a, b = _pair(log)
    m = Master([a, b], 0.5, connections=CROSS, ordering="jacobi")
    m.initialize(planned_steps=2)
    assert log == [("setup", "A", 0.0, 1.0), ("setup", "B", 0.0, 1.0),
                   ("enter", "A"), ("enter", "B"),
                   ("set", "A", "u", 0.0), ("exit", "A"),
                   ("set", "B", "u", 0.0), ("exit", "B")]
    log.clear()
    m.step(2)
    assert log == [
        # step 0: everyone reads the outputs at t=0, then everyone steps
        ("set", "A", "u", 0.0), ("set", "B", "u", 0.0),
        ("step", "A", 0.0), ("step", "B", 0.0),          # -> y_A = 1, y_B = 2
        ("set", "A", "u", 2.0), ("set", "B", "u", 1.0),
        ("step", "A", 0.5), ("step", "B", 0.5),          # -> y_A = 21, y_B = 12
    ]
    assert (a.v["y"], b.v["y"]) == (21.0, 12.0)
    assert m.value("A", "y") == 21.0 and m.value("B", "y") == 12.0
    assert m.n == 2 and m.time == 1.0


def _stepped_log(ordering, steps):
    """The calls of ``steps`` macro steps of the cross-coupled pair (after initialisation)."""
    log = []
    a, b = _pair(log)
    m = Master([a, b], 0.5, connections=CROSS, ordering=ordering)
    m.initialize()
    log.clear()
    m.step(steps)
    return log, a, b


def test_gauss_seidel_order_and_values():
    log, a, b = _stepped_log("gauss-seidel", 2)
    assert log == [
        ("set", "A", "u", 0.0), ("step", "A", 0.0),      # y_A = 1
        ("set", "B", "u", 1.0), ("step", "B", 0.0),      # B sees the fresh y_A: y_B = 12
        ("set", "A", "u", 12.0), ("step", "A", 0.5),     # y_A = 121
        ("set", "B", "u", 121.0), ("step", "B", 0.5),    # y_B = 1212
    ]
    assert (a.v["y"], b.v["y"]) == (121.0, 1212.0)


def test_coupling_algorithms_come_from_a_registry():
    """The orderings are classes in a registry: the scenario's and CLI's names, an unknown name
    refused naming the known ones, and a registered algorithm (here: Gauss-Seidel in reverse
    stepping order) used by the master under its name."""
    from cosim.engine.algorithms import ALGORITHMS, ORDERINGS, GaussSeidel, algorithm, register
    from cosim.inputs.scenario import MASTERS
    assert ORDERINGS == MASTERS == ("jacobi", "gauss-seidel")
    with pytest.raises(ValueError, match="jacobi, gauss-seidel"):
        Master(list(_pair([])), 0.5, connections=CROSS, ordering="newton")

    @register
    class Reversed(GaussSeidel):
        name = "reversed-gauss-seidel"

        def macro_step(self, calls, t, h, take, values):
            super().macro_step(calls[::-1], t, h, take, values)
    try:
        assert isinstance(algorithm("reversed-gauss-seidel"), Reversed)
        log, _, _ = _stepped_log("reversed-gauss-seidel", 1)
        assert log == [("set", "B", "u", 0.0), ("step", "B", 0.0),      # y_B = 2
                       ("set", "A", "u", 2.0), ("step", "A", 0.0)]      # y_A = 21
    finally:
        del ALGORITHMS["reversed-gauss-seidel"]


def test_gauss_seidel_given_order():
    log = []
    a, b = _pair(log)
    m = Master([a, b], 0.5, connections=CROSS, ordering="gauss-seidel", order=["B", "A"])
    m.initialize()
    log.clear()
    m.step(1)
    assert log == [("set", "B", "u", 0.0), ("step", "B", 0.0),
                   ("set", "A", "u", 2.0), ("step", "A", 0.0)]
    assert (a.v["y"], b.v["y"]) == (21.0, 2.0)


def test_initialization_order_and_init_values():
    """Slaves leave initialisation one by one; a later one sees the earlier one's outputs, and
    init_values (constants or callables of the master) override linked inputs."""
    log = []

    def cat_exit(s):
        s.v["w"] = 0.01 + 1e-4 * s.v["F"]      # static sag under the contact force

    cat = MockSlave("cat", ["x", "F"], ["w"], log=log)
    pant = MockSlave("pant", ["w_wire"], ["x", "F_c"], log=log)
    cat.exit_initialization_mode = lambda: (log.append(("exit", "cat")), cat_exit(cat))
    m = Master([cat, pant], 1e-3,
               connections=[("pant", "x", "cat", "x"), ("pant", "F_c", "cat", "F"),
                            ("cat", "w", "pant", "w_wire")])
    m.initialize(init_values={("cat", "x"): 12.5, ("cat", "F"): lambda master: 120.0},
                 init_order=["cat", "pant"])
    assert log[4:] == [("set", "cat", "x", 12.5), ("set", "cat", "F", 120.0), ("exit", "cat"),
                       ("set", "pant", "w_wire", 0.01 + 1e-4 * 120.0), ("exit", "pant")]


# --------------------------------------------------------------------------- time grid

def test_time_grid_exact_over_1e5_steps():
    h, n_steps = 1e-4, 100_000

    def f(s, t, hh):
        s.v["y"] = t + hh
    s = MockSlave("S", [], ["y"], f)
    rec = Recorder([("S", "y")])
    m = Master([s], h, observers=[rec])
    m.initialize(planned_steps=n_steps)
    m.run(n_steps)
    n = np.arange(n_steps)
    # communication points handed to do_step are exactly n*h (no accumulation)
    assert s.steps == [k * h for k in range(n_steps)]
    assert np.array_equal(np.array(s.steps), n * h)
    assert np.array_equal(rec.t, np.arange(n_steps + 1) * h)
    assert m.time == n_steps * h
    assert abs(m.time - 10.0) <= math.ulp(10.0)
    # an accumulating master would be visibly off after 1e5 steps
    acc = 0.0
    for _ in range(n_steps):
        acc += h
    assert abs(acc - 10.0) > 1e3 * math.ulp(10.0)
    assert rec.data.shape == (n_steps + 1, 1)


def test_progress_called_about_every_percent():
    calls = []
    s = MockSlave("S", [], ["y"])
    m = Master([s], 1e-3, progress=calls.append)
    m.initialize(planned_steps=1000)
    m.run(1000)
    assert 100 <= len(calls) <= 102
    assert calls[0] == 0.01 and calls[-1] == 1.0
    assert all(b >= a for a, b in zip(calls, calls[1:]))


# --------------------------------------------------------------------------- errors

@pytest.mark.parametrize("ordering", ["jacobi", "gauss-seidel"])
def test_error_in_do_step_carries_name_and_time(ordering):
    h = 2.5e-4

    def boom(s, t, hh):
        if t >= 7 * h:
            raise RuntimeError("negative mass in stage 2")
    good = MockSlave("cat", ["F"], ["w"])
    bad = MockSlave("panto_3", ["w_wire"], ["F_c"], boom)
    m = Master([good, bad], h, connections=[("cat", "w", "panto_3", "w_wire"),
                                            ("panto_3", "F_c", "cat", "F")], ordering=ordering)
    m.initialize()
    with pytest.raises(FmuError) as info:
        m.run(100)
    err = info.value
    assert err.slave == "panto_3"
    assert err.time == 7 * h
    assert str(err) == f"panto_3 at t={7 * h:.6f} s: negative mass in stage 2"
    assert m.n == 7
    with pytest.raises(FmuError, match="failed before"):
        m.step()


def test_fmu_error_from_slave_passes_unchanged():
    def boom(s, t, h):
        raise FmuError("cat at t=0.000000 s: dropper 12 diverged", slave="cat", time=0.0)
    m = Master([MockSlave("cat", [], ["w"], boom)], 1e-3)
    m.initialize()
    with pytest.raises(FmuError) as info:
        m.step()
    assert str(info.value) == "cat at t=0.000000 s: dropper 12 diverged"


def test_error_in_initialization_names_slave():
    s = MockSlave("cat", [], ["w"])

    def bad_exit():
        raise ValueError("f_cutoff_hz = -1: must be > 0")
    s.exit_initialization_mode = bad_exit
    m = Master([s], 1e-3)
    with pytest.raises(FmuError, match=r"^cat at t=0\.000000 s: f_cutoff_hz = -1: must be > 0$"):
        m.initialize()


def test_bad_links_rejected_at_construction():
    a, b = _pair([])
    with pytest.raises(FmuError, match="'nope' not found"):
        Master([a, b], 1e-3, connections=[("A", "nope", "B", "u")])
    with pytest.raises(FmuError, match="'y' has causality 'output', expected 'input'"):
        Master([a, b], 1e-3, connections=[("A", "y", "B", "y")])
    with pytest.raises(ValueError, match="no slave named 'C'"):
        Master([a, b], 1e-3, connections=[("A", "y", "C", "u")])
    with pytest.raises(ValueError, match="target of two links"):
        Master([a, b], 1e-3, connections=[("A", "y", "B", "u"), ("B", "y", "B", "u")])
    with pytest.raises(ValueError, match="step_size"):
        Master([a, b], 0.0)
    with pytest.raises(ValueError, match="ordering"):
        Master([a, b], 1e-3, ordering="newton")


# --------------------------------------------------------------------------- contact law

def test_contact_force_function():
    assert contact_force(0.012, 0.010, 50e3) == pytest.approx(100.0)
    assert contact_force(0.009, 0.010, 50e3) == 0.0
    assert contact_force(0.010, 0.010, 50e3) == 0.0


@pytest.mark.parametrize("ordering", ["jacobi", "gauss-seidel"])
def test_master_contact_law_for_force_input_pantograph(ordering):
    """Force-input pantograph P (input F_in, output y) on a catenary C (input F, output w): the
    master sets k_c·max(0, y − w) on both, and 0 when the head is below the wire."""
    k_c = 50e3
    ys = [0.0120, 0.0050, 0.0101, -0.004]
    ws = [0.0100, 0.0080, 0.0100, -0.003]

    def fp(s, t, h):   # output after the k-th step (k = 1, 2, ...): ys[k-1], then 0
        k = len(s.steps)
        s.v["y"] = ys[k - 1] if k <= len(ys) else 0.0

    def fc(s, t, h):
        k = len(s.steps)
        s.v["w"] = ws[k - 1] if k <= len(ws) else 0.0
    log = []
    p = MockSlave("P", ["F_in"], ["y"], fp, log)
    c = MockSlave("C", ["F"], ["w"], fc, log)
    law = ContactLaw(("P", "y"), ("C", "w"), k_c=k_c)
    rec = Recorder([law, ("P", "y"), ("C", "w")])
    # the catenary steps first in Gauss-Seidel, so both ends see the same (y, w) in both orders
    m = Master([c, p], 1e-3, computed=[(law, [("P", "F_in"), ("C", "F")])],
               ordering=ordering, observers=[rec])
    m.initialize()
    log.clear()
    m.step(len(ys) + 1)
    sets = [e for e in log if e[0] == "set"]
    expected = [0.0] + [k_c * max(0.0, y - w) for y, w in zip(ys, ws)]
    got_c = [e[3] for e in sets if e[1] == "C"]
    got_p = [e[3] for e in sets if e[1] == "P"]
    if ordering == "jacobi":
        assert got_c == pytest.approx(expected, abs=1e-12)
        assert got_p == pytest.approx(expected, abs=1e-12)
    else:   # C steps first, P then sees the fresh w: F = k_c max(0, y_n - w_n+1)
        assert got_c == pytest.approx(expected, abs=1e-12)
        fresh = [k_c * max(0.0, y - w) for y, w in zip([0.0] + ys, ws + [0.0])]
        assert got_p == pytest.approx(fresh, abs=1e-12)
    assert expected[1] == pytest.approx(100.0) and expected[2] == 0.0
    assert expected[3] == pytest.approx(5.0) and expected[4] == 0.0
    # the recorded contact force is the law at the recorded (y, w)
    assert rec["contact_force"] == pytest.approx(
        k_c * np.maximum(0.0, rec["P.y"] - rec["C.w"]), abs=1e-12)


def test_position_expr_and_function():
    s = MockSlave("cat", ["x"], ["w"])
    m = Master([s], 0.25, computed=[(Position(10.0, 4.0), [("cat", "x")])])
    m.initialize()
    log = s.log
    log.clear()
    m.step(3)
    assert [e[3] for e in log if e[0] == "set"] == [10.0, 11.0, 12.0]
    f = Function(lambda t, w: 2 * w + t, [("cat", "w")], name="g")
    assert f(1.0, 3.0) == 7.0 and f.sources == (("cat", "w"),)


# --------------------------------------------------------------------------- convergence

class SpringMass(MockSlave):
    """m x'' = -k x + F, stepped exactly for a force held constant over the step."""

    def __init__(self, name, m, k, x0):
        super().__init__(name, ["F"], ["x"], start={"x": x0})
        self.m, self.k, self.xd = m, k, 0.0
        self.omega = math.sqrt(k / m)

    def do_step(self, t, h):
        F, w = self.v["F"], self.omega
        xs = F / self.k
        x, v = self.v["x"] - xs, self.xd
        c, s = math.cos(w * h), math.sin(w * h)
        self.v["x"] = xs + x * c + v / w * s
        self.xd = -x * w * s + v * c


def _coupled_run(h, ordering, T=1.0):
    m1, k1, m2, k2, kc = 1.0, 40.0, 2.0, 30.0, 25.0
    a, b = SpringMass("a", m1, k1, 0.1), SpringMass("b", m2, k2, 0.0)
    spring = Function(lambda t, xa, xb: kc * (xb - xa), [("a", "x"), ("b", "x")], "F_ab")
    back = Function(lambda t, xa, xb: kc * (xa - xb), [("a", "x"), ("b", "x")], "F_ba")
    rec = Recorder([("a", "x"), ("b", "x")])
    m = Master([a, b], h, computed=[(spring, [("a", "F")]), (back, [("b", "F")])],
               ordering=ordering, observers=[rec])
    n = round(T / h)
    m.initialize(planned_steps=n)
    m.run(n)
    # analytic solution of the coupled 2-dof system
    M = np.diag([m1, m2])
    K = np.array([[k1 + kc, -kc], [-kc, k2 + kc]])
    lam, phi = np.linalg.eigh(np.linalg.inv(np.sqrt(M)) @ K @ np.linalg.inv(np.sqrt(M)))
    modes = np.linalg.inv(np.sqrt(M)) @ phi
    q0 = np.linalg.solve(modes, np.array([0.1, 0.0]))
    om = np.sqrt(lam)
    exact = (modes @ (q0[:, None] * np.cos(np.outer(om, rec.t)))).T
    return np.max(np.abs(rec.data - exact))


@pytest.mark.parametrize("ordering", ["jacobi", "gauss-seidel"])
def test_coupled_linear_mock_converges_first_order(ordering):
    errors = [_coupled_run(h, ordering) for h in (1e-3, 5e-4, 2.5e-4)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert errors[-1] < 2e-3 * 0.1     # 0.2 % of the 0.1 m amplitude at h = 0.25 ms
    for r in ratios:
        assert 1.6 <= r <= 2.4, (errors, ratios)


# --------------------------------------------------------------------------- recorder

def test_recorder_grows_and_names():
    s = MockSlave("S", [], ["y"], lambda sl, t, h: sl.v.__setitem__("y", t))
    rec = Recorder([("S", "y")], capacity=3)
    m = Master([s], 0.1, observers=[rec])
    m.initialize()
    m.step(10)
    assert rec.names == ["S.y"]
    assert rec.t.shape == (11,)
    assert np.allclose(rec["S.y"][1:], np.arange(10) * 0.1)


# --------------------------------------------------------------------------- FmuSlave on a real FMU

@pytest.fixture(scope="module")
def third_party_fmu(tmp_path_factory):
    out = tmp_path_factory.mktemp("tp_fmu")
    proc = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f",
                           str(ROOT / "examples" / "third_party_pantograph" / "three_stage_panto.py"), "-d", str(out)],
                          cwd=out, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    path = out / "ThreeStagePanto.fmu"
    assert path.is_file()
    return path


def test_fmu_slave_reads_third_party_names(third_party_fmu):
    from cosim.engine.fmu_slave import FmuSlave
    with FmuSlave(third_party_fmu, "vendor_panto") as s:
        assert s.name == "vendor_panto" and s.model_identifier == "ThreeStagePanto"
        var = s.variables
        assert var["contact_force_N"].causality == "input"
        assert var["wire_height_m"].causality == "input"
        assert var["head_height_m"].causality == "output"
        assert var["force_on_wire_N"].causality == "output"
        assert var["mass_head"].causality == "parameter" and var["mass_head"].type == "Real"
        assert var["contact_mode"].type == "Integer"
        assert len({v.vr for v in var.values()}) == len(var)
        assert s.check("contact_force_N", "input").vr == var["contact_force_N"].vr
        with pytest.raises(FmuError) as info:
            s.check("contact_force", "input")
        msg = str(info.value)
        assert "vendor_panto" in msg and "'contact_force'" in msg and "not found" in msg
        assert "contact_force_N" in msg   # the close match is suggested
        with pytest.raises(FmuError) as info:
            s.check("head_height_m", "input")
        msg = str(info.value)
        assert "'head_height_m'" in msg and "'output'" in msg and "expected 'input'" in msg
        with pytest.raises(FmuError, match="cannot be set"):
            s.set("head_height_m", 1.0)


def test_fmu_slave_runs_and_maps_step_error(third_party_fmu):
    from cosim.engine.fmu_slave import FmuSlave
    h = 5e-4
    s = FmuSlave(third_party_fmu, "vendor_panto")
    try:
        s.set("mass_base", 10.0)
        s.set("stiff_base", 1e4)
        s.set("damp_base", 50.0)
        s.setup_experiment(0.0, 1.0)
        s.enter_initialization_mode()
        s.set("contact_force_N", 100.0)
        s.exit_initialization_mode()
        out = s.real_refs(["head_height_m", "head_velocity_mps"])
        inp = s.real_refs(["contact_force_N"])
        y0 = s.get_reals(out).copy()
        # static equilibrium: uplift 120 N on the base, 100 N on the head
        assert y0[0] == pytest.approx(20 / 1e4 - 100 / 50 - 100 / 4200)
        for n in range(10):
            s.set_reals(inp, [100.0])
            s.do_step(n * h, h)
        assert np.allclose(s.get_reals(out), y0, atol=1e-12)   # stays in equilibrium
        s.set("max_substep_s", 0.0)        # makes the slave's do_step divide by zero
        with pytest.raises(FmuError) as info:
            s.do_step(10 * h, h)
        err = info.value
        assert err.slave == "vendor_panto" and err.time == 10 * h
        assert str(err).startswith(f"vendor_panto at t={10 * h:.6f} s: ")
        assert "division by zero" in str(err)      # the slave's own message, not just status 4
    finally:
        s.close()
    # the hot-path calls are cut off from the freed instance: an error, not a crash
    for call in (lambda: s.do_step(11 * h, h), lambda: s.get_reals(out),
                 lambda: s.set_reals(inp, [1.0])):
        with pytest.raises(FmuError, match="vendor_panto.*closed"):
            call()


def test_fmu_slave_messages_go_to_their_own_instance(third_party_fmu):
    """fmpy's logger proxy has one target per process: the slave's own message must still reach
    the instance that failed, not the one instantiated last."""
    from cosim.engine.fmu_slave import FmuSlave
    first = FmuSlave(third_party_fmu, "first")
    second = FmuSlave(third_party_fmu, "second")
    try:
        for s in (first, second):
            s.setup_experiment(0.0, None)
            s.enter_initialization_mode()
            s.exit_initialization_mode()
        first.set("max_substep_s", 0.0)
        with pytest.raises(FmuError, match=r"^first at t=0\.000000 s: .*division by zero"):
            first.do_step(0.0, 1e-3)
        assert second.log_messages == []
        second.do_step(0.0, 1e-3)
    finally:
        first.close()
        second.close()


def test_fmu_slave_bad_files(tmp_path):
    from cosim.engine.fmu_slave import FmuSlave
    with pytest.raises(FmuError, match="FMU file not found"):
        FmuSlave(tmp_path / "missing.fmu")
    bad = tmp_path / "bad.fmu"
    bad.write_text("not a zip")
    with pytest.raises(FmuError, match="not a valid FMU"):
        FmuSlave(bad)


# --------------------------------------------------------------------------- static start

class _StaticCatenary:
    """Initialization-mode stand-in of a catenary: static heights linear in the forces."""

    def __init__(self, w0, C):
        self.w0, self.C, self.v = np.asarray(w0, float), np.asarray(C, float), {}

    def set(self, name, value):
        self.v[name] = float(value)

    def get(self, name):
        n = len(self.w0)
        F = np.array([self.v.get(f"F_{k}", 0.0) for k in range(1, n + 1)])
        return float((self.w0 + self.C @ F)[int(name.split("_")[1]) - 1])


@pytest.mark.parametrize("slope", [-50.0, -2000.0])   # the second: plain iteration diverges
def test_static_start_solves_the_joint_equilibrium(slope):
    from cosim.system.static import equilibrium as _equilibrium
    from cosim.system.wiring import PantographLink as _Pant
    cat = _StaticCatenary([0.01, -0.02], [[2e-3, 1e-4], [1e-4, 1e-3]])   # soft: 2 and 1 mm/N
    pants = [_Pant(name=f"P{k}", k=k, key="", slave=None, kind="internal", parameters={},
                   x0=10.0 * k, F_static=120.0, slope=slope, static_init="probe")
             for k in (1, 2)]
    F = np.array(_equilibrium(cat, pants))
    w = cat.w0 + cat.C @ F
    assert np.all(F > 0)                                    # both in contact: linear laws
    np.testing.assert_allclose(F, 120.0 + slope * w, rtol=1e-12)    # each law holds at its w
    assert cat.v["x_1"] == 10.0 and cat.v["x_2"] == 20.0
