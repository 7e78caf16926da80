"""SSP export (`modalcat export-ssp`), the package run by fmpy and by libcosim, and the variable
tables of docs/use_in_your_tool.md (generated from the FMUs by cosim.fmus.vartable).

The short scenario: a 3-span catenary file, modes to 20 Hz, 0.5 s at 250 km/h from x0 = 60 m.
Measured: fmpy (through cosim.ssp.runners.run_with_fmpy, inputs starting at the SSD's static start),
libcosim and `modalcat run` of the same scenario (Jacobi, same step) all end at
F = 103.5687078 N (static force 120 N), fmpy and libcosim within 3e-11 of each other; feeding
the first step with fmpy's own zeros instead changes the final force by 3.6 %.  Each tool runs
in its own process (see cosim/ssp/runners.py).
"""
from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from conftest import short_catenary_dict, write_toml
from cosim import cli
from cosim.errors import InputError
from cosim.ssp.export import export_ssp
from cosim.ssp.runners import read_ssd_parameters
from cosim.fmus.vartable import doc_tables, markdown_table, variable_rows

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "use_in_your_tool.md"
HAS_LIBCOSIM = importlib.util.find_spec("libcosimpy") is not None
F_STATIC = 120.0
X0 = 60.0
DURATION = 0.5
H = 0.5e-3

SHORT = f"""[simulation]
speed_kmh = 250.0
macro_step_s = {H}
f_cutoff_hz = 20.0
duration_s = {DURATION}

[catenary]
file = "cat3.toml"

[[pantograph]]
name = "P1"
x0_m = {X0}

[pantograph.params]
F_static = {F_STATIC}

[analysis]
start_m = 60.0
end_m = 90.0
"""


@pytest.fixture(scope="module")
def fmus():
    from cosim.fmus.build import cached_fmus
    return cached_fmus()


@pytest.fixture(scope="module")
def short(tmp_path_factory, fmus):
    """The short scenario exported with the CLI: {"dir", "scenario", "ssp", "stdout"}."""
    d = tmp_path_factory.mktemp("ssp")
    write_toml(d / "cat3.toml", short_catenary_dict(3))
    (d / "short.toml").write_text(SHORT)
    ssp = d / "out" / "short.ssp"
    ssp.parent.mkdir()
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["export-ssp", str(d / "short.toml"), str(ssp)])
    assert rc == 0
    return {"dir": d, "scenario": d / "short.toml", "ssp": ssp, "stdout": buf.getvalue()}


def _sha(path_or_bytes) -> str:
    data = path_or_bytes if isinstance(path_or_bytes, bytes) else Path(path_or_bytes).read_bytes()
    return hashlib.sha256(data).hexdigest()


# --------------------------------------------------------------------------- the package

def test_package_holds_ssd_and_the_fmus(short, fmus):
    with zipfile.ZipFile(short["ssp"]) as zf:
        names = set(zf.namelist())
        assert names == {"SystemStructure.ssd", "resources/ModalCatenary.fmu",
                         "resources/LumpedPantograph.fmu"}
        for name in ("ModalCatenary", "LumpedPantograph"):
            assert _sha(zf.read(f"resources/{name}.fmu")) == _sha(fmus[name])
    assert str(short["ssp"]) in short["stdout"]


def test_ssd_validates_against_the_ssp_schema(short):
    from fmpy.ssp.ssd import read_ssd
    ssd = read_ssd(str(short["ssp"]), validate=True)   # raises on a schema violation
    assert ssd.version == "1.0"
    assert [c.name for c in ssd.system.elements] == ["catenary", "P1"]


