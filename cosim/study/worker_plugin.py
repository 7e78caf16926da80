"""The local workers' clean-up, a Dask WorkerPlugin each worker is started with
(cosim.study.cluster.local_cluster): a forked worker process ends with os._exit, which runs no
atexit handler, so its teardown removes what it wrote in $TMPDIR (cosim.study.runner's
worker directory, the FMUs it unpacked).  A module of its own: the worker's start unpickles it
by name, and it imports ``distributed`` (~0.4 s), which cosim.study.runner does not."""
from distributed import WorkerPlugin


class Cleanup(WorkerPlugin):
    name = "modalcat-cleanup"

    def teardown(self, worker):
        from cosim.study.runner import _cleanup_worker
        _cleanup_worker()
