"""Build ModalCatenary.fmu and LumpedPantograph.fmu with pythonfmu's builder, offline.

Each FMU carries the whole core package it wraps (``fmu_catenary`` / ``fmu_pantograph``: the
``*.py`` and ``*.c`` files, its slave module ``modalcatenary_slave`` / ``lumpedpantograph_slave``
among them, and ``data/*.toml``, never ``__pycache__``; ModalCatenary.fmu also the compiled
kernel of the catenary step, ``resources/fmu_catenary_kernel*.so``, when it is current), a
three-line entry module of the slave module's name at the top of ``resources/`` that pythonfmu
loads (see ``fmi_support.entry``), plus the
``pythonfmu`` package the builder embeds.  The host therefore needs only a Python with numpy and scipy.  All FMUs loaded by
one process share one interpreter and one ``sys.modules``, so every shipped module name is unique
across the two FMUs (the embedded ``pythonfmu`` is the same file in both).

With a system C compiler (``$CC``, else cc, gcc or clang) each FMU's ``binaries/linux64/<name>.so``
is the native loader ``loader.c`` (docs/fmu_host.md): it finds a Python itself (the one running
this build, recorded in ``resources/modalcat_python.txt`` by ``python_probe``, or the one
``MODALCAT_PYTHON`` names), so a native host needs no set-up; pythonfmu's binary sits beside it
as ``<name>_pythonfmu.so``.  Without a compiler the build says so in one line and the FMUs keep
pythonfmu's binary as ``<name>.so``.  Only this platform's binaries are kept (pythonfmu also
packs a win64 DLL that nothing here builds or runs).

The builder runs in a subprocess: it imports the slave module and puts its folder on ``sys.path``,
which must not leak into a process that loads the FMUs afterwards (pythonfmu would then find the
build-time module in ``sys.modules`` instead of the FMU's own).

``cached_fmus()`` builds on first use into ``~/.cache/modalcat/fmus/<hash>`` (``$XDG_CACHE_HOME`` is
honoured), keyed by a hash of the shipped sources, this file, the pythonfmu version, the loader's
source, the C compiler found and the recorded Python, and reuses
that directory afterwards.  It builds into a temporary sibling directory and renames it into place
(atomic), so concurrent runs never see half-written FMUs.  After a build it removes all but the
``KEEP_BUILDS`` most recently used builds (each about 1.4 MB), so upgrades do not pile up.
Temporary build directories (``.build-<pid>.<host>-*`` in the cache, ``modalcat-build-*`` in
$TMPDIR) of killed runs are removed by the next build.  A cache that cannot be written
(read-only HOME) is not an error: the FMUs are built into a temporary directory of the process,
with a one-line note.
"""
from __future__ import annotations

import atexit
import functools
import hashlib
import importlib
import importlib.machinery
import importlib.metadata
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import zipfile
from pathlib import Path

from cosim.errors import InputError, OperationError
from cosim.process import tempdirs

__all__ = ["FMUS", "build_fmus", "cached_fmus", "source_hash", "default_cache_dir", "BuildError",
           "c_compiler", "python_record", "platform_folder"]

#: FMU name -> (core package shipped inside, slave module file inside that package)
SUPPORT = "fmi_support.py"  # shared slave plumbing, in fmi_slave; copied into every FMU's package
FMUS: dict[str, tuple[str, str]] = {
    "ModalCatenary": ("fmu_catenary", "modalcatenary_slave.py"),
    "LumpedPantograph": ("fmu_pantograph", "lumpedpantograph_slave.py"),
}

#: FMI capability flags passed to the builder (pythonfmu's --handle-state / --serialize-state)
BUILD_OPTIONS = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True}

_BUILD_SCRIPT = r"""
import json, sys
from pythonfmu.builder import FmuBuilder
jobs = json.loads(sys.argv[1])
for job in jobs:
    FmuBuilder.build_FMU(job["script"], dest=job["dest"], project_files=[job["package"]],
                         **job["options"])
"""


class BuildError(OperationError):
    """The FMU build failed; the message carries the builder's own error output."""


#: the native loader (docs/fmu_host.md) and the probe it runs for MODALCAT_PYTHON
LOADER_C = Path(__file__).with_name("loader.c")
PROBE = Path(__file__).with_name("python_probe.py")
PROBE_IN_FMU = "resources/modalcat-python-probe.py"
RECORD_IN_FMU = "resources/modalcat_python.txt"
_RECORD_HEAD = ("# The Python this FMU starts in a host that has none (docs/fmu_host.md), written "
                "by `modalcat build`;\n# the environment variable MODALCAT_PYTHON (a python "
                "executable) overrides it.\n")


