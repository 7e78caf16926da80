"""Physical facts of the lumped-mass pantograph core (fmu_pantograph)."""
import json
import math

import numpy as np
import pytest

from fmu_pantograph import (BUILTIN_PANTOGRAPH, LumpedPantograph, PantographInputError,
                            PantographParams, load_pantograph)

KC = 50e3  # N/m, contact stiffness of the EN 50318 case


@pytest.fixture
def ref():
    return load_pantograph(None)


def test_builtin_is_en50318_reference(ref):
    assert load_pantograph("") == ref == load_pantograph(BUILTIN_PANTOGRAPH)
    assert (ref.m1, ref.k1, ref.c1, ref.m2, ref.k2, ref.c2) == (7.2, 4200.0, 10.0, 15.0, 50.0, 90.0)
    assert ref.m3 == 0 and ref.n_stages == 2 and ref.F_static == 120.0
    assert LumpedPantograph(ref).n_stages == 2


def _zero_crossing_freq(t, q):
    """Mean frequency [Hz] from linearly interpolated zero crossings of q(t)."""
    i = np.nonzero(np.sign(q[:-1]) * np.sign(q[1:]) < 0)[0]
    tc = t[i] - q[i] * (t[i + 1] - t[i]) / (q[i + 1] - q[i])
    assert len(tc) >= 6
    return 0.5 * (len(tc) - 1) / (tc[-1] - tc[0])


def test_free_vibration_frequencies_match_eigenvalues(ref):
    """Step response of the undamped 2-stage model (uplift switched on at t = 0, no contact):
    each modal coordinate oscillates at sqrt(eig(K, M))."""
    par = ref.replace(c1=0.0, c2=0.0)
    M = np.diag([par.m1, par.m2])
    K = np.array([[par.k1, -par.k1], [-par.k1, par.k1 + par.k2]])
    lam, phi = np.linalg.eig(np.linalg.solve(M, K))
    order = np.argsort(lam)
    f_exact, phi = np.sqrt(lam[order]) / (2 * math.pi), phi[:, order]
    y_static = np.linalg.solve(K, [0.0, par.F_static])

    p = LumpedPantograph(par)  # starts at rest at y = 0 with the uplift applied
    dt, n = 5e-4, 40000        # 20 s: ~5 periods of the 0.24 Hz mode
    ys = np.empty((n + 1, 2))
    ys[0] = p.y
    for i in range(n):
        p.step(dt, 0.0)
        ys[i + 1] = p.y
    t = dt * np.arange(n + 1)
    q = np.linalg.solve(phi, (ys - y_static).T)  # modal coordinates
    for j in range(2):
        f = _zero_crossing_freq(t, q[j])
        assert f == pytest.approx(f_exact[j], rel=5e-3), (j, f, f_exact[j])
    assert 0.2 < f_exact[0] < 0.3 and 4.5 < f_exact[1] < 4.9


def _static_2stage(par, w):
    """Hand solution: springs k1 and kc in series between stage 2 and the wire, k2 to ground."""
    ks = 1.0 / (1.0 / par.k1 + 1.0 / KC)
    y2 = (par.F_static + ks * w) / (par.k2 + ks)
    F = ks * (y2 - w)
    return y2, F


@pytest.mark.parametrize("w", [0.0, 0.05, -0.1])
def test_static_equilibrium_2stage(ref, w):
    p = LumpedPantograph(ref)
    F = p.set_static(w_wire=w, k_contact=KC)
    y2, F_hand = _static_2stage(ref, w)
    assert F == pytest.approx(F_hand, rel=1e-12) == p.F_contact
    assert F == pytest.approx(ref.F_static - ref.k2 * p.y[1], rel=1e-12)
    assert p.y[1] == pytest.approx(y2, rel=1e-12)
    assert p.y_head == pytest.approx(w + F / KC, abs=1e-14)
    assert p.v_head == 0.0
    y0 = p.y
    for _ in range(2000):  # 1 s at 0.5 ms against the fixed wire
        p.step_internal(5e-4, w, KC)
    assert np.max(np.abs(p.y - y0)) < 1e-9
    assert p.F_contact == pytest.approx(F, rel=1e-8)


