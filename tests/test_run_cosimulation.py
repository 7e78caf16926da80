"""Short scenarios through the real FMUs and the master (catenary of 3 spans, modes to 20 Hz).

* The independent third-party pantograph FMU (examples/third_party_pantograph/three_stage_panto.py, 2-stage setting of
  its 3-stage model), in both mapping modes, gives the EN 50318 figures of the equivalent
  built-in configuration within 1 %.  Macro step 0.125 ms: at the default 0.5 ms the master's
  explicit contact law (force_in) differs from the built-in pantograph's implicit internal
  contact by up to 3.4 % in the actual minimum (σ 0.5 %); both converge at first order to the
  same values (measured 0.5 / 0.25 / 0.125 ms).
* The start is static: pressed against the wire, no start-up spike.
* Bad mappings are InputErrors naming the scenario file, the key and the variable.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.errors import InputError
from cosim.run.cosimulation import run_scenario_cosim
from cosim.assess.figures import contact_figures
from cosim.inputs.scenario import load_scenario

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
FIGS = ("mean_N", "std_N", "stat_max_N", "stat_min_N", "max_N", "min_N")
H = 1.25e-4

TP_PARAMS = """[pantograph.mapping.parameters]
uplift_force_N = 120.0
max_substep_s = 1.25e-4
"""


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    from cosim.fmus.build import build_fmus
    d = tmp_path_factory.mktemp("cosim_scen")
    fmus = build_fmus(d / "fmus")
    proc = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f",
                           str(ROOT / "examples" / "third_party_pantograph" / "three_stage_panto.py"), "-d", str(d)],
                          cwd=d, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    text = (ROOT / "fmu_catenary" / "data" / "en50318_2002.toml").read_text()
    assert "n_spans = 10 " in text
    (d / "cat3.toml").write_text(text.replace("n_spans = 10 ", "n_spans = 3  ", 1))
    return {"dir": d, "fmus": fmus, "tp": d / "ThreeStagePanto.fmu"}


def _scenario(env, name, pantographs, *, h=H, duration=1.75, master="jacobi", speed=250.0,
              window=(60.0, 120.0)):
    text = f"""[simulation]
speed_kmh = {speed}
macro_step_s = {h}
f_cutoff_hz = 20.0
duration_s = {duration}
master = "{master}"

[catenary]
file = "cat3.toml"

{pantographs}

[analysis]
start_m = {window[0]}
end_m = {window[1]}
lowpass_hz = 20.0

