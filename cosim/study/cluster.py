"""The Dask side of a study, with safe defaults (docs/trust.md):

- the local cluster accepts only its own processes: TLS with a throw-away certificate
  (:func:`temporary_security`: EC P-256, made while the study is read) on 127.0.0.1, its HTTP
  servers (no dashboard) on 127.0.0.1 only;
- ``--scheduler`` takes ``tcp://HOST:PORT`` or ``tls://HOST:PORT`` (with the TLS files of
  :func:`scheduler_security`); a scheduler you connect to can run code in this process (Dask
  unpickles what it sends): it is code, like an FMU;
- every connection and handshake is bounded by ``MODALCAT_DASK_TIMEOUT_S`` [s] (default 20):
  :func:`probe` asks the scheduler who it is within that time, before and, during the study,
  every half of it, so a non-Dask, silent, stopped or worker-less endpoint ends the study;
- :class:`QuietDaskLog`: Dask's log (reconnection tracebacks, warnings) goes to a file while a
  study runs, not to the terminal.

The local workers are forked from a fork server that imports what a variant needs once
(:func:`start_fork_server`); this module imports only the standard library at its top, so that
``modalcat study`` starts that server before it imports anything else.
"""
from __future__ import annotations

import logging
import math
import os
import re
import threading
import time
from pathlib import Path

from cosim.errors import InputError

TIMEOUT_ENV = "MODALCAT_DASK_TIMEOUT_S"
DEFAULT_TIMEOUT_S = 20.0
CLI = "<command line>"
_ADDRESS = re.compile(r"(?:(tcp|tls)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?)"
                      r":(\d{1,5})")
_local_security: list = []          # [Security] made in the background by prepare_security()
_security_thread: list = []
# what a variant imports, imported once by the fork server the local workers are forked from
# (between worker_preload and worker_preloaded: without the collector's full collections)
WORKER_IMPORTS = ("cosim.study.worker_preload", "distributed", "threadpoolctl", "scipy.signal", "fmpy.fmi2",
                  "cosim.study.runner", "cosim.run.checks", "cosim.run.cosimulation", "cosim.run.monolithic",
                  "cosim.study.worker_preloaded")


def timeout_s() -> float:
    """Bound of every connection and handshake [s]: $MODALCAT_DASK_TIMEOUT_S, else 20."""
    text = os.environ.get(TIMEOUT_ENV, "").strip()
    if not text:
        return DEFAULT_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and 0 < value <= 3600):
        raise InputError.at("environment", TIMEOUT_ENV, text, "must be a number of seconds in (0, 3600]")
    return value


def parse_address(text: str) -> str:
    """``tcp://HOST:PORT`` / ``tls://HOST:PORT`` (``HOST:PORT`` means tcp), or InputError."""
    m = _ADDRESS.fullmatch(text.strip()) if isinstance(text, str) else None
    if m is None or not 1 <= int(m.group(3)) <= 65535:
        raise InputError.at(CLI, "--scheduler", text, "must be tcp://HOST:PORT or tls://HOST:PORT "
                            "(PORT 1-65535)")
    return f"{m.group(1) or 'tcp'}://{m.group(2)}:{int(m.group(3))}"


def scheduler_security(address: str, ca_file=None, cert=None, key=None):
    """The ``distributed.Security`` for ``address``: None for tcp://; for tls:// the CA file
    and this client's certificate (and key, unless in the certificate file) given on the
    command line, else Dask's configuration (``distributed.comm.tls.ca-file``,
    ``distributed.comm.tls.client.cert`` / ``.key``). InputError if something is missing."""
    files = {"--tls-ca-file": ca_file, "--tls-cert": cert, "--tls-key": key}
    given = {k: v for k, v in files.items() if v}
    if not address.startswith("tls://"):
        if given:
            k, v = next(iter(given.items()))
            raise InputError.at(CLI, k, v, "TLS files need a tls:// scheduler address")
        return None
    for k, v in given.items():
        if not Path(v).is_file():
            raise InputError.at(CLI, k, v, "not found")
    import dask
    from distributed import Security
    ca = ca_file or dask.config.get("distributed.comm.tls.ca-file", None)
    crt = cert or dask.config.get("distributed.comm.tls.client.cert", None)
    if not ca or not crt:
        raise InputError.at(CLI, "--scheduler", address, "tls:// needs --tls-ca-file and "
                            "--tls-cert (and --tls-key unless the certificate file holds the key), "
                            "or the distributed.comm.tls settings of the Dask configuration")
    return Security(tls_ca_file=ca, tls_client_cert=crt,
                    tls_client_key=key or dask.config.get("distributed.comm.tls.client.key", None),
                    require_encryption=True)


def prepare_security() -> None:
    """Start making the local cluster's throw-away certificate in the background (mostly the
    import of ``distributed``, ~0.3 s), so that it is ready when the cluster starts."""
    if not _local_security and not _security_thread:
        t = threading.Thread(target=_make_security, daemon=True, name="modalcat-tls")
        _security_thread.append(t)
        t.start()