def test_ssd_connections_parameters_and_experiment(short):
    info = read_ssd_parameters(short["ssp"])
    assert info["start"] == 0.0 and info["stop"] == pytest.approx(DURATION, abs=1e-12)
    assert info["step"] == H
    assert sorted(info["connections"]) == sorted([("P1", "x", "catenary", "x_1"),
                                                  ("P1", "F_contact_next", "catenary", "F_1"),
                                                  ("catenary", "w_1", "P1", "w_wire")])
    cat, pan = info["components"]["catenary"], info["components"]["P1"]
    assert cat["source"] == "resources/ModalCatenary.fmu"
    assert pan["source"] == "resources/LumpedPantograph.fmu"
    copy = short["ssp"].with_name("short_catenary.toml")
    assert cat["parameters"]["catenary_file"] == str(copy)
    mark, text = copy.read_text().split("\n", 1)     # marked as the export's own (issue 18)
    assert mark.startswith("# written by modalcat export-ssp for short.ssp")
    assert text == (short["dir"] / "cat3.toml").read_text()
    assert cat["parameters"]["f_cutoff_hz"] == 20.0
    assert cat["parameters"]["n_pantographs"] == 1
    starts = {"w_wire"}                       # start values of the coupling inputs (below)
    assert {k: v for k, v in pan["parameters"].items() if k not in starts} == {
        "speed_kmh": 250.0, "x0": X0, "internal_contact": True, "F_static": F_STATIC}
    assert set(cat["parameters"]) - {"catenary_file", "f_cutoff_hz", "n_pantographs",
                                     "uplift_start_m", "uplift_end_m"} == {"x_1", "F_1"}
    assert pan["connectors"]["w_wire"] == ("input", "Real")
    assert cat["connectors"]["w_1"] == ("output", "Real")
    assert "x_2" not in cat["connectors"]          # only the contact points in use


def test_start_values_are_the_static_start_of_modalcat_run(short, fmus):
    """The coupling inputs start at the static point that `modalcat run` starts from (its row
    t = 0): x_1 = x0, F_1 = the equilibrium force, w_wire = the wire's static height there."""
    from cosim.run.cosimulation import run_scenario_cosim
    from cosim.inputs.scenario import load_scenario
    sc = load_scenario(short["scenario"])
    r = run_scenario_cosim(sc, fmus)
    info = read_ssd_parameters(short["ssp"])
    cat, pan = (info["components"][n]["parameters"] for n in ("catenary", "P1"))
    assert cat["x_1"] == X0 == r.x[0, 0]
    assert cat["F_1"] == pytest.approx(r.F[0, 0], rel=1e-12)
    assert pan["w_wire"] == pytest.approx(r.w[0, 0], rel=1e-12)
    assert 100.0 < cat["F_1"] < F_STATIC            # pressed, below the uplift force


def test_parameter_sets_share_one_name_and_the_algorithm_is_stated(short):
    """Ecos applies one parameter set by name (merging components' sets of that name): every
    component's set is named PARAMETER_SET.  The step and the algorithm are recorded."""
    import xml.etree.ElementTree as ET
    from cosim.ssp.export import PARAMETER_SET, SSD_NAMESPACES
    with zipfile.ZipFile(short["ssp"]) as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    sets = root.findall(".//ssv:ParameterSet", SSD_NAMESPACES)
    assert len(sets) == 2 and {s.get("name") for s in sets} == {PARAMETER_SET}
    info = read_ssd_parameters(short["ssp"])
    assert info["algorithm"] == {"algorithm": "jacobi", "stepSize": repr(H),
                                 "scenarioMaster": "jacobi", "scenarioStepSize": repr(H),
                                 "start": "static equilibrium"}
    desc = root.find("ssd:System", SSD_NAMESPACES).get("description")
    assert "Jacobi" in desc and f"{H:g} s" in desc


