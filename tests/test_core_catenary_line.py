"""Lines of several tension sections (fmu_catenary.line): line files, overlaps, the LineModel.

Short sections (5 spans of the EN 50318:2002 catenary, modes to 30 Hz) keep these fast; the
shipped 3 x 1.2 km scenario runs in tests/test_fmi_slave_line.py (slow) and benchmarks/bench_line.py.
"""
from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from fmu_catenary import CatenaryInputError, CatenaryModel
from fmu_catenary.line import LineModel, PenaltyHeads, line_from_dict, solve_contacts, split_force
from fmu_pantograph import LumpedPantograph, load_pantograph

from conftest import short_catenary_dict

ROOT = Path(__file__).resolve().parents[1]
F_CUT = 30.0
K_C = 50e3
N_SPANS, L = 5, 60.0


def line_dict(rise_out=(0, 0, 300), rise_in=(300, 0, 0), spans=2, n_spans=N_SPANS):
    d = short_catenary_dict(n_spans)
    start_b = (n_spans - spans) * L
    return {"tension_section": [{"name": "A", "catenary": d, "start_m": 0.0},
                                {"name": "B", "catenary": copy.deepcopy(d), "start_m": start_b}],
            "overlap": [{"sections": ["A", "B"], "spans": spans, "rise_out_mm": list(rise_out),
                         "rise_in_mm": list(rise_in)}]}


@pytest.fixture(scope="module")
def line():
    return line_from_dict(line_dict())


@pytest.fixture(scope="module")
def flat_line():
    """Overlap whose two wires stay at contact height over both overlap spans."""
    return line_from_dict(line_dict(rise_out=(0, 0, 0), rise_in=(0, 0, 0)))


# ----------------------------------------------------------------------------- line files

def test_overlap_rises_become_the_design_profile_of_each_section(line):
    a, b = line.sections
    assert a.catenary.section.support_rise_mm == (0, 0, 0, 0, 0, 300)
    assert b.catenary.section.support_rise_mm == (300, 0, 0, 0, 0, 0)
    m = CatenaryModel(a.catenary, F_CUT)
    # dead loads put every dropper on the raised profile (linear between supports)
    assert np.abs(np.array([m.static_height(x) for x in m.dropper_x]) - m.design_profile(m.dropper_x)).max() < 1e-4
    assert m.design_profile(270.0) == pytest.approx(0.150)
    # vertical equilibrium of the contact wire: dead loads + arms + wire ends carry its weight
    # (the raised wire pulls on the anchor-side clamp: the end reaction is part of it)
    assert m.T0.sum() > 0 and np.all(m.T0 > 0)


@pytest.mark.parametrize("change, needle", [
    (lambda d: d["overlap"][0].update(spans=3), "do not coincide"),
    (lambda d: d["overlap"][0].update(rise_in_mm=[1, 2]), "rise_in_mm"),
    (lambda d: d["overlap"][0].update(rise_out_mm=[0, float("nan"), 0]), "rise_out_mm"),
    (lambda d: d["overlap"][0].update(sections=["B", "A"]), "consecutive"),
    (lambda d: d.pop("overlap"), "no [[overlap]] joins"),
    (lambda d: d["tension_section"][1].update(start_m=-5.0), "follow each other"),
    (lambda d: d["tension_section"][0].update(colour="red"), "unknown key"),
    (lambda d: d["overlap"][0].update(rise_out_mm=[0, 0, 1300]), "support_rise_mm"),
    (lambda d: d["tension_section"][0].update(file="missing.toml", catenary=None) or
     d["tension_section"][0].pop("catenary"), "tension_section[0].file"),
])
def test_bad_line_files_name_key_and_value(change, needle):
    d = line_dict()
    change(d)
    with pytest.raises(CatenaryInputError, match="line.toml") as exc:
        line_from_dict(d, "line.toml")
    assert needle in str(exc.value) and "\n" not in str(exc.value)


# ----------------------------------------------------------------------------- contact laws

