"""What the FMUs' native loader needs to start this Python in a host that has none.

Printed as ``key=value`` lines: ``executable``, ``version``, ``libpython`` (the shared library),
``home`` (``sys.base_prefix``) and ``path`` (the folders holding numpy and scipy: the site
folders, and the folder of each where it lies elsewhere), or ``error=...`` when this Python cannot
serve.  ``modalcat build`` stores the lines of the building Python as
``resources/modalcat_python.txt``; the FMU carries this file as
``resources/modalcat-python-probe.py`` and its loader runs it with the python executable that
``MODALCAT_PYTHON`` names (docs/fmu_host.md).  Standard library only: it must run in any Python.
"""
import importlib.util
import os
import site
import sys
import sysconfig

MIN_VERSION = (3, 11)
NEEDED = ("numpy", "scipy")      # the loader checks that these are in `path`
OPTIONAL = ("threadpoolctl",)


def _folder_of(name: str, imports: bool) -> str | None:
    """The sys.path entry that holds module *name* (None if it cannot be found/imported)."""
    if imports:
        try:
            file = __import__(name).__file__
        except ImportError:
            return None
    else:
        spec = importlib.util.find_spec(name)
        file = spec.origin if spec is not None else None
    if not file:
        return None
    file = os.path.abspath(file)
    return os.path.dirname(os.path.dirname(file) if file.endswith("__init__.py") else file)


def settings(imports: bool = True) -> dict:
    """The loader's settings for this interpreter; raises RuntimeError saying why it cannot
    serve.  *imports*: import numpy and scipy to prove they work (else only locate them)."""
    if sys.implementation.name != "cpython" or sys.version_info < MIN_VERSION:
        raise RuntimeError(f"{sys.executable} is {sys.implementation.name} "
                           f"{sys.version.split()[0]}; a CPython "
                           f"{'.'.join(map(str, MIN_VERSION))} or newer is needed")
    libdir, soname = sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME")
    lib = os.path.join(libdir or "", soname or "")
    if not sysconfig.get_config_var("Py_ENABLE_SHARED") or not os.path.isfile(lib):
        raise RuntimeError(f"{sys.executable} has no shared libpython (built without "
                           f"--enable-shared; looked for {lib})")
    dirs = list(site.getsitepackages())
    if site.ENABLE_USER_SITE:
        dirs.append(site.getusersitepackages())
    for name in NEEDED + OPTIONAL:
        folder = _folder_of(name, imports)
        if folder is None and name in NEEDED:
            raise RuntimeError(f"{sys.executable} cannot import {name}")
        if folder is not None:
            dirs.append(folder)       # a no-op for the site folders; else e.g. PYTHONPATH's
    return {"executable": sys.executable, "version": "%d.%d" % sys.version_info[:2],
            "libpython": os.path.realpath(lib), "home": sys.base_prefix,
            "path": os.pathsep.join(d for d in dict.fromkeys(dirs) if os.path.isdir(d))}


def record(imports: bool = True) -> str:
    """The ``key=value`` text (``error=...`` if this Python cannot serve)."""
    try:
        values = settings(imports)
    except RuntimeError as exc:
        values = {"executable": sys.executable, "error": str(exc)}
    return "".join(f"{key}={str(value).replace(chr(10), ' ')}\n" for key, value in values.items())


if __name__ == "__main__":
    sys.stdout.write(record())
