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
