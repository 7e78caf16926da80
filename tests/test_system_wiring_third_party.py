"""Third-party pantograph FMUs cannot give silently wrong results: every refusal is one line on
stderr naming the scenario file, the key and the value, exit 2, and no output directory.

The FMU is the example of examples/third_party_pantograph (its own variable names, a speed and
a start-position parameter, a position output), on a 3-span catenary with modes to 20 Hz.
"""
from __future__ import annotations

import io
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from cosim import cli
from cosim.run.cosimulation import run_scenario_cosim
from cosim.inputs.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "third_party_pantograph"
V = 250.0 / 3.6


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    d = tmp_path_factory.mktemp("third_party")
    proc = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f",
                           str(EXAMPLE / "three_stage_panto.py"), "-d", str(d)],
                          cwd=d, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    text = (ROOT / "fmu_catenary" / "data" / "en50318_2002.toml").read_text()
    (d / "cat3.toml").write_text(text.replace("n_spans = 10 ", "n_spans = 3  ", 1))
    return d


def _scenario(d: Path, name: str, mapping: str, *, duration="duration_s = 0.5",
              window=(60.0, 90.0), x0=60.0) -> Path:
    path = d / f"{name}.toml"
    path.write_text(f"""[simulation]
speed_kmh = 250.0
macro_step_s = 0.5e-3
f_cutoff_hz = 20.0
{duration}

[catenary]
file = "cat3.toml"

[[pantograph]]
name = "vendor"
fmu = "ThreeStagePanto.fmu"
x0_m = {x0}
[pantograph.mapping]
mode = "displacement_in"
force = "force_on_wire_N"
displacement = "wire_height_m"
{mapping}

[analysis]
start_m = {window[0]}
end_m = {window[1]}

[output]
dir = "{d / ('out_' + name)}"
""")
    return path


GOOD = """position = "position_m"
speed = "train_speed_kmh"
x0 = "start_position_m"
[pantograph.mapping.parameters]
contact_mode = 1"""


def _refused(capsys, argv, *words):
    """Run the CLI; assert exit 2, one stderr line holding *words*, nothing written."""
    rc = cli.main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith("modalcat: error: "), err
    for w in words:
        assert w in err, f"{w!r} not in {err!r}"
    return err


def test_mapped_speed_and_x0_drive_the_fmu(env):
    """mapping.speed / mapping.x0 set the FMU's own parameters: its position output is
    x0 + v·t, which the catenary receives."""
    sc = load_scenario(_scenario(env, "good", GOOD))
    r = run_scenario_cosim(sc)
    assert r.x[0, 0] == 60.0
    assert r.x[-1, 0] == pytest.approx(60.0 + V * 0.5, abs=1e-9)
    assert r.info["pantographs"][0]["kind"] == "displacement_in"


@pytest.mark.parametrize("flag", ["--monolithic", "--compare-monolithic"])
def test_monolithic_refuses_a_third_party_fmu(env, capsys, flag):
    path = _scenario(env, "mono", GOOD)
    _refused(capsys, ["run", str(path), flag], str(path), "[[pantograph]][1].fmu",
             "ThreeStagePanto.fmu", "built-in pantograph")
    assert not (env / "out_mono").exists()


@pytest.mark.parametrize("mapping, shown", [
    # the FMU's own speed parameter stays at its default 0 km/h
    ("position = \"position_m\"\nx0 = \"start_position_m\"\n"
     "[pantograph.mapping.parameters]\ncontact_mode = 1", "is 60 m at t = 0.0005 s"),
    # its speed set to 200 km/h in its parameters, the scenario says 250 km/h
    ("position = \"position_m\"\nx0 = \"start_position_m\"\n"
     "[pantograph.mapping.parameters]\ncontact_mode = 1\ntrain_speed_kmh = 200.0",
     "is 60.0278 m at t = 0.0005 s"),
    # its start position not mapped: it starts at 0 m, the scenario at 60 m
    ("position = \"position_m\"\nspeed = \"train_speed_kmh\"\n"
     "[pantograph.mapping.parameters]\ncontact_mode = 1", "is 0 m at t = 0 s"),
])
def test_position_disagreeing_with_the_scenario_is_refused(env, capsys, mapping, shown):
    """The FMU's position output is checked against x0_m + v·t after every step; beyond 1 mm
    the run stops with one line naming the FMU, the variable and both values, exit 2."""
    path = _scenario(env, "pos", mapping)
    err = _refused(capsys, ["run", str(path), "--no-plot"], str(path), "[[pantograph]][1].fmu",
                   "ThreeStagePanto.fmu", "'position_m'", "x0_m + v*t is")
    assert shown in err
    assert not (env / "out_pos").exists()


