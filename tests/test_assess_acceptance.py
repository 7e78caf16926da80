"""One acceptance route for every standard (cosim.assess.criteria / standards, data files), the
documented expected deviation, ``modalcat run --strict`` and ``modalcat evaluate``.

The acceptance tests per standard assess recorded series (the timeseries.csv of the shipped
EN 50318:2002 scenarios run through the FMUs) with ``modalcat evaluate`` and check the result
against figures recomputed here with plain numpy/scipy from the CSV, and against limits typed
here from their sources (seed Table 3; the TSI ENE formulas).
"""
import contextlib
import io
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import signal

from conftest import ROOT, scenario_toml, short_catenary_dict, write_toml
from cosim.assess.standards import acceptance_rows, evaluate_acceptance, strict_failure
from cosim.assess.figures import FIGURES
from cosim.assess.tables import format_table

TABLE_3 = {250: {"mean_N": (110, 120), "std_N": (26, 31), "stat_max_N": (190, 210),
                 "stat_min_N": (20, 40), "max_N": (175, 210), "min_N": (50, 70),
                 "uplift_max_mm": (40, 55), "loss_of_contact_pct": (0, 0)},
           300: {"mean_N": (110, 120), "std_N": (32, 40), "stat_max_N": (210, 230),
                 "stat_min_N": (-5, 20), "max_N": (190, 225), "min_N": (30, 55),
                 "uplift_max_mm": (55, 65), "loss_of_contact_pct": (0, 0)}}

FIGS_250 = {"name": "P1", "mean_N": 115.96, "std_N": 30.34, "stat_max_N": 206.97,
            "stat_min_N": 24.94, "max_N": 194.56, "min_N": 40.04, "uplift_max_mm": 45.12,
            "loss_of_contact_pct": 0.0}


def modalcat(*args):
    """``modalcat ARGS`` in this process: (returncode, stdout, stderr)."""
    from cosim.cli import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(list(args))
    return SimpleNamespace(returncode=rc, stdout=out.getvalue(), stderr=err.getvalue())


def independent_figures(csv_path, start_m=240.0, end_m=360.0, fc=20.0, open_ends=()):
    """The EN 50318 figures of P1 recomputed from the CSV with plain numpy/scipy. ``open_ends``:
    window ends (start_m, end_m) whose samples within 1e-9 m are left out (a position printed
    as exactly 240 in the CSV may have been 239.99999999999997 in the run, which left it out)."""
    d = np.genfromtxt(csv_path, delimiter=",", names=True)
    t, x, F = d["t_s"], d["x_1_m"], d["F_1_N"]
    sos = signal.butter(4, fc, fs=1.0 / (t[1] - t[0]), output="sos")
    inside = (x >= start_m) & (x <= end_m)
    for end in open_ends:
        inside &= np.abs(x - end) > 1e-9
    Ff = signal.sosfiltfilt(sos, F)[inside]
    m, s = Ff.mean(), Ff.std()
    return {"mean_N": m, "std_N": s, "stat_max_N": m + 3 * s, "stat_min_N": m - 3 * s,
            "max_N": Ff.max(), "min_N": Ff.min(), "uplift_max_mm": 1e3 * d["uplift_max_m"].max(),
            "loss_of_contact_pct": 100.0 * np.mean(F[inside] <= 0)}


@pytest.fixture(scope="session")
def recorded(tmp_path_factory):
    """{speed: (results dir, exit status)} of ``modalcat run --strict`` on the shipped EN 50318
    scenarios (through the FMUs, in this process)."""
    out = {}
    for speed in (250, 300):
        d = tmp_path_factory.mktemp(f"en{speed}") / "out"
        r = modalcat("run", str(ROOT / "scenarios" / f"en50318_2002_{speed}.toml"), "--out",
                     str(d), "--no-plot", "--strict")
        out[speed] = (d, r.returncode)
    return out


def evaluate_json(csv_path, *args):
    r = modalcat("evaluate", str(csv_path), "--json", *args)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


# ------------------------------------------------------------------ one acceptance test per standard

