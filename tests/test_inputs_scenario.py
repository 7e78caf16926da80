"""Scenario files: the shipped scenarios, every rejected input, relative path resolution."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from cosim.errors import InputError
from cosim.inputs.scenario import Acceptance, Analysis, Output, Pantograph, Scenario, Simulation, check_against_catenary, load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"

MINIMAL = """\
[simulation]
speed_kmh = 250.0

[[pantograph]]
name = "P1"
"""


def write(tmp_path: Path, text: str, name: str = "case.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# --------------------------------------------------------------------------- shipped scenarios

@pytest.mark.parametrize("speed", [250, 300])
def test_en50318_scenarios(speed):
    path = SCENARIOS / f"en50318_2002_{speed}.toml"
    sc = load_scenario(path)
    assert sc.path == path.resolve()
    assert sc.simulation == Simulation(speed_kmh=float(speed), macro_step_s=1.0e-3,
                                       f_cutoff_hz=60.0, duration_s=None, master="gauss-seidel")
    assert sc.speed_mps == pytest.approx(speed / 3.6)
    assert sc.catenary_file is None
    assert sc.pantographs == [Pantograph(name="P1", fmu="builtin", x0_m=0.0,
                                         params={"F_static": 120.0}, mapping=None)]
    assert sc.analysis == Analysis(start_m=240.0, end_m=360.0, lowpass_hz=20.0)
    assert sc.acceptance == Acceptance("EN 50318:2002")
    assert sc.output == Output(f"results/en50318_2002_{speed}")


def test_two_pantographs_scenario():
    sc = load_scenario(SCENARIOS / "two_pantographs_250.toml")
    assert sc.simulation.speed_kmh == 250.0
    assert sc.catenary_file is None
    assert [(p.name, p.x0_m, p.fmu, p.params) for p in sc.pantographs] == [
        ("leading", 200.0, "builtin", {"F_static": 120.0}),
        ("trailing", 0.0, "builtin", {"F_static": 120.0}),
    ]
    lead, trail = sc.pantographs
    assert lead.x0_m - trail.x0_m == 200.0
    assert sc.analysis == Analysis(240.0, 360.0, 20.0)
    assert sc.acceptance.standard is None
    assert sc.output.dir == "results/two_pantographs_250"
    # both traverse the window before the leading one leaves the built-in 0-600 m section
    t_end = (600.0 - lead.x0_m) / sc.speed_mps
    assert all(p.x0_m <= sc.analysis.start_m for p in sc.pantographs)
    assert trail.x0_m + sc.speed_mps * t_end >= sc.analysis.end_m
    check_against_catenary(sc, wave_speed_mps=121.7, section_start_m=0.0, section_end_m=600.0)


def test_defaults(tmp_path):
    path = write(tmp_path, MINIMAL, "my_case.toml")
    sc = load_scenario(path)
    assert isinstance(sc, Scenario)
    assert sc.simulation == Simulation(250.0)
    assert sc.simulation.macro_step_s == 0.5e-3 and sc.simulation.f_cutoff_hz == 60.0
    assert sc.simulation.duration_s is None and sc.simulation.master == "jacobi"
    assert sc.catenary_file is None
    assert sc.pantographs == [Pantograph("P1")]
    assert sc.pantographs[0].params == {} and sc.pantographs[0].mapping is None
    assert sc.analysis == Analysis(240.0, 360.0, 20.0)      # default (spans 5-6)
    assert sc.acceptance == Acceptance(None)
    assert sc.output == Output("results/my_case")           # relative to the cwd
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.simulation.speed_kmh = 1.0


def test_default_pantograph_names(tmp_path):
    text = "[simulation]\nspeed_kmh = 200\n[[pantograph]]\n[[pantograph]]\nx0_m = -50\n"
    sc = load_scenario(write(tmp_path, text))
    assert [p.name for p in sc.pantographs] == ["P1", "P2"]
    assert sc.simulation.speed_kmh == 200.0 and isinstance(sc.simulation.speed_kmh, float)


def test_catenary_builtin_keyword(tmp_path):
    sc = load_scenario(write(tmp_path, MINIMAL + '[catenary]\nfile = "builtin"\n'))
    assert sc.catenary_file is None


# --------------------------------------------------------------------------- relative paths

def test_relative_paths_resolve_against_scenario_dir(tmp_path, monkeypatch):
    sub = tmp_path / "cases"
    (sub / "data").mkdir(parents=True)
    (sub / "data" / "cat.toml").write_text("# catenary\n")
    (tmp_path / "third.fmu").write_bytes(b"PK")
    text = """\
