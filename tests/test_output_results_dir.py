"""Output ownership (issue 18, D1, D10, D15 host rows): ModalCat replaces only a results
directory of its own (its manifest, or only its result files), refuses any other before the run
with one line, keeps the user's files, works on a mount point (rename gives EBUSY there), and
refuses ``--animate`` where it cannot draw, before the run.  Runs are monolithic on 3 spans."""
import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT, scenario_toml, short_catenary_dict, write_toml
from cosim.cli import main
from cosim.output.results_dir import MANIFEST
from cosim.process import tempdirs
from test_cli_bad_input import one_line_error as one_line

RUN = ["--monolithic", "--no-plot"]


@pytest.fixture
def case(tmp_path):
    """A project folder: a 3-span catenary, a short scenario, the user's notes and a folder."""
    write_toml(tmp_path / "cat.toml", short_catenary_dict(3))
    (tmp_path / "s.toml").write_text(scenario_toml())
    (tmp_path / "notes.txt").write_text("my notes\n")
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "measured.csv").write_text("t,F\n0,120\n")
    (tmp_path / "tmp").mkdir()
    return tmp_path


def snapshot(folder: Path) -> dict:
    """{relative path: bytes} of every file under folder (the user's files)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def cli(case, *args, cwd=None):
    env = dict(os.environ, TMPDIR=str(case / "tmp"),
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args)],
                          cwd=cwd or case, capture_output=True, text=True, timeout=300, env=env)


# --------------------------------------------------------------------------- D1

def test_out_holding_user_files_is_refused_before_the_run_and_nothing_is_lost(case):
    """D1: ``--out .`` (the project folder: scenario, catenary, notes, a sub-folder) and ``--out
    data`` are refused with one line naming the foreign files, exit 2, before the run; every
    file is byte for byte as before (dc35a39 replaced the folder and exited 0)."""
    before = snapshot(case)
    line = one_line(cli(case, "run", "s.toml", "--out", ".", *RUN), "--out", "not ModalCat "
                    "results", "cat.toml")
    assert "data" in line and "notes.txt" in line
    one_line(cli(case, "run", "s.toml", "--out", "data", *RUN), "measured.csv")
    assert snapshot(case) == before
    assert sorted(p.name for p in case.iterdir()) == ["cat.toml", "data", "notes.txt", "s.toml",
                                                      "tmp"]


def test_own_results_are_replaced_and_a_user_file_in_them_stops_the_next_run(case):
    """D1: a new --out gets the results and a manifest naming exactly them with their sizes; a
    second run replaces them (new metrics), a pre-manifest results folder (only result names) is
    taken as ours; a file the user puts into the results folder makes the next run refuse it
    with one line, and the file and the results stay."""
    out = case / "res"
    r = cli(case, "run", "s.toml", "--out", out, *RUN)
    assert r.returncode == 0, r.stderr
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["files"] == {p.name: p.stat().st_size for p in out.iterdir()
                                 if p.name != MANIFEST}
    assert set(manifest["files"]) == {"metrics.json", "timeseries.csv"}
    (out / "metrics.json").write_text("{}")       # a changed size: not the listed file any more
    one_line(cli(case, "run", "s.toml", "--out", out, *RUN), "metrics.json")
    (out / MANIFEST).unlink()                     # as an older ModalCat left it: names only
    r = cli(case, "run", "s.toml", "--out", out, *RUN)
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "metrics.json").read_text())["pantographs"][0]["mean_N"] > 0
    (out / "my_plot.py").write_text("print(1)\n")
    results = snapshot(out)
    one_line(cli(case, "run", "s.toml", "--out", out, *RUN), "my_plot.py")
    assert snapshot(out) == results


def test_a_file_appearing_during_the_run_is_kept(case, monkeypatch):
    """D1: a user file written into the results folder while the run goes on is not replaced:
    the results are not put in place (one line, exit 2) and the user's file and the earlier
    results stay."""
    out = case / "res"
    assert main(["run", str(case / "s.toml"), "--out", str(out), *RUN]) == 0
    earlier = snapshot(out)
    import cosim.output.results_dir as rd
    publish = rd._publish

    def user_writes_then_publish(tmp, dst, in_place):
        (dst / "late.txt").write_text("mine")
        publish(tmp, dst, in_place)
    monkeypatch.setattr(rd, "_publish", user_writes_then_publish)
    assert main(["run", str(case / "s.toml"), "--out", str(out), *RUN]) == 2
    assert snapshot(out) == {**earlier, "late.txt": b"mine"}
    assert [p.name for p in case.iterdir() if p.name.startswith(".res.")] == []


# --------------------------------------------------------------------------- D10

def test_out_that_cannot_be_renamed_ebusy_is_updated_in_place(case, monkeypatch):
    """D10: where renaming --out itself gives EBUSY (a mount point: Docker volume), the run
    ends with exit 0 and the results in --out, updated file by file with the manifest last; a
    second run replaces them there (dc35a39: EBUSY traceback after the whole run)."""
    out = case / "vol"
    out.mkdir()
    real_replace, real_rename2 = os.replace, tempdirs._rename2

    def busy(path):
        return os.path.abspath(path) == str(out)

    def replace(src, dst, *a, **k):
        if busy(src) or busy(dst):
            raise OSError(errno.EBUSY, "Device or resource busy", str(dst))
        return real_replace(src, dst, *a, **k)

    def rename2(src, dst, flags):
        if busy(src) or busy(dst):
            raise OSError(errno.EBUSY, "Device or resource busy", str(dst))
        return real_rename2(src, dst, flags)
    monkeypatch.setattr(os, "replace", replace)
    monkeypatch.setattr(os, "rename", replace)
    monkeypatch.setattr(tempdirs, "_rename2", rename2)
    inode = out.stat().st_ino
    for _ in range(2):
        assert main(["run", str(case / "s.toml"), "--out", str(out), *RUN]) == 0
        assert out.stat().st_ino == inode            # the same directory, never renamed
        names = sorted(p.name for p in out.iterdir())
        assert names == sorted([MANIFEST, "metrics.json", "timeseries.csv"]), names
        assert json.loads((out / "metrics.json").read_text())["pantographs"][0]["mean_N"] > 0
    assert [p.name for p in case.iterdir() if p.name.startswith(".vol.")] == []


MOUNTS = r"""
set -e
mount -t tmpfs none "$VOL"
mount --bind "$SRC" "$BIND"
for d in "$VOL" "$BIND"; do
  for i in 1 2; do "$PY" -m cosim.cli run s.toml --out "$d" --monolithic --no-plot >/dev/null; done
  ls -A "$d" > "$d.list.txt"