@pytest.mark.parametrize("speed", [250, 300])
def test_en50318_acceptance_of_a_recorded_series(recorded, speed):
    d, rc = recorded[speed]
    assert rc == 0            # --strict: 250 km/h misses only its documented deviation
    doc = evaluate_json(d / "timeseries.csv", "--standard", "EN 50318:2002")
    fig = doc["pantographs"][0]
    ref = independent_figures(d / "timeseries.csv")
    run = json.loads((d / "metrics.json").read_text())
    for key, value in ref.items():
        assert fig[key] == pytest.approx(value, rel=1e-9, abs=1e-9), key
    # the run's own figures: the same, but for a sample on a window end (docs/evaluation.md)
    same = [all(c[k] == pytest.approx(run["pantographs"][0][k], rel=1e-9, abs=1e-9) for k in c)
            for c in [independent_figures(d / "timeseries.csv", open_ends=ends)
                      for ends in ((), (240.0,), (360.0,), (240.0, 360.0))]]
    assert any(same)
    acc = doc["acceptance"]
    assert acc["speed_kmh"] == speed
    rows = {r["figure"]: r for r in acc["rows"]}
    assert {k: (r["low"], r["high"]) for k, r in rows.items()} == TABLE_3[speed]
    for key, (lo, hi) in TABLE_3[speed].items():
        assert rows[key]["passed"] is bool(lo <= ref[key] <= hi)
    missed = {k for k, r in rows.items() if not r["passed"]}
    if speed == 250:    # README "Results": only the actual minimum, 40.0 N, the expected miss
        assert missed == {"min_N"} and rows["min_N"]["expected_deviation"] is True
        assert "monolithic reference gives 40.00 N" in rows["min_N"]["deviation_reason"]
        assert acc["passed"] is False and acc["verdict"] == "expected deviations only"
    else:
        assert missed == set() and acc["verdict"] == "passed"
    assert not any(r["expected_deviation"] for k, r in rows.items() if k != "min_N")
    # metrics.json of the run carries the same acceptance, the contract keys first
    assert {"standard", "speed_kmh", "passed", "rows"} <= set(run["acceptance"])
    assert run["acceptance"]["verdict"] == acc["verdict"]
    assert [r["expected_deviation"] for r in run["acceptance"]["rows"]] == \
        [r["expected_deviation"] for r in acc["rows"]]


@pytest.mark.parametrize("standard,fm_max", [
    ("TSI ENE AC", lambda v: 0.00097 * v ** 2 + 70.0),      # AC, v > 200 km/h
    ("TSI ENE DC 3kV", lambda v: 0.00228 * v ** 2 + 90.0)])
def test_tsi_ene_acceptance_of_a_recorded_series(recorded, standard, fm_max):
    for speed in (250, 300):
        d, _ = recorded[speed]
        ref = independent_figures(d / "timeseries.csv")
        acc = evaluate_json(d / "timeseries.csv", "--standard", standard)["acceptance"]
        rows = {r["criterion"]: r for r in acc["rows"]}
        assert rows["mean_force_max"]["high"] == pytest.approx(fm_max(speed), rel=1e-12)
        assert rows["std_max"]["high"] == pytest.approx(0.3 * ref["mean_N"], rel=1e-9)
        assert rows["stat_min_positive"]["low"] == 0.0 and rows["stat_min_positive"]["strict_low"]
        assert rows["steady_arm_uplift"]["high"] == 60.0          # placeholder 120 mm / 2
        assert rows["steady_arm_uplift"]["placeholder"] is True
        assert rows["loss_of_contact"]["high"] == 0.2
        expect = {"mean_force_max": bool(ref["mean_N"] <= fm_max(speed)),
                  "std_max": ref["std_N"] <= 0.3 * ref["mean_N"],
                  "stat_min_positive": ref["stat_min_N"] > 0,
                  "steady_arm_uplift": ref["uplift_max_mm"] <= 60.0,
                  "loss_of_contact": ref["loss_of_contact_pct"] <= 0.2}
        assert {k: rows[k]["passed"] for k in expect} == expect
        assert acc["passed"] is all(expect.values())
        assert not any(r["expected_deviation"] for r in acc["rows"])


# ------------------------------------------------------------------ the data files

