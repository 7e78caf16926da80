"""Catenary core against analytic solutions, statics (Eqs. 18-19) and energy."""
import math
import re

import numpy as np
import pytest

from fmu_catenary import CatenaryInputError, CatenaryModel, catenary_from_dict, load_catenary
from fmu_catenary.modes import BeamModes

from conftest import short_catenary_dict, write_toml

T, EI, RHOA = 20000.0, 195.0, 1.35      # EN 50318 contact wire


def det_clamped(omega, l, T, EI, rhoA):
    """det of the 4x4 boundary matrix of Eq. 7 with the sin/cos/sinh/cosh shapes of Eq. 5."""
    s = T / (2 * EI)
    r = math.sqrt(s * s + rhoA * omega ** 2 / EI)
    a1, a2 = math.sqrt(-s + r), math.sqrt(s + r)
    F = np.array([[0, 1, 0, 1],
                  [a1, 0, a2, 0],
                  [math.sin(a1 * l), math.cos(a1 * l), math.sinh(a2 * l), math.cosh(a2 * l)],
                  [a1 * math.cos(a1 * l), -a1 * math.sin(a1 * l), a2 * math.cosh(a2 * l), a2 * math.sinh(a2 * l)]])
    return np.linalg.det(F) / math.cosh(a2 * l)


def textbook_characteristic(omega, l, T, EI, rhoA):
    """2 a1 a2 (1 - cos a1 l cosh a2 l) + (a2^2 - a1^2) sin a1 l sinh a2 l (unscaled)."""
    s = T / (2 * EI)
    r = math.sqrt(s * s + rhoA * omega ** 2 / EI)
    a1, a2 = math.sqrt(-s + r), math.sqrt(s + r)
    return (2 * a1 * a2 * (1 - math.cos(a1 * l) * math.cosh(a2 * l))
            + (a2 * a2 - a1 * a1) * math.sin(a1 * l) * math.sinh(a2 * l))


def sign_change_roots(f, w):
    d = np.array([f(x) for x in w])
    i = np.nonzero(np.sign(d[:-1]) != np.sign(d[1:]))[0]
    return w[i] - d[i] * (w[i + 1] - w[i]) / (d[i + 1] - d[i])


def test_eigenfrequencies_are_roots_of_the_characteristic_equation():
    l, Tl = 5.0, 500.0
    modes = BeamModes(l, Tl, EI, RHOA, 400.0)
    w = np.linspace(1.0, modes.omega[-1] * 1.01, 100000)
    roots = sign_change_roots(lambda x: textbook_characteristic(x, l, Tl, EI, RHOA), w)
    assert len(roots) == modes.n
    assert np.allclose(modes.omega, roots, rtol=1e-3)
    # the 4x4 determinant of Eq. 7 itself, where it is well conditioned (a2 l < 20)
    low = w[w < 300.0]
    det_roots = sign_change_roots(lambda x: det_clamped(x, l, Tl, EI, RHOA), low)
    assert len(det_roots) >= 3
    assert np.allclose(modes.omega[:len(det_roots)], det_roots, rtol=1e-3)


def test_mode_counts_match_the_seed_at_60_hz():
    # seed Table 2: 680 contact-wire modes over 720 m and 568 messenger modes over 600 m
    assert abs(BeamModes(720.0, T, EI, RHOA, 60.0).n - 680) <= 0.02 * 680
    assert abs(BeamModes(600.0, 16000.0, 131.17, 1.07, 60.0).n - 568) <= 0.02 * 568


def test_modes_are_mass_orthonormal():
    modes = BeamModes(30.0, T, EI, RHOA, 200.0)
    x = np.linspace(0, 30.0, 300001)
    wq = np.full(len(x), x[1] - x[0])
    wq[[0, -1]] /= 2
    S = modes.shapes_at(x)
    assert np.abs(RHOA * (S * wq) @ S.T - np.eye(modes.n)).max() < 1e-6


