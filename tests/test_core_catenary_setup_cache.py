"""The cached modal set-up (fmu_catenary.setup_cache), the lazily built shape tables and the
BLAS thread control: a cache hit is the cold set-up bit for bit, concurrent writers and corrupt
entries end correctly, and the key follows every catenary value and the cutoff."""
import dataclasses
import os
import subprocess
import sys
import time

import numpy as np
import pytest
import scipy.linalg

from fmu_catenary import CatenaryInputError, CatenaryModel, catenary_from_dict, setup_cache
from fmu_catenary.model import _Setup, SetupProgress

from conftest import ROOT, short_catenary_dict

SETUP_FIELDS = ("T0", "F_buckle", "q_static_c", "q_static_u", "eig_omega", "eig_c", "B_drop",
                "B_arm", "shape_coef", "arm_reactions_N", "dropper_length_m")


def short(n_spans=3, **overrides):
    return catenary_from_dict(short_catenary_dict(n_spans, overrides), "short")


def trace(model, steps=300):
    """End-of-step eta, contact height and arm uplift under a moving, varying force."""
    model.set_static_contact([5.0], [110.0])
    out = []
    for k in range(steps):
        x = (5.0 + 70.0 * (k + 1) * 1e-3,)
        model.step(1e-3, x, [110.0 + 30.0 * np.sin(0.07 * k)])
        w, v, up = model.probe(x, np.arange(len(model.support_x)))
        out.append(np.concatenate([model.eta, w, v, up]))
    return np.array(out)


def test_cache_hit_equals_the_cold_set_up_bit_for_bit(cache):
    cat = short()
    cold = CatenaryModel(cat)
    assert cold.setup_source == "built" and len(list(cache.glob("*.setup"))) == 1
    setup_cache.clear_memory()
    disk = CatenaryModel(cat)
    memory = CatenaryModel(cat)
    assert (disk.setup_source, memory.setup_source) == ("disk", "memory")
    for name in SETUP_FIELDS:
        assert np.array_equal(getattr(cold, name), getattr(disk, name)), name
    assert np.array_equal(cold.contact.coef, disk.contact.coef)
    ref = trace(cold)
    assert np.array_equal(ref, trace(disk)) and np.array_equal(ref, trace(memory))


_WRITER = """
import hashlib, sys, time
import numpy as np
sys.path.insert(0, sys.argv[2])
from fmu_catenary import CatenaryModel, catenary_from_dict
from conftest import short_catenary_dict
cat = catenary_from_dict(short_catenary_dict(4), "short")
while time.time() < float(sys.argv[1]):
    time.sleep(0.001)
m = CatenaryModel(cat)
h = hashlib.sha256()
for name in ("eig_omega", "B_drop", "shape_coef", "T0"):
    h.update(np.ascontiguousarray(getattr(m, name)).tobytes())
m.set_static_contact([5.0], [110.0])
for k in range(200):
    m.step(1e-3, (5.0 + 0.07 * (k + 1),), [110.0])
h.update(m.eta.tobytes())
print(m.setup_source, h.hexdigest())
"""


