"""The FMUs in a native host that sets nothing up: tests/c_host.c, a plain C master (no FMI
headers, no Python, only dlopen), compiled with the system C compiler and run with nothing but
PATH=/usr/bin:/bin, HOME and LANG in its environment, as a desktop tool is started.

The FMUs' native loader (cosim/fmus/loader.c, docs/fmu_host.md) finds the Python recorded at
build time (or the one MODALCAT_PYTHON names), so the catenary steps exactly as the Python core
does; without a usable Python, or with damaged resources, fmi2Instantiate returns NULL with one
message saying what was looked for; a refused call returns fmi2Error / fmi2Discard and the host
then terminates and frees the instance. Both FMUs coupled in this host against `modalcat run`:
tests/test_foreign_masters.py (master ``c-host``). Skipped without a C compiler.
"""
from __future__ import annotations

import hashlib
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from cosim.fmus import build
from cosim.fmus.build import build_fmus, c_compiler
from fmu_catenary import CatenaryModel, load_catenary
from native_host import HostRun, bare_env, compile_host, read_csv

CC = c_compiler()
pytestmark = [pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc, clang)"),
              pytest.mark.skipif(not sys.platform.startswith("linux"), reason="linux64 only")]


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    """The C host, ModalCatenary.fmu built here and a 3-span catenary file."""
    d = tmp_path_factory.mktemp("c_host")
    fmu = build_fmus(d / "fmus", ["ModalCatenary"])["ModalCatenary"]
    src = Path(load_catenary(None).source)
    cat_file = d / "three_spans.toml"
    cat_file.write_text(src.read_text().replace("n_spans = 10 ", "n_spans = 3 ", 1))
    assert "n_spans = 3 " in cat_file.read_text()
    return {"dir": d, "fmu": fmu, "exe": compile_host(CC, d / "c_host"), "cat_file": cat_file}


def _catenary_run(case, unpack: Path, *, f_cut=20.0) -> HostRun:
    """The catenary alone: x_1 = 90 m, dead-load start, then F_1 = 100 N held for every step."""
    run = HostRun(case["exe"])
    i = run.add_fmu(case["fmu"], unpack)
    run.param(i, "catenary_file", case["cat_file"])
    run.param(i, "f_cutoff_hz", f_cut)
    run.param(i, "x_1", 90.0)
    run.param(i, "F_1", 0.0)
    run.hold(i, "F_1", 100.0)
    run.record(i, "w_1")
    return run


def _libpython_env() -> dict[str, str]:
    """The environment FMUs without the loader need (docs/fmu_host.md, "Without the loader")."""
    rec = dict(line.split("=", 1) for line in build.python_record().splitlines()
               if "=" in line and not line.startswith("#"))
    return {"LD_PRELOAD": rec["libpython"], "PYTHONHOME": rec["home"],
            "PYTHONPATH": rec["path"]}


@pytest.mark.parametrize("how", ["nothing", "MODALCAT_PYTHON", "LD_PRELOAD"])
def test_catenary_in_a_c_host_with_no_set_up(case, tmp_path, how):
    """1 s at 1 ms under 100 N: w_1 equals the Python core stepped the same way (to 1e-12),
    the host started with nothing but PATH, HOME and LANG; the same with MODALCAT_PYTHON naming
    this Python, and with the old LD_PRELOAD / PYTHONHOME / PYTHONPATH recipe. Exit status 0."""
    extra = {"nothing": {}, "MODALCAT_PYTHON": {"MODALCAT_PYTHON": sys.executable},
             "LD_PRELOAD": _libpython_env()}[how]
    run = _catenary_run(case, tmp_path / "cat")
    proc = run.run(1e-3, 1000, bare_env(tmp_path, **extra), tmp_path / "w.csv")
    assert proc.returncode == 0, (proc.returncode, proc.stdout, proc.stderr[-3000:])
    assert "corrupted" not in proc.stderr and "double free" not in proc.stderr
    w1 = read_csv(tmp_path / "w.csv")[-1, 1]

    model = CatenaryModel(load_catenary(case["cat_file"]), 20.0, 1)   # the same run, core only
    model.set_static_contact([90.0], [0.0])
    for _ in range(1000):
        model.step(1e-3, [90.0], [100.0])
    want = float(model.contact_height([90.0])[0][0])
    assert w1 == pytest.approx(want, rel=1e-12)
    uplift = w1 - model.static_height(90.0)
    static = float(model.static_response([90.0], [100.0])[0])
    assert 0.2 * static < uplift < 2.0 * static     # it oscillates about the static uplift