def test_split_force_is_the_penalty_law_with_a_common_head_height():
    assert split_force(100.0, [0.01, 0.01], K_C) == pytest.approx([50.0, 50.0], rel=1e-15)
    assert split_force(100.0, [0.0, 0.5], K_C) == pytest.approx([100.0, 0.0])
    F = split_force(100.0, [0.0, 0.001], K_C)       # within F/k_c = 2 mm: both carry
    y = 0.0 + F[0] / K_C
    assert F.sum() == pytest.approx(100.0) and F[1] == pytest.approx(K_C * (y - 0.001))


def test_solve_contacts_one_head_on_two_wires():
    # head y = y_free + comp (F1 + F2); wires w_i = w_free_i + C_ii F_i; F_i = k (y - w_i)
    y_free, comp = np.array([0.05]), np.array([-1e-4])
    w_free, C = np.array([0.0, 0.002]), np.diag([4e-4, 3e-4])
    F = solve_contacts(y_free, comp, [0, 0], w_free, C, [K_C, K_C])
    y = y_free[0] + comp[0] * F.sum()
    np.testing.assert_allclose(F, K_C * (y - (w_free + C @ F)), rtol=1e-12)


# ----------------------------------------------------------------------------- the model

def _monolithic(model, x0, v, n, h=5e-4):
    """The monolithic coupling of cosim.run.monolithic (built-in pantograph, implicit penalty)."""
    pant = LumpedPantograph(load_pantograph(None).replace(speed_kmh=v * 3.6))
    F = 0.0
    for _ in range(20):
        model.set_static_contact([x0], [F])
        w = model.contact_height([x0])[0][0]
        F = pant.set_static(w, K_C)
    y_free, comp = np.zeros(1), np.zeros(1)
    contact = (PenaltyHeads(y_free, comp, [K_C]) if isinstance(model, LineModel) else
               (lambda w, C: solve_contacts(y_free, comp, [0], w, C, [K_C])))
    out = np.zeros((n, 5))
    for i in range(n):
        x = x0 + v * (i + 1) * h
        y_free[0], comp[0] = pant.predict(h)
        Fk = model.step(h, [x], contact=contact)
        pant.step(h, Fk[0])
        out[i, :3] = x, Fk[0], model.contact_height([x])[0][0]
        if isinstance(model, LineModel):
            out[i, 3:] = model.F_wire[0]
    return out


def test_a_line_whose_overlap_is_never_reached_gives_the_single_section_result(line):
    """Pantograph over 10-150 m of section A: B (starting at 180 m) is never reached, so the
    line is A alone, bit for bit: forces, heights and A's support uplift."""
    n = 2000                                            # 1 s at 70 m/s: 10 .. 150 m
    lm = LineModel(line, F_CUT)
    single = CatenaryModel(line.sections[0].catenary, F_CUT)
    a = _monolithic(lm, 10.0, 70.0, n)
    b = _monolithic(single, 10.0, 70.0, n)
    assert np.array_equal(a[:, :3], b[:, :3])
    assert np.array_equal(lm.support_uplift()[:N_SPANS + 1], single.support_uplift())
    assert lm.frozen[1] and not lm.sections[1].get_state()["eta"][0]


def test_two_identical_wires_at_the_same_height_share_the_force_equally(flat_line):
    """Mid-overlap of two mirror-image sections with unraised wires: the wires are mirror
    images, so a head pressed there meets equal compliance on both and the penalty law
    shares its force equally, statically (y prescribed) and through a force input."""
    lm = LineModel(flat_line, F_CUT)
    x_mid = 4 * L                                        # overlap 180-300 m, A and B mirrored
    F = lm.set_static_heads([x_mid], [0.02], K_C)
    f1, f2 = lm.F_wire[0]
    assert F[0] > 50 and f1 == pytest.approx(f2, rel=1e-8)
    w1, w2 = lm.wire_heights([x_mid])[0]
    assert w1 == pytest.approx(w2, abs=1e-9)
    # penalty law on each wire at the common head height
    assert f1 == pytest.approx(K_C * (0.02 - w1), rel=1e-9)
    lm.set_static_contact([x_mid], [120.0])
    assert lm.F_wire[0] == pytest.approx([60.0, 60.0], rel=1e-8)