def test_two_processes_writing_the_same_entry_at_once_end_alike(cache):
    env = dict(os.environ, PYTHONPATH=str(ROOT), MODALCAT_SETUP_THREADS="1")
    start = str(time.time() + 3.0)        # both start their set-up at the same instant
    procs = [subprocess.Popen([sys.executable, "-c", _WRITER, start, str(ROOT / "tests")], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    (src1, h1), (src2, h2) = (o[0].split() for o in outs)
    assert h1 == h2
    assert {src1, src2} <= {"built", "disk"}
    files = list(cache.iterdir())
    assert {f.suffix for f in files} <= {".setup", ".table"}   # no temp file left behind
    setups = [f for f in files if f.suffix == ".setup"]
    assert len(setups) == 1 and setup_cache.read_entry(setups[0]) is not None


@pytest.mark.parametrize("damage", ["flip", "truncate", "empty"])
def test_a_corrupt_entry_is_detected_and_rebuilt(cache, damage):
    cat = short()
    ref = CatenaryModel(cat)
    (path,) = cache.glob("*.setup")
    data = bytearray(path.read_bytes())
    if damage == "flip":
        data[len(data) // 2] ^= 0x01
    elif damage == "truncate":
        del data[-1000:]
    else:
        data.clear()
    path.write_bytes(bytes(data))
    assert setup_cache.read_entry(path) is None
    setup_cache.clear_memory()
    again = CatenaryModel(cat)
    assert again.setup_source == "built"
    assert setup_cache.read_entry(path) is not None          # replaced by a good entry
    for name in SETUP_FIELDS:
        assert np.array_equal(getattr(ref, name), getattr(again, name)), name


def test_the_least_recently_used_entries_beyond_the_size_budget_go(cache, monkeypatch):
    CatenaryModel(short(2))
    CatenaryModel(short(3))
    assert len(list(cache.glob("*.setup"))) == 2
    monkeypatch.setenv("MODALCAT_SETUP_CACHE_MB", "0.001")        # below one entry
    newest = CatenaryModel(short(4))
    assert [p.name for p in cache.glob("*.setup")] == [f"{setup_cache.setup_key(newest.cat, 60.0)}.setup"]


def _perturbed(value):
    if isinstance(value, bool) or value is None:
        return 1.0
    if isinstance(value, (int, float)):
        return value + 1 if isinstance(value, int) else value * 1.01 + 1e-3
    if isinstance(value, tuple):
        return (value[0] * 0.99,) + value[1:] if value else (1e-3,)
    return {"buckling": "none", "none": "linear", "linear": "buckling"}[value]


def test_the_key_changes_with_every_catenary_value_and_the_cutoff():
    cat = short()
    base = setup_cache.setup_key(cat, 60.0)
    assert setup_cache.setup_key(dataclasses.replace(cat, source="elsewhere.toml"), 60.0) == base
    assert setup_cache.setup_key(cat, 60.0 * (1 + 1e-12)) != base
    keys = {base}
    for part in dataclasses.fields(cat):
        table = getattr(cat, part.name)
        if not dataclasses.is_dataclass(table):
            continue
        for f in dataclasses.fields(table):
            changed = dataclasses.replace(table, **{f.name: _perturbed(getattr(table, f.name))})
            key = setup_cache.setup_key(dataclasses.replace(cat, **{part.name: changed}), 60.0)
            assert key not in keys, (part.name, f.name)
            keys.add(key)
    stitched = catenary_from_dict({**short_catenary_dict(3), "stitch_wire": [
        {"length_m": 18.0, "mass_kg_per_m": 0.2, "tension_N": 2800.0}]}, "st")
    assert setup_cache.setup_key(stitched, 60.0) not in keys
    assert len(keys) > 30


def test_an_unusable_cache_folder_does_not_fail_the_run(tmp_path, monkeypatch):
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("a file where the cache folder would be")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    setup_cache.clear_memory()
    m = CatenaryModel(short())
    assert m.setup_source == "built, not stored"
    setup_cache.clear_memory()
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "good"))
    stored = CatenaryModel(short())
    assert stored.setup_source == "built"
    assert np.array_equal(trace(m), trace(stored))


def test_the_shape_tables_equal_the_modes_evaluated_directly(cache):
    """The low-rank block tables reproduce S(x)^T Phi_c of the analytic wire modes: every block,
    values and slopes, within 1e-12 of the column scale; only a few blocks are kept."""
    m = CatenaryModel(short(6))
    assert m._V.shape[1] < m._block_rows / 2          # the kernels are of low rank
    worst = 0.0
    for b in range(m._n_blocks):
        blk = m._table_block(b)
        xg = np.arange(b * m._block_rows, b * m._block_rows + len(blk)) * m.grid_dx
        direct = (m.contact.shapes_at(xg).T @ m.shape_coef,
                  m.contact.slopes_at(xg).T @ m.shape_coef * m.grid_dx)
        for got, want in zip((blk[:, 0], blk[:, 1]), direct):
            worst = max(worst, np.abs(got - want).max() / np.abs(want).max())
    assert worst < 1e-12
    assert len(m._blocks) <= m._max_blocks


def test_models_of_one_set_up_share_their_table_blocks_bit_for_bit(cache):
    """setup_cache.share_tables (a study worker): a second model of the same set-up takes the
    blocks the first built (the same read-only arrays, not rebuilt) and steps bit for bit like
    a model that builds its own; a budget too small for a block shares nothing; off by default."""
    cat = short()
    own = trace(CatenaryModel(cat), steps=1500)
    assert CatenaryModel(cat)._shared_blocks is None                 # off by default
    try:
        setup_cache.share_tables(64)
        first = CatenaryModel(cat)
        assert np.array_equal(trace(first, steps=1500), own)
        built = dict(first._shared_blocks)
        assert len(built) >= 2 and not any(b.flags.writeable for b in built.values())
        second = CatenaryModel(cat)
        assert np.array_equal(trace(second, steps=1500), own)
        assert all(second._shared_blocks[b] is blk for b, blk in built.items())  # none rebuilt
        setup_cache.clear_memory()
        setup_cache.share_tables(1e-3)                                # 1 kB: less than a block
        tiny = CatenaryModel(cat)
        assert np.array_equal(trace(tiny, steps=1500), own) and tiny._shared_blocks == {}
    finally:
        setup_cache.share_tables(0)
        setup_cache.clear_memory()


ASYMMETRIC = {("droppers", "positions_m"): [4.0, 10.5, 17.0, 23.5, 30.0, 36.5, 43.0, 49.5, 55.0]}


@pytest.mark.parametrize("overrides", [{}, ASYMMETRIC], ids=["symmetric", "asymmetric"])
def test_low_rank_mass_reduction_gives_the_generalised_eigenvalues(cache, overrides):
    """M^(-1/2) = I + Q D Q^T, the MRRR driver and (symmetric catenary) the even/odd split:
    the spectrum of scipy's generalised eigh of the whole K, M, and mass-normalised modes."""
    st = _Setup(catenary_from_dict(short_catenary_dict(3, overrides), "c"), 60.0, SetupProgress(lambda *a: None))
    U, nc = st.U, st.contact.n
    K = scipy.linalg.block_diag(np.diag(st.contact.omega ** 2), st._K_up) + (U * st.el_k) @ U.T
    M = scipy.linalg.block_diag(np.eye(nc), st._M_up) + (U * st.el_m) @ U.T
    lam = scipy.linalg.eigh(K, M, eigvals_only=True)
    assert np.allclose(st.eig_omega ** 2, lam, rtol=1e-9, atol=1e-9 * lam.max())
    # the arms' modal deformations B_arm = U_arm^T Phi: Phi^T K Phi = diag(lambda) seen through
    # the static flexibility at the arms, sum_j B_arm_j B_arm_j^T / lambda_j = U_arm^T K^-1 U_arm
    Ua = U[:, st.i_arm]
    flex = (st.B_arm / st.eig_omega ** 2) @ st.B_arm.T
    assert np.allclose(flex, Ua.T @ np.linalg.solve(K, Ua), rtol=1e-8)


def test_progress_reports_the_stages_of_a_set_up(cache):
    seen = []
    CatenaryModel(short(), progress=lambda stage, fraction: seen.append((stage, fraction)))
    assert seen[-1] == ("done", 1.0)
    assert [f for _, f in seen] == sorted(f for _, f in seen)
    assert any(s.startswith("eigenmodes") for s, _ in seen)


def test_stepping_runs_with_the_configured_blas_threads(cache, monkeypatch):
    from threadpoolctl import threadpool_info
    blas = lambda: {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}  # noqa: E731
    monkeypatch.setenv("MODALCAT_BLAS_THREADS", "1")
    CatenaryModel(short())
    assert blas() == {1}
    monkeypatch.setenv("MODALCAT_BLAS_THREADS", "2")
    CatenaryModel(short())
    assert blas() == {2}
    monkeypatch.setenv("MODALCAT_BLAS_THREADS", "two")
    with pytest.raises(CatenaryInputError, match="MODALCAT_BLAS_THREADS = 'two'"):
        CatenaryModel(short())


_FMU_RUN = """
import os, sys
from fmpy import simulate_fmu
simulate_fmu(sys.argv[1], stop_time=0.01, step_size=1e-3, fmi_type="CoSimulation",
             start_values={"catenary_file": sys.argv[2]})
print(sys.modules["fmu_catenary"].__file__)
sys.stdout.flush()
os._exit(0)
"""


def test_the_catenary_fmu_stores_and_finds_the_same_set_up(cache, tmp_path):
    """The FMU (its own copy of the core, in a fresh process) writes the entry the core's key
    names, and a second FMU run finds it: FMU and Python runs share one cache."""
    from cosim.fmus.build import cached_fmus
    fmu = cached_fmus(tmp_path / "fmus")["ModalCatenary"]
    from conftest import write_toml
    cat_file = write_toml(tmp_path / "short.toml", short_catenary_dict(3))
    from fmu_catenary import load_catenary
    entry = cache / f"{setup_cache.setup_key(load_catenary(cat_file), 60.0)}.setup"
    env = dict(os.environ, PYTHONPATH="")
    inodes = []
    for _ in range(2):
        run = subprocess.run([sys.executable, "-c", _FMU_RUN, str(fmu), str(cat_file)], env=env,
                             capture_output=True, text=True, timeout=300, cwd=tmp_path)
        assert run.returncode == 0, run.stderr
        assert str(ROOT) not in run.stdout                        # the FMU's own copy of the core
        inodes.append(entry.stat().st_ino)
    assert inodes[0] == inodes[1]                                 # found, not rebuilt and replaced
    assert setup_cache.read_entry(entry) is not None
    names = sorted(p.name for p in cache.iterdir())
    assert [n for n in names if not n.endswith(".table")] == [entry.name]
    assert all(n.startswith(entry.stem + ".") for n in names)        # tables of that set-up
