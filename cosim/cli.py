"""``modalcat`` command line: run scenarios, build the FMUs, export a scenario as SSP."""
from __future__ import annotations

import argparse
import atexit
import gc
import os
import shutil
import signal
import sys
import tempfile
from pathlib import Path

from cosim.engine.algorithms import ORDERINGS
from cosim.errors import InputError, OperationError
from cosim.process import tempdirs
from cosim.process.signals import handle_signals, received_signal
from cosim.process.tempdirs import multiprocessing_tempdir
from cosim.version import installed_version

# Each command imports what it runs (below, in its function): the top stays light, so that
# `modalcat study` starts its workers' fork server before the heavy imports, and a `run` loads
# neither Dask nor the SSP writer.  What a command imports is not reloaded: Python caches it.

#: the environment variable of --memory-limit-gb (fmu_catenary.resources.MEMORY_LIMIT_ENV,
#: equal by test; named here so that the help needs no import of the core)
MEMORY_LIMIT_ENV = "MODALCAT_MEMORY_LIMIT_GB"


def bad_input_errors() -> tuple:
    """The bad-input errors, exit status 2 (the exceptions and exit statuses: cosim/errors.py)."""
    from fmu_catenary import CatenaryInputError
    from fmu_pantograph import PantographInputError
    return (InputError, CatenaryInputError, PantographInputError)


def __getattr__(name):          # cosim.cli.BAD_INPUT, as before, imported when asked for
    if name == "BAD_INPUT":
        return bad_input_errors()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _run(args) -> int:
    from cosim.inputs.overrides import overridden
    if args.memory_limit_gb is not None:     # read by every model set-up of this process
        os.environ[MEMORY_LIMIT_ENV] = repr(args.memory_limit_gb)
    tempdirs.clean_temp_leftovers()
    with overridden(args.scenario, _settings(args)) as scenario:
        return _run_scenario(args, scenario)


def _run_scenario(args, scenario) -> int:
    from cosim.output.results_dir import check_owned
    from cosim.run.checks import check_animation, check_output, check_scenario
    from cosim.run.monolithic import check_monolithic
    if args.strict:
        _check_strict(scenario.acceptance.standard, scenario.path, "acceptance.standard")
    cat = check_scenario(scenario)
    if args.monolithic or args.compare_monolithic:
        check_monolithic(scenario)      # built-in pantographs only, refused before any work
    if args.animate:
        check_animation(scenario, cat)  # one catenary, built-in pantographs: before the run
    key, file = ("--out", "<command line>") if args.out else ("output.dir", str(scenario.path))
    value = args.out or scenario.output.dir
    out = check_output(value, file, key)
    check_owned(out, file, key, value)      # ModalCat replaces only its own results
    try:
        lock = tempdirs.OutputLock(out).acquire()
    except OSError as exc:
        raise InputError.at(file, key, value, exc.strerror or str(exc)) from None
    if not args.no_plot:
        _matplotlib_config_dir()
    with lock:
        return _run_checked(args, scenario, cat, out)


def _settings(args) -> dict:
    """The ``--set KEY=VALUE`` options as {dotted key: value} (the last of a key wins)."""
    from cosim.inputs.overrides import parse_assignment
    return dict(parse_assignment(text) for text in args.set or ())


def _matplotlib_config_dir() -> None:
    """A temporary MPLCONFIGDIR (removed at exit) when matplotlib's default configuration or
    cache directory is not writable (read-only HOME or cache), instead of its two-line warning."""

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


def _run_checked(args, scenario, cat, out) -> int:
    from cosim.run.checks import LOST_CONTACT_EXIT, lost_contact
    from modalcat.api import run_loaded
    if args.animate:
        from cosim.output.animation import write_animation
    result = run_loaded(scenario, monolithic=args.monolithic,
                        compare_monolithic=args.compare_monolithic, master=args.master,
                        catenary=cat)
    animation = (lambda path: write_animation(path, scenario)) if args.animate else None
    result.write(out, plot=not args.no_plot, animation=animation)
    print(f"{result.summary()}; results in {out}")
    why = lost_contact(result.figures, scenario)
    if why is not None:            # written for inspection, not reported as a normal result
        print(f"modalcat: implausible run: {why}", file=sys.stderr)
        return LOST_CONTACT_EXIT
    return _strict_status(result.acceptance) if args.strict else 0