def test_transfer_through_the_overlap_is_continuous(line):
    """A pantograph runs through the overlap (A's wire rises to 300 mm at 300 m, B's comes down
    from 300 mm at 180 m). The total contact force has no step beyond what the wires explain:
    a step of the force between two samples is bounded by k_c times the change of the head-wire
    gap, and that change is bounded by (|slope of the wire| * v + |wire and head velocities|) h;
    with the design slope 300 mm / 60 m and the wire velocity of ~1 m/s this is below
    k_c (5e-3 * 70 + 2) * 5e-4 = 59 N per step (a wire coming into reach at a step would
    add its whole penalty force at once: with the 300 mm rise at the reach ends, none does)."""
    lm = LineModel(line, F_CUT)
    out = _monolithic(lm, 150.0, 70.0, 4000)             # 150 .. 290 m
    x, F, F1, F2 = out[:, 0], out[:, 1], out[:, 3], out[:, 4]
    inside = (x > 180) & (x < 290)
    assert np.abs(np.diff(F[inside])).max() < 59.0
    np.testing.assert_allclose(F, F1 + F2, rtol=1e-12, atol=1e-12)
    # both wires carry force in the middle span, and the force moved from A's wire to B's
    both = (F1 > 1.0) & (F2 > 1.0)
    assert both.any() and np.all((x[both] > 200) & (x[both] < 280))
    assert F1[x < 190].min() > 0 and F2[x < 190].max() == 0.0
    assert F1[-1] == 0.0 and F2[-1] > 0


def test_lazy_free_sections_do_not_change_the_contact_forces(line):
    """Freezing a section the pantograph left (t_left_s) gives the same contact forces as
    stepping every section at every step."""
    lazy = LineModel(line, F_CUT, t_left_s=0.05)
    eager = LineModel(line, F_CUT, t_left_s=np.inf)
    a = _monolithic(lazy, 250.0, 70.0, 4000)             # 250 .. 390 m: A's wire ends at 300 m
    b = _monolithic(eager, 250.0, 70.0, 4000)
    assert lazy.frozen[0] and not eager.frozen[0]
    assert np.array_equal(a, b)


def test_state_round_trip(line):
    lm = LineModel(line, F_CUT)
    _monolithic(lm, 170.0, 70.0, 300)
    st = lm.get_state()
    x = 170.0 + 70.0 * 301 * 5e-4
    F1 = lm.step(5e-4, [x], [100.0]).copy()
    lm.set_state(st)
    assert np.array_equal(lm.step(5e-4, [x], [100.0]), F1)


# ----------------------------------------------------------------------------- scenarios

def test_a_line_is_refused_when_its_sections_together_exceed_the_memory_limit(monkeypatch):
    """The sections of a line are held at once: with a memory limit above one section's estimate
    but below the three sections' sum, one section passes and the line is refused before any
    allocation, naming the line file and the sum (core, and `modalcat run`'s check)."""
    from cosim.errors import InputError
    from cosim.run.checks import check_scenario
    from cosim.inputs.scenario import load_scenario
    from fmu_catenary import ResourceError, resources
    from fmu_catenary.line import LineModel, load_description
    sc = load_scenario(ROOT / "scenarios" / "three_sections_300_two_pantographs.toml")
    line = load_description(sc.catenary_file)
    one = resources.estimate(line.sections[0].catenary, 60.0, 2)
    three = resources.estimate_line([s.catenary for s in line.sections], 60.0, 2)
    assert three.total_bytes > one.total_bytes + one.model_bytes / 2   # 3 distinct sections
    limit = (one.total_bytes + three.total_bytes) / 2      # one fits, three do not
    monkeypatch.setenv("MODALCAT_MEMORY_LIMIT_GB", repr(limit / 1e9))
    resources.check(line.sections[0].catenary, 60.0, 2)    # one section alone: accepted
    with pytest.raises(ResourceError, match="three_sections.toml.*memory limit"):
        LineModel(line, 60.0, 2)
    with pytest.raises(InputError) as exc:
        check_scenario(sc)
    msg = str(exc.value)
    assert "\n" not in msg and "simulation.f_cutoff_hz = 60.0" in msg and "memory limit" in msg
    assert f"{3 * (one.modes_contact + one.modes_messenger)} modes" in msg


