"""The local cluster of `modalcat study` (cosim.study.cluster): its fork server can start before
anything heavy is imported, and its workers, started with the clean-up plugin, leave nothing
in $TMPDIR."""
import json
import os
import subprocess
import sys

from conftest import ROOT
from test_study_runner import _setup

ENV = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")


def test_the_fork_server_starts_before_numpy_and_dask_are_imported():
    """`modalcat study` starts the workers' fork server first: the module that does it imports
    neither numpy nor Dask (they are the ~1.5 s the fork server spends meanwhile)."""
    code = ("import sys; import cosim.study.cluster as c; "
            "print(sorted(m for m in ('numpy', 'scipy', 'distributed', 'dask', 'fmu_catenary', "
            "'cosim.study.runner') if m in sys.modules)); print(callable(c.start_fork_server))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV,
                         timeout=60, check=True).stdout.split()
    assert out == ["[]", "True"]


def test_the_workers_are_forked_with_the_garbage_collector_as_usual_and_the_preload_frozen():
    """The fork server imports without the garbage collector's full collections
    (worker_preload) and restores its thresholds once everything is imported
    (worker_preloaded): a process forked from it collects with Python's thresholds (else a
    worker would hardly ever free old cyclic garbage), and the objects of the preload are in
    the permanent generation (so its collections skip them); the study's own process keeps
    its collector as it was."""
    code = ("import gc, multiprocessing as mp; from cosim.study.cluster import start_fork_server; "
            "assert start_fork_server(); pool = mp.get_context('forkserver').Pool(1); "
            "print(pool.apply(gc.isenabled), pool.apply(gc.get_threshold) == gc.get_threshold(), "
            "pool.apply(gc.get_freeze_count), gc.isenabled(), gc.get_freeze_count()); "
            "pool.close(); pool.join()")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV,
                         timeout=120, check=True).stdout.split()
    assert out[:2] == ["True", "True"] and int(out[2]) > 50_000 and out[3:] == ["True", "0"], out


def test_a_study_called_from_python_leaves_the_callers_garbage_collector_alone(tmp_path):
    """A `modalcat` command freezes its objects for the collector when the process ends (its exit
    skips the collection over them); cosim.cli.main called from Python code (here: bad input,
    exit 2) leaves the host's collector as it was."""
    import gc
    from cosim.cli import main
    f = _setup(tmp_path, 'monolithic = true\n[[vary]]\nkey = "simulation.speed_kmh"\n'
               'values = [220.0]\n')
    frozen = gc.get_freeze_count()
    assert main(["study", str(f), "--out", str(tmp_path / "out"), "--workers", "0"]) == 2
    assert gc.isenabled() and gc.get_freeze_count() == frozen


