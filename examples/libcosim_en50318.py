"""The EN 50318:2002 case at 250 km/h co-simulated by libcosim (libcosimpy), not by our master.

This is what a vehicle-tool user does with the two FMUs in a third-party FMI master: load
``ModalCatenary.fmu`` and ``LumpedPantograph.fmu`` as two slaves, set parameters as initial
values, make three plain connections and step:

    pantograph.x              -> catenary.x_1      position along the section [m]
    pantograph.F_contact_next -> catenary.F_1      contact force on the wire, extrapolated to
                                                   the end of the catenary's step [N]
    catenary.w_1              -> pantograph.w_wire contact-wire height under the head [m]

with ``internal_contact = true`` on the pantograph (it computes F = k_c·max(0, y_head − w_wire)
itself, so the master needs no contact law).  libcosim's fixed-step algorithm steps both slaves
in parallel from the values of the previous communication point (Jacobi), at 0.5 ms, like
``modalcat run`` with ``master = "jacobi"``.

libcosim observes the contact force, the position and the wire height with a time-series
observer; the EN 50318 figures are then computed from those series by ``cosim.assess.figures`` (the
code ``modalcat run`` uses).  ``--compare`` also runs ``modalcat run
scenarios/en50318_2002_250.toml`` (in its own process) and prints the relative differences.

Run it (10-20 s on an idle 2-core machine, most of it the 8.64 s of simulated time)::

    python examples/libcosim_en50318.py                 # figures from libcosim
    python examples/libcosim_en50318.py --compare       # ... and against modalcat run
    python examples/libcosim_en50318.py --json out.json # machine-readable (tests/test_foreign_libcosim.py)

``--catenary-contact``: the pantograph in force-input mode (``internal_contact = false``) and the
contact law in the catenary (``contact_on_catenary = true``, docs/lines.md), three plain
connections: pantograph.x -> catenary.x_1, pantograph.y_head -> catenary.y_1,
catenary.F_contact_1_next -> pantograph.F_contact_in (libcosim hands over the values of the
step's start, Jacobi: with ``extrapolate_heads = true`` the catenary extrapolates the head
height from its last two inputs, and the force is extrapolated to the step's end); plus the
start value catenary.F_1 = F_static
(the catenary starts pressed) and catenary.w_1 -> pantograph.w_wire, which in force-input mode
only sets the pantograph's static start on the wire (its ground spring makes its absolute
height matter; docs/lines.md).

Start-up: libcosim leaves initialisation mode in all slaves at once, after exchanging the
values the slaves report *in* initialisation mode.  Our FMUs report their static state for the
inputs set so far while in initialisation mode, so the catenary starts loaded by the pantograph
and the pantograph pressed against the wire: no start-up spike.  The start is not quite the
joint equilibrium ``modalcat run`` computes (the contact force differs by up to 5 N in the first
steps, a transient that dies out); measured against ``modalcat run`` of the same scenario at
Jacobi 1 ms, every EN 50318 figure is within 0.30 % (the actual minimum; mean and σ within
0.02 %; tests/test_foreign_masters.py).  Our own master given the same start reproduces
libcosim's contact force sample by sample (tests/test_foreign_libcosim.py).  Given the catenary's
``x0_1`` and the pantograph's static law (``catenary_reals``: ``F_static_1``, ``k_static_1``
from the pantograph's ``F_static_contact``, ``k_static``), both FMUs start in the joint
equilibrium with no transient (docs/use_in_your_tool.md, "The start").

Exit: the process loads pythonfmu FMU binaries, whose exit handling reads freed memory
(docs/fmu_host.md); ``cosim.process.exit_guard.install_exit_guard()`` is called first, so the process
ends with status 0.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run from a checkout without `pip install -e .`
    sys.path.insert(0, str(ROOT))

from cosim.process.exit_guard import install_exit_guard

install_exit_guard()

SCENARIO = ROOT / "scenarios" / "en50318_2002_250.toml"
NS = 1_000_000_000  # libcosim time unit: nanoseconds


def run_libcosim(fmus: dict, *, speed_kmh: float = 250.0, F_static: float = 120.0,
                 step_s: float = 0.5e-3, duration_s: float = 8.64, f_cutoff_hz: float = 60.0,
                 catenary_file: str = "", x0_m: float = 0.0,
                 uplift_window: tuple[float, float] | None = (240.0, 360.0),
                 catenary_contact: bool = False,
                 catenary_reals: dict | None = None) -> dict:
    """Co-simulate catenary + pantograph in libcosim; return the observed series.

    ``fmus``: {"ModalCatenary": path, "LumpedPantograph": path} (cosim.fmus.build.cached_fmus()).
    Returns {"t", "x", "F", "w", "y_head", "uplift_max"} (numpy arrays, one sample per
    communication point t_i = i·step_s, i = 0..n, row 0 after initialisation) plus
    "init_s" (loading + initialisation + first step), "wall_s" (the remaining steps) and
    "uplift_window" (the window set on the catenary's uplift_start_m/uplift_end_m, or None if the
    FMU has no such parameters).
    ``catenary_reals``: further Real parameters of the catenary {name: value} (e.g. the
    start "x0_1", "F_static_1" of docs/use_in_your_tool.md "The start").
    """
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)   # libcosim logs every FMI Library call at DEBUG
    h_ns = int(round(step_s * NS))
    if h_ns <= 0 or abs(h_ns - step_s * NS) > 1e-6 * h_ns:
        raise ValueError(f"step_s = {step_s!r}: must be a positive whole number of nanoseconds")
    n = int(math.floor(duration_s / step_s + 1e-9))
    t0 = time.perf_counter()

    execution = CosimExecution.from_step_size(h_ns)
    # keep the CosimLocalSlave objects alive as long as the execution
    local = {"catenary": CosimLocalSlave(str(fmus["ModalCatenary"]), "catenary"),
             "P1": CosimLocalSlave(str(fmus["LumpedPantograph"]), "P1")}
    cat = execution.add_local_slave(local["catenary"])
    pan = execution.add_local_slave(local["P1"])
    if cat < 0 or pan < 0:
        raise RuntimeError("libcosim could not add the FMUs as slaves")

    def refs(index):
        return {v.name.decode(): v.reference for v in execution.slave_variables(index)}  # noqa: F821

    rc, rp = refs(cat), refs(pan)

    def check(ok, what):
        if not ok:
            from libcosimpy._internal import get_last_error_message
            raise RuntimeError(f"libcosim: {what} failed: {get_last_error_message()}")

    # parameters (start values set before initialisation)
    check(execution.string_initial_value(cat, rc["catenary_file"], catenary_file),
          "catenary.catenary_file")
    check(execution.real_initial_value(cat, rc["f_cutoff_hz"], float(f_cutoff_hz)),
          "catenary.f_cutoff_hz")
    check(execution.integer_initial_value(cat, rc["n_pantographs"], 1), "catenary.n_pantographs")
    for name, value in (catenary_reals or {}).items():
        check(execution.real_initial_value(cat, rc[name], float(value)), f"catenary.{name}")
    for name, value in (("speed_kmh", speed_kmh), ("F_static", F_static), ("x0", x0_m)):
        check(execution.real_initial_value(pan, rp[name], float(value)), f"P1.{name}")
    check(execution.boolean_initial_value(pan, rp["internal_contact"], not catenary_contact),
          "P1.internal_contact")
    if catenary_contact:
        check(execution.boolean_initial_value(cat, rc["contact_on_catenary"], True),
              "catenary.contact_on_catenary")
        check(execution.boolean_initial_value(cat, rc["extrapolate_heads"], True),
              "catenary.extrapolate_heads")
        check(execution.real_initial_value(cat, rc["F_1"], float(F_static)), "catenary.F_1")
    if uplift_window and {"uplift_start_m", "uplift_end_m"} <= set(rc):
        # as modalcat run does: uplift_max covers only the registration arms in the window
        for name, value in zip(("uplift_start_m", "uplift_end_m"), uplift_window):
            check(execution.real_initial_value(cat, rc[name], float(value)), f"catenary.{name}")
    else:
        uplift_window = None

    # the three plain connections (connect_* return 0 on success)
    links = ((pan, rp["x"], cat, rc["x_1"]), (pan, rp["F_contact_next"], cat, rc["F_1"]),
             (cat, rc["w_1"], pan, rp["w_wire"]))
    if catenary_contact:   # the fourth link only sets the pantograph's static start height
        links = ((pan, rp["x"], cat, rc["x_1"]), (pan, rp["y_head"], cat, rc["y_1"]),
                 (cat, rc["F_contact_1_next"], pan, rp["F_contact_in"]),
                 (cat, rc["w_1"], pan, rp["w_wire"]))
    for src, out, dst, inp in links:
        check(execution.connect_real_variables(src, out, dst, inp) == 0, "connect_real_variables")

    observer = CosimObserver.create_time_series(n + 1)
    check(execution.add_observer(observer), "add_observer")
    force = (cat, rc["F_contact_1"]) if catenary_contact else (pan, rp["F_contact"])
    signals = {"x": (pan, rp["x"]), "F": force, "y_head": (pan, rp["y_head"]),
               "w": (cat, rc["w_1"]), "uplift_max": (cat, rc["uplift_max"])}
    for index, vr in signals.values():
        check(observer.start_time_series(index, vr, CosimVariableType.REAL), "start_time_series")

    check(execution.step(1), "step 1 (initialisation)")   # libcosim initialises on the 1st step
    t1 = time.perf_counter()
    if n > 1:
        check(execution.step(n - 1), f"steps 2..{n}")
    t2 = time.perf_counter()
    status = execution.status()
    if status.current_time != n * h_ns:
        raise RuntimeError(f"libcosim stopped at {status.current_time} ns, not {n * h_ns} ns")

    out = {}
    for key, (index, vr) in signals.items():
        # libcosimpy 0.0.6 trims its result by the number of zero step numbers, which drops
        # one real sample when step 0 is among them: read step 0 alone (2 asked, 1 kept), then
        # steps 1..n in one exact read (no unused slots, no zero step number).
        tp0, st0, v0 = observer.time_series_real_samples(index, vr, 0, 2)
        tp, st, v = observer.time_series_real_samples(index, vr, 1, n)
        steps = list(st0) + list(st)
        if steps != list(range(n + 1)):
            raise RuntimeError(f"time series of {key}: steps {steps[:3]}..{steps[-3:]} "
                               f"({len(steps)}), expected 0..{n}")
        out[key] = np.array(list(v0) + list(v), dtype=float)
        if "t" not in out:
            out["t"] = np.array(list(tp0) + list(tp), dtype=np.int64) * (1.0 / NS)
    out["init_s"], out["wall_s"] = t1 - t0, t2 - t1
    out["steps"] = n
    out["uplift_window"] = uplift_window
    del observer, execution, local
    return out


def figures_of(series: dict, start_m: float = 240.0, end_m: float = 360.0,
               lowpass_hz: float = 20.0) -> dict:
    """EN 50318 figures from observed series, with cosim.assess.figures as `modalcat run` does
    (cosim.assess.evaluate.evaluate for one pantograph).

    Uplift at the support: the catenary FMU's uplift_max output, maximum over the run; when the
    FMU has no uplift window parameters (older builds: all arms of the section), only over the
    samples with the pantograph in the window, so that the start-up transient at x = 0 is left
    out."""
    from cosim.assess import figures as metrics
    fig = metrics.contact_figures(series["t"], series["x"], series["F"], start_m=start_m,
                                  end_m=end_m, lowpass_hz=lowpass_hz)
    inside = None
    if series.get("uplift_window") is None:
        inside = (series["x"] >= start_m) & (series["x"] <= end_m)
    fig["uplift_max_mm"] = metrics.uplift_max_mm(series["uplift_max"], time_mask=inside)
    return {key: fig[key] for key in metrics.FIGURES}


def modalcat_figures(out_dir: Path, step_s: float) -> dict:
    """Figures of ``modalcat run scenarios/en50318_2002_250.toml`` (our master, through fmpy)
    coupled as libcosim couples: Jacobi at ``step_s`` (a copy of the scenario with those two
    keys changed). Run as a separate process: pythonfmu FMUs share one interpreter per process,
    and an FMU loaded a second time from another unpacked folder (libcosim's, deleted when its
    execution ends) would find the first copy's modules in sys.modules."""
    import re
    import subprocess
    text = SCENARIO.read_text()
    for key, value in (("master", '"jacobi"'), ("macro_step_s", repr(float(step_s)))):
        text, n = re.subn(rf"^{key}\s*=.*$", f"{key} = {value}", text, flags=re.M)
        if n != 1:
            raise RuntimeError(f"{SCENARIO}: expected one {key} line, found {n}")
    scenario = Path(out_dir).with_suffix(".toml")
    scenario.parent.mkdir(parents=True, exist_ok=True)
    scenario.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(scenario), "--out",
                           str(out_dir), "--no-plot"], capture_output=True, text=True,
                          cwd=str(ROOT))
    if proc.returncode != 0:
        raise RuntimeError(f"modalcat run failed (rc {proc.returncode}): {proc.stderr.strip()}")
    metrics = json.loads((Path(out_dir) / "metrics.json").read_text())
    return {k: v for k, v in metrics["pantographs"][0].items() if k != "name"}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=8.64,
                        help="simulated time [s] (default 8.64: x = 0..600 m at 250 km/h)")
    parser.add_argument("--step", type=float, default=0.5e-3, help="macro step [s]")
    parser.add_argument("--compare", action="store_true",
                        help="also run the scenario through modalcat's own master and compare")
    parser.add_argument("--json", help="write the figures (and timings) to this JSON file")
    parser.add_argument("--npz", help="write the observed series to this .npz file")
    parser.add_argument("--f-cutoff", type=float, default=60.0,
                        help="catenary modes kept [Hz] (default 60)")
    parser.add_argument("--catenary-file", default="",
                        help="catenary TOML (default: the built-in EN 50318:2002 catenary)")
    parser.add_argument("--catenary-contact", action="store_true",
                        help="pantograph in force-input mode, contact law in the catenary FMU")
    parser.add_argument("--fmu-dir", help="folder with ModalCatenary.fmu and "
                        "LumpedPantograph.fmu (default: cosim.fmus.build.cached_fmus())")
    args = parser.parse_args(argv)

    if args.fmu_dir:
        fmus = {name: Path(args.fmu_dir) / f"{name}.fmu"
                for name in ("ModalCatenary", "LumpedPantograph")}
    else:
        from cosim.fmus.build import cached_fmus
        fmus = cached_fmus()

    series = run_libcosim(fmus, duration_s=args.duration, step_s=args.step,
                          f_cutoff_hz=args.f_cutoff, catenary_file=args.catenary_file,
                          catenary_contact=args.catenary_contact)
    if args.npz:
        np.savez(args.npz, **{k: v for k, v in series.items() if isinstance(v, np.ndarray)})
    full = args.duration * 250.0 / 3.6 >= 360.0 and not args.catenary_file
    if not full:  # a short or custom run: no EN 50318 window to evaluate
        print(f"libcosim: {series['steps']} steps, F_contact at the end "
              f"{series['F'][-1]:.6g} N; initialisation {series['init_s']:.1f} s, "
              f"stepping {series['wall_s']:.1f} s")
        return 0
    from cosim.assess import figures as metrics, standards, tables
    lib = figures_of(series)
    report = {"libcosim": lib,
              "run": {"init_s": series["init_s"], "wall_s": series["wall_s"],
                      "steps": series["steps"], "simulated_s": float(series["t"][-1]),
                      "F_first_steps_N": [float(f) for f in series["F"][:3]]}}
    columns = [dict(lib, name="libcosim")]
    if args.compare:
        import tempfile
        with tempfile.TemporaryDirectory(prefix="modalcat_run_") as tmp:
            ours = modalcat_figures(Path(tmp) / "out", args.step)
        report["modalcat"] = ours
        report["relative"] = {k: (lib[k] - ours[k]) / abs(ours[k]) if ours[k] else None
                              for k in metrics.FIGURES}
        columns.append(dict(ours, name="modalcat run"))
    print(tables.format_table(columns, standards.acceptance_rows(lib, "EN 50318:2002", 250)))
    if args.compare:
        print("libcosim relative to modalcat run: " + ", ".join(
            f"{k} {100 * v:+.2f} %" for k, v in report["relative"].items() if v is not None))
    print(f"libcosim: {report['run']['simulated_s']:.3f} s simulated, {series['steps']} steps; "
          f"initialisation {series['init_s']:.1f} s, stepping {series['wall_s']:.1f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
