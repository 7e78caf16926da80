"""Input limits of the data-file readers (docs/robustness.md, "Input limits"): every bad input is
one line naming the file (and key and value), exit 2, before any work, without reading more
than the size limit: devices, FIFOs and huge files, deep TOML nesting, grids beyond the
variant limit (counted, not built), strict study types, and impossible physics."""
import os
import subprocess
import sys
import textwrap

import pytest

from conftest import ROOT, scenario_toml, short_catenary_dict, write_toml
from cosim.cli import main
from cosim.errors import InputError
from cosim.study.variants import load_study
from fmu_catenary import CatenaryInputError, load_catenary
from fmu_catenary.line import load_description
from fmu_pantograph import PantographInputError, load_pantograph

SCENARIO = scenario_toml(duration_s="1.8", start_m="60.0", end_m="100.0")


def _one_line(err: str, *words) -> None:
    err = err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)


def _base(tmp_path, study_text="", scenario=SCENARIO):
    write_toml(tmp_path / "cat.toml", short_catenary_dict())
    (tmp_path / "base.toml").write_text(scenario)
    (tmp_path / "study.toml").write_text('[study]\nscenario = "base.toml"\n' + study_text)
    return tmp_path / "study.toml"


# --------------------------------------------------------------------------- devices, FIFOs, huge

# each reader, called in a child process limited to 1 GB of address space and 60 s, on a path
# given as argv[1]; prints the one-line error (or "READ" if it accepted the input)
_READERS = {
    "scenario": ("from cosim.inputs.scenario import load_scenario as read\n"
                 "from cosim.errors import InputError as Bad\n"),
    "catenary": "from fmu_catenary import load_catenary as read, CatenaryInputError as Bad\n",
    "line": ("from fmu_catenary.line import load_description as read\n"
             "from fmu_catenary import CatenaryInputError as Bad\n"),
    "pantograph": "from fmu_pantograph import load_pantograph as read, PantographInputError as Bad\n",
    "study": ("from cosim.study.variants import load_study as read\n"
              "from cosim.errors import InputError as Bad\n"),
}
_CHILD = """
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, (2**30, 2**30))
{imports}
try:
    read(sys.argv[1])
    print("READ")
except Bad as exc:
    print("ERROR", exc)
"""


def _in_child(reader: str, path) -> str:
    code = _CHILD.format(imports=_READERS[reader])
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True,
                         timeout=60, env=env, cwd=path.parent)
    assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr[-2000:]
    return out.stdout.strip()


@pytest.fixture
def not_regular(tmp_path):
    """/dev/zero, a FIFO nobody writes to, and a sparse 2 GB file."""
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:
        fh.truncate(2**31)
    from pathlib import Path
    return [Path("/dev/zero"), fifo, big]


@pytest.mark.parametrize("reader", sorted(_READERS))
def test_devices_fifos_and_huge_files_are_refused_unread(reader, not_regular):
    for path in not_regular:
        out = _in_child(reader, path)
        assert out.startswith(f"ERROR {path}: "), out
        assert "\n" not in out
        assert ("not a regular file" in out) if path.name != "big.toml" else ("2147483648 bytes" in out)


def test_profile_csv_device_fifo_and_huge_file_are_refused_unread(tmp_path, not_regular):
    for path in not_regular:
        f = _base(tmp_path, f'[monte_carlo]\nheight_profile_csv = "{path}"\n')
        out = _in_child("study", f)
        assert out.startswith(f"ERROR {path}: "), out


def test_catenary_file_of_a_scenario_on_dev_zero_is_exit_2(tmp_path):
    (tmp_path / "s.toml").write_text(SCENARIO.replace('"cat.toml"', '"/dev/zero"'))
    code = ("import resource, sys\nresource.setrlimit(resource.RLIMIT_AS, (2**30, 2**30))\n"
            "from cosim.cli import main\nsys.exit(main(sys.argv[1:]))\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", code, "run", str(tmp_path / "s.toml"), "--out",
                          str(tmp_path / "out")], capture_output=True, text=True, timeout=60, env=env)
    assert out.returncode == 2
    _one_line(out.stderr, "/dev/zero", "not a regular file")
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- nesting

DEEP = "x = " + "[" * 3000 + "]" * 3000 + "\n"


