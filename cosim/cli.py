"""``modalcat`` command line: run scenarios, build the FMUs, export a scenario as SSP."""
from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from fmu_catenary import CatenaryInputError
from fmu_catenary.resources import MEMORY_LIMIT_ENV
from fmu_pantograph import PantographInputError

from cosim.fmus.build import BuildError
from cosim.errors import InputError

BAD_INPUT = (InputError, CatenaryInputError, PantographInputError)


def _run(args) -> int:
    from cosim.process import tempdirs
    from cosim.run.checks import check_output, check_scenario
    from cosim.inputs.scenario import load_scenario

    if args.memory_limit_gb is not None:     # read by every model set-up of this process
        os.environ[MEMORY_LIMIT_ENV] = repr(args.memory_limit_gb)
    tempdirs.clean_temp_leftovers()
    scenario = load_scenario(args.scenario)
    cat = check_scenario(scenario)
    if args.monolithic or args.compare_monolithic:
        from cosim.run.monolithic import check_monolithic
        check_monolithic(scenario)      # built-in pantographs only, refused before any work
    key, file = ("--out", "<command line>") if args.out else ("output.dir", str(scenario.path))
    value = args.out or scenario.output.dir
    out = check_output(value, file, key)
    try:
        lock = tempdirs.OutputLock(out).acquire()
    except OSError as exc:
        raise InputError.at(file, key, value, exc.strerror or str(exc)) from None
    if not args.no_plot:
        _matplotlib_config_dir()
    with lock:
        return _run_checked(args, scenario, cat, out)


def _matplotlib_config_dir() -> None:
    """A temporary MPLCONFIGDIR (removed at exit) when matplotlib's default configuration or
    cache directory is not writable (read-only HOME or cache), instead of its two-line warning."""
    import atexit
    import shutil
    import tempfile

    from cosim.process import tempdirs
    if os.environ.get("MPLCONFIGDIR"):
        return
    home = Path.home()
    try:
        for base, default in (("XDG_CONFIG_HOME", ".config"), ("XDG_CACHE_HOME", ".cache")):
            d = Path(os.environ.get(base) or home / default) / "matplotlib"
            d.mkdir(parents=True, exist_ok=True)
            if not os.access(d, os.W_OK):
                raise PermissionError(d)
        return
    except OSError:
        pass
    tmp = tempdirs.make_dir(tempfile.gettempdir(), "modalcat-mpl-")
    atexit.register(shutil.rmtree, tmp, True)
    os.environ["MPLCONFIGDIR"] = str(tmp)


def _catenary_input_error(exc, scenario):
    """The catenary FMU refused its set-up: the core's own one-line reason if the catenary
    description is the cause (the same message as on the --monolithic path), else None."""
    if not (exc.slave or "").startswith("catenary") or (exc.time or 0.0) > 0.0:
        return None
    from fmu_catenary import Catenary, CatenaryModel
    from fmu_catenary.line import load_description
    try:
        desc = load_description(scenario.catenary_file)
        if not isinstance(desc, Catenary):
            return None
        CatenaryModel(desc, scenario.simulation.f_cutoff_hz,
                      n_pantographs=len(scenario.pantographs))
    except CatenaryInputError as cause:
        return cause
    return None


def _run_checked(args, scenario, cat, out) -> int:
    from cosim.assess.tables import format_table
    from cosim.engine.fmu_slave import FmuError
    from cosim.output.progress import Progress
    from cosim.assess.evaluate import compare, evaluate, window_figures
    from cosim.assess.tables import format_comparison
    from cosim.output.results_dir import write_outputs

    results = {}
    if args.monolithic or args.compare_monolithic:
        from cosim.run.monolithic import run_monolithic
        bar = Progress("monolithic")
        results["monolithic"] = run_monolithic(scenario, progress=bar)
        bar.done()
    if not args.monolithic:
        from cosim.run.cosimulation import run_scenario_cosim
        bar = Progress("co-simulation")
        try:
            results["cosim"] = run_scenario_cosim(scenario, progress=bar, support_x=cat.support_x,
                                                  dropper_x=cat.dropper_x,
                                                  ordering=args.master)
        except FmuError as exc:
            cause = _catenary_input_error(exc, scenario)
            if cause is not None:
                raise cause from None
            raise
        bar.done()
    main = results["monolithic" if args.monolithic else "cosim"]
    figures, acceptance = evaluate(main, scenario)
    if args.compare_monolithic:
        mono_figs, _ = evaluate(results["monolithic"], scenario)
        rows = compare(figures, mono_figs)
        main.run["compare_monolithic"] = rows
        main.run["monolithic_wall_s"] = results["monolithic"].run["wall_s"]
    windows = window_figures(main, scenario, cat)
    write_outputs(out, main, scenario, figures, acceptance, plot=not args.no_plot, catenary=cat,
                  windows=windows)
    if args.animate:
        from cosim.output.animation import write_animation
        write_animation(out / "animation.gif", scenario)
    print(format_table(figures, acceptance))
    for w in windows or ():
        print(f"\n{w['name']}: {w['start_m']:g} - {w['end_m']:g} m")
        print(format_table(w["pantographs"]))
    if args.compare_monolithic:
        print(format_comparison(main.run["compare_monolithic"]))
    r = main.run
    print(f"{r['master']}: {r['simulated_s']:.3f} s simulated in {r['wall_s']:.2f} s "
          f"({r['real_time_factor']:.1f}x real time), {r['macro_steps']} steps of "
          f"{r['macro_step_s'] * 1e3:g} ms; results in {out}")
    return 0


