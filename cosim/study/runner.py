"""Running a study on Dask: its variants (cosim.study.variants, which documents the study
file) on a local TLS cluster of one single-threaded worker per core or on a scheduler given
by address (cosim.study.cluster), each variant reused only under its provenance, the results
written as study.csv, study.json and study.png (one writer per output directory).
"""
from __future__ import annotations

import atexit
import contextlib
import csv
import hashlib
import io
import itertools
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from threadpoolctl import threadpool_limits

from fmu_catenary import setup_cache

from cosim.errors import InputError
from cosim.assess.figures import FIGURES
from cosim.assess.tables import failed_criteria, verdict_cell
from cosim.study.variants import Study
from cosim.process.files import atomic_write_text
from cosim.engine.fmu_slave import cleanup_extracted
from cosim.process import signals, tempdirs
from cosim.assess.evaluate import evaluate
from cosim.inputs.scenario import load_scenario
from cosim.run.checks import check_scenario
from cosim.run.cosimulation import run_scenario_cosim
from cosim.run.monolithic import run_monolithic
from cosim.process.tempdirs import OutputLock
from cosim.study import cluster as cluster_mod

__all__ = ["run_study", "run_variant", "format_summary", "start_fork_server"]


# --------------------------------------------------------------------------- study files


# --------------------------------------------------------------------------- worker side

_WORKER_DIR: list = []
WORKER_TABLES_MB = 256      # shape-table blocks a worker keeps for the next variants [MB]
WORKER_PREFIX = "modalcat-worker-"      # its directory in $TMPDIR (cosim.process.tempdirs.TEMP_PREFIXES)
start_fork_server = cluster_mod.start_fork_server      # part of this module's API too


def _init_worker() -> None:
    """Once per worker process: one BLAS/OpenMP thread (several workers share the cores), the
    catenary's shape-table blocks shared by the variants of one catenary, and a directory of
    its own, removed at exit (or at the teardown of a forked worker: _worker_cleanup_plugin)."""
    if not _WORKER_DIR:
        threadpool_limits(1)
        setup_cache.share_tables(WORKER_TABLES_MB)
        _WORKER_DIR.append(tempdirs.make_dir(tempfile.gettempdir(), WORKER_PREFIX))
        atexit.register(_cleanup_worker)


def _cleanup_worker() -> None:
    """Remove what a worker process wrote in $TMPDIR (its directory, the FMUs it unpacked)."""
    cleanup_extracted()
    while _WORKER_DIR:
        shutil.rmtree(_WORKER_DIR.pop(), ignore_errors=True)


def run_variant(spec: dict) -> dict:
    """Run one variant (in a worker process): the same path as ``modalcat run`` (or
    ``--monolithic``): scenario file -> run -> cosim.assess.evaluate.evaluate.  The worker process lives for
    the whole study and imports ``fmu_catenary`` before it loads the FMUs, so the FMUs' slaves
    use that same package (one ``sys.modules``) and whatever catenary set-up it keeps in memory
    serves every variant with the same catenary, and so do the shape-table blocks the variants
    build while stepping (``setup_cache.share_tables``; the same blocks, bit for bit).  Returns
    a JSON-able dict {"id", "status": "ok"|"failed", "error", "figures", "acceptance", "run", "wall_s"}; never
    raises for a failing variant (its error is one line)."""
    t0 = time.perf_counter()
    _init_worker()
    try:
        # variants with the same catenary share one catenary file in this process, so a
        # catenary set-up cache keyed on the file finds it again
        cat_text = spec["catenary_toml"]
        d = _WORKER_DIR[0] / ("cat-" + hashlib.sha256((cat_text or "builtin").encode()).hexdigest()[:16])
        d.mkdir(exist_ok=True)
        if cat_text is not None and not (d / "catenary.toml").is_file():
            atomic_write_text(d / "catenary.toml", cat_text)
        atomic_write_text(d / f"{spec['id']}.toml", spec["scenario_toml"])
        scenario = load_scenario(d / f"{spec['id']}.toml")
        check_scenario(scenario)
        if spec["monolithic"]:
            result = run_monolithic(scenario)
        else:
            result = run_scenario_cosim(scenario)
        figures, acceptance = evaluate(result, scenario)
        run = {k: v for k, v in result.run.items() if isinstance(v, (int, float, str))}
        out = {"id": spec["id"], "status": "ok", "error": None, "figures": figures,
               "acceptance": acceptance, "run": run}
    except Exception as exc:  # noqa: BLE001 - a failing variant is a result, not a crash
        msg = " ".join(f"{type(exc).__name__}: {exc}".split())
        out = {"id": spec["id"], "status": "failed", "error": msg[:500], "figures": None,
               "acceptance": None, "run": None}
    out["wall_s"] = time.perf_counter() - t0
    return json.loads(json.dumps(out, default=float))


