"""Host-side safety of FMUs and plausible runs (issue 18, D14, D16 host rows, plausibility):
an FMU archive is bounded (unpacked size, member count, member names) before anything is read
or unpacked, a Model Exchange FMU is refused with one line, a stale unpacked copy of a replaced
FMU is not used, the FMUs refuse a step past stopTime and a state of another catenary,
multiprocessing leaves no ``pymp-*`` behind a killed run, a pantograph that does not press the
wire at rest is refused before stepping, and a run that mostly loses contact ends with exit 4.
FMU calls that may crash run in child processes (test_fmi_slave_abuse.run_child)."""
from __future__ import annotations

import json
import os
import re
import shutil
import signal
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from conftest import ROOT, scenario_toml, short_catenary_dict, write_toml
from cosim.engine.fmu_slave import FMU_MAX_MB_ENV, FmuError, FmuSlave
from cosim.fmus.build import cached_fmus
from test_fmi_slave_abuse import run_child
from test_system_wiring_third_party import _scenario, env  # noqa: F401 (env: a fixture)

LP = "LumpedPantograph"


@pytest.fixture(scope="module")
def fmus():
    return {name: str(path) for name, path in cached_fmus().items()}


def rezip(src: str, dst: Path, change=None, extra=()) -> Path:
    """A copy of the FMU ``src``: ``change(name, data) -> data`` per member, ``extra``
    (name, data, compression) members added; members stored, so equal-length edits keep the
    file size."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_STORED) as zout:
        for info in zin.infolist():
            data = zin.read(info)
            zout.writestr(info.filename, change(info.filename, data) if change else data)
        for name, data, compression in extra:
            zout.writestr(zipfile.ZipInfo(name), data, compress_type=compression)
    return dst


def unpacked(tmp: Path) -> list[str]:
    return sorted(str(p.relative_to(tmp)) for p in tmp.rglob("*") if p.is_file())


# --------------------------------------------------------------------------- D16: archives

def test_zip_bomb_is_refused_before_anything_is_unpacked(fmus, tmp_path, monkeypatch):
    """D16: a pantograph FMU carrying 50 MB of zeros (deflated to ~50 kB) under a limit of
    20 MB ($MODALCAT_FMU_MAX_MB), and one whose zip directory declares a 3 GB member (above the
    2 GiB default): refused before fmpy reads a member, nothing unpacked; the message gives
    the unpacked size and the limit (dc35a39 unpacked every byte, 3 GB per run)."""
    import tempfile
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    monkeypatch.setattr(tempfile, "tempdir", None)
    bomb = rezip(fmus[LP], tmp_path / "bomb.fmu",
                 extra=[("resources/zeros.bin", bytes(50_000_000), zipfile.ZIP_DEFLATED)])
    assert bomb.stat().st_size < 1_000_000
    monkeypatch.setenv(FMU_MAX_MB_ENV, "20")
    with pytest.raises(FmuError, match=r"unpacks to 51 MB, more than the limit of 20 MB"):
        FmuSlave(bomb, "P1")
    monkeypatch.delenv(FMU_MAX_MB_ENV)
    big = rezip(fmus[LP], tmp_path / "big.fmu", extra=[("resources/big.bin", b"x" * 1000,
                                                         zipfile.ZIP_STORED)])
    data = bytearray(big.read_bytes())       # declare 3e9 bytes in the central directory
    cd = data.rfind(b"PK\x01\x02")
    assert data[cd + 46:cd + 46 + 17] == b"resources/big.bin"
    data[cd + 24:cd + 28] = struct.pack("<I", 3_000_000_000)
    big.write_bytes(bytes(data))
    with pytest.raises(FmuError, match=r"unpacks to 3001 MB, more than the limit of 2147 MB"):
        FmuSlave(big, "P1")
    assert unpacked(tmp_path / "tmp") == []


@pytest.mark.parametrize("member", ["../../escaped.txt", "/tmp/escaped_abs.txt"])
def test_members_outside_the_fmu_folder_are_refused(fmus, tmp_path, member):
    """D16: an FMU member named ``../..`` or absolute is refused (fmpy would drop the ``..``
    silently or refuse only some forms), before unpacking."""
    bad = rezip(fmus[LP], tmp_path / "bad.fmu", extra=[(member, b"x", zipfile.ZIP_STORED)])
    with pytest.raises(FmuError, match=re.escape(f"member {member!r} would be unpacked "
                                                 "outside the FMU's folder")):
        FmuSlave(bad, "P1")


def test_model_exchange_fmu_is_refused_with_one_line(fmus, tmp_path):
    """D16: a pantograph FMU offering only Model Exchange: ``modalcat run`` refuses it in one
    line naming the scenario key and "Model Exchange", exit 2, before the run."""
    def only_me(name, data):
        if name != "modelDescription.xml":
            return data
        return re.sub(rb"<CoSimulation [^>]*/>", b'<ModelExchange modelIdentifier="' + LP.encode()
                      + b'"/>', data)
    me = rezip(fmus[LP], tmp_path / "me.fmu", only_me)
    write_toml(tmp_path / "cat.toml", short_catenary_dict(3))
    (tmp_path / "s.toml").write_text(scenario_toml().replace(
        'name = "P1"', f'name = "P1"\nfmu = "{me}"'))
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "s.toml", "--out", "o",
                        "--no-plot"], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "[[pantograph]][1].fmu" in lines[0] and "a Model Exchange FMU" in lines[0]
    assert not (tmp_path / "o").exists()


def test_a_replaced_fmu_with_the_same_size_and_time_is_unpacked_afresh(fmus, tmp_path):
    """D16 (guid): an FMU file replaced by another one of the same size and modification time
    (the key of the unpacked copies of a process): the guid of the modelDescription read does
    not match the cached unpacked copy, so it is unpacked afresh; the instance runs the new
    FMU's files (dc35a39 used the stale copy). Its modelDescription is read afresh too (the
    checked descriptions a process keeps are keyed by every member's CRC-32 as well), and a
    third instance of the unchanged file takes the kept one."""
    from cosim.engine.fmu_slave import _unpacked_guid
    path = tmp_path / "p.fmu"
    rezip(fmus[LP], path)
    first = FmuSlave(path, "A")
    old_guid, old_dir = first.guid, first.unzip_dir
    first.close()
    stat = path.stat()
    new_guid = old_guid[:-4] + ("0000" if old_guid[-4:] != "0000" else "1111")
    rezip(fmus[LP], tmp_path / "q.fmu",
          lambda n, d: d.replace(old_guid.encode(), new_guid.encode()) if n ==
          "modelDescription.xml" else d)
    os.replace(tmp_path / "q.fmu", path)
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    assert path.stat().st_size == stat.st_size
    second = FmuSlave(path, "B")
    try:
        assert second.guid == new_guid and second.unzip_dir != old_dir
        assert _unpacked_guid(second.unzip_dir) == new_guid
        third = FmuSlave(path, "C")       # the same file again: its checked modelDescription
        assert third.model_description is second.model_description     # is not read again,
        assert third.variables == second.variables and third.variables is not second.variables
        third.close()
    finally:
        second.close()


# --------------------------------------------------------------------------- D16: stopTime

def test_a_step_past_stop_time_is_refused_and_the_instance_goes_on(fmus, tmp_path):
    """D16: stopTime = 5 ms given to fmi2SetupExperiment: 5 steps of 1 ms succeed, the sixth is
    refused with the FMU's message naming stopTime (dc35a39: OK), on both FMUs; without a
    stopTime the sixth succeeds.  A refused step leaves the instance usable: the state it had
    is read back unchanged."""
    code = """
        from fmpy.fmi2 import FMU2Slave
        original = FMU2Slave.setupExperiment

        def with_stop(self, tolerance=None, startTime=0.0, stopTime=None):
            original(self, tolerance, startTime, ARGS["stop"])
        for stop in (0.005, None):
            ARGS["stop"] = stop
            FMU2Slave.setupExperiment = with_stop
            for name, params, out in (("LumpedPantograph", {"w_wire": 0.0}, "y_head"),
                                      ("ModalCatenary", {"catenary_file": ARGS["cat"],
                                                         "f_cutoff_hz": 20.0}, "w_1")):
                a = start(name, **params)
                steps = [refused(a.step, 1e-3) for _ in range(5)]
                before = a.get(out)
                steps.append(refused(a.s.doStep, a.t, 1e-3))
                OUT[f"{name} {stop}"] = {"steps": steps, "errors": errors(a), "before": before,
                                         "after": a.get(out)}
    """
    cat = write_toml(tmp_path / "cat3.toml", short_catenary_dict(3))
    rc, out, err = run_child(code, fmus, cat=str(cat))
    assert rc == 0, err
    for name in ("LumpedPantograph", "ModalCatenary"):
        o = out[f"{name} 0.005"]
        assert o["steps"][:5] == [None] * 5 and o["steps"][5] is not None, o
        assert any("past the stopTime" in m for m in o["errors"]), o["errors"]
        assert o["after"] == o["before"]
        assert out[f"{name} None"]["steps"] == [None] * 6, out[f"{name} None"]


# --------------------------------------------------------------------------- D14: foreign state

def test_a_state_of_another_catenary_is_refused_and_the_instance_goes_on(fmus, tmp_path):
    """D14: the state of a 3-span catenary instance restored into a 5-span one: refused with
    the FMU's message (dc35a39: OK, then every step failed with IndexError); the 5-span
    instance then steps bit for bit as a twin that never saw the state.  A state of an instance
    with the same parameters is restored exactly."""
    three, five = tmp_path / "c3.toml", tmp_path / "c5.toml"
    write_toml(three, short_catenary_dict(3))
    write_toml(five, short_catenary_dict(5))
    code = """
        def cat(file):
            return start("ModalCatenary", catenary_file=file, f_cutoff_hz=20.0, F_1=100.0)
        a, b, twin, same = cat(ARGS["three"]), cat(ARGS["five"]), cat(ARGS["five"]), cat(ARGS["three"])
        for s in (a, b, twin, same):
            s.step()
        state = a.s.deSerializeFMUstate(a.s.serializeFMUstate(a.s.getFMUstate()))
        OUT["refusal"] = refused(b.s.setFMUstate, state)
        OUT["errors"] = errors(b)
        rows = []
        for _ in range(3):
            b.step(); twin.step()
            rows.append([b.get("w_1")[0], twin.get("w_1")[0]])
        OUT["rows"] = rows
        OUT["same"] = refused(same.s.setFMUstate, state)
        OUT["restored"] = [same.get("w_1")[0], a.get("w_1")[0]]
    """
    rc, out, err = run_child(code, fmus, three=str(three), five=str(five))
    assert rc == 0, err
    assert out["refusal"] is not None and "fmi2SetFMUstate" in out["refusal"]
    msg = [m for m in out["errors"] if m.startswith("fmi2SetFMUstate")]
    assert len(msg) == 1 and "parameter catenary_file" in msg[0] and "not restored" in msg[0]
    assert all(b == t for b, t in out["rows"]) and out["rows"][0][0] != 0.0
    assert out["same"] is None and out["restored"][0] == out["restored"][1]


# --------------------------------------------------------------------------- D16: pymp-*

KILLED = """
import multiprocessing, os, signal, sys
from cosim import cli
cli.main(["export-ssp", "missing.toml", "x.ssp"])      # bad input: exit 2, set-up done
ctx = multiprocessing.get_context("forkserver")
p = ctx.Process(target=print, args=("child",))
p.start(); p.join()
os.kill(os.getpid(), signal.SIGKILL)
"""


@pytest.fixture
def short_tmp():
    """A directory with a short path (multiprocessing's sockets must fit in 108 bytes)."""
    import tempfile
    d = Path(tempfile.mkdtemp(dir="/tmp", prefix="mc18-"))
    yield d
    shutil.rmtree(d, ignore_errors=True)


def test_multiprocessing_leaves_no_pymp_directory_behind_a_killed_run(short_tmp):
    """D16: a modalcat process that started multiprocessing's forkserver and was killed with
    SIGKILL leaves no ``pymp-*`` in $TMPDIR (dc35a39: one for ever per kill), only its
    owner-tagged ``modalcat-mp-<pid>.<host>-*``, which the next run removes."""
    tmp_path = short_tmp
    child_env = dict(os.environ, TMPDIR=str(tmp_path), PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-c", KILLED], cwd=tmp_path, env=child_env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == -signal.SIGKILL, r.stderr
    names = sorted(p.name for p in tmp_path.iterdir() if p.is_dir())
    assert not [n for n in names if n.startswith("pymp-")], names
    assert len([n for n in names if n.startswith("modalcat-mp-")]) == 1, names
    subprocess.run([sys.executable, "-c", "from cosim.process import tempdirs; "
                    "tempdirs.clean_temp_leftovers()"], env=child_env, check=True, timeout=60)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(("pymp-", "modalcat-mp-"))]


# --------------------------------------------------------------------------- plausibility

@pytest.fixture(scope="module")
def vendor(env):   # noqa: F811 (test_system_wiring_third_party's fixture)
    """The third-party example pantograph FMU (examples/third_party_pantograph) beside a
    3-span catenary cat3.toml."""
    return env


def _modalcat(d, *args):
    return subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args)], cwd=d,
                          capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))