def exact_point_load_deflection(l, a, P, T, EI):
    """Clamped tensioned beam EI w'''' - T w'' = P delta(x - a): exact piecewise solution."""
    b = math.sqrt(T / EI)

    def basis(x, xr):   # 1, x, exp(b(x-xr)), exp(-b(x-xr)) and derivatives 0..3
        e, f = math.exp(b * (x - xr)), math.exp(-b * (x - xr))
        return np.array([[1, x, e, f], [0, 1, b * e, -b * f], [0, 0, b * b * e, b * b * f],
                         [0, 0, b ** 3 * e, -b ** 3 * f]])
    L0, R0 = basis(0, a), basis(a, a)   # left piece around x=a, right piece too
    La, Rl = basis(a, a), basis(l, a)
    A = np.zeros((8, 8))
    rhs = np.zeros(8)
    A[0:2, 0:4] = L0[0:2]                       # w(0) = w'(0) = 0
    A[2:4, 4:8] = Rl[0:2]                       # w(l) = w'(l) = 0
    A[4:7, 0:4], A[4:7, 4:8] = La[0:3], -R0[0:3]  # w, w', w'' continuous at a
    A[7, 0:4], A[7, 4:8] = La[3], -R0[3]        # EI (w'''(a-) - w'''(a+)) = P ... jump
    rhs[7] = -P / EI
    c = np.linalg.solve(A, rhs)
    return float(La[0] @ c[:4])


@pytest.mark.parametrize("a", [15.0, 30.0])
def test_static_point_load_deflection_matches_closed_form(a):
    l, P = 60.0, 100.0
    modes = BeamModes(l, T, EI, RHOA, 400.0)
    phi = modes.shapes_at([a])[:, 0]
    w_modal = float((phi * phi / modes.omega ** 2).sum() * P)
    w_exact = exact_point_load_deflection(l, a, P, T, EI)
    assert w_exact == pytest.approx(P * a * (l - a) / (T * l), rel=0.01)   # nearly a string
    assert w_modal == pytest.approx(w_exact, rel=0.005)


def test_wave_speed_on_a_long_wire():
    l, c = 1500.0, math.sqrt(T / RHOA)
    modes = BeamModes(l, T, EI, RHOA, 25.0)
    x = np.linspace(0, l, 30001)
    width = 4.0
    w0 = np.exp(-0.5 * ((x - l / 2) / width) ** 2)
    S = modes.shapes_at(x)
    q0 = RHOA * (S * (x[1] - x[0])) @ w0               # modal projection (mass-normalised)
    t = 3.0
    w = (q0 * np.cos(modes.omega * t)) @ S
    right = x > l / 2
    x_peak = x[right][np.argmax(w[right])]
    assert (x_peak - l / 2) / t == pytest.approx(c, rel=0.01)


@pytest.fixture(scope="module")
def en_model():
    return CatenaryModel(load_catenary(None), 60.0)


def test_dead_loads_give_the_design_height_at_every_dropper(en_model):
    m = en_model
    h = np.array([m.static_height(x) for x in m.dropper_x])
    assert np.abs(h - m.design_height).max() < 1e-4


def test_dead_loads_carry_the_weight(en_model):
    m = en_model
    # the unloaded extra spans carry T w(first/last support) / span as end reactions (string)
    L = m.cat.section.span_length_m
    ends = -T * (m.static_height(m.support_x[0]) + m.static_height(m.support_x[-1])) / L
    carried = m.T0.sum() + m.arm_reactions_N.sum() + ends
    assert carried == pytest.approx(m.weight_contact_N, rel=1e-3)
    assert np.all(m.T0 > 0)


def test_presag_profile_is_met():
    cat = catenary_from_dict(short_catenary_dict(3, {("section", "presag_per_span"): 1 / 1000}))
    m = CatenaryModel(cat, 20.0)
    mid = [m.static_height(x) for x in (30.0, 90.0)]
    assert np.abs(np.array([m.static_height(x) for x in m.dropper_x]) - m.design_height).max() < 1e-4
    # the droppers nearest mid-span sit at the presag parabola (60 mm at mid-span)
    assert m.design_profile(30.0) == pytest.approx(-0.06)
    assert all(-0.066 < h < -0.055 for h in mid)


def test_zero_force_holds_the_static_profile():
    m = CatenaryModel(catenary_from_dict(short_catenary_dict(3)), 20.0)
    for _ in range(2000):
        m.step(1e-3, [90.0], [0.0])
    assert np.abs(m.eta).max() == 0.0
    w, v = m.contact_height(m.dropper_x[10:12])
    assert np.abs(w - m.design_height[10:12]).max() < 1e-4