def _bare_python(d: Path) -> Path:
    """A Python with no numpy: a fresh virtual environment without site packages."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(d)], check=True)
    return d / "bin" / "python"


def _unusable(case, tmp_path, what):
    """(environment additions, words the message must hold) after damaging what."""
    unpack = tmp_path / "cat"
    record = unpack / "resources" / "modalcat_python.txt"
    if what == "no such MODALCAT_PYTHON":
        return {"MODALCAT_PYTHON": str(tmp_path / "nowhere" / "python")}, \
            ["MODALCAT_PYTHON=", "no such executable"]
    if what == "MODALCAT_PYTHON without numpy":
        return {"MODALCAT_PYTHON": str(_bare_python(tmp_path / "bare"))}, \
            ["MODALCAT_PYTHON=", "cannot import numpy", "set MODALCAT_PYTHON"]
    if what == "recorded Python gone":
        text = record.read_text().replace("libpython=", f"libpython={tmp_path}/gone/", 1)
        record.write_text(text)
        return {}, ["modalcat_python.txt", f"{tmp_path}/gone/", "set MODALCAT_PYTHON"]
    if what == "record missing":
        record.unlink()
        return {}, ["modalcat_python.txt", "unpack it again"]
    if what == "slavemodule.txt missing":
        (unpack / "resources" / "slavemodule.txt").unlink()
        return {}, ["slavemodule.txt", "unpack it again"]
    if what == "slave module missing":
        (unpack / "resources" / "modalcatenary_slave.py").unlink()
        return {}, ["modalcatenary_slave.py", "not found"]
    raise AssertionError(what)


@pytest.mark.parametrize("what", ["no such MODALCAT_PYTHON", "MODALCAT_PYTHON without numpy",
                                  "recorded Python gone", "record missing",
                                  "slavemodule.txt missing", "slave module missing"])
def test_no_usable_python_or_damaged_resources(case, tmp_path, what):
    """fmi2Instantiate returns NULL with exactly one message (status error) naming what was
    looked for and the fix; no crash, no unresolved symbol: the host exits normally."""
    run = _catenary_run(case, tmp_path / "cat")
    extra, words = _unusable(case, tmp_path, what)
    proc = run.run(1e-3, 10, bare_env(tmp_path, **extra))
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr[-3000:])
    assert "fmi2Instantiate returned NULL" in proc.stderr
    messages = [line for line in proc.stderr.splitlines() if line.startswith("[")]
    assert len(messages) == 1 and messages[0].startswith("[ModalCatenary status 3]"), messages
    for word in words:
        assert word in messages[0], (word, messages[0])
    assert "undefined symbol" not in proc.stderr


def test_refused_calls_then_teardown(case, tmp_path):
    """After 10 good steps: a fixed parameter set after initialisation returns fmi2Error (3),
    a step at a communication point that is not the FMU's time fmi2Discard (2), each with one
    message; n_errors counts both; fmi2Terminate returns OK, fmi2FreeInstance frees it, the
    host exits with status 0."""
    run = _catenary_run(case, tmp_path / "cat")
    run.args += ["-a", "0", run.vr(0, "f_cutoff_hz"), "-e", "0", run.vr(0, "n_errors")]
    proc = run.run(1e-3, 10, bare_env(tmp_path))
    assert proc.returncode == 0, (proc.returncode, proc.stdout, proc.stderr[-3000:])
    out = proc.stdout.splitlines()
    assert "refused set: status 3" in out and "refused step: status 2" in out, out
    assert f"integer {run.vr(0, 'n_errors')} = 2" in out
    assert "ModalCatenary: terminate status 0" in out
    errors = [line for line in proc.stderr.splitlines() if line.startswith("[ModalCatenary")]
    assert len(errors) == 2 and all(" status 3]" in line for line in errors), errors
    assert "f_cutoff_hz" in errors[0] and "communication point" in errors[1]


def test_fmus_declare_only_this_platform(case):
    """binaries/ holds linux64 only (the platform built and run here): the loader, pythonfmu's
    binary beside it, and the Python record and probe in resources/."""
    names = zipfile.ZipFile(case["fmu"]).namelist()
    assert sorted(n for n in names if n.startswith("binaries/")) == [
        "binaries/linux64/ModalCatenary.so", "binaries/linux64/ModalCatenary_pythonfmu.so"]
    assert "resources/modalcat_python.txt" in names
    assert "resources/modalcat-python-probe.py" in names


def test_the_catenary_fmu_carries_the_current_compiled_kernel(case):
    """resources/ holds the compiled kernel of the catenary step that this Python steps with
    (so a host whose Python lacks ModalCat gets it too) and resources/fmu_catenary/ the
    kernel.c it was built from, which fmu_catenary/kernel.py checks it against in the FMU."""
    from fmu_catenary.kernel import KERNEL
    if KERNEL is None:
        pytest.skip("fmu_catenary_kernel is not built")
    with zipfile.ZipFile(case["fmu"]) as z:
        so = [n for n in z.namelist() if n.startswith("resources/fmu_catenary_kernel")]
        assert so == ["resources/" + Path(KERNEL.__file__).name]
        assert z.read(so[0]) == Path(KERNEL.__file__).read_bytes()
        src = z.read("resources/fmu_catenary/kernel.c")
    assert src == (Path(build.__file__).parents[2] / "fmu_catenary" / "kernel.c").read_bytes()
    assert hashlib.sha256(src).hexdigest() == KERNEL.SOURCE_SHA256


def test_build_without_a_c_compiler(tmp_path, monkeypatch, capsys):
    """No C compiler: one line says so, and the FMU is today's (pythonfmu's binary as
    <Model>.so, no loader, no record); the cache key differs from a build with the loader."""
    with_cc = build.source_hash()
    empty = tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    monkeypatch.delenv("CC", raising=False)
    assert build.c_compiler() is None
    assert build.source_hash() != with_cc
    fmu = build_fmus(tmp_path / "out", ["LumpedPantograph"])["LumpedPantograph"]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no C compiler" in err[0], err
    names = zipfile.ZipFile(fmu).namelist()
    assert sorted(n for n in names if n.startswith("binaries/")) == [
        "binaries/linux64/LumpedPantograph.so"]
    assert "resources/modalcat_python.txt" not in names


def test_cache_key_covers_loader_and_recorded_python(tmp_path, monkeypatch):
    """source_hash changes with the loader's source, with the recorded Python and with the
    compiled kernel the catenary FMU carries."""
    base = build.source_hash()
    monkeypatch.setattr(build, "python_record", lambda: "home=/another/python\n")
    assert build.source_hash() != base
    monkeypatch.undo()
    loader = tmp_path / "loader.c"
    loader.write_text(build.LOADER_C.read_text() + "\n/* changed */\n")
    monkeypatch.setattr(build, "LOADER_C", loader)
    assert build.source_hash() != base
    monkeypatch.undo()
    kernel = tmp_path / "fmu_catenary_kernel.so"             # another compiled kernel, or none
    kernel.write_bytes(b"another build")
    monkeypatch.setattr(build, "kernel_binary", lambda: kernel)
    assert build.source_hash() != base
    monkeypatch.setattr(build, "kernel_binary", lambda: None)
    assert build.source_hash() != base
