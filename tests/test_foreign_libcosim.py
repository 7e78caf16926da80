"""The FMUs in a foreign master: libcosim (libcosimpy 0.0.6) runs the EN 50318 250 km/h case.

examples/libcosim_en50318.py loads ModalCatenary.fmu and LumpedPantograph.fmu
(internal_contact = true) into libcosim, connects pant.x -> cat.x_1, pant.F_contact_next -> cat.F_1,
cat.w_1 -> pant.w_wire, steps 17280 x 0.5 ms and observes the series with a time-series
observer; the figures come from cosim.assess.figures.  Facts checked here:

* the process exits with status 0 and no glibc heap abort (docs/fmu_host.md), also over repeated runs;
* mean and σ agree with `modalcat run scenarios/en50318_2002_250.toml` within 2 % (measured,
  both Jacobi 0.5 ms: 0.00 % and 0.02 %; every figure within 0.31 %, the actual minimum being
  the one that feels libcosim's less exact start);
* the start is static in libcosim too: the FMUs report the static start as their outputs during
  initialisation mode, which libcosim exchanges, so there is no start-up spike; from the start on
  libcosim and our Jacobi master agree to a few newtons and converge.

Every libcosim run is a subprocess: pythonfmu FMUs share one interpreter per process, and
loading them into the pytest process next to other tests' FMU builds would mix their modules.
"""
from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.skipif(importlib.util.find_spec("libcosimpy") is None,
                                reason="libcosimpy is not installed (pip install libcosimpy)")

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "libcosim_en50318.py"
SCENARIO = ROOT / "scenarios" / "en50318_2002_250.toml"
N_STEPS = 17280          # 8.64 s at 0.5 ms: x = 0..600 m at 250 km/h
N_EMULATED = 1000        # steps of the sample-by-sample comparison


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in
                                        env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return env


def _popen(args, cwd):
    return subprocess.Popen([sys.executable, *map(str, args)], cwd=cwd, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc, timeout=600):
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


_EMULATE = textwrap.dedent("""
    # our Master (fmpy) with the same plain connections: its initialisation, then Jacobi steps.
    import sys
    import numpy as np
    from cosim.engine.fmu_slave import FmuSlave
    from cosim.engine.master import Master
    from cosim.engine.observers import Recorder
    n, fmu_dir = int(sys.argv[1]), sys.argv[3]
    fm = {name: f"{fmu_dir}/{name}.fmu" for name in ("ModalCatenary", "LumpedPantograph")}
    cat = FmuSlave(fm["ModalCatenary"], "catenary")
    pan = FmuSlave(fm["LumpedPantograph"], "P1")
    for k, v in dict(speed_kmh=250.0, F_static=120.0, x0=0.0, internal_contact=True).items():
        pan.set(k, v)
    cat.set("f_cutoff_hz", 60.0)
    cat.set("n_pantographs", 1)
    for k, v in (("uplift_start_m", 240.0), ("uplift_end_m", 360.0)):
        if cat.has(k, "parameter"):
            cat.set(k, v)
    rec = Recorder([("P1", "F_contact"), ("catenary", "w_1")], ["F", "w"])
    m = Master([cat, pan], 0.5e-3, observers=[rec],
               connections=[("P1", "x", "catenary", "x_1"), ("P1", "F_contact_next", "catenary", "F_1"),
                            ("catenary", "w_1", "P1", "w_wire")])
    m.initialize(planned_steps=n)
    m.run(n)
    np.savez(sys.argv[2], F=rec["F"], w=rec["w"], t=rec.t)
    cat.close(); pan.close()
""")


_MODALCAT_RUN = textwrap.dedent("""
    # what `modalcat run SCENARIO` computes (cosim.cli._run), with the given FMU files
    import json, sys
    from cosim.run.cosimulation import run_scenario_cosim
    from cosim.assess.evaluate import evaluate
    from cosim.inputs.scenario import load_scenario
    scenario = load_scenario(sys.argv[1])
    fmus = {name: f"{sys.argv[2]}/{name}.fmu" for name in ("ModalCatenary", "LumpedPantograph")}
    figures, _ = evaluate(run_scenario_cosim(scenario, fmus), scenario)
    json.dump(figures[0], open(sys.argv[3], "w"))
""")


@pytest.fixture(scope="module")
def fmu_dir():
    """One build of the FMUs for every process of this module (the cache key follows the
    sources, which may change while the tests run)."""
    from cosim.fmus.build import cached_fmus
    fmus = cached_fmus()
    return fmus["ModalCatenary"].parent


@pytest.fixture(scope="module")
def runs(tmp_path_factory, fmu_dir):
    """The three processes, run side by side: libcosim (the example), modalcat run, and our
    master with libcosim's start (N_EMULATED steps)."""
    d = tmp_path_factory.mktemp("libcosim")
    lib = _popen([EXAMPLE, "--json", d / "lib.json", "--npz", d / "lib.npz",
                  "--fmu-dir", fmu_dir], d)
    ours = _popen(["-c", _MODALCAT_RUN, SCENARIO, fmu_dir, d / "modalcat.json"], d)
    rc_o, out_o, err_o = _finish(ours)
    emu = _popen(["-c", _EMULATE, N_EMULATED, d / "emulated.npz", fmu_dir], d)
    rc_l, out_l, err_l = _finish(lib)
    rc_e, out_e, err_e = _finish(emu)
    return {"dir": d, "lib": (rc_l, out_l, err_l), "ours": (rc_o, out_o, err_o),
            "emu": (rc_e, out_e, err_e)}


