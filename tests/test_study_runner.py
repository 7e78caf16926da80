"""Studies (cosim.study, ``modalcat study``) and the EN 50367 / TSI ENE criteria sets.

Short catenaries (3 spans) and short windows keep every study to seconds per variant."""
import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from conftest import ROOT, short_catenary_dict, write_toml
from cosim.assess import criteria
from cosim.cli import main
from cosim.study.variants import load_study
from cosim.study.runner import run_study
from cosim.inputs.tomlwrite import toml_dumps

BASE = """[simulation]
speed_kmh = 250.0
duration_s = 1.8
macro_step_s = 1.0e-3
master = "gauss-seidel"
[catenary]
file = "cat.toml"
[[pantograph]]
x0_m = 0.0
[pantograph.params]
F_static = 120.0
[analysis]
start_m = 60.0
end_m = 100.0
"""


def _setup(tmp_path, study_text, cat=None):
    write_toml(tmp_path / "cat.toml", cat or short_catenary_dict())
    (tmp_path / "base.toml").write_text(BASE)
    (tmp_path / "study.toml").write_text('[study]\nscenario = "base.toml"\n' + study_text)
    return tmp_path / "study.toml"


@pytest.fixture(scope="module")
def client():
    """One local cluster (2 single-threaded worker processes) for the studies of this module,
    listening on the loopback interface only (scheduler, workers and dashboard)."""
    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0",
                      silence_logs=40) as cluster, Client(cluster) as c:
        yield c


def _csv(path, drop=("wall_s",)):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return [{k: v for k, v in r.items() if k not in drop} for r in rows]


# --------------------------------------------------------------------------- criteria

def test_tsi_ac_criteria_against_hand_computed_limits():
    ac = criteria.find_set("TSI ENE AC")
    figs = {"name": "P1", "mean_N": 120.0, "std_N": 36.0, "stat_max_N": 228.0,
            "stat_min_N": 12.0, "max_N": 200.0, "min_N": 30.0, "uplift_max_mm": 50.0,
            "loss_of_contact_pct": 0.15}
    acc = criteria.evaluate_criteria([figs], ac, 250.0, {"steady_arm_free_space_mm": 100.0})
    rows = {r["criterion"]: r for r in acc["rows"]}
    assert rows["mean_force_max"]["high"] == pytest.approx(0.00097 * 250 ** 2 + 70)   # 130.625 N
    assert rows["mean_force_max"]["passed"] is True
    assert rows["std_max"]["high"] == pytest.approx(36.0)       # 0.3 * 120 N: sigma = 36 N is on it
    assert rows["std_max"]["passed"] is True
    assert rows["steady_arm_uplift"]["high"] == 50.0            # free space 100 mm / 2
    assert rows["steady_arm_uplift"]["passed"] is True
    assert rows["loss_of_contact"]["applicable"] and rows["loss_of_contact"]["passed"]
    assert not rows["loss_of_contact_low_speed"]["applicable"]
    assert acc["passed"] is True
    # just beyond each limit
    worse = dict(figs, mean_N=131.0, std_N=36.0 + 1e-9, uplift_max_mm=50.01)
    acc = criteria.evaluate_criteria([worse], ac, 250.0, {"steady_arm_free_space_mm": 100.0})
    failed = {r["criterion"] for r in acc["rows"] if r["passed"] is False}
    assert {"mean_force_max", "steady_arm_uplift"} <= failed and acc["passed"] is False
    # Fm - 3 sigma > 0 is strict: exactly 0 N fails
    zero = dict(figs, stat_min_N=0.0)
    rows = {r["criterion"]: r for r in criteria.evaluate_criteria([zero], ac, 250.0)["rows"]}
    assert rows["stat_min_positive"]["passed"] is False
    # at 200 km/h the Fm curve (v > 200 km/h) does not apply; below 160 km/h NQ <= 0.1 %
    rows = {r["criterion"]: r for r in criteria.evaluate_criteria([figs], ac, 200.0)["rows"]}
    assert not rows["mean_force_max"]["applicable"] and rows["mean_force_max"]["passed"] is None
    rows = {r["criterion"]: r for r in criteria.evaluate_criteria([figs], ac, 150.0)["rows"]}
    assert rows["loss_of_contact_low_speed"]["passed"] is False     # 0.15 % > 0.1 %
    assert not rows["loss_of_contact"]["applicable"]


