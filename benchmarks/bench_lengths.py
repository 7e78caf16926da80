"""Benchmark: catenary set-up (cold and cached), stepping and peak memory against section length.

    python benchmarks/bench_lengths.py [--spans 10 25 40] [--duration 4] [--baseline TREE]

The EN 50318:2002 catenary with ``n_spans`` changed, monolithic run at 250 km/h (the shipped
scenario, 1 ms steps) for ``--duration`` simulated seconds. Every case runs in a fresh process:
"cold" with an empty set-up cache, "cached" in a new process on the cache the cold one left.
Set-up = constructing ``CatenaryModel``; stepping = wall time per simulated second (the shape
tables of the spans passed are built while stepping); RSS = peak resident memory of the process
(``resource.getrusage().ru_maxrss``). ``--baseline TREE`` runs the same cases with another
checkout of the project (e.g. ``git worktree add /tmp/base <commit>``), one run each (it has no
cache), in the same session, so the two are compared under the same machine load.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CASE = r"""
import dataclasses, json, resource, sys, time
root, n_spans, duration = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
sys.path.insert(0, root)
import cosim.run.monolithic as mono
from cosim.inputs.scenario import load_scenario
from fmu_catenary import load_catenary
cat = load_catenary(None)
cat = dataclasses.replace(cat, section=dataclasses.replace(cat.section, n_spans=n_spans))
# the reader and the model factory of the tree under test (lines: load_description, build_model)
setattr(mono, "load_description" if hasattr(mono, "load_description") else "load_catenary",
        lambda _path: cat)
factory = "build_model" if hasattr(mono, "build_model") else "CatenaryModel"
sc = load_scenario(root + "/scenarios/en50318_2002_250.toml")
sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, duration_s=duration))
built = []
original = getattr(mono, factory)
def model(*a, **k):
    m = original(*a, **k)
    built.append((m, time.process_time()))
    return m
setattr(mono, factory, model)
r = mono.run_monolithic(sc)
(m, cpu0), = built
cpu = time.process_time() - cpu0                # CPU time of all threads, stepping
print(json.dumps({"spans": n_spans, "modes": m.n, "setup_s": r.run["setup_s"],
                  "step_s_per_sim_s": r.run["wall_s"] / r.run["simulated_s"],
                  "step_cpu_s_per_sim_s": cpu / r.run["simulated_s"],
                  "source": getattr(m, "setup_source", "-"),
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def run_case(tree, n_spans, duration, cache_home, env=None):
    """One case in a fresh process; returns its figures (dict)."""
    env = dict(os.environ, XDG_CACHE_HOME=str(cache_home), **(env or {}))
    out = subprocess.run([sys.executable, "-c", CASE, str(tree), str(n_spans), str(duration)],
                         env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--spans", type=int, nargs="+", default=[10, 25, 40])
    ap.add_argument("--duration", type=float, default=4.0, help="simulated seconds [s]")
    ap.add_argument("--baseline", help="another checkout to run beside this one")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.spans:
            if args.baseline:
                rows.append(("baseline", run_case(args.baseline, n, args.duration, Path(tmp) / f"b{n}")))
            cache = Path(tmp) / f"c{n}"
            cold = run_case(ROOT, n, args.duration, cache)
            cached = run_case(ROOT, n, args.duration, cache)
            rows += [("cold", cold), ("cached", cached)]
            print(f"... {n} spans done", file=sys.stderr, flush=True)
    print(f"{'tree':>9s} {'spans':>5s} {'modes':>6s} {'set-up s':>9s} {'step s/sim s':>13s} "
          f"{'peak RSS MB':>12s}  set-up from")
    for kind, r in rows:
        print(f"{kind:>9s} {r['spans']:5d} {r['modes']:6d} {r['setup_s']:9.2f} "
              f"{r['step_s_per_sim_s']:13.3f} {r['rss_mb']:12.0f}  {r['source']}")


if __name__ == "__main__":
    main()