def test_deeply_nested_toml_is_one_line(tmp_path, capsys):
    f = tmp_path / "deep.toml"
    f.write_text(DEEP)
    for read, bad in ((load_catenary, CatenaryInputError), (load_description, CatenaryInputError),
                      (load_pantograph, PantographInputError), (load_study, InputError)):
        with pytest.raises(bad) as exc:
            read(f)
        _one_line(str(exc.value), str(f), "nested too deeply")
    assert main(["run", str(f)]) == 2
    _one_line(capsys.readouterr().err, str(f), "nested too deeply")
    # dotted keys nest without recursion in tomllib: refused by the depth check all the same
    f.write_text("a" + ".a" * 200 + " = 1\n")
    assert main(["study", str(f)]) == 2
    _one_line(capsys.readouterr().err, str(f), "nested too deeply")


# --------------------------------------------------------------------------- studies

_GRID = "".join(f'[[vary]]\nkey = "{k}"\nstart = 1\nstop = 1000\nstep = 1\n'
                for k in ("simulation.speed_kmh", "pantograph.params.F_static",
                          "pantograph.params.m1"))


def test_grid_is_counted_before_it_is_built(tmp_path):
    """D8: 3 x 1000 values are 1e9 variants: refused at once, in a child that may use 1 GB."""
    f = _base(tmp_path, _GRID)
    out = _in_child("study", f)
    assert out.startswith(f"ERROR {f}: vary = 1000000000: more than 100000 variants"), out


@pytest.mark.parametrize("text, key, value", [
    ('monolithic = "false"\n', "study.monolithic", '"false"'),
    ("monolithic = 1\n", "study.monolithic", "1"),
    ("name = 5\n", "study.name", "5"),
])
def test_study_types_are_strict(tmp_path, text, key, value):
    """D13: a string "false" is not a boolean (it ran monolithic)."""
    f = _base(tmp_path, text)
    with pytest.raises(InputError) as exc:
        load_study(f, out_dir=tmp_path / "out")
    _one_line(str(exc.value), str(f), f"{key} = {value}")


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_non_finite_vary_values_are_one_line(tmp_path, capsys, value):
    f = _base(tmp_path, f'[[vary]]\nkey = "simulation.speed_kmh"\nvalues = [250.0, {value}]\n')
    assert main(["study", str(f), "--out", str(tmp_path / "out")]) == 2
    _one_line(capsys.readouterr().err, str(f), "vary[1].values", value)
    assert not (tmp_path / "out").exists()


def test_output_dir_must_be_a_string(tmp_path, capsys):
    f = _base(tmp_path, "[output]\ndir = 5\n")
    assert main(["study", str(f)]) == 2
    _one_line(capsys.readouterr().err, str(f), "output.dir = 5")


def test_monte_carlo_on_a_line_file_is_one_line(tmp_path):
    line = ROOT / "scenarios" / "lines" / "three_sections.toml"
    f = _base(tmp_path, "[monte_carlo]\nheight_sigma_mm = 5.0\n",
              scenario=SCENARIO.replace('"cat.toml"', f'"{line}"'))
    with pytest.raises(InputError) as exc:
        load_study(f, out_dir=tmp_path / "out")
    _one_line(str(exc.value), str(f), "monte_carlo", "line")


@pytest.mark.parametrize("rows, line", [("0,0\n1,2,3\n180,1\n", "line 3"),
                                        ("0,0\n90\n180,1\n", "line 3"),
                                        ("0,0\n90,x\n180,1\n", "line 3"),
                                        ("0,0\n90,nan\n180,1\n", "line 3")])
def test_ragged_profile_csv_names_the_file_and_line(tmp_path, rows, line):
    f = _base(tmp_path, '[monte_carlo]\nheight_profile_csv = "p.csv"\n')
    (tmp_path / "p.csv").write_text("x_m,height_mm\n" + rows)
    with pytest.raises(InputError) as exc:
        load_study(f, out_dir=tmp_path / "out")
    _one_line(str(exc.value), str(tmp_path / "p.csv"), line)


# --------------------------------------------------------------------------- impossible physics

