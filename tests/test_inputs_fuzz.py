"""Property-based tests (Hypothesis) of every data-file reader and writer: scenario, catenary,
line, study, profile CSV, the TOML writer and the SSP export round trip.

Property of a reader: any file gives a result, or the reader's documented error class with a
one-line message starting with the path of the file at fault -- never another exception, and
within the deadline. The inputs are valid documents mutated at random (values of every TOML type
set at any depth, keys added and removed, NaN, inf, 1e308, integers beyond the float range) and
raw text edits. The default profile ("modalcat") is derandomised and small enough for the
default run; HYPOTHESIS_PROFILE=modalcat-slow runs many more random examples.
"""
from __future__ import annotations

import copy
import datetime as dt
import os
import tempfile
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from conftest import ROOT, short_catenary_dict, write_toml
from cosim.errors import InputError
from cosim.inputs.scenario import Scenario, load_scenario
from cosim.inputs.tomlwrite import toml_dumps
from cosim.run.checks import check_scenario
from cosim.study.variants import Study, load_study
from fmu_catenary import Catenary, CatenaryInputError, load_catenary
from fmu_catenary.line import Line, load_description
from fmu_pantograph import PantographInputError, PantographParams, load_pantograph

_COMMON = dict(database=None, suppress_health_check=[HealthCheck.too_slow,
                                                     HealthCheck.data_too_large])
settings.register_profile("modalcat", max_examples=100, derandomize=True, **_COMMON)
settings.register_profile("modalcat-slow", max_examples=600, **_COMMON)
_PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "modalcat")
_BASE = settings.get_profile(_PROFILE if _PROFILE.startswith("modalcat") else "modalcat")


def fuzz(deadline_s: float, examples: int | None = None):
    """The profile's settings with a deadline [s] per example (and fewer examples for the
    expensive properties in the default profile)."""
    n = _BASE.max_examples if examples is None or _PROFILE == "modalcat-slow" else examples
    return settings(_BASE, deadline=dt.timedelta(seconds=deadline_s), max_examples=n)


# --------------------------------------------------------------------------- strategies

# markers for what toml_dumps does not write (tomllib reads them): replaced in the text
_NAN, _INF, _NINF, _DATE = "@@nan@@", "@@inf@@", "@@-inf@@", "@@date@@"
_LITERALS = {f'"{_NAN}"': "nan", f'"{_INF}"': "inf", f'"{_NINF}"': "-inf",
             f'"{_DATE}"': "1979-05-27T07:32:00Z"}

_plausible = st.one_of(st.floats(0.0, 1e3), st.integers(0, 100))    # most edits stay readable
scalars = st.one_of(
    _plausible, _plausible, _plausible,
    st.booleans(),
    st.integers(-5, 5), st.integers(-2**70, 2**70),
    st.sampled_from([10**400, -10**400, 0, 1, 2**63]),
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from([1e308, -1e308, 5e-324, 0.0, -0.0, 1e-300]),
    st.sampled_from([_NAN, _INF, _NINF, _DATE]),
    st.text(max_size=12),
    st.sampled_from(["builtin", "", "grid", "one-at-a-time", "jacobi", "catenary", "~nobody/x",
                     "/dev/zero", "a\x00b", "x" * 5000, "EN 50318:2002", "TSI ENE AC"]),
)


def _containers(children):
    return st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=3)


values = st.recursive(scalars, _containers, max_leaves=8)


def _keys(vocabulary):
    return st.one_of(st.sampled_from(vocabulary), st.text(max_size=8))


def _paths(doc, prefix=()):
    """Every (container, key) of a parsed document."""
    items = doc.items() if isinstance(doc, dict) else enumerate(doc)
    for k, v in items:
        yield doc, k
        if isinstance(v, (dict, list)):
            yield from _paths(v, prefix + (k,))


