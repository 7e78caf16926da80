"""Both FMUs under abuse through fmpy (issue 13, FMU rows): nothing crashes the host, every
refusal is an error status with the FMU's own message, and a refused call leaves the state as it
was.  Each case runs in a child process (a crash must not take pytest with it) that prints one
JSON line; the parent asserts the facts.

A refused call returns fmi2Error (pythonfmu 0.7.0's binary answers every Python exception with
fmi2Fatal; the FMUs' native loader turns that into fmi2Error after the FMU logged its refusal),
a refused step fmi2Discard (fmpy raises for both); the FMU logs the reason with status error first
and stays usable, which the cases check by carrying on with the same instance.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from conftest import short_catenary_dict, write_toml
from cosim.fmus.build import cached_fmus

ROOT = Path(__file__).resolve().parents[1]

#: child prelude: FMUS[name] (test_fmi_slave.Fmu), start(name, **params) -> an initialised
#: test_fmi_slave.Slave, errors(slave) -> its messages of status error, refused(f, *args) -> fmpy's
#: message if the call failed, else None
_PRELUDE = r"""
import ctypes, gc, json, sys
ARGS = json.loads(sys.argv[1])
sys.path.insert(0, ARGS["tests"])
from fmpy.fmi1 import FMICallException
from test_fmi_slave import Fmu, Slave
FMUS = {name: Fmu(path) for name, path in ARGS["fmus"].items()}

def start(name, **params):
    return Slave(FMUS[name], name, params).init()

def errors(slave):
    return [m for s, m in slave.messages if s == 3]

def refused(f, *args):
    try:
        f(*args)
    except FMICallException as exc:
        return str(exc)
    return None

