"""BLAS thread counts of the catenary core: the set-up may use every core, stepping uses one.

A step's matrices are small (a few hundred by a few thousand), so more BLAS threads save little
and, with several runs or FMUs on one machine, oversubscribe its cores (OpenBLAS threads spin:
two parallel runs with 2 threads each on 2 cores ran 3-4x slower than alone).

- ``MODALCAT_BLAS_THREADS`` (default 1): the BLAS thread count a ``CatenaryModel`` sets for the
  whole process when its set-up ends, which its steps then run with; 0 leaves the BLAS alone.
- ``MODALCAT_SETUP_THREADS`` (default: the idle cores, i.e. the cores this process may use less
  the 1-minute load average, at least 1): the count during the set-up; the previous count is
  restored after it. 0 leaves the BLAS alone. On a busy machine more threads than idle cores
  make a set-up several times slower, not faster.

Setting the count per step would cost ~30 us a step (threadpoolctl), half a step; it is set
once, so code that changes the BLAS threads afterwards changes those of the steps too.
Uses threadpoolctl; without it installed, the BLAS runs as the environment configured it.
"""
from __future__ import annotations

import contextlib
import os

try:
    from threadpoolctl import ThreadpoolController
except ImportError:                      # a host Python without it: leave the BLAS as it is
    ThreadpoolController = None

_controller = None


def env_count(name: str, default: int) -> int:
    """Thread count from environment variable ``name`` (an integer >= 0), else ``default``."""
    raw = os.environ.get(name, "").strip()
    if not raw:
        return default
    try:
        n = int(raw)
    except ValueError:
        n = -1
    if n < 0:
        raise ValueError(f"environment variable {name} = {raw!r}: must be an integer >= 0 (0 = leave the BLAS alone)")
    return n


def _blas():
    global _controller
    if ThreadpoolController is None:
        return None
    if _controller is None:
        _controller = ThreadpoolController()
    return _controller.select(user_api="blas")


def pin(n: int) -> None:
    """Set every loaded BLAS to ``n`` threads (0: leave them alone)."""
    blas = _blas() if n > 0 else None
    if blas is not None:
        blas.limit(limits=n)        # kept: the returned context is never exited


@contextlib.contextmanager
def limited(n: int):
    """Run the block with ``n`` BLAS threads (0: as configured), then restore the count."""
    blas = _blas() if n > 0 else None
    if blas is None:
        yield
    else:
        with blas.limit(limits=n):
            yield


def step_threads() -> int:
    return env_count("MODALCAT_BLAS_THREADS", 1)


def setup_threads() -> int:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    busy = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    return env_count("MODALCAT_SETUP_THREADS", max(1, cores - round(busy)))
