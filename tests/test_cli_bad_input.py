"""The CLI under abuse (issue 13): resources known before they are spent, bad input found at the
boundary (one line naming file, key and value, exit 2, on both paths), the output location
checked before the run, signals ending with 128 + n and no leftovers, leftovers of killed runs
cleaned by the next run, atomic replacement with one writer, the user's umask, and many
processes loading both FMUs without an abnormal exit.  Crashes and signals are tested in
subprocesses; catenaries are 3 spans (1 for the 50 processes), durations short."""
import json
import os
import re
import signal
import subprocess
import sys
import time
import tracemalloc
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from conftest import en50318_dict, scenario_toml, short_catenary_dict, write_toml
from cosim.process import tempdirs
from fmu_catenary import CatenaryModel, ResourceError, catenary_from_dict
from fmu_catenary import resources, setup_cache
from fmu_catenary.modes import BeamModes

def scenario_text(h=1e-3, fc=20.0, duration=0.35, F_static=120.0):
    return scenario_toml(macro_step_s=h, f_cutoff_hz=fc, duration_s=duration, F_static=F_static,
                         start_m="0.0", end_m="24.0")      # from the support at 0 m


@pytest.fixture
def case(tmp_path):
    """A directory with a 3-span catenary, a scenario writer and its own TMPDIR."""
    write_toml(tmp_path / "cat.toml", short_catenary_dict(3))
    (tmp_path / "tmp").mkdir()
    return tmp_path


def write(case, text, name="s.toml"):
    path = case / name
    path.write_text(text)
    return path


def env_for(case, **extra):
    env = dict(os.environ, TMPDIR=str(case / "tmp"), PYTHONUNBUFFERED="1")
    env.update(extra)
    return env


def modalcat(*args, case, env=None, timeout=120, umask=None):
    return subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args)], cwd=case,
                          capture_output=True, text=True, timeout=timeout,
                          env=env or env_for(case),
                          preexec_fn=(lambda: os.umask(umask)) if umask is not None else None)


def one_line_error(r, *words, rc=2):
    assert r.returncode == rc, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


def leftovers(case, out_name="out"):
    """Our temporary entries: in TMPDIR, and hidden ones beside the output directory."""
    tmp = sorted(p.name for p in (case / "tmp").iterdir())
    hidden = sorted(p.name for p in case.iterdir() if p.name.startswith(f".{out_name}."))
    return tmp + hidden


PATHS = [[], ["--monolithic"]]


# --------------------------------------------------------------------------- resources

def test_mode_count_is_the_models_count():
    """The analytic count a (l - 2/b) = n pi gives exactly the modes BeamModes finds (EN 50318:
    680 + 568 at 60 Hz), and estimate() adds the stitch-wire coordinates the model adds."""
    cat = catenary_from_dict(en50318_dict())
    l_c = cat.section_length_m + 2 * cat.section.extra_spans * cat.section.span_length_m
    for fc in (20.0, 60.0, 150.0):
        for l, w in ((l_c, cat.contact_wire), (cat.section_length_m, cat.messenger)):
            exact = BeamModes(l, w.tension_N, w.EI_Nm2, w.mass_kg_per_m, fc).n
            assert resources.mode_count(l, w.tension_N, w.EI_Nm2, w.mass_kg_per_m, fc) == exact
    est = resources.estimate(cat, 60.0)
    assert (est.modes_contact, est.modes_messenger) == (680, 568)
    d = short_catenary_dict(3)
    d["stitch_wire"] = [{"length_m": 18.0, "mass_kg_per_m": 0.141, "tension_N": 2800.0}]
    stitched = catenary_from_dict(d)
    model = CatenaryModel(stitched, 20.0)
    assert resources.estimate(stitched, 20.0).n_modes == model.n


@pytest.mark.parametrize("n_spans,f_cutoff_hz", [(3, 60.0), pytest.param(3, 200.0,
                         marks=pytest.mark.slow), pytest.param(25, 60.0, marks=pytest.mark.slow)])