OUT = {}
"""

_EPILOGUE = "\nprint(json.dumps(OUT))\n"


@pytest.fixture(scope="module")
def fmus():
    return {name: str(path) for name, path in cached_fmus().items()}


@pytest.fixture(scope="module")
def short_cat(tmp_path_factory):
    return str(write_toml(tmp_path_factory.mktemp("cat") / "short.toml", short_catenary_dict(3)))


def run_child(code: str, fmus: dict, env: dict | None = None, timeout: float = 300, **args):
    """Run the prelude + code in a child Python; return (returncode, OUT dict or None, stderr)."""
    full_env = dict(os.environ, **(env or {}))
    full_env["PYTHONPATH"] = os.pathsep.join([str(ROOT), full_env.get("PYTHONPATH", "")])
    proc = subprocess.run([sys.executable, "-c", _PRELUDE + textwrap.dedent(code) + _EPILOGUE,
                           json.dumps({"fmus": fmus, "tests": str(ROOT / "tests"), **args})], capture_output=True, text=True,
                          timeout=timeout, env=full_env, cwd=str(ROOT))
    lines = proc.stdout.strip().splitlines()
    out = json.loads(lines[-1]) if proc.returncode == 0 and lines else None
    return proc.returncode, out, proc.stderr[-3000:]


# --------------------------------------------------------------------------- row 1: unpack path

def test_unpack_path_with_non_ascii_percent_and_hash(tmp_path, fmus):
    """TMPDIR under 'ñandú %20 #x': cosim.engine.fmu_slave unpacks under a plain path instead (pythonfmu 0.7's
    binary decodes only %20 of the resource URI and crashed at fmi2Instantiate before); both
    FMUs instantiate, initialise and step in the child."""
    from cosim.engine.fmu_slave import uri_safe
    bad = tmp_path / "ñandú %20 #x"
    bad.mkdir()
    assert not uri_safe(bad) and uri_safe(tmp_path)
    code = """
        import tempfile
        from cosim.engine.fmu_slave import FmuSlave, uri_safe
        OUT["tmp"] = tempfile.gettempdir()
        for name in ("ModalCatenary", "LumpedPantograph"):
            s = FmuSlave(ARGS["fmus"][name], name)
            OUT[name] = {"dir": s.unzip_dir, "safe": uri_safe(s.unzip_dir)}
            if name == "ModalCatenary":
                s.set("catenary_file", ARGS["cat"])
                s.set("f_cutoff_hz", 20.0)
            s.setup_experiment(0.0)
            s.enter_initialization_mode()
            s.exit_initialization_mode()
            s.do_step(0.0, 1e-3)
            s.close()
    """
    rc, out, err = run_child(code, fmus, env={"TMPDIR": str(bad)}, cat=str(_short(tmp_path)))
    assert rc == 0, err
    assert out["tmp"] == str(bad)
    for name in ("ModalCatenary", "LumpedPantograph"):
        assert out[name]["safe"] and not out[name]["dir"].startswith(str(bad)), out[name]


def _short(tmp_path: Path) -> Path:
    return write_toml(tmp_path / "short.toml", short_catenary_dict(3))


# --------------------------------------------------------------------------- row 2: bad state, bad string

def test_garbage_state_and_invalid_utf8_are_errors_every_time(fmus, short_cat):
    """fmi2DeSerializeFMUstate with garbage, three times on each FMU, and fmi2SetString with
    invalid UTF-8, three times on the catenary: an error status and a logged message naming the
    call every time (the host segfaulted on the second call before); the instance goes on: a
    real state round trip restores the wire exactly and the string parameter still takes a
    valid value."""
    code = """
        for name, params in (("ModalCatenary", {"catenary_file": ARGS["cat"], "f_cutoff_hz": 20.0}),
                             ("LumpedPantograph", {"w_wire": 0.0})):
            a = start(name, **params)
            refusals = [refused(a.s.deSerializeFMUstate, b"garbage\\xff{") for _ in range(3)]
            refusals.append(refused(a.s.deSerializeFMUstate, b'{"x": 1}'))
            out_name = "w_1" if name == "ModalCatenary" else "y_head"
            if name == "ModalCatenary":
                a.set(F_1=100.0)
            else:
                a.set(w_wire=0.02)
            a.step()
            blob = a.s.serializeFMUstate(a.s.getFMUstate())
            saved = a.get(out_name)
            a.step(); a.step()
            moved = a.get(out_name)
            a.s.setFMUstate(a.s.deSerializeFMUstate(blob))
            OUT[name] = {"refusals": refusals, "errors": errors(a), "saved": saved,
                         "moved": moved, "restored": a.get(out_name)}
        c = Slave(FMUS["ModalCatenary"], "c")
        bad = (ctypes.c_char_p * 1)(b"\\xff\\xfe not UTF-8")
        vr = (ctypes.c_uint * 1)(c.fmu.vars["catenary_file"].valueReference)
        status = [refused(c.s.fmi2SetString, c.s.component, vr, 1, bad) for _ in range(3)]
        c.set(catenary_file=ARGS["cat"], f_cutoff_hz=20.0)
        c.init()
        OUT["string"] = {"status": status, "errors": errors(c), "n": c.get("n_modes_contact")[0]}
    """
    rc, out, err = run_child(code, fmus, cat=short_cat)
    assert rc == 0, err
    for name in ("ModalCatenary", "LumpedPantograph"):
        o = out[name]
        assert all(r is not None and "fmi2DeSerializeFMUstate" in r for r in o["refusals"]), o
        logged = [m for m in o["errors"] if m.startswith("fmi2DeSerializeFMUstate")]
        assert len(logged) == 4 and all(f"serialized {name} state" in m for m in logged), logged
        assert o["moved"] != o["saved"] and o["restored"] == o["saved"]
    s = out["string"]
    assert all(st is not None and "fmi2SetString" in st for st in s["status"]), s
    logged = [m for m in s["errors"] if "not valid UTF-8" in m]
    assert len(logged) == 3 and all("valueReference" in m for m in logged), s["errors"]
    assert s["n"] > 0       # the valid catenary file was taken afterwards


# --------------------------------------------------------------------------- row 8: state machine

def test_fmi_state_machine(fmus, short_cat):
    """After initialisation a fixed parameter cannot be set (error, value and result unchanged),
    neither setupExperiment nor enterInitializationMode can be called again (the wire is not
    reset), and n_pantographs = 0 is refused at exit with a message naming it, not a TypeError."""
    code = """
        c = start("ModalCatenary", catenary_file=ARGS["cat"], f_cutoff_hz=20.0)
        twin = start("ModalCatenary", catenary_file=ARGS["cat"], f_cutoff_hz=20.0)
        for s in (c, twin):
            s.set(x_1=30.0, F_1=150.0); s.step()
        r = {}
        for name, value in (("n_pantographs", 2), ("f_cutoff_hz", 30.0), ("catenary_file", "")):
            r[name] = refused(lambda: c.set(**{name: value}))
        r["setup"] = refused(c.s.setupExperiment, None, 0.0)
        r["enter"] = refused(c.s.enterInitializationMode)
        r["exit"] = refused(c.s.exitInitializationMode)
        kept = [c.get("n_pantographs"), c.get("f_cutoff_hz")]
        for s in (c, twin):
            s.step()
        OUT["cat"] = {"r": r, "kept": kept, "w": c.get("w_1"), "w_twin": twin.get("w_1"),
                      "errors": errors(c)}
        p = start("LumpedPantograph", internal_contact=True)
        OUT["pan"] = {"r": refused(lambda: p.set(m1=1.0)), "m1": p.get("m1"),
                      "errors": errors(p)}
        z = Slave(FMUS["ModalCatenary"], "z", {"n_pantographs": 0})
        OUT["zero"] = {"r": refused(z.s.exitInitializationMode), "errors": errors(z)}
    """
    rc, out, err = run_child(code, fmus, cat=short_cat)
    assert rc == 0, err
    cat = out["cat"]
    assert all(v is not None for v in cat["r"].values()), cat["r"]
    for name in ("n_pantographs", "f_cutoff_hz", "catenary_file"):
        assert any(m.startswith("set_") and f"{name} is a fixed parameter" in m
                   for m in cat["errors"]), (name, cat["errors"])
    for call in ("fmi2SetupExperiment", "fmi2EnterInitializationMode",
                 "fmi2ExitInitializationMode"):
        assert any(m.startswith(f"{call} called with the instance initialized")
                   for m in cat["errors"]), (call, cat["errors"])
    assert cat["kept"] == [[1], [20.0]]
    assert cat["w"] == cat["w_twin"]            # nothing was reset or rebuilt
    assert out["pan"]["r"] is not None and out["pan"]["m1"] == [7.2]
    assert any("m1 is a fixed parameter" in m for m in out["pan"]["errors"])
    zero = out["zero"]
    assert zero["r"] is not None
    assert zero["errors"] == ["parameter n_pantographs = 0: must be an integer 1-4"]


# --------------------------------------------------------------------------- row 9: no leak

def test_instantiate_free_cycles_do_not_leak(fmus, short_cat):
    """1000 instantiate/free cycles of each FMU in one process grow RSS by < 5 MB (about 40 kB
    a cycle before: pythonfmu executed the whole slave module again for every instance and kept
    its classes), whether each cycle is a new fmpy FMU2Slave or a bare fmi2Instantiate /
    fmi2FreeInstance pair; and fmi2FreeInstance frees the instance at once, without the garbage
    collector: 10 cycles that build the catenary model (3 spans, 60 Hz: 27 MB), collector off,
    grow RSS by less than 3 models (measured: 1.5 MB; 10 models before)."""
    code = """
        import pathlib
        from fmpy.fmi2 import fmi2CoSimulation
        def rss():
            with open("/proc/self/statm") as fh:
                return int(fh.read().split()[1]) * 4096
        def cycles(name, n, **params):
            for _ in range(n):
                i = Slave(FMUS[name], name, params)
                if params:
                    i.init()
                i.free()
        def bare_cycles(inst, n):
            uri = pathlib.Path(inst.fmu.dir, "resources").as_uri().encode()
            for _ in range(n):
                c = inst.s.fmi2Instantiate(b"a", fmi2CoSimulation, inst.fmu.md.guid.encode(), uri,
                                           ctypes.byref(inst.s.callbacks), 0, 0)
                inst.s.fmi2FreeInstance(c)
        for name in ("ModalCatenary", "LumpedPantograph"):
            cycles(name, 20)
            r0 = rss(); cycles(name, 1000); r1 = rss()
            one = Slave(FMUS[name], name)
            bare_cycles(one, 20)
            r2 = rss(); bare_cycles(one, 1000); r3 = rss()
            OUT[name] = [r1 - r0, r3 - r2]
        from fmu_catenary import CatenaryModel, load_catenary
        gc.collect()
        r2 = rss(); m = CatenaryModel(load_catenary(ARGS["cat"]), 60.0, 1); r3 = rss()
        del m
        params = {"catenary_file": ARGS["cat"], "f_cutoff_hz": 60.0}
        cycles("ModalCatenary", 2, **params)
        gc.collect(); gc.disable()
        r0 = rss(); cycles("ModalCatenary", 10, **params); r1 = rss()
        OUT["model"] = [r1 - r0, r3 - r2]
    """
    rc, out, err = run_child(code, fmus, cat=short_cat, timeout=600)
    assert rc == 0, err
    for name in ("ModalCatenary", "LumpedPantograph"):
        assert max(out[name]) < 5e6, (name, out[name])
    grown, model_bytes = out["model"]
    assert model_bytes > 1e6 and grown < 3 * model_bytes, out["model"]


# --------------------------------------------------------------------------- row 10: absurd inputs

def test_absurd_inputs_refused_state_unchanged(fmus, short_cat):
    """|F_1| = 1e9 N or 1e300 N on the catenary, F_contact_in = 1e12 N or w_wire = 1e3 m on the
    pantograph: the step is refused (error status, message naming the input and its bound) and
    the state is unchanged: the next good step gives bit for bit what a twin that never saw the
    bad value gives (before: status OK, 116 m uplift, garbage for the rest of the run). At
    exitInitializationMode the catenary refuses such a force too."""
    code = """
        c = start("ModalCatenary", catenary_file=ARGS["cat"], f_cutoff_hz=20.0)
        twin = start("ModalCatenary", catenary_file=ARGS["cat"], f_cutoff_hz=20.0)
        r = []
        for F in (1e9, -1e300, 1.0001e4):
            c.set(x_1=30.0, F_1=F)
            r.append(refused(c.s.doStep, c.t, 1e-3))
        for s in (c, twin):
            s.set(x_1=30.0, F_1=120.0); s.step()
        OUT["cat"] = {"r": r, "w": c.get("w_1"), "w_twin": twin.get("w_1"), "errors": errors(c)}
        i = Slave(FMUS["ModalCatenary"], "i", {"catenary_file": ARGS["cat"], "f_cutoff_hz": 20.0},
                  {"F_1": 1e9})
        OUT["init"] = {"r": refused(i.s.exitInitializationMode), "errors": errors(i)}
        p = start("LumpedPantograph")
        ptwin = start("LumpedPantograph")
        r = []
        for name, value in (("F_contact_in", 1e12), ("w_wire", 1e3)):
            p.set(**{name: value})
            r.append(refused(p.s.doStep, p.t, 1e-3))
            p.set(**{name: 0.0})
        for s in (p, ptwin):
            s.set(F_contact_in=100.0); s.step()
        OUT["pan"] = {"r": r, "y": p.get("y_head"), "y_twin": ptwin.get("y_head"),
                      "errors": errors(p)}
    """
    rc, out, err = run_child(code, fmus, cat=short_cat)
    assert rc == 0, err
    cat, pan = out["cat"], out["pan"]
    assert all(x is not None for x in cat["r"] + pan["r"] + [out["init"]["r"]])
    assert cat["w"] == cat["w_twin"] and pan["y"] == pan["y_twin"]
    for F in ("1000000000.0", "-1e+300", "10001.0"):
        assert f"input F_1 = {F} N: outside the accepted range [-10000, 10000] N" in cat["errors"]
    assert out["init"]["errors"] == ["input F_1 = 1000000000.0 N: outside the accepted range "
                                     "[-10000, 10000] N"]
    assert pan["errors"] == [
        "input F_contact_in = 1000000000000.0 N: outside the accepted range [-10000, 10000] N",
        "input w_wire = 1000.0 m: outside the accepted range [-3, 3] m"]


# --------------------------------------------------------------------------- row 11: step size

def test_step_size_outside_range_refused(fmus, short_cat):
    """Step sizes 1e-300, 5e-8, 2 and 1e300 s are refused by both FMUs with an error status and
    a message naming the range (before: the pantograph raised ZeroDivisionError /
    OverflowError, the catenary accepted both); the FMU time is unchanged, and the bounds
    1e-7 s and 1 s themselves are taken."""
    code = """
        for name, params in (("ModalCatenary", {"catenary_file": ARGS["cat"], "f_cutoff_hz": 20.0}),
                             ("LumpedPantograph", {"internal_contact": True})):
            a = start(name, **params)
            r = [refused(a.s.doStep, 0.0, h) for h in (1e-300, 5e-8, 2.0, 1e300)]
            ok = [refused(a.s.doStep, 0.0, 1e-7), refused(a.s.doStep, 1e-7, 1.0)]
            OUT[name] = {"r": r, "ok": ok, "errors": errors(a)}
    """
    rc, out, err = run_child(code, fmus, cat=short_cat)
    assert rc == 0, err
    for name in ("ModalCatenary", "LumpedPantograph"):
        o = out[name]
        assert all(x is not None for x in o["r"]) and o["ok"] == [None, None], o
        assert o["errors"] == [
            f"step size communicationStepSize = {h!r} s: outside the accepted range [1e-07, 1] s"
            for h in (1e-300, 5e-8, 2.0, 1e300)], o["errors"]