done
cp "$VOL/metrics.json" "$WORK/vol_metrics.json"
"""


def test_out_on_real_mount_points(case):
    """D10: --out on a tmpfs mount point (another file system) and on a bind mount (the same
    one), twice each, in a private mount namespace (``unshare -rm``; skipped where that is not
    permitted): exit 0, the results and their manifest in the mounted directory."""
    if shutil.which("unshare") is None or subprocess.run(
            ["unshare", "-rm", "sh", "-c", f"mount -t tmpfs none {case / 'tmp'}"],
            capture_output=True).returncode != 0:
        pytest.skip("no unprivileged mount namespace here")
    for d in ("vol", "bind", "src"):
        (case / d).mkdir()
    env = dict(os.environ, VOL=str(case / "vol"), BIND=str(case / "bind"), SRC=str(case / "src"),
               WORK=str(case), PY=sys.executable, TMPDIR=str(case / "tmp"),
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run(["unshare", "-rm", "sh", "-c", MOUNTS], cwd=case, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    expected = sorted([MANIFEST, "metrics.json", "timeseries.csv"])
    for d in ("vol", "bind"):
        assert sorted((case / f"{d}.list.txt").read_text().split()) == expected, d
    assert json.loads((case / "vol_metrics.json").read_text())["pantographs"][0]["mean_N"] > 0
    assert sorted(p.name for p in (case / "src").iterdir()) == expected   # through the bind


# --------------------------------------------------------------------------- D15 (host)

def test_animate_on_a_line_or_a_pantograph_fmu_is_refused_before_the_run(case):
    """D15: ``--animate`` draws a monolithic run of one catenary: on a line file and with a
    pantograph FMU it is one line naming the key, exit 2, before any work (dc35a39: after the
    run, a traceback or a wrong message), and no output folder is made."""
    from cosim.fmus.build import cached_fmus
    line = ROOT / "scenarios" / "three_sections_300_two_pantographs.toml"
    one_line(cli(case, "run", line, "--out", "a", "--no-plot", "--animate"),
             "catenary.file", "--animate", "tension sections")
    fmu = cached_fmus()["LumpedPantograph"]
    text = scenario_toml().replace('name = "P1"',
                                                                 f'name = "P1"\nfmu = "{fmu}"')
    (case / "fmu_s.toml").write_text(text)
    one_line(cli(case, "run", "fmu_s.toml", "--out", "b", "--no-plot", "--animate"),
             "[[pantograph]][1].fmu", "--animate")
    assert not (case / "a").exists() and not (case / "b").exists()