def test_en50318_ranges_are_data_and_hold_seed_table_3():
    from cosim.assess.criteria import DIRECTORY, find_set
    cset = find_set("EN 50318:2002")
    assert Path(cset.file) == DIRECTORY / "en50318_2002.toml"
    assert cset.kind == "ranges" and cset.speeds_kmh == (250.0, 300.0) and cset.n_pantographs == 1
    for speed, ranges in TABLE_3.items():
        rows = acceptance_rows(FIGS_250, "EN 50318:2002", speed)
        assert [r["figure"] for r in rows] == list(FIGURES)
        assert {r["figure"]: (r["low"], r["high"]) for r in rows} == ranges


# ------------------------------------------------------------------ the expected deviation

def test_expected_deviation_only_for_its_standard_speed_and_value():
    acc = evaluate_acceptance(FIGS_250, "EN 50318:2002", 250)
    row = next(r for r in acc["rows"] if r["figure"] == "min_N")
    assert row["passed"] is False and row["expected_deviation"] is True   # still outside
    assert acc["passed"] is False and not strict_failure(acc)
    text = format_table([FIGS_250], acc)
    assert "XFAIL" in text.splitlines()[8] and "passes --strict" in text
    # a different value of the same figure is a new miss, not the documented one
    acc = evaluate_acceptance(dict(FIGS_250, min_N=30.0), "EN 50318:2002", 250)
    assert strict_failure(acc) and "XFAIL" not in format_table([FIGS_250], acc)
    # with another miss beside it --strict fails too
    acc = evaluate_acceptance(dict(FIGS_250, std_N=31.5), "EN 50318:2002", 250)
    assert acc["verdict"] == "failed" and strict_failure(acc)
    # the deviation is documented at 250 km/h only: 40 N at 300 km/h is inside 30-55
    acc = evaluate_acceptance(dict(FIGS_250, min_N=25.0), "EN 50318:2002", 300)
    assert not any(r["expected_deviation"] for r in acc["rows"])


def test_placeholder_limit_is_marked_until_the_scenario_gives_the_value():
    acc = evaluate_acceptance([FIGS_250], "TSI ENE AC", 250)
    assert {r["criterion"] for r in acc["rows"] if r["placeholder"]} == {"steady_arm_uplift"}
    assert "[p]" in format_table([FIGS_250], acc)
    acc = evaluate_acceptance([FIGS_250], "TSI ENE AC", 250, {"steady_arm_free_space_mm": 100.0})
    assert not any(r["placeholder"] for r in acc["rows"])
    assert next(r for r in acc["rows"] if r["criterion"] == "steady_arm_uplift")["high"] == 50.0


# ------------------------------------------------------------------ modalcat evaluate / --strict

def sine_series(tmp_path, columns=("t", "x", "F"), mean=115.0, amp=20.0, f_hz=None):
    """A 250 km/h series F = mean + amp sin(2 pi f t), f such that the 240-360 m window holds
    10 whole periods; Butterworth 20 Hz attenuates it by 2.4e-5 only."""
    v = 250 / 3.6
    t = np.arange(0.0, 600.0 / v, 1e-3)
    f_hz = f_hz or 10.0 / (120.0 / v)
    F = mean + amp * np.sin(2 * np.pi * f_hz * t)
    path = tmp_path / "other_tool.csv"
    np.savetxt(path, np.column_stack([t, v * t, F]), delimiter=",", fmt="%.12g",
               header=",".join(columns), comments="")
    return path


def test_evaluate_another_tools_series_analytic(tmp_path):
    doc = evaluate_json(sine_series(tmp_path))
    f = doc["pantographs"][0]
    gain = 1.0 / np.sqrt(1.0 + (5.787 / 20.0) ** 8)        # |H|^2 of the forward-backward pass
    assert doc["evaluation"]["speed_kmh"] == 250.0         # from x and t
    assert f["mean_N"] == pytest.approx(115.0, abs=0.05)
    assert f["std_N"] == pytest.approx(20.0 * gain ** 2 / np.sqrt(2), rel=1e-3)
    assert f["max_N"] == pytest.approx(135.0, abs=0.05) and f["min_N"] == pytest.approx(95.0, abs=0.05)
    assert f["loss_of_contact_pct"] == 0.0 and f["uplift_max_mm"] is None