def test_libcosim_process_exits_cleanly(runs):
    rc, out, err = runs["lib"]
    assert rc == 0, err[-3000:]
    assert "corrupted" not in err and "double free" not in err, err[-3000:]
    assert "acceptance:" in out        # it printed its EN 50318 table


def test_libcosim_series_is_the_full_run(runs):
    assert runs["lib"][0] == 0, runs["lib"][2][-3000:]
    s = np.load(runs["dir"] / "lib.npz")
    h = 0.5e-3
    assert s["t"].shape == (N_STEPS + 1,)
    np.testing.assert_allclose(s["t"], np.arange(N_STEPS + 1) * h, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s["x"], 250.0 / 3.6 * s["t"], rtol=1e-12, atol=1e-9)
    assert np.all(s["F"] >= 0.0) and np.all(np.isfinite(s["F"]))
    # no start-up spike: the first step stays near the static force (a plain master whose FMUs
    # report nothing during initialisation sees ~330 N here); then the wire dynamics take over
    assert 110.0 < s["F"][0] < 125.0
    assert abs(s["F"][1] - s["F"][0]) < 10.0


def test_figures_match_modalcat_run_within_2_percent(runs):
    rc, _out, err = runs["ours"]
    assert rc == 0, err[-3000:]
    assert runs["lib"][0] == 0, runs["lib"][2][-3000:]
    ours = json.loads((runs["dir"] / "modalcat.json").read_text())
    lib = json.loads((runs["dir"] / "lib.json").read_text())["libcosim"]
    for key in ("mean_N", "std_N"):
        rel = abs(lib[key] - ours[key]) / abs(ours[key])
        assert rel <= 0.02, f"{key}: libcosim {lib[key]:.4f}, modalcat run {ours[key]:.4f}"
    assert lib["loss_of_contact_pct"] == ours["loss_of_contact_pct"] == 0.0
    print(f"\nmean libcosim {lib['mean_N']:.3f} N / modalcat {ours['mean_N']:.3f} N; "
          f"sigma {lib['std_N']:.3f} / {ours['std_N']:.3f} N")


def test_libcosim_coupling_is_our_jacobi(runs):
    rc, _out, err = runs["emu"]
    assert rc == 0, err[-3000:]
    assert runs["lib"][0] == 0, runs["lib"][2][-3000:]
    lib = np.load(runs["dir"] / "lib.npz")
    emu = np.load(runs["dir"] / "emulated.npz")
    n = N_EMULATED + 1
    np.testing.assert_allclose(emu["t"], lib["t"][:n], rtol=0, atol=1e-12)
    # same start value; libcosim's initial exchange leaves the catenary a little off the
    # pantograph's final static force, a < 5 N transient that dies out
    assert emu["F"][0] == pytest.approx(lib["F"][0], rel=1e-9)
    dF = np.abs(emu["F"] - lib["F"][:n])
    assert dF.max() < 5.0 and dF[-100:].max() < 0.05 * dF.max()


def test_short_libcosim_runs_never_abort_at_exit(tmp_path, short_catenary_file, fmu_dir):
    """6 processes (2 at a time) that load both FMUs into libcosim and step them: all exit 0
    (the pythonfmu 0.7 exit defect aborted 2-3 of 25 such processes before the guard)."""
    args = [EXAMPLE, "--duration", "0.05", "--f-cutoff", "20", "--catenary-file",
            short_catenary_file, "--fmu-dir", fmu_dir]
    results = []
    for _ in range(3):
        procs = [_popen(args, tmp_path) for _ in range(2)]
        results += [_finish(p, timeout=120) for p in procs]
    for rc, out, err in results:
        assert rc == 0 and "corrupted" not in err, err[-2000:]
        assert "100 steps" in out


def test_catenary_side_contact_in_libcosim_gives_the_en50318_figures(tmp_path, fmu_dir, en_monolithic,
                                                                    en_cosim_250):
    """The pantograph in force-input mode, the contact law in the catenary FMU, three plain
    connections (examples/libcosim_en50318.py --catenary-contact, docs/lines.md): all 8 figures
    within 1 % of `modalcat run` (force input) and of the monolithic reference."""
    proc = _popen([EXAMPLE, "--catenary-contact", "--json", tmp_path / "cc.json",
                   "--fmu-dir", fmu_dir], tmp_path)
    rc, out, err = _finish(proc)
    assert rc == 0 and "corrupted" not in err, err[-3000:]
    lib = json.loads((tmp_path / "cc.json").read_text())["libcosim"]
    ref = en_monolithic[250][0][0]
    assert lib["loss_of_contact_pct"] == ref["loss_of_contact_pct"] == 0.0
    run = en_cosim_250[0][0]
    for key in ("mean_N", "std_N", "stat_max_N", "stat_min_N", "max_N", "min_N", "uplift_max_mm"):
        for name, want in (("monolithic", ref[key]), ("modalcat run", run[key])):
            rel = abs(lib[key] - want) / abs(want)
            assert rel <= 0.01, f"{key}: libcosim {lib[key]:.3f}, {name} {want:.3f}"