def test_static_wire_above_free_pantograph(ref):
    p = LumpedPantograph(ref)
    y_free = np.linalg.solve(np.array([[ref.k1, -ref.k1], [-ref.k1, ref.k1 + ref.k2]]),
                             [0.0, ref.F_static])  # 2.4 m: frame on its roof spring only
    assert p.set_static(w_wire=y_free[0] + 0.1, k_contact=KC) == 0.0
    np.testing.assert_allclose(p.y, y_free, rtol=1e-12)


def test_undamped_energy_conserved(ref):
    par = ref.replace(c1=0.0, c2=0.0, F_static=0.0)
    p = LumpedPantograph(par)
    p.set_state({"y": [0.01, -0.02], "v": [0.3, 0.0]})  # a from the equation of motion
    M, K = p.M, p.K

    def energy():
        y, v = p.y, p.v
        return 0.5 * v @ M @ v + 0.5 * y @ K @ y

    e0 = energy()
    for _ in range(10000):
        p.step(1e-3, 0.0)
    assert abs(energy() - e0) / e0 < 1e-10
    assert np.max(np.abs(p.y)) > 1e-3  # still oscillating


def test_step_internal_consistent_with_step(ref):
    a, b = LumpedPantograph(ref), LumpedPantograph(ref)
    a.set_static(0.0, KC)
    b.set_static(0.0, KC)
    rng = np.random.default_rng(1)
    for dt in (5e-4, 1e-3, 2.5e-4) * 20:
        w = float(rng.uniform(-2e-3, 2e-3))
        F = a.step_internal(dt, w, KC)
        b.step(dt, F)
        assert F == a.F_contact == b.F_contact
        assert F == pytest.approx(KC * max(0.0, a.y_head - w), rel=1e-9, abs=1e-9)
        np.testing.assert_allclose(a.y, b.y, rtol=1e-13, atol=1e-16)
        np.testing.assert_allclose(a.v, b.v, rtol=1e-12, atol=1e-14)


def test_head_compliance_is_step_sensitivity(ref):
    dt, dF = 5e-4, 10.0
    a, b = LumpedPantograph(ref), LumpedPantograph(ref)
    a.set_static()
    b.set_static()
    a.step(dt, 100.0)
    b.step(dt, 100.0 + dF)
    h = a.head_compliance(dt)
    assert h < 0
    assert (b.y_head - a.y_head) / dF == pytest.approx(h, rel=1e-7)


def test_loss_of_contact_when_wire_above_head(ref):
    p = LumpedPantograph(ref)
    p.set_static(0.0, KC)
    w = p.y_head + 0.05  # wire lifted 5 cm above the head
    F = p.step_internal(5e-4, w, KC)
    assert F == 0.0 and p.F_contact == 0.0
    assert p.y_head < w
    for _ in range(20):  # head accelerates upward towards the wire, still below it
        assert p.step_internal(5e-4, w, KC) == 0.0
    assert p.v_head > 0


def test_static_3stage_series_springs():
    par = PantographParams(m1=6.0, k1=4000.0, c1=20.0, m2=8.0, k2=1000.0, c2=30.0,
                           m3=12.0, k3=200.0, c3=40.0, F_static=100.0)
    p = LumpedPantograph(par)
    assert p.n_stages == 3
    F = p.set_static(0.0, KC)
    # stage 3 carries F_static; ground path k3 in parallel with the series chain k2-k1-kc:
    # ks = 1/(1/1000 + 1/4000 + 1/50000) = 1/0.00127 = 787.4015748 N/m
    # y3 = 100 / (200 + 787.4015748) = 0.10127591707 m, F = ks * y3 = 79.7448166 N
    assert F == pytest.approx(79.7448166, rel=1e-8)
    assert p.y[2] == pytest.approx(0.10127591707, rel=1e-9)
    assert p.y[1] == pytest.approx(p.y[2] - F / 1000.0, rel=1e-12)
    assert p.y_head == pytest.approx(F / KC, rel=1e-12)
    assert F == pytest.approx(par.F_static - par.k3 * p.y[2], rel=1e-12)
    y0 = p.y
    for _ in range(2000):
        p.step_internal(5e-4, 0.0, KC)
    assert np.max(np.abs(p.y - y0)) < 1e-9