def test_memory_estimate_bounds_the_models_array_peak(n_spans, f_cutoff_hz):
    """The set-up part of the estimate (2.4 n^2 values + 2.5 MB) is at or above the peak of the
    numpy allocations of a cold set-up (tracemalloc), and at most 30 % above it."""
    cat = catenary_from_dict(short_catenary_dict(n_spans))
    n = resources.estimate(cat, f_cutoff_hz).n_modes
    setup = 8.0 * resources.EIGEN_VALUES_PER_N2 * n * n + resources.SETUP_FIXED_BYTES
    setup_cache.clear_memory()
    os.environ["MODALCAT_SETUP_CACHE"] = "off"
    tracemalloc.start()
    try:
        model = CatenaryModel(cat, f_cutoff_hz)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
        del os.environ["MODALCAT_SETUP_CACHE"]
    assert model.setup_source.startswith("built")
    assert peak <= setup <= 1.3 * peak


@pytest.mark.slow
def test_memory_estimate_bounds_the_peak_rss_of_a_run(tmp_path):
    """`modalcat run --monolithic` on the EN 50318 section (10 spans, 60 Hz, 17280 steps, cold
    set-up): the estimated process peak is at or above the measured peak RSS (VmHWM; ru_maxrss
    would include the forking pytest's) and at most 30 % above it."""
    (tmp_path / "en.toml").write_text('[simulation]\nspeed_kmh = 250.0\n[[pantograph]]\nname = "P1"\n')
    code = ("from cosim.cli import main; "
            "assert main(['run', 'en.toml', '--monolithic', '--no-plot', '--out', 'out']) == 0; "
            "print([int(l.split()[1]) * 1024 for l in open('/proc/self/status') "
            "if l.startswith('VmHWM')][0])")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
                       cwd=tmp_path, env=dict(os.environ, MODALCAT_SETUP_CACHE="off"))
    assert r.returncode == 0, r.stderr
    rss = int(r.stdout.strip().splitlines()[-1])
    est = resources.estimate(catenary_from_dict(en50318_dict()), 60.0, 1, 0.5e-3,
                             600.0 / (250.0 / 3.6))
    assert rss <= est.total_bytes <= 1.3 * rss


def test_core_refuses_before_allocating(monkeypatch):
    """CatenaryModel refuses 1e4 and 1e7 Hz (issue: 7.5 GB crash / hang) with one line giving the
    estimate and the limit; a memory limit from the environment refuses a small model."""
    cat = catenary_from_dict(en50318_dict())
    for fc in (1e4, 1e7):
        with pytest.raises(ResourceError, match=r"f_cutoff_hz = .*modes.*limit of 8000"):
            CatenaryModel(cat, fc)
    monkeypatch.setenv(resources.MEMORY_LIMIT_ENV, "0.1")
    gb = f"{resources.estimate(cat, 60.0).total_bytes / 1e9:.3g}"
    with pytest.raises(ResourceError, match=rf"needs an estimated {gb} GB .*memory limit 0.1 GB"):
        CatenaryModel(cat, 60.0)
    assert isinstance(ResourceError("x"), ValueError)