def test_shipped_line_scenario_is_valid():
    from cosim.run.checks import check_scenario
    from cosim.assess.evaluate import line_windows
    from cosim.inputs.scenario import load_scenario
    sc = load_scenario(ROOT / "scenarios" / "three_sections_300_two_pantographs.toml")
    line = check_scenario(sc)
    assert [s.end_m - s.start_m for s in line.sections] == [1200.0] * 3
    assert [(o.start_m, o.end_m) for o in line.overlaps] == [(1020.0, 1200.0), (2040.0, 2220.0)]
    assert [w[0] for w in line_windows(line, sc.analysis)] == ["overlap A-B", "section B", "overlap B-C"]
    # both pantographs traverse the whole analysis window within the duration
    assert min(p.x0_m for p in sc.pantographs) + sc.speed_mps * sc.simulation.duration_s >= sc.analysis.end_m


def _write_two_section_line(tmp_path):
    """line.toml (+ sec.toml) in tmp_path: the 2-section line of line_dict(), 180 m apart."""
    from conftest import write_toml
    d = line_dict()
    write_toml(tmp_path / "sec.toml", d["tension_section"][0]["catenary"])
    (tmp_path / "line.toml").write_text(
        '[[tension_section]]\nname = "A"\nfile = "sec.toml"\nstart_m = 0.0\n'
        '[[tension_section]]\nname = "B"\nfile = "sec.toml"\nstart_m = 180.0\n'
        '[[overlap]]\nsections = ["A", "B"]\nspans = 2\nrise_out_mm = [0, 0, 300]\nrise_in_mm = [300, 0, 0]\n')


def test_modalcat_run_of_a_line_writes_window_figures(tmp_path):
    """A 2-section line through `modalcat run --monolithic`: metrics.json has one entry per
    window (section A, the overlap, section B), each the figures of cosim.assess.figures over that
    window recomputed here from timeseries.csv."""
    import csv
    import json

    from cosim.assess import figures as metrics
    from cosim.cli import main
    _write_two_section_line(tmp_path)
    (tmp_path / "sc.toml").write_text(
        '[simulation]\nspeed_kmh = 250.0\nf_cutoff_hz = 30.0\nduration_s = 6.0\n'
        '[catenary]\nfile = "line.toml"\n[[pantograph]]\nx0_m = 20.01\n'
        '[analysis]\nstart_m = 60.0\nend_m = 420.0\n')
    out = tmp_path / "out"
    assert main(["run", str(tmp_path / "sc.toml"), "--monolithic", "--out", str(out)]) == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert [(w["name"], w["start_m"], w["end_m"]) for w in doc["windows"]] == [
        ("section A", 60.0, 180.0), ("overlap A-B", 180.0, 300.0), ("section B", 300.0, 420.0)]
    with open(out / "timeseries.csv") as fh:
        rows = list(csv.DictReader(fh))
    t, x, F = (np.array([float(r[c]) for r in rows]) for c in ("t_s", "x_1_m", "F_1_N"))
    for w in doc["windows"]:
        ref = metrics.contact_figures(t, x, F, start_m=w["start_m"], end_m=w["end_m"])
        got = w["pantographs"][0]
        for key in ("mean_N", "std_N", "max_N", "min_N"):
            assert got[key] == pytest.approx(ref[key], rel=1e-9)
        assert 0 < got["uplift_max_mm"] < 200
    assert (out / "report.png").stat().st_size > 10000