def test_aero_uplift_added():
    par = load_pantograph().replace(c_aero=0.01, speed_kmh=360.0)
    assert par.F_uplift == pytest.approx(120.0 + 0.01 * 100.0**2)
    p = LumpedPantograph(par)
    assert p.set_static() == pytest.approx(_static_2stage(par.replace(F_static=220.0), 0.0)[1])


def test_state_round_trip_bit_identical(ref):
    a = LumpedPantograph(ref)
    a.set_static(0.0, KC)
    for i in range(50):
        a.step_internal(5e-4, 1e-3 * math.sin(i / 5), KC)
    state = json.loads(json.dumps(a.get_state()))
    b = LumpedPantograph(ref)
    b.set_state(state)
    assert b.get_state() == a.get_state()

    def run(p):
        out = []
        for i in range(200):
            if i % 2:
                F = p.step_internal(2.5e-4 if i % 3 else 5e-4, 2e-3 * math.cos(i / 7), KC)
            else:
                p.step(5e-4, 100.0 + i)
                F = p.F_contact
            out.append((p.y_head, p.v_head, F))
        return out

    assert run(a) == run(b)
    assert a.get_state() == b.get_state()


def test_bad_parameters(ref):
    with pytest.raises(PantographInputError, match=r"m1 = -1\.0: mass must be > 0 kg"):
        ref.replace(m1=-1.0)
    with pytest.raises(PantographInputError, match=r"k1 = nan"):
        ref.replace(k1=float("nan"))
    with pytest.raises(PantographInputError, match=r"c2 = -5\.0"):
        ref.replace(c2=-5.0)
    with pytest.raises(PantographInputError, match=r"F_static = -1\.0"):
        ref.replace(F_static=-1.0)
    with pytest.raises(PantographInputError, match=r"k3 = 10\.0.*m3 = 0"):
        ref.replace(k3=10.0)
    with pytest.raises(PantographInputError, match="unknown pantograph parameter 'mass'"):
        ref.replace(mass=3.0)
    with pytest.raises(PantographInputError, match=r"m2 = inf"):
        LumpedPantograph(PantographParams(m1=1, k1=1, c1=0, m2=math.inf, k2=1, c2=0, F_static=1))


def _write(tmp_path, body):
    f = tmp_path / "pantograph.toml"
    f.write_text(body)
    return f


BASE = "[pantograph]\nm1 = 7.2\nk1 = 4200\nc1 = 10\nm2 = 15\nk2 = 50\nc2 = 90\nF_static = 120\n"


def test_bad_toml_files(tmp_path):
    f = _write(tmp_path, BASE.replace("m1 = 7.2", "m1 = -1.0"))
    with pytest.raises(PantographInputError) as exc:
        load_pantograph(f)
    assert str(exc.value) == f"{f}: m1 = -1.0: mass must be > 0 kg"

    f = _write(tmp_path, BASE + "k_head = 3000\n")
    with pytest.raises(PantographInputError, match=r"pantograph\.toml: k_head = 3000: unknown key"):
        load_pantograph(f)

    f = _write(tmp_path, BASE.replace("k1 = 4200", "k1 = nan"))
    with pytest.raises(PantographInputError, match=r"pantograph\.toml: k1 = nan: must be finite"):
        load_pantograph(f)

    f = _write(tmp_path, BASE.replace("c1 = 10", 'c1 = "ten"'))
    with pytest.raises(PantographInputError, match=r"pantograph\.toml: c1 = 'ten': must be a number"):
        load_pantograph(f)

    f = _write(tmp_path, BASE.replace("F_static = 120\n", ""))
    with pytest.raises(PantographInputError, match=r"pantograph\.toml: F_static: missing"):
        load_pantograph(f)

    f = _write(tmp_path, BASE + "[extra]\nx = 1\n")
    with pytest.raises(PantographInputError, match=r"pantograph\.toml: extra = "):
        load_pantograph(f)

    with pytest.raises(PantographInputError, match="cannot read file"):
        load_pantograph(tmp_path / "missing.toml")

    params = load_pantograph(_write(tmp_path, BASE + "m3 = 5\nk3 = 20\nc3 = 1\n"))
    assert params.n_stages == 3 and isinstance(params.k1, float)
