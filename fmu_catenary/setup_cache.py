"""Cache of the catenary's modal set-up: in the process, and on disk across processes.

A set-up (wire modes, dead loads, eigenmodes of the linear catenary: a dict of numpy arrays)
depends only on the catenary's values, the cutoff and the code, so it is computed once and
reused: first from a dict in this process (a Dask worker running many variants of one catenary
builds it once), then from ``$XDG_CACHE_HOME/modalcat/setup/`` (default ``~/.cache``), one
file per key.

- Key: SHA-256 of the catenary's dataclass values (not its file path), the cutoff, the hash
  of the core's source files (every module of ``fmu_catenary`` but the FMI slave plumbing:
  a changed core never reads an entry of the old one) and the numpy/scipy versions.
- File: magic line, header length, JSON header ({"key", "arrays": [[name, dtype, shape]]}),
  the raw arrays, then the CRC-32 of everything before it. An entry is used only when its
  stored key is the key asked for (an entry copied under another name is a miss) and it passes
  every check *before* anything is allocated: header length at most ``MAX_HEADER_BYTES``,
  plain numeric dtypes, array sizes adding up exactly to the file's size, no holes in the file
  (a sparse file is not one ``write_entry`` wrote), at most the memory limit of
  ``resources.memory_limit``; then the CRC.  A truncated, corrupt or foreign file is a miss
  (never an error), and is rebuilt and replaced.
- Writes go to a temporary file in the same folder, are fsync'ed and renamed into place
  (``os.replace`` is atomic), so concurrent writers of one key never expose half a file; the
  last one wins with the same content.
- A cache folder that cannot be created or written is no error: the set-up is computed and
  the run goes on. ``MODALCAT_SETUP_CACHE=off`` disables the disk cache.
- After a write, the least recently used entries beyond ``MODALCAT_SETUP_CACHE_MB``
  (default 2048 MB) are removed.

Shape-table blocks (``CatenaryModel._table_block``, about one span each, needed while
stepping) are built once per set-up key and block and stored beside the set-up, one file each
(``{key}.{block}.table``: magic line, shape, raw float64 data, a 16-byte word-sum/xor checksum;
``read_table``, ``write_table``): a later run reads a block (~2 ms for 10 spans) instead of
building it (~20 ms). Not fsync'ed: a block lost in a crash fails its checks and is rebuilt.
They count in the size budget like the set-ups.
In memory they are kept per model by default; ``share_tables(mb)`` lets the models of one
set-up in this process share them, up to ``mb`` MB in all (read-only arrays): a process that
runs many variants of one catenary one after another (a study worker) then reads each once.
"""
from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import os
import struct
import tempfile
import threading
import time
import zlib
from collections import OrderedDict
from pathlib import Path

import numpy as np
import scipy

MAGIC = b"MODALCAT-SETUP-2\n"
TABLE_MAGIC = b"MODALCAT-TABLE-2\n"
PLUMBING = ("fmi_support.py", "modalcatenary_slave.py")   # FMI plumbing: not the set-up's code
MAX_HEADER_BYTES = 1 << 20  # a header lists a few dozen arrays: ~2 kB [bytes]
MAX_NDIM = 4
DTYPES = ("<f8", "<i8", "<f4", "<i4", "|b1", "|u1")   # what a set-up holds
MEMORY_ENTRIES = 4          # set-ups kept in this process (most recently used)
_memory: OrderedDict = OrderedDict()
_lock = threading.Lock()
_key_locks: dict = {}
_code_version = None
_tables: dict = {}          # set-up key -> {block index: read-only block}, see share_tables
_tables_budget = [0, 0]     # [bytes allowed, bytes held]


def cache_dir() -> Path:
    """$XDG_CACHE_HOME/modalcat/setup (default ~/.cache/modalcat/setup)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "modalcat" / "setup"


def core_sources() -> list[Path]:
    """The core's modules a set-up depends on: every ``*.py`` of this package but the FMI
    plumbing (``PLUMBING``), which differs between the source tree and an FMU's copy."""
    here = Path(__file__).resolve().parent
    return sorted(p for p in here.glob("*.py") if p.name not in PLUMBING)