def _two_section_run(tmp_path, tail, args):
    """`modalcat run` of the 2-section line (30 Hz, 250 km/h, Gauss–Seidel 1 ms) with the extra
    [simulation] lines ``tail``; returns {(window, pantograph): figures}."""
    import json

    from cosim.cli import main
    _write_two_section_line(tmp_path)
    (tmp_path / "sc.toml").write_text(
        '[simulation]\nspeed_kmh = 250.0\nf_cutoff_hz = 30.0\nduration_s = 6.0\n'
        'macro_step_s = 1e-3\nmaster = "gauss-seidel"\n' + tail +
        '[catenary]\nfile = "line.toml"\n[[pantograph]]\nx0_m = 20.01\n'
        '[analysis]\nstart_m = 60.0\nend_m = 420.0\n')
    out = tmp_path / ("out" + "".join(args) + tail.strip().replace(" ", "").replace('"', ""))
    assert main(["run", str(tmp_path / "sc.toml"), "--out", str(out), *args]) == 0
    doc = json.loads((out / "metrics.json").read_text())
    return {w["name"]: w["pantographs"][0] for w in doc["windows"]}


def test_catenary_side_contact_through_the_fmus_is_the_monolithic_result_in_the_overlap(tmp_path):
    """Through the FMUs with contact = "catenary" (the pantograph FMU takes the force, the
    catenary FMU solves the penalty contact on every wire it reaches), every figure of every
    window is within 0.5 % of the monolithic reference (measured: 0.3 %), in the overlap too,
    where the force-input coupling (the pantograph's own law against the lowest wire, one spring
    where the two wires act as two in parallel) has a σ several per cent off (measured +6.7 %)."""
    mono = _two_section_run(tmp_path, "", ["--monolithic"])
    cat = _two_section_run(tmp_path, 'contact = "catenary"\n', [])
    pan = _two_section_run(tmp_path, "", [])
    for name, ref in mono.items():
        for key in ("mean_N", "std_N", "max_N", "min_N"):
            assert cat[name][key] == pytest.approx(ref[key], rel=5e-3), (name, key)
    assert pan["overlap A-B"]["std_N"] > 1.03 * mono["overlap A-B"]["std_N"]


