"""The exception hierarchy of cosim/errors.py: what the CLI ends with exit status 2 and 1."""
from __future__ import annotations

from cosim.cli import BAD_INPUT
from cosim.engine.fmu_slave import FmuError
from cosim.errors import InputError, OperationError
from cosim.fmus.build import BuildError
from fmu_catenary import CatenaryInputError, ResourceError
from fmu_pantograph import PantographInputError


def test_every_bad_input_error_is_caught_as_bad_input():
    """Bad input of every layer (exit 2) is a ValueError the CLI's BAD_INPUT catches, and a
    failed operation (exit 1) is not."""
    for cls in (InputError, CatenaryInputError, ResourceError, PantographInputError):
        assert issubclass(cls, ValueError) and issubclass(cls, BAD_INPUT), cls
    for cls in (FmuError, BuildError):
        assert issubclass(cls, OperationError) and issubclass(cls, RuntimeError), cls
        assert not issubclass(cls, BAD_INPUT), cls
