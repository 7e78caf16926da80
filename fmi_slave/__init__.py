"""FMI 2.0 slave plumbing shared by the two FMUs (pythonfmu): error reporting, unit checks,
state handling.  The physics cores (fmu_catenary, fmu_pantograph) never import it; only their
slave modules do, through the package's ``fmi_support`` shim, which `modalcat build` replaces
by a copy of ``fmi_slave/fmi_support.py`` inside each FMU (two FMUs share no module)."""