def test_evaluate_strict_exit_codes(tmp_path):
    csv_path = sine_series(tmp_path)
    r = modalcat("evaluate", str(csv_path), "--standard", "EN 50318:2002", "--strict")
    assert r.returncode == 3                              # sigma 14 N < 26 N, no uplift
    assert "standard deviation" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert "FAIL" in r.stdout
    r = modalcat("evaluate", str(csv_path), "--standard", "EN 50318:2002")
    assert r.returncode == 0                              # without --strict: report only
    r = modalcat("evaluate", str(csv_path), "--strict")
    assert r.returncode == 2 and "--strict" in r.stderr
    r = modalcat("evaluate", str(csv_path), "--standard", "EN 50318:2002", "--speed-kmh", "300")
    assert r.returncode == 2 and "250" in r.stderr        # the series moves at 250 km/h
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,F\n0,0,1\n0.001,0.07,nan\n")
    r = modalcat("evaluate", str(bad))
    assert r.returncode == 2 and "bad.csv" in r.stderr and "F" in r.stderr
    r = modalcat("evaluate", str(tmp_path / "missing.csv"))
    assert r.returncode == 2 and "missing.csv" in r.stderr
    r = modalcat("evaluate", str(csv_path), "--standard", "EN 50318:2018")
    assert r.returncode == 2 and "--standard" in r.stderr and "TSI ENE AC" in r.stderr
    r = modalcat("evaluate", str(csv_path), "--standard", "TSI ENE AC", "--param", "free=3")
    assert r.returncode == 2 and "steady_arm_free_space_mm" in r.stderr
    doc = evaluate_json(csv_path, "--standard", "TSI ENE AC", "--param",
                        "steady_arm_free_space_mm=150")
    assert doc["acceptance"]["parameters"]["steady_arm_free_space_mm"] == 150.0


def test_run_strict_exits_3_and_keeps_the_results(tmp_path):
    write_toml(tmp_path / "cat.toml", short_catenary_dict(3))
    out = tmp_path / "OUT"
    text = scenario_toml(output_dir=str(out)) + '[acceptance]\nstandard = "TSI ENE AC"\n' \
        + "steady_arm_free_space_mm = 1.0\n"                     # 0.5 mm: the uplift misses it
    (tmp_path / "s.toml").write_text(text)
    r = modalcat("run", str(tmp_path / "s.toml"), "--monolithic", "--no-plot", "--strict")
    assert r.returncode == 3, r.stderr
    assert "2 S0 <= steady-arm free space" in r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["acceptance"]["verdict"] == "failed"
    no_std = scenario_toml(output_dir=str(out))
    (tmp_path / "n.toml").write_text(no_std)
    r = modalcat("run", str(tmp_path / "n.toml"), "--monolithic", "--strict")
    assert r.returncode == 2 and "acceptance.standard" in r.stderr


# ------------------------------------------------------------------ report.png

def test_report_sheet_covers_the_run_with_a_panel_per_window():
    from cosim.output.report import ReportSheet, report_figure
    x1 = np.linspace(1000.0, 2440.0, 2000)                 # what each pantograph ran
    x2 = x1 - 200.0
    pants = [{"name": n, "x_m": x, "F_N": 115 + 30 * np.sin(x / 7.0),
              "F_filtered_N": 115 + 30 * np.sin(x / 7.0), "figures": dict(FIGS_250, name=n)}
             for n, x in (("leading", x1), ("trailing", x2))]
    windows = [("overlap A-B", 1020.0, 1200.0), ("section B", 1200.0, 2040.0),
               ("overlap B-C", 2040.0, 2220.0)]
    fig = report_figure(ReportSheet(pants, window_m=(1020.0, 2220.0), windows=windows,
                                    section_ends_m=[0.0, 1200.0, 1020.0, 3240.0],
                                    overlaps_m=[(1020.0, 1200.0), (2040.0, 2220.0)]))
    force = [ax for ax in fig.axes if ax.get_ylabel() == "contact force [N]"]
    for ax, x in zip(force, (x1, x2)):
        lo, hi = ax.get_xlim()        # the run, with a 2 % margin, not the 0-3240 m line
        assert x.min() - 0.03 * np.ptp(x) < lo < x.min() and x.max() < hi < x.max() + 0.03 * np.ptp(x)
    panels = [ax for ax in fig.axes if ax.get_title().startswith(("overlap", "section"))]
    assert len(panels) == 2 * len(windows)
    assert sorted(ax.get_xlim() for ax in panels) == sorted(2 * [(a, b) for _, a, b in windows])


