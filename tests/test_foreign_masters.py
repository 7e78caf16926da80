"""The FMUs in foreign masters give what `modalcat run` gives, at the same algorithm and step.

Masters (tests/foreign_masters.py, each in its own process):

* given only the physical parameters and the three plain connections: libcosim, ecospy (Ecos),
  and the plainest fmpy loop, which exchanges nothing during initialization mode;
* a plain Jacobi master in C (tests/c_host.c) started with nothing but PATH, HOME and LANG: the
  FMUs' native loader finds their Python (docs/fmu_host.md);
* given the package of `modalcat export-ssp`: ecospy (parameter set ``initialValues``),
  libcosim and fmpy's simulate_ssp (cosim.ssp.runners.run_with_fmpy).

The reference is `modalcat run` of the same scenario switched to Jacobi at the same step.

* Short (CI): 3-span catenary, modes to 20 Hz, 0.5 s at 250 km/h: the contact-force series,
  the catenary given the pantograph's exact static law (F_static_1, k_static_1 copied from the
  pantograph's calculated parameters F_static_contact, k_static) besides x0_1.
* Slow: EN 50318:2002 at 250 km/h, Jacobi 1 ms, the catenary given only the physical x0_1 = 0
  and F_static_1 = 120 N (the pantograph's static force): all 8 figures within 1 % and equal
  loss of contact.

The FMUs start themselves in the joint static equilibrium (docs/use_in_your_tool.md "The
start"): the catenary solves it with the static law F_static_1 - k_static_1 w_1, also when the
master sets F_1 during initialization mode (libcosim, ecospy), and the pantograph seats against
the w_wire it is given last.
"""
from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.fmus.build import c_compiler

from conftest import pantograph_static_law, scenario_toml, short_catenary_dict, write_toml

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = Path(__file__).with_name("foreign_masters.py")
SCENARIO = ROOT / "scenarios" / "en50318_2002_250.toml"
HAS_LIBCOSIM = importlib.util.find_spec("libcosimpy") is not None


def _ecospy_loads() -> str | None:
    """None if ecospy can be loaded (in a subprocess), else the reason."""
    if importlib.util.find_spec("ecospy") is None:
        return "ecospy is not installed (pip install ecospy)"
    proc = subprocess.run([sys.executable, "-c", "import ecospy"], capture_output=True,
                          text=True)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["?"])[-1]
        return f"ecospy cannot load its library ({last}); Debian: apt-get install libtbb12"
    return None


ECOSPY_PROBLEM = _ecospy_loads()


def _needs(master: str):
    """Skip marks of *master*'s test."""
    marks = []
    if master.startswith("libcosim") and not HAS_LIBCOSIM:
        marks.append(pytest.mark.skip(reason="libcosimpy is not installed"))
    if master.startswith("ecospy") and ECOSPY_PROBLEM:
        marks.append(pytest.mark.skip(reason=ECOSPY_PROBLEM))
    if master == "c-host" and (c_compiler() is None or not sys.platform.startswith("linux")):
        marks.append(pytest.mark.skip(reason="no C compiler (cc, gcc, clang) or not Linux"))
    return marks


MASTERS = [pytest.param(m, marks=_needs(m)) for m in
           ("libcosim", "ecospy", "fmpy-loop", "c-host", "ecospy-ssp", "libcosim-ssp",
            "fmpy-ssp")]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in
                                        env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return env


def _run_master(master, case, out):
    args = [sys.executable, str(SCRIPT), master, str(out), "--step", repr(case["step"]),
            "--duration", repr(case["duration"]), "--fmu-dir", str(case["fmu_dir"]),
            "--ssp", str(case["ssp"]), "--f-cutoff", repr(case["f_cutoff"])]
    if case["static_law"]:
        args += ["--static-law", *map(repr, case["static_law"])]
    if case["catenary_file"]:
        args += ["--catenary-file", str(case["catenary_file"])]
    proc = subprocess.run(args, capture_output=True, text=True, env=_env(), timeout=900)
    assert proc.returncode == 0 and "corrupted" not in proc.stderr, proc.stderr[-3000:]
    return dict(np.load(out))


def _case(tmp, scenario_text, *, step, duration, f_cutoff, catenary_file, static_law=None):
    """Scenario (Jacobi at *step*), its SSP, `modalcat run` of it (CLI) and its series."""
    from cosim.fmus.build import cached_fmus
    from cosim.cli import main
    fmus = cached_fmus()
    scenario = tmp / "scenario.toml"
    scenario.write_text(scenario_text)
    assert main(["export-ssp", str(scenario), str(tmp / "package.ssp")]) == 0
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(scenario), "--out",
                           str(tmp / "run"), "--no-plot", "--master", "jacobi"],
                          capture_output=True, text=True, env=_env(), cwd=tmp, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    metrics = json.loads((tmp / "run" / "metrics.json").read_text())
    series = np.genfromtxt(tmp / "run" / "timeseries.csv", delimiter=",", names=True)
    return {"dir": tmp, "step": step, "duration": duration, "f_cutoff": f_cutoff,
            "catenary_file": catenary_file, "static_law": static_law, "fmu_dir": Path(fmus["ModalCatenary"]).parent,
            "ssp": tmp / "package.ssp", "metrics": metrics, "series": series}


# --------------------------------------------------------------------------- short (CI)

