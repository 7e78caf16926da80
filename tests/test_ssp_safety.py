"""SSP export and run safety (issue 18, D6, D7, D15 export row): the export never replaces a
catenary file it did not write, tries its folder before any work, and leaves no temporary file
of a killed export for ever; a package whose members climb out of their folder is refused
before libcosim (which writes ``../`` members outside its folder) or fmpy unpacks it."""
from __future__ import annotations

import contextlib
import importlib.util
import io
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from conftest import ROOT, short_catenary_dict, write_toml
from cosim import cli
from cosim.process import tempdirs
from test_ssp_export import SHORT

HAS_LIBCOSIM = importlib.util.find_spec("libcosimpy") is not None


def export(scenario, out, capsys=None):
    """(exit status, stderr lines) of ``modalcat export-ssp`` in this process."""
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        rc = cli.main(["export-ssp", str(scenario), str(out)])
    return rc, err.getvalue().strip().splitlines()


@pytest.fixture
def project(tmp_path):
    write_toml(tmp_path / "cat3.toml", short_catenary_dict(3))
    (tmp_path / "short.toml").write_text(SHORT)
    return tmp_path


def test_a_users_file_named_like_the_catenary_copy_is_never_replaced(project):
    """D6: the user's own ``x_catenary.toml`` (a 7-span catenary with comments) beside ``x.ssp``
    while the scenario's catenary is cat3.toml, and a scenario whose catenary it is: the export
    is one line naming it, exit 2, and the file is byte for byte as it was, no package written
    (dc35a39 overwrote it with the 3-span copy).  A copy the export wrote itself is replaced by the
    next export, together with the package, and the copy loads as the same catenary."""
    from fmu_catenary.line import load_description
    own = project / "x_catenary.toml"
    own.write_text("# my line, see section 4.2 of the design report\n"
                   + (project / "cat3.toml").read_text().replace("n_spans = 3", "n_spans = 7"))
    (project / "x.toml").write_text(SHORT)                  # its catenary is cat3.toml
    before = own.read_bytes()
    rc, err = export(project / "x.toml", project / "x.ssp")
    assert rc == 2 and len(err) == 1 and "x_catenary.toml exists and was not written" in err[0]
    assert own.read_bytes() == before and not (project / "x.ssp").exists()
    (project / "own.toml").write_text(SHORT.replace("cat3.toml", "x_catenary.toml"))
    rc, err = export(project / "own.toml", project / "x.ssp")    # the scenario's own catenary
    assert rc == 2 and own.read_bytes() == before and not (project / "x.ssp").exists()
    out = project / "out"
    out.mkdir()
    for _ in range(2):
        rc, err = export(project / "short.toml", out / "short.ssp")
        assert rc == 0, err
    copy = out / "short_catenary.toml"
    assert copy.read_text().startswith("# written by modalcat export-ssp for short.ssp")
    import dataclasses
    got, want = (dataclasses.replace(load_description(f), source="")
                 for f in (copy, project / "cat3.toml"))
    assert got == want
    assert sorted(p.name for p in out.iterdir()) == ["short.ssp", "short_catenary.toml"]


def test_export_into_an_unwritable_folder_is_refused_before_any_work(project, monkeypatch):
    """D15: a package in a folder where no file can be created (/proc: root ignores file
    modes) is one line, exit 2, before the FMUs are loaded (dc35a39: a PermissionError
    traceback after the whole export)."""
    import cosim.system.wiring as wiring

    def no_work(*a, **k):
        raise AssertionError("the export started its work")
    monkeypatch.setattr(wiring, "open_system", no_work)
    rc, err = export(project / "short.toml", "/proc/x.ssp")
    assert rc == 2 and len(err) == 1, err
    assert "/proc/x.ssp" in err[0] and "cannot write in /proc" in err[0]


def test_temporaries_of_a_killed_export_are_removed_by_the_next(project):
    """D6: owner-tagged temporary names: the package and copy temporaries of a dead exporter
    (``.x.ssp.tmp-<pid>.<host>-*``) are removed by the next export, those of a live process
    are kept, and the export leaves none of its own."""
    host = tempdirs.owner_tag(0).split(".", 1)[1]
    pid = 4_000_000            # above pid_max: no such process
    dead = [project / f".short.ssp.tmp-{pid}.{host}-0a",
            project / f".short_catenary.toml.tmp-{pid}.{host}-0b"]
    live = project / f".short.ssp.tmp-1.{host}-0c"             # pid 1 is always alive
    for p in dead + [live]:
        p.write_text("partial")
    rc, err = export(project / "short.toml", project / "short.ssp")
    assert rc == 0, err
    assert [p for p in dead if p.exists()] == [] and live.exists()
    hidden = sorted(p.name for p in project.iterdir() if p.name.startswith("."))
    assert hidden == [live.name]


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    d = tmp_path_factory.mktemp("pkg")
    write_toml(d / "cat3.toml", short_catenary_dict(3))
    (d / "short.toml").write_text(SHORT)
    rc, err = export(d / "short.toml", d / "short.ssp")
    assert rc == 0, err
    return d / "short.ssp"


def _with_member(src: Path, dst: Path, name: str, nested: str | None = None) -> Path:
    """A copy of the package with an extra member ``name`` (or, with ``nested``, an extra
    member ``name`` inside its FMU ``nested``)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == nested:
                buf = io.BytesIO()
                with zipfile.ZipFile(io.BytesIO(data)) as fin, zipfile.ZipFile(buf, "w") as fout:
                    for i in fin.infolist():
                        fout.writestr(i, fin.read(i))
                    fout.writestr(zipfile.ZipInfo(name), b"written outside")
                data = buf.getvalue()
            zout.writestr(info, data)
        if nested is None:
            zout.writestr(zipfile.ZipInfo(name), b"written outside")
    return dst


@pytest.mark.parametrize("tool,name,nested", [
    pytest.param("libcosim", "../../escaped.txt", None,
                 marks=pytest.mark.skipif(not HAS_LIBCOSIM, reason="no libcosimpy")),
    ("fmpy", "/tmp/escaped_abs.txt", None),
    ("fmpy", "../../escaped.txt", "resources/LumpedPantograph.fmu"),
])
def test_package_with_members_outside_its_folder_is_refused(package, tmp_path, tool, name,
                                                           nested):
    """D7: a package (or an FMU in it) with a member named ``../..`` or absolute: ``python -m
    cosim.ssp`` refuses it with one line naming the member, exit 2, before the tool unpacks
    anything: nothing is written outside (dc35a39 handed it to libcosim, which wrote it)."""
    bad = _with_member(package, tmp_path / "bad.ssp", name, nested)
    (tmp_path / "tmp" / "a").mkdir(parents=True)
    env = dict(os.environ, TMPDIR=str(tmp_path / "tmp" / "a"),
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, "-m", "cosim.ssp", tool, str(bad), "--steps", "2"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr[-2000:]
    assert repr(name) in lines[0] and "outside" in lines[0]
    assert sorted(p.name for p in tmp_path.rglob("escaped*")) == []
    assert not Path("/tmp/escaped_abs.txt").exists()
