"""fmu_catenary.fmi_support under this package's name, for the source tree and an installed
modalcat. `modalcat build` replaces this file in LumpedPantograph.fmu by a copy of
fmu_catenary/fmi_support.py, so the FMU carries the code and needs no fmu_catenary."""
from fmu_catenary.fmi_support import *  # noqa: F401,F403
from fmu_catenary.fmi_support import (EXIT_HOOKED, F_MAX_N, STEP_MAX_S, STEP_MIN_S,  # noqa: F401
                                      HostError, SlaveSupport, check_value, describe, entry,
                                      hook_exit)