def mutate(data, doc, vocabulary, n_max=3):
    """``doc`` with 1..n_max random edits: a number changed, a value replaced (any type, at any
    depth), a key removed, a key added."""
    doc = copy.deepcopy(doc)
    for _ in range(data.draw(st.integers(1, n_max), label="edits")):
        places = list(_paths(doc))
        action = data.draw(st.sampled_from(["tweak", "tweak", "set", "set", "del", "add"]),
                           label="action")
        leaves = [(c, k) for c, k in places if not isinstance(c[k], (dict, list))]
        if action == "tweak" and leaves:       # a number changed, the document kept readable
            container, key = data.draw(st.sampled_from(leaves), label="leaf")
            container[key] = data.draw(_plausible, label="number")
            continue
        if not places:
            action = "add"
        if action == "add":
            tables = [doc] + [c[k] for c, k in places if isinstance(c[k], dict)]
            table = data.draw(st.sampled_from(tables), label="table")
            table[data.draw(_keys(vocabulary), label="key")] = data.draw(values, label="value")
            continue
        container, key = data.draw(st.sampled_from(places), label="place")
        if action == "del":
            del container[key]
        else:
            container[key] = data.draw(values, label="value")
    return doc


def toml_text(doc) -> str:
    text = toml_dumps(doc)
    for marker, literal in _LITERALS.items():
        text = text.replace(marker, literal)
    return text


def edit_text(data, text: str) -> str:
    """Random character-level edits of a text (insertions, deletions)."""
    for _ in range(data.draw(st.integers(1, 3), label="text edits")):
        i = data.draw(st.integers(0, len(text)), label="at")
        j = data.draw(st.integers(i, min(len(text), i + 8)), label="to")
        text = text[:i] + data.draw(st.text(max_size=6), label="insert") + text[j:]
    return text


def outcome(read, bad, path: Path, folder: Path):
    """``read(path)``, or None after checking the error is ``bad`` with one line naming a file
    of ``folder`` first."""
    try:
        result = read(path)
    except bad as exc:
        msg = str(exc)
        assert "\n" not in msg and "Traceback" not in msg, msg
        assert msg.startswith(str(folder)), msg
        event("refused")                # --hypothesis-show-statistics: how many of each
        return None
    event("accepted")
    return result


# --------------------------------------------------------------------------- documents

CATENARY = short_catenary_dict(3)
CATENARY_KEYS = sorted({k for t in CATENARY.values() for k in t} | set(CATENARY) | {"stitch_wire"})
SCENARIO = {"simulation": {"speed_kmh": 250.0, "macro_step_s": 1e-3, "duration_s": 1.8},
            "catenary": {"file": "cat.toml"},
            "pantograph": [{"name": "P1", "x0_m": 0.0, "params": {"F_static": 120.0}}],
            "analysis": {"start_m": 60.0, "end_m": 100.0, "lowpass_hz": 20.0},
            "acceptance": {"standard": "TSI ENE AC"}, "output": {"dir": "out"}}
SCENARIO_KEYS = ["simulation", "catenary", "pantograph", "analysis", "acceptance", "output",
                 "speed_kmh", "macro_step_s", "f_cutoff_hz", "duration_s", "master", "contact",
                 "file", "name", "fmu", "x0_m", "params", "mapping", "start_m", "end_m",
                 "lowpass_hz", "standard", "dir", "F_static", "m1", "k1", "contact_stiffness",
                 "mode", "force", "displacement", "parameters"]
LINE = tomllib.loads((ROOT / "scenarios" / "lines" / "three_sections.toml").read_text())
LINE["tension_section"][1] = {"name": "B", "catenary": short_catenary_dict(20), "start_m": 1020.0}
LINE_KEYS = ["tension_section", "overlap", "name", "file", "catenary", "start_m", "n_spans",
             "sections", "spans", "rise_out_mm", "rise_in_mm"] + CATENARY_KEYS
STUDY = {"study": {"scenario": "base.toml", "mode": "grid", "monolithic": False},
         "vary": [{"key": "simulation.speed_kmh", "values": [200.0, 250.0]},
                  {"key": ["catenary.droppers.stiffness_N_per_m"], "values": [5000.0]}],
         "monte_carlo": {"samples": 2, "seed": 1, "height_sigma_mm": 5.0},
         "output": {"dir": "out"}}