def c_compiler() -> str | None:
    """The system C compiler that builds the loader: ``$CC`` if set, else cc, gcc or clang on
    PATH; None if there is none."""
    names = [os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc", "clang"]
    for name in names:
        path = shutil.which(name)
        if path:
            return path
    return None


def _loader_compiler() -> str | None:
    """The compiler for the loader: c_compiler() on Linux (the loader is Linux-only C)."""
    return c_compiler() if sys.platform.startswith("linux") else None


def platform_folder() -> str:
    """The FMI binaries folder of this machine: the only platform a build here can be run on."""
    bits = "64" if sys.maxsize > 2 ** 32 else "32"
    system = {"win32": "win", "darwin": "darwin"}.get(sys.platform, "linux")
    return f"{system}{bits}"


@functools.cache
def python_record() -> str:
    """The text of resources/modalcat_python.txt: this interpreter's libpython, home and the
    folders holding numpy and scipy (cosim.fmus.python_probe)."""
    from cosim.fmus import python_probe
    return _RECORD_HEAD + python_probe.record(imports=False)


def _compile_loader(cc: str, out: Path) -> Path:
    """Compile loader.c into the shared object out; BuildError with the compiler's output."""
    cmd = [cc, "-shared", "-fPIC", "-O2", "-fvisibility=hidden", "-o", str(out), str(LOADER_C),
           "-ldl", "-lpthread"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0 or not out.is_file():
        tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-10:])
        raise BuildError(f"{cc} failed to compile the FMU loader {LOADER_C}:\n{tail}")
    return out


def _finish(fmu: Path, name: str, loader: Path | None) -> None:
    """Rewrite the FMU pythonfmu wrote: only this platform's binaries; with a loader, the loader
    as <name>.so, pythonfmu's binary beside it as <name>_pythonfmu.so, and the Python record and
    the probe in resources/; the catenary's compiled kernel in resources/ (kernel_binary)."""
    keep = f"binaries/{platform_folder()}/"
    tmp = fmu.with_name(fmu.name + ".tmp")
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            if info.filename.startswith("binaries/") and not info.filename.startswith(keep):
                continue        # platforms not built and run here are not declared
            data = src.read(info)
            if loader is not None and info.filename == f"{keep}{name}.so":
                info.filename = f"{keep}{name}_pythonfmu.so"
                dst.writestr(info, data)
                dst.write(loader, f"{keep}{name}.so")
                continue
            dst.writestr(info, data)
        if loader is not None:
            dst.writestr(RECORD_IN_FMU, python_record())
            dst.write(PROBE, PROBE_IN_FMU)
        kernel = kernel_binary() if FMUS[name][0] == "fmu_catenary" else None
        if kernel is not None:
            dst.write(kernel, KERNEL_IN_FMU + kernel.name)
    os.replace(tmp, fmu)


def _package_dir(package: str) -> Path:
    """Folder of a top-level package, found without importing it.

    Looked up beside ``cosim`` first, then on ``sys.path`` -- never through ``sys.modules``: once
    an FMU has been loaded, ``sys.modules[package]`` is the copy embedded in the FMU (extracted
    to a temporary folder, without its slave module), and building from it would fail."""
    here = Path(__file__).resolve().parents[2] / package
    if (here / "__init__.py").is_file():
        return here
    spec = importlib.machinery.PathFinder.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        raise BuildError(f"package {package!r} not found: cannot build its FMU")
    return Path(list(spec.submodule_search_locations)[0])


def _shipped_files(package: str) -> list[Path]:
    """Files of a core package that go into its FMU (relative paths, sorted)."""
    root = _package_dir(package)
    files = [p for p in root.rglob("*.py") if "__pycache__" not in p.parts]
    files += list((root / "data").glob("*.toml")) + list(root.glob("*.c"))
    return sorted(p.relative_to(root) for p in files if p.is_file())


KERNEL_IN_FMU = "resources/"   # + the file name of the catenary's compiled kernel


