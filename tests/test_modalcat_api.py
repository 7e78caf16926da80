"""The public Python API (modalcat/api.py): the shipped example runs and gives the figures of
``modalcat run`` bit for bit; ``evaluate`` gives the figures of a force known in closed form."""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

import modalcat
from conftest import ROOT


def _env():
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


def test_example_at_300_kmh_equals_modalcat_run_of_the_300_kmh_file(tmp_path):
    """examples/python_api.py changes the 250 km/h file's speed to 300 km/h (set=): that is the
    300 km/h file, so its figures and verdict equal `modalcat run` of that file bit for bit; the
    mean is the static uplift force less the frame spring term (120 N - 50 N/m x ~0.08 m)."""
    ex = subprocess.run([sys.executable, str(ROOT / "examples" / "python_api.py"), str(tmp_path / "api")],
                        capture_output=True, text=True, timeout=600, env=_env(), cwd=tmp_path)
    assert ex.returncode == 0, ex.stderr
    cli = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "--no-plot", "--out",
                          str(tmp_path / "cli"), str(ROOT / "scenarios" / "en50318_2002_300.toml")],
                         capture_output=True, text=True, timeout=600, env=_env(), cwd=tmp_path)
    assert cli.returncode == 0, cli.stderr
    api, ref = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("api", "cli"))
    assert api["pantographs"] == ref["pantographs"] and api["acceptance"] == ref["acceptance"]
    assert api["acceptance"]["speed_kmh"] == 300 and api["acceptance"]["passed"]
    assert 114.0 < api["pantographs"][0]["mean_N"] < 118.5
    assert (tmp_path / "api" / "report.png").stat().st_size > 10_000


def test_evaluate_a_force_known_in_closed_form():
    """F = 100 + 10 sin(2 pi 2 t) N at 250 km/h over whole periods: mean 100 N, sigma 10/sqrt(2)
    (the 20 Hz order-4 low-pass, applied forward and back, passes 2 Hz by 1 - 1e-8), extremes
    100 +- 10 N, no loss of contact; a constant 45 mm uplift. Against EN 50318 at 250 km/h the
    mean (110-120 N) and so the verdict fail."""
    dt, v = 1e-3, 250 / 3.6
    t = np.arange(0.0, 8.0 + dt / 2, dt)
    x = v * t
    F = 100.0 + 10.0 * np.sin(2 * math.pi * 2.0 * t)
    start = v * 3.0                        # a window of 2 s: four whole periods
    got = modalcat.evaluate(t, x, F, uplift_m=np.full_like(t, 0.045), standard="EN 50318:2002",
                            speed_kmh=250, start_m=start, end_m=start + 2 * v)
    f = got.figures[0]
    assert f["mean_N"] == pytest.approx(100.0, abs=1e-3)
    assert f["std_N"] == pytest.approx(10 / math.sqrt(2), rel=1e-4)
    assert f["stat_max_N"] == pytest.approx(100 + 30 / math.sqrt(2), rel=1e-5)
    assert f["max_N"] == pytest.approx(110.0, abs=1e-3) and f["min_N"] == pytest.approx(90.0, abs=1e-3)
    assert f["loss_of_contact_pct"] == 0.0 and f["uplift_max_mm"] == pytest.approx(45.0)
    rows = {r["figure"]: r["passed"] for r in got.acceptance["rows"]}
    assert got.passed is False and rows["mean_N"] is False and rows["uplift_max_mm"] is True
    assert "mean contact force" in got.table()
    bare = modalcat.evaluate(t, x, F, start_m=start, end_m=start + 2 * v)    # no uplift, no standard
    assert bare.acceptance is None and bare.figures[0]["uplift_max_mm"] is None
    assert bare.figures[0]["std_N"] == f["std_N"]


@pytest.mark.parametrize("kwargs,words", [
    ({"speed_kmh": 280, "standard": "EN 50318:2002"}, ["280", "250"]),
    ({"standard": "EN 50318:2002"}, ["speed_kmh"]),
    ({"standard": "no such standard", "speed_kmh": 250}, ["no such standard"]),
])
def test_evaluate_refuses_what_it_cannot_assess(kwargs, words):
    t = np.arange(0.0, 8.0, 1e-3)
    with pytest.raises(ValueError) as err:
        modalcat.evaluate(t, 69.4 * t, np.full_like(t, 100.0), uplift_m=np.zeros_like(t), **kwargs)
    assert all(w in str(err.value) for w in words), str(err.value)


def test_run_refuses_a_bad_key_before_any_work():
    with pytest.raises(modalcat.InputError) as err:
        modalcat.run(ROOT / "scenarios" / "en50318_2002_250.toml", set={"simulation.speed": 300})
    assert "en50318_2002_250.toml" in str(err.value) and "simulation.speed" in str(err.value)


def test_run_prints_what_the_api_returns(tmp_path):
    """`modalcat run` and modalcat.run of one (short) scenario: the same figures bit for bit,
    the same table text; plot() is the report sheet (three panels per pantograph)."""
    from conftest import scenario_toml, short_catenary_dict, write_toml
    write_toml(tmp_path / "cat.toml", short_catenary_dict(3))
    path = tmp_path / "s.toml"
    path.write_text(scenario_toml(output_dir=str(tmp_path / "OUT")))
    cli = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(path), "--monolithic",
                          "--no-plot"], capture_output=True, text=True, timeout=600, env=_env(),
                         cwd=tmp_path)
    assert cli.returncode == 0, cli.stderr
    result = modalcat.run(path, monolithic=True)
    metrics = json.loads((tmp_path / "OUT" / "metrics.json").read_text())
    assert result.figures == metrics["pantographs"] and result.acceptance is None
    assert result.summary().splitlines()[:-1] == cli.stdout.splitlines()[:-1]   # the last: wall time
    assert result.F.shape == result.x.shape == (metrics["run"]["macro_steps"] + 1, 1)
    fig = result.plot()
    assert type(fig).__name__ == "Figure" and len(fig.axes) >= 3
