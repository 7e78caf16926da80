"""SSP 1.0 export of a scenario's system, and runners of a package in libcosim or fmpy."""
