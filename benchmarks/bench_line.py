"""Benchmark: cost per simulated second of a line of 3 tension sections against one section.

    python benchmarks/bench_line.py [--speed 300] [--step 0.5e-3] [--f-cutoff 60]

One built-in pantograph runs the monolithic coupling (cosim.run.monolithic) over
  * one section: the EN 50318:2002 catenary with 20 spans (1.2 km), from its first support to
    its last;
  * the line scenarios/lines/three_sections.toml (3 such sections, two 3-span overlaps), from
    its first support to its last (3.24 km).
Prints set-up time, stepping wall time, simulated time and the stepping cost per simulated
second of each, and their ratio (issue target: <= 2). Sections no pantograph has reached, or
that it left more than LineModel.t_left_s ago, are not stepped (fmu_catenary/line.py).
"""
import argparse
import dataclasses
import re
import resource
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim.run.monolithic import run_monolithic
from cosim.inputs.scenario import load_scenario
from fmu_catenary import BUILTIN_CATENARY  # noqa: E402

LINE = ROOT / "scenarios" / "lines" / "three_sections.toml"
SCENARIO = ROOT / "scenarios" / "three_sections_300_two_pantographs.toml"


def case(base, catenary_file, x_end, speed, step, f_cutoff):
    sim = dataclasses.replace(base.simulation, speed_kmh=speed, macro_step_s=step,
                              f_cutoff_hz=f_cutoff, duration_s=None)
    pant = dataclasses.replace(base.pantographs[0], x0_m=0.0)
    analysis = dataclasses.replace(base.analysis, start_m=0.0, end_m=x_end)
    return dataclasses.replace(base, simulation=sim, catenary_file=str(catenary_file),
                               pantographs=[pant], analysis=analysis)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--speed", type=float, default=300.0)
    ap.add_argument("--step", type=float, default=0.5e-3)
    ap.add_argument("--f-cutoff", type=float, default=60.0)
    args = ap.parse_args()
    base = load_scenario(SCENARIO)
    with tempfile.TemporaryDirectory() as tmp:
        one = Path(tmp) / "section_20.toml"
        one.write_text(re.sub(r"(?m)^n_spans = 10\b", "n_spans = 20", BUILTIN_CATENARY.read_text()))
        rows = []
        for label, file, x_end in (("1 section", one, 1200.0), ("3 sections", LINE, 3240.0)):
            r = run_monolithic(case(base, file, x_end, args.speed, args.step, args.f_cutoff)).run
            rows.append((label, r["setup_s"], r["wall_s"], r["simulated_s"], r["wall_s"] / r["simulated_s"]))
    print(f"{'case':12s} {'setup s':>8s} {'stepping s':>11s} {'simulated s':>12s} {'s per sim. s':>13s}")
    for row in rows:
        print(f"{row[0]:12s} {row[1]:8.2f} {row[2]:11.2f} {row[3]:12.2f} {row[4]:13.3f}")
    print(f"ratio 3 sections / 1 section per simulated second: {rows[1][4] / rows[0][4]:.2f}")
    print(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
