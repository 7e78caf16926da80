"""EN 50318 figures, acceptance and result files (no FMI)."""

import csv
import json
import math
import os

import numpy as np
import pytest
from scipy import signal

from cosim.assess.standards import acceptance_rows, evaluate_acceptance
from cosim.assess.figures import FIGURES, contact_figures, lowpass_filter, uplift_max_mm
from cosim.assess.tables import format_table
from cosim.output.files import write_metrics_json, write_timeseries_csv
from cosim.output.report import ReportSheet, write_report_png

FS = 1000.0                      # 1 kHz sampling
V = 250 / 3.6                    # m/s
T = np.arange(0, 10_001) / FS    # 0 .. 10 s, uniform grid as step counter x step
X = V * T                        # position [m]
START, END = V * 2.0, V * 8.0    # window = 2..8 s = 12 periods of 2 Hz

CATANA_250 = {"mean_N": 118.48, "std_N": 27.26, "stat_max_N": 200.27, "stat_min_N": 36.69,
              "max_N": 206.76, "min_N": 53.88, "uplift_max_mm": 50.33, "loss_of_contact_pct": 0.0}
CATANA_300 = {"mean_N": 117.83, "std_N": 30.41, "stat_max_N": 219.07, "stat_min_N": 16.59,
              "max_N": 212.15, "min_N": 21.48, "uplift_max_mm": 58.52, "loss_of_contact_pct": 0.0}


def sine_force(extra_60hz=0.0):
    return 115.0 + 20.0 * np.sin(2 * np.pi * 2.0 * T) + extra_60hz * np.sin(2 * np.pi * 60.0 * T)


# ----------------------------------------------------------------------------- figures

def test_sine_figures():
    f = contact_figures(T, X, sine_force(), start_m=START, end_m=END)
    assert set(f) == {"mean_N", "std_N", "stat_max_N", "stat_min_N", "max_N", "min_N",
                      "loss_of_contact_pct"}
    assert f["mean_N"] == pytest.approx(115.0, abs=1e-3)
    assert f["std_N"] == pytest.approx(20.0 / math.sqrt(2.0), rel=1e-3)
    assert f["stat_max_N"] == pytest.approx(f["mean_N"] + 3 * f["std_N"], abs=1e-12)
    assert f["stat_min_N"] == pytest.approx(f["mean_N"] - 3 * f["std_N"], abs=1e-12)
    assert f["max_N"] == pytest.approx(135.0, abs=1e-3)
    assert f["min_N"] == pytest.approx(95.0, abs=1e-3)
    assert f["loss_of_contact_pct"] == 0.0


def test_sigma_uses_ddof0():
    f = contact_figures(T, X, sine_force(), start_m=START, end_m=END)
    w = (X >= START) & (X <= END)
    Ff = lowpass_filter(T, sine_force(), 20.0)[w]
    assert f["std_N"] == pytest.approx(np.std(Ff, ddof=0), rel=1e-14)
    assert f["std_N"] != pytest.approx(np.std(Ff, ddof=1), rel=1e-6)


def test_60hz_component_removed_by_20hz_filter():
    ref = contact_figures(T, X, sine_force(), start_m=START, end_m=END)
    noisy = contact_figures(T, X, sine_force(extra_60hz=10.0), start_m=START, end_m=END)
    assert noisy["std_N"] == pytest.approx(ref["std_N"], rel=5e-3)
    assert noisy["mean_N"] == pytest.approx(115.0, abs=1e-3)
    # the check is sensitive: without effective filtering sigma would be sqrt(200 + 50) N
    unfiltered = np.std(sine_force(extra_60hz=10.0)[(X >= START) & (X <= END)])
    assert unfiltered > 1.1 * ref["std_N"]


def test_zero_phase_filter_has_no_lag():
    rng = np.random.default_rng(1)
    # broadband signal, band-limited to 5 Hz, so the 20 Hz filter passes it nearly unchanged
    raw = rng.standard_normal(T.size)
    slow = signal.sosfiltfilt(signal.butter(4, 5.0, fs=FS, output="sos"), raw)
    noisy = slow + 0.5 * np.sin(2 * np.pi * 60.0 * T)
    filt = lowpass_filter(T, noisy, 20.0)
    a = slow - slow.mean()
    b = filt - filt.mean()
    xc = signal.correlate(b, a, mode="full")
    lags = signal.correlation_lags(b.size, a.size, mode="full")
    assert lags[np.argmax(xc)] == 0
    # a causal filter of the same design does lag: the test can tell the difference
    causal = signal.sosfilt(signal.butter(4, 20.0, fs=FS, output="sos"), noisy)
    xc_c = signal.correlate(causal - causal.mean(), a, mode="full")
    assert lags[np.argmax(xc_c)] > 5


