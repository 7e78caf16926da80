"""EN 50318:2002 through the FMUs (fmpy master) against the monolithic reference."""
import json
import subprocess
import sys

import pytest

from cosim.run.cosimulation import run_scenario_cosim
from cosim.run.checks import check_scenario
from cosim.assess.evaluate import evaluate

from conftest import en_scenario


@pytest.fixture(scope="module")
def cosim_results():
    out = {}
    for speed in (250, 300):
        sc = en_scenario(speed)
        cat = check_scenario(sc)
        out[speed] = evaluate(run_scenario_cosim(sc, support_x=cat.support_x, dropper_x=cat.dropper_x), sc)
    return out


@pytest.mark.parametrize("speed", [250, 300])
def test_cosim_matches_the_monolithic_reference(cosim_results, en_monolithic, speed):
    (cf,), cacc = cosim_results[speed]
    (mf,), macc = en_monolithic[speed]
    assert cf["std_N"] == pytest.approx(mf["std_N"], rel=0.01)
    assert cf["mean_N"] == pytest.approx(mf["mean_N"], rel=0.002)
    assert cf["uplift_max_mm"] == pytest.approx(mf["uplift_max_mm"], rel=0.01)
    assert [r["passed"] for r in cacc["rows"]] == [r["passed"] for r in macc["rows"]]


def test_cosim_acceptance(cosim_results):
    inside = sum(r["passed"] for _, acc in cosim_results.values() for r in acc["rows"])
    assert inside >= 14


def test_cli_bad_mapping_exits_2_without_output(tmp_path):
    """A third-party FMU mapped to a variable it does not have: one line, exit 2, no output."""
    sc = tmp_path / "s.toml"
    from cosim.fmus.build import cached_fmus
    fmu = cached_fmus()["LumpedPantograph"]
    sc.write_text(f"""[simulation]
speed_kmh = 250.0
[[pantograph]]
fmu = "{fmu}"
[pantograph.mapping]
mode = "force_in"
force = "no_such_force"
displacement = "y_head"
[output]
dir = "{tmp_path / 'out'}"
""")
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(sc)], capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 2, r.stderr
    line, = r.stderr.strip().splitlines()
    assert "s.toml" in line and "no_such_force" in line
    assert not (tmp_path / "out").exists()


def test_two_pantograph_scenario_runs(tmp_path):
    from conftest import ROOT
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "run",
                        str(ROOT / "scenarios" / "two_pantographs_250.toml"), "--out", str(tmp_path / "o"),
                        "--no-plot"], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    lead, trail = m["pantographs"]
    # both pantographs press the wire with the same static force; the trailing one runs in the
    # wake of the leading one
    assert lead["mean_N"] == pytest.approx(trail["mean_N"], rel=0.03)
    assert lead["loss_of_contact_pct"] == 0.0
