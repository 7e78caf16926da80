"""Dotted-key overrides of a scenario (cosim/inputs/overrides.py), shared by `--set`,
`modalcat.run(set=)` and studies."""
import pytest

from cosim.inputs.overrides import overridden, parse_assignment
from fmu_catenary import load_catenary

from conftest import ROOT

EN250 = ROOT / "scenarios" / "en50318_2002_250.toml"


@pytest.mark.parametrize("text,expect", [
    ("simulation.speed_kmh=300", ("simulation.speed_kmh", 300)),
    ("simulation.macro_step_s = 5e-4", ("simulation.macro_step_s", 5e-4)),
    ("simulation.master=gauss-seidel", ("simulation.master", "gauss-seidel")),   # bare string
    ('acceptance.standard="TSI ENE AC"', ("acceptance.standard", "TSI ENE AC")),
    ("pantograph.1.params.F_static=110", ("pantograph.1.params.F_static", 110)),
    ("x=[1, 2]", ("x", [1, 2])),
])
def test_values_are_read_as_toml(text, expect):
    assert parse_assignment(text) == expect


def test_an_overridden_scenario_keeps_its_file_and_its_catenary_file_lives_in_the_block():
    sets = {"simulation.speed_kmh": 300, "pantograph.params.F_static": 110.0,
            "catenary.contact_wire.tension_N": 22e3}
    with overridden(EN250, sets) as sc:
        assert sc.path == EN250 and sc.output.dir == "results/en50318_2002_250"
        assert sc.simulation.speed_kmh == 300 and sc.pantographs[0].params["F_static"] == 110.0
        assert load_catenary(sc.catenary_file).contact_wire.tension_N == 22e3
        catenary_file = sc.catenary_file
    assert not (ROOT / catenary_file).exists()
    with overridden(EN250, {}) as sc:
        assert sc.catenary_file is None             # no change: the file as it is