@pytest.mark.parametrize("table, key", [
    ("contact_wire", "tension_N"), ("messenger", "mass_kg_per_m"), ("section", "encumbrance_m"),
    ("section", "span_length_m"), ("droppers", "stiffness_N_per_m"), ("droppers", "mass_kg"),
    ("contact_wire", "damping_beta_s"), ("registration_arms", "stiffness_N_per_m"),
    ("supports", "messenger_stiffness_N_per_m"),
])
def test_catenary_values_of_1e308_are_bad_input(tmp_path, table, key):
    cat = short_catenary_dict(overrides={(table, key): 1e308})
    write_toml(tmp_path / "cat.toml", cat)
    with pytest.raises(CatenaryInputError) as exc:
        load_catenary(tmp_path / "cat.toml")
    _one_line(str(exc.value), str(tmp_path / "cat.toml"), f"{table}.{key} = 1e+308")


@pytest.mark.parametrize("key", ["m1", "c1", "F_static", "c_aero", "contact_stiffness"])
def test_pantograph_values_of_1e308_are_exit_2_before_the_run(tmp_path, capsys, key):
    write_toml(tmp_path / "cat.toml", short_catenary_dict())
    (tmp_path / "s.toml").write_text(SCENARIO.replace("F_static = 120.0", f"{key} = 1e308"))
    assert main(["run", str(tmp_path / "s.toml"), "--monolithic", "--no-plot",
                 "--out", str(tmp_path / "out")]) == 2
    _one_line(capsys.readouterr().err, str(tmp_path / "s.toml"), f"[[pantograph]][1].params.{key}",
              "1e+308")
    assert not (tmp_path / "out").exists()


def test_cutoff_of_1e308_is_exit_2(tmp_path, capsys):
    write_toml(tmp_path / "cat.toml", short_catenary_dict())
    (tmp_path / "s.toml").write_text(SCENARIO.replace("f_cutoff_hz = 20.0", "f_cutoff_hz = 1e308"))
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "out")]) == 2
    _one_line(capsys.readouterr().err, str(tmp_path / "s.toml"), "simulation.f_cutoff_hz = 1e+308")


def test_integers_beyond_the_float_range_are_bad_input(tmp_path):
    huge = "1" + "0" * 400
    cat = (tmp_path / "cat.toml")
    write_toml(cat, short_catenary_dict(overrides={("section", "stagger_m"): None}))
    cat.write_text(cat.read_text().replace("n_spans = 3", "n_spans = 3\nstagger_m = " + huge))
    with pytest.raises(CatenaryInputError, match="section.stagger_m"):
        load_catenary(cat)
    pant = tmp_path / "p.toml"
    pant.write_text(textwrap.dedent(f"""\
        [pantograph]
        m1 = {huge}
        k1 = 4200
        c1 = 10
        m2 = 15
        k2 = 50
        c2 = 90
        F_static = 120
        """))
    with pytest.raises(PantographInputError, match="m1"):
        load_pantograph(pant)
    f = _base(tmp_path, f'[[vary]]\nkey = "simulation.speed_kmh"\nstart = -{huge}\nstop = {huge}\nstep = 1\n')
    with pytest.raises(InputError, match=r"vary\[1\]\.start"):
        load_study(f, out_dir=tmp_path / "out")


# --------------------------------------------------------------------------- found by the fuzz tests

def test_a_key_holding_a_newline_is_still_one_line(tmp_path):
    """Found by tests/test_inputs_fuzz.py: an unknown key "\\n" wrote a two-line message."""
    from cosim.inputs.scenario import load_scenario
    cat = tmp_path / "c.toml"
    write_toml(cat, short_catenary_dict())
    cat.write_text(cat.read_text().replace("[section]\n", '[section]\n"a\\nb" = 1\n'))
    line = tmp_path / "line.toml"
    line.write_text('[[tension_section]]\nfile = "builtin"\nstart_m = 0.0\n"\\n" = 1\n')
    pant = tmp_path / "p.toml"
    pant.write_text('[pantograph]\n"k\\n1" = 1\n')
    scen = tmp_path / "s.toml"
    scen.write_text(SCENARIO.replace("[simulation]\n", '[simulation]\n"\\n" = 1\n'))
    for read, bad, path in ((load_catenary, CatenaryInputError, cat),
                            (load_description, CatenaryInputError, line),
                            (load_pantograph, PantographInputError, pant),
                            (load_scenario, InputError, scen),
                            (load_study, InputError, _base(tmp_path, '"\\n" = 1\n'))):
        with pytest.raises(bad) as exc:
            read(path)
        _one_line(str(exc.value), str(path), "unknown key")