[simulation]
speed_kmh = 250.0
[catenary]
file = "data/cat.toml"
[[pantograph]]
name = "own"
fmu = "../third.fmu"
[pantograph.mapping]
mode = "force_in"
force = "F_in"
displacement = "z_head"
position = "x_pos"
[pantograph.mapping.parameters]
mass = 7.5
n = 2
on = true
label = "a"
[analysis]
start_m = 100.0
end_m = 200.0
"""
    path = write(sub, text)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)       # the cwd must not matter for input paths
    sc = load_scenario(path)
    assert sc.catenary_file == str((sub / "data" / "cat.toml").resolve())
    assert Path(sc.catenary_file).is_absolute()
    p = sc.pantographs[0]
    assert p.fmu == str((tmp_path / "third.fmu").resolve())
    assert p.mapping == {"mode": "force_in", "force": "F_in", "displacement": "z_head",
                         "position": "x_pos", "speed": None, "x0": None,
                         "parameters": {"mass": 7.5, "n": 2, "on": True, "label": "a"}}
    assert sc.analysis == Analysis(100.0, 200.0, 20.0)


def test_relative_path_not_resolved_against_cwd(tmp_path, monkeypatch):
    (tmp_path / "cat.toml").write_text("# catenary in the cwd\n")
    sub = tmp_path / "sub"
    sub.mkdir()
    path = write(sub, MINIMAL + '[catenary]\nfile = "cat.toml"\n'
                 "[analysis]\nstart_m = 0.0\nend_m = 60.0\n")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InputError) as exc:
        load_scenario(path)
    assert "catenary.file" in str(exc.value) and str(sub / "cat.toml") in str(exc.value)


def test_displacement_in_mapping_and_fmu_without_mapping(tmp_path):
    (tmp_path / "p.fmu").write_bytes(b"PK")
    text = """\