CERT_NAME = "dask-internal"      # CN and DNS SAN of the local cluster's certificate
CERT_DAYS = 365                  # its validity [days] (it lives as long as the study)


def temporary_security():
    """A ``distributed.Security`` for every role of a local cluster, like
    ``Security.temporary()`` (a self-signed certificate, CN and DNS SAN ``dask-internal``,
    valid 365 days, key and certificate PEM in memory only, TLS required) but with an EC P-256
    key signed with SHA-256 instead of RSA-2048: ~1 ms to make, not ~0.05-0.3 s, and cheaper
    handshakes.  ImportError without the ``cryptography`` package."""
    import datetime
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID
    from distributed import Security
    key = ec.generate_private_key(ec.SECP256R1())
    key_pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                serialization.NoEncryption()).decode()
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, CERT_NAME)])
    now = datetime.datetime.now(datetime.timezone.utc)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name)
            .add_extension(x509.SubjectAlternativeName([x509.DNSName(CERT_NAME)]), critical=False)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now).not_valid_after(now + datetime.timedelta(days=CERT_DAYS))
            .sign(key, hashes.SHA256()))
    cert_pem = cert.public_bytes(serialization.Encoding.PEM).decode()
    return Security(require_encryption=True, tls_ca_file=cert_pem,
                    tls_client_key=key_pem, tls_client_cert=cert_pem,
                    tls_scheduler_key=key_pem, tls_scheduler_cert=cert_pem,
                    tls_worker_key=key_pem, tls_worker_cert=cert_pem)


def _make_security() -> None:
    try:
        _local_security.append(temporary_security())
    except ImportError as exc:            # no `cryptography`: reported by local_security()
        _local_security.append(exc)


def local_security():
    """The local cluster's ``Security`` (TLS, a certificate made for this study only)."""
    prepare_security()
    _security_thread[0].join()
    sec = _local_security[0]
    if isinstance(sec, ImportError):
        raise InputError.at(CLI, "modalcat study", reason="the local cluster's TLS needs the "
                            f"'cryptography' package ({sec}); pip install cryptography") from None
    return sec


def start_fork_server() -> bool:
    """Start this process's multiprocessing fork server with WORKER_IMPORTS imported, unless it
    runs already: the local workers are forked from it, ready to run a variant (spawned, each
    would import all that itself: ~1.5 s of CPU a worker, the two at once on shared cores).
    It imports in the background, for ~1.5 s that the start of the local cluster waits for:
    call it first (``modalcat study`` does, before it imports the study's own modules and
    reads the study); the local cluster of cosim.study.runner calls it anyway.  Starts the
    local cluster's certificate too (:func:`prepare_security`).  False where the platform has
    no fork server (the workers are then spawned)."""
    import multiprocessing
    from multiprocessing import forkserver
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return False
    prepare_security()
    multiprocessing.get_context("forkserver").set_forkserver_preload(list(WORKER_IMPORTS))
    forkserver.ensure_running()
    return True


class SchedulerError(Exception):
    """The scheduler cannot be reached, is not a Dask scheduler or did not answer in time."""


def probe(address: str, security, timeout: float) -> dict:
    """The scheduler's identity ({"type": "Scheduler", "workers": {...}, ...}), asked over a
    connection of its own, all within ``timeout`` [s]; SchedulerError otherwise."""
    import asyncio
    from distributed.comm import connect

    async def ask():
        args = security.get_connection_args("client") if security is not None else {}
        comm = await connect(address, timeout=timeout, **args)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    def run(box):
        try:
            box.append(("ok", asyncio.run(asyncio.wait_for(ask(), timeout))))
        except BaseException as exc:  # noqa: BLE001 - handed to the caller
            box.append(("error", exc))

    box = []       # in a daemon thread, joined with a bound: asyncio.run's clean-up may wait too
    thread = threading.Thread(target=run, args=(box,), daemon=True, name="modalcat-probe")
    thread.start()
    thread.join(timeout + 2.0)
    try:
        if not box:
            raise TimeoutError
        kind, info = box[0]
        if kind == "error":
            raise info
    except (TimeoutError, asyncio.TimeoutError):
        raise SchedulerError(f"no answer within {timeout:g} s") from None
    except OSError as exc:
        if "Timed out trying to connect" in str(exc):      # refused or unreachable all along
            raise SchedulerError(f"nothing accepted a connection within {timeout:g} s") from None
        raise SchedulerError(" ".join(f"{type(exc).__name__}: {exc}".split())[:300]) from None
    except Exception as exc:  # noqa: BLE001 - whatever a foreign endpoint makes the comm raise
        raise SchedulerError(" ".join(f"{type(exc).__name__}: {exc}".split())[:300] or
                             type(exc).__name__) from None
    if not isinstance(info, dict) or info.get("type") != "Scheduler":
        raise SchedulerError("not a Dask scheduler")
    return info