[output]
dir = "{env['dir'] / ('out_' + name)}"
"""
    path = env["dir"] / f"{name}.toml"
    path.write_text(text)
    return load_scenario(path)


BUILTIN = """[[pantograph]]
name = "P1"
x0_m = {x0}
[pantograph.params]
F_static = 120.0
"""

TP_FORCE = """[[pantograph]]
name = "{name}"
fmu = "ThreeStagePanto.fmu"
x0_m = {x0}
[pantograph.mapping]
mode = "force_in"
force = "contact_force_N"
displacement = "head_height_m"
""" + TP_PARAMS

TP_DISP = """[[pantograph]]
name = "{name}"
fmu = "ThreeStagePanto.fmu"
x0_m = {x0}
[pantograph.mapping]
mode = "displacement_in"
force = "force_on_wire_N"
displacement = "wire_height_m"
""" + TP_PARAMS + "contact_mode = 1\n"


def _figures(result, scenario, k=0):
    a = scenario.analysis
    fig = contact_figures(result.t, result.x[:, k], result.F[:, k], start_m=a.start_m,
                          end_m=a.end_m, lowpass_hz=a.lowpass_hz)
    fig["uplift_max"] = float(np.max(result.uplift_max))
    return fig


@pytest.fixture(scope="module")
def builtin_run(env):
    sc = _scenario(env, "builtin", BUILTIN.format(x0=0.0))
    return sc, run_scenario_cosim(sc, env["fmus"])


def test_builtin_run_info(builtin_run):
    sc, r = builtin_run
    info = r.info
    assert info["macro_steps"] == 14000 and info["macro_step_s"] == H
    assert info["simulated_s"] == 14000 * H
    assert info["master"] == "jacobi" and info["section_end_source"] == "duration"
    assert info["wall_s"] > 0 and info["real_time_factor"] > 0
    assert info["pantographs"][0]["kind"] == "internal"
    assert r.t.shape == (14001,) and r.F.shape == (14001, 1)
    assert np.array_equal(r.t, np.arange(14001) * H)
    assert r.x[0, 0] == 0.0 and r.x[-1, 0] == pytest.approx(250 / 3.6 * 1.75)
    assert np.all(np.isfinite(r.F)) and np.all(r.F > 0)
    # t = 0: the pantograph is pressed against the wire at its static force
    assert r.F[0, 0] == pytest.approx(50e3 * (r.y_head[0, 0] - r.w[0, 0]), rel=1e-9)
    assert 100.0 < r.F[0, 0] < 120.0


def test_static_start_equals_the_monolithic_one(builtin_run):
    """The FMUs' start (probes + fixed point through the FMI) is the monolithic reference's
    joint static equilibrium of the cores (fixed point on the cores directly)."""
    from cosim.run.monolithic import run_monolithic
    sc, r = builtin_run
    short = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation,
                                                                   duration_s=10 * H))
    m = run_monolithic(short)
    assert r.F[0, 0] == pytest.approx(m.F[0, 0], rel=1e-9)
    assert r.w[0, 0] == pytest.approx(m.w[0, 0], rel=1e-9, abs=1e-12)
    assert r.y_head[0, 0] == pytest.approx(m.y_head[0, 0], rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("mode", ["force_in", "displacement_in"])
def test_third_party_pantograph_matches_builtin(env, builtin_run, mode):
    sc_b, r_b = builtin_run
    panto = (TP_FORCE if mode == "force_in" else TP_DISP).format(name="vendor", x0=0.0)
    sc = _scenario(env, f"tp_{mode}", panto)
    r = run_scenario_cosim(sc, env["fmus"])
    assert r.names == ["vendor"] and r.info["pantographs"][0]["kind"] == mode
    ref, got = _figures(r_b, sc_b), _figures(r, sc)
    for key in FIGS + ("uplift_max",):
        assert got[key] == pytest.approx(ref[key], rel=0.01), (key, got, ref)
    assert got["loss_of_contact_pct"] == ref["loss_of_contact_pct"] == 0.0
    # same initial static state as the built-in pantograph (same probe procedure)
    assert r.F[0, 0] == pytest.approx(r_b.F[0, 0], rel=1e-9)
    assert r.w[0, 0] == pytest.approx(r_b.w[0, 0], rel=1e-9)


@pytest.mark.parametrize("panto", ["builtin", "force_in"])
def test_start_is_static_no_spike(env, panto):
    """At walking speed the contact force stays at its static value from the first step: the
    pantograph starts pressed against the wire in equilibrium (an unpressed start would jump by
    k_c × 36 mm ≈ 1800 N; equilibrium against the undeflected wire alone left ~1.8 N)."""
    text = BUILTIN.format(x0=60.0) if panto == "builtin" else TP_FORCE.format(name="P", x0=60.0)
    sc = _scenario(env, f"static_{panto}", text, h=5e-4, duration=0.05, speed=1.0,
                   window=(60.0, 60.01))
    r = run_scenario_cosim(sc, env["fmus"])
    F = r.F[:, 0]
    assert 100.0 < F[0] < 125.0
    # pantograph and catenary start in their joint static equilibrium (fixed point at
    # initialisation): what remains is the 5 cm walk along the static profile (~7 mN)
    assert np.max(np.abs(F - F[0])) < 0.05
    assert np.max(np.abs(F[1:3] - F[0])) < 1e-3  # first steps: no jump at all
    assert r.run["pantographs"][0]["F_static_N"] == pytest.approx(F[0], rel=1e-9)


def test_two_pantographs_mixed_gauss_seidel(env):
    text = BUILTIN.format(x0=5.0) + "\n" + TP_FORCE.format(name="trailing", x0=0.0)
    sc = _scenario(env, "two", text, h=5e-4, duration=0.1, master="gauss-seidel",
                   window=(5.0, 6.0))
    r = run_scenario_cosim(sc, env["fmus"])
    assert r.names == ["P1", "trailing"] and r.F.shape == (201, 2)
    assert r.info["master"] == "gauss-seidel"
    assert [p["kind"] for p in r.info["pantographs"]] == ["internal", "force_in"]
    assert r.x[0].tolist() == [5.0, 0.0]
    assert r.x[-1] == pytest.approx([5.0 + 250 / 3.6 * 0.1, 250 / 3.6 * 0.1])
    assert np.all(np.isfinite(r.F)) and np.all(r.F >= 0.0) and np.all(r.F < 400.0)
    assert np.all(np.abs(r.F[0] - 116.0) < 2.0)      # both start at their static force
    assert not np.allclose(r.w[:, 0], r.w[:, 1])    # each contact point has its own wire height


def test_mapped_position_output(env):
    """A third-party FMU that reports its own position (mapping.position): the master connects it
    to the catenary's x_k instead of computing x0 + v t.  Here the LumpedPantograph FMU itself,
    used as a force-input FMU through a mapping."""
    lp = env["fmus"]["LumpedPantograph"]
    text = f"""[[pantograph]]