STRICT_FAILED = 3     # exit status of --strict when a figure is outside its limit


def _check_strict(standard, file, key) -> None:
    """--strict needs a standard to check against (refused before any work)."""
    if not standard:
        raise InputError.at(file, key, reason="--strict needs a standard to check the figures "
                            "against (none is given)")


def _strict_status(acceptance) -> int:
    """--strict: STRICT_FAILED when an applicable limit is missed that is not the documented,
    expected deviation of that standard and speed (the table marks those XFAIL), else 0."""
    from cosim.assess.standards import strict_failure
    if not strict_failure(acceptance):
        return 0
    missed = [f"{r['label']}{' (' + r['pantograph'] + ')' if r.get('pantograph') else ''}"
              for r in acceptance["rows"] if r["applicable"] and not r["passed"]
              and not r["expected_deviation"]]
    print(f"modalcat: --strict: outside the {acceptance['standard']} limits: "
          + "; ".join(missed), file=sys.stderr)
    return STRICT_FAILED


def _evaluate(args) -> int:
    """modalcat evaluate: the figures (and acceptance) of a recorded series CSV."""
    import json
    from cosim.assess.evaluate import evaluate_series
    from cosim.assess.series import read_series_csv
    from cosim.assess.tables import format_table
    if args.strict:
        _check_strict(args.standard, "<command line>", "--standard")
    params = _standard_parameters(args.standard, args.param)
    series = read_series_csv(args.timeseries)
    inferred = series.speed_kmh()
    speed = inferred if args.speed_kmh is None else args.speed_kmh
    if args.speed_kmh is not None and not abs(speed - inferred) <= 0.01 * abs(speed):
        raise InputError.at("<command line>", "--speed-kmh", speed,
                            f"the series moves at {inferred:g} km/h ({args.timeseries})")
    try:
        figures, acceptance = evaluate_series(
            series.t, series.x, series.F, series.uplift, start_m=args.start_m,
            end_m=args.end_m, lowpass_hz=args.lowpass_hz, standard=args.standard,
            speed_kmh=speed, names=series.names, parameters=params)
    except ValueError as exc:
        raise InputError.at(args.timeseries, None, reason=str(exc)) from None
    if args.json:
        print(json.dumps({"pantographs": figures, "acceptance": acceptance,
                          "evaluation": {"file": str(args.timeseries), "speed_kmh": speed,
                                         "start_m": args.start_m, "end_m": args.end_m,
                                         "lowpass_hz": args.lowpass_hz}}, indent=1))
    else:
        print(f"{args.timeseries}: {speed:g} km/h, window {args.start_m:g}-{args.end_m:g} m, "
              f"low-pass {args.lowpass_hz:g} Hz" + ("" if series.uplift is not None else
                                                   "; no uplift column"))
        print(format_table(figures, acceptance))
    return _strict_status(acceptance) if args.strict else 0


def _standard_parameters(standard, items) -> dict:
    """--standard and its --param NAME=VALUE overrides, checked against the standard's file."""
    from cosim.assess.criteria import find_set
    from cosim.assess.standards import standard_names
    if not standard:
        if items:
            raise InputError.at("<command line>", "--param", items[0], "needs a --standard")
        return {}
    cset = find_set(standard)
    if cset is None:
        raise InputError.at("<command line>", "--standard", standard, "unknown standard (known: "
                            + ", ".join(f'"{s}"' for s in standard_names()) + ")")
    params = {}
    for item in items or ():
        name, _, text = item.partition("=")
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if name not in cset.parameters or not value > 0 or value == float("inf"):
            raise InputError.at("<command line>", "--param", item, "must be NAME=VALUE with "
                                "NAME one of " + (", ".join(cset.parameters) or "(none)")
                                + f" of {cset.name} and VALUE > 0")
        params[name] = value
    return params


