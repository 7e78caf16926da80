"""The installed version of ModalCat (the distribution's metadata; pyproject.toml sets it)."""
from __future__ import annotations

import importlib.metadata

__all__ = ["installed_version"]


def installed_version() -> str:
    """``"0.3.0"``: the version of the installed distribution "modalcat", "unknown" when the
    sources run without being installed."""
    try:
        return importlib.metadata.version("modalcat")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"