def test_mapped_speed_must_be_a_parameter_of_the_fmu(env, capsys):
    path = _scenario(env, "nospeed", GOOD.replace('speed = "train_speed_kmh"',
                                                  'speed = "velocity"'))
    _refused(capsys, ["run", str(path)], "[[pantograph]][1].mapping.speed", "velocity")


def test_window_the_run_does_not_cover_is_refused_before_the_run(env, capsys):
    """Two pantographs, the run ends when the leader reaches the section end (180 m): the
    trailer reaches only 120 m, before analysis.end_m = 170 m.  Refused before any step."""
    path = env / "window.toml"
    path.write_text(f"""[simulation]
speed_kmh = 250.0
macro_step_s = 0.5e-3
f_cutoff_hz = 20.0

[catenary]
file = "cat3.toml"

[[pantograph]]
name = "lead"
x0_m = 60.0
[[pantograph]]
name = "trail"
x0_m = 0.0

[analysis]
start_m = 60.0
end_m = 170.0

[output]
dir = "{env / 'out_window'}"
""")
    _refused(capsys, ["run", str(path)], "[[pantograph]][2].x0_m", "'trail'",
             "reaches only x = 120 m", "analysis.end_m = 170.0")
    assert not (env / "out_window").exists()


def _damaged_copy(env: Path, d: Path, drop: str) -> Path:
    """ThreeStagePanto.fmu without *drop* ("slavemodule.txt" or "module"), and the catenary,
    in folder d."""
    d.mkdir()
    (d / "cat3.toml").write_text((env / "cat3.toml").read_text())
    with zipfile.ZipFile(env / "ThreeStagePanto.fmu") as src, \
            zipfile.ZipFile(d / "ThreeStagePanto.fmu", "w") as dst:
        module = src.read("resources/slavemodule.txt").decode().strip()
        gone = "resources/slavemodule.txt" if drop == "slavemodule.txt" else f"resources/{module}.py"
        for info in src.infolist():
            if info.filename != gone:
                dst.writestr(info, src.read(info))
    return d


@pytest.mark.parametrize("drop", ["slavemodule.txt", "module"])
@pytest.mark.parametrize("command", ["run", "export-ssp", "study"])
def test_damaged_pythonfmu_fmu_is_one_line_exit_2(env, tmp_path, drop, command):
    """A third-party pythonfmu FMU whose resources lack slavemodule.txt or the module it names
    would crash the process when loaded (pythonfmu 0.7): `modalcat run`, `export-ssp` and
    `study` look first and stop with one line naming the FMU and what is missing, exit 2, no
    output (each in its own process: on a crash only that process dies)."""
    d = _damaged_copy(env, tmp_path / "damaged", drop)
    scenario = _scenario(d, "damaged", GOOD)
    argv = {"run": ["run", str(scenario), "--no-plot"],
            "export-ssp": ["export-ssp", str(scenario), str(d / "out.ssp")],
            "study": ["study", str(d / "study.toml"), "--out", str(d / "study_out")]}[command]
    (d / "study.toml").write_text(f'[study]\nscenario = "{scenario.name}"\n\n[[vary]]\n'
                                  'key = "simulation.speed_kmh"\nvalues = [250.0]\n')
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", *argv], capture_output=True,
                          text=True, cwd=d, timeout=600)
    err = proc.stderr
    assert proc.returncode == 2, (proc.returncode, err[-2000:])
    assert err.count("\n") == 1 and err.startswith("modalcat: error: "), err
    assert "ThreeStagePanto.fmu" in err and "slavemodule.txt" in err, err
    assert not (d / "out_damaged").exists() and not (d / "out.ssp").exists()
    assert not (d / "study_out").exists()


@pytest.mark.parametrize("tool", ["fmpy", "libcosim"])
def test_ssp_runners_refuse_a_damaged_pythonfmu_fmu(env, tmp_path, tool):
    """The SSP runners (python -m cosim.ssp) look into the package's FMUs first: a pythonfmu
    FMU without resources/slavemodule.txt is one line naming the package and the FMU, exit 2."""
    good = tmp_path / "good.ssp"
    assert cli.main(["export-ssp", str(_scenario(env, "ssp", GOOD)), str(good)]) == 0
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename.endswith("ThreeStagePanto.fmu"):   # slavemodule.txt taken out
                buffer = io.BytesIO()
                with zipfile.ZipFile(io.BytesIO(data)) as z, zipfile.ZipFile(buffer, "w") as out:
                    for i in z.infolist():
                        if i.filename != "resources/slavemodule.txt":
                            out.writestr(i, z.read(i))
                data = buffer.getvalue()
            dst.writestr(info, data)
    proc = subprocess.run([sys.executable, "-m", "cosim.ssp", tool, str(bad)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert proc.stderr.count("\n") == 1 and "slavemodule.txt" in proc.stderr, proc.stderr
    assert str(bad) in proc.stderr and "ThreeStagePanto.fmu" in proc.stderr