def _build(args) -> int:
    from cosim.fmus.build import build_fmus
    try:
        paths = build_fmus(Path(args.out))
    except OSError as exc:
        raise InputError.at("<command line>", "--out", args.out,
                            f"cannot write there: {exc.strerror or exc}") from None
    for name, path in paths.items():
        print(f"{name}: {path}")
    return 0


def _export_ssp(args) -> int:
    from cosim.inputs.scenario import load_scenario
    from cosim.ssp.export import export_ssp, jacobi_step
    scenario = load_scenario(args.scenario)
    path = export_ssp(scenario, args.out)
    _step, warning = jacobi_step(scenario)
    if warning:
        print(f"modalcat: warning: {warning}", file=sys.stderr)
    print(f"SSP package: {path}")
    if scenario.catenary_file:
        cat = path.with_name(path.stem + "_catenary.toml")
        print(f"catenary file (referenced by absolute path, keep it with the package): {cat}")
    return 0


def _study(args) -> int:
    from cosim.process import tempdirs
    from cosim.process.signals import received_signal
    from cosim.study.cluster import parse_address, scheduler_security
    from cosim.study.runner import StudyProgress, format_summary, run_study, start_fork_server
    from cosim.study.variants import load_study
    scheduler = security = None
    workers = _workers(args.workers)
    if args.scheduler is not None:
        scheduler = parse_address(args.scheduler)
        security = scheduler_security(scheduler, args.tls_ca_file, args.tls_cert, args.tls_key)
    else:
        scheduler_security("tcp://", args.tls_ca_file, args.tls_cert, args.tls_key)
        start_fork_server()         # the local workers' imports, while the study is read
    tempdirs.clean_temp_leftovers()
    study = load_study(args.study, monolithic=True if args.monolithic else None, out_dir=args.out)
    if study.out_dir.exists() and not study.out_dir.is_dir():
        raise InputError.at(str(args.out or study.path), "--out" if args.out else "output.dir",
                            str(study.out_dir), "exists and is not a directory")
    bar = StudyProgress(len(study.variants))
    try:
        doc = run_study(study, scheduler=scheduler, security=security, n_workers=workers,
                        progress=bar)
    finally:
        bar.close()
    s = doc["summary"]
    lost = s.get("interrupted")
    kept = (f"with {s['ok'] + s['failed']} of {len(study.variants)} variants finished (kept in "
            f"{study.out_dir}); run the same command again to resume")
    signum = received_signal()
    if lost and signum is not None:       # Ctrl-C / SIGTERM: this one line, nothing else
        print(f"modalcat study: {lost} {kept}", file=sys.stderr)
        return 128 + signum
    if s.get("reused"):
        print(f"resumed: {s['reused']} of {len(study.variants)} reused")
    print(format_summary(study, doc))
    print(f"results in {study.out_dir}: study.csv, study.json, study.png")
    if lost:
        print(f"modalcat study: {lost} {kept}", file=sys.stderr)
    return 0 if s["failed"] == 0 and not lost else 1


def _workers(text) -> int | None:
    """--workers: None (one per core) or an integer 1-256; InputError otherwise."""
    if text is None:
        return None
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 1 <= value <= 256:
        raise InputError.at("<command line>", "--workers", text, "must be an integer 1-256")
    return value


