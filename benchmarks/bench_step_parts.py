"""Benchmark: where a co-simulation macro step goes (docs/performance.md, "Where a step goes now").

    python benchmarks/bench_step_parts.py [--repeat 5]

On the shipped EN 50318 scenario at 250 km/h (1 ms, Gauss-Seidel, 8640 steps), in this process,
with the shape tables shared and warm (a full run first, as a study's worker after its first
variant):

1. the macro step of the master over both FMUs, with the recorder (the stepping loop of
   `modalcat run`): per block of 540 steps the best of --repeat fresh systems, summed;
2. the catenary slave's do_step called directly in Python (no FMI call), on the inputs x_1, F_1
   recorded from (1): its core step, the kernel's share (given1, timed alone on one state) and
   the slave's Python;
3. the pantograph slave's do_step called directly, with its wire height held;
4. the FMI floor: the same master over two do-nothing pythonfmu slaves
   (benchmarks/bench_cosim.py).

(1) minus (2), (3) and (4) is what the accessors and the slaves' calls cost inside the loop
beyond their direct cost. Single runs on a shared machine scatter: compare the figures of one
run, and take the best of several.
"""
import argparse
import gc
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from cosim.engine.master import Master  # noqa: E402
from cosim.engine.observers import Recorder  # noqa: E402
from cosim.inputs.scenario import load_scenario  # noqa: E402
from cosim.system.wiring import PositionCheck, open_system  # noqa: E402
from fmi_slave.fmi_support import SlaveSupport  # noqa: E402
from fmu_catenary import setup_cache  # noqa: E402

STEPS, BLOCK = 8640, 540


def system_and_master(scenario):
    system = open_system(scenario)
    rec = Recorder(system.signals, system.signal_names)
    master = Master(system.slaves, system.h, connections=system.connections,
                    computed=system.computed, ordering=system.ordering, order=system.order,
                    observers=[rec, PositionCheck(system)])
    master.initialize(planned_steps=STEPS, init_values=system.init_values(),
                      init_order=system.init_order)
    rec.reserve(STEPS + 1)
    return system, master


def instances(before: set) -> dict:
    """The Python slave instances made since ``before`` (ids), by their class's name."""
    new = [o for o in gc.get_objects() if isinstance(o, SlaveSupport) and id(o) not in before]
    return {type(o).__mro__[1].__name__: o for o in new}


def best_per_block(run, repeat: int) -> float:
    """Sum over the blocks of the best of ``repeat`` runs of each block [s]; run() -> block times."""
    best = None
    for _ in range(repeat):
        times = run()
        best = times if best is None else np.minimum(best, times)
    return float(best.sum())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    setup_cache.share_tables(256)
    scenario = load_scenario(ROOT / "scenarios" / "en50318_2002_250.toml")
    system, master = system_and_master(scenario)          # warm: set-up, tables, FMUs
    master.step(STEPS)
    system.close()

    inputs = []

    def macro():
        nonlocal inputs
        before = {id(o) for o in gc.get_objects() if isinstance(o, SlaveSupport)}
        system, master = system_and_master(scenario)
        cat = instances(before)["ModalCatenary"]
        times = []
        for _ in range(STEPS // BLOCK):
            t0 = time.perf_counter()
            master.step(BLOCK)
            times.append(time.perf_counter() - t0)
        if not inputs:                                    # the inputs of every step, once
            system.close()
            before = {id(o) for o in gc.get_objects() if isinstance(o, SlaveSupport)}
            system, master = system_and_master(scenario)
            cat = instances(before)["ModalCatenary"]
            for _ in range(STEPS):
                master.step(1)
                inputs.append((cat.x_1, cat.F_1))
        system.close()
        return np.array(times)

    t_macro = best_per_block(macro, args.repeat) / STEPS

    def catenary_direct():
        before = {id(o) for o in gc.get_objects() if isinstance(o, SlaveSupport)}
        system, master = system_and_master(scenario)
        cat = instances(before)["ModalCatenary"]
        h, t, times = system.h, cat._time, []
        for b in range(STEPS // BLOCK):
            t0 = time.perf_counter()
            for x, F in inputs[b * BLOCK:(b + 1) * BLOCK]:
                cat.x_1, cat.F_1 = x, F
                cat.do_step(t, h)
                t += h
            times.append(time.perf_counter() - t0)
        ok = cat._time == t
        system.close()
        assert ok, "a direct do_step of the catenary failed"
        return np.array(times)

    t_cat = best_per_block(catenary_direct, args.repeat) / STEPS

    before = {id(o) for o in gc.get_objects() if isinstance(o, SlaveSupport)}
    system, master = system_and_master(scenario)
    got = instances(before)
    cat, pan = got["ModalCatenary"], got["LumpedPantograph"]
    model, h = cat._model, system.h
    k = model.kernel
    t_kernel = float("nan")
    if getattr(k, "given1", None) is not None:
        Cf = model._coefficients(h)[0]
        rows, r, t = model._rows_at(100.0)
        A = np.ascontiguousarray(model.B_arm[cat._uplift_arms()])
        ext, out, ref = np.empty(model.n + 1), np.empty(3), model._ref_eta.copy()
        X, Y, L = model._X, model._Y, model._ref_k
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            for _ in range(2000):
                k.given1(rows, r, t, 100.0, Cf, X, Y, ref, L, 1.0, 1.0, A, ext, out)
            best = min(best, (time.perf_counter() - t0) / 2000)
        t_kernel = best
    best, tp, n = float("inf"), pan._time, STEPS // max(1, args.repeat)
    for _ in range(args.repeat):                      # within the planned steps (stopTime)
        t0 = time.perf_counter()
        for _ in range(n):
            ok = pan.do_step(tp, h)
            tp += h
        best = min(best, (time.perf_counter() - t0) / n)
        assert ok, "a direct do_step of the pantograph failed"
    t_pan = best
    system.close()

    from bench_cosim import fmi_floor
    t_floor = fmi_floor(args.repeat)

    us = 1e6
    print(f"macro step, both FMUs and the recorder: {t_macro * us:6.1f} us")
    print(f"  catenary do_step, direct (no FMI):     {t_cat * us:6.1f} us"
          f"  (of which the kernel's given1 alone: {t_kernel * us:.1f} us)")
    print(f"  pantograph do_step, direct:            {t_pan * us:6.1f} us")
    print(f"  FMI floor (two do-nothing slaves):     {t_floor * us:6.1f} us")
    rest = t_macro - t_cat - t_pan - t_floor
    print(f"  the rest (accessors, the slaves' calls in the loop): {rest * us:.1f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
