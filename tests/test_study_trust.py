"""Studies with safe defaults (docs/trust.md, issue 18): the local cluster admits only its own
processes (D2); --scheduler takes tls:// and every connection is bounded in time (D3); a kept
variant is reused only under its provenance (D4); one writer per --out; Ctrl-C and SIGTERM end
a study with one line, the finished variants kept."""
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from conftest import ROOT
from cosim.cli import main
from cosim.study.variants import Variant, load_study
from cosim.study import runner
from cosim.study.runner import run_study
from test_study_runner import _csv, _setup, client  # noqa: F401  (client: a local cluster)

SWEEP = 'monolithic = true\n[[vary]]\nkey = "simulation.speed_kmh"\nvalues = [220.0, 260.0]\n'
ENV = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")


def _study_cmd(*args):
    return [sys.executable, "-m", "cosim.cli", "study", *map(str, args)]


# ------------------------------------------------------------------ D2: the local cluster

_INTRUDER = """
import asyncio, json, sys
from distributed import Security
from distributed.comm import connect
from cosim.study.cluster import temporary_security

async def attempt(address, security):
    args = security.get_connection_args("client") if security else {}
    comm = await connect(address, timeout=5, **args)
    try:
        await comm.write({"op": "identity", "reply": True})
        return await comm.read()
    finally:
        comm.abort()

def tries(address):
    host_port = address.split("://", 1)[1]
    out = {}
    for name, addr, sec in (("plain", "tcp://" + host_port, None),
                            ("foreign-tls", "tls://" + host_port, Security.temporary()),
                            ("foreign-tls-ec", "tls://" + host_port, temporary_security())):
        try:
            asyncio.run(asyncio.wait_for(attempt(addr, sec), 10))
            out[name] = "admitted"
        except Exception as exc:
            out[name] = "refused: " + type(exc).__name__
    return out

print(json.dumps({a: tries(a) for a in sys.argv[1:]}))
"""


def test_the_local_cluster_admits_only_its_own_processes():
    """D2: the scheduler, the workers and the nannies of a study's local cluster refuse another
    local process, with a plain tcp:// connection and with TLS under a certificate of its own
    (RSA as Dask makes them, or EC P-256 as ModalCat's);
    every socket the cluster listens on is bound to 127.0.0.1 (no dashboard on 0.0.0.0)."""
    import psutil
    client, cluster = runner._client(None, n_workers=1)
    try:
        info = client.scheduler_info()
        addresses = [cluster.scheduler_address]
        for addr, w in info["workers"].items():
            addresses += [addr, w["nanny"]]
        procs = [psutil.Process()] + psutil.Process().children(recursive=True)
        listening = [c.laddr for p in procs for c in p.net_connections(kind="inet")
                     if c.status == psutil.CONN_LISTEN]
        run = subprocess.run([sys.executable, "-c", _INTRUDER, *addresses], capture_output=True,
                             text=True, timeout=120, env=ENV)
        assert client.submit(lambda: 6 * 7).result() == 42      # its own client: admitted
    finally:
        client.close()
        cluster.close()
    assert len(addresses) == 3 and run.returncode == 0, run.stderr[-2000:]
    tried = json.loads(run.stdout)
    for address, outcome in tried.items():
        assert all(v.startswith("refused") for v in outcome.values()), (address, outcome)
    assert listening and all(a.ip == "127.0.0.1" for a in listening), listening


def test_the_local_clusters_certificate_is_a_self_signed_ec_p256_one_and_tls_is_required():
    """D2: the local cluster's Security (cosim.study.cluster.local_security) requires
    encryption; every role (client, scheduler, worker) has the same certificate, which is also
    the only CA: self-signed (issuer = subject = CN dask-internal, its signature verified with
    its own key), DNS SAN dask-internal, valid now for 365 days, its key EC P-256 (the key in
    the PEM is the certificate's), signed with ECDSA-SHA-256."""
    import datetime
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID
    from cosim.study import cluster
    sec = cluster.local_security()
    assert sec.require_encryption is True
    pems = {sec.tls_ca_file, sec.tls_client_cert, sec.tls_scheduler_cert, sec.tls_worker_cert}
    keys = {sec.tls_client_key, sec.tls_scheduler_key, sec.tls_worker_key}
    assert len(pems) == 1 and len(keys) == 1
    cert = x509.load_pem_x509_certificate(pems.pop().encode())
    key = serialization.load_pem_private_key(keys.pop().encode(), password=None)
    pub = cert.public_key()
    assert isinstance(pub, ec.EllipticCurvePublicKey) and isinstance(pub.curve, ec.SECP256R1)
    assert isinstance(key, ec.EllipticCurvePrivateKey)
    assert key.public_key().public_numbers() == pub.public_numbers()
    cn = [a.value for a in cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)]
    assert cert.issuer == cert.subject and cn == ["dask-internal"]
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["dask-internal"]
    assert isinstance(cert.signature_hash_algorithm, hashes.SHA256)
    pub.verify(cert.signature, cert.tbs_certificate_bytes, ec.ECDSA(hashes.SHA256()))
    now = datetime.datetime.now(datetime.timezone.utc)
    assert cert.not_valid_before_utc <= now < cert.not_valid_after_utc
    assert cert.not_valid_after_utc - cert.not_valid_before_utc == datetime.timedelta(days=365)