def test_probe_equals_contact_height_and_support_uplift():
    """The one-product outputs equal the separate ones, as x, the state and the arm set change."""
    m = CatenaryModel(catenary_from_dict(short_catenary_dict(3)), 20.0, n_pantographs=2)
    arms_a, arms_b = np.array([1, 2]), np.array([0, 3])
    for i, arms in enumerate([arms_a, arms_a, arms_b, arms_b, arms_a]):
        x = [60.0 + 0.7 * i, 100.0 + (i // 2)]       # x repeats at some steps: cached rows
        m.step(1e-3, x, [150.0, 90.0])
        w, v, up = m.probe(x, arms)
        w0, v0 = m.contact_height(x)
        np.testing.assert_allclose(w, w0, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(v, v0, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(up, m.support_uplift(arms), rtol=1e-13, atol=1e-15)
    assert np.abs(up).max() > 0 and np.abs(v).max() > 0


def test_constant_force_converges_to_the_static_response():
    cat = catenary_from_dict(short_catenary_dict(3, {("contact_wire", "damping_alpha_per_s"): 3.0,
                                                        ("messenger", "damping_alpha_per_s"): 3.0}))
    m = CatenaryModel(cat, 20.0)
    for _ in range(6000):
        m.step(1e-3, [90.0], [100.0])
    w, _ = m.contact_height([90.0])
    expected = m.static_height(90.0) + m.static_response([90.0], [100.0])[0]
    assert w[0] == pytest.approx(expected, rel=1e-3)


def test_energy_does_not_grow_with_slackening_droppers():
    """Undamped, droppers slack at zero tension: a strong upward kick, then free vibration."""
    cat = catenary_from_dict(short_catenary_dict(3, {
        ("contact_wire", "damping_beta_s"): 0.0, ("messenger", "damping_beta_s"): 0.0,
        ("droppers", "compression"): "none"}))
    m = CatenaryModel(cat, 20.0)
    h = 5e-4
    for _ in range(100):                       # 50 ms of 2 kN lift at mid-span
        m.step(h, [90.0], [2000.0])
    m.step(h, [90.0], [0.0])
    e0 = m.energy()
    energies, slack = [], 0
    for _ in range(20000):                     # 10 s alone
        m.step(h, [90.0], [0.0])
        energies.append(m.energy())
        slack = max(slack, m.n_slack)
    assert slack >= 3                          # droppers did go slack, repeatedly
    assert max(energies) <= e0 * (1 + 1e-3)
    assert energies[-1] <= e0 * (1 + 1e-6)


def test_state_round_trip_is_exact():
    m = CatenaryModel(catenary_from_dict(short_catenary_dict(3)), 20.0)
    for i in range(50):
        m.step(1e-3, [60.0 + i * 0.07], [150.0])
    s = m.get_state()
    m.step(1e-3, [63.6], [140.0])
    w1 = m.contact_height([63.6])
    m.set_state(s)
    m.step(1e-3, [63.6], [140.0])
    assert m.contact_height([63.6])[0][0] == w1[0][0]


@pytest.mark.parametrize("table,key,value,reason", [
    ("contact_wire", "mass_kg_per_m", -1.35, "must be > 0"),
    ("droppers", "stiffnes_N_per_m", 1e4, "unknown key"),
    ("droppers", "compression", "elastic", "must be one of"),
    ("contact_wire", "tension_N", float("nan"), "must be finite"),
])
def test_bad_catenary_input_names_file_key_and_value(tmp_path, table, key, value, reason):
    d = short_catenary_dict(3)
    d[table][key] = value
    path = write_toml(tmp_path / "bad.toml", d)
    with pytest.raises(CatenaryInputError) as err:
        load_catenary(path)
    msg = str(err.value)
    assert str(path) in msg and f"{table}.{key}" in msg and reason in msg and "\n" not in msg


def test_missing_catenary_file(tmp_path):
    with pytest.raises(CatenaryInputError, match="does not exist"):
        load_catenary(tmp_path / "nope.toml")


def test_messenger_sag_beyond_the_encumbrance_is_rejected():
    with pytest.raises(CatenaryInputError, match="encumbrance"):
        CatenaryModel(catenary_from_dict(short_catenary_dict(3, {("section", "encumbrance_m"): 0.3})), 20.0)


def stitched(n_spans=4):
    d = short_catenary_dict(n_spans)
    d["stitch_wire"] = [{"length_m": 18.0, "mass_kg_per_m": 0.11, "tension_N": 3500.0, "EI_Nm2": 1.0}]
    return catenary_from_dict(d)


def test_stitch_wire_evens_out_the_elasticity():
    """Seed §3.3: a stitch wire makes the vertical stiffness along the span more uniform."""
    plain = CatenaryModel(catenary_from_dict(short_catenary_dict(4)), 30.0)
    st = CatenaryModel(stitched(), 30.0)
    ratio = lambda m: m.static_response([120.0], [1.0])[0] / m.static_response([90.0], [1.0])[0]  # noqa: E731
    assert ratio(plain) < 0.5
    assert ratio(st) > ratio(plain) + 0.2
    # the dead loads still give the design profile and carry the weight
    assert np.abs(np.array([st.static_height(x) for x in st.dropper_x]) - st.design_height).max() < 1e-4
    ends = -T * (st.static_height(st.support_x[0]) + st.static_height(st.support_x[-1])) / 60.0
    assert st.T0.sum() + st.arm_reactions_N.sum() + ends == pytest.approx(st.weight_contact_N, rel=1e-3)
    # droppers under the stitch wire are shorter than those under the messenger at the same place
    near = np.abs(st.dropper_x - 120.0) < 9.0
    assert np.all(st.dropper_length_m[near] < plain.dropper_length_m[near])


def test_a_cutoff_beyond_any_mode_count_is_refused_as_too_many_modes():
    """f_cutoff_hz = 1e308 (the FMU parameter has no upper bound): omega^2 overflows to inf;
    the estimate refuses it by the mode limit (ResourceError), it never overflows an int."""
    from fmu_catenary import resources
    assert resources.mode_count(720.0, 20000.0, 195.0, 1.35, 60.0) == 680   # the seed's count
    with pytest.raises(resources.ResourceError, match="more than the limit"):
        resources.check([load_catenary()], 1e308, 1, 1e-3, 1.0, where="w", where_run="r")


def _stiff(k):
    return CatenaryModel(catenary_from_dict(short_catenary_dict(3, {("droppers", "stiffness_N_per_m"): k})), 60.0)


def test_the_dropper_step_ratio_decides_whether_the_slack_state_of_a_step_is_unique():
    """The slack droppers at the end of a step solve the complementarity problem w = m0 +
    (I - K) g (model._active_set), K = k B diag(b1) B^T. dropper_step_ratio is K's largest
    eigenvalue, computed here independently from the unsymmetric product: below 1, I - K is
    positive definite (a unique answer); at 1 or above it is not. 10 MN/m droppers at 60 Hz
    pass at 0.5 ms and fail at 1 ms (where the active set did not converge at t = 0.034 s),
    the default 10 kN/m passes at 1 ms by a factor of ~300."""
    for k, dt, unique in ((1e4, 1e-3, True), (1e7, 5e-4, True), (1e7, 1e-3, False)):
        m = _stiff(k)
        b1 = m._coefficients(dt)[1]
        K = k * (m.B_drop * b1) @ m.B_drop.T
        lam = np.max(np.linalg.eigvals(K).real)
        assert m.dropper_step_ratio(dt) == pytest.approx(lam, rel=1e-10)
        assert k * np.dot(b1, (m.B_drop ** 2).sum(axis=0)) >= lam    # the trace check_step tries first
        assert (np.linalg.eigvalsh(np.eye(len(K)) - 0.5 * (K + K.T)).min() > 0) == unique
        if unique:
            m.check_step(dt)
        else:
            with pytest.raises(CatenaryInputError, match=r"droppers.stiffness_N_per_m = 1e\+07: too "
                               r"stiff for steps of 1 ms.*at most 0.7\d+ ms \(simulation.macro_step_s\)"):
                m.check_step(dt)
    assert _stiff(1e4).dropper_step_ratio(1e-3) < 1 / 300


def test_the_longest_step_named_for_stiff_droppers_is_the_ratios_bound():
    """The step the message names is within 0.5 % below where the ratio reaches 1, and a run of
    stiff droppers with it resolves every slackening (droppers do slacken: a 2 kN lift)."""
    m = _stiff(1e7)
    with pytest.raises(CatenaryInputError) as err:
        m.check_step(1e-3)
    dt = float(re.search(r"at most ([0-9.]+) ms", str(err.value)).group(1)) * 1e-3
    assert m.dropper_step_ratio(dt) < 1.0 <= m.dropper_step_ratio(dt * 1.005)
    m.check_step(dt)
    slack = 0
    for i in range(400):
        m.step(dt, [90.0], [2000.0 if i < 100 else 0.0])
        slack = max(slack, m.n_slack)
    assert slack >= 3