def test_every_pantograph_is_assessed_and_the_sets_name_their_sources():
    ac = criteria.find_set("EN 50367 AC")          # alias
    assert ac.name == "TSI ENE AC"
    a = {"name": "A", "mean_N": 100.0, "std_N": 20.0, "stat_max_N": 160.0, "stat_min_N": 40.0,
         "max_N": 150.0, "min_N": 50.0, "uplift_max_mm": 30.0, "loss_of_contact_pct": 0.0}
    b = dict(a, name="B", std_N=40.0, stat_min_N=-20.0)
    acc = criteria.evaluate_criteria([a, b], ac, 300.0)
    assert {r["pantograph"] for r in acc["rows"]} == {"A", "B"}
    assert not acc["passed"]
    assert all(r["passed"] for r in acc["rows"] if r["pantograph"] == "A" and r["applicable"])
    for s in {s.name: s for s in criteria.criteria_sets().values()}.values():
        assert all(c.get("source") and "confirmed" in c for c in s.criteria)


def test_modalcat_run_assesses_a_criteria_set_at_any_speed(tmp_path):
    write_toml(tmp_path / "cat.toml", short_catenary_dict())
    (tmp_path / "s.toml").write_text(BASE.replace("250.0", "230.0") + '[acceptance]\n'
                                     'standard = "TSI ENE AC"\nsteady_arm_free_space_mm = 150.0\n')
    assert main(["run", str(tmp_path / "s.toml"), "--monolithic", "--no-plot",
                 "--out", str(tmp_path / "out")]) == 0
    doc = json.loads((tmp_path / "out" / "metrics.json").read_text())
    acc, p = doc["acceptance"], doc["pantographs"][0]
    assert acc["standard"] == "TSI ENE AC" and acc["speed_kmh"] == 230
    rows = {r["criterion"]: r for r in acc["rows"]}
    assert rows["mean_force_max"]["high"] == pytest.approx(0.00097 * 230 ** 2 + 70)
    assert rows["std_max"]["high"] == pytest.approx(0.3 * p["mean_N"])
    assert rows["steady_arm_uplift"]["high"] == 75.0
    assert acc["passed"] == all(r["passed"] for r in acc["rows"] if r["applicable"])


# --------------------------------------------------------------------------- building blocks

def test_toml_writer_round_trips_exactly():
    d = tomllib.loads(Path(ROOT / "fmu_catenary" / "data" / "en50318_2002.toml").read_text())
    d["droppers"]["height_offsets_m"] = [0.1 + 1e-17, -3.3e-3]
    d["stitch_wire"] = [{"length_m": 12.0, "mass_kg_per_m": 0.5, "tension_N": 2800}]
    s = tomllib.loads((ROOT / "scenarios" / "two_pantographs_250.toml").read_text())
    for x in (d, s):
        assert tomllib.loads(toml_dumps(x)) == x


def test_height_offsets_give_that_static_profile_at_the_droppers():
    """The dead-load initialisation finds the dropper lengths that put the contact wire at the
    design height plus the given offset at every dropper."""
    from fmu_catenary import CatenaryModel, catenary_from_dict
    d = short_catenary_dict()
    cat = catenary_from_dict(d)
    offsets = np.random.default_rng(3).normal(0.0, 0.02, len(cat.dropper_x))
    d["droppers"]["height_offsets_m"] = [float(v) for v in offsets]
    nominal, perturbed = CatenaryModel(cat, 30.0), CatenaryModel(catenary_from_dict(d), 30.0)
    h0 = np.array([nominal.static_height(x) for x in cat.dropper_x])
    h1 = np.array([perturbed.static_height(x) for x in cat.dropper_x])
    assert np.allclose(h0, 0.0, atol=1e-8)          # the shape tables interpolate to ~5 nm
    assert np.allclose(h1 - h0, offsets, atol=1e-8)
    assert not np.allclose(nominal.T0, perturbed.T0, rtol=1e-3)    # other dead loads do it


