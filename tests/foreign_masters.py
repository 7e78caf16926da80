"""Run the two FMUs in a foreign master, in this process alone, and write the observed series.

    python tests/foreign_masters.py MASTER OUT.npz --step S --duration T [--f-cutoff HZ]
        [--catenary-file FILE] [--fmu-dir DIR] [--static-law F0 K] [--ssp PACKAGE]

MASTER:

* ``libcosim``, ``ecospy``, ``fmpy-loop``: only the physical parameters (speed 250 km/h,
  F_static 120 N, x0 0, internal_contact, cutoff, catenary file, uplift window; on the catenary
  the pantograph's start x0_1 = 0 and static force F_static_1 = 120 N, or with
  ``--static-law`` its exact static law) and the three plain connections pant.x → cat.x_1,
  pant.F_contact_next → cat.F_1 (Jacobi: the force extrapolated to the step's end),
  cat.w_1 → pant.w_wire.
  ``fmpy-loop`` is the plainest master: set parameters, enter and exit initialization mode
  without exchanging values, then get → set → doStep (Jacobi).
* ``ecospy-ssp``, ``libcosim-ssp``, ``fmpy-ssp``: the package written by ``modalcat export-ssp``
  (``--ssp``), run by Ecos (parameter set ``initialValues``), libcosim and fmpy's simulate_ssp
  (cosim.ssp.runners.run_with_fmpy).

OUT.npz holds ``t`` [s], ``x`` [m], ``F`` [N], ``uplift_max`` [m] after every step (t = h..n·h).
One master per process: libcosimpy and ecospy loaded into one process crash, and pythonfmu
FMUs share one interpreter per process.
"""
from __future__ import annotations

import argparse
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from cosim.process.exit_guard import install_exit_guard

install_exit_guard()

SIGNALS = {"x": ("P1", "x"), "F": ("P1", "F_contact"), "uplift_max": ("catenary", "uplift_max")}
CONNECTIONS = (("P1", "x", "catenary", "x_1"), ("P1", "F_contact_next", "catenary", "F_1"),
               ("catenary", "w_1", "P1", "w_wire"))


def physical_parameters(f_cutoff_hz: float, catenary_file: str,
                        static_law: tuple[float, float] | None = None) -> dict:
    """{(component, variable): value}: what a user sets from the scenario, nothing computed. The
    catenary is told the pantograph's start position x0_1 and static force F_static_1 (its
    static law F = F_static_1 - k_static_1 w with k_static_1 at its default, 0); *static_law*
    (F0 [N], k [N/m]), the pantograph's own law (its calculated parameters F_static_contact and
    k_static), replaces F_static_1 and k_static_1 for a start without any transient."""
    F0, k = static_law if static_law is not None else (120.0, None)
    law = {("catenary", "F_static_1"): float(F0)}
    if k is not None:
        law[("catenary", "k_static_1")] = float(k)
    return {("catenary", "x0_1"): 0.0, **law,
            ("catenary", "catenary_file"): catenary_file,
            ("catenary", "f_cutoff_hz"): float(f_cutoff_hz),
            ("catenary", "n_pantographs"): 1,
            ("catenary", "uplift_start_m"): 240.0, ("catenary", "uplift_end_m"): 360.0,
            ("P1", "speed_kmh"): 250.0, ("P1", "F_static"): 120.0, ("P1", "x0"): 0.0,
            ("P1", "internal_contact"): True}


def _parameters(args) -> dict:
    return physical_parameters(args.f_cutoff, args.catenary_file, args.static_law)


def _libcosim(args, fmus, n):
    spec = importlib.util.spec_from_file_location("libcosim_en50318",
                                                  ROOT / "examples" / "libcosim_en50318.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    s = example.run_libcosim(fmus, step_s=args.step, duration_s=n * args.step,
                             f_cutoff_hz=args.f_cutoff, catenary_file=args.catenary_file,
                             catenary_reals={v: value for (c, v), value in _parameters(args).items()
                                             if c == "catenary" and v[-2:] == "_1"})
    return {key: s[key][1:] for key in ("t", *SIGNALS)}


