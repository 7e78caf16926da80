"""The FMUs start themselves in the joint static equilibrium (issue 10, item 1).

A plain fmpy loop that sets only parameters, enters and leaves initialisation mode without
exchanging any value, then repeats get -> set -> doStep (Jacobi, 1 ms) with the three plain
connections (pant.x -> cat.x_1, pant.F_contact_next -> cat.F_1, cat.w_1 -> pant.w_wire) must give what
`modalcat run` gives for the same scenario switched to Jacobi. The mechanism: the catenary takes
the pantograph's static law (F_static_1, k_static_1: the pantograph FMU's calculated parameters
F_static_contact and k_static, set once before initialisation) and x0_1 and solves the joint
equilibrium itself; the pantograph, whose w_wire was not set before exitInitializationMode,
takes its static seat against the first w_wire it is given. The loop runs in a child process
(pythonfmu FMUs share one interpreter per process).
"""
from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import en_scenario, pantograph_static_law
from cosim.assess import figures as metrics
from cosim.fmus.build import cached_fmus
from cosim.run.cosimulation import run_scenario_cosim
from cosim.run.checks import check_scenario
from cosim.assess.evaluate import evaluate

ROOT = Path(__file__).resolve().parents[1]
H = 1e-3

_PLAIN_LOOP = r"""
import json, sys
import numpy as np
args = json.loads(sys.argv[1])
sys.path.insert(0, args["tests"])
from test_fmi_slave import Fmu, Slave
pan = Slave(Fmu(args["fmus"]["pan"]), "pan", args["pan"])
law = pan.get("F_static_contact", "k_static")                 # calculated parameters
cat = Slave(Fmu(args["fmus"]["cat"]), "cat", dict(args["cat"], F_static_1=law[0], k_static_1=law[1]))
cat.init(), pan.init()                      # nothing exchanged during initialisation mode
F_start = cat.get("F_1")[0]
n, h = args["n_steps"], args["h"]
out = np.empty((n + 1, 4))
for i in range(n + 1):
    x, F, F_next = pan.get("x", "F_contact", "F_contact_next")
    w, up = cat.get("w_1", "uplift_max")
    out[i] = (cat.t, x, F, up)
    if i < n:
        cat.step(h, x_1=x, F_1=F_next)
        pan.step(h, w_wire=w)
        cat.t = pan.t = (i + 1) * h
cat.free(), pan.free()
print(json.dumps({"law": law, "F_start": F_start, "rows": out.tolist()}))
"""


def _scenario(duration_s=None):
    """EN 50318:2002 at 250 km/h, Jacobi 1 ms; a short run analyses the first span only (the
    run must cover the analysis window)."""
    sc = en_scenario(250)
    sim = dataclasses.replace(sc.simulation, master="jacobi", macro_step_s=H,
                              duration_s=duration_s)
    sc = dataclasses.replace(sc, simulation=sim)
    if duration_s is not None:
        sc = dataclasses.replace(sc, analysis=dataclasses.replace(sc.analysis, start_m=0.0,
                                                                  end_m=60.0))
    return sc


def _plain_loop(sc, n_steps: int) -> dict:
    """The plain fmpy loop on scenario sc (one built-in pantograph), in a child process."""
    p = sc.pantographs[0]
    fmus = cached_fmus()
    args = {"fmus": {"cat": str(fmus["ModalCatenary"]), "pan": str(fmus["LumpedPantograph"])},
            "cat": {"f_cutoff_hz": float(sc.simulation.f_cutoff_hz), "n_pantographs": 1,
                    "x0_1": float(p.x0_m), "uplift_start_m": float(sc.analysis.start_m),
                    "uplift_end_m": float(sc.analysis.end_m)},
            "pan": {"speed_kmh": float(sc.simulation.speed_kmh), "x0": float(p.x0_m),
                    "internal_contact": True, **{k: float(v) for k, v in p.params.items()}},
            "n_steps": n_steps, "h": H, "tests": str(ROOT / "tests")}
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-c", _PLAIN_LOOP, json.dumps(args)],
                          capture_output=True, text=True, env=env, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["rows"] = np.array(out["rows"])
    return out


