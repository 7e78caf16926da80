"""The set-up cache is data, not trusted (docs/trust.md): an entry is used only under its own
key, which covers the core's code; a corrupt, foreign, oversized or sparse entry is a miss
that costs nothing and is replaced, never an error (issue 18, D5 and D11)."""
import json
import os
import shutil
import struct
import subprocess
import sys
import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from fmu_catenary import CatenaryModel, catenary_from_dict, setup_cache

from conftest import ROOT, short_catenary_dict

MB = 2 ** 20


def _short():
    return catenary_from_dict(short_catenary_dict(3), "short")


def _split(data: bytes):
    """(magic, header dict or list, payload) of an entry, for either header layout."""
    magic_len = data.index(b"\n") + 1
    (n,) = struct.unpack("<Q", data[magic_len:magic_len + 8])
    return data[:magic_len], json.loads(data[magic_len + 8:magic_len + 8 + n]), data[magic_len + 8 + n:]


def _arrays_of(header):
    return header["arrays"] if isinstance(header, dict) else header


def _peak_read(path, key):
    """(result of read_entry, peak bytes allocated by it: numpy reports to tracemalloc)."""
    tracemalloc.start()
    try:
        try:
            out = setup_cache.read_entry(path, key)
        except TypeError:                      # a reader without the key argument
            out = setup_cache.read_entry(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return out, peak


def test_an_entry_copied_under_another_key_is_a_miss_and_is_replaced(cache):
    """D11: a 30 Hz entry under the 60 Hz name is not used: the 60 Hz set-up is built (its own
    mode count) and replaces it."""
    cat = _short()
    m30 = CatenaryModel(cat, 30.0)
    setup_cache.clear_memory()
    key30, key60 = setup_cache.setup_key(cat, 30.0), setup_cache.setup_key(cat, 60.0)
    shutil.copy(cache / f"{key30}.setup", cache / f"{key60}.setup")
    m60 = CatenaryModel(cat, 60.0)
    assert m60.setup_source == "built"
    assert m60.n > m30.n                                   # more modes below 60 Hz
    setup_cache.clear_memory()
    again = CatenaryModel(cat, 60.0)
    assert again.setup_source == "disk" and again.n == m60.n   # the entry was replaced
    assert np.array_equal(again.eig_omega, m60.eig_omega)


_VERSIONS = """
import sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from fmu_catenary import setup_cache
pkg = Path(setup_cache.__file__).parent
assert str(pkg).startswith(sys.argv[1]), pkg
setup_cache._code_version = None
base = setup_cache.code_version()
changed = []
for p in sorted(pkg.glob("*.py")):
    if p.name in ("fmi_support.py", "modalcatenary_slave.py"):
        continue
    text = p.read_text()
    p.write_text(text + "\\n# changed\\n")
    setup_cache._code_version = None
    if setup_cache.code_version() != base:
        changed.append(p.name)
    p.write_text(text)
print(" ".join(changed))
"""


def test_every_core_module_is_in_the_set_up_key(tmp_path):
    """D11: a change in any module of the core (not only model.py) changes the key, so a
    changed core never reads an entry of the old one. The FMI plumbing is not in it (the
    FMU's copy differs from the source tree's and must find the same entries)."""
    shutil.copytree(ROOT / "fmu_catenary", tmp_path / "fmu_catenary",
                    ignore=shutil.ignore_patterns("__pycache__"))
    run = subprocess.run([sys.executable, "-c", _VERSIONS, str(tmp_path)], capture_output=True,
                         text=True, timeout=120, env=dict(os.environ, PYTHONPATH=""))
    assert run.returncode == 0, run.stderr
    core = sorted(p.name for p in (ROOT / "fmu_catenary").glob("*.py")
                  if p.name not in ("fmi_support.py", "modalcatenary_slave.py"))
    assert {"threads.py", "resources.py", "line.py", "__init__.py"} <= set(core)
    assert run.stdout.split() == core


def test_a_flipped_bit_in_the_header_length_is_a_miss_and_is_replaced(cache):
    """D5: every single-bit flip of the 8-byte header length: a miss, no allocation beyond the
    file's size, and the next model rebuilds and replaces the entry."""
    cat = _short()
    CatenaryModel(cat)
    key = setup_cache.setup_key(cat, 60.0)
    (path,) = cache.glob("*.setup")
    good = path.read_bytes()
    at = good.index(b"\n") + 1
    for bit in range(64):
        bad = bytearray(good)
        bad[at + bit // 8] ^= 1 << (bit % 8)
        path.write_bytes(bytes(bad))
        out, peak = _peak_read(path, key)
        assert out is None, bit
        assert peak < len(good) + MB, (bit, peak)
    setup_cache.clear_memory()
    assert CatenaryModel(cat).setup_source == "built"
    assert path.read_bytes() == good                         # replaced by the same good entry


def test_a_sparse_entry_announcing_a_gigabyte_costs_nothing(cache):
    """D5: an entry whose header announces 1 GB of arrays, the file made that size but sparse
    (4 kB on disk): a miss without allocating the gigabyte."""
    cat = _short()
    CatenaryModel(cat)
    key = setup_cache.setup_key(cat, 60.0)
    (path,) = cache.glob("*.setup")
    magic, header, _ = _split(path.read_bytes())
    arrays = _arrays_of(header)
    name, dtype, _shape = arrays[0]
    arrays[0] = [name, dtype, [2 ** 27]]                      # 2^27 doubles: 1 GiB
    others = 0                                               # the other arrays' bytes
    for _n, dt, shape in arrays[1:]:
        others += int(np.prod(shape, dtype=np.int64)) * np.dtype(dt).itemsize
    text = json.dumps(header).encode()
    head = magic + struct.pack("<Q", len(text)) + text
    with open(path, "wb") as f:
        f.write(head)
        f.truncate(len(head) + 2 ** 30 + others + 4)
    assert os.stat(path).st_blocks * 512 < 64 * 1024          # really sparse
    out, peak = _peak_read(path, key)
    assert out is None
    assert peak < 16 * MB
    setup_cache.clear_memory()
    assert CatenaryModel(cat).setup_source == "built"
    assert os.stat(path).st_size < 2 ** 30                    # replaced


# ------------------------------------------------------------------ property-based

def _entry_bytes(tmp_path) -> bytes:
    path = tmp_path / "model.setup"
    arrays = {"a": np.arange(12.0).reshape(3, 4), "i": np.arange(3), "s": np.array(2.5)}
    try:
        setup_cache.write_entry(path, arrays, "k" * 64)
    except TypeError:                          # a writer without the key argument
        setup_cache.write_entry(path, arrays)
    return path.read_bytes()


@st.composite
def _damaged(draw, good: bytes):
    """A genuine entry with a few bytes changed, cut short, extended or spliced."""
    data = bytearray(good)
    for _ in range(draw(st.integers(0, 4))):
        kind = draw(st.sampled_from(["set", "cut", "insert", "header-length"]))
        if kind == "set" and data:
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        elif kind == "cut":
            del data[draw(st.integers(0, len(data))):]
        elif kind == "insert":
            at = draw(st.integers(0, len(data)))
            data[at:at] = draw(st.binary(max_size=64))
        elif len(data) >= 25:
            data[17:25] = struct.pack("<Q", draw(st.integers(0, 2 ** 64 - 1)))
    return bytes(data)


@pytest.mark.parametrize("source", ["random", "damaged"])
def test_any_bytes_are_a_miss_or_a_valid_entry(tmp_path, source):
    """Property: whatever the bytes of an entry file, read_entry returns None or the arrays of
    a well-formed entry, never raises, allocates at most the file's size (+1 MB) and returns
    the original arrays only for the undamaged file."""
    good = _entry_bytes(tmp_path)
    path = tmp_path / "fuzz.setup"
    strategy = st.binary(max_size=4096) if source == "random" else _damaged(good)

    @settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                      HealthCheck.function_scoped_fixture])
    @given(data=strategy)
    def check(data):
        path.write_bytes(data)
        for key in ("k" * 64, None):
            out, peak = _peak_read(path, key)
            assert peak <= len(data) + MB
            if out is not None:
                assert isinstance(out, dict)
                assert all(isinstance(a, np.ndarray) for a in out.values())
                assert data == good            # a CRC-32 collision aside, only the good file
                assert np.array_equal(out["a"], np.arange(12.0).reshape(3, 4))
    check()
