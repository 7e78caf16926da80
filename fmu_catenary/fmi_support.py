"""fmi_slave.fmi_support under this package's name, for the source tree and an installed
modalcat. `modalcat build` replaces this file in ModalCatenary.fmu by a copy of
fmi_slave/fmi_support.py, so the FMU carries the code and needs no fmi_slave."""
from fmi_slave.fmi_support import *  # noqa: F401,F403
from fmi_slave.fmi_support import (EXIT_HOOKED, F_MAX_N, INITIALIZATION, STEP_MAX_S,  # noqa: F401
                                   STEP_MIN_S, HostError, SlaveSupport, check_value, describe,
                                   entry, hook_exit)
