"""Lumped-mass pantograph core (numpy only, no FMI): parameters, TOML loader, Newmark stepper."""
from .model import (BUILTIN_PANTOGRAPH, LumpedPantograph, PantographInputError, PantographParams,
                    load_pantograph)

__all__ = ["PantographParams", "LumpedPantograph", "load_pantograph", "PantographInputError",
           "BUILTIN_PANTOGRAPH"]
