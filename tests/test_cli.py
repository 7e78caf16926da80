"""The command line: bad input is one line on stderr naming file, key and value, exit 2, and
no output directory; a good monolithic run writes the contract files."""
import json
import os
import re
import subprocess
import sys

import pytest

from conftest import scenario_toml, short_catenary_dict, write_toml

GOOD = scenario_toml(output_dir="OUT")


def modalcat(*args, cwd):
    return subprocess.run([sys.executable, "-m", "cosim.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=600)


@pytest.fixture
def case(tmp_path):
    write_toml(tmp_path / "cat.toml", short_catenary_dict(3))
    return tmp_path


def write_scenario(case, text):
    out = case / "OUT"
    path = case / "s.toml"
    path.write_text(text.replace('"OUT"', f'"{out}"'))
    return path, out


@pytest.mark.parametrize("edit,expect", [
    (("speed_kmh = 250.0", "speed_kmh = 250.0\nspeed_mph = 3.0"), ["s.toml", "speed_mph", "unknown"]),
    (("macro_step_s = 1e-3", "macro_step_s = 0.0"), ["s.toml", "macro_step_s", "0"]),
    (("macro_step_s = 1e-3", "macro_step_s = nan"), ["s.toml", "macro_step_s", "nan"]),
    (("speed_kmh = 250.0", "speed_kmh = 440.0"), ["s.toml", "speed_kmh", "440", "wave speed"]),
    (('file = "cat.toml"', 'file = "missing.toml"'), ["s.toml", "missing.toml"]),
    (("F_static = 120.0", "F_static = 120.0\nm1 = -7.2"), ["s.toml", "m1", "-7.2"]),
    (('x0_m = 0.0', 'x0_m = 0.0\nfmu = "nowhere.fmu"'), ["s.toml", "fmu", "nowhere.fmu"]),
])
def test_bad_scenario_input(case, edit, expect):
    path, out = write_scenario(case, GOOD.replace(*edit))
    r = modalcat("run", str(path), "--monolithic", cwd=case)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    for word in expect:
        assert word in lines[0], lines[0]
    assert not out.exists()


def test_bad_catenary_file_names_the_catenary_file(case):
    d = short_catenary_dict(3)
    d["messenger"]["mass_kg_per_m"] = -1.07
    write_toml(case / "cat.toml", d)
    path, out = write_scenario(case, GOOD)
    r = modalcat("run", str(path), "--monolithic", cwd=case)
    assert r.returncode == 2
    assert "cat.toml" in r.stderr and "messenger.mass_kg_per_m" in r.stderr and "-1.07" in r.stderr
    assert not out.exists()


def test_missing_scenario_file(case):
    r = modalcat("run", str(case / "nope.toml"), "--monolithic", cwd=case)
    assert r.returncode == 2 and "nope.toml" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_monolithic_run_writes_the_contract_files(case):
    path, out = write_scenario(case, GOOD)
    r = modalcat("run", str(path), "--monolithic", cwd=case)
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert set(m) == {"pantographs", "run"}
    p = m["pantographs"][0]
    assert p["name"] == "P1" and p["stat_max_N"] == pytest.approx(p["mean_N"] + 3 * p["std_N"])
    assert m["run"]["macro_steps"] == 1200 and m["run"]["modes_contact_wire"] > 0
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["t_s", "x_1_m", "F_1_N"]
    assert (out / "report.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "mean contact force" in r.stdout
    # a failing rerun leaves the previous results untouched
    bad, _ = write_scenario(case, GOOD.replace("speed_kmh = 250.0", "speed_kmh = -1.0"))
    before = (out / "metrics.json").read_text()
    assert modalcat("run", str(bad), "--monolithic", cwd=case).returncode == 2
    assert (out / "metrics.json").read_text() == before


def test_set_gives_what_the_edited_files_give(case):
    """`--set` of a scenario key and of a catenary key runs what a copy of the files with those
    two values edited runs: the figures agree bit for bit (and the output dir is the file's)."""
    path, out = write_scenario(case, GOOD)
    r = modalcat("run", str(path), "--monolithic", "--no-plot", "--set", "simulation.macro_step_s=2e-3",
                 "--set", "catenary.contact_wire.tension_N=22000", cwd=case)
    assert r.returncode == 0, r.stderr
    d = short_catenary_dict(3)
    d["contact_wire"]["tension_N"] = 22000.0
    write_toml(case / "cat22.toml", d)
    edited = case / "edited.toml"
    edited.write_text(GOOD.replace("macro_step_s = 1e-3", "macro_step_s = 2e-3")
                      .replace('"cat.toml"', '"cat22.toml"').replace('"OUT"', f'"{case / "OUT2"}"'))
    assert modalcat("run", str(edited), "--monolithic", "--no-plot", cwd=case).returncode == 0
    got, ref = (json.loads((case / d / "metrics.json").read_text()) for d in ("OUT", "OUT2"))
    assert got["pantographs"] == ref["pantographs"] and got["run"]["macro_steps"] == 600


@pytest.mark.parametrize("setting,words", [
    ("simulation.speed_kmh=fast", ["s.toml", "simulation.speed_kmh", '"fast"', "must be a number"]),
    ("simulation.speed_mph=3", ["s.toml", "speed_mph", "unknown key"]),
    ("speed_kmh", ["--set", "KEY=VALUE"]),
    ("pantograph.2.x0_m=10", ["s.toml", "pantograph.2.x0_m", "1 pantograph"]),
    ("catenary.contact_wire.tension_N=-5", ["cat.toml", "--set", "tension_N", "-5", "> 0"]),
])
def test_bad_set_is_one_line_exit_2_and_nothing_written(case, setting, words):
    path, out = write_scenario(case, GOOD)
    tmp = case / "tmp"
    tmp.mkdir()
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(path), "--monolithic",
                        "--set", setting], cwd=case, capture_output=True, text=True, timeout=600,
                       env={**os.environ, "TMPDIR": str(tmp)})
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and all(w in lines[0] for w in words), lines
    assert not out.exists() and list(tmp.iterdir()) == []     # no temporary scenario left


def test_export_ssp_takes_set(case):
    path, _ = write_scenario(case, GOOD)
    r = modalcat("export-ssp", str(path), str(case / "s.ssp"), "--set", "simulation.speed_kmh=245",
                 cwd=case)
    assert r.returncode == 0, r.stderr
    from cosim.ssp.runners import read_ssd_parameters
    pants = [c for c in read_ssd_parameters(case / "s.ssp")["components"].values()
             if "speed_kmh" in c["parameters"]]
    assert [c["parameters"]["speed_kmh"] for c in pants] == [245.0]


def test_version_and_exit_codes_in_help(tmp_path):
    import importlib.metadata
    from cosim.fmus.build import source_hash
    r = modalcat("--version", cwd=tmp_path)
    assert r.returncode == 0
    assert r.stdout.strip() == (f"modalcat {importlib.metadata.version('modalcat')} "
                                f"(FMU sources {source_hash()})")
    for args in (["--help"], ["run", "--help"]):
        text = modalcat(*args, cwd=tmp_path).stdout
        status = text[text.index("exit status:"):]
        for code in ("0", "1", "2", "3", "4", "130", "143"):
            assert re.search(rf"\b{code}\b", status), (code, status)


def test_the_command_line_loads_the_study_and_ssp_stacks_only_for_their_commands():
    """`modalcat run` pays in memory only for what a run uses (issue 20: peak memory no higher):
    importing the CLI and reading its command line (the help names the [analysis] defaults)
    load neither Dask, multiprocessing, nor the SSP writer's xml/urllib/ssl, nor even numpy or
    the cores: each command imports what it runs (a study starts its workers' fork server
    first, ~0.3 s sooner than when the parser imported the scenario reader)."""
    code = ("import sys, cosim.cli; cosim.cli._parser().parse_args(['study', 'x.toml']); heavy = ('distributed', 'dask', 'multiprocessing', 'ssl', "
            "'xml.sax', 'urllib.request', 'cosim.study.runner', 'cosim.ssp.export', "
            "'cosim.output.animation', 'matplotlib', 'numpy', 'scipy', 'fmu_catenary', 'fmpy'); "
            "print(' '.join(m for m in heavy if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == []


def test_the_memory_limit_variable_named_by_the_cli_is_the_cores():
    """--memory-limit-gb sets the variable the core's resource check reads (named in the CLI
    without importing the core)."""
    from cosim import cli
    from fmu_catenary import resources
    assert cli.MEMORY_LIMIT_ENV == resources.MEMORY_LIMIT_ENV
    assert cli.BAD_INPUT == cli.bad_input_errors()
