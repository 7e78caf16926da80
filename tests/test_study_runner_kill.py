"""A study on a user's Dask cluster survives a killed worker and a killed scheduler: the
command ends (no hang, exit 1, one line saying how to resume and no traceback) with the
unfinished variants "missing" in study.csv, keeps every finished variant, and a rerun on a new
cluster resumes to the study.csv of an uninterrupted study."""
import json
import signal
import subprocess
import sys
import time

from cosim.study.variants import load_study
from cosim.study.runner import run_study
from test_study_runner import _csv, _setup, client  # noqa: F401  (client: the module's local cluster)

DASK = [sys.executable, "-m", "dask"]


def _cluster(tmp_path, tag):
    """A `dask scheduler` and 2 `dask worker` processes; (address, [scheduler, worker, worker])."""
    sched_file = tmp_path / f"scheduler-{tag}.json"
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    procs = [subprocess.Popen(DASK + ["scheduler", "--host", "127.0.0.1", "--port", "0",
                                      "--no-dashboard", "--scheduler-file", str(sched_file)],
                              **quiet)]
    deadline = time.time() + 60
    while not sched_file.exists() and time.time() < deadline:
        time.sleep(0.1)
    address = json.loads(sched_file.read_text())["address"]
    for _ in range(2):
        procs.append(subprocess.Popen(DASK + ["worker", address, "--nthreads", "1",
                                              "--no-dashboard"], **quiet))
    from distributed import Client
    with Client(address, timeout=30) as c:
        c.wait_for_workers(2, timeout=60)
    return address, procs


def _stop(procs):
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _results(out):
    return list(out.glob("variants/*/result.json"))


def _wait_for(out, n, proc, timeout=120):
    deadline = time.time() + timeout
    while len(_results(out)) < n and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert len(_results(out)) >= n, "the study made no progress"


def test_killed_worker_and_killed_scheduler_then_resume(tmp_path, client):
    f = _setup(tmp_path, '[[vary]]\nkey = "simulation.speed_kmh"\n'
               'start = 200\nstop = 300\nstep = 10\n')
    out = tmp_path / "out"
    address, procs = _cluster(tmp_path, "first")
    cmd = [sys.executable, "-m", "cosim.cli", "study", str(f), "--out", str(out)]
    try:
        study = subprocess.Popen(cmd + ["--scheduler", address], stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
        _wait_for(out, 2, study)
        procs[1].kill()                                   # a worker dies: its work moves on
        _wait_for(out, 4, study)
        procs[0].kill()                                   # the scheduler dies
        stdout, stderr = study.communicate(timeout=120)   # ends: no hang
    finally:
        _stop(procs)
    assert study.returncode == 1, stderr[-2000:]
    assert "Traceback" not in stderr and "run the same command again to resume" in stderr
    kept = {r: r.read_text() for r in _results(out)}
    assert 4 <= len(kept) < 11
    assert all(json.loads(t)["status"] == "ok" for t in kept.values())  # only finished ones
    rows = _csv(out / "study.csv")                        # complete: the others not run yet
    assert len(rows) == 11 and sum(r["status"] == "missing" for r in rows) == 11 - len(kept)

    address, procs = _cluster(tmp_path, "second")
    try:
        r = subprocess.run(cmd + ["--scheduler", address], capture_output=True, text=True,
                           timeout=300)
    finally:
        _stop(procs)
    assert r.returncode == 0, r.stderr[-2000:]
    assert all(path.read_text() == text for path, text in kept.items())   # not run again
    ref = run_study(load_study(f, out_dir=tmp_path / "ref"), client=client, plot=False)
    assert ref["summary"]["ok"] == 11
    assert _csv(out / "study.csv") == _csv(tmp_path / "ref" / "study.csv")