def test_gauss_seidel_scenario_exports_jacobi_at_half_the_step(short, tmp_path, capsys):
    """Gauss–Seidel at h is as accurate as Jacobi at h/2 (docs/accuracy.md): the package is
    Jacobi at h/2 over the same duration, with one warning line."""
    text = short["scenario"].read_text().replace("[catenary]", 'master = "gauss-seidel"\n\n'
                                                  "[catenary]")
    (short["dir"] / "gs.toml").write_text(text)
    out = tmp_path / "gs.ssp"
    assert cli.main(["export-ssp", str(short["dir"] / "gs.toml"), str(out)]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "warning" in err and "gauss-seidel" in err
    assert f"Jacobi at {H / 2:g} s" in err
    info = read_ssd_parameters(out)
    assert info["step"] == H / 2 and info["stop"] == pytest.approx(DURATION, abs=1e-12)
    assert info["algorithm"]["scenarioMaster"] == "gauss-seidel"
    assert info["algorithm"]["stepSize"] == repr(H / 2)


def test_package_is_the_system_modalcat_run_builds(tmp_path, fmus):
    """export-ssp serialises cosim.system's description, the one run_scenario_cosim steps: the
    same components, FMU files, connections and parameters (plus the start values)."""
    from cosim.inputs.scenario import load_scenario
    from cosim.system.wiring import open_system
    sc = load_scenario(ROOT / "scenarios" / "two_pantographs_250.toml")
    system = open_system(sc, fmus)
    try:
        connections, parameters = system.connections, system.parameters()
        sources = {s.name: Path(s.path).name for s in system.slaves}
    finally:
        system.close()
    info = read_ssd_parameters(export_ssp(sc, tmp_path / "two.ssp", fmus))
    assert info["connections"] == connections
    assert {c: Path(v["source"]).name for c, v in info["components"].items()} == sources
    for comp, params in parameters.items():
        written = info["components"][comp]["parameters"]
        assert {k: written[k] for k in params if k in written} == {
            k: v for k, v in params.items() if k != "catenary_file"}   # built-in: "" not written


def test_two_pantographs_and_builtin_catenary(tmp_path, fmus):
    out = export_ssp(ROOT / "scenarios" / "two_pantographs_250.toml", tmp_path / "two.ssp", fmus)
    info = read_ssd_parameters(out)
    expected = []
    for k, name in ((1, "leading"), (2, "trailing")):
        expected += [(name, "x", "catenary", f"x_{k}"), (name, "F_contact_next", "catenary", f"F_{k}"),
                     ("catenary", f"w_{k}", name, "w_wire")]
    assert sorted(info["connections"]) == sorted(expected)
    cat = info["components"]["catenary"]["parameters"]
    assert "catenary_file" not in cat and cat["n_pantographs"] == 2
    assert info["components"]["leading"]["parameters"]["x0"] == 200.0
    assert info["stop"] == pytest.approx(400.0 / (250.0 / 3.6), abs=H)   # leader: 200 -> 600 m
    with zipfile.ZipFile(out) as zf:
        assert sum(n.endswith(".fmu") for n in zf.namelist()) == 2   # one pantograph FMU, shared
    assert not (tmp_path / "two_catenary.toml").exists()


# --------------------------------------------------------------------------- bad input

def _third_party_scenario(d: Path, mode: str, position: str | None = None) -> Path:
    pos = f'position = "{position}"\n' if position else ""
    (d / "tp.toml").write_text(f"""[simulation]
speed_kmh = 250.0
duration_s = 6.0

[[pantograph]]
name = "vendor"
fmu = "Vendor.fmu"

[pantograph.mapping]
mode = "{mode}"
force = "force_N"
displacement = "height_m"
{pos}
[pantograph.mapping.parameters]
uplift_N = 120.0
""")
    return d / "tp.toml"


_FAKE_MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Vendor" guid="{{0}}" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Vendor"/>
  <ModelVariables>
    <ScalarVariable name="uplift_N" valueReference="0" causality="parameter" variability="fixed"><Real start="100"/></ScalarVariable>
    <ScalarVariable name="height_m" valueReference="1" causality="input"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="force_N" valueReference="2" causality="output"><Real/></ScalarVariable>
    <ScalarVariable name="pos_m" valueReference="3" causality="output"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="3"/><Unknown index="4"/></Outputs></ModelStructure>
</fmiModelDescription>
"""


def _fake_fmu(path: Path) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("modelDescription.xml", _FAKE_MD)
    return path


@pytest.mark.parametrize("mode, position, words", [
    ("force_in", None, "contact law"),
    ("displacement_in", None, "x = x0 + v*t"),
])
def test_unexportable_third_party_pantograph_is_input_error(tmp_path, fmus, mode, position,
                                                            words, capsys):
    _fake_fmu(tmp_path / "Vendor.fmu")
    scenario = _third_party_scenario(tmp_path, mode, position)
    with pytest.raises(InputError) as err:
        export_ssp(scenario, tmp_path / "x.ssp", fmus)
    msg = str(err.value)
    assert "[[pantograph]][1].mapping.mode" in msg and "'vendor'" in msg and words in msg
    assert "\n" not in msg
    assert cli.main(["export-ssp", str(scenario), str(tmp_path / "x.ssp")]) == 2
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and "vendor" in captured.err
    assert not (tmp_path / "x.ssp").exists()


@pytest.fixture(scope="module")
def vendor_fmu(tmp_path_factory):
    """The example third-party pantograph FMU (examples/third_party_pantograph)."""
    d = tmp_path_factory.mktemp("vendor")
    proc = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f",
                           str(ROOT / "examples" / "third_party_pantograph" /
                               "three_stage_panto.py"), "-d", str(d)],
                          cwd=d, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return d / "ThreeStagePanto.fmu"


def test_displacement_in_third_party_with_position_exports(short, fmus, vendor_fmu, tmp_path):
    """A displacement_in FMU with a position output exports with plain connections, its mapped
    speed and start position, and the static start `modalcat run` computes for it."""
    from cosim.run.cosimulation import run_scenario_cosim
    from cosim.inputs.scenario import load_scenario
    text = SHORT.replace('name = "P1"', f'name = "vendor"\nfmu = "{vendor_fmu}"').replace(
        "[pantograph.params]", """[pantograph.mapping]
mode = "displacement_in"
force = "force_on_wire_N"
displacement = "wire_height_m"
position = "position_m"
speed = "train_speed_kmh"
x0 = "start_position_m"
[pantograph.mapping.parameters]
contact_mode = 1""").replace("F_static =", "uplift_force_N =")
    (short["dir"] / "vendor.toml").write_text(text)
    sc = load_scenario(short["dir"] / "vendor.toml")
    info = read_ssd_parameters(export_ssp(sc, tmp_path / "v.ssp", fmus))
    assert sorted(info["connections"]) == sorted([
        ("vendor", "position_m", "catenary", "x_1"),
        ("vendor", "force_on_wire_N", "catenary", "F_1"),
        ("catenary", "w_1", "vendor", "wire_height_m")])
    vendor = info["components"]["vendor"]
    assert vendor["source"] == "resources/ThreeStagePanto.fmu"
    r = run_scenario_cosim(sc, fmus)
    assert {k: v for k, v in vendor["parameters"].items() if k != "wire_height_m"} == {
        "train_speed_kmh": 250.0, "start_position_m": X0, "contact_mode": 1,
        "uplift_force_N": F_STATIC}
    assert vendor["parameters"]["wire_height_m"] == pytest.approx(r.w[0, 0], rel=1e-12)
    assert info["components"]["catenary"]["parameters"]["F_1"] == pytest.approx(r.F[0, 0],
                                                                                 rel=1e-12)
    assert r.x[-1, 0] == pytest.approx(X0 + 250.0 / 3.6 * DURATION, abs=1e-9)


@pytest.mark.parametrize("out, words", [("x.zip", ".ssp file"), ("no/such/dir/x.ssp", "does not")])
def test_bad_output_path(short, tmp_path, out, words, capsys):
    rc = cli.main(["export-ssp", str(short["scenario"]), str(tmp_path / out)])
    err = capsys.readouterr().err
    assert rc == 2 and words in err and err.count("\n") == 1


def test_bad_scenario_is_exit_2(tmp_path, capsys):
    (tmp_path / "bad.toml").write_text("[simulation]\nspeed_kmh = -1.0\n")
    assert cli.main(["export-ssp", str(tmp_path / "bad.toml"), str(tmp_path / "x.ssp")]) == 2
    assert "simulation.speed_kmh = -1.0" in capsys.readouterr().err


# --------------------------------------------------------------------------- running it

def _run_tool(args, cwd):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in
                                        env.get("PYTHONPATH", "").split(os.pathsep) if p])
    return subprocess.Popen([sys.executable, "-m", "cosim.ssp", *map(str, args)], cwd=cwd,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.skipif(not HAS_LIBCOSIM, reason="libcosimpy is not installed")
def test_package_runs_in_fmpy_and_libcosim(short, fmus):
    d = short["dir"]
    jobs = {"fmpy": ["fmpy", short["ssp"], "--json", d / "fmpy.json"],
            "libcosim": ["libcosim", short["ssp"], "--json", d / "lc.json"],
            "libcosim_fmpy_start": ["libcosim", short["ssp"], "--fmpy-start",
                                    "--json", d / "lc0.json"]}
    procs = {k: _run_tool(a, d) for k, a in list(jobs.items())[:2]}
    done = {k: p.communicate(timeout=300) + (p.returncode,) for k, p in procs.items()}
    p = _run_tool(jobs["libcosim_fmpy_start"], d)
    done["libcosim_fmpy_start"] = p.communicate(timeout=300) + (p.returncode,)
    for k, (out, err, rc) in done.items():
        assert rc == 0 and "corrupted" not in err, f"{k}: {err[-3000:]}"
    fm = json.loads((d / "fmpy.json").read_text())
    lc = json.loads((d / "lc.json").read_text())
    l0 = json.loads((d / "lc0.json").read_text())
    n = round(DURATION / H)
    for s in (fm, lc, l0):
        assert len(s["t"]) == n and s["t"][-1] == pytest.approx(DURATION, abs=1e-12)
        assert s["P1.x"][-1] == pytest.approx(X0 + 250.0 / 3.6 * DURATION, rel=1e-12)
    f_fmpy, f_lc, f_l0 = (s["P1.F_contact"][-1] for s in (fm, lc, l0))
    from cosim.run.cosimulation import run_scenario_cosim
    from cosim.inputs.scenario import load_scenario
    r = run_scenario_cosim(load_scenario(short["scenario"]), fmus)   # Jacobi, same step
    assert f_lc == pytest.approx(r.F[-1, 0], rel=1e-9)
    assert f_fmpy == pytest.approx(r.F[-1, 0], rel=1e-9)
    for name in ("P1.F_contact", "catenary.w_1"):   # the whole series, not only the end
        assert np.allclose(fm[name], lc[name], rtol=1e-9, atol=1e-12)
    # fmpy's own zeros in the first step are a start-up transient
    dev = np.abs(np.array(l0["P1.F_contact"]) - np.array(lc["P1.F_contact"])).max()
    print(f"\nlargest difference with fmpy's first step: {dev:.3f} N")
    assert dev > 0.01 * f_lc
    print(f"\nF(0.5 s): fmpy {f_fmpy:.9f} N, libcosim {f_lc:.9f} N, "
          f"libcosim with fmpy's first step {f_l0:.9f} N")


def test_catenary_side_contact_exports_and_runs_in_fmpy_as_in_modalcat_run(tmp_path, fmus):
    """[simulation] contact = "catenary": the package holds the plain connections y_head -> y_1,
    F_contact_1_next -> F_contact_in and the catenary's contact parameters, and fmpy running it
    gives the contact force series of `modalcat run` (Jacobi, same step) to 1e-9."""
    from cosim.run.cosimulation import run_scenario_cosim
    from cosim.inputs.scenario import load_scenario
    from cosim.ssp.runners import run_with_fmpy
    write_toml(tmp_path / "cat3.toml", short_catenary_dict(3))
    scen = tmp_path / "cc.toml"
    scen.write_text(SHORT.replace("[catenary]", 'contact = "catenary"\n\n[catenary]'))
    ssp = tmp_path / "cc.ssp"
    with contextlib.redirect_stdout(io.StringIO()):
        assert cli.main(["export-ssp", str(scen), str(ssp)]) == 0
    info = read_ssd_parameters(ssp)
    params = info["components"]["catenary"]["parameters"]
    assert params["contact_on_catenary"] is True and params["extrapolate_heads"] is True
    got = np.array(run_with_fmpy(ssp)["catenary.F_contact_1"])
    want = run_scenario_cosim(load_scenario(scen), fmus).F[1:, 0]
    assert len(got) == len(want) and want.max() > 50.0
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


def test_a_line_file_is_exported_self_contained(tmp_path):
    """A line whose sections name catenary files relative to it: the package's catenary copy
    holds them inline, so it loads (from its own directory) as the same line."""
    from fmu_catenary.line import load_description
    from test_core_catenary_line import line_dict
    d = line_dict()
    (tmp_path / "lines").mkdir()
    write_toml(tmp_path / "lines" / "sec.toml", d["tension_section"][0]["catenary"])
    (tmp_path / "lines" / "line.toml").write_text(
        '[[tension_section]]\nname = "A"\nfile = "sec.toml"\nstart_m = 0.0\n'
        '[[tension_section]]\nname = "B"\nfile = "sec.toml"\nstart_m = 180.0\n'
        '[[overlap]]\nsections = ["A", "B"]\nspans = 2\nrise_out_mm = [0, 0, 300]\n'
        'rise_in_mm = [300, 0, 0]\n')
    scen = tmp_path / "sc.toml"
    scen.write_text('[simulation]\nspeed_kmh = 250.0\nf_cutoff_hz = 20.0\nduration_s = 1.0\n'
                    '[catenary]\nfile = "lines/line.toml"\n[[pantograph]]\nx0_m = 20.0\n'
                    '[analysis]\nstart_m = 30.0\nend_m = 80.0\n')
    (tmp_path / "out").mkdir()
    with contextlib.redirect_stdout(io.StringIO()):
        assert cli.main(["export-ssp", str(scen), str(tmp_path / "out" / "l.ssp")]) == 0
    copy = tmp_path / "out" / "l_catenary.toml"
    assert "sec.toml" not in copy.read_text()
    got, want = load_description(copy), load_description(tmp_path / "lines" / "line.toml")
    import dataclasses
    same = [dataclasses.replace(s.catenary, source="") for s in got.sections]   # source: the file
    assert same == [dataclasses.replace(s.catenary, source="") for s in want.sections]
    assert got.overlaps == want.overlaps


# --------------------------------------------------------------------------- variable tables

def test_vartable_units_and_causalities(fmus):
    rows = {r["variable"]: r for r in variable_rows(fmus["ModalCatenary"])}
    assert rows["w_1"]["causality"] == "output" and rows["w_1"]["unit"] == "m"
    assert rows["F_1"]["causality"] == "input" and rows["F_1"]["unit"] == "N"
    assert rows["f_cutoff_hz"]["start"] == "60" and rows["f_cutoff_hz"]["unit"] == "Hz"
    assert rows["catenary_file"]["start"] == '""' and rows["catenary_file"]["type"] == "String"
    assert not rows["w_1"]["description"].endswith("]")
    rows = {r["variable"]: r for r in variable_rows(fmus["LumpedPantograph"])}
    assert rows["internal_contact"]["type"] == "Boolean"
    assert rows["c1"]["unit"] == "N s/m"


def test_vartable_cli_prints_the_table(fmus):
    proc = subprocess.run([sys.executable, "-m", "cosim.fmus.vartable", str(fmus["ModalCatenary"])],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == markdown_table(fmus["ModalCatenary"])


def test_doc_tables_are_the_generated_ones(fmus):
    """docs/use_in_your_tool.md holds the generator's tables of the FMUs as built now
    (regenerate: python -m cosim.fmus.vartable --update-doc docs/use_in_your_tool.md)."""
    tables = doc_tables(DOC)
    assert set(tables) == {"ModalCatenary.fmu", "LumpedPantograph.fmu"}
    for name, text in tables.items():
        assert text == markdown_table(fmus[name.removesuffix(".fmu")]), (
            f"{DOC.name}: the {name} table differs from the FMU's modelDescription; run "
            "python -m cosim.fmus.vartable --update-doc docs/use_in_your_tool.md")