def test_a_bad_line_file_is_one_line_and_exit_code_2(tmp_path, capsys):
    from cosim.cli import main
    (tmp_path / "line.toml").write_text(
        '[[tension_section]]\nname = "A"\nfile = "builtin"\nstart_m = 0.0\n'
        '[[tension_section]]\nname = "B"\nfile = "builtin"\nstart_m = 500.0\n'
        '[[overlap]]\nsections = ["A", "B"]\nspans = 2\nrise_out_mm = [0, 0, 300]\nrise_in_mm = [300, 0, 0]\n')
    (tmp_path / "sc.toml").write_text(
        '[simulation]\nspeed_kmh = 250.0\n[catenary]\nfile = "line.toml"\n[[pantograph]]\n'
        '[analysis]\nstart_m = 60.0\nend_m = 420.0\n')
    out = tmp_path / "out"
    assert main(["run", str(tmp_path / "sc.toml"), "--monolithic", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "line.toml" in err and "overlap[0].spans" in err
    assert not out.exists()


# ----------------------------------------------------------------------------- fast paths

def _two_heads_run(lm, comp, steps=4000, h=5e-4, v=70.0):
    """Two heads 100 m apart (150 m and 50 m at t = 0) through the overlap, penalty contact
    solved in the step (PenaltyHeads) with heads at y_free + comp F: y_free oscillates by
    +-15 mm at 7 Hz, so each head leaves and meets its wires (comp None: forces given). Per step: the forces per
    pantograph and per wire, probe's heights, rates and every arm's uplift, n_slack."""
    x0 = np.array([150.0, 50.0])
    if comp is None:
        lm.set_static_contact(tuple(x0.tolist()), [100.0, 100.0])
    else:
        lm.set_static_heads(tuple(x0.tolist()), [0.02, 0.02], K_C)
    y_free = [0.0, 0.0]
    contact = None if comp is None else PenaltyHeads(y_free, list(comp), [K_C, K_C])
    arms = np.arange(len(lm.support_x))
    out = []
    for i in range(1, steps + 1):
        t = i * h
        x = tuple((x0 + v * t).tolist())            # a tuple, as the slave passes it
        y_free[:] = [0.02 + 0.015 * np.sin(2 * np.pi * 7.0 * t + ph) for ph in (0.0, 1.0)]
        if comp is None:                            # forces given: split_force in the overlap
            F = lm.step(h, x, [100.0 + 60.0 * np.sin(2 * np.pi * 7.0 * t), 100.0])
        else:
            F = lm.step(h, x, contact=contact)
        w, vel, up = lm.probe(x, arms)
        out.append(np.concatenate([F, lm.F_wire.ravel(), w, vel, up, [lm.n_slack],
                                   lm.frozen, lm.loaded]))
    return np.array(out)


@pytest.mark.parametrize("comp", [(0.0, 0.0), (-2e-4, -1e-4), None],
                         ids=["heads held", "compliant heads", "forces given"])
def test_line_contact_step_and_probe_equal_the_reference_code(line, monkeypatch, comp):
    """LineModel's contact step and probe (layouts per pairing, the small active-set solve on
    Python floats, the sections' shapes and the arms' rows kept) against the plain reference
    code (LineModel.reference, PenaltyHeads.reference: numpy's solves on the full arrays)
    over a run where both pantographs pass the overlap, one or both wires lose contact, and
    sections are frozen and caught up: the same wires in contact at every step, the same
    frozen sections, every series within 1e-12 of its scale (the closed-form solves of two
    unknowns differ from LAPACK's in the last bits). With the forces given (the plain step
    in both), probe's outputs bit for bit."""
    runs = {}
    for ref in (True, False):
        monkeypatch.setattr(LineModel, "reference", ref)
        monkeypatch.setattr(PenaltyHeads, "reference", ref)
        runs[ref] = _two_heads_run(LineModel(line, F_CUT, 2, t_left_s=0.05), comp)
    a, b = runs[True], runs[False]
    if comp is None:                                             # the probe alone differs
        assert np.array_equal(a, b)
        return
    F_wire = a[:, 2:6]
    assert ((F_wire[:, 0] > 0) & (F_wire[:, 1] > 0)).any()       # both wires on one head
    assert ((F_wire[:, 0] == 0) & (F_wire[:, 2] > 0)).any()      # one head off, one on
    assert (a[:, :2] == 0).all(axis=1).any()                     # both heads off
    assert a[:, -4:-2].any() and not a[:, -4:-2].all()           # frozen, then not
    assert np.array_equal(a[:, :6] > 0, b[:, :6] > 0) and np.array_equal(a[:, -5:], b[:, -5:])
    assert np.all(np.abs(a - b) <= 1e-12 * np.abs(a).max(axis=0))


def test_points_are_the_reaches_of_the_wires(line):
    """points(): per pantograph the sections whose reach holds x, in section order, with the
    local position x - start, as the reach table gives them (NaN / outside: ValueError)."""
    lm = LineModel(line, F_CUT, 2)
    rng = np.random.default_rng(3)
    lo, hi = lm.reach[0, 0], lm.reach[-1, 1]
    for _ in range(200):
        x = rng.uniform(lo, hi, 2)
        want = [(k, int(s), float(xk - lm.start[s])) for k, xk in enumerate(x)
                for s in np.nonzero((lm.reach[:, 0] <= xk) & (xk <= lm.reach[:, 1]))[0]]
        assert lm.points(tuple(x.tolist())) == want and lm.points(x) == want
    for bad in (np.nan, hi + 1.0, lo - 1.0):
        with pytest.raises(ValueError, match="outside the line"):
            lm.points((0.0, bad))