def _ecospy(args, fmus, n, ssp=None):
    from ecospy import EcosSimulation, EcosSimulationStructure
    if ssp is None:
        structure = EcosSimulationStructure()
        structure.add_model("catenary", str(fmus["ModalCatenary"]))
        structure.add_model("P1", str(fmus["LumpedPantograph"]))
        for src, svar, dst, dvar in CONNECTIONS:
            structure.make_real_connection(f"{src}::{svar}", f"{dst}::{dvar}")
        structure.add_parameter_set("physical", {
            f"{c}::{v}": value for (c, v), value in
            _parameters(args).items()})
        sim, name = EcosSimulation(step_size=args.step, structure=structure), "physical"
    else:
        from cosim.ssp.export import PARAMETER_SET
        sim, name = EcosSimulation(step_size=args.step, ssp_path=str(ssp)), PARAMETER_SET
    sim.init(parameter_set=name)
    out = {key: np.zeros(n) for key in ("t", *SIGNALS)}
    for i in range(n):
        sim.step()
        out["t"][i] = (i + 1) * args.step
        for key, (c, v) in SIGNALS.items():
            out[key][i] = sim.get_real(f"{c}::{v}")
    if not math.isclose(sim.get_time(), n * args.step, rel_tol=1e-9):
        raise RuntimeError(f"ecospy stopped at {sim.get_time()} s, not {n * args.step} s")
    sim.terminate()
    sim.free()
    return out


def _fmpy_loop(args, fmus, n):
    from cosim.engine.fmu_slave import FmuSlave
    slaves = {"catenary": FmuSlave(fmus["ModalCatenary"], "catenary"),
              "P1": FmuSlave(fmus["LumpedPantograph"], "P1")}
    for (c, v), value in _parameters(args).items():
        slaves[c].set(v, value)
    for s in slaves.values():
        s.setup_experiment(0.0, n * args.step)
        s.enter_initialization_mode()
    for s in slaves.values():
        s.exit_initialization_mode()
    out = {key: np.zeros(n) for key in ("t", *SIGNALS)}
    for i in range(n):
        values = [slaves[src].get(svar) for src, svar, _, _ in CONNECTIONS]
        for (_, _, dst, dvar), value in zip(CONNECTIONS, values):
            slaves[dst].set(dvar, value)
        for s in slaves.values():
            s.do_step(i * args.step, args.step)
        out["t"][i] = (i + 1) * args.step
        for key, (c, v) in SIGNALS.items():
            out[key][i] = slaves[c].get(v)
    for s in slaves.values():
        s.close()
    return out


def _ssp_runner(tool):
    def run(args, fmus, n):
        from cosim.ssp import runners as ssp
        series = (ssp.run_with_fmpy(args.ssp, n) if tool == "fmpy"
                  else ssp.run_with_libcosim(args.ssp, n))
        return {"t": np.array(series["t"]),
                **{key: np.array(series[f"{c}.{v}"]) for key, (c, v) in SIGNALS.items()}}
    return run


MASTERS = {"libcosim": _libcosim, "ecospy": _ecospy, "fmpy-loop": _fmpy_loop,
           "ecospy-ssp": lambda args, fmus, n: _ecospy(args, fmus, n, ssp=args.ssp),
           "libcosim-ssp": _ssp_runner("libcosim"), "fmpy-ssp": _ssp_runner("fmpy")}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("master", choices=sorted(MASTERS))
    parser.add_argument("out", help=".npz file to write")
    parser.add_argument("--step", type=float, required=True, help="macro step [s]")
    parser.add_argument("--duration", type=float, required=True, help="simulated time [s]")
    parser.add_argument("--f-cutoff", type=float, default=60.0)
    parser.add_argument("--catenary-file", default="")
    parser.add_argument("--fmu-dir", required=True)
    parser.add_argument("--static-law", type=float, nargs=2, metavar=("F0", "K"),
                        help="the pantograph's static law for the catenary's F_static_1 [N], "
                             "k_static_1 [N/m] (default: F_static_1 = 120 N only)")
    parser.add_argument("--ssp", help="the exported package (the *-ssp masters)")
    args = parser.parse_args(argv)
    fmus = {name: str(Path(args.fmu_dir) / f"{name}.fmu")
            for name in ("ModalCatenary", "LumpedPantograph")}
    n = int(math.floor(args.duration / args.step + 1e-9))
    series = MASTERS[args.master](args, fmus, n)
    np.savez(args.out, **series)
    print(f"{args.master}: {n} steps, F at the end {series['F'][-1]:.9g} N")
    return 0


if __name__ == "__main__":
    sys.exit(main())