def test_filter_runs_over_whole_record_then_window():
    rng = np.random.default_rng(2)
    F = 120 + 30 * rng.standard_normal(T.size)
    sos = signal.butter(4, 20.0, fs=FS, output="sos")
    w = (X >= START) & (X <= END)
    Ff = signal.sosfiltfilt(sos, F)[w]
    f = contact_figures(T, X, F, start_m=START, end_m=END, lowpass_hz=20.0)
    assert f["mean_N"] == pytest.approx(Ff.mean(), rel=1e-12)
    assert f["std_N"] == pytest.approx(Ff.std(), rel=1e-12)
    assert f["max_N"] == Ff.max() and f["min_N"] == Ff.min()
    # filtering only the windowed part would give different edge samples
    Fw = signal.sosfiltfilt(sos, F[w])
    assert not np.allclose(Fw, Ff)


def test_window_restriction_by_position():
    F = np.where((X >= 100.0) & (X <= 600.0), 150.0, 50.0)
    f = contact_figures(T, X, F, start_m=200.0, end_m=500.0)
    assert f["mean_N"] == pytest.approx(150.0, abs=1e-6)
    assert f["std_N"] == pytest.approx(0.0, abs=1e-6)
    assert f["max_N"] == pytest.approx(150.0, abs=1e-6)
    assert f["min_N"] == pytest.approx(150.0, abs=1e-6)
    whole = contact_figures(T, X, F, start_m=X[0], end_m=X[-1])
    assert whole["mean_N"] == pytest.approx(F.mean(), abs=0.05)   # ~122 N, not 150 N
    assert whole["min_N"] < 55.0


def test_loss_of_contact_counts_raw_samples_le_zero():
    F = np.full(T.size, 100.0)
    w_idx = np.flatnonzero((X >= START) & (X <= END))
    n_win = w_idx.size
    F[w_idx[100:137]] = 0.0          # 37 samples exactly zero
    F[w_idx[3000:3013]] = -5.0       # 13 samples negative
    F[w_idx[4000:4005]] = 1e-9       # positive: not a loss
    F[: int(1.5 * FS)][::7] = 0.0    # outside the window: not counted
    f = contact_figures(T, X, F, start_m=START, end_m=END)
    assert f["loss_of_contact_pct"] == pytest.approx(100.0 * 50 / n_win, rel=1e-12)


def test_input_errors():
    F = sine_force()
    with pytest.raises(ValueError, match="no samples"):
        contact_figures(T, X, F, start_m=X[-1] + 1, end_m=X[-1] + 100)
    with pytest.raises(ValueError, match="Nyquist"):
        contact_figures(T, X, F, start_m=START, end_m=END, lowpass_hz=500.0)
    with pytest.raises(ValueError, match="Nyquist"):
        contact_figures(T, X, F, start_m=START, end_m=END, lowpass_hz=800.0)
    t_bad = T.copy()
    t_bad[500] += 0.3 / FS
    with pytest.raises(ValueError, match="uniform"):
        contact_figures(t_bad, X, F, start_m=START, end_m=END)
    with pytest.raises(ValueError, match="equal lengths"):
        contact_figures(T, X[:-1], F, start_m=START, end_m=END)
    F_nan = F.copy()
    F_nan[10] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        contact_figures(T, X, F_nan, start_m=START, end_m=END)


def test_uplift_max_mm():
    u = np.zeros((T.size, 3))
    u[:, 0] = 0.030 * np.sin(2 * np.pi * T)
    u[4000, 1] = 0.0512
    u[:, 2] = 0.080          # a support outside the section
    assert uplift_max_mm(u[:, :2]) == pytest.approx(51.2, abs=1e-9)
    assert uplift_max_mm(u, support_x=[300.0, 360.0, 900.0], start_m=240.0,
                         end_m=480.0) == pytest.approx(51.2, abs=1e-9)
    assert uplift_max_mm(u[:, 0]) == pytest.approx(30.0, abs=1e-3)
    with pytest.raises(ValueError):
        uplift_max_mm(np.zeros((10, 0)))


# ----------------------------------------------------------------------------- acceptance