SHORT = scenario_toml(macro_step_s="0.5e-3", duration_s="0.5", master="jacobi", catenary="cat3.toml",
                      start_m="0.0", end_m="30.0")


@pytest.fixture(scope="module")
def short_case(tmp_path_factory):
    d = tmp_path_factory.mktemp("foreign_short")
    write_toml(d / "cat3.toml", short_catenary_dict(3))
    return _case(d, SHORT, step=0.5e-3, duration=0.5, f_cutoff=20.0,
                 catenary_file=d / "cat3.toml",
                 static_law=pantograph_static_law({"F_static": 120.0}))


@pytest.mark.parametrize("master", MASTERS)
def test_short_contact_force_as_modalcat_run(short_case, master, tmp_path):
    """The contact force after every step equals `modalcat run`'s: within 1e-6 N for the
    exported package (same system, same start: measured 1e-9), within 1 % of the static force
    for the masters given the parameters and the pantograph's static law (the FMUs start
    themselves: no start-up transient)."""
    s = _run_master(master, short_case, tmp_path / "s.npz")
    ref = short_case["series"]
    n = len(s["t"])
    np.testing.assert_allclose(s["t"], ref["t_s"][1:n + 1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(s["x"], ref["x_1_m"][1:n + 1], rtol=0, atol=1e-9)
    diff = np.max(np.abs(s["F"] - ref["F_1_N"][1:n + 1]))
    tol = 1e-6 if master.endswith("-ssp") else 0.01 * 120.0
    assert diff <= tol, f"{master}: contact force differs by up to {diff:.3g} N"


# --------------------------------------------------------------------------- EN 50318 (slow)

@pytest.fixture(scope="module")
def en50318_case(tmp_path_factory):
    text = SCENARIO.read_text()
    for key, value in (("master", '"jacobi"'), ("macro_step_s", "1.0e-3")):
        text, n = re.subn(rf"^{key}\s*=.*$", f"{key} = {value}", text, flags=re.M)
        assert n == 1
    return _case(tmp_path_factory.mktemp("foreign_en50318"), text, step=1e-3,
                 duration=600.0 / (250.0 / 3.6), f_cutoff=60.0, catenary_file="")


@pytest.mark.slow
@pytest.mark.parametrize("master", MASTERS)
def test_en50318_figures_as_modalcat_run(en50318_case, master, tmp_path):
    """EN 50318:2002, 250 km/h, Jacobi 1 ms, only physical parameters: all 8 figures within 1 %
    of `modalcat run`'s and the same loss of contact."""
    from cosim.assess import figures as metrics
    s = _run_master(master, en50318_case, tmp_path / "s.npz")
    fig = metrics.contact_figures(s["t"], s["x"], s["F"], start_m=240.0, end_m=360.0,
                                  lowpass_hz=20.0)
    fig["uplift_max_mm"] = metrics.uplift_max_mm(s["uplift_max"])
    ref = en50318_case["metrics"]["pantographs"][0]
    worst = {}
    for key in metrics.FIGURES:
        if key == "loss_of_contact_pct":
            assert fig[key] == ref[key], f"{master}: loss of contact {fig[key]} vs {ref[key]}"
            continue
        worst[key] = abs(fig[key] - ref[key]) / abs(ref[key])
    print(f"\n{master}: " + ", ".join(f"{k} {fig[k]:.3f} ({100 * v:+.2f} %)"
                                     for k, v in worst.items()))
    bad = {k: v for k, v in worst.items() if v > 0.01}
    assert not bad, f"{master}: figures off by more than 1 %: {bad}"


# --------------------------------------------------------------------------- refused calls

@pytest.mark.parametrize("master", [pytest.param(m, marks=_needs(m)) for m in
                                    ("libcosim", "ecospy", "fmpy-loop", "c-host")])
def test_refused_call_then_teardown(short_case, master, tmp_path):
    """After 20 steps the master sets the catenary's fixed parameter f_cutoff_hz (FMI 2.0
    refuses that after initialisation): the FMU answers fmi2Error with one message, never
    fmi2Fatal; n_errors counts the refusal (also in Ecos, which says nothing and goes on); the
    master then terminates and frees both FMUs and the process exits with status 0."""
    proc = subprocess.run([sys.executable, str(SCRIPT), master, str(tmp_path / "unused.npz"),
                           "--step", "1e-3", "--duration", "0.02", "--f-cutoff", "20",
                           "--catenary-file", str(short_case["catenary_file"]),
                           "--fmu-dir", str(short_case["fmu_dir"]), "--abuse"],
                          capture_output=True, text=True, env=_env(), timeout=600)
    out, err = proc.stdout, proc.stderr
    assert proc.returncode == 0 and f"{master}: teardown done" in out, (out, err[-3000:])
    both = out + err
    assert "corrupted" not in both and "Fatal py exception" not in both
    assert "status=fatal" not in both and "status 4" not in both
    if master == "libcosim":      # libcosim stops the run; its log (stdout) shows the refusal
        assert "[FMI status=error" in out and "f_cutoff_hz is a fixed parameter" in out, out
        assert "step after the refused set: False" in out
        return
    if master == "fmpy-loop":
        assert "refused: status 3:" in out and "f_cutoff_hz is a fixed parameter" in out, out
    # the C host also takes a step at a wrong communication point (fmi2Discard)
    assert f"n_errors={2 if master == 'c-host' else 1}" in out, out
