"""Benchmark: the EN 50318:2002 250 km/h monolithic run at 60 Hz (8.64 s simulated).

    python benchmarks/bench_monolithic.py [--steps 0.5e-3 2e-3] [--repeat 3]

Prints set-up time (modes, dead loads, eigenmodes, tables), stepping time and the real-time
factor (simulated / stepping wall time) for each time step, best of --repeat runs, plus the
peak resident memory. The exact modal integrator makes 2 ms as accurate as 0.5 ms for the
EN 50318 figures (tests/test_run_monolithic_en50318.py::test_time_step_convergence_of_the_reference).
"""
import argparse
import dataclasses
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim.run.monolithic import run_monolithic
from cosim.assess.evaluate import evaluate
from cosim.inputs.scenario import load_scenario


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=float, nargs="+", default=[0.5e-3, 2e-3])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    base = load_scenario(ROOT / "scenarios" / "en50318_2002_250.toml")
    print(f"{'step ms':>8s} {'setup s':>8s} {'stepping s':>11s} {'x real time':>12s} {'sigma N':>8s}")
    for h in args.steps:
        sc = dataclasses.replace(base, simulation=dataclasses.replace(base.simulation, macro_step_s=h))
        best = None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            r = run_monolithic(sc)
            total = time.perf_counter() - t0
            if best is None or r.run["wall_s"] < best[0].run["wall_s"]:
                best = (r, total)
        r = best[0]
        fig = evaluate(r, sc)[0][0]
        print(f"{h * 1e3:8.2f} {r.run['setup_s']:8.2f} {r.run['wall_s']:11.3f} "
              f"{r.run['real_time_factor']:12.1f} {fig['std_N']:8.2f}")
    print(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
