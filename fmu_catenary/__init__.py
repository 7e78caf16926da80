"""Modal catenary core: analytic tensioned-beam modes, droppers, arms, dead loads (no FMI)."""
from .description import BUILTIN_CATENARY, Catenary, CatenaryInputError, catenary_from_dict, load_catenary
from .resources import ResourceError
from .model import CatenaryModel

__all__ = ["BUILTIN_CATENARY", "Catenary", "CatenaryInputError", "CatenaryModel", "ResourceError",
           "catenary_from_dict", "load_catenary"]
