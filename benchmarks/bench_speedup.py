"""Benchmark: this tree against a baseline tree (default dc35a39), measured in one run.

    python benchmarks/bench_speedup.py [--baseline DIR] [--repeat 3] [--only mono,cosim,line,study]

Each measurement is a fresh `modalcat run` process of one tree (PYTHONPATH = that tree, the
CLI entry point read from the tree's pyproject.toml, so any layout of the package works), the
two trees alternating, in the order A B, then B A (the second of a pair ran up to 10 % slower
on the line: two identical trees read 0.90x), best of --repeat:

- mono:  scenarios/en50318_2002_250.toml --monolithic --no-plot: stepping = run.wall_s of
  metrics.json (the time-stepping loop; set-up, I/O excluded), and the whole command;
- cosim: the same scenario through the FMUs (Gauss-Seidel, 1 ms): stepping and whole command;
- line:  scenarios/three_sections_300_two_pantographs.toml (through the FMUs, report.png
  included): the whole command, and its stepping;
- the figures of each kind: the largest relative difference of the 8 figures between the trees;
- study: benchmarks/bench_study.py of each tree (one round: the 13-variant speed sweep as one
  `modalcat study`, then 13 `modalcat run`), --repeat rounds of each tree in the same A B, B A
  order: the speed-up of the best study against the best 13 runs, per tree.

Before the timing, one run of each kind and tree (not counted) builds the FMUs and the set-up
cache of that tree, so both sides start warm, as a user's second run does. Peak RSS: the largest
maximum resident set of the measured processes of each kind (os.wait4). Without --baseline, a
temporary git worktree of dc35a39 is made and removed. The machine may be shared: the ratios
of best runs measured side by side are what this compares; the load average is printed.
"""
import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASE_COMMIT = "dc35a39"
EN50318 = "scenarios/en50318_2002_250.toml"
LINE = "scenarios/three_sections_300_two_pantographs.toml"
KINDS = {  # kind: (scenario, extra arguments, label)
    "mono": (EN50318, ["--monolithic", "--no-plot"], "monolithic (EN 50318 250 km/h, 1 ms)"),
    "cosim": (EN50318, ["--no-plot"], "co-simulation (FMUs, Gauss-Seidel, 1 ms)"),
    "line": (LINE, [], "three-section line, 2 pantographs (FMUs)"),
}
FIGURES = ("mean_N", "std_N", "stat_max_N", "stat_min_N", "max_N", "min_N", "uplift_max_mm",
           "loss_of_contact_pct")
RUNNER = ("import importlib, sys; mod, fn = sys.argv[1].split(':'); "
          "sys.argv = ['modalcat', *sys.argv[2:]]; sys.exit(getattr(importlib.import_module(mod), fn)())")


def entry_point(tree: Path) -> str:
    """The `modalcat` console script of a tree ("module:function")."""
    with open(tree / "pyproject.toml", "rb") as f:
        return tomllib.load(f)["project"]["scripts"]["modalcat"]


def env_for(tree: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    return env


def run_cli(tree: Path, kind: str, out: Path) -> dict:
    """One `modalcat run` of a tree in a fresh process: wall time of the whole command [s],
    stepping (run.wall_s) [s], peak RSS [MB]."""
    scenario, extra, _ = KINDS[kind]
    if out.exists():
        shutil.rmtree(out)
    cmd = [sys.executable, "-c", RUNNER, entry_point(tree), "run", str(tree / scenario),
           "--out", str(out), *extra]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=tree, env=env_for(tree), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    stderr = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{tree}: modalcat run {scenario} failed ({proc.returncode}): "
                         f"{stderr.decode(errors='replace')[-2000:]}")
    metrics = json.loads((out / "metrics.json").read_text())
    return {"command": wall, "stepping": metrics["run"]["wall_s"], "rss": usage.ru_maxrss / 1024,
            "figures": [{k: v for k, v in p.items() if k in FIGURES} for p in metrics["pantographs"]]}


def largest_difference(a, b) -> tuple[float, str]:
    """Largest relative difference of the figures of two runs, and which figure it is."""
    worst = (0.0, "-")
    for k, (pa, pb) in enumerate(zip(a, b), start=1):
        for key in FIGURES:
            va, vb = pa[key], pb[key]
            d = abs(va - vb) / abs(va) if va else abs(vb)
            worst = max(worst, (d, f"{key} of pantograph {k}"))
    return worst