def test_catana_250_all_pass():
    rows = acceptance_rows(CATANA_250, "EN 50318:2002", 250)
    assert [r["figure"] for r in rows] == list(FIGURES)
    assert all(set(r) >= {"figure", "value", "low", "high", "passed"} for r in rows)
    assert all(r["passed"] for r in rows)
    acc = evaluate_acceptance(CATANA_250, "EN 50318:2002", 250.0)
    assert acc["passed"] is True and acc["speed_kmh"] == 250


def test_catana_300_six_of_eight_pass():
    rows = acceptance_rows(CATANA_300, "EN 50318:2002", 300)
    failed = {r["figure"] for r in rows if not r["passed"]}
    assert sum(r["passed"] for r in rows) == 6
    assert failed == {"std_N", "min_N"}
    assert evaluate_acceptance(CATANA_300, "EN 50318:2002", 300)["passed"] is False


def test_acceptance_errors_name_standard_and_speed():
    with pytest.raises(ValueError, match="EN 50367"):
        acceptance_rows(CATANA_250, "EN 50367", 250)
    with pytest.raises(ValueError, match="270.*only at 250 and 300"):
        acceptance_rows(CATANA_250, "EN 50318:2002", 270)
    with pytest.raises(ValueError, match="std_N"):
        acceptance_rows({k: v for k, v in CATANA_250.items() if k != "std_N"},
                        "EN 50318:2002", 250)


def test_nan_and_loss_fail():
    bad = dict(CATANA_250, mean_N=float("nan"), loss_of_contact_pct=0.01)
    rows = {r["figure"]: r["passed"] for r in acceptance_rows(bad, "EN 50318:2002", 250)}
    assert rows["mean_N"] is False and rows["loss_of_contact_pct"] is False


def test_format_table():
    acc = evaluate_acceptance(CATANA_300, "EN 50318:2002", 300)
    text = format_table([dict(CATANA_300, name="lead")], acc)
    lines = text.splitlines()
    assert "EN 50318:2002 at 300 km/h" in lines[0]
    body = lines[3:11]
    assert len(body) == 8
    assert sum(" FAIL " in ln for ln in body) == 2 and sum(" OK " in ln for ln in body) == 6
    assert "XFAIL" not in text          # no documented deviation at 300 km/h
    assert all(" FAIL " in ln for ln in body if ln.startswith(("standard", "actual minimum")))
    assert "30.41" in text and "32.00 .. 40.00" in text
    assert "FAILED (6/8" in text and "--strict" not in text
    plain = format_table(CATANA_250)            # single mapping, no ranges
    assert "118.48" in plain and "FAIL" not in plain and "OK" not in plain


# ----------------------------------------------------------------------------- files

RUN = {"wall_s": 12.5, "simulated_s": 10.37, "real_time_factor": 0.83, "macro_step_s": 5e-4,
       "macro_steps": 20740, "modes_contact_wire": 680, "modes_messenger": 568,
       "master": "jacobi"}


def test_metrics_json_roundtrip(tmp_path):
    acc = evaluate_acceptance(CATANA_250, "EN 50318:2002", 250)
    pants = [dict({k: np.float64(v) for k, v in CATANA_250.items()}, name="pantograph 1")]
    path = tmp_path / "metrics.json"
    write_metrics_json(path, pants, acc, dict(RUN, macro_steps=np.int64(20740)))
    with open(path) as fh:
        doc = json.load(fh)
    assert set(doc) == {"pantographs", "acceptance", "run"}
    assert set(doc["pantographs"][0]) == {"name", *FIGURES}
    assert doc["pantographs"][0]["std_N"] == 27.26
    assert set(doc["acceptance"]) >= {"standard", "speed_kmh", "passed", "rows"}   # extended
    assert doc["acceptance"]["verdict"] == "passed"
    assert doc["acceptance"]["standard"] == "EN 50318:2002"
    assert doc["acceptance"]["speed_kmh"] == 250 and doc["acceptance"]["passed"] is True
    assert all(set(r) >= {"figure", "value", "low", "high", "passed"}
               for r in doc["acceptance"]["rows"])
    assert doc["run"] == RUN
    assert os.listdir(tmp_path) == ["metrics.json"]   # no temp file left behind

    write_metrics_json(path, pants, None, RUN)          # no acceptance -> key omitted
    with open(path) as fh:
        assert set(json.load(fh)) == {"pantographs", "run"}