def test_catenary_fmu_refuses_a_huge_cutoff(tmp_path):
    """The catenary FMU with f_cutoff_hz = 1e4 (through fmpy, in a subprocess): an error status
    with the estimate in the log, no crash of the host."""
    code = """
import sys
from cosim.fmus.build import cached_fmus
from cosim.engine.fmu_slave import FmuSlave, FmuError
s = FmuSlave(cached_fmus()["ModalCatenary"], "catenary")
s.set("f_cutoff_hz", 1e4)
s.setup_experiment(0.0)
s.enter_initialization_mode()
try:
    s.exit_initialization_mode()
except FmuError as exc:
    print("REFUSED", exc)
s.close()
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, TMPDIR=str(tmp_path)))
    assert r.returncode == 0, r.stderr
    assert "REFUSED" in r.stdout and "more than the limit of 8000" in r.stdout, r.stdout


# --------------------------------------------------------------------------- rows 3, 4, 12

@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("text,key,value", [
    (scenario_text(fc=1e4), "simulation.f_cutoff_hz", "10000.0"),                    # row 3
    (scenario_text(fc=1e7), "simulation.f_cutoff_hz", "10000000.0"),
    (scenario_text(h=1e-9), "simulation.macro_step_s", "1e-09"),                    # row 4
    (scenario_text(h=1e-12), "simulation.macro_step_s", "1e-12"),
    (scenario_text(F_static=-120.0), "[[pantograph]][1].params.F_static", "-120.0"),  # row 12
])
def test_bad_scenario_values_are_one_line(case, path, text, key, value):
    r = modalcat("run", write(case, text), "--out", case / "out", *path, case=case, timeout=60)
    one_line_error(r, "s.toml", f"{key} = {value}")
    assert not (case / "out").exists() and leftovers(case) == []


@pytest.mark.parametrize("path", PATHS)
def test_duration_past_the_section_is_refused_before_the_run(case, path):
    """Row 4: duration_s = 1000 on the built-in 600 m section (it ran to t = 9.5 s and traced
    back): refused at once, naming the longest duration, 600 m / (250 km/h) = 8.64 s."""
    text = "[simulation]\nspeed_kmh = 250.0\nduration_s = 1000.0\n[[pantograph]]\nname = \"P1\"\n"
    r = modalcat("run", write(case, text), "--out", case / "out", *path, case=case, timeout=60)
    line = one_line_error(r, "s.toml", "simulation.duration_s = 1000.0", "600 m")
    assert "at most 8.64 s" in line
    assert not (case / "out").exists()


@pytest.mark.parametrize("path", PATHS)
def test_a_finest_step_over_the_section_is_refused_by_its_memory(case, path):
    """macro_step_s = 1e-7 (the lower bound) over the 600 m section: 600 m / (250/3.6 m/s) /
    1e-7 s = 8.64e7 steps (to one step: the floor of a rounded quotient), whose series need far more than a limit
    of 8 GB: refused before the run, naming the step and giving the step count."""
    text = "[simulation]\nspeed_kmh = 250.0\nmacro_step_s = 1e-7\n[[pantograph]]\nname = \"P1\"\n"
    r = modalcat("run", write(case, text), "--out", case / "out", "--memory-limit-gb", "8", *path,
                 case=case, timeout=60)
    line = one_line_error(r, "s.toml", "simulation.macro_step_s = 1e-07", "memory limit 8 GB")
    steps = int(re.search(r"(\d+) steps", line).group(1))
    assert steps in (86_400_000, 86_399_999)     # 8.64 s / 1e-7 s, floored after round-off


@pytest.mark.parametrize("path", PATHS)
def test_memory_limit_option_and_environment(case, path):
    """--memory-limit-gb and $MODALCAT_MEMORY_LIMIT_GB override the default limit: a 50 MB limit
    refuses the 3-span run (its process base alone is estimated at 110 MB)."""
    s = write(case, scenario_text())
    r = modalcat("run", s, "--out", case / "out", "--memory-limit-gb", "0.05", *path, case=case)
    one_line_error(r, "s.toml", "simulation.f_cutoff_hz = 20.0", "memory limit 50 MB")
    r = modalcat("run", s, "--out", case / "out", *path, case=case,
                 env=env_for(case, MODALCAT_MEMORY_LIMIT_GB="0.05"))
    one_line_error(r, "memory limit 50 MB", "MODALCAT_MEMORY_LIMIT_GB")
    assert not (case / "out").exists()


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("change,key,value", [
    ({("section", "span_length_m"): 80.0}, "section.encumbrance_m", "1.2"),   # messenger sag
    ({("droppers", "positions_m"): []}, "droppers.positions_m", "[]"),
])
def test_impossible_catenaries_are_one_line(case, path, change, key, value):
    """Row 12: 80 m spans (the messenger sags onto the contact wire) and no droppers: one line
    naming the catenary file, key and value on both paths (was a traceback)."""
    write_toml(case / "cat.toml", short_catenary_dict(3, change))
    r = modalcat("run", write(case, scenario_text()), "--out", case / "out", *path, case=case)
    one_line_error(r, "cat.toml", key, value)
    assert not (case / "out").exists() and leftovers(case) == []


# --------------------------------------------------------------------------- row 5

LONG = scenario_text(h=1e-6, duration=1.2)   # 1.2 million steps: minutes if it ever ran


@pytest.mark.parametrize("where", ["file", "under-file", "proc"])
def test_unusable_output_location_is_refused_before_the_run(case, where):
    """--out a file, under a file, or where nothing can be created (/proc; tests run as root, so
    no file modes): one line, exit 2, at once (the scenario would run for minutes)."""
    (case / "afile").write_text("x")
    out = {"file": case / "afile", "under-file": case / "afile" / "out",
           "proc": Path("/proc/modalcat-test/out")}[where]
    r = modalcat("run", write(case, LONG), "--out", out, case=case, timeout=60)
    one_line_error(r, "--out", str(out))
    assert (case / "afile").read_text() == "x"


def test_read_only_cache_builds_into_a_temporary_directory(case):
    """An FMU cache that cannot be created (read-only HOME): the run builds the FMUs into a
    temporary directory, says so in one note, succeeds, and removes that directory."""
    env = env_for(case, XDG_CACHE_HOME="/proc/modalcat-test-cache")
    r = modalcat("run", write(case, scenario_text()), "--out", case / "out", case=case, env=env)
    assert r.returncode == 0, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("modalcat: note: FMU cache"), r.stderr
    assert json.loads((case / "out" / "metrics.json").read_text())["run"]["master"] == "jacobi"
    assert leftovers(case) == []


# --------------------------------------------------------------------------- rows 6, 7

def start_run(case, out, text=LONG, extra=()):
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli", "run", str(write(case, text)),
                             "--out", str(out), "--no-plot", *extra], cwd=case,
                            env=env_for(case), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    return proc


def wait_for(predicate, timeout=60.0):
    t0 = time.monotonic()
    while not predicate():
        if time.monotonic() - t0 > timeout:
            raise AssertionError("timed out")
        time.sleep(0.02)


def fmus_extracted(case):
    return any(p.name.startswith("modalcat-fmus-") for p in (case / "tmp").iterdir())


@pytest.mark.parametrize("sig,rc", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
@pytest.mark.parametrize("delay", [0.0, 1.0])   # initialisation, stepping
def test_signals_end_with_one_line_and_no_leftovers(case, sig, rc, delay):
    """Rows 6-7: SIGINT / SIGTERM mid-run (was a traceback and rc 1 in 6 of 10 runs): one line,
    rc 128 + n, the previous results untouched, no extracted or temporary directory left."""
    out = case / "out"
    out.mkdir()
    (out / "metrics.json").write_text("previous")
    proc = start_run(case, out)
    wait_for(lambda: fmus_extracted(case))
    time.sleep(delay)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == rc, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and signal.Signals(sig).name in lines[0], err
    assert (out / "metrics.json").read_text() == "previous"
    assert leftovers(case) == []


def _dead_pid():
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


def test_leftovers_of_killed_runs_are_cleaned_by_the_next_run(case):
    """Row 7: after SIGKILL, the extracted FMUs stay; the next run removes them and the other
    entries of dead owners (hidden result and old directories, cache build directories), and
    keeps those of a live process."""
    out = case / "out"
    proc = start_run(case, out)
    wait_for(lambda: fmus_extracted(case))
    proc.kill()
    proc.communicate(timeout=60)
    assert fmus_extracted(case)                               # what a kill leaves
    dead, host = _dead_pid(), tempdirs.owner_tag(0).split(".", 1)[1]
    from cosim.fmus.build import default_cache_dir
    cache = default_cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    planted = [case / f".out.tmp-{dead}.{host}-0a", case / f".out.old-{dead}.{host}-0b",
               cache / f".build-{dead}.{host}-0c", case / "tmp" / f"modalcat-build-{dead}.{host}-0d"]
    live = case / f".out.tmp-{os.getpid()}.{host}-0e"
    other_host = case / f".out.tmp-{dead}.elsewhere-0f"
    for p in planted + [live, other_host]:
        p.mkdir()
    r = modalcat("run", write(case, scenario_text()), "--out", out, "--no-plot", case=case)
    assert r.returncode == 0, r.stderr
    assert not fmus_extracted(case)
    assert [p for p in planted if p.exists()] == []
    assert live.is_dir() and other_host.is_dir()
    assert (out / "metrics.json").is_file()


def test_kill_between_two_renames_is_repaired(tmp_path):
    """Where the exchange is not available the results move through .NAME.old-<owner>: a run
    killed between the renames leaves no NAME; the next run renames the old results back."""
    dst = tmp_path / "out"
    old = tmp_path / f".out.old-{_dead_pid()}.{tempdirs.owner_tag(0).split('.', 1)[1]}-0a"
    (old / "out").mkdir(parents=True)
    (old / "out" / "metrics.json").write_text("old results")
    tempdirs.repair_dir(dst)
    assert (dst / "metrics.json").read_text() == "old results"
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


# --------------------------------------------------------------------------- row 13

def test_a_second_writer_is_refused_at_once(case):
    """Row 13: while run A writes --out, run B on the same --out fails at once with one line
    (exit 2), not after its run; A, then interrupted, leaves the earlier results as they were and
    no hidden entry (lock, .tmp-, .old-) behind."""
    out = case / "out"
    r = modalcat("run", write(case, scenario_text(), "first.toml"), "--out", out, "--no-plot",
                 case=case)
    assert r.returncode == 0, r.stderr
    first = (out / "metrics.json").read_text()
    a = start_run(case, out)                         # LONG: minutes if not interrupted
    try:
        wait_for(lambda: (case / ".out.lock").exists())
        b = modalcat("run", write(case, scenario_text(), "b.toml"), "--out", out, "--no-plot",
                     case=case)
        one_line_error(b, "--out", str(out), "being written by another run")
    finally:
        a.send_signal(signal.SIGINT)
        a.communicate(timeout=60)
    assert a.returncode == 130
    assert (out / "metrics.json").read_text() == first
    assert leftovers(case) == []


READER = """
import os, sys
dst, stop = sys.argv[1], sys.argv[2]
seen = missed = 0
while not os.path.exists(stop):
    seen += 1
    missed += not (os.path.isfile(dst + "/a.txt") and os.path.isfile(dst + "/b.txt"))