def test_report_table_marks_the_expected_deviation():
    from cosim.output.report import ReportSheet, report_figure
    x = np.linspace(0.0, 600.0, 3000)
    acc = evaluate_acceptance(FIGS_250, "EN 50318:2002", 250)
    fig = report_figure(ReportSheet([{"name": "P1", "x_m": x, "F_N": 115 + 0 * x,
                                      "figures": FIGS_250}], window_m=(240.0, 360.0),
                                    acceptance=acc))
    texts = [t.get_text() for ax in fig.axes for tab in ax.tables
             for t in (c.get_text() for c in tab.get_celld().values())]
    assert texts.count("FAIL, expected") == 1 and texts.count("OK") == 7
    notes = " ".join(t.get_text() for ax in fig.axes for t in ax.texts)
    assert "as documented and expected" in notes and "monolithic reference" in notes


# ------------------------------------------------------------------ study table and study.png

def sweep_doc(standard="TSI ENE AC", parameters=None):
    """A speed-sweep study document: Fm 110 N, sigma grows past 0.3 Fm = 33 N above 280 km/h,
    Fm - 3 sigma (given) below 0 at 320 km/h."""
    variants = []
    for i, v in enumerate(range(200, 330, 10)):
        figs = dict(FIGS_250, mean_N=110.0, std_N=25.0 + 0.1 * (v - 200),
                    stat_min_N=40.0 - 0.35 * (v - 200), uplift_max_mm=30 + 0.25 * (v - 200))
        variants.append({"id": f"v{i}", "values": {"simulation.speed_kmh": float(v)},
                         "sample": None, "seed": None, "status": "ok", "error": None,
                         "figures": [figs], "wall_s": 1.0, "run": {},
                         "acceptance": evaluate_acceptance([figs], standard, v, parameters)})
    study = SimpleNamespace(name="sweep", kind="speed_sweep", keys=["simulation.speed_kmh"],
                            standard=standard, monte_carlo=None, variants=variants)
    doc = {"variants": variants, "summary": {"ok": len(variants), "failed": 0,
                                            "passed": sum(r["acceptance"]["passed"] for r in variants)}}
    return study, doc


def test_study_table_and_csv_name_the_failed_criterion():
    from cosim.study.runner import csv_rows, format_summary
    study, doc = sweep_doc()
    text = format_summary(study, doc)
    fails = [ln for ln in text.splitlines() if " FAIL " in ln]
    assert [ln.split()[0] for ln in fails] == ["290", "300", "310", "320"]
    assert fails[0].endswith("FAIL std_max") and fails[3].endswith("FAIL std_max,stat_min_positive")
    header, rows = csv_rows(study, doc)
    failed = [r[header.index("failed")] for r in rows]
    assert failed[-4:] == ["std_max", "std_max", "std_max", "std_max stat_min_positive"]
    assert failed[0] == "" and rows[0][header.index("verdict")] == "passed"


def test_study_png_draws_the_placeholder_limit_as_such(tmp_path):
    from cosim.output import study_plot
    drawn = {}
    for given in (None, {"steady_arm_free_space_mm": 100.0}):
        study, doc = sweep_doc(parameters=given)
        fig_axes = []
        orig = study_plot._speed_sweep
        study_plot._speed_sweep = lambda fig, s, d: (orig(fig, s, d), fig_axes.extend(fig.axes))
        try:
            study_plot.write_study_png(tmp_path / "study.png", study, doc)
        finally:
            study_plot._speed_sweep = orig
        uplift = next(ax for ax in fig_axes if ax.get_ylabel() == "uplift [mm]")
        drawn[given is None] = {ln.get_label(): ln.get_linestyle() for ln in uplift.get_lines()}
        texts = [t.get_text() for t in fig_axes[0].texts]
        if given is None:    # the bands at 290-320 km/h named by what failed there
            assert texts == 3 * ["std_max"] + ["std_max\nstat_min_positive"]
    placeholder = [k for k in drawn[True] if "PLACEHOLDER" in k]
    assert len(placeholder) == 1 and drawn[True][placeholder[0]] == "--"
    assert "steady_arm_free_space_mm = 120" in placeholder[0]
    assert not any("PLACEHOLDER" in k for k in drawn[False])      # the line's value: a limit
    assert drawn[False]["limit (free space / 2)"] == ":"