def kernel_binary() -> Path | None:
    """The compiled kernel of the catenary step (the extension module fmu_catenary_kernel that
    `pip install .` built) that ModalCatenary.fmu carries in resources/, so that a host whose
    Python lacks ModalCat steps with it too: only if it was built from the kernel.c the FMU
    carries and is of this code's API (``fmu_catenary.kernel.stale``, which the FMU's copy
    checks too); else None (the FMU steps with numpy, to the same results)."""
    from fmu_catenary.kernel import stale
    src = _package_dir("fmu_catenary") / "kernel.c"
    try:
        mod = importlib.import_module("fmu_catenary_kernel")
    except ImportError:
        return None
    return None if not src.is_file() or stale(mod, src) else Path(mod.__file__)


def _pythonfmu_version() -> str:
    return importlib.metadata.version("pythonfmu")


def source_hash() -> str:
    """Hex digest over everything that determines the FMUs: the shipped files of both packages,
    the FMI support module they carry, the catenary's compiled kernel (kernel_binary), this
    build script and the pythonfmu version."""
    h = hashlib.sha256()
    h.update(f"pythonfmu {_pythonfmu_version()}\n".encode())
    h.update(Path(__file__).read_bytes())
    h.update((_package_dir("fmi_slave") / SUPPORT).read_bytes())
    cc = _loader_compiler()
    h.update(f"\ncompiler {cc}\n".encode())
    if cc is not None:
        h.update(LOADER_C.read_bytes())
        h.update(PROBE.read_bytes())
        h.update(python_record().encode())
    kernel = kernel_binary()
    h.update(b"\nkernel -\n" if kernel is None else b"\nkernel\n" + kernel.read_bytes())
    for name, (package, _slave) in sorted(FMUS.items()):
        root = _package_dir(package)
        for rel in _shipped_files(package):
            data = (root / rel).read_bytes()
            h.update(f"\n{name}/{package}/{rel.as_posix()} {len(data)}\n".encode())
            h.update(data)
    return h.hexdigest()[:20]


_ENTRY = '''"""pythonfmu entry module of {name}.fmu, written by `modalcat build`: the slave class is
{package}.{module}.{name}; see {package}/fmi_support.py, entry(), for why this module is so short."""
from {package}.fmi_support import entry
from {package}.{module} import {name}
entry({name}, globals())
'''


def _stage(name: str, package: str, slave: str, stage: Path) -> tuple[Path, Path]:
    """Copy a clean copy of the package into stage and write the entry module pythonfmu loads
    (named like the slave module, which stays in the package); return (script, package dir)."""
    src = _package_dir(package)
    if not (src / slave).is_file():
        raise BuildError(f"slave module {src / slave} not found")
    stage.mkdir(parents=True)
    pkg = stage / package
    for rel in _shipped_files(package):
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src / rel, pkg / rel)
    # the FMI support module lives once, in fmi_slave; each FMU gets its own copy under its
    # own package name, so two FMUs in one interpreter share no module (docs/architecture.md §4)
    shutil.copy2(_package_dir("fmi_slave") / SUPPORT, pkg / SUPPORT)
    script = stage / slave
    script.write_text(_ENTRY.format(name=name, package=package, module=Path(slave).stem))
    return script, pkg