@pytest.mark.parametrize("case", ["vendor contact_mode unset", "builtin F_static = 0"])
def test_a_pantograph_not_pressing_the_wire_at_rest_is_refused_before_stepping(vendor, case):
    """Plausibility: the third-party FMU without its own contact-mode switch (it then takes a
    force input and reports 0 N whatever the wire does) and a built-in pantograph with
    F_static = 0: their static contact force in equilibrium is 0 N, so the run is refused
    with one line naming the pantograph, exit 2, no results (dc35a39 ran to the end with exit 0
    and Fm 0 N, 100 % loss of contact)."""
    if case.startswith("vendor"):      # its mapping without [pantograph.mapping.parameters]
        s = _scenario(vendor, "s", 'position = "position_m"\nspeed = "train_speed_kmh"\n'
                      'x0 = "start_position_m"')
    else:
        s = vendor / "s.toml"
        s.write_text(scenario_toml(catenary="cat3.toml", F_static="0.0"))
    shutil.rmtree(vendor / "o", ignore_errors=True)
    r = _modalcat(vendor, "run", s, "--out", "o", "--no-plot")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "[[pantograph]][1]" in lines[0] and "static contact force of 0 N" in lines[0]
    assert not (vendor / "out_s").exists()
    assert not (vendor / "o").exists()


def test_a_run_losing_contact_on_most_of_the_window_ends_with_exit_4(vendor):
    """Plausibility: F_static = 5 N at 250 km/h loses contact on 84 % of the window (monolithic
    reference, 3 spans, 20 Hz; 20 N: 33 %, 60 N: 0 %): the results are written for
    inspection, one line on stderr names the pantograph and the share, exit 4; 20 N ends
    with exit 0 (dc35a39: exit 0 for both)."""
    out = {}
    for F in (5.0, 20.0):
        (vendor / "s.toml").write_text(scenario_toml(catenary="cat3.toml", F_static=str(F)))
        r = _modalcat(vendor, "run", "s.toml", "--out", f"o{F:g}", "--no-plot", "--monolithic")
        metrics = json.loads((vendor / f"o{F:g}" / "metrics.json").read_text())
        out[F] = (r, metrics["pantographs"][0]["loss_of_contact_pct"])
    r, loss = out[5.0]
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 4 and len(lines) == 1, r.stderr
    assert loss > 80 and f"lost contact on {loss:.0f} %" in lines[0] and "'P1'" in lines[0]
    r, loss = out[20.0]
    assert r.returncode == 0 and 20 < loss < 50 and r.stderr == "", r.stderr
