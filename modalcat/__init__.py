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
from cosim.version import installed_version as version
from modalcat.api import Assessment, Result, evaluate, run

__all__ = ["run", "evaluate", "Result", "Assessment", "InputError", "version", "__version__"]

#: the installed version, e.g. "0.3.0"
__version__ = version()