# ------------------------------------------------------------------ D3: --scheduler

class _Http(BaseHTTPRequestHandler):
    def do_GET(self):
        self.send_response(200)
        self.end_headers()
        self.wfile.write(b"hello")

    def log_message(self, *args):
        pass


def _http_server():
    srv = ThreadingHTTPServer(("127.0.0.1", 0), _Http)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv, f"tcp://127.0.0.1:{srv.server_address[1]}"


def _silent_server():
    """Accepts connections and never says anything."""
    sock = socket.create_server(("127.0.0.1", 0))
    held = []

    def serve():
        while True:
            try:
                held.append(sock.accept()[0])
            except OSError:
                return
    threading.Thread(target=serve, daemon=True).start()
    return sock, f"tcp://127.0.0.1:{sock.getsockname()[1]}"


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _scheduler(tmp_path):
    """A `dask scheduler` without workers: (process, address)."""
    sched_file = tmp_path / "scheduler.json"
    proc = subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1",
                             "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while not sched_file.exists() and time.time() < deadline:
        time.sleep(0.1)
    return proc, json.loads(sched_file.read_text())["address"]


def _one_line(stderr: str, *words):
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr[-3000:]
    assert "Traceback" not in stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def test_endpoints_that_are_no_working_scheduler_end_the_study_with_one_line(tmp_path):
    """D3: an HTTP server, a silent TCP server, a port nobody listens on, a scheduler without
    workers and a stopped (SIGSTOP) scheduler: each study ends within the bound
    (MODALCAT_DASK_TIMEOUT_S = 2 s here, 20 s by default) with one line naming --scheduler
    and the address, exit 2; the variant files are written, nothing else."""
    f = _setup(tmp_path, SWEEP)
    http, http_addr = _http_server()
    silent, silent_addr = _silent_server()
    sched, sched_addr = _scheduler(tmp_path)
    (tmp_path / "stopped").mkdir()
    stopped, stopped_addr = _scheduler(tmp_path / "stopped")
    os.kill(stopped.pid, signal.SIGSTOP)
    cases = {"http": http_addr, "silent": silent_addr, "refused": f"tcp://127.0.0.1:{_free_port()}",
             "no-workers": sched_addr, "stopped": stopped_addr}
    env = dict(ENV, MODALCAT_DASK_TIMEOUT_S="2")
    procs = {}
    try:
        t0 = time.time()
        procs = {k: subprocess.Popen(_study_cmd(f, "--out", tmp_path / k, "--scheduler", a),
                                     env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True) for k, a in cases.items()}
        results = {k: p.communicate(timeout=60) + (p.returncode,) for k, p in procs.items()}
        elapsed = time.time() - t0
    finally:
        for p in procs.values():                   # a hung one must not outlive the test
            if p.poll() is None:
                p.kill()
                p.wait()
        http.shutdown()
        silent.close()
        os.kill(stopped.pid, signal.SIGCONT)
        for p in (sched, stopped):
            p.kill()
            p.wait()
    for k, (out, err, rc) in results.items():
        assert rc == 2, (k, err[-2000:])
        _one_line(err, "--scheduler", cases[k])
        assert not (tmp_path / k / "study.csv").exists()
        assert len(list((tmp_path / k).glob("variants/*/scenario.toml"))) == 2
    assert "no workers" in results["no-workers"][1]
    assert elapsed < 60