print(seen, missed)
"""


def test_replacement_is_atomic_for_a_reader(tmp_path):
    """Row 13: 300 replacements of a result directory while another process polls it: the
    reader finds both files at every poll (with two renames it misses them between the two)."""
    dst, stop = tmp_path / "out", tmp_path / "stop"

    def version(k):
        new = tempdirs.make_dir(tmp_path, ".out.tmp-")
        (new / "a.txt").write_text(str(k))
        (new / "b.txt").write_text(str(k))
        tempdirs.replace_dir(new, dst)

    version(0)
    reader = subprocess.Popen([sys.executable, "-c", READER, str(dst), str(stop)],
                              stdout=subprocess.PIPE, text=True)
    try:
        time.sleep(0.3)                              # the reader is polling
        for k in range(1, 301):
            version(k)
    finally:
        stop.touch()
        out, _ = reader.communicate(timeout=60)
    seen, missed = map(int, out.split())
    assert seen > 1000 and missed == 0
    assert (dst / "a.txt").read_text() == "300"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "stop"]


# --------------------------------------------------------------------------- row 14

def test_directories_and_files_follow_the_umask(case):
    """Row 14: under umask 027 the result directory is 0750 and its files 0640, the fresh FMU
    cache build 0750 with 0640 FMUs, the SSP package 0640 (were 0700 / 0600)."""
    env = env_for(case, XDG_CACHE_HOME=str(case / "cache"))
    s = write(case, scenario_text())
    r = modalcat("run", s, "--out", case / "out", "--no-plot", case=case, env=env, umask=0o027)
    assert r.returncode == 0, r.stderr
    mode = lambda p: p.stat().st_mode & 0o777  # noqa: E731
    assert mode(case / "out") == 0o750
    assert {mode(p) for p in (case / "out").iterdir()} == {0o640}
    builds = [p for p in (case / "cache" / "modalcat" / "fmus").iterdir()]
    assert len(builds) == 1 and mode(builds[0]) == 0o750
    assert {mode(p) for p in builds[0].iterdir()} == {0o640}
    r = modalcat("export-ssp", s, case / "s.ssp", case=case, env=env, umask=0o027)
    assert r.returncode == 0, r.stderr
    assert mode(case / "s.ssp") == 0o640


# --------------------------------------------------------------------------- many processes

@pytest.mark.slow
def test_fifty_processes_load_both_fmus_without_abnormal_exit(tmp_path):
    """50 CLI co-simulations (1 span, 10 Hz, 0.1 s), two at a time: every one exits 0 and
    writes the same metrics (bitwise identical runs)."""
    write_toml(tmp_path / "cat.toml", short_catenary_dict(1))
    (tmp_path / "s.toml").write_text(
        scenario_text(fc=10.0, duration=0.1).replace("end_m = 24.0", "end_m = 6.0")
        .replace("start_m = 20.0", "start_m = 1.0"))
    (tmp_path / "tmp").mkdir()

    def one(i):
        r = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "s.toml", "--no-plot",
                            "--out", f"out{i}"], cwd=tmp_path, capture_output=True, text=True,
                           timeout=300, env=dict(os.environ, TMPDIR=str(tmp_path / "tmp")))
        return r.returncode, r.stderr

    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(one, range(50)))
    assert [rc for rc, _ in results] == [0] * 50, [e for rc, e in results if rc][:1]
    metrics = {json.dumps(json.loads((tmp_path / f"out{i}" / "metrics.json").read_text())["pantographs"])
               for i in range(50)}
    assert len(metrics) == 1
    assert list((tmp_path / "tmp").iterdir()) == []


@pytest.mark.parametrize("path", PATHS)
def test_an_analysis_window_without_a_support_is_refused_before_the_run(case, path):
    """The uplift at the supports is taken over the registration arms of the window (the 3-span
    section has them at 0, 60, 120, 180 m): a window 20-24 m holds none, so both paths refuse
    it with one line naming the key and the nearest arms, and write nothing (the co-simulation
    used to report 0 mm, the monolithic path to end in a traceback)."""
    s = write(case, scenario_toml(duration_s=0.35, start_m="20.0", end_m="24.0"))
    r = modalcat("run", s, "--no-plot", "--out", case / "out", *path, case=case)
    one_line_error(r, "analysis.end_m = 24.0", "no registration arm", "0 m and 60 m")
    assert not (case / "out").exists()


@pytest.mark.parametrize("path", PATHS)
def test_droppers_too_stiff_for_the_macro_step_are_one_line(case, path):
    """10 MN/m droppers with 1 ms steps (60 Hz modes): the slack droppers at the end of a step
    have no unique answer (fmu_catenary.model.dropper_step_ratio 1.21). Before: 'dropper active
    set did not converge' at t = 0.034 s, a traceback on the monolithic path. Now one line
    (before the first step on the monolithic path, when droppers first slacken through the
    FMUs), naming the catenary file, the stiffness and the longest step, exit 2, no results;
    0.5 ms steps run."""
    write_toml(case / "cat.toml", short_catenary_dict(3, {("droppers", "stiffness_N_per_m"): 1e7}))
    def text(h):
        return scenario_toml(macro_step_s=h, f_cutoff_hz=60.0, duration_s=0.4, F_static=120.0,
                             start_m="0.0", end_m="24.0")
    r = modalcat("run", write(case, text(1e-3)), "--out", case / "out", "--no-plot", *path, case=case)
    one_line_error(r, "cat.toml", "droppers.stiffness_N_per_m = 1e+07", "simulation.macro_step_s")
    assert not (case / "out").exists() and leftovers(case) == []
    r = modalcat("run", write(case, text(5e-4)), "--out", case / "out", "--no-plot", *path, case=case)
    assert r.returncode == 0, r.stderr


def test_an_interrupt_landing_in_a_finaliser_is_remembered_not_printed(monkeypatch):
    """A SIGINT that lands in a finaliser (a generator's close, a __del__: Python prints
    "Exception ignored in ..." for what it cannot propagate, seen when the signal came while
    fmpy parsed a modelDescription) is remembered for the exit status and not printed;
    any other exception of a finaliser still goes to the hook that was there before."""
    import gc
    import sys

    from cosim.process import signals

    class Finaliser:
        def __init__(self, exc):
            self.exc = exc

        def __del__(self):
            raise self.exc

    seen = []
    previous = signals.handle_signals()
    monkeypatch.setattr(signals._unraisable, "previous", lambda u: seen.append(u.exc_value))
    try:
        assert sys.unraisablehook is signals._unraisable
        signals._Signals.received = signal.SIGINT        # as on_signal records it
        Finaliser(signals.Interrupted(signal.SIGINT))
        gc.collect()
        assert seen == [] and signals.received_signal() == signal.SIGINT
        Finaliser(ValueError("a real error"))
        gc.collect()
        assert [str(e) for e in seen] == ["a real error"]
    finally:
        signals.handle_signals(armed=False)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