def test_plain_loop_starts_without_transient():
    """Over the first second (from step 1 on) the plain loop's contact force equals `modalcat
    run`'s (Jacobi 1 ms) within 0.3 N and over its last half within 0.05 N, and at step 1 it is
    the static force of the joint equilibrium within 0.05 N (before: the pantograph started against w_wire = 0 and the catenary unloaded, a
    spike of about 330 N). The calculated parameters carry the pantograph core's static law."""
    sc = _scenario(duration_s=1.0)
    cat = check_scenario(sc)
    ref = run_scenario_cosim(sc, support_x=cat.support_x, dropper_x=cat.dropper_x)
    out = _plain_loop(sc, n_steps=1000)
    f0, k = pantograph_static_law(dict(sc.pantographs[0].params))
    assert out["law"] == pytest.approx([f0, k], rel=1e-9)
    assert 100.0 < out["F_start"] < f0      # loaded by the law, lifted by the wire's height
    rows = out["rows"]
    F_ref = np.asarray(ref.F[:, 0])
    assert len(F_ref) == len(rows)
    # t = 0: the pantograph reports its force against w_wire's start value (0 m) until it takes
    # its seat at the first step, and the catenary takes that force (1.85 N above the
    # equilibrium) for its first step; from then on the two runs agree within 0.3 N, 0.2 %
    assert rows[0, 2] == pytest.approx(f0, rel=1e-12)
    assert abs(rows[1, 2] - out["F_start"]) < 0.05
    assert np.max(np.abs(rows[1:, 2] - F_ref[1:])) < 0.3
    assert np.max(np.abs(rows[-500:, 2] - F_ref[-500:])) < 0.05


def test_plain_loop_gives_the_modalcat_run_figures():
    """The whole EN 50318:2002 250 km/h run: the plain loop's 8 figures are within 1 % of
    `modalcat run`'s (same scenario, Jacobi 1 ms) and loss of contact is equal (before: up to
    17.3 % off). About 30 s."""
    sc = _scenario()
    cat = check_scenario(sc)
    result = run_scenario_cosim(sc, support_x=cat.support_x, dropper_x=cat.dropper_x)
    (ref,), _ = evaluate(result, sc)
    rows = _plain_loop(sc, n_steps=len(result.t) - 1)["rows"]
    assert rows[:, 0] == pytest.approx(np.asarray(result.t), abs=1e-9)
    a = sc.analysis
    fig = metrics.contact_figures(rows[:, 0], rows[:, 1], rows[:, 2], start_m=a.start_m,
                                  end_m=a.end_m, lowpass_hz=a.lowpass_hz)
    fig["uplift_max_mm"] = metrics.uplift_max_mm(rows[:, 3])
    for key in ("mean_N", "std_N", "stat_max_N", "stat_min_N", "max_N", "min_N",
                "uplift_max_mm"):
        assert fig[key] == pytest.approx(ref[key], rel=0.01), key
    assert fig["loss_of_contact_pct"] == ref["loss_of_contact_pct"]


_INIT_SET = r"""
import json, sys
args = json.loads(sys.argv[1])
sys.path.insert(0, args["tests"])
from test_fmi_slave import Fmu, Slave
fmu, out = Fmu(args["fmu"]), {}
for case, (law, inputs) in args["cases"].items():
    cat = Slave(fmu, case, dict(args["cat"], **law), inputs=inputs)
    w_init = cat.get("w_1")[0]                  # as a master reads it during initialisation
    cat.init()
    out[case] = [w_init, *cat.get("w_1", "F_1")]
    cat.free()
print(json.dumps(out))
"""


def test_catenary_prefers_its_static_law_to_inputs_set_during_initialisation(tmp_path):
    """With F_static_1 > 0 the catenary starts in the joint equilibrium of its law,
    F_1 = F_static_1 - k_static_1 w_1, whatever F_1 a master set during initialisation mode (a
    one-pass exchange, as libcosim and ecospy make, is not converged), and reports that start
    already during initialisation; with F_static_1 = 0 (the default) an F_1 set then is used
    as it is (modalcat run, SSP start values)."""
    from conftest import short_catenary_dict, write_toml
    write_toml(tmp_path / "cat3.toml", short_catenary_dict(3))
    law = {"F_static_1": 118.5, "k_static_1": 49.4}
    args = {"fmu": str(cached_fmus()["ModalCatenary"]), "tests": str(ROOT / "tests"),
            "cat": {"catenary_file": str(tmp_path / "cat3.toml"), "f_cutoff_hz": 20.0,
                    "n_pantographs": 1, "x0_1": 10.0},
            "cases": {"law": [law, {}], "law_and_F_set": [law, {"x_1": 10.0, "F_1": 0.0}],
                      "F_set": [{}, {"x_1": 10.0, "F_1": 100.0}]}}
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-c", _INIT_SET, json.dumps(args)],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    w, F = out["law"][1:]
    assert F == pytest.approx(law["F_static_1"] - law["k_static_1"] * w, abs=1e-9)
    assert w > 0.0                                          # lifted by the static force
    assert out["law_and_F_set"] == pytest.approx([w, w, F], abs=1e-12)
    assert out["F_set"][2] == 100.0