def test_fmu_build_cache_found_again_after_the_fmus_are_loaded():
    """Loading a pythonfmu FMU puts the package embedded in it (extracted to a temporary folder,
    without its slave module) into sys.modules.  The build used to find its source packages
    through sys.modules, so a second run in a process that had not imported them itself saw
    other sources, a new hash, and failed to rebuild (BuildError)."""
    code = ("import sys\n"
            "from cosim.fmus.build import cached_fmus, source_hash\n"
            "from cosim.engine.fmu_slave import FmuSlave\n"
            "assert 'fmu_catenary' not in sys.modules\n"
            "h1, fmus = source_hash(), cached_fmus()\n"
            "for name, path in fmus.items():\n"
            "    s = FmuSlave(str(path), name)\n"
            "    s.setup_experiment(); s.enter_initialization_mode(); s.exit_initialization_mode()\n"
            "    s.terminate(); s.close()\n"
            "embedded = sys.modules['fmu_pantograph'].__file__\n"
            "assert 'resources' in embedded, embedded\n"
            "assert source_hash() == h1 and cached_fmus() == fmus\n"
            "print('ok')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.startswith("ok")


def test_run_scenario_cosim_any_number_of_times_in_one_process(tmp_path):
    from cosim.run.cosimulation import run_scenario_cosim
    from cosim.inputs.scenario import load_scenario
    write_toml(tmp_path / "cat.toml", short_catenary_dict())
    (tmp_path / "s.toml").write_text(BASE.replace("1.8", "1.3").replace("end_m = 100.0", "end_m = 80.0"))
    s = load_scenario(tmp_path / "s.toml")
    a, b, c = (run_scenario_cosim(s) for _ in range(3))
    assert (a.F == b.F).all() and (b.F == c.F).all() and a.F.max() > 0


def test_bad_study_is_one_line_exit_2_nothing_written(tmp_path, capsys):
    f = _setup(tmp_path, '[[vary]]\nkey = "simulation.speed_kmh"\nvalues = [250.0, -10.0]\n')
    assert main(["study", str(f), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "speed_kmh" in err and "-10.0" in err
    assert not (tmp_path / "out").exists()
    (tmp_path / "study.toml").write_text('[study]\nscenario = "base.toml"\n[[vary]]\n'
                                         'key = "catenary.contact_wire.tension_N"\nvalues = [0.0]\n')
    assert main(["study", str(f), "--out", str(tmp_path / "out")]) == 2
    assert "tension_N" in capsys.readouterr().err and not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- studies

def test_each_row_has_exactly_the_figures_of_modalcat_run_on_that_variant(tmp_path, client):
    f = _setup(tmp_path, 'mode = "one-at-a-time"\n[acceptance]\nstandard = "TSI ENE AC"\n'
               '[[vary]]\nkey = "simulation.speed_kmh"\nvalues = [230.0]\n'
               '[[vary]]\nkey = "pantograph.params.F_static"\nvalues = [100.0]\n'
               '[[vary]]\nkey = "catenary.contact_wire.tension_N"\nvalues = [22000.0]\n')
    study = load_study(f, out_dir=tmp_path / "out")
    assert len(study.variants) == 4
    doc = run_study(study, client=client, plot=False)
    assert doc["summary"] == {**doc["summary"], "ok": 4, "failed": 0}
    rows = _csv(tmp_path / "out" / "study.csv")
    means = set()
    for v, r, row in zip(study.variants, doc["variants"], rows):
        vdir = tmp_path / "out" / "variants" / v.id
        # workers pin BLAS to one thread: the same here, or the summation order differs (~1e-13)
        with threadpool_limits(1):
            assert main(["run", str(vdir / "scenario.toml"), "--no-plot", "--out", str(vdir / "run")]) == 0
        m = json.loads((vdir / "run" / "metrics.json").read_text())
        assert r["figures"] == m["pantographs"]                     # exactly, every figure
        assert r["acceptance"] == m["acceptance"]
        for key, value in m["pantographs"][0].items():
            if key != "name":
                assert float(row[key]) == value                     # study.csv carries them exactly
        means.add(r["figures"][0]["mean_N"])
    assert len(means) == 4                                           # every variant differs
    spec = tomllib.loads(study.variants[3].catenary_toml)
    assert spec["contact_wire"]["tension_N"] == 22000.0


def _mc_study(tmp_path, sigma, samples=2, seed=7):
    return _setup(tmp_path, f'monolithic = true\n[monte_carlo]\nsamples = {samples}\nseed = {seed}\n'
                  f'height_sigma_mm = {sigma}\n')


def test_monte_carlo_same_seed_same_study_and_zero_sigma_is_nominal(tmp_path, client):
    f = _mc_study(tmp_path, 15.0)
    a = run_study(load_study(f, out_dir=tmp_path / "a"), client=client, plot=True)
    b = run_study(load_study(f, out_dir=tmp_path / "b"), n_workers=1, plot=False)
    assert _csv(tmp_path / "a" / "study.csv") == _csv(tmp_path / "b" / "study.csv")
    fa = [r["figures"] for r in a["variants"]]
    assert fa == [r["figures"] for r in b["variants"]] and fa[0] != fa[1]
    # the nominal geometry, run directly, and sigma = 0: identical figures
    from cosim.run.monolithic import run_monolithic
    from cosim.assess.evaluate import evaluate
    from cosim.inputs.scenario import load_scenario
    base = load_scenario(tmp_path / "base.toml")
    with threadpool_limits(1):
        nominal, _ = evaluate(run_monolithic(base), base)
    assert fa[0] != nominal                                  # 15 mm errors change the figures
    f0 = _mc_study(tmp_path, 0.0)
    z = run_study(load_study(f0, out_dir=tmp_path / "z"), client=client, plot=False)
    assert [r["figures"] for r in z["variants"]] == [nominal, nominal]


def test_killed_study_resumes_to_the_same_csv(tmp_path, client):
    f = _setup(tmp_path, 'monolithic = true\n[[vary]]\nkey = "simulation.speed_kmh"\n'
               'start = 200\nstop = 300\nstep = 20\n')
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "cosim.cli", "study", str(f), "--out", str(out), "--workers", "1"]
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)
    deadline = time.time() + 240
    while len(list(out.glob("variants/*/result.json"))) < 2 and time.time() < deadline:
        time.sleep(0.1)
    os.killpg(p.pid, signal.SIGKILL)                      # client, scheduler and workers at once
    p.wait()
    kept = {r: r.read_text() for r in out.glob("variants/*/result.json")}
    assert 2 <= len(kept) < 6 and not (out / "study.csv").exists()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert all(path.read_text() == text for path, text in kept.items())   # not run again
    ref = run_study(load_study(f, out_dir=tmp_path / "ref"), client=client, plot=False)
    assert ref["summary"]["ok"] == 6
    assert _csv(out / "study.csv") == _csv(tmp_path / "ref" / "study.csv")
    assert (out / "study.png").stat().st_size > 0


def test_study_on_a_separately_started_dask_cluster(tmp_path, client):
    f = _setup(tmp_path, '[[vary]]\nkey = "simulation.speed_kmh"\nvalues = [220.0, 260.0]\n')
    local = run_study(load_study(f, out_dir=tmp_path / "local"), client=client, plot=False)
    sched_file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "dask"]
    procs = [subprocess.Popen(dask + ["scheduler", "--host", "127.0.0.1", "--port", "0",
                                      "--no-dashboard", "--scheduler-file", str(sched_file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.time() + 60
        while not sched_file.exists() and time.time() < deadline:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for _ in range(2):
            procs.append(subprocess.Popen(dask + ["worker", address, "--nthreads", "1",
                                                  "--no-dashboard"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client
        with Client(address, timeout=30) as c:
            c.wait_for_workers(2, timeout=60)
            assert len(c.scheduler_info()["workers"]) == 2
        remote = run_study(load_study(f, out_dir=tmp_path / "remote"), scheduler=address, plot=False)
    finally:
        for p in reversed(procs):
            p.send_signal(signal.SIGINT)
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
    assert [r["figures"] for r in remote["variants"]] == [r["figures"] for r in local["variants"]]
    assert _csv(tmp_path / "remote" / "study.csv") == _csv(tmp_path / "local" / "study.csv")


def test_failing_variant_records_its_error_and_the_others_go_on(tmp_path, client):
    # a valid catenary description whose static droppers come out too short fails only in the
    # model set-up (the dead-load solution), i.e. in its worker
    f = _setup(tmp_path, 'monolithic = true\n[[vary]]\nkey = "catenary.section.encumbrance_m"\n'
               'values = [1.2, 0.2]\n')
    study = load_study(f, out_dir=tmp_path / "out")
    doc = run_study(study, client=client, plot=True)
    ok, bad = doc["variants"]
    assert ok["status"] == "ok" and bad["status"] == "failed"
    assert "encumbrance" in bad["error"] and "\n" not in bad["error"]
    rows = _csv(tmp_path / "out" / "study.csv")
    assert rows[1]["status"] == "failed" and rows[1]["mean_N"] == ""
    assert math.isfinite(float(rows[0]["mean_N"]))


def test_measured_height_profile_is_interpolated_at_the_droppers(tmp_path):
    f = _setup(tmp_path, '[monte_carlo]\nheight_profile_csv = "profile.csv"\n')
    # a linear profile 0 mm at x = 0 to 18 mm at x = 180 m: 0.1 mm per m
    (tmp_path / "profile.csv").write_text("x_m,height_mm\n# measured\n0,0\n90,9.0\n180,18.0\n")
    study = load_study(f, out_dir=tmp_path / "out")
    assert len(study.variants) == 1 and study.kind == "monte_carlo"
    cat = tomllib.loads(study.variants[0].catenary_toml)
    xs = [i * 60.0 + p for i in range(3) for p in cat["droppers"]["positions_m"]]
    assert cat["droppers"]["height_offsets_m"] == pytest.approx([1e-4 * x for x in xs], abs=1e-15)
    (tmp_path / "profile.csv").write_text("x_m,height_mm\n10,0\n180,18.0\n")    # misses x = 4 m
    with pytest.raises(Exception, match="height_profile_csv"):
        load_study(f, out_dir=tmp_path / "out")
