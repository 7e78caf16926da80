"""Benchmark: the 13-speed sweep (studies/speed_sweep_en50318_2002.toml, 200-320 km/h, through
the FMUs) as one `modalcat study` on 2 local Dask workers, against the same 13 variants as 13
`modalcat run` commands one after another, measured in one run of this script.

    python benchmarks/bench_study.py [--workers 2] [--monolithic] [--repeat 1]

Prints both wall times, the speed-up (target >= 6x, issue 20), the stepping per variant on
both sides, and the per-variant overhead beyond stepping in a worker: its wall time per
variant minus the stepping loop (run.wall_s of metrics.json), i.e. scenario loading, FMU
instantiation, modal set-up and evaluation.  The study's variant files are what the 13
commands run, so both sides compute the same cases.  One `modalcat run` before the timing
(not counted) builds the FMUs and the set-up cache if the tree changed, so both sides start
warm.  --repeat N alternates the two sides N times (study, 13 runs, study, ...) and compares
the best of each (single runs on a shared machine scatter up to 1.7x); the per-variant lines
are those of the best study.  The machine may be shared: the figures are what this run saw,
with the load average.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "studies" / "speed_sweep_en50318_2002.toml"


def _cli(*args, mono=()):
    subprocess.run([sys.executable, "-m", "cosim.cli", *map(str, args), *mono], check=True,
                   stdout=subprocess.DEVNULL)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--monolithic", action="store_true", help="both sides with --monolithic")
    ap.add_argument("--repeat", type=int, default=1, help="rounds of both sides, best of each")
    args = ap.parse_args()
    mono = ["--monolithic"] if args.monolithic else []
    load = [os.getloadavg()[0]]      # before: other jobs; after: ours too (2 workers, then 1)
    t_study, t_runs = [], []
    with tempfile.TemporaryDirectory(prefix="bench_study_") as tmp:
        base = ROOT / "scenarios" / "en50318_2002_250.toml"          # the study's base scenario
        _cli("run", base, "--no-plot", "--out", Path(tmp) / "warm-up", mono=mono)
        for r in range(max(1, args.repeat)):
            out = Path(tmp) / f"study{r}"
            t0 = time.perf_counter()
            _cli("study", STUDY, "--out", out, "--workers", args.workers, mono=mono)
            t_study.append(time.perf_counter() - t0)
            if t_study[-1] == min(t_study):
                doc = json.loads((out / "study.json").read_text())
            variants = doc["variants"]
            t0 = time.perf_counter()
            for v in variants:
                _cli("run", out / "variants" / v["id"] / "scenario.toml", "--out",
                     Path(tmp) / f"runs{r}" / v["id"], mono=mono)
            t_runs.append(time.perf_counter() - t0)
            if t_runs[-1] == min(t_runs):
                run_stepping = [json.loads((Path(tmp) / f"runs{r}" / v["id"] / "metrics.json")
                                           .read_text())["run"]["wall_s"] for v in variants]
        load.append(os.getloadavg()[0])
    stepping = [v["run"]["wall_s"] for v in variants]
    overhead = [v["wall_s"] - v["run"]["wall_s"] for v in variants]
    n = len(t_study)
    best = f" (best of {n}: " if n > 1 else ""
    print(f"{len(variants)} variants ({'monolithic' if mono else 'through the FMUs'})")
    print(f"modalcat study, {args.workers} local workers: {min(t_study):7.1f} s"
          + (best + ", ".join(f"{t:.1f}" for t in t_study) + ")" if n > 1 else ""))
    print(f"{len(variants)} x modalcat run, one after another: {min(t_runs):7.1f} s"
          + (best + ", ".join(f"{t:.1f}" for t in t_runs) + ")" if n > 1 else ""))
    print(f"speed-up: {min(t_runs) / min(t_study):.2f}x (target >= 6x)")
    print(f"per variant in a worker: stepping median {statistics.median(stepping):.2f} s "
          f"(sum {sum(stepping):.1f} s), overhead beyond stepping median "
          f"{statistics.median(overhead):.2f} s (min {min(overhead):.2f}, max {max(overhead):.2f})")
    print(f"per modalcat run: stepping median {statistics.median(run_stepping):.2f} s "
          f"(sum {sum(run_stepping):.1f} s)")
    print(f"load average (1 min) before / after: {load[0]:.2f} / {load[1]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