# --------------------------------------------------------------------------- client side


def _write_variant_files(study: Study) -> None:
    for v in study.variants:
        d = study.out_dir / "variants" / v.id
        if not (d / "scenario.toml").is_file():
            if v.catenary_toml is not None:
                atomic_write_text(d / "catenary.toml", v.catenary_toml)
            atomic_write_text(d / "scenario.toml", v.scenario_toml)


_CODE_PACKAGES = ("cosim", "fmu_catenary", "fmu_pantograph", "fmi_slave")
_code_digest: list = []


def code_digest() -> str:
    """Hash of the code and built-in data a variant's result depends on: every ``*.py``,
    ``*.c`` and ``data/*.toml`` of ModalCat's packages (the cores, the FMUs' sources and build
    script, the master, the criteria sets, the built-in catenary and pantograph), the compiled
    kernel of the catenary step in use (its file, or none), and the versions of Python, numpy,
    scipy, fmpy and pythonfmu."""
    if not _code_digest:
        import importlib.metadata
        import importlib.util
        h = hashlib.sha256(sys.version.encode())
        for dist in ("numpy", "scipy", "fmpy", "pythonfmu"):
            try:
                h.update(f"\n{dist} {importlib.metadata.version(dist)}".encode())
            except importlib.metadata.PackageNotFoundError:
                h.update(f"\n{dist} -".encode())
        for package in _CODE_PACKAGES:
            spec = importlib.util.find_spec(package)
            root = Path(list(spec.submodule_search_locations)[0])
            files = [p for p in root.rglob("*") if p.suffix in (".py", ".toml", ".c") and p.is_file()
                     and "__pycache__" not in p.parts]
            for f in sorted(files):
                data = f.read_bytes()
                h.update(f"\n{package}/{f.relative_to(root).as_posix()} {len(data)}\n".encode() + data)
        from fmu_catenary.kernel import KERNEL, STATUS       # the compiled step, if it is used
        h.update(f"\nkernel {STATUS} {_file_digest(KERNEL.__file__) if KERNEL else '-'}".encode())
        _code_digest.append(h.hexdigest())
    return _code_digest[0]


def _file_digest(path: str) -> str:
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    except OSError as exc:
        return f"unreadable: {exc.strerror or exc}"
    return h.hexdigest()