def test_metrics_json_rejects_bad_input_without_writing(tmp_path):
    path = tmp_path / "metrics.json"
    with pytest.raises(ValueError, match="std_N"):
        write_metrics_json(path, [{k: v for k, v in CATANA_250.items() if k != "std_N"}
                                  | {"name": "p"}], None, RUN)
    with pytest.raises(ValueError, match="not finite"):
        write_metrics_json(path, [dict(CATANA_250, name="p", mean_N=float("nan"))], None, RUN)
    assert os.listdir(tmp_path) == []


def test_timeseries_csv(tmp_path):
    F = sine_force()
    cols = {"t_s": T, "x_1_m": X, "F_1_N": F}
    path = tmp_path / "timeseries.csv"
    write_timeseries_csv(path, cols)
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t_s", "x_1_m", "F_1_N"]
    assert len(rows) == T.size + 1
    r = [float(v) for v in rows[126]]
    assert r == pytest.approx([T[125], X[125], F[125]], rel=1e-11)
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert data.shape == (T.size, 3)
    with pytest.raises(ValueError, match="samples"):
        write_timeseries_csv(tmp_path / "bad.csv", {"t_s": T, "x_1_m": X[:-1]})


def test_report_png(tmp_path):
    F = sine_force(extra_60hz=5.0)
    figs = contact_figures(T, X, F, start_m=START, end_m=END)
    figs["uplift_max_mm"] = 50.0
    acc = evaluate_acceptance(figs, "EN 50318:2002", 250)
    uplift = 0.02 * np.exp(-((X[:, None] - np.array([240.0, 300.0])) / 20.0) ** 2)
    path = tmp_path / "report.png"
    write_report_png(path, ReportSheet(
        [{"name": "pantograph 1", "x_m": X, "F_N": F, "F_filtered_N": lowpass_filter(T, F),
          "w_m": 0.0005 * np.sin(X / 9.5), "figures": figs}],
        support_x=np.arange(0, 700, 60.0),
        dropper_x=np.concatenate([s + np.array([4, 10.5, 17, 23.5, 30, 36.5, 43, 49.5, 56])
                                  for s in range(0, 660, 60)]),
        window_m=(START, END), uplift_m=uplift, acceptance=acc, title="test"))
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 1000
    assert os.listdir(tmp_path) == ["report.png"]


# ----------------------------------------------------------------------------- a line's report.png

def line_sheet():
    """A sheet shaped like the three-section line's (3240 m, sections 0-1200, 1020-2220,
    2040-3240 m, supports every 60 m, 9 droppers a span, two pantographs 200 m apart at
    300 km/h, 1 ms samples), with its header, title and three windows."""
    v = 300 / 3.6
    t = np.arange(0, 17_281) / FS
    supports = np.arange(0.0, 3241.0, 60.0)
    droppers = (supports[:-1, None] + np.linspace(4.0, 56.0, 9)).ravel()
    pants = []
    for name, x0, phase in (("leading", 1000.0, 0.0), ("trailing", 800.0, 1.3)):
        x = x0 + v * t
        F = 115.0 + 35.0 * np.sin(2 * np.pi * x / 60.0 + phase) + 20.0 * np.sin(2 * np.pi * x / 6.5)
        figs = contact_figures(t, x, F, start_m=1020.0, end_m=2220.0)
        figs["uplift_max_mm"] = 59.0
        pants.append({"name": name, "x_m": x, "F_N": F, "F_filtered_N": lowpass_filter(t, F),
                      "w_m": 0.05 + 0.03 * np.sin(2 * np.pi * x / 60.0), "figures": figs})
    return ReportSheet(
        pants, window_m=(1020.0, 2220.0), uplift_m=0.02 + 0.01 * np.sin(pants[0]["x_m"] / 9.5),
        support_x=supports, dropper_x=droppers,
        section_ends_m=[0.0, 1020.0, 1200.0, 2040.0, 2220.0, 3240.0],
        overlaps_m=[(1020.0, 1200.0), (2040.0, 2220.0)],
        windows=[("overlap A-B", 1020.0, 1200.0), ("section B", 1200.0, 2040.0),
                 ("overlap B-C", 2040.0, 2220.0)],
        parameters={"speed": "300 km/h", "catenary": "three_sections.toml",
                    "pantograph": "leading: built-in F_static=120 from x0=1000 m; trailing: "
                                  "built-in F_static=120 from x0=800 m",
                    "step": "1 ms (gauss-seidel: contact solved in the catenary)",
                    "cut-off": "modes to 60 Hz", "filter": "low-pass 20 Hz; window 1020-2220 m",
                    "ModalCat": "0.3.0"},
        title="three_sections_300_two_pantographs.toml: gauss-seidel")