def code_version() -> str:
    """Hash of the core's source files and of the numpy/scipy versions (results depend on both)."""
    global _code_version
    if _code_version is None:
        h = hashlib.sha256(f"numpy {np.__version__} scipy {scipy.__version__}".encode())
        for path in core_sources():
            data = path.read_bytes()
            h.update(f"\n{path.name} {len(data)}\n".encode() + data)
        _code_version = h.hexdigest()
    return _code_version


def setup_key(cat, f_cutoff_hz: float) -> str:
    """Cache key of the set-up of catenary ``cat`` (a ``Catenary``) at ``f_cutoff_hz`` [Hz]."""
    values = dataclasses.asdict(cat)
    values.pop("source", None)                   # the content counts, not where it was read
    text = json.dumps({"catenary": values, "f_cutoff_hz": float(f_cutoff_hz),
                       "code": code_version()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _budget_bytes() -> int:
    try:
        return int(float(os.environ.get("MODALCAT_SETUP_CACHE_MB", "2048")) * 2 ** 20)
    except ValueError:
        return 2048 * 2 ** 20


def _disk_enabled() -> bool:
    return os.environ.get("MODALCAT_SETUP_CACHE", "").lower() not in ("off", "0", "no", "false")


def _aligned_empty(shape, dtype) -> np.ndarray:
    """An uninitialised array starting on a 64-byte boundary. BLAS kernels sum in an order that
    depends on the alignment of their operands, so a set-up built here and one read from disk
    give bit-identical steps only if both are aligned alike."""
    dtype = np.dtype(dtype)
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    buf = np.empty(nbytes + 64, dtype=np.uint8)
    start = -buf.ctypes.data % 64
    return buf[start:start + nbytes].view(dtype).reshape(shape)


def _aligned(a) -> np.ndarray:
    out = _aligned_empty(np.shape(a), np.asarray(a).dtype)
    out[...] = a
    return out


def write_entry(path: Path, arrays: dict, key: str) -> None:
    """Write ``arrays`` (name -> ndarray) under ``key`` to ``path`` atomically (temp file,
    fsync, rename)."""
    arrays = {k: np.require(v, requirements="C") for k, v in arrays.items()}
    bad = [k for k, v in arrays.items() if v.dtype.str not in DTYPES or v.ndim > MAX_NDIM]
    if bad:
        raise ValueError(f"set-up arrays {bad}: dtype or rank not storable")
    header = json.dumps({"key": key, "arrays": [[k, v.dtype.str, list(v.shape)]
                                               for k, v in arrays.items()]}).encode()
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            crc = 0
            for part in (MAGIC, struct.pack("<Q", len(header)), header,
                         *(memoryview(v).cast("B") for v in arrays.values())):
                f.write(part)
                crc = zlib.crc32(part, crc)
            f.write(struct.pack("<I", crc))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _layout(header: bytes, key: str | None) -> list | None:
    """[(name, dtype, shape, nbytes)] of a header that is well formed and, if ``key`` is given,
    stored under ``key``; else None. Nothing is allocated from the header's numbers."""
    try:
        doc = json.loads(header)
    except (ValueError, RecursionError):
        return None
    if not isinstance(doc, dict) or not isinstance(doc.get("arrays"), list):
        return None
    if key is not None and doc.get("key") != key:
        return None
    out, names = [], set()
    for item in doc["arrays"]:
        if not (isinstance(item, list) and len(item) == 3):
            return None
        name, dtype, shape = item
        if not (isinstance(name, str) and name not in names and dtype in DTYPES
                and isinstance(shape, list) and len(shape) <= MAX_NDIM
                and all(type(d) is int and d >= 0 for d in shape)):
            return None
        names.add(name)
        out.append((name, dtype, tuple(shape), math.prod(shape) * np.dtype(dtype).itemsize))
    return out


def _has_holes(fd: int, size: int) -> bool:
    """True if the file has a hole (a sparse file) before its end (moves the offset of fd)."""
    try:
        return os.lseek(fd, 0, os.SEEK_HOLE) < size
    except (OSError, AttributeError):     # no SEEK_HOLE here: no holes to see
        return False


def read_entry(path: Path, key: str | None = None) -> dict | None:
    """The arrays of the entry at ``path``, or None if it is missing, truncated, corrupt, not
    plausible (see the module doc) or, with ``key``, stored under another key. Never raises
    for the file's content; costs at most the file's size in memory."""
    from .resources import ResourceError, memory_limit
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            holes = _has_holes(f.fileno(), size)
            f.seek(0)
            magic = f.read(len(MAGIC))
            raw = f.read(8)
            if magic != MAGIC or len(raw) != 8:
                return None
            (n,) = struct.unpack("<Q", raw)
            if n > min(MAX_HEADER_BYTES, size - len(MAGIC) - 8 - 4):
                return None
            header = f.read(n)
            layout = _layout(header, key) if len(header) == n else None
            if layout is None:
                return None
            data_bytes = sum(nb for *_, nb in layout)
            if len(MAGIC) + 8 + n + data_bytes + 4 != size or holes:
                return None
            try:
                if data_bytes > memory_limit()[0]:
                    return None
            except ResourceError:          # a malformed limit: not this reader's to report
                pass
            crc = zlib.crc32(header, zlib.crc32(raw, zlib.crc32(magic)))
            arrays = {}
            for name, dtype, shape, nbytes in layout:
                a = _aligned_empty(shape, dtype)
                view = memoryview(a).cast("B") if nbytes else b""
                if nbytes and f.readinto(view) != nbytes:
                    return None
                crc = zlib.crc32(view, crc)
                arrays[name] = a
            tail = f.read(5)
            if len(tail) != 4 or struct.unpack("<I", tail)[0] != crc:
                return None
    except (OSError, ValueError, TypeError, OverflowError, MemoryError):
        return None
    with contextlib.suppress(OSError):
        os.utime(path)                           # most recently used, for pruning
    return arrays


def _prune(folder: Path, keep: Path) -> None:
    """Remove the least recently used entries beyond the size budget, and stale temp files."""
    entries, now = [], time.time()
    for p in folder.iterdir():
        try:
            st = p.stat()
        except OSError:
            continue
        if p.suffix == ".tmp":
            if now - st.st_mtime > 3600:         # left by a writer that died
                p.unlink(missing_ok=True)
        elif p.suffix in (".setup", ".table") and p != keep:
            entries.append((st.st_mtime, st.st_size, p))
    total = sum(s for _, s, _ in entries) + keep.stat().st_size
    for _, size, p in sorted(entries):
        if total <= _budget_bytes():
            break
        p.unlink(missing_ok=True)
        total -= size


def load_or_build(key: str, build) -> tuple[dict, str]:
    """The set-up for ``key``: (arrays, where) with where = "memory", "disk", "built" (and
    stored) or "built, not stored" (cache folder unusable). ``build()`` computes the arrays.
    The arrays are shared between models: they are made read-only."""
    with _lock:
        key_lock = _key_locks.setdefault(key, threading.Lock())
    with key_lock:                               # a second thread of this process waits, then hits
        with _lock:
            if key in _memory:
                _memory.move_to_end(key)
                return _memory[key], "memory"
        path = cache_dir() / f"{key}.setup"
        arrays = read_entry(path, key) if _disk_enabled() else None
        where = "disk"
        if arrays is None:
            arrays, where = {k: _aligned(v) for k, v in build().items()}, "built"
            try:
                if not _disk_enabled():
                    raise PermissionError("disk cache off")
                path.parent.mkdir(parents=True, exist_ok=True)
                write_entry(path, arrays, key)
            except OSError:
                where = "built, not stored"
            else:
                with contextlib.suppress(OSError):
                    _prune(path.parent, path)
        for a in arrays.values():
            a.setflags(write=False)
        with _lock:
            _memory[key] = arrays
            while len(_memory) > MEMORY_ENTRIES:
                _drop_tables(_memory.popitem(last=False)[0])
        return arrays, where


def _table_path(key: str, index: int) -> Path:
    return cache_dir() / f"{key}.{int(index)}.table"


def _table_check(block: np.ndarray) -> bytes:
    """Checksum of a table block: the sum (mod 2^64) and the xor of its 64-bit words, 16 bytes.
    Computed at memory speed (CRC-32 here costs more than half of reading the block)."""
    words = block.reshape(-1).view(np.uint64)
    return struct.pack("<QQ", int(np.add.reduce(words, dtype=np.uint64)),
                       int(np.bitwise_xor.reduce(words)))


def _table_header(key: str, index: int, shape) -> bytes:
    """The header of a table file: its set-up key, block index and shape, so that a file copied
    under another name (another set-up or block) is a miss, never a wrong table."""
    return json.dumps({"key": key, "index": int(index), "shape": [int(v) for v in shape]}).encode()


def read_table(key: str, index: int, shape, out: np.ndarray | None = None) -> np.ndarray | None:
    """Block ``index`` (float64, ``shape``) of the shape tables of set-up ``key`` from the disk
    cache, read into ``out`` if it has that shape, or None (disk cache off, no such file, or
    one that is truncated, fails its checksum or has another key, index or shape)."""
    if not _disk_enabled():
        return None
    shape = tuple(int(v) for v in shape)
    header = _table_header(key, index, shape)
    block = out if out is not None and out.shape == shape and out.dtype == np.float64 \
        and out.flags.c_contiguous and out.flags.writeable else None
    try:
        with open(_table_path(key, index), "rb") as f:
            if f.read(len(TABLE_MAGIC) + 8 + len(header)) != \
                    TABLE_MAGIC + struct.pack("<Q", len(header)) + header:
                return None
            block = _aligned_empty(shape, np.float64) if block is None else block
            if f.readinto(memoryview(block).cast("B")) != block.nbytes or f.read(17) != _table_check(block):
                return None
    except OSError:
        return None
    return block


def write_table(key: str, index: int, block: np.ndarray) -> None:
    """Store a block just built (float64; no error if the cache folder cannot be written).
    Atomic (temp file, rename), not fsync'ed: a block lost in a crash fails its checksum."""
    if not _disk_enabled():
        return
    block = np.require(block, dtype=np.float64, requirements="C")
    header = _table_header(key, index, block.shape)
    path = _table_path(key, index)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                for part in (TABLE_MAGIC, struct.pack("<Q", len(header)), header,
                             memoryview(block).cast("B"), _table_check(block)):
                    f.write(part)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    except OSError:
        return
    with contextlib.suppress(OSError):
        _prune(path.parent, path)


def share_tables(max_mb: float) -> None:
    """Let the models of one set-up in this process share their shape-table blocks, up to
    ``max_mb`` [MB] in all; 0 (the default) keeps them per model. Blocks held stay."""
    with _lock:
        _tables_budget[0] = int(max_mb * 2 ** 20)


def shared_tables(key: str) -> dict | None:
    """{block index: block} shared by the models of set-up ``key``, or None when not sharing."""
    with _lock:
        return _tables.setdefault(key, {}) if _tables_budget[0] > 0 else None


def share_table(key: str, index: int, block: np.ndarray) -> None:
    """Offer a block just built to the other models of set-up ``key`` (kept, read-only, while
    the budget allows)."""
    with _lock:
        store = _tables.get(key)
        if store is not None and index not in store and _tables_budget[1] + block.nbytes <= _tables_budget[0]:
            block.setflags(write=False)
            store[index] = block
            _tables_budget[1] += block.nbytes


def _drop_tables(key: str) -> None:
    _tables_budget[1] -= sum(b.nbytes for b in _tables.pop(key, {}).values())


def clear_memory() -> None:
    """Forget the set-ups and shared tables held in this process (the disk cache stays)."""
    with _lock:
        _memory.clear()
        for key in list(_tables):
            _drop_tables(key)
