"""The compiled kernel of the catenary step: the extension module ``fmu_catenary_kernel``
that ``pip install .`` builds from kernel.c beside this file (setup.py), or None.

None (the numpy code steps: the same results, within 1e-12 in the tests) when the module is
missing (no C compiler at install), of another API, or built from another kernel.c than the
one beside this file (a changed source not rebuilt: ``pip install .`` again): a stale build is
never used. Where this package has no kernel.c (the FMU's copy of it), the API decides alone."""
from __future__ import annotations

import hashlib
from pathlib import Path

API = 2


def stale(mod, src: Path) -> str | None:
    """None if the kernel module ``mod`` is of this API and built from the file ``src`` (not
    checked where there is no such file), else why it is not."""
    if getattr(mod, "API", None) != API:
        return f"API {getattr(mod, 'API', None)!r}, this code needs {API}"
    if src.is_file() and hashlib.sha256(src.read_bytes()).hexdigest() != getattr(mod, "SOURCE_SHA256", ""):
        return f"built from another {src.name} (reinstall: pip install .)"
    return None


def _load():
    try:
        import fmu_catenary_kernel as mod
    except ImportError:
        return None, "not built (no C compiler at install?)"
    why = stale(mod, Path(__file__).with_name("kernel.c"))
    return (None, why) if why else (mod, "compiled")


KERNEL, STATUS = _load()