def connect_client(address: str, security, timeout: float):
    """A ``distributed.Client`` of the scheduler at ``address``, once :func:`probe` found it
    and at least one worker on it (waited for up to ``timeout``); InputError otherwise."""
    from distributed import Client

    def bad(reason):
        return InputError.at(CLI, "--scheduler", address, reason)

    deadline = time.monotonic() + timeout
    while True:
        try:
            info = probe(address, security, max(0.5, deadline - time.monotonic()))
        except SchedulerError as exc:
            raise bad(f"cannot connect: {exc}") from None
        if info.get("workers"):
            break
        if time.monotonic() >= deadline:
            raise bad(f"the scheduler has no workers (waited {timeout:g} s; {TIMEOUT_ENV})")
        time.sleep(min(0.5, max(0.0, deadline - time.monotonic())))
    try:
        return Client(address, timeout=timeout, security=security)
    except Exception as exc:  # noqa: BLE001 - it answered the probe a moment ago
        raise bad(f"cannot connect: {' '.join(str(exc).split())[:300]}") from None


def local_cluster(n_workers: int, config: dict, plugin, submit=None):
    """(client, cluster): a LocalCluster of ``n_workers`` single-threaded worker processes on
    127.0.0.1 over TLS with :func:`local_security`, no dashboard; HTTP servers on loopback.
    The worker processes write to the study's terminal, so they log only CRITICAL records: a
    worker outliving the scheduler by a heartbeat at the cluster's stop logs an ERROR with a
    traceback (seen in 1 of about 10 interrupted-then-resumed studies); a failed variant is
    reported through its result, not a worker's log.  Each worker starts with ``plugin`` (a
    WorkerPlugin of a module of its own: it is pickled by name), not registered later: a round
    trip less before the first variant.  ``submit(client)``, if given, is called once the
    scheduler runs and the client is connected, before the workers start: what it submits is
    queued on the scheduler, and each worker takes its first task as it registers (~0.06 s
    sooner than once all are up and the client connected after).  Returns once the workers
    have started; a worker that fails to start raises, the cluster closed, as
    ``LocalCluster(n_workers=...)`` does."""
    import dask
    from distributed import Client, LocalCluster
    sec = local_security()
    with dask.config.set(config):                 # also read when the worker processes start
        cluster = LocalCluster(n_workers=0, threads_per_worker=1, processes=True,
                               host="127.0.0.1", protocol="tls", security=sec,
                               dashboard_address="127.0.0.1:0", worker_dashboard_address=None,
                               scheduler_kwargs={"dashboard": False},
                               silence_logs=logging.CRITICAL, plugins=(plugin,),
                               memory_limit=1 / n_workers)   # as n_workers=N gives each
        client = None
        try:
            client = Client(cluster, security=sec)
            if submit is not None:
                submit(client)
            # the workers: as cluster.scale(n_workers), but started here, where a failure
            # raises (as in LocalCluster(n_workers=...)), not in a callback that only logs it
            for _ in range(n_workers):
                cluster.worker_spec.update(cluster.new_worker_spec())
            cluster.sync(cluster._correct_state)
        except BaseException as exc:
            # a failure closes the cluster, as LocalCluster(n_workers=...) does; an interrupt
            # (Ctrl-C, SIGTERM) closes the client, so that its tasks end now, not at the exit
            bound = min(timeout_s(), 5.0)
            try:
                if client is not None:
                    client.close(timeout=bound)
            finally:
                if isinstance(exc, Exception):
                    cluster.close(timeout=bound)
            raise
    return client, cluster


class QuietDaskLog:
    """While a study runs, the log records of Dask, tornado and asyncio and Python warnings go
    to ``path`` (DIR/dask.log, created when there is something to say), not to the terminal."""

    NAMES = ("distributed", "tornado", "bokeh", "asyncio", "py.warnings")

    def __init__(self, path: Path):
        self.path = Path(path)
        self._saved = []
        self._handler = None

    def __enter__(self) -> "QuietDaskLog":
        import distributed  # noqa: F401 - its import sets up its log handlers: replace them after
        self._handler = logging.FileHandler(self.path, delay=True, encoding="utf-8")
        self._handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
        self._capture = logging.captureWarnings
        logging.captureWarnings(True)
        names = set(self.NAMES) | {n for n in logging.root.manager.loggerDict   # with their
                                   if n.split(".")[0] in ("distributed", "tornado", "bokeh")}  # own
        for name in sorted(names):                       # handlers (Dask gives some of them)
            log = logging.getLogger(name)
            if name in self.NAMES or log.handlers:
                self._saved.append((log, log.handlers[:], log.propagate))
                log.handlers = [self._handler]
                log.propagate = False
        return self

    def __exit__(self, *exc) -> None:
        logging.captureWarnings(False)
        for log, handlers, propagate in self._saved:
            log.handlers, log.propagate = handlers, propagate
        self._saved.clear()
        self._handler.close()