def test_line_report_keeps_labels_and_legends_inside_and_the_panels_apart():
    from cosim.output.report import report_figure
    sheet = line_sheet()
    fig = report_figure(sheet, 110)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height
    sup = fig._suptitle.get_window_extent(r)
    assert sup.x0 >= 0 and sup.x1 <= W and sup.y1 <= H
    for ax in fig.axes:                         # titles, tick labels, axis labels, legends
        b = ax.get_tightbbox(r)
        assert b.x0 >= 0 and b.y0 >= 0 and b.x1 <= W and b.y1 <= sup.y0, (ax.get_title(), b.bounds)
        legend = ax.get_legend()
        if legend is not None:                  # above its panel, over no data
            assert legend.get_window_extent(r).y0 >= ax.bbox.y1, ax.get_ylabel()
    header, *panels = fig.axes
    for j, p in enumerate(sheet.pantographs):
        force, height, *wins, table = panels[j * 6:(j + 1) * 6]
        assert force.get_title() == p["name"] and len(wins) == len(sheet.windows)
        box = {id(ax): ax.get_tightbbox(r, bbox_extra_artists=[]) for ax in panels[j * 6:(j + 1) * 6]}
        for upper, lower in ((force, height), (height, wins[0]), (wins[0], table)):
            assert box[id(lower)].y1 <= box[id(upper)].y0, (upper.get_title(), lower.get_title())
        assert header.get_tightbbox(r).y0 >= box[id(force)].y1
        for left, right in zip(wins, wins[1:]):  # the windows side by side, labels clear
            assert box[id(left)].x1 <= box[id(right)].x0, (left.get_title(), right.get_title())
            assert right.get_ylim() == wins[0].get_ylim()
            assert not any(t.get_visible() for t in right.get_yticklabels())
        for ax, (wname, lo, hi) in zip(wins, sheet.windows):
            assert ax.get_xlim() == (lo, hi) and ax.get_title().startswith(f"{wname}: ")
            assert ax.get_title().count("\n") == 1       # the window's Fm and sigma, one line
            x = p["x_m"][(p["x_m"] >= lo) & (p["x_m"] <= hi)]
            F = p["F_N"][(p["x_m"] >= lo) & (p["x_m"] <= hi)]
            ylo, yhi = ax.get_ylim()             # scaled to the forces, not to the marks
            assert ylo < F.min() and yhi > F.max() and ylo > -0.2 * np.ptp(F) + F.min()
            drop = [c for c in ax.collections if c.get_linestyle()[0][1] is not None
                    and len(c.get_segments()) > len(sheet.support_x) // 4]
            assert x.size and len(drop) == 1      # the dotted droppers inside the window
            segs = np.array(drop[0].get_segments())
            want = np.asarray(sheet.dropper_x)[(sheet.dropper_x >= lo) & (sheet.dropper_x <= hi)]
            assert np.array_equal(segs[:, 0, 0], want) and np.array_equal(segs[:, :, 1], [[0, 1]] * len(want))
    left = [ax.get_tightbbox(r) for ax in panels[:6]]
    right = [ax.get_tightbbox(r) for ax in panels[6:]]
    assert max(b.x1 for b in left) <= min(b.x0 for b in right)  # the two columns apart


def test_line_report_lays_out_as_tight_layout(tmp_path, monkeypatch):
    """A line's sheet is laid out by the tight-layout engine without keeping it on the figure
    (savefig then skips its layout-only pre-draw): the same axes and the same pixels as
    fig.tight_layout (the reference; every sheet is laid out this way)."""
    import matplotlib.image
    from cosim.output import report
    sheet = line_sheet()
    fast = report.report_figure(sheet, 110)
    assert fast.get_layout_engine() is None
    write_report_png(tmp_path / "fast.png", sheet)
    monkeypatch.setattr(report, "_lay_out", lambda fig, s: fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.97)))
    ref = report.report_figure(sheet, 110)
    assert [ax.get_position().bounds for ax in fast.axes] == [ax.get_position().bounds for ax in ref.axes]
    write_report_png(tmp_path / "ref.png", sheet)
    assert np.array_equal(matplotlib.image.imread(tmp_path / "fast.png"),
                          matplotlib.image.imread(tmp_path / "ref.png"))
