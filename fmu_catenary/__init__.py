"""Modal catenary core: analytic tensioned-beam modes, droppers, arms, dead loads (no FMI)."""
from .description import BUILTIN_CATENARY, Catenary, CatenaryInputError, catenary_from_dict, load_catenary
from .model import CatenaryModel

__all__ = ["BUILTIN_CATENARY", "Catenary", "CatenaryInputError", "CatenaryModel",
           "catenary_from_dict", "load_catenary"]