@pytest.mark.parametrize("argv, key", [
    (["--scheduler", "tcp://"], "--scheduler"),
    (["--scheduler", "localhost"], "--scheduler"),
    (["--scheduler", "tcp://127.0.0.1:0"], "--scheduler"),
    (["--scheduler", "tcp://127.0.0.1:99999"], "--scheduler"),
    (["--scheduler", "http://127.0.0.1:8786"], "--scheduler"),
    (["--scheduler", "tcp://a b:8786"], "--scheduler"),
    (["--scheduler", "tls://127.0.0.1:8786"], "--scheduler"),            # no TLS files
    (["--scheduler", "tcp://127.0.0.1:8786", "--tls-ca-file", "ca.pem"], "--tls-ca-file"),
    (["--scheduler", "tls://127.0.0.1:8786", "--tls-ca-file", "nope.pem", "--tls-cert", "x"],
     "--tls-ca-file"),
    (["--workers", "-1"], "--workers"),
    (["--workers", "0"], "--workers"),
    (["--workers", "many"], "--workers"),
])
def test_malformed_scheduler_options_are_one_line_exit_2(tmp_path, capsys, argv, key):
    """D3: malformed addresses and options: one line naming the option, exit 2, nothing run."""
    f = _setup(tmp_path, SWEEP)
    rc = main(["study", str(f), "--out", str(tmp_path / "out"), *argv])
    err = capsys.readouterr().err
    assert rc == 2
    _one_line(err, key)
    assert not (tmp_path / "out").exists()


def test_a_tls_scheduler_runs_the_study_with_the_tls_files(tmp_path, client):
    """D3: `--scheduler tls://...` with --tls-ca-file/--tls-cert/--tls-key gives the figures of
    the local study; the same scheduler refuses the study without them (one line, exit 2)."""
    from distributed import LocalCluster, Security
    f = _setup(tmp_path, SWEEP)
    sec = Security.temporary()
    files = {}
    for name, pem in (("ca", sec.tls_ca_file), ("cert", sec.tls_client_cert), ("key", sec.tls_client_key)):
        files[name] = tmp_path / f"{name}.pem"
        files[name].write_text(pem)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, protocol="tls",
                      host="127.0.0.1", security=sec, dashboard_address=None,
                      silence_logs=40) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tls://127.0.0.1:")
        good = subprocess.run(_study_cmd(f, "--out", tmp_path / "tls", "--scheduler", address,
                                         "--tls-ca-file", files["ca"], "--tls-cert", files["cert"],
                                         "--tls-key", files["key"]),
                              env=dict(ENV, MODALCAT_DASK_TIMEOUT_S="10"), capture_output=True,
                              text=True, timeout=300)
        bad = subprocess.run(_study_cmd(f, "--out", tmp_path / "plain", "--scheduler",
                                        address.replace("tls://", "tcp://")),
                             env=dict(ENV, MODALCAT_DASK_TIMEOUT_S="2"), capture_output=True,
                             text=True, timeout=60)
    assert good.returncode == 0, good.stderr[-2000:]
    assert bad.returncode == 2
    _one_line(bad.stderr, "--scheduler")
    run_study(load_study(f, out_dir=tmp_path / "local"), client=client, plot=False)
    assert _csv(tmp_path / "tls" / "study.csv") == _csv(tmp_path / "local" / "study.csv")


# ------------------------------------------------------------------ D4: provenance

def _variant(scenario_toml, catenary_toml=None):
    return Variant(index=0, id="0000-x", values={}, sample=None, seed=None,
                   scenario_toml=scenario_toml, catenary_toml=catenary_toml, monolithic=False)


def test_the_provenance_follows_the_fmu_file_the_catenary_and_the_scenario(tmp_path):
    """D4: the key of a kept result changes with the bytes of the pantograph FMU a variant
    names, with the catenary text and the scenario, but not with the output directory."""
    fmu = tmp_path / "Panto.fmu"
    fmu.write_bytes(b"PK-one")
    text = f'[simulation]\nspeed_kmh = 250.0\n[[pantograph]]\nfmu = "{fmu}"\n[output]\ndir = "a"\n'
    k0 = runner.provenance(_variant(text))
    assert runner.provenance(_variant(text.replace('dir = "a"', 'dir = "b"'))) == k0
    assert runner.provenance(_variant(text.replace("250.0", "250.5"))) != k0
    assert runner.provenance(_variant(text, "[section]\nn_spans = 3\n")) != k0
    fmu.write_bytes(b"PK-two")
    assert runner.provenance(_variant(text)) != k0