name = "lp"
fmu = "{lp}"
x0_m = 2.0
[pantograph.mapping]
mode = "force_in"
force = "F_contact_in"
displacement = "y_head"
position = "x"
[pantograph.mapping.parameters]
F_static = 120.0
speed_kmh = 250.0
x0 = 2.0
internal_contact = false
"""
    sc = _scenario(env, "position", text, h=5e-4, duration=0.05, window=(2.0, 3.0))
    r = run_scenario_cosim(sc, env["fmus"])
    assert r.x[:, 0] == pytest.approx(2.0 + 250 / 3.6 * r.t, abs=1e-9)
    assert np.all(np.isfinite(r.F)) and abs(r.F[0, 0] - r.F[1, 0]) < 0.05


def test_bad_position_mapping(env):
    text = TP_FORCE.format(name="vendor", x0=0.0).replace(
        'displacement = "head_height_m"', 'displacement = "head_height_m"\nposition = "x_m"')
    sc = _scenario(env, "bad_position", text)
    with pytest.raises(InputError, match=r'mapping\.position = "x_m": variable \'x_m\' not found'):
        run_scenario_cosim(sc, env["fmus"])


# --------------------------------------------------------------------------- bad mappings

@pytest.mark.parametrize("key, bad, words", [
    ("force", "contact_force", ["not found", "contact_force_N"]),
    ("force", "frame_height_m", ["causality 'output'", "expected 'input'"]),
    ("displacement", "wire_height_m", ["causality 'input'", "expected 'output'"]),
])
def test_bad_mapping_names_file_key_and_variable(env, key, bad, words):
    text = TP_FORCE.format(name="vendor", x0=0.0)
    good = {"force": 'force = "contact_force_N"', "displacement":
            'displacement = "head_height_m"'}[key]
    text = text.replace(good, f'{key} = "{bad}"')
    sc = _scenario(env, f"bad_{key}_{bad}", text)
    with pytest.raises(InputError) as info:
        run_scenario_cosim(sc, env["fmus"])
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(sc.path) + ": ")
    assert f'[[pantograph]][1].mapping.{key} = "{bad}"' in msg
    for w in words:
        assert w in msg, msg


def test_bad_mapping_parameter(env):
    text = TP_FORCE.format(name="vendor", x0=0.0).replace("uplift_force_N", "uplift_N")
    sc = _scenario(env, "bad_param", text)
    with pytest.raises(InputError, match=r"mapping\.parameters\.uplift_N = 120\.0: "
                                         r"variable 'uplift_N' not found"):
        run_scenario_cosim(sc, env["fmus"])


def test_not_an_fmu(env):
    (env["dir"] / "junk.fmu").write_text("junk")
    text = TP_FORCE.format(name="vendor", x0=0.0).replace("ThreeStagePanto.fmu", "junk.fmu")
    sc = _scenario(env, "junk", text)
    with pytest.raises(InputError, match=r"\[\[pantograph\]\]\[1\]\.fmu = .*junk\.fmu.*: "
                                         r"cannot load the FMU"):
        run_scenario_cosim(sc, env["fmus"])


def test_fmu_without_mapping_must_follow_the_contract(env):
    text = TP_FORCE.format(name="vendor", x0=0.0).split("[pantograph.mapping]")[0]
    sc = _scenario(env, "nomap", text)
    with pytest.raises(InputError, match=r"not a LumpedPantograph\.fmu-contract FMU"):
        run_scenario_cosim(sc, env["fmus"])
