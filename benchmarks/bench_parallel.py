"""Benchmark: two runs in parallel against one alone (BLAS threads under control).

    python benchmarks/bench_parallel.py [--spans 25] [--duration 4] [--threads 1 2] [--rounds 2]

The case of ``bench_lengths.py`` (EN 50318:2002 catenary with ``--spans`` spans, monolithic at
250 km/h), set-up from a warm cache so the stepping is what is compared. For each stepping BLAS
thread count (``MODALCAT_BLAS_THREADS``), alternately: one run alone, then two started together;
repeated ``--rounds`` times. Prints the stepping wall time per simulated second of each run and
the ratio of the slower parallel run to the faster solo run (target: <= 1.3 with 1 thread), and
the same for the CPU time of the runs (all their threads): on a machine that others load, wall
times also measure the others, while CPU time inflates only when a run's own BLAS threads spin
against each other or against the other run's.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_lengths import CASE, ROOT, run_case  # noqa: E402


def together(k, n_spans, duration, cache_home, threads):
    """k runs started at once; their stepping times per simulated second."""
    env = dict(os.environ, XDG_CACHE_HOME=str(cache_home), MODALCAT_BLAS_THREADS=str(threads))
    procs = [subprocess.Popen([sys.executable, "-c", CASE, str(ROOT), str(n_spans), str(duration)],
                              env=env, stdout=subprocess.PIPE, text=True) for _ in range(k)]
    out = [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
    return [(r["step_s_per_sim_s"], r["step_cpu_s_per_sim_s"]) for r in out]


def ratios(solo, pair, i):
    a, b = sorted(s[i] for s in solo), sorted(p[i] for p in pair)
    return (f"alone {' '.join(f'{v:.3f}' for v in a)}; two in parallel {' '.join(f'{v:.3f}' for v in b)}; "
            f"slowest parallel / fastest alone {b[-1] / a[0]:.2f}, median / median {b[len(b) // 2] / a[len(a) // 2]:.2f}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--spans", type=int, default=25)
    ap.add_argument("--duration", type=float, default=4.0, help="simulated seconds [s]")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        run_case(ROOT, args.spans, 0.01, cache)               # warm the set-up cache
        for threads in args.threads:
            solo, pair = [], []
            for _ in range(args.rounds):
                solo += together(1, args.spans, args.duration, cache, threads)
                pair += together(2, args.spans, args.duration, cache, threads)
            print(f"BLAS threads {threads}, stepping wall s per simulated s: {ratios(solo, pair, 0)}")
            print(f"BLAS threads {threads}, stepping CPU s per simulated s: {ratios(solo, pair, 1)}")


if __name__ == "__main__":
    main()