def _add_evaluate_parser(sub) -> None:
    from cosim.inputs.defaults import (DEFAULT_ANALYSIS_END_M, DEFAULT_ANALYSIS_START_M,
                                       DEFAULT_LOWPASS_HZ)
    v = sub.add_parser("evaluate", help="assess a recorded contact-force series (ours or another "
                       "tool's CSV) with ModalCat's method (docs/evaluation.md)")
    v.add_argument("timeseries", help="CSV with columns t_s (or t), x_1_m, F_1_N (or x, F), "
                   "optional uplift_max_m; a run's timeseries.csv is one")
    v.add_argument("--standard", help='compare with a standard: "EN 50318:2002", "TSI ENE AC", '
                   '"TSI ENE DC 3kV" (default: figures only)')
    v.add_argument("--speed-kmh", type=float, help="train speed [km/h] (default: the series' "
                   "own, from x and t)")
    v.add_argument("--start-m", type=float, default=DEFAULT_ANALYSIS_START_M,
                   help=f"analysis window start [m] (default {DEFAULT_ANALYSIS_START_M:g})")
    v.add_argument("--end-m", type=float, default=DEFAULT_ANALYSIS_END_M,
                   help=f"analysis window end [m] (default {DEFAULT_ANALYSIS_END_M:g})")
    v.add_argument("--lowpass-hz", type=float, default=DEFAULT_LOWPASS_HZ,
                   help=f"low-pass cut-off [Hz] (default {DEFAULT_LOWPASS_HZ:g})")
    v.add_argument("--param", action="append", metavar="NAME=VALUE", help="a parameter of the "
                   "standard's set, as in a scenario's [acceptance] (e.g. "
                   "steady_arm_free_space_mm=150); repeatable")
    v.add_argument("--json", action="store_true", help="print the figures and acceptance as JSON")
    _add_strict(v)
    v.set_defaults(func=_evaluate)


def _add_strict(parser) -> None:
    parser.add_argument("--strict", action="store_true", help=f"exit {STRICT_FAILED} when a "
                        "figure is outside its limit (a documented, expected deviation of the "
                        "standard at that speed, marked XFAIL, does not count)")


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
    from cosim.inputs.overrides import overridden
    from cosim.ssp.export import export_ssp, jacobi_step    # here: xml and urllib, ~3 MB
    with overridden(args.scenario, _settings(args)) as scenario:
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
    # here, not at the top: a `run` needs neither (multiprocessing, ~2 MB)
    from cosim.study.cluster import parse_address, scheduler_security, start_fork_server
    scheduler = security = None
    workers = _workers(args.workers)
    if args.scheduler is not None:
        scheduler = parse_address(args.scheduler)
        security = scheduler_security(scheduler, args.tls_ca_file, args.tls_cert, args.tls_key)
    else:
        scheduler_security("tcp://", args.tls_ca_file, args.tls_cert, args.tls_key)
        start_fork_server()         # the local workers' imports, while this process imports its own
    from cosim.study.runner import StudyProgress, format_summary, run_study
    from cosim.study.variants import load_study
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


#: exit statuses of every command (``modalcat --help`` and the README list them)
EXIT_CODES = """exit status:
  0    done (a failed acceptance is still 0; see --strict)
  1    the run failed (an FMU or the build failed, a study variant failed)
  2    bad input: one line on stderr naming the file, key and value; nothing written
  3    --strict: a figure outside its limit (a documented, expected deviation, XFAIL, is not)
  4    the run finished but its result is implausible (written for inspection, one line
       on stderr says why)
  130  interrupted by SIGINT (Ctrl-C), 143 by SIGTERM; temporary files removed"""