def provenance(variant, fmu_digests: dict | None = None) -> str:
    """Key of a variant's result: everything that decides it -- the scenario text (without
    its output directory) and the catenary text, monolithic or not, the SHA-256 of every
    pantograph FMU file it names, and :func:`code_digest` (the code, the built-in data and the
    criteria sets; the built-in FMUs are built from that code). ``fmu_digests``: a cache
    {path: digest} shared by the variants of one study."""
    import tomllib
    fmu_digests = {} if fmu_digests is None else fmu_digests
    scen = tomllib.loads(variant.scenario_toml)
    scen.pop("output", None)
    fmus = {}
    for p in scen.get("pantograph", []):
        path = p.get("fmu", "builtin") if isinstance(p, dict) else "builtin"
        if path != "builtin":
            if path not in fmu_digests:
                fmu_digests[path] = _file_digest(path)
            fmus[path] = fmu_digests[path]
    text = json.dumps({"scenario": scen, "catenary": variant.catenary_toml,
                       "monolithic": variant.monolithic, "fmus": fmus, "code": code_digest()},
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _usable(r, key: str) -> bool:
    """A kept result.json that may be reused: status ok, made under ``key`` (provenance), and
    of the shape this version writes (the eight figures of every pantograph, finite; an
    acceptance block study.csv can read)."""
    try:
        if not (isinstance(r, dict) and r.get("status") == "ok" and r.get("provenance") == key):
            return False
        figs = r["figures"]
        if not (isinstance(figs, list) and figs and all(isinstance(p, dict) for p in figs)):
            return False
        for p in figs:
            if not isinstance(p.get("name"), str):
                return False
            for f in FIGURES:
                v = p[f]
                if isinstance(v, bool) or not isinstance(v, (int, float)) or v != v or abs(v) == float("inf"):
                    return False
        if r.get("acceptance") is not None:
            _pass_columns(r["acceptance"])
        return isinstance(r.get("run"), (dict, type(None)))
    except (KeyError, TypeError, AttributeError, ValueError):
        return False


def _finished(study: Study, keys: dict) -> dict:
    """{variant id: result} of the variants a previous run finished that may be reused: a
    result.json whose provenance is the variant's key (``keys``: {id: provenance}), found under
    any variant id, so an edited study file reuses every variant it still contains. A
    result.json that is unreadable, of another version or of another figure set is a miss:
    the variant runs again."""
    by_key = {}
    for f in (study.out_dir / "variants").glob("*/result.json"):
        try:
            if f.stat().st_size > 16 * 2 ** 20:          # ours are a few kB
                continue
            r = json.loads(f.read_text(encoding="utf-8"))
        except (OSError, ValueError, RecursionError):
            continue
        if isinstance(r, dict) and isinstance(r.get("provenance"), str):
            by_key.setdefault(r["provenance"], r)
    done = {}
    for v in study.variants:
        r = by_key.get(keys[v.id])
        if r is not None and _usable(r, keys[v.id]):
            done[v.id] = dict(r, id=v.id)
            if r["id"] != v.id:
                atomic_write_text(study.out_dir / "variants" / v.id / "result.json", json.dumps(done[v.id], indent=1))
    return done


class StudyProgress:
    """One line on stderr: variants done, failed and remaining (only on a terminal)."""

    def __init__(self, total: int, stream=sys.stderr):
        self.total, self.stream = total, stream
        self.enabled = hasattr(stream, "isatty") and stream.isatty()

    def __call__(self, done: int, failed: int) -> None:
        if not self.enabled:
            return
        n = int(30 * (done + failed) / max(self.total, 1))
        self.stream.write(f"\rstudy [{'#' * n}{'.' * (30 - n)}] {done} done, {failed} failed, "
                          f"{self.total - done - failed} remaining ")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


# the local cluster: a few long tasks ordered by priority (submission_order), so no work
# stealing, and a worker holds only the variant it runs (the next one goes to the worker free
# first, as submission_order plans it); the statistical profiler and the health checks of every
# process far less often than their defaults (10 ms, 20 ms, 100 ms, 500 ms), which take the GIL
# from the stepping
LOCAL_CLUSTER_CONFIG = {"distributed.scheduler.work-stealing": False,
                        "distributed.scheduler.worker-saturation": 1.0,
                        "distributed.worker.profile.enabled": False,
                        "distributed.admin.tick.interval": "1s",
                        "distributed.worker.memory.monitor-interval": "1s",
                        "distributed.admin.system-monitor.interval": "5s"}


OVERHEAD_STEPS = 600    # a variant's cost beyond its macro steps (scenario, FMUs, evaluation),
                        # in macro steps: ~0.05 s of the ~0.08 ms a step costs through the FMUs
MAX_PLANNED = 32        # variants whose order is planned beyond the longest first


def submission_order(variants: list, slots: int) -> list:
    """``variants`` in the order to submit them to ``slots`` single-threaded workers that each
    take the next one when they are free: the longest first (most macro steps), then pairs
    swapped while that makes the planned end earlier (cost of a variant: its macro steps +
    OVERHEAD_STEPS).  The longest first alone leaves the last variant on one worker while the
    others wait (13 variants on 2 workers: ~0.6 s of the speed sweep's ~5.5 s).  Up to
    MAX_PLANNED variants; beyond, and for fewer variants than slots, the longest first."""
    order = sorted(variants, key=lambda v: -v.steps)
    if slots < 2 or not slots < len(order) <= MAX_PLANNED:
        return order
    cost = [v.steps + OVERHEAD_STEPS for v in order]

    def end(idx):
        free = [0] * slots
        for i in idx:
            free[free.index(min(free))] += cost[i]
        return max(free)

    idx = list(range(len(order)))
    best, better = end(idx), True
    while better:                       # integer costs: every swap taken ends strictly earlier
        better = False
        for a, b in itertools.combinations(range(len(idx)), 2):
            idx[a], idx[b] = idx[b], idx[a]
            e = end(idx)
            if e < best:
                best, better = e, True
            else:
                idx[a], idx[b] = idx[b], idx[a]
    return [order[i] for i in idx]


def _worker_cleanup_plugin():
    """The WorkerPlugin whose teardown is _cleanup_worker (cosim.study.worker_plugin)."""
    from cosim.study.worker_plugin import Cleanup   # here: dask/distributed take ~0.4 s to import
    return Cleanup()


def _client(scheduler: str | None, n_workers: int | None = None, security=None, submit=None):
    """(dask client, cluster or None): the given scheduler (cosim.study.cluster.connect_client:
    bounded in time), or a LocalCluster over TLS with one single-threaded worker process per
    core, forked from the fork server (start_fork_server).  ``submit(client)``, if given, is
    called by the local cluster once its client is connected, before its workers start (they
    take the tasks as they register: cosim.study.cluster.local_cluster)."""
    if scheduler:
        return cluster_mod.connect_client(scheduler, security, cluster_mod.timeout_s()), None
    config = dict(LOCAL_CLUSTER_CONFIG)
    if start_fork_server():
        config["distributed.worker.multiprocessing-method"] = "forkserver"
    return cluster_mod.local_cluster(n_workers or os.cpu_count() or 1, config,
                                     _worker_cleanup_plugin(), submit)


def _close(client, cluster, timeout: float) -> None:
    """Close our client and cluster (None: not ours), each within ``timeout`` [s]."""
    try:
        if client is not None:
            client.close(timeout=timeout)
    finally:
        if cluster is not None:
            cluster.close(timeout=timeout)


def _import_plotting() -> threading.Thread:
    """Import matplotlib (~0.4 s) in a background thread: while a local cluster starts (it
    waits ~1 s for the imports of its fork server; the modules it imports meanwhile, TLS and
    HTTP, are none of matplotlib's), else while the last variant runs.  Join it before
    importing anything else."""
    thread = threading.Thread(target=__import__, args=("cosim.output.study_plot",), daemon=True)
    thread.start()
    return thread


def run_study(study: Study, *, scheduler: str | None = None, security=None,
              n_workers: int | None = None, client=None, progress=None, plot: bool = True) -> dict:
    """Run the variants not finished yet on Dask and write study.csv / study.json / study.png.

    ``scheduler``: address of a running Dask scheduler (tcp://HOST:PORT or tls://HOST:PORT,
    with ``security`` a ``distributed.Security``: cosim.study.cluster.scheduler_security);
    None starts a LocalCluster (TLS, loopback only) with ``n_workers`` (default: one per core)
    single-threaded worker processes, stopped at the end (while the results are written).
    ``client``: a ``distributed.Client`` to use instead (left open).  One writer per output
    directory: a second study on it fails at once (InputError).  A variant is reused when a
    kept result.json has its :func:`provenance`.  The variants are submitted so that the
    workers finish together: on the local cluster in :func:`submission_order`, else the
    longest first (most macro steps).  ``progress(done,
    failed)`` is called as variants finish.  Ctrl-C / SIGTERM (KeyboardInterrupt) or a lost
    scheduler stop the study: the finished variants are kept and the files written, the
    others "missing", and ``summary["interrupted"]`` says why.  Returns the study.json
    document (``summary["reused"]``: variants taken from an earlier run)."""
    out = study.out_dir
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        lock = OutputLock(out).acquire()
    except OSError as exc:
        raise InputError(f"{out}: {exc.strerror or exc}") from None
    with lock:
        return _run_locked(study, scheduler, security, n_workers, client, progress, plot)


def _run_locked(study, scheduler, security, n_workers, client, progress, plot) -> dict:
    import queue
    import signal
    fmu_digests = {}
    keys = {v.id: provenance(v, fmu_digests) for v in study.variants}
    results = _finished(study, keys) if study.out_dir.is_dir() else {}
    reused = len(results)
    todo = [v for v in study.variants if v.id not in results]
    failed, stopped, by_signal = 0, None, False
    t0 = time.perf_counter()
    closed = None                               # the stopping of the cluster, in a thread
    importing = None                            # the import of matplotlib, in a thread
    quiet = contextlib.ExitStack()
    if todo:
        study.out_dir.mkdir(parents=True, exist_ok=True)
        _write_variant_files(study)
        quiet.enter_context(cluster_mod.QuietDaskLog(study.out_dir / "dask.log"))
    try:
        if todo:
            timeout = cluster_mod.timeout_s()
            own, mine = client is None, (None, None)
            watch = timeout / 2 if scheduler else None     # an external scheduler is probed
            finished = queue.SimpleQueue()
            order = submission_order(todo, (n_workers or os.cpu_count() or 1)
                                     if own and not scheduler else 0)
            futures = []

            def submit(c):
                futures.extend(c.submit(run_variant, v.spec(), key=f"modalcat-{v.id}", pure=False,
                                        priority=len(order) - k) for k, v in enumerate(order))
                for fut in futures:
                    fut.add_done_callback(finished.put)
            try:
                if own:
                    if plot and not scheduler:     # while the local cluster waits ~1 s for
                        importing = _import_plotting()     # the imports of its fork server
                    client, cluster = _client(scheduler, n_workers, security, submit)
                    mine = (client, cluster)
                if not futures:                    # not handed to a local cluster's start
                    submit(client)
                for n in range(1, len(futures) + 1):
                    while True:
                        try:
                            fut = finished.get(timeout=watch)
                            break
                        except queue.Empty:       # nothing for a while: is the scheduler there?
                            try:
                                cluster_mod.probe(scheduler, security, timeout)
                            except cluster_mod.SchedulerError as exc:
                                stopped = f"lost the Dask scheduler {scheduler} ({exc})"
                                break
                    if stopped:
                        break
                    try:          # fetching the result goes through the scheduler: bounded
                        r = fut.result(timeout=timeout if scheduler else None)
                    except TimeoutError:
                        try:
                            cluster_mod.probe(scheduler, security, timeout)
                        except cluster_mod.SchedulerError as exc:
                            stopped = f"lost the Dask scheduler {scheduler} ({exc})"
                            break
                        r = {"id": fut.key.removeprefix("modalcat-"), "status": "failed",
                             "error": f"its result did not arrive within {timeout:g} s",
                             "figures": None, "acceptance": None, "run": None, "wall_s": None}
                    except Exception as exc:   # noqa: BLE001 - e.g. KilledWorker: the variant failed
                        if client.status != "running":     # the scheduler is gone, not the variant
                            stopped = (f"lost the connection to the Dask scheduler "
                                       f"{client.scheduler.address if client.scheduler else scheduler}")
                            break
                        r = {"id": fut.key.removeprefix("modalcat-"), "status": "failed",
                             "error": " ".join(f"{type(exc).__name__}: {exc}".split())[:500],
                             "figures": None, "acceptance": None, "run": None, "wall_s": None}
                    if r["status"] == "ok":
                        r["provenance"] = keys[r["id"]]
                    with signals.deferred():     # kept on disk and counted, or neither
                        atomic_write_text(study.out_dir / "variants" / r["id"] / "result.json",
                                          json.dumps(r, indent=1))
                        results[r["id"]] = r
                        failed += r["status"] != "ok"
                    if progress:
                        progress(sum(x["status"] == "ok" for x in results.values()), failed)
                    if plot and n == len(futures) - 1 and importing is None:
                        importing = _import_plotting()      # one left: a core is free
            except KeyboardInterrupt as exc:      # Ctrl-C, SIGTERM (cosim.process.signals)
                signum = getattr(exc, "signum", signal.SIGINT)
                stopped, by_signal = f"interrupted by {signal.Signals(signum).name}", True
            except BaseException:
                _close(*mine, timeout)
                raise
            if importing is not None:
                importing.join()
            # stop the cluster while the results are written
            closer = ThreadPoolExecutor(1, thread_name_prefix="modalcat-close")
            closed = closer.submit(_close, *mine, timeout if not stopped else min(timeout, 5.0))
            closer.shutdown(wait=False)
        study.out_dir.mkdir(parents=True, exist_ok=True)
        _write_variant_files(study)
        doc = _document(study, results, wall_s=time.perf_counter() - t0)
        doc["summary"]["reused"] = reused
        if stopped:      # the variants not finished are "missing": a rerun resumes with them
            doc["summary"]["interrupted"] = stopped
        _write_results(study, doc, plot=plot and not by_signal)
    finally:
        error = closed.exception() if closed is not None else None     # waits for it
        if error is None or not stopped:
            quiet.close()
        # else a lost scheduler's client still winds down in its thread: what it logs goes on
        # to dask.log, not to the terminal
    if error is not None and not stopped:
        raise error
    return doc


# --------------------------------------------------------------------------- results

def _figure_columns(n_pant: int, names: list) -> list:
    if n_pant == 1:
        return list(FIGURES)
    return [f"{n}.{f}" for n in names for f in FIGURES]


def _pass_columns(acceptance) -> dict:
    """{column: passed} for one variant's acceptance (criteria: per criterion and pantograph)."""
    if not acceptance:
        return {}
    out = {}
    for r in acceptance["rows"]:
        if "criterion" in r:
            pant = "" if len({x["pantograph"] for x in acceptance["rows"]}) == 1 else f"{r['pantograph']}."
            col = f"pass.{pant}{r['criterion']}"
            out[col] = "n/a" if not r["applicable"] else bool(r["passed"])
        else:
            out[f"pass.{r['figure']}"] = bool(r["passed"])
    out["pass"] = bool(acceptance["passed"])
    return out


def _document(study: Study, results: dict, wall_s: float) -> dict:
    rows = []
    for v in study.variants:
        r = results.get(v.id, {"status": "missing", "error": "not run"})
        rows.append({"id": v.id, "values": v.values, "sample": v.sample, "seed": v.seed,
                     "status": r["status"], "error": r.get("error"), "figures": r.get("figures"),
                     "acceptance": r.get("acceptance"), "wall_s": r.get("wall_s"),
                     "run": r.get("run")})
    return {"study": {"name": study.name, "file": str(study.path), "scenario": str(study.scenario),
                      "mode": study.mode, "kind": study.kind, "keys": study.keys,
                      "monte_carlo": study.monte_carlo, "standard": study.standard,
                      "variants": len(study.variants)},
            "summary": _summary(rows), "wall_s": wall_s, "variants": rows}


def _percentiles(vals: list) -> dict:
    a = np.asarray(vals, dtype=float)
    return {"P5": float(np.percentile(a, 5)), "P50": float(np.percentile(a, 50)),
            "P95": float(np.percentile(a, 95)), "min": float(a.min()), "max": float(a.max())}


def _summary(rows: list) -> dict:
    ok = [r for r in rows if r["status"] == "ok"]
    s = {"ok": len(ok), "failed": sum(r["status"] == "failed" for r in rows),
         "missing": sum(r["status"] == "missing" for r in rows),
         "passed": sum(bool(r["acceptance"] and r["acceptance"]["passed"]) for r in ok)}
    if ok:
        s["figures"] = {f: _percentiles([r["figures"][0][f] for r in ok]) for f in FIGURES}
    return s


def csv_rows(study: Study, doc: dict) -> tuple[list, list]:
    """(header, rows) of study.csv."""
    names = next((([p["name"] for p in r["figures"]]) for r in doc["variants"] if r["figures"]), ["P1"])
    fig_cols = _figure_columns(len(names), names)
    pass_cols = []
    for r in doc["variants"]:
        for c in _pass_columns(r["acceptance"]):
            if c not in pass_cols:
                pass_cols.append(c)
    header = ["id", *study.keys, "sample", "seed", "status", "error", *fig_cols, *pass_cols, "wall_s",
              "verdict", "failed"]
    out = []
    for r in doc["variants"]:
        row = {"id": r["id"], "sample": r["sample"], "seed": r["seed"], "status": r["status"],
               "error": r["error"], "wall_s": r["wall_s"]}
        row.update({k: json.dumps(v) if isinstance(v, list) else v for k, v in r["values"].items()})
        if r["figures"]:
            for p in r["figures"]:
                for f in FIGURES:
                    row[f if len(names) == 1 else f"{p['name']}.{f}"] = p[f]
        row.update(_pass_columns(r["acceptance"]))
        if r["acceptance"]:
            row["verdict"] = r["acceptance"].get("verdict")
            row["failed"] = " ".join(failed_criteria(r["acceptance"]))
        out.append(["" if row.get(c) is None else row[c] for c in header])
    return header, out


def _write_results(study: Study, doc: dict, plot: bool = True) -> None:
    header, rows = csv_rows(study, doc)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    atomic_write_text(study.out_dir / "study.csv", buf.getvalue())
    atomic_write_text(study.out_dir / "study.json", json.dumps(doc, indent=1) + "\n")
    if plot:       # here: study_plot imports matplotlib (~0.8 s)
        from cosim.output.study_plot import write_study_png
        write_study_png(study.out_dir / "study.png", study, doc)


def format_summary(study: Study, doc: dict) -> str:
    """Terminal table: one line per variant (varied values, main figures, verdict)."""
    cols = [("mean_N", "Fm"), ("std_N", "sigma"), ("stat_min_N", "Fm-3s"), ("max_N", "max"),
            ("min_N", "min"), ("uplift_max_mm", "uplift"), ("loss_of_contact_pct", "loss%")]
    short = [" + ".join(dict.fromkeys(p.split(".")[-1] for p in k.split(" + "))) for k in study.keys]
    keyw = [max(len(k), 8) for k in short]
    head = " ".join(f"{k:>{w}s}" for k, w in zip(short, keyw))
    head += (" sample" if study.monte_carlo else "") + "".join(f" {c:>8s}" for _, c in cols) + "  result"
    lines = [f"study {study.name}: {len(study.variants)} variants"
             + (f", assessed with {study.standard}" if study.standard else ""), head, "-" * len(head)]
    show = doc["variants"] if len(doc["variants"]) <= 60 else doc["variants"][:60]
    for r in show:
        vals = " ".join(f"{_short(r['values'].get(k, '(base)')):>{w}s}" for k, w in zip(study.keys, keyw))
        line = vals + (f" {r['sample']:6d}" if study.monte_carlo else "")
        if r["figures"]:
            f = r["figures"][0]
            line += "".join(f" {f[k]:8.2f}" for k, _ in cols)
            line += "  " + verdict_cell(r["acceptance"])
        else:
            line += f"  {r['status']}: {r['error']}"
        lines.append(line)
    if len(doc["variants"]) > len(show):
        lines.append(f"... {len(doc['variants']) - len(show)} more in study.csv")
    s = doc["summary"]
    lines.append("-" * len(head))
    n_xfail = sum(1 for r in doc["variants"] if r["acceptance"]
                  and r["acceptance"].get("verdict") == "expected deviations only")
    lines.append(f"{s['ok']} done, {s['failed']} failed"
                 + (f", {s['passed']} of {s['ok']} pass {study.standard}" if study.standard else "")
                 + (f" ({n_xfail} more miss only documented, expected deviations: XFAIL)"
                    if n_xfail else ""))
    if any(r["acceptance"] for r in doc["variants"]):
        lines.append("FAIL / XFAIL name the criteria outside their limits (study.csv: failed)")
    held = {f"{k} = {v:g}" for r in doc["variants"] if r["acceptance"]
            for k, v in r["acceptance"].get("parameters", {}).items()
            if any(row.get("placeholder") for row in r["acceptance"]["rows"])}
    if held:
        lines.append("limits from placeholder values, not the line's: " + ", ".join(sorted(held))
                     + " (give the line's value in [acceptance])")
    return "\n".join(lines)


def _short(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    text = json.dumps(v) if isinstance(v, list) else str(v)
    return text if len(text) <= 14 else text[:11] + "..."