_DIGESTS = """
import sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from cosim.study import runner
assert runner.__file__.startswith(sys.argv[1])
changed = []
for rel in sys.argv[2:]:
    p = Path(sys.argv[1]) / rel
    text = p.read_text()
    runner._code_digest.clear()
    before = runner.code_digest()
    p.write_text(text + "\\n# changed\\n")
    runner._code_digest.clear()
    if runner.code_digest() != before:
        changed.append(rel)
    p.write_text(text)
print(" ".join(changed))
"""


def test_the_code_digest_covers_built_in_data_criteria_and_every_package(tmp_path):
    """D4: the built-in catenary and pantograph data, a criteria set, the pantograph and
    catenary cores (the compiled kernel's source too), the FMI plumbing, the FMU build script
    and the master are all in the key."""
    import shutil
    for pkg in ("cosim", "fmu_catenary", "fmu_pantograph", "fmi_slave"):
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    files = ["fmu_catenary/data/en50318_2002.toml", "cosim/assess/data/tsi_ene_ac.toml",
             "fmu_pantograph/model.py", "fmu_catenary/model.py", "fmu_catenary/kernel.c", "fmi_slave/fmi_support.py",
             "cosim/fmus/build.py", "cosim/assess/figures.py"]
    files += [str(p.relative_to(ROOT)) for p in (ROOT / "fmu_pantograph" / "data").glob("*.toml")]
    run = subprocess.run([sys.executable, "-c", _DIGESTS, str(tmp_path), *files],
                         capture_output=True, text=True, timeout=120, env=dict(ENV, PYTHONPATH=""))
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.split() == files


def test_a_rerun_reuses_only_results_of_the_same_provenance(tmp_path, client, monkeypatch, capsys):
    """D4: a rerun reuses every kept variant ("resumed: 2 of 2 reused"); a kept result of
    another code version, of another figure set or unreadable is a miss: rerun, no crash."""
    f = _setup(tmp_path, 'monolithic = true\n[[vary]]\nkey = "simulation.speed_kmh"\n'
               'values = [220.0, 240.0, 260.0, 280.0]\n')
    out = tmp_path / "out"
    first = run_study(load_study(f, out_dir=out), client=client, plot=False)
    assert first["summary"]["ok"] == 4 and first["summary"]["reused"] == 0
    files = sorted(out.glob("variants/*/result.json"))
    kept = [p.read_text() for p in files]
    again = run_study(load_study(f, out_dir=out), client=client, plot=False)
    assert again["summary"]["reused"] == 4
    assert [p.read_text() for p in files] == kept
    # damage three: another figure set, not JSON, figures of the wrong type
    doc = json.loads(kept[0])
    del doc["figures"][0]["uplift_max_mm"]
    files[0].write_text(json.dumps(doc))
    files[1].write_text("{not json")
    files[2].write_text(json.dumps(dict(json.loads(kept[2]), figures="none")))
    third = run_study(load_study(f, out_dir=out), client=client, plot=False)
    assert third["summary"]["reused"] == 1 and third["summary"]["ok"] == 4
    assert files[3].read_text() == kept[3]                 # reused, untouched
    assert [json.loads(p.read_text())["figures"] for p in files] == \
        [json.loads(t)["figures"] for t in kept]           # run again: the same figures
    # another code version: nothing reused, the same figures
    monkeypatch.setattr(runner, "code_digest", lambda: "another version")
    fourth = run_study(load_study(f, out_dir=out), client=client, plot=False)
    assert fourth["summary"]["reused"] == 0
    assert [r["figures"] for r in fourth["variants"]] == [r["figures"] for r in first["variants"]]


# ------------------------------------------------------------------ one writer, quiet stops

def test_a_second_study_on_the_same_out_fails_at_once(tmp_path, capsys):
    from cosim.process.tempdirs import OutputLock
    f = _setup(tmp_path, SWEEP)
    out = tmp_path / "out"
    with OutputLock(out):                                   # what a running study holds
        rc = main(["study", str(f), "--out", str(out), "--workers", "1"])
    assert rc == 2
    _one_line(capsys.readouterr().err, str(out), "being written by another run")
    assert not (out / "variants").exists()


@pytest.mark.parametrize("sig, group", [(signal.SIGINT, True), (signal.SIGTERM, False)],
                         ids=["ctrl-c", "sigterm"])
