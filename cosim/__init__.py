"""ModalCat co-simulation master (FMUs through fmpy only), by concern, lowest floor first --
nothing imports upward, and there is no cycle:

- ``errors``   InputError: bad input named by file, key and value (exit 2)
- ``version``  the installed version of ModalCat
- ``process``  temporary directories, atomic files, signals, the process exit guard
- ``assess``   EN 50318 figures, standards and criteria sets (data), evaluation, text tables
- ``fmus``     building ModalCatenary.fmu / LumpedPantograph.fmu, their variable tables
- ``inputs``   scenario files (the TOML reader of the master), dotted-key overrides, the TOML writer
- ``engine``   the step engine: Master, computed inputs, observers, the fmpy slave wrapper
- ``system``   a scenario's components and their wiring, contact law, joint static start
- ``run``      checks before a run, the co-simulation and the monolithic reference runs
- ``output``   results directory (metrics.json, timeseries.csv, report.png), plots, progress
- ``ssp``      SSP export of a scenario's system, and runners of a package in other masters
- ``study``    study files (variants of a scenario) and their run on Dask
- ``cli``      the ``modalcat`` command, through the public API (the ``modalcat`` package, which
               sits above every other floor)
"""
