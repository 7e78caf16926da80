"""The FMUs' variable contract: value references, causality, variability, units, descriptions.

The slaves register their variables from the tables of fmu_catenary/contract.py and
fmu_pantograph/contract.py, so a variable's value reference is its row in the table. Masters and
SSP files written for one build address variables by these references: they are pinned against
the FMUs of commit dc35a39 (before the tables), and new variables may only be appended.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest
from fmpy import read_model_description

from cosim.fmus.build import cached_fmus
from fmi_slave.fmi_support import F_MAX_N
from fmu_catenary import contract as cat_c
from fmu_pantograph import contract as lp_c

# Produced once with fmpy.read_model_description from the FMUs of commit dc35a39, built in a
# checkout of it with `PYTHONPATH=$PWD python -m cosim.build DIR` (its "how" key says the same):
# one row per variable in modelDescription order, [valueReference, name, causality, variability,
# initial, type, unit, start, description].
EXPECTED = json.loads((Path(__file__).parent / "data" / "fmu_variables_dc35a39.json").read_text())
CONTRACTS = {"ModalCatenary": cat_c, "LumpedPantograph": lp_c}


def _rows(fmu_path) -> list[list]:
    """The EXPECTED-style rows of a built FMU's model variables."""
    md = read_model_description(str(fmu_path))
    return [[v.valueReference, v.name, v.causality, v.variability, v.initial, v.type, v.unit,
             v.start, v.description] for v in md.modelVariables]


def _start_text(vtype: str, start) -> str:
    """A table start value as fmpy reads the modelDescription's start attribute."""
    if vtype == "Boolean":
        return "true" if start else "false"
    return start if vtype == "String" else f"{start:.16g}"


@pytest.fixture(scope="module")
def built():
    return {name: _rows(path) for name, path in cached_fmus().items()}


@pytest.mark.parametrize("model", sorted(CONTRACTS))
def test_value_references_are_those_of_dc35a39(built, model):
    """Every variable of the dc35a39 FMU keeps its value reference, causality, variability,
    initial, type, unit, start and description; variables are only appended."""
    rows = built[model]
    assert len(rows) >= len(EXPECTED[model])
    assert rows[:len(EXPECTED[model])] == EXPECTED[model]
    assert [r[0] for r in rows] == list(range(len(rows)))


@pytest.mark.parametrize("model", sorted(CONTRACTS))
def test_value_reference_is_the_row_of_the_contract_table(built, model):
    """The built FMU holds exactly the contract table's variables, the value reference of each
    being its row index, with the table's causality, variability, type, unit, start and
    description (its unit in brackets at the end)."""
    table = CONTRACTS[model].variables(F_MAX_N)
    rows = built[model]
    assert [r[1] for r in rows] == [t[0] for t in table]
    for (vr, name, causality, variability, _init, vtype, unit, start, description), t in zip(
            rows, table):
        t_name, t_causality, t_variability, t_type, t_unit, t_start, t_description = t
        assert (causality, variability, vtype) == (t_causality, t_variability, t_type), name
        assert description == f"{t_description} [{t_unit}]", name
        assert unit == (t_unit if vtype == "Real" else None), name
        if t_start is not None:
            assert start == _start_text(vtype, t_start), name


def test_both_fmus_default_to_one_contact_stiffness():
    """The catenary-side and the pantograph-side penalty contact start from the same k_c."""
    assert cat_c.DEFAULT_CONTACT_STIFFNESS == lp_c.DEFAULT_CONTACT_STIFFNESS == 50e3
