"""Benchmark: `modalcat run scenarios/en50318_2002_250.toml` (co-simulation through the FMUs,
fmpy master, 60 Hz modes, the scenario's macro step) against `--monolithic`.

    python benchmarks/bench_cosim.py [--repeat 5] [--step 0.5e-3] [--no-cli]

Three measurements, each best of --repeat, co-simulation and monolithic interleaved so that both
see the same machine load:

1. stepping: wall time of the time-stepping loop in this process (FMU instantiation and the modal
   set-up excluded), as metrics.json's run.wall_s; also the median and the fastest time per
   step over the ~1 % blocks (86 steps) between progress calls of all runs, which a load burst
   on the shared machine moves less than the best run (the fastest block: what a step costs
   when nothing else runs);
2. command: the whole `modalcat run` command in a fresh process (interpreter start, imports,
   FMU loading, modal set-up, stepping, metrics, timeseries.csv and report.png);
3. FMI floor: a master step of the same call pattern (Gauss-Seidel; set 1 / step / get 3 on one
   slave, set 2 / step / get 2 on the other; the recorder) over two pythonfmu slaves that do
   nothing (benchmarks/null_slave.py): the boundary cost any pythonfmu co-simulation pays.

Targets (issue 4): co-simulation >= 5x real time and <= 1.3x the monolithic wall time.
"""
import argparse
import dataclasses
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim.fmus.build import cached_fmus
from cosim.run.cosimulation import run_scenario_cosim
from cosim.run.monolithic import run_monolithic
from cosim.inputs.scenario import load_scenario

SCENARIO = ROOT / "scenarios" / "en50318_2002_250.toml"


class Blocks:
    """Progress callback that times the ~1 % blocks of steps between its calls."""

    def __init__(self):
        self.last, self.blocks = None, []      # blocks: (fraction of the run, seconds)

    def __call__(self, fraction):
        now = time.perf_counter()
        if self.last is not None and fraction > self.last[0]:
            self.blocks.append((fraction - self.last[0], now - self.last[1]))
        self.last = (fraction, now)

    def median_per_step(self, n_steps):
        return statistics.median(dt / (df * n_steps) for df, dt in self.blocks)

    def best_per_step(self, n_steps):
        """Fastest block [s per step]: the cost of a step when nothing else runs."""
        return min(dt / (df * n_steps) for df, dt in self.blocks)


def stepping(sc, fmus, repeat):
    """Best stepping wall times [s], median and fastest per-step times over all ~1 % blocks of
    all runs [s] (robust against load bursts), the simulated time [s] and the number of steps."""
    mono, co, mono_blocks, co_blocks = [], [], Blocks(), Blocks()
    for _ in range(repeat):
        mono_blocks.last = co_blocks.last = None
        mono.append(run_monolithic(sc, progress=mono_blocks).run["wall_s"])
        r = run_scenario_cosim(sc, fmus, progress=co_blocks)
        co.append(r.run["wall_s"])
    n = r.run["macro_steps"]
    return (min(mono), min(co), mono_blocks.median_per_step(n), co_blocks.median_per_step(n),
            mono_blocks.best_per_step(n), co_blocks.best_per_step(n), r.run["simulated_s"], n)


def command(repeat, extra):
    """Best wall time [s] of the whole `modalcat run` command, co-simulation and --monolithic."""
    best = {"co": float("inf"), "mono": float("inf")}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeat):
            for key, flags in (("mono", ["--monolithic"]), ("co", [])):
                cmd = [sys.executable, "-m", "cosim.cli", "run", str(SCENARIO), "--out",
                       str(Path(tmp) / key), *flags, *extra]
                t0 = time.perf_counter()
                subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
                best[key] = min(best[key], time.perf_counter() - t0)
    return best["mono"], best["co"]


def fmi_floor(repeat, steps=20000):
    """Best time [s] of one master macro step over two do-nothing pythonfmu slaves."""
    from cosim.engine.fmu_slave import FmuSlave
    from cosim.engine.master import Master
    from cosim.engine.observers import Recorder
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f",
                        str(ROOT / "benchmarks" / "null_slave.py"), "-d", tmp],
                       check=True, capture_output=True, cwd=tmp)
        path = Path(tmp) / "NullSlave.fmu"
        pant, cat = FmuSlave(path, "pant"), FmuSlave(path, "cat")
        try:
            rec = Recorder([("pant", "y1"), ("pant", "y2"), ("pant", "y3"), ("cat", "y1"),
                            ("cat", "y2")])
            master = Master([cat, pant], 1e-3, ordering="gauss-seidel", order=["pant", "cat"],
                            connections=[("pant", "y1", "cat", "u1"), ("pant", "y2", "cat", "u2"),
                                         ("cat", "y1", "pant", "u1")], observers=[rec])
            master.initialize(planned_steps=repeat * steps)
            best = float("inf")
            for _ in range(repeat):
                t0 = time.perf_counter()
                master.step(steps)
                best = min(best, (time.perf_counter() - t0) / steps)
            master.terminate()
        finally:
            pant.close()
            cat.close()
    return best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--step", type=float, default=None, help="macro step [s] (default: scenario)")
    ap.add_argument("--no-cli", action="store_true", help="skip the whole-command timing")
    args = ap.parse_args()
    sc = load_scenario(SCENARIO)
    if args.step:
        sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation,
                                                                   macro_step_s=args.step))
    fmus = cached_fmus()
    mono, co, mono_med, co_med, mono_best, co_best, sim, n = stepping(sc, fmus, args.repeat)
    print(f"scenario {SCENARIO.name}: {sim:.2f} s simulated, {n} macro steps of "
          f"{sc.simulation.macro_step_s * 1e3:g} ms ({sc.simulation.master})")
    print("1. stepping loop (best of {}; median and fastest of the 1 % blocks of all runs):".format(
        args.repeat))
    for name, wall, med, best in (("monolithic", mono, mono_med, mono_best),
                                  ("co-simulation", co, co_med, co_best)):
        print(f"   {name:14s} {wall:6.3f} s = {wall / n * 1e6:5.1f} us/step  "
              f"({sim / wall:5.1f}x real time); blocks: median {med * 1e6:5.1f}, "
              f"fastest {best * 1e6:5.1f} us/step")
    print(f"   co-simulation / monolithic: {co / mono:.2f} (best runs), "
          f"{co_med / mono_med:.2f} (median blocks), {co_best / mono_best:.2f} (fastest blocks)")
    if not args.no_cli and not args.step:
        cm, cc = command(max(1, args.repeat // 2), [])
        print("2. whole `modalcat run` command (best of {}):".format(max(1, args.repeat // 2)))
        for name, wall in (("--monolithic", cm), ("co-simulation", cc)):
            print(f"   {name:14s} {wall:6.2f} s  ({sim / wall:5.1f}x real time)")
        print(f"   co-simulation / monolithic: {cc / cm:.2f}")
    floor = fmi_floor(args.repeat)
    print(f"3. FMI floor: {floor * 1e6:.1f} us per macro step over two do-nothing pythonfmu "
          f"slaves = {floor / (mono / n):.0%} of a monolithic step")


if __name__ == "__main__":
    main()