STUDY_KEYS = ["study", "acceptance", "vary", "monte_carlo", "output", "scenario", "mode",
              "monolithic", "name", "key", "values", "start", "stop", "step", "samples", "seed",
              "height_sigma_mm", "height_profile_csv", "dir", "standard",
              "simulation.speed_kmh", "pantograph.params.F_static", "pantograph.1.x0_m",
              "catenary.section.span_length_m", "catenary.droppers.positions_m"]
PANTOGRAPH = tomllib.loads(Path(__import__("fmu_pantograph").BUILTIN_PANTOGRAPH).read_text())


def _folder():
    return tempfile.TemporaryDirectory(prefix="modalcat-fuzz-")


def _study_folder(d: Path) -> None:
    write_toml(d / "cat.toml", CATENARY)
    (d / "base.toml").write_text(toml_dumps({k: v for k, v in SCENARIO.items() if k != "acceptance"}))


# --------------------------------------------------------------------------- readers

def _scenario_and_checks(path):
    scenario = load_scenario(path)
    check_scenario(scenario)        # the checks before the run that need the catenary
    return scenario


def _study(path):
    return load_study(path, out_dir=path.parent / "out")


# (file name, valid document, keys for the mutations, reader, its error class, its result)
_READERS = [
    ("cat.toml", CATENARY, CATENARY_KEYS, load_catenary, CatenaryInputError, Catenary),
    ("p.toml", PANTOGRAPH, list(PANTOGRAPH["pantograph"]), load_pantograph, PantographInputError,
     PantographParams),
    ("line.toml", LINE, LINE_KEYS, load_description, CatenaryInputError, (Line, Catenary)),
    ("s.toml", SCENARIO, SCENARIO_KEYS, _scenario_and_checks, InputError, Scenario),
    ("study.toml", STUDY, STUDY_KEYS, _study, InputError, Study),
]
_IDS = [r[0] for r in _READERS]


@pytest.mark.parametrize("name, doc, keys, read, bad, result", _READERS, ids=_IDS)
@fuzz(10.0)
@given(data=st.data())
def test_mutated_documents(name, doc, keys, read, bad, result, data):
    with _folder() as tmp:
        d = Path(tmp)
        _study_folder(d)
        (d / name).write_text(toml_text(mutate(data, doc, keys)))
        out = outcome(read, bad, d / name, d)
        assert out is None or isinstance(out, result)
        assert not (d / "out").exists()          # reading writes nothing
        if isinstance(out, Study):
            assert 1 <= len(out.variants) <= 100_000


_CELLS = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                   st.integers(-10**6, 10**6).map(str), st.text(max_size=5),
                   st.sampled_from(["", "x_m", "#", " 1e3 ", "1_0", "nan"]))
_CSV_ROWS = st.lists(st.lists(_CELLS, min_size=0, max_size=4).map(",".join), max_size=12)


@fuzz(5.0, examples=30)
@given(_CSV_ROWS, st.sampled_from(["\n", "\r\n"]))
def test_profile_csv_reader(rows, newline):
    with _folder() as tmp:
        d = Path(tmp)
        _study_folder(d)
        (d / "p.csv").write_text("x_m,height_mm\n0,0\n" + newline.join(rows) + "\n200,1\n")
        (d / "study.toml").write_text('[study]\nscenario = "base.toml"\n'
                                      '[monte_carlo]\nheight_profile_csv = "p.csv"\n')
        study = outcome(_study, InputError, d / "study.toml", d)
        if study is not None:           # the profile lies within +-0.5 m at every dropper
            offsets = tomllib.loads(study.variants[0].catenary_toml)["droppers"]["height_offsets_m"]
            assert len(offsets) == 27 and all(abs(h) <= 0.5 for h in offsets)


