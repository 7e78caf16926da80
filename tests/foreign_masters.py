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
* ``c-host``: tests/c_host.c, a plain Jacobi master in C (compiled here with the system C
  compiler), run with nothing but PATH=/usr/bin:/bin, HOME and LANG in its environment; the
  same parameters and connections.
* ``ecospy-ssp``, ``libcosim-ssp``, ``fmpy-ssp``: the package written by ``modalcat export-ssp``
  (``--ssp``), run by Ecos (parameter set ``initialValues``), libcosim and fmpy's simulate_ssp
  (cosim.ssp.runners.run_with_fmpy).

``--abuse`` (libcosim, ecospy, fmpy-loop, c-host): after the steps, set the catenary's fixed
parameter ``f_cutoff_hz`` (FMI 2.0 refuses it after initialisation), take one more step, print
``n_errors=N`` (the catenary's count of refused calls) where the master can still read it, then
terminate and free as the master does; no series is written.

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


def _fmpy_loop(args, fmus, n, keep_open=False):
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
    if keep_open:
        return {"slaves": slaves}
    for s in slaves.values():
        s.close()
    return out


def _c_host(args, fmus, n, abuse=False):
    import shutil
    import tempfile

    from native_host import HostRun, bare_env, compile_host, read_csv

    from cosim.fmus.build import c_compiler
    tmp = Path(tempfile.mkdtemp(prefix="modalcat-c-host-"))
    try:
        run = HostRun(compile_host(c_compiler(), tmp / "c_host"))
        idx = {"catenary": run.add_fmu(Path(fmus["ModalCatenary"]), tmp / "catenary"),
               "P1": run.add_fmu(Path(fmus["LumpedPantograph"]), tmp / "P1")}
        for (c, v), value in _parameters(args).items():
            run.param(idx[c], v, value)
        for src, svar, dst, dvar in CONNECTIONS:
            run.connect(idx[src], svar, idx[dst], dvar)
        for c, v in SIGNALS.values():
            run.record(idx[c], v)
        cat = idx["catenary"]
        extra = ["-a", str(cat), run.vr(cat, "f_cutoff_hz"), "-e", str(cat),
                 run.vr(cat, "n_errors")] if abuse else []
        proc = run.run(args.step, n, bare_env(tmp), tmp / "series.csv", *extra)
        sys.stderr.write(proc.stderr)
        if proc.returncode != 0:
            raise RuntimeError(f"c_host exited with status {proc.returncode}")
        if abuse:
            line = [x for x in proc.stdout.splitlines() if x.startswith("integer ")][0]
            print(f"n_errors={line.split('=')[1].strip()}")
            return None
        data = read_csv(tmp / "series.csv")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"t": data[:, 0], **{key: data[:, j + 1] for j, key in enumerate(SIGNALS)}}


def _libcosim_abuse(args, fmus, n):
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimSlave import CosimLocalSlave
    log_output_level(CosimLogLevel.WARNING)   # the FMUs' error messages, not every FMIL call
    ex = CosimExecution.from_step_size(int(round(args.step * 1e9)))
    local = {"catenary": CosimLocalSlave(str(fmus["ModalCatenary"]), "catenary"),
             "P1": CosimLocalSlave(str(fmus["LumpedPantograph"]), "P1")}
    idx = {c: ex.add_local_slave(s) for c, s in local.items()}
    refs = {c: {v.name.decode(): (v.reference, v.type) for v in ex.slave_variables(i)}
            for c, i in idx.items()}
    setters = {CosimVariableType.REAL: ex.real_initial_value,
               CosimVariableType.INTEGER: ex.integer_initial_value,
               CosimVariableType.BOOLEAN: ex.boolean_initial_value,
               CosimVariableType.STRING: ex.string_initial_value}
    for (c, v), value in _parameters(args).items():
        ref, vtype = refs[c][v]
        setters[CosimVariableType(vtype)](idx[c], ref, value)
    for src, svar, dst, dvar in CONNECTIONS:
        ex.connect_real_variables(idx[src], refs[src][svar][0], idx[dst], refs[dst][dvar][0])
    manipulator = CosimManipulator.create_override()
    ex.add_manipulator(manipulator)
    if not ex.step(n):
        raise RuntimeError("libcosim failed before the refused call")
    manipulator.slave_real_values(idx["catenary"], [refs["catenary"]["f_cutoff_hz"][0]], [30.0])
    print(f"step after the refused set: {ex.step(1)}")   # libcosim stops: the set failed
    del ex, manipulator, local


def _ecospy_abuse(args, fmus, n):
    from ecospy import EcosSimulation, EcosSimulationStructure
    structure = EcosSimulationStructure()
    structure.add_model("catenary", str(fmus["ModalCatenary"]))
    structure.add_model("P1", str(fmus["LumpedPantograph"]))
    for src, svar, dst, dvar in CONNECTIONS:
        structure.make_real_connection(f"{src}::{svar}", f"{dst}::{dvar}")
    structure.add_parameter_set("physical", {f"{c}::{v}": value for (c, v), value in
                                             _parameters(args).items()})
    sim = EcosSimulation(step_size=args.step, structure=structure)
    sim.init(parameter_set="physical")
    for _ in range(n):
        sim.step()
    sim.set_real("catenary::f_cutoff_hz", 30.0)   # Ecos applies it before its next step
    sim.step()
    print(f"n_errors={sim.get_integer('catenary::n_errors')}")
    sim.terminate()
    sim.free()


def _fmpy_abuse(args, fmus, n):
    from cosim.engine.fmu_slave import FmuError
    out = _fmpy_loop(args, fmus, n, keep_open=True)
    cat = out["slaves"]["catenary"]
    try:
        cat.set("f_cutoff_hz", 30.0)
    except FmuError as exc:
        print(f"refused: status {exc.status}: {exc}")
    print(f"n_errors={cat.get('n_errors')}")
    for s in out["slaves"].values():
        s.close()                   # fmi2Terminate (if healthy) and fmi2FreeInstance


ABUSE = {"libcosim": _libcosim_abuse, "ecospy": _ecospy_abuse, "fmpy-loop": _fmpy_abuse,
         "c-host": lambda args, fmus, n: _c_host(args, fmus, n, abuse=True)}


def _ssp_runner(tool):
    def run(args, fmus, n):
        from cosim.ssp import runners as ssp
        series = (ssp.run_with_fmpy(args.ssp, n) if tool == "fmpy"
                  else ssp.run_with_libcosim(args.ssp, n))
        return {"t": np.array(series["t"]),
                **{key: np.array(series[f"{c}.{v}"]) for key, (c, v) in SIGNALS.items()}}
    return run


MASTERS = {"libcosim": _libcosim, "ecospy": _ecospy, "fmpy-loop": _fmpy_loop, "c-host": _c_host,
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
    parser.add_argument("--abuse", action="store_true",
                        help="a refused call after the steps, then teardown (no series)")
    args = parser.parse_args(argv)
    fmus = {name: str(Path(args.fmu_dir) / f"{name}.fmu")
            for name in ("ModalCatenary", "LumpedPantograph")}
    n = int(math.floor(args.duration / args.step + 1e-9))
    if args.abuse:
        ABUSE[args.master](args, fmus, n)
        print(f"{args.master}: teardown done")
        return 0
    series = MASTERS[args.master](args, fmus, n)
    np.savez(args.out, **series)
    print(f"{args.master}: {n} steps, F at the end {series['F'][-1]:.9g} N")
    return 0


if __name__ == "__main__":
    sys.exit(main())
