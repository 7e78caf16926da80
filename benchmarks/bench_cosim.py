"""Benchmark: `modalcat run scenarios/en50318_2002_250.toml` (co-simulation through the FMUs,
fmpy master, 60 Hz modes, 0.5 ms macro step) against `--monolithic`, in the same process run.

    python benchmarks/bench_cosim.py [--repeat 3] [--step 0.5e-3]

Wall times are for the time stepping (FMU instantiation and modal set-up excluded, reported
separately as set-up); best of --repeat. Targets (issue 4): co-simulation >= 5x real time and
<= 1.3x the monolithic wall time.
"""
import argparse
import dataclasses
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim.build import cached_fmus  # noqa: E402
from cosim.master import run_scenario_cosim  # noqa: E402
from cosim.monolithic import run_monolithic  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402


def best(fn, repeat):
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = fn()
        runs.append((r.run["wall_s"], time.perf_counter() - t0, r))
    return min(runs, key=lambda x: x[0])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--step", type=float, default=None, help="macro step [s] (default: scenario)")
    args = ap.parse_args()
    sc = load_scenario(ROOT / "scenarios" / "en50318_2002_250.toml")
    if args.step:
        sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, macro_step_s=args.step))
    fmus = cached_fmus()
    rows = []
    for _ in range(args.repeat):     # interleave so both see the same machine load
        mono = best(lambda: run_monolithic(sc), 1)
        co = best(lambda: run_scenario_cosim(sc, fmus), 1)
        rows.append((mono, co))
    mono = min((r[0] for r in rows), key=lambda x: x[0])
    co = min((r[1] for r in rows), key=lambda x: x[0])
    sim = co[2].run["simulated_s"]
    print(f"scenario {sc.path.name}: {sim:.2f} s simulated, macro step {sc.simulation.macro_step_s * 1e3:g} ms")
    for name, (wall, total, _r) in (("monolithic", mono), ("co-simulation", co)):
        print(f"{name:14s} stepping {wall:6.3f} s  ({sim / wall:5.1f}x real time)  total {total:6.2f} s")
    print(f"co-simulation / monolithic wall time: {co[0] / mono[0]:.2f}")


if __name__ == "__main__":
    main()