class _Version(argparse.Action):
    """``--version``: ``modalcat 0.3.0 (FMU sources <hash>)``, the installed version and the hash
    of the sources the FMUs are built from (the key of the FMU cache), computed when asked."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, help="print the version and exit")

    def __call__(self, parser, namespace, values, option_string=None):
        from cosim.fmus.build import source_hash
        print(f"modalcat {installed_version()} (FMU sources {source_hash()})")
        parser.exit()


def _set_option(parser) -> None:
    parser.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="change one key of the scenario, as a study's [[vary]] key "
                        "(simulation.speed_kmh=300, pantograph.params.F_static=110, "
                        "catenary.contact_wire.tension_N=22e3); VALUE is read as TOML; "
                        "repeatable")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="modalcat", description="Modal pantograph-catenary "
                                     "dynamics: FMI co-simulation and EN 50318 validation.",
                                     epilog=EXIT_CODES,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run", help="run a scenario file and report the EN 50318 figures",
                       epilog=EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario TOML file (see scenarios/)")
    _set_option(p)
    p.add_argument("--out", help="output directory (default: the scenario's [output] dir)")
    p.add_argument("--monolithic", action="store_true",
                   help="step the physics cores directly (the reference), no FMUs")
    p.add_argument("--compare-monolithic", action="store_true",
                   help="also run the monolithic reference and report the co-simulation error")
    p.add_argument("--no-plot", action="store_true", help="do not write report.png")
    p.add_argument("--master", choices=ORDERINGS,
                   help="coupling algorithm, overriding the scenario's simulation.master")
    p.add_argument("--animate", action="store_true", help="also write animation.gif: the "
                   "contact-wire deflection with the moving pantograph(s) (from a monolithic run)")
    p.add_argument("--memory-limit-gb", type=_positive_gb, metavar="GB",
                   help=f"refuse a run whose estimated peak memory exceeds GB (default: "
                   f"${MEMORY_LIMIT_ENV}, else half of the available memory)")
    _add_strict(p)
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
    _set_option(e)
    e.set_defaults(func=_export_ssp)
    _add_evaluate_parser(sub)
    return parser


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    multiprocessing_tempdir()        # no pymp-* left behind by a killed run
    owns_process = argv is None     # the program itself, not a call from Python code
    previous = handle_signals()
    try:
        rc = args.func(args)
    except BaseException as exc:
        rc = _failure(exc)
    finally:
        if owns_process:
            handle_signals(armed=False)   # the clean-up below is not interrupted
            fmus = sys.modules.get("cosim.engine.fmu_slave")   # FMUs unpacked only if loaded
            if fmus is not None:
                fmus.cleanup_extracted()
        else:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    signum = received_signal()
    if signum is not None and rc == 0:   # it came when the work was done
        print(f"modalcat: interrupted by {signal.Signals(signum).name} after the work was "
              "complete", file=sys.stderr)
        rc = 128 + signum
    if owns_process:
        # the process ends now, its files written and closed, a study's cluster stopped (the
        # atexit handlers still run): Python's exit would run the cyclic garbage collector over
        # every object of numpy, scipy, matplotlib and Dask (~0.2 s); frozen, it skips them
        gc.freeze()
    return rc


def _failure(exc) -> int:
    """One line on stderr and the exit status for an exception that ends a command."""
    signum = received_signal()
    if signum is not None:    # whatever it became on its way (an FMU reports a failed call)
        print(f"modalcat: interrupted by {signal.Signals(signum).name}; no results written, "
              "temporary files removed", file=sys.stderr)
        return 128 + signum
    if isinstance(exc, bad_input_errors()):
        print(f"modalcat: error: {exc}", file=sys.stderr)
        return 2
    if isinstance(exc, KeyboardInterrupt):
        print("modalcat: interrupted", file=sys.stderr)
        return 130
    if isinstance(exc, OperationError):     # FmuError, BuildError
        print(f"modalcat: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    raise exc


if __name__ == "__main__":
    sys.exit(main())
