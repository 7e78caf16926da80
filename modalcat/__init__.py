"""ModalCat: pantograph-catenary dynamics as FMI 2.0 co-simulation FMUs, with an EN 50318 master.

The public Python API (docs/API.md)::

    import modalcat
    result = modalcat.run("scenarios/en50318_2002_250.toml", set={"simulation.speed_kmh": 300})
    result.figures[0]["std_N"], result.passed      # figures per pantograph [N, mm, %], verdict
    result.t, result.x, result.F                   # series: time [s], position [m], force [N]
    result.plot()                                  # the report sheet, a matplotlib Figure
    result.write("results/mine")                   # metrics.json, timeseries.csv, report.png
    modalcat.evaluate(t, x, F, uplift_m=u, standard="EN 50318:2002", speed_kmh=250)

``modalcat run`` (the command) goes through the same functions.
"""
from cosim.errors import InputError
from modalcat.api import Assessment, Result, evaluate, run

__all__ = ["run", "evaluate", "Result", "Assessment", "InputError", "__version__", "version"]


def version() -> str:
    """``"0.3.0"``: the installed distribution's version ("unknown" when not installed)."""
    import importlib.metadata
    try:
        return importlib.metadata.version("modalcat")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


__version__ = version()