def build_fmus(out_dir: str | os.PathLike, names: list[str] | None = None) -> dict[str, Path]:
    """Build the FMUs (default: both) into out_dir; return {name: path of name.fmu}.

    Raises BuildError with the builder's output if pythonfmu fails."""
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    names = list(FMUS) if names is None else list(names)
    for name in names:
        if name not in FMUS:
            raise BuildError(f"unknown FMU {name!r} (known: {', '.join(FMUS)})")
    for name in names:   # partial FMUs of killed builds
        tempdirs.remove_dead(out, f".{name}.fmu-")
    tag = f"{tempdirs.owner_tag()}-{threading.get_ident()}"
    partial = {name: out / f".{name}.fmu-{tag}.fmu" for name in names}   # .fmu: a file
    tmp = None
    try:
        tempdirs.clean_temp_leftovers()
        tmp = tempdirs.make_dir(tempfile.gettempdir(), "modalcat-build-")
        jobs = []
        for name in names:
            package, slave = FMUS[name]
            script, pkg = _stage(name, package, slave, tmp / name)
            jobs.append({"script": str(script), "dest": str(partial[name]),
                         "package": str(pkg), "options": BUILD_OPTIONS})
        env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
        proc = subprocess.run([sys.executable, "-c", _BUILD_SCRIPT, json.dumps(jobs)],
                              cwd=tmp, env=env, capture_output=True, text=True)
        if proc.returncode != 0:
            tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-15:])
            raise BuildError(f"pythonfmu failed to build {', '.join(names)}:\n{tail}")
        cc = _loader_compiler()
        if cc is None and sys.platform.startswith("linux"):
            print("modalcat: note: no C compiler (cc, gcc, clang; or set CC): the FMUs are built "
                  "without the native loader, so a non-Python host must preload libpython and "
                  "set PYTHONHOME and PYTHONPATH (docs/fmu_host.md)", file=sys.stderr)
        loader = None if cc is None else _compile_loader(cc, tmp / "loader.so")
        result = {}
        for name in names:
            if not partial[name].is_file():
                raise BuildError(f"pythonfmu did not write {partial[name]}")
            _finish(partial[name], name, loader)
            result[name] = out / f"{name}.fmu"
            os.chmod(partial[name], tempdirs.file_mode())
            os.replace(partial[name], result[name])   # readers never see a half-written FMU
        return result
    finally:
        for path in partial.values():
            path.unlink(missing_ok=True)
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def default_cache_dir() -> Path:
    """~/.cache/modalcat/fmus (or $XDG_CACHE_HOME/modalcat/fmus)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "modalcat" / "fmus"


KEEP_BUILDS = 3   # cached builds kept (most recently used first)


def _prune(base: Path, keep: int = KEEP_BUILDS) -> list[Path]:
    """Remove the cached builds under base but the ``keep`` most recently used (directory
    mtime); only directories named like a source hash and holding nothing but FMUs. Returns
    the removed directories."""
    builds = []
    for d in base.iterdir():
        if (len(d.name) == 20 and all(c in "0123456789abcdef" for c in d.name) and d.is_dir()
                and all(f.suffix == ".fmu" for f in d.iterdir())):
            builds.append((d.stat().st_mtime, d))
    removed = [d for _, d in sorted(builds, reverse=True)[keep:]]
    for d in removed:
        shutil.rmtree(d, ignore_errors=True)
    return removed


def cached_fmus(cache_dir: str | os.PathLike | None = None) -> dict[str, Path]:
    """Both FMUs from cache_dir/<source_hash()> (default base: default_cache_dir()), built on
    first use.  Safe against concurrent callers: the build goes to a temporary sibling directory
    that is renamed into place in one step; a caller that loses the race uses the winner's."""
    base = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    final = base / source_hash()
    wanted = {name: final / f"{name}.fmu" for name in FMUS}
    tempdirs.remove_dead(base, ".build-")           # builds of killed runs
    if all(p.is_file() for p in wanted.values()):
        try:
            os.utime(final)             # most recently used: kept by _prune
        except OSError:
            pass                        # a read-only cache still serves its FMUs
        return wanted
    try:
        base.mkdir(parents=True, exist_ok=True)
        tmp = tempdirs.make_dir(base, ".build-")
    except OSError as exc:
        return _uncached_fmus(base, exc)
    try:
        build_fmus(tmp)
        if final.exists() and not all(p.is_file() for p in wanted.values()):
            shutil.rmtree(final, ignore_errors=True)  # incomplete (damaged by hand): replace it
        try:
            os.replace(tmp, final)
        except OSError:
            if not all(p.is_file() for p in wanted.values()):
                raise  # not a lost race: a real failure
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    _prune(base)
    return wanted


def _uncached_fmus(base: Path, exc: OSError) -> dict[str, Path]:
    """Both FMUs built into a temporary directory of this process (removed at exit), when the
    cache cannot be written; one note on stderr.  Raises InputError if $TMPDIR fails too."""
    print(f"modalcat: note: FMU cache {base} not writable ({exc.strerror or exc}); building "
          "into a temporary directory (set XDG_CACHE_HOME to a writable directory to keep "
          "the build)", file=sys.stderr)
    try:
        tmp = tempdirs.make_dir(tempfile.gettempdir(), "modalcat-build-")
    except OSError as exc2:
        raise InputError.at(tempfile.gettempdir(), reason="cannot build the FMUs: neither the "
                            f"cache {base} nor this temporary directory is writable "
                            f"({exc2.strerror or exc2})") from None
    atexit.register(shutil.rmtree, tmp, True)
    return build_fmus(tmp / source_hash())


if __name__ == "__main__":  # python -m cosim.fmus.build [OUT_DIR]
    for _name, _path in build_fmus(sys.argv[1] if len(sys.argv) > 1 else ".").items():
        print(_path)