[simulation]
speed_kmh = 250.0
[[pantograph]]
name = "A"
fmu = "p.fmu"
[pantograph.mapping]
mode = "displacement_in"
force = "F_out"
displacement = "w_in"
[[pantograph]]
name = "B"
fmu = "p.fmu"
[pantograph.params]
m1 = 8.0
"""
    sc = load_scenario(write(tmp_path, text))
    a, b = sc.pantographs
    assert a.mapping == {"mode": "displacement_in", "force": "F_out", "displacement": "w_in",
                         "position": None, "speed": None, "x0": None, "parameters": {}}
    assert not a.is_builtin
    assert b.mapping is None and b.params == {"m1": 8.0}


# --------------------------------------------------------------------------- bad input

def test_missing_file(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(InputError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert str(path) in msg and "not found" in msg and "\n" not in msg
    assert isinstance(exc.value, ValueError)


def test_toml_syntax_error(tmp_path):
    path = write(tmp_path, "[simulation]\nspeed_kmh = = 250\n")
    with pytest.raises(InputError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert msg.startswith(str(path) + ": TOML syntax error")
    assert "line 2" in msg and "\n" not in msg


def test_directory_instead_of_file(tmp_path):
    with pytest.raises(InputError) as exc:
        load_scenario(tmp_path)
    assert str(tmp_path) in str(exc.value)


def test_error_format():
    err = InputError.at("a.toml", "simulation.speed_kmh", -5.0, "must be > 0")
    assert str(err) == "a.toml: simulation.speed_kmh = -5.0: must be > 0"
    assert (err.file, err.key, err.value, err.reason) == ("a.toml", "simulation.speed_kmh",
                                                          -5.0, "must be > 0")
    assert str(InputError.at("a.toml", "x", "s", "r")) == 'a.toml: x = "s": r'
    assert str(InputError.at("a.toml", reason="gone")) == "a.toml: gone"
    assert str(InputError.at("a.toml", "k", reason="missing")) == "a.toml: k: missing"
    assert "\n" not in str(InputError.at("a.toml", "k", "two\nlines", "r"))


PANT = '[[pantograph]]\nname = "P1"\n'
SIM = "[simulation]\nspeed_kmh = 250.0\n"

# (id, scenario text, key expected in the message, value text expected in the message)
BAD = [
    # unknown tables / keys anywhere
    ("unknown-table", SIM + PANT + "[catenery]\nfile = 'x'\n", "catenery", "file"),
    ("unknown-sim-key", "[simulation]\nspeed_kmh = 250.0\nspeed = 3\n" + PANT,
     "simulation.speed", "3"),
    ("unknown-pant-key", SIM + PANT + "mas = 7.2\n", "[[pantograph]][1].mas", "7.2"),
    ("unknown-pant-key-2nd", SIM + PANT + '[[pantograph]]\nname = "P2"\nx0 = 5\n',
     "[[pantograph]][2].x0", "5"),
    ("unknown-param", SIM + PANT + "[pantograph.params]\nmass1 = 7.2\n",
     "[[pantograph]][1].params.mass1", "7.2"),
    ("unknown-analysis-key", SIM + PANT + "[analysis]\nstart = 1.0\n", "analysis.start", "1.0"),
    ("unknown-acceptance-key", SIM + PANT + "[acceptance]\nnorm = 'EN'\n",
     "acceptance.norm", '"EN"'),
    ("unknown-output-key", SIM + PANT + "[output]\ndirectory = 'r'\n",
     "output.directory", '"r"'),
    ("unknown-catenary-key", SIM + PANT + "[catenary]\npath = 'c.toml'\n",
     "catenary.path", '"c.toml"'),
    ("unknown-top-key", "title = 'x'\n" + SIM + PANT, "title", '"x"'),
    # wrong types
    ("speed-string", "[simulation]\nspeed_kmh = '250'\n" + PANT, "simulation.speed_kmh", '"250"'),
    ("speed-bool", "[simulation]\nspeed_kmh = true\n" + PANT, "simulation.speed_kmh", "true"),
    ("speed-missing", "[simulation]\nmacro_step_s = 0.001\n" + PANT, "simulation.speed_kmh", ""),
    ("simulation-missing", PANT, "simulation", ""),
    ("simulation-not-table", "simulation = 250\n" + PANT, "simulation", "250"),
    ("x0-string", SIM + PANT + "x0_m = 'zero'\n", "[[pantograph]][1].x0_m", '"zero"'),
    ("name-number", SIM + "[[pantograph]]\nname = 3\n", "[[pantograph]][1].name", "3"),
    ("name-bad-chars", SIM + "[[pantograph]]\nname = 'a b'\n", "[[pantograph]][1].name", '"a b"'),
    ("fmu-number", SIM + PANT + "fmu = 1\n", "[[pantograph]][1].fmu", "1"),
    ("params-not-table", SIM + PANT + "params = 3\n", "[[pantograph]][1].params", "3"),
    ("param-string", SIM + PANT + "[pantograph.params]\nm1 = 'heavy'\n",
     "[[pantograph]][1].params.m1", '"heavy"'),
    ("master-unknown", "[simulation]\nspeed_kmh = 250.0\nmaster = 'newton'\n" + PANT,
     "simulation.master", '"newton"'),
    ("contact-unknown", SIM + "contact = 'wire'\n" + PANT, "simulation.contact", '"wire"'),
    ("contact-stiffness-differs", SIM + "contact = 'catenary'\n" + PANT
     + '[[pantograph]]\nname = "P2"\n[pantograph.params]\ncontact_stiffness = 8e4\n',
     "[[pantograph]][2].params.contact_stiffness", "80000.0"),
    ("output-dir-number", SIM + PANT + "[output]\ndir = 5\n", "output.dir", "5"),
    ("standard-number", SIM + PANT + "[acceptance]\nstandard = 50318\n",
     "acceptance.standard", "50318"),
    # non-finite numbers
    ("speed-nan", "[simulation]\nspeed_kmh = nan\n" + PANT, "simulation.speed_kmh", "nan"),
    ("speed-inf", "[simulation]\nspeed_kmh = inf\n" + PANT, "simulation.speed_kmh", "inf"),
    ("x0-inf", SIM + PANT + "x0_m = -inf\n", "[[pantograph]][1].x0_m", "-inf"),
    ("analysis-nan", SIM + PANT + "[analysis]\nstart_m = nan\n", "analysis.start_m", "nan"),
    ("param-nan", SIM + PANT + "[pantograph.params]\nF_static = nan\n",
     "[[pantograph]][1].params.F_static", "nan"),
    # ranges
    ("speed-zero", "[simulation]\nspeed_kmh = 0\n" + PANT, "simulation.speed_kmh", "0"),
    ("speed-negative", "[simulation]\nspeed_kmh = -250.0\n" + PANT,
     "simulation.speed_kmh", "-250.0"),
    ("macro-step-zero", SIM + "macro_step_s = 0.0\n" + PANT, "simulation.macro_step_s", "0.0"),
    ("macro-step-negative", SIM + "macro_step_s = -1e-3\n" + PANT,
     "simulation.macro_step_s", "-0.001"),
    ("cutoff-zero", SIM + "f_cutoff_hz = 0\n" + PANT, "simulation.f_cutoff_hz", "0"),
    ("cutoff-negative", SIM + "f_cutoff_hz = -60.0\n" + PANT, "simulation.f_cutoff_hz", "-60.0"),
    ("duration-zero", SIM + "duration_s = 0.0\n" + PANT, "simulation.duration_s", "0.0"),
    ("duration-too-short", SIM + "duration_s = 1.0\n" + PANT, "simulation.duration_s", "1.0"),
    ("lowpass-zero", SIM + PANT + "[analysis]\nlowpass_hz = 0.0\n", "analysis.lowpass_hz", "0.0"),
    ("lowpass-negative", SIM + PANT + "[analysis]\nlowpass_hz = -20\n",
     "analysis.lowpass_hz", "-20"),
    ("lowpass-above-nyquist", SIM + PANT + "[analysis]\nlowpass_hz = 1000.0\n",
     "analysis.lowpass_hz", "1000.0"),
    ("end-before-start", SIM + PANT + "[analysis]\nstart_m = 300.0\nend_m = 250.0\n",
     "analysis.end_m", "250.0"),
    ("end-equals-start", SIM + PANT + "[analysis]\nstart_m = 300.0\nend_m = 300.0\n",
     "analysis.end_m", "300.0"),
    ("x0-after-window", SIM + PANT + "x0_m = 250.0\n", "[[pantograph]][1].x0_m", "250.0"),
    # pantograph count, names
    ("no-pantograph", SIM, "[[pantograph]]", "0"),
    ("empty-pantograph-array", "pantograph = []\n" + SIM, "[[pantograph]]", "0"),
    ("five-pantographs", SIM + "[[pantograph]]\n" * 5, "[[pantograph]]", "5"),
    ("pantograph-single-table", SIM + "[pantograph]\nname = 'P1'\n", "[[pantograph]]", "P1"),
    ("duplicate-names", SIM + PANT + PANT, "[[pantograph]][2].name", '"P1"'),
    # parameter overrides
    ("negative-mass", SIM + PANT + "[pantograph.params]\nm2 = -15.0\n",
     "[[pantograph]][1].params.m2", "-15.0"),
    ("zero-head-mass", SIM + PANT + "[pantograph.params]\nm1 = 0.0\n",
     "[[pantograph]][1].params.m1", "0.0"),
    ("negative-stiffness", SIM + PANT + "[pantograph.params]\nk1 = -4200\n",
     "[[pantograph]][1].params.k1", "-4200"),
    ("negative-damping", SIM + PANT + "[pantograph.params]\nc2 = -90.0\n",
     "[[pantograph]][1].params.c2", "-90.0"),
    ("negative-contact-stiffness", SIM + PANT + "[pantograph.params]\ncontact_stiffness = -5e4\n",
     "[[pantograph]][1].params.contact_stiffness", "-50000.0"),
    # mapping
    ("mapping-for-builtin", SIM + PANT + "[pantograph.mapping]\nmode = 'force_in'\n",
     "[[pantograph]][1].mapping", "force_in"),
    # acceptance
    ("unknown-standard", SIM + PANT + "[acceptance]\nstandard = 'EN 50318:2018'\n",
     "acceptance.standard", '"EN 50318:2018"'),
    ("standard-wrong-speed", "[simulation]\nspeed_kmh = 200.0\n" + PANT
     + "[acceptance]\nstandard = 'EN 50318:2002'\n", "simulation.speed_kmh", "200.0"),
    ("standard-two-pantographs", SIM + PANT + '[[pantograph]]\nname = "P2"\n'
     + "[acceptance]\nstandard = 'EN 50318:2002'\n", "acceptance.standard", '"EN 50318:2002"'),
    # paths
    ("fmu-missing", SIM + PANT + "fmu = 'missing.fmu'\n", "[[pantograph]][1].fmu",
     '"missing.fmu"'),
    ("catenary-missing", SIM + PANT + "[catenary]\nfile = 'no_such_catenary.toml'\n"
     "[analysis]\nstart_m = 0.0\nend_m = 60.0\n", "catenary.file", '"no_such_catenary.toml"'),
    ("catenary-empty", SIM + PANT + "[catenary]\nfile = ''\n", "catenary.file", '""'),
    ("catenary-not-table", "catenary = 'c.toml'\n" + SIM + PANT, "catenary", '"c.toml"'),
]


@pytest.mark.parametrize("text,key,value", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_input(tmp_path, text, key, value):
    path = write(tmp_path, text)
    with pytest.raises(InputError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(str(path) + ": ")
    assert key in msg
    assert exc.value.key == key
    if value:
        assert f"{key} = " in msg
        assert value in msg.split(f"{key} = ", 1)[1]


# third-party FMU mapping errors (need an existing FMU file next to the scenario)
MAP_HEAD = SIM + '[[pantograph]]\nname = "T"\nfmu = "third.fmu"\n'
MAP_OK = "[pantograph.mapping]\nmode = 'force_in'\nforce = 'F'\ndisplacement = 'z'\n"
BAD_MAPPING = [
    ("mode-missing", "[pantograph.mapping]\nforce = 'F'\ndisplacement = 'z'\n",
     "[[pantograph]][1].mapping.mode", ""),
    ("mode-unknown", "[pantograph.mapping]\nmode = 'velocity_in'\nforce = 'F'\n"
     "displacement = 'z'\n", "[[pantograph]][1].mapping.mode", '"velocity_in"'),
    ("force-missing", "[pantograph.mapping]\nmode = 'force_in'\ndisplacement = 'z'\n",
     "[[pantograph]][1].mapping.force", ""),
    ("displacement-missing", "[pantograph.mapping]\nmode = 'displacement_in'\nforce = 'F'\n",
     "[[pantograph]][1].mapping.displacement", ""),
    ("force-empty", "[pantograph.mapping]\nmode = 'force_in'\nforce = ''\ndisplacement = 'z'\n",
     "[[pantograph]][1].mapping.force", '""'),
    ("displacement-number", "[pantograph.mapping]\nmode = 'force_in'\nforce = 'F'\n"
     "displacement = 3\n", "[[pantograph]][1].mapping.displacement", "3"),
    ("same-variable", "[pantograph.mapping]\nmode = 'force_in'\nforce = 'F'\n"
     "displacement = 'F'\n", "[[pantograph]][1].mapping.displacement", '"F"'),
    ("position-number", MAP_OK + "position = 1.5\n", "[[pantograph]][1].mapping.position", "1.5"),
    ("unknown-mapping-key", MAP_OK + "velocity = 'v'\n", "[[pantograph]][1].mapping.velocity",
     '"v"'),
    ("parameters-not-table", MAP_OK + "parameters = 3\n",
     "[[pantograph]][1].mapping.parameters", "3"),
    ("parameter-nan", MAP_OK + "[pantograph.mapping.parameters]\nmass = nan\n",
     "[[pantograph]][1].mapping.parameters.mass", "nan"),
    ("parameter-array", MAP_OK + "[pantograph.mapping.parameters]\nmass = [1, 2]\n",
     "[[pantograph]][1].mapping.parameters.mass", "[1, 2]"),
    ("params-with-mapping", "[pantograph.params]\nm1 = 7.0\n" + MAP_OK,
     "[[pantograph]][1].params", "m1 = 7.0"),
    ("mapping-not-table", "mapping = 'force_in'\n", "[[pantograph]][1].mapping", '"force_in"'),
]


@pytest.mark.parametrize("tail,key,value", [b[1:] for b in BAD_MAPPING],
                         ids=[b[0] for b in BAD_MAPPING])
def test_bad_mapping(tmp_path, tail, key, value):
    (tmp_path / "third.fmu").write_bytes(b"PK")
    path = write(tmp_path, MAP_HEAD + tail)
    with pytest.raises(InputError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(str(path) + ": ")
    assert exc.value.key == key
    if value:
        assert value in msg.split(f"{key} = ", 1)[1]


def test_analysis_required_with_catenary_file(tmp_path):
    (tmp_path / "cat.toml").write_text("# catenary\n")
    path = write(tmp_path, MINIMAL + '[catenary]\nfile = "cat.toml"\n')
    with pytest.raises(InputError) as exc:
        load_scenario(path)
    assert exc.value.key == "analysis.start_m" and str(path) in str(exc.value)


def test_output_dir_is_a_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "taken").write_text("x")
    path = write(tmp_path, MINIMAL + '[output]\ndir = "taken"\n')
    with pytest.raises(InputError) as exc:
        load_scenario(path)
    assert exc.value.key == "output.dir" and '"taken"' in str(exc.value)


@pytest.mark.parametrize("kwargs,key,value", [
    (dict(wave_speed_mps=60.0, section_start_m=0.0, section_end_m=600.0),
     "simulation.speed_kmh", "250.0"),
    (dict(wave_speed_mps=121.7, section_start_m=250.0, section_end_m=600.0),
     "analysis.start_m", "240.0"),
    (dict(wave_speed_mps=121.7, section_start_m=0.0, section_end_m=300.0),
     "analysis.end_m", "360.0"),
])
def test_check_against_catenary(kwargs, key, value):
    path = SCENARIOS / "en50318_2002_250.toml"
    sc = load_scenario(path)
    with pytest.raises(InputError) as exc:
        check_against_catenary(sc, **kwargs)
    assert str(exc.value).startswith(str(path.resolve()) + f": {key} = {value}: ")


def test_check_against_catenary_x0_outside(tmp_path):
    path = write(tmp_path, SIM + PANT + "x0_m = -10.0\n")
    sc = load_scenario(path)
    with pytest.raises(InputError) as exc:
        check_against_catenary(sc, wave_speed_mps=121.7, section_start_m=0.0,
                               section_end_m=600.0)
    assert exc.value.key == "[[pantograph]][1].x0_m"


def test_catenary_side_contact_needs_a_head_height(tmp_path):
    """contact = "catenary": a displacement_in FMU (it computes the force itself) is refused,
    naming its mode; a force_in one is accepted."""
    (tmp_path / "third.fmu").write_bytes(b"PK")
    head = SIM + "contact = 'catenary'\n" + '[[pantograph]]\nname = "T"\nfmu = "third.fmu"\n'
    path = write(tmp_path, head + "[pantograph.mapping]\nmode = 'displacement_in'\n"
                 "force = 'F'\ndisplacement = 'w'\n")
    with pytest.raises(InputError) as exc:
        load_scenario(path)
    assert exc.value.key == "[[pantograph]][1].mapping.mode" and "\n" not in str(exc.value)
    assert load_scenario(write(tmp_path, head + MAP_OK)).simulation.contact == "catenary"