def _positive_gb(text):
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"{text!r}: must be a number of GB > 0")
    return value


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="modalcat", description="Modal pantograph-catenary "
                                     "dynamics: FMI co-simulation and EN 50318 validation.")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run", help="run a scenario file and report the EN 50318 figures")
    p.add_argument("scenario", help="scenario TOML file (see scenarios/)")
    p.add_argument("--out", help="output directory (default: the scenario's [output] dir)")
    p.add_argument("--monolithic", action="store_true",
                   help="step the physics cores directly (the reference), no FMUs")
    p.add_argument("--compare-monolithic", action="store_true",
                   help="also run the monolithic reference and report the co-simulation error")
    p.add_argument("--no-plot", action="store_true", help="do not write report.png")
    p.add_argument("--master", choices=("jacobi", "gauss-seidel"),
                   help="coupling algorithm, overriding the scenario's simulation.master")
    p.add_argument("--animate", action="store_true", help="also write animation.gif: the "
                   "contact-wire deflection with the moving pantograph(s) (from a monolithic run)")
    p.add_argument("--memory-limit-gb", type=_positive_gb, metavar="GB",
                   help=f"refuse a run whose estimated peak memory exceeds GB (default: "
                   f"${MEMORY_LIMIT_ENV}, else half of the available memory)")
    p.set_defaults(func=_run)
    b = sub.add_parser("build", help="build ModalCatenary.fmu and LumpedPantograph.fmu")
    b.add_argument("--out", default=".", help="output directory (default: .)")
    b.set_defaults(func=_build)
    st = sub.add_parser("study", help="run a study (speed sweep, parameter grid, Monte Carlo "
                        "geometry) on Dask and assess it (EN 50318, EN 50367 / TSI ENE)")
    st.add_argument("study", help="study TOML file (see studies/)")
    st.add_argument("--out", help="output directory (default: the study's [output] dir)")
    st.add_argument("--scheduler", help="address of a running Dask scheduler, tcp://HOST:PORT or "
                    "tls://HOST:PORT (default: a local cluster, one worker process per core); a "
                    "scheduler can run code in this process: connect only to one you trust "
                    "(docs/trust.md)")
    st.add_argument("--tls-ca-file", metavar="FILE", help="tls:// scheduler: the CA certificate "
                    "(default: Dask's distributed.comm.tls.ca-file)")
    st.add_argument("--tls-cert", metavar="FILE", help="tls:// scheduler: this client's "
                    "certificate (default: distributed.comm.tls.client.cert)")
    st.add_argument("--tls-key", metavar="FILE", help="tls:// scheduler: this client's key, "
                    "unless in the certificate file (default: distributed.comm.tls.client.key)")
    st.add_argument("--workers", help="local worker processes, 1-256 (default: "
                    "one per core)")
    st.add_argument("--monolithic", action="store_true",
                    help="step the physics cores directly in every variant, no FMUs")
    st.set_defaults(func=_study)
    e = sub.add_parser("export-ssp", help="write the scenario as an SSP 1.0 package (FMUs, "
                       "connections, parameters) for libcosim, fmpy and other SSP tools")
    e.add_argument("scenario", help="scenario TOML file (see scenarios/)")
    e.add_argument("out", help="the .ssp file to write")
    e.set_defaults(func=_export_ssp)
    args = parser.parse_args(argv)
    from cosim.engine.fmu_slave import cleanup_extracted
    from cosim.process.signals import handle_signals, received_signal
    owns_process = argv is None     # the program itself, not a call from Python code
    previous = handle_signals()
    try:
        rc = args.func(args)
    except BaseException as exc:
        rc = _failure(exc)
    finally:
        if owns_process:
            handle_signals(armed=False)   # the clean-up below is not interrupted
            cleanup_extracted()
        else:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    signum = received_signal()
    if signum is not None and rc == 0:   # it came when the work was done
        print(f"modalcat: interrupted by {signal.Signals(signum).name} after the work was "
              "complete", file=sys.stderr)
        rc = 128 + signum
    return rc


def _failure(exc) -> int:
    """One line on stderr and the exit status for an exception that ends a command."""
    from cosim.engine.fmu_slave import FmuError
    from cosim.process.signals import received_signal
    signum = received_signal()
    if signum is not None:    # whatever it became on its way (an FMU reports a failed call)
        print(f"modalcat: interrupted by {signal.Signals(signum).name}; no results written, "
              "temporary files removed", file=sys.stderr)
        return 128 + signum
    if isinstance(exc, BAD_INPUT):
        print(f"modalcat: error: {exc}", file=sys.stderr)
        return 2
    if isinstance(exc, KeyboardInterrupt):
        print("modalcat: interrupted", file=sys.stderr)
        return 130
    if isinstance(exc, (FmuError, BuildError)):
        print(f"modalcat: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    raise exc


if __name__ == "__main__":
    sys.exit(main())