def test_a_local_study_leaves_no_worker_directory_in_tmpdir(tmp_path):
    """Each local worker writes its catenary and scenario files under $TMPDIR/modalcat-worker-*;
    a forked worker ends with os._exit (no atexit), so the plugin it starts with removes them at
    its teardown: after the study, $TMPDIR holds none of them."""
    f = _setup(tmp_path, 'monolithic = true\n[[vary]]\nkey = "simulation.speed_kmh"\n'
               'values = [220.0, 260.0, 280.0]\n')
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    run = subprocess.run([sys.executable, "-m", "cosim.cli", "study", str(f), "--out",
                          str(tmp_path / "out"), "--workers", "2"], capture_output=True, text=True,
                         env=dict(ENV, TMPDIR=str(tmp)), timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    doc = json.loads((tmp_path / "out" / "study.json").read_text())
    assert doc["summary"]["ok"] == 3
    assert not [p.name for p in tmp.iterdir() if p.name.startswith("modalcat-worker-")]


def _planned_end(costs, slots):
    """The end of the greedy schedule of ``costs`` in this order on ``slots`` workers (each
    next one to the worker free first)."""
    free = [0] * slots
    for c in costs:
        free[free.index(min(free))] += c
    return max(free)


def test_the_submission_order_plans_the_speed_sweep_to_end_within_one_percent_of_the_best_split(tmp_path):
    """The shipped sweep's 13 variants on 2 workers: the longest first ends with the last (short)
    variant alone; the submission order is a permutation of the variants that, scheduled
    greedily, ends within 1 % of the best split of their costs in two (found by trying every
    subset), 6 % before the longest first, and never later than it on 3 and 4 workers."""
    from cosim.study.runner import OVERHEAD_STEPS, submission_order
    from cosim.study.variants import load_study
    study = load_study(ROOT / "studies" / "speed_sweep_en50318_2002.toml", out_dir=tmp_path / "o")
    costs = {v.id: v.steps + OVERHEAD_STEPS for v in study.variants}
    longest_first = sorted(costs.values(), reverse=True)
    total = sum(costs.values())
    best_split = min(max(s, total - s) for s in (
        sum(c for i, c in enumerate(longest_first) if mask >> i & 1) for mask in range(1 << 13)))
    order = submission_order(study.variants, 2)
    assert sorted(v.id for v in order) == sorted(costs)
    planned = _planned_end([costs[v.id] for v in order], 2)
    assert planned <= 1.01 * best_split
    assert _planned_end(longest_first, 2) > 1.05 * planned          # 6 %: 0.3 s of 5.5 s
    for slots in (3, 4):
        order = submission_order(study.variants, slots)
        assert sorted(v.id for v in order) == sorted(costs)
        assert _planned_end([costs[v.id] for v in order], slots) <= _planned_end(longest_first, slots)
    one = submission_order(study.variants, 1)                   # one worker: the longest first
    assert [costs[v.id] for v in one] == longest_first


def test_the_local_cluster_takes_the_tasks_before_its_workers_start_and_gives_each_its_share():
    """cosim.study.cluster.local_cluster calls ``submit`` with a connected client while the
    scheduler has no worker yet (the tasks wait there; each worker takes one as it
    registers), then returns with its workers started: each single-threaded, with the memory
    limit LocalCluster(n_workers=2) gives (half of the memory) and the names 0 and 1."""
    code = r'''
import json, logging
from distributed.worker_memory import parse_memory_limit
from cosim.study import runner
seen = {}
def submit(client):
    seen["workers"] = len(client.scheduler_info()["workers"])
    seen["future"] = client.submit(sum, [6, 36], key="forty-two")
client, cluster = runner._client(None, 2, submit=submit)
try:
    info = client.scheduler_info()["workers"].values()
    print(json.dumps({"before": seen["workers"], "result": seen["future"].result(timeout=60),
                      "nthreads": sorted(w["nthreads"] for w in info),
                      "names": sorted(str(w["name"]) for w in info),
                      "limits": sorted(w["memory_limit"] for w in info),
                      "auto": parse_memory_limit("auto", 1, 2, logger=logging.getLogger())}))
finally:
    runner._close(client, cluster, 20)
'''
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV,
                         timeout=180)
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.splitlines()[-1])
    assert out["before"] == 0 and out["result"] == 42
    assert out["nthreads"] == [1, 1] and out["names"] == ["0", "1"]
    assert out["limits"] == [out["auto"]] * 2


def test_a_local_worker_that_cannot_start_ends_the_study_start_at_once():
    """A worker process that fails to start (here: the forked child cannot find the main
    script it must re-import, ``<stdin>``) makes the start of the local cluster raise, after
    the tasks were handed over, instead of leaving the study waiting for a worker; nothing
    of the cluster is left running."""
    code = ("import cosim.study.runner as r\n"
            "try:\n"
            "    r._client(None, 1, submit=lambda c: c.submit(sum, [1, 2]))\n"
            "    print('STARTED')\n"
            "except RuntimeError as exc:\n"
            "    print('RAISED', exc)\n")
    run = subprocess.run([sys.executable, "-"], input=code, capture_output=True, text=True,
                         env=ENV, timeout=120)
    assert run.returncode == 0 and run.stdout.split("\n")[-2] == "RAISED Nanny failed to start.", \
        (run.stdout, run.stderr[-2000:])