def study_speedup(tree: Path) -> dict:
    """bench_study.py of a tree: (speed-up, study wall [s], separate runs wall [s])."""
    script = tree / "benchmarks" / "bench_study.py"
    out = subprocess.run([sys.executable, str(script)], cwd=tree, env=env_for(tree),
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"{script} failed: {out.stderr[-2000:]}")
    num = r"([0-9.]+)"
    return {"speedup": float(re.search(rf"speed-up: {num}x", out.stdout).group(1)),
            "study": float(re.search(rf"local workers: +{num} s", out.stdout).group(1)),
            "runs": float(re.search(rf"one after another: +{num} s", out.stdout).group(1))}


def baseline_tree(path, keep: list) -> Path:
    if path:
        return Path(path).resolve()
    tmp = Path(tempfile.mkdtemp(prefix="bench_speedup_base_"))
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tmp / "tree"),
                    BASE_COMMIT], check=True, capture_output=True)
    keep.append(tmp)
    return tmp / "tree"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", help=f"a checkout of the baseline (default: a temporary "
                                       f"worktree of {BASE_COMMIT})")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--only", default="mono,cosim,line,study",
                    help="comma-separated kinds: mono, cosim, line, study")
    args = ap.parse_args()
    kinds = [k for k in args.only.split(",") if k]
    made: list = []
    base = baseline_tree(args.baseline, made)
    trees = {"base": base, "new": ROOT}
    load = [os.getloadavg()[0]]
    best = {(side, k): {} for side in trees for k in KINDS}
    study = {}
    try:
        with tempfile.TemporaryDirectory(prefix="bench_speedup_") as tmp:
            runs = [k for k in kinds if k in KINDS]
            for k in runs:                                   # warm-up: FMUs, set-up cache
                for side, tree in trees.items():
                    run_cli(tree, k, Path(tmp) / side / k)
            for rep in range(args.repeat):
                order = list(trees.items())
                if rep % 2:          # ABBA: neither tree always runs second (page cache, clocks)
                    order.reverse()
                for k in runs:
                    for side, tree in order:
                        r = run_cli(tree, k, Path(tmp) / side / k)
                        b = best[(side, k)]
                        b["figures"] = r.pop("figures")
                        for key, val in r.items():
                            b[key] = min(b.get(key, float("inf")), val) if key != "rss" \
                                else max(b.get(key, 0.0), val)
            if "study" in kinds:        # rounds in A B, B A order; best study and best runs
                for rep in range(args.repeat):
                    order = list(trees.items())
                    if rep % 2:
                        order.reverse()
                    for side, tree in order:
                        r, b = study_speedup(tree), study.setdefault(side, {})
                        for key in ("study", "runs"):
                            b[key] = min(b.get(key, float("inf")), r[key])
                for b in study.values():
                    b["speedup"] = b["runs"] / b["study"]
        load.append(os.getloadavg()[0])
    finally:
        for tmp in made:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                            str(tmp / "tree")], capture_output=True)
            shutil.rmtree(tmp, ignore_errors=True)
    rev = subprocess.run(["git", "-C", str(base), "rev-parse", "--short", "HEAD"],
                         capture_output=True, text=True).stdout.strip() or base.name
    print(f"baseline {base} ({rev}) against {ROOT}; best of {args.repeat}, interleaved, fresh processes")
    print(f"| run | {rev} | this tree | speed-up | peak RSS {rev} → this tree |")
    print("|---|---|---|---|---|")
    for k in (k for k in kinds if k in KINDS):
        b, n = best[("base", k)], best[("new", k)]
        for what in ("stepping", "command"):
            print(f"| {KINDS[k][2]}, {'stepping (run.wall_s)' if what == 'stepping' else 'whole command'} "
                  f"| {b[what]:.2f} s | {n[what]:.2f} s | **{b[what] / n[what]:.2f}×** "
                  f"| {b['rss']:.0f} → {n['rss']:.0f} MB |")
    if study:
        b, n = study["base"], study["new"]
        print(f"| speed sweep (13 variants, FMUs): study vs 13 separate commands "
              f"| {b['speedup']:.2f}× ({b['study']:.1f} s vs {b['runs']:.1f} s) "
              f"| {n['speedup']:.2f}× ({n['study']:.1f} s vs {n['runs']:.1f} s) | | |")
    for k in (k for k in kinds if k in KINDS):
        d, which = largest_difference(best[("base", k)]["figures"], best[("new", k)]["figures"])
        print(f"figures of {KINDS[k][2]}: largest relative difference {d:.1e} ({which})")
    print(f"load average (1 min) before / after: {load[0]:.2f} / {load[-1]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