def test_an_interrupted_study_says_one_line_and_keeps_the_finished_variants(tmp_path, sig, group):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) or SIGTERM to
    `modalcat study`: exit 128 + signal, one line on stderr with the number of variants kept
    and no Dask traceback or warning; study.csv lists the others as missing."""
    f = _setup(tmp_path, 'monolithic = true\n[[vary]]\nkey = "simulation.speed_kmh"\n'
               'start = 200\nstop = 300\nstep = 10\n')
    out = tmp_path / "out"
    p = subprocess.Popen(_study_cmd(f, "--out", out, "--workers", "2"), env=ENV,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    deadline = time.time() + 240
    while len(list(out.glob("variants/*/result.json"))) < 1 and time.time() < deadline:
        time.sleep(0.05)
    if group:
        os.killpg(p.pid, sig)
    else:
        p.send_signal(sig)
    stdout, stderr = p.communicate(timeout=60)
    kept = list(out.glob("variants/*/result.json"))
    assert p.returncode == 128 + sig, stderr[-3000:]
    line = _one_line(stderr, f"interrupted by {signal.Signals(sig).name}",
                     "run the same command again to resume")
    assert f"with {len(kept)} of 11 variants finished" in line
    assert 1 <= len(kept) < 11 and stdout == ""
    rows = _csv(out / "study.csv")
    assert sum(r["status"] == "missing" for r in rows) == 11 - len(kept)
    try:
        os.killpg(p.pid, signal.SIGKILL)                   # nothing of it may be left
    except ProcessLookupError:
        pass
    if sig == signal.SIGTERM:                              # the rerun says what it reused
        again = subprocess.run(_study_cmd(f, "--out", out, "--workers", "2"), env=ENV,
                               capture_output=True, text=True, timeout=300)
        assert again.returncode == 0 and again.stderr == "", again.stderr[-2000:]
        assert f"resumed: {len(kept)} of 11 reused" in again.stdout.splitlines()


@pytest.mark.slow
def test_a_scheduler_stopped_during_the_study_ends_it_with_the_finished_variants(tmp_path):
    """D3: a scheduler stopped (SIGSTOP) while the study runs: the study notices within the
    bound (MODALCAT_DASK_TIMEOUT_S = 3 s: asked again after 1.5 s without a result), ends with
    one line and exit 1, and keeps the finished variants."""
    from test_study_runner_kill import _cluster, _results, _stop, _wait_for
    f = _setup(tmp_path, 'monolithic = true\n[[vary]]\nkey = "simulation.speed_kmh"\n'
               'start = 200\nstop = 300\nstep = 10\n')
    out = tmp_path / "out"
    address, procs = _cluster(tmp_path, "stopped")
    try:
        study = subprocess.Popen(_study_cmd(f, "--out", out, "--scheduler", address),
                                 env=dict(ENV, MODALCAT_DASK_TIMEOUT_S="3"),
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        _wait_for(out, 1, study)
        os.kill(procs[0].pid, signal.SIGSTOP)
        stdout, stderr = study.communicate(timeout=60)        # the promised bound
    finally:
        os.kill(procs[0].pid, signal.SIGCONT)
        _stop(procs)
        if study.poll() is None:
            study.kill()
    assert study.returncode == 1, stderr[-2000:]
    _one_line(stderr, "lost the Dask scheduler", address, "run the same command again to resume")
    kept = _results(out)
    assert 1 <= len(kept) < 11
    rows = _csv(out / "study.csv")
    assert sum(r["status"] == "missing" for r in rows) == 11 - len(kept)


def test_a_signal_inside_a_deferred_block_is_raised_when_the_block_ends():
    """A study's result is written and counted as one step (cosim.process.signals.deferred): a
    SIGTERM arriving between the two is raised only after both, once, with its number."""
    from cosim.process import signals as sig_mod
    old = sig_mod.handle_signals()
    done = []
    try:
        with pytest.raises(sig_mod.Interrupted) as exc:
            with sig_mod.deferred():
                os.kill(os.getpid(), signal.SIGTERM)
                done.append("written")
                done.append("counted")
        assert done == ["written", "counted"] and exc.value.signum == signal.SIGTERM
        with sig_mod.deferred():              # received before the block: not raised again
            done.append("later")
        assert done[-1] == "later"
    finally:
        for s, h in old.items():
            signal.signal(s, h)