@pytest.mark.parametrize("name, doc, keys, read, bad, result", _READERS, ids=_IDS)
@fuzz(5.0, examples=30)
@given(data=st.data())
def test_raw_text_and_bytes(name, doc, keys, read, bad, result, data):
    """Character edits of a valid file, and arbitrary bytes (any encoding, any syntax)."""
    with _folder() as tmp:
        d = Path(tmp)
        _study_folder(d)
        if data.draw(st.booleans(), label="bytes"):
            (d / name).write_bytes(data.draw(st.binary(max_size=200), label="bytes"))
        else:
            (d / name).write_text(edit_text(data, toml_dumps(doc)), encoding="utf-8",
                                  errors="surrogatepass")
        outcome(read, bad, d / name, d)


# --------------------------------------------------------------------------- writers

_toml_scalars = st.one_of(st.booleans(), st.integers(-2**63, 2**63 - 1),
                          st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=10))


def _tables(tables):
    """Tables holding scalars, tables, arrays of tables and arrays of scalars."""
    items = st.one_of(_toml_scalars, tables, st.lists(tables, max_size=3),
                      st.lists(_toml_scalars, max_size=3))
    return st.dictionaries(st.text(max_size=6), items, max_size=4)


_toml_docs = st.recursive(st.dictionaries(st.text(max_size=6), _toml_scalars, max_size=4),
                          _tables, max_leaves=12)


@fuzz(1.0)
@given(_toml_docs)
def test_toml_writer_round_trips(doc):
    """What the study writes for its variants and the SSP export for a line file reads back
    equal: any keys (quoted where not bare), any text, floats exactly (repr)."""
    assert tomllib.loads(toml_dumps(doc)) == doc


@pytest.fixture(scope="module")
def fmus():
    from cosim.fmus.build import cached_fmus
    return cached_fmus()


_NAMES = st.from_regex(r"[A-Za-z0-9_][A-Za-z0-9_.\-]{0,8}", fullmatch=True)


@fuzz(30.0, examples=6)
@given(speed=st.floats(50.0, 400.0), x0=st.floats(0.0, 200.0), h=st.floats(1e-4, 2e-3),
       f_cutoff=st.floats(5.0, 20.0), master=st.sampled_from(["jacobi", "gauss-seidel"]),
       params=st.fixed_dictionaries({}, optional={"F_static": st.floats(60.0, 200.0),
                                                  "m1": st.floats(2.0, 20.0),
                                                  "k1": st.floats(1e3, 1e5),
                                                  "contact_stiffness": st.floats(1e4, 2e5)}),
       names=st.lists(_NAMES, min_size=1, max_size=2, unique=True))
def test_ssp_export_reads_back_the_scenario_parameters(fmus, speed, x0, h, f_cutoff, master,
                                                       params, names):
    """Export then read back: every parameter the scenario sets is in the package, exactly."""
    from cosim.ssp.export import export_ssp, jacobi_step
    from cosim.ssp.runners import read_ssd_parameters
    assume(not {n.lower() for n in names} & {"catenary"})
    with _folder() as tmp:
        d = Path(tmp)
        doc = {"simulation": {"speed_kmh": speed, "macro_step_s": h, "f_cutoff_hz": f_cutoff,
                              "master": master},
               "pantograph": [{"name": n, "x0_m": x0, "params": params} for n in names]}
        (d / "s.toml").write_text(toml_dumps(doc))
        scenario = load_scenario(d / "s.toml")
        out = export_ssp(scenario, d / "x.ssp", fmus)
        info = read_ssd_parameters(out)
        assert info["step"] == jacobi_step(scenario)[0]
        cat = info["components"]["catenary"]["parameters"]
        assert cat["f_cutoff_hz"] == f_cutoff and cat["n_pantographs"] == len(names)
        assert set(info["components"]) == {"catenary", *names}
        for n in names:
            p = info["components"][n]["parameters"]
            assert p["speed_kmh"] == speed and p["x0"] == x0 and p["internal_contact"] is True
            assert {k: p[k] for k in params} == params
