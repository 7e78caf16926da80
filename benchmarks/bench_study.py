"""Benchmark: the 13-speed sweep (studies/speed_sweep_en50318_2002.toml, 200-320 km/h, through
the FMUs) as one `modalcat study` on 2 local Dask workers, against the same 13 variants as 13
`modalcat run` commands one after another, measured in one run of this script.

    python benchmarks/bench_study.py [--workers 2] [--monolithic]

Prints both wall times, the speed-up (target >= 4x, issue 12), the stepping per variant on
both sides, and the per-variant overhead beyond stepping in a worker: its wall time per
variant minus the stepping loop (run.wall_s of metrics.json), i.e. scenario loading, FMU
instantiation, modal set-up and evaluation.  The study's variant files are what the 13
commands run, so both sides compute the same cases.  One `modalcat run` before the timing
(not counted) builds the FMUs and the set-up cache if the tree changed, so both sides start
warm.  The machine may be shared: the figures are what this run saw, with the load average.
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--monolithic", action="store_true", help="both sides with --monolithic")
    args = ap.parse_args()
    mono = ["--monolithic"] if args.monolithic else []
    load = [os.getloadavg()[0]]      # before: other jobs; after: ours too (2 workers, then 1)
    with tempfile.TemporaryDirectory(prefix="bench_study_") as tmp:
        base = ROOT / "scenarios" / "en50318_2002_250.toml"          # the study's base scenario
        subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(base), "--no-plot", "--out",
                        str(Path(tmp) / "warm-up"), *mono], check=True, stdout=subprocess.DEVNULL)
        out = Path(tmp) / "study"
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "cosim.cli", "study", str(STUDY), "--out", str(out),
                        "--workers", str(args.workers), *mono], check=True, stdout=subprocess.DEVNULL)
        t_study = time.perf_counter() - t0
        doc = json.loads((out / "study.json").read_text())
        variants = doc["variants"]
        t0 = time.perf_counter()
        for v in variants:
            scen = out / "variants" / v["id"] / "scenario.toml"
            subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(scen), "--out",
                            str(Path(tmp) / "runs" / v["id"]), *mono], check=True,
                           stdout=subprocess.DEVNULL)
        t_runs = time.perf_counter() - t0
        load.append(os.getloadavg()[0])
        run_stepping = [json.loads((Path(tmp) / "runs" / v["id"] / "metrics.json").read_text())["run"]["wall_s"]
                        for v in variants]
    stepping = [v["run"]["wall_s"] for v in variants]
    overhead = [v["wall_s"] - v["run"]["wall_s"] for v in variants]
    print(f"{len(variants)} variants ({'monolithic' if mono else 'through the FMUs'})")
    print(f"modalcat study, {args.workers} local workers: {t_study:7.1f} s")
    print(f"{len(variants)} x modalcat run, one after another: {t_runs:7.1f} s")
    print(f"speed-up: {t_runs / t_study:.2f}x (target >= 4x)")
    print(f"per variant in a worker: stepping median {statistics.median(stepping):.2f} s "
          f"(sum {sum(stepping):.1f} s), overhead beyond stepping median "
          f"{statistics.median(overhead):.2f} s (min {min(overhead):.2f}, max {max(overhead):.2f})")
    print(f"per modalcat run: stepping median {statistics.median(run_stepping):.2f} s "
          f"(sum {sum(run_stepping):.1f} s)")
    print(f"load average (1 min) before / after: {load[0]:.2f} / {load[1]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
