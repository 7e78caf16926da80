"""EN 50318:2002 validation of the monolithic reference against the seed's Table 3 ranges.

CatAna itself lands 14 of 16 figures inside; we require at least 14, with mean, sigma,
statistical maximum, uplift at the support and loss of contact inside at both speeds.
"""
import dataclasses

import pytest

from cosim.assess.evaluate import evaluate
from cosim.inputs.scenario import load_scenario
from fmu_catenary import catenary_from_dict

from conftest import ROOT, en50318_dict

REQUIRED = {"mean_N", "std_N", "stat_max_N", "uplift_max_mm", "loss_of_contact_pct"}


def scenario(speed, **sim):
    sc = load_scenario(ROOT / "scenarios" / f"en50318_2002_{speed}.toml")
    return dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, **sim)) if sim else sc


@pytest.fixture(scope="module")
def en_results(en_monolithic):
    return en_monolithic


def test_en50318_acceptance_at_250_and_300_kmh(en_results):
    inside = 0
    for speed, (figures, acceptance) in en_results.items():
        rows = {r["figure"]: r for r in acceptance["rows"]}
        for key in REQUIRED:
            assert rows[key]["passed"], (speed, rows[key])
        inside += sum(r["passed"] for r in acceptance["rows"])
    assert inside >= 14


def test_mean_force_is_the_static_uplift_minus_the_frame_spring(en_results):
    # 2-stage pantograph: mean contact force = F_static - k2 * mean(y2) ~ 120 - 50 * 0.05 m
    for figures, _ in en_results.values():
        assert 114.0 < figures[0]["mean_N"] < 118.5


def run_with(speed, overrides, **sim):
    """Monolithic run of the EN case with catenary overrides {(table, key): value}."""
    import cosim.run.monolithic as mono
    d = en50318_dict()
    for (table, key), value in overrides.items():
        if value is None:
            d[table].pop(key, None)
        else:
            d[table][key] = value
    cat = catenary_from_dict(d, "sensitivity")
    sc = scenario(speed, **sim)
    original = mono.load_description
    mono.load_description = lambda _path: cat
    try:
        return evaluate(mono.run_monolithic(sc), sc)[0][0]
    finally:
        mono.load_description = original


@pytest.fixture(scope="module")
def base_2ms():
    return run_with(250, {}, macro_step_s=2e-3)


def test_time_step_convergence_of_the_reference(base_2ms, en_results):
    # exact modal integration: 2 ms gives the 0.5 ms figures within 0.5 %
    fine = en_results[250][0][0]
    for key in ("mean_N", "std_N", "max_N", "min_N"):
        assert base_2ms[key] == pytest.approx(fine[key], rel=5e-3)


def test_sensitivity_to_the_chosen_values(base_2ms):
    """Values the seed does not give (docs/architecture.md §3): how much the 250 km/h figures move."""
    # dropper compression limit: the static Euler load of a stranded dropper (EI ~0.5 N m^2)
    # slackens droppers near the pantograph, which caps the force peaks
    euler = run_with(250, {("droppers", "bending_stiffness_Nm2"): 0.5}, macro_step_s=2e-3)
    assert euler["max_N"] < base_2ms["max_N"] - 10.0
    assert euler["mean_N"] == pytest.approx(base_2ms["mean_N"], abs=0.5)
    # wire damping (Rayleigh beta 1e-4 s chosen): undamped changes sigma by less than 3 %
    undamped = run_with(250, {("contact_wire", "damping_beta_s"): 0.0,
                              ("messenger", "damping_beta_s"): 0.0}, macro_step_s=2e-3)
    assert undamped["std_N"] == pytest.approx(base_2ms["std_N"], rel=0.03)
    # registration arm: Eq. 14 (800 N/m) instead of Table 2's 340 N/m -> stiffer support,
    # less uplift, more force variation
    eq14 = run_with(250, {("registration_arms", "stiffness_N_per_m"): None}, macro_step_s=2e-3)
    assert eq14["uplift_max_mm"] < base_2ms["uplift_max_mm"]
    assert eq14["std_N"] > base_2ms["std_N"]
    # dropper layout: Table 2 prints 10.5 17 ... 49.5 55 (8 of 9). docs/architecture.md reads 4 ... 56; the
    # printed 55 and symmetry about mid-span read 5 ... 55 (10 m without droppers around each
    # support instead of 8 m): a softer support, more uplift and a shallower minimum after it
    alt = run_with(250, {("droppers", "positions_m"): [5.0, 10.5, 17.0, 23.5, 30.0, 36.5, 43.0,
                                                       49.5, 55.0]}, macro_step_s=2e-3)
    assert alt["uplift_max_mm"] > base_2ms["uplift_max_mm"] + 3.0
    assert alt["min_N"] > base_2ms["min_N"] + 4.0
    assert alt["std_N"] > base_2ms["std_N"]
