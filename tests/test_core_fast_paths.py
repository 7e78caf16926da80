"""The fast stepping paths against their references (issue 20): the buffered catenary step (alone
and in the monolithic run; by the compiled kernel and by numpy) and its dropper screen (both
proofs) against
``CatenaryModel._step_reference`` and the float64 elongations, the affine pantograph step against
the Newmark formulas, table blocks read from disk against built ones, the contact solve's first
pass against the complementarity conditions, and the EN 50318 figures against dc35a39."""
import numpy as np
import pytest

from cosim.inputs.scenario import load_scenario
from cosim.run.monolithic import run_monolithic
from fmu_catenary import CatenaryModel, catenary_from_dict, setup_cache
from fmu_catenary.kernel import KERNEL
from fmu_catenary.line import solve_contacts
from fmu_pantograph import LumpedPantograph, load_pantograph

from conftest import scenario_toml, short_catenary_dict, write_toml

DT = 1e-3


@pytest.fixture(params=["compiled", "numpy"])
def kernel(request, monkeypatch):
    """CatenaryModel's fast path by the compiled kernel (fmu_catenary.kernel; skipped where it
    is not built: test_the_compiled_kernel_is_built_and_current says whether it must be) or
    by numpy."""
    if request.param == "compiled" and KERNEL is None:
        pytest.skip("fmu_catenary_kernel is not built")
    monkeypatch.setattr(CatenaryModel, "kernel", KERNEL if request.param == "compiled" else None)
    return CatenaryModel.kernel


def short(n_spans=3):
    return catenary_from_dict(short_catenary_dict(n_spans), "short")


def catenary_trace(model, reference, contact, steps=1200):
    """eta, deta, the contact heights and forces after every step under a moving pantograph that
    presses hard enough for droppers to reach their compression limit (400 N peaks)."""
    model.reference = reference
    model.set_static_contact([5.0], [120.0])
    out, slack = [], 0
    for k in range(steps):
        x = (5.0 + 70.0 * (k + 1) * DT,)
        F0 = 120.0 + 280.0 * max(0.0, np.sin(0.01 * k)) ** 4
        if contact:                   # a penalty spring to a head at a prescribed height
            y = 0.05 + 0.04 * max(0.0, np.sin(0.01 * k)) ** 4

            def law(w_free, C):
                return solve_contacts([y], [0.0], [0], w_free, C, [5e4])
            F = model.step(DT, x, contact=law)
        else:
            F = model.step(DT, x, [F0])
        w, v = model.contact_height(x)
        slack = max(slack, model.n_slack)
        out.append(np.concatenate([model.eta, model.deta, w, v, F]))
    return np.array(out), slack


@pytest.mark.parametrize("contact", [False, True], ids=["forces given", "contact solved"])
def test_buffered_catenary_step_equals_the_reference_step(cache, kernel, contact):
    """Both paths (forces given, as the FMU; contact solved in the step, as the monolithic run),
    through steps with droppers at their limit: the same numbers to 1e-12 of each series' scale
    (they do the same operations, so in practice bit for bit)."""
    cat = short()
    fast, slack = catenary_trace(CatenaryModel(cat), False, contact)
    ref, slack_ref = catenary_trace(CatenaryModel(cat), True, contact)
    assert slack == slack_ref and slack > 0          # the active-set path was exercised
    scale = np.abs(ref).max(axis=0)
    assert np.all(np.abs(fast - ref) <= 1e-12 * scale)



def test_step_and_probe_in_one_call_equal_the_reference_step_then_probe(cache, kernel):
    """CatenaryModel.step_probe (the co-simulation slave's step of one contact point: with the
    kernel, the shapes at x, the step and the probe in one call whenever the first proof holds)
    against the reference step followed by probe, through steps with droppers at their limit:
    the contact height, its rate, the largest uplift at the arms and the state to 1e-12 of each
    series' scale. No arms: the uplift is 0."""
    cat = short()
    fast, ref = CatenaryModel(cat), CatenaryModel(cat)
    ref.reference = True
    arms = np.arange(1, len(fast.support_x) - 1)
    for m in (fast, ref):
        m.set_static_contact([5.0], [120.0])
    rows, proven = [], 0
    for k in range(1200):
        x = 5.0 + 70.0 * (k + 1) * DT
        f = 120.0 + 280.0 * max(0.0, np.sin(0.01 * k)) ** 4
        before = fast._ref_m
        got = fast.step_probe(DT, x, f, arms)
        proven += before > 0.0 and fast._at_cache[0] is None    # the one-call path was taken
        ref.step(DT, (x,), [f])
        w, v, up = ref.probe((x,), arms)
        rows.append((got, (float(w[0]), float(v[0]), float(up.max())), fast.eta, ref.eta,
                     fast.n_slack, ref.n_slack))
    got, want = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
    assert np.all(np.abs(got - want) <= 1e-12 * np.abs(want).max(axis=0))
    eta, eta_ref = np.array([r[2] for r in rows]), np.array([r[3] for r in rows])
    assert np.all(np.abs(eta - eta_ref) <= 1e-12 * np.abs(eta_ref).max(axis=0))
    slack = [r[4] for r in rows]
    assert slack == [r[5] for r in rows] and max(slack) > 0      # slack steps were taken
    assert (proven > 600) is (kernel is not None)                # most steps in one call
    w, v, up = fast.step_probe(DT, 90.0, 100.0, arms[:0])
    assert up == 0.0 and np.isfinite(w) and np.isfinite(v)
    with pytest.raises(ValueError, match="outside the contact wire"):
        fast.step_probe(DT, 1e4, 100.0, arms)

def moving_load_state(rng, n, top):
    """A random modal state of amplitude up to ``top``, decaying as 1/omega^2 along the modes
    (as under a moving load)."""
    return rng.standard_normal(n) * rng.uniform(1e-4, top) / (1.0 + np.arange(n) / 20.0) ** 2


def screen_case(seed):
    """The short catenary's model, a random generator, the dropper rows B and limits e_min."""
    m = CatenaryModel(short())
    return m, np.random.default_rng(seed), m.B_drop, m._e_min


def test_the_float32_dropper_screen_never_passes_a_dropper_beyond_its_limit(cache, kernel):
    """_limit_candidates(eta) names every dropper beyond its limit (e < e_min) and none whose
    margin exceeds twice its bound: the float32 elongations of
    the lowest K modes stay within c_j ||eta_K|| of the float64 ones and the rest within
    t_j ||eta_T||. Random states (amplitudes decaying as 1/omega^2 along the modes, as under a
    moving load), many scaled so that a dropper sits within 1e-5 of its limit elongation."""
    m, rng, B, e_min = screen_case(20)
    near = clear = 0
    for _ in range(400):
        eta = moving_load_state(rng, m.n, 1e-1)
        e = B @ eta
        j = int(np.argmin(e))
        if e[j] < 0 and rng.random() < 0.5:                   # dropper j onto its limit
            eta = eta * (e_min[j] / e[j]) * (1.0 + rng.uniform(-1e-5, 1e-5))
            e = B @ eta
        K = m._screen_k
        e_K = B[:, :K] @ eta[:K]
        c, t = m._screen_ct
        assert np.all(np.abs(m._screen_B @ eta[:K].astype(np.float32) - e_K) <= c * np.linalg.norm(eta[:K]))
        assert np.all(np.abs(e - e_K) <= t * np.linalg.norm(eta[K:]))
        bound = c * np.linalg.norm(eta[:K]) + t * np.linalg.norm(eta[K:])
        m._ref_m = -1.0                                      # the screen proper (no reference)
        maybe = m._limit_candidates(eta)
        beyond = np.flatnonzero(e < e_min)
        assert np.all(np.isin(beyond, maybe))                # every dropper beyond is a candidate
        assert not np.isin(np.flatnonzero(e - e_min > 2 * bound), maybe).any()
        clear += len(maybe) == 0
        near += bool(np.any(np.abs(e - e_min) < 1e-5 * np.abs(e_min)))
    assert clear > 50 and near > 50


def kernel_proves_clear(m, eta):
    """The compiled kernel's first proof (in its forces(), with zero forces) for eta against
    m's reference: True if it proves every dropper within its law."""
    Y = np.zeros((4, m.n))
    Y[0] = eta
    bound = m.kernel.forces(np.zeros(1), np.zeros((1, m.n)), np.zeros((2, m.n)), Y, m._ref_eta,
                            m._ref_k, *m._ref_b)
    assert np.array_equal(Y[0], eta) and not Y[1:].any()     # zero forces: eta unchanged
    return 0.0 <= bound < m._ref_m


def test_the_screens_bound_against_its_reference_never_passes_a_dropper_beyond_its_limit(cache, kernel):
    """The first proof of _limit_candidates (the change since the last screened state without
    candidates, bounded by Cauchy-Schwarz) against the float64 elongations: a reference state is
    screened, its margin m_r is below every dropper's true margin; then states eta_r + d, d
    random or aimed at the dropper nearest its limit (d = -s B_j^T, the worst case of the
    bound) and scaled to put it from well inside to just beyond its limit: every dropper
    beyond is a candidate, and the bound alone decides many of the states inside."""
    m, rng, B, e_min = screen_case(21)
    decided = beyond_total = 0
    for _ in range(300):
        eta_r = moving_load_state(rng, m.n, 3e-2)
        m._ref_m = -1.0                                      # no reference yet
        if len(m._limit_candidates(eta_r)) or not m._ref_m > 0:
            continue                                         # not a reference (candidates)
        m_r = m._ref_m
        assert np.all(B @ eta_r - e_min > m_r)               # its margin is proven
        j = int(np.argmin(B @ eta_r - e_min))
        if rng.random() < 0.5:
            d = -B[j] / np.linalg.norm(B[j])                 # straight at dropper j's limit
        else:
            d = moving_load_state(rng, m.n, 1.0)
            d *= -np.sign(B[j] @ d)
        to_limit = (B[j] @ eta_r - e_min[j]) / -(B[j] @ d)   # d * to_limit: j exactly at e_min
        for scale in (rng.uniform(0.0, 1.0), 1.0 - 1e-9, 1.0 + 1e-9, rng.uniform(1.0, 2.0)):
            eta = eta_r + scale * to_limit * d
            m._ref_eta[...] = eta_r
            m._ref_m = m_r
            clear = kernel is not None and kernel_proves_clear(m, eta)
            maybe = m._limit_candidates(eta)
            beyond = np.flatnonzero(B @ eta < e_min)
            assert np.all(np.isin(beyond, maybe))            # every dropper beyond is a candidate
            assert not (clear and len(beyond))               # and the kernel's proof holds too
            beyond_total += len(beyond) > 0
            decided += m._ref_m == m_r and len(maybe) == 0   # by the bound alone
    assert decided > 50 and beyond_total > 100


def test_monolithic_run_with_the_fast_catenary_step_equals_the_reference_run(tmp_path, cache, kernel, monkeypatch):
    """run_monolithic (its loop writes the samples itself, t and x at once) with the buffered
    catenary step and with ``CatenaryModel.reference``, at a static force high enough that
    droppers reach their limit: the same series to 1e-12 of each one's scale, and t_i = i h,
    x_i = x0 + v t_i exactly, as RunResult.record stored them."""
    write_toml(tmp_path / "cat.toml", short_catenary_dict())
    (tmp_path / "s.toml").write_text(scenario_toml(F_static="250.0"))
    sc = load_scenario(tmp_path / "s.toml")
    fast = run_monolithic(sc)
    monkeypatch.setattr(CatenaryModel, "reference", True)
    ref = run_monolithic(sc)
    assert ref.n_slack.max() > 0 and np.array_equal(fast.n_slack, ref.n_slack)
    for name in ("F", "w", "y_head", "uplift"):
        a, b = getattr(fast, name), getattr(ref, name)
        assert np.all(np.abs(a - b) <= 1e-12 * np.abs(b).max()), name
    h, v = sc.simulation.macro_step_s, sc.simulation.speed_mps
    i = np.arange(len(fast.t))
    assert np.array_equal(fast.t, i * h)
    assert np.array_equal(fast.x[:, 0], sc.pantographs[0].x0_m + v * (i * h))


def wire(i, losses):
    """Wire height under the head at step i [m]: gentle (the head stays on it) or with fast
    rises that the head cannot follow (contact lost and regained)."""
    return 0.03 + (0.08 * np.sin(0.01 * i) ** 8 if losses else 0.005 * np.sin(0.004 * i))


def pantograph_run(params, reference, losses, k_c=5e4, steps=3000):
    """Head and stage heights, velocities and the contact force after every step: the internal
    contact on two steps of three, a force from predict() on the third."""
    p = LumpedPantograph(params)
    p.reference = reference
    p.set_static(0.03, k_c)
    rows = []
    for i in range(steps):
        w = wire(i, losses)
        if i % 3:
            F = p.step_internal(DT, w, k_c, 0.1)
        else:
            y_free, comp = p.predict(DT)
            F = max(0.0, k_c * (y_free - w) / (1.0 - k_c * comp))
            p.step(DT, F)
        rows.append(np.concatenate([p.y, p.v, [F]]))
    return np.array(rows)


def extended_run(params, losses, k_c=5e4, steps=3000):
    """pantograph_run's steps (both kinds solve the same penalty law) evaluated with the Newmark formulas of the core
    (_free_of, _end_of) in np.longdouble, the inverse of K_eff refined by Newton steps."""
    ld, p = np.longdouble, LumpedPantograph(params)
    p.set_static(0.03, k_c)
    n = p.n_stages
    k_eff = (p.K + (2.0 / DT) * p.C + (4.0 / DT**2) * p.M).astype(ld)
    k_inv = np.linalg.inv(k_eff.astype(float)).astype(ld)
    for _ in range(3):
        k_inv = k_inv @ (2.0 * np.eye(n, dtype=ld) - k_eff @ k_inv)
    g, f_up = -(k_inv @ p._e_head.astype(ld)), p._f_up.astype(ld)
    y, v, a = (p._s[i * n:(i + 1) * n].astype(ld) for i in range(3))
    rows = []
    for i in range(steps):
        w = ld(wire(i, losses)) + (ld(0.1) * ld(DT) if i % 3 else 0)
        y_free = p._free_of(DT, y, v, a, f_up, k_inv)
        F = max(ld(k_c) * (y_free[0] - w) / (1 - ld(k_c) * g[0]), ld(0))
        y1 = y_free + F * g
        v, a = p._end_of(DT, y, v, a, y1)
        y = y1
        rows.append(np.concatenate([y, v, [F]]).astype(float))
    return np.array(rows)


@pytest.mark.parametrize("losses", [False, True], ids=["in contact", "contact lost"])
@pytest.mark.parametrize("three", [False, True], ids=["2 stages", "3 stages"])
def test_affine_pantograph_step_reproduces_the_newmark_recursion(three, losses):
    """The affine step (T s + F u, T rounded from extended precision) against the Newmark
    formulas of the core evaluated in extended precision: heights within 1e-12 of their range
    with the head in contact, 5e-12 through contact losses (free flights of the lightly damped
    head, where round-off is not damped out); velocities and the force within 2/dt and k_c
    times that (v1 = 2 (y1 - y)/dt - v, F = k_c (y - w) amplify the round-off of y); and never
    less accurate than the same formulas evaluated step by step in float64 (``reference =
    True``, whose cancellations cost it 1e-12 to 1e-9 of the ranges here)."""
    over = dict(m3=8.0, k3=300.0, c3=20.0, F_static=300.0) if three else dict(F_static=120.0)
    params = load_pantograph(None).replace(speed_kmh=250.0, **over)
    exact = extended_run(params, losses)
    ref, fast = (pantograph_run(params, reference, losses) for reference in (True, False))
    if losses:
        assert (exact[:, -1] == 0.0).any() and (exact[:, -1] > 0.0).any()  # lost and regained
    else:
        assert exact[:, -1].min() > 0.0
    n, k_c = params.n_stages, 5e4
    y_scale = (5e-12 if losses else 1e-12) * np.abs(exact[:, :n]).max()
    tol = np.array([y_scale] * n + [2.0 / DT * y_scale] * n + [k_c * y_scale])
    err_fast = np.abs(fast - exact).max(axis=0)
    assert np.all(err_fast <= tol)
    assert np.all(err_fast <= np.abs(ref - exact).max(axis=0) + 0.1 * tol)


def test_table_blocks_read_from_disk_equal_the_built_ones_and_damaged_files_are_rebuilt(cache, monkeypatch):
    """A block is built once per set-up and block and stored; another process (here: a model
    after the memory cache is cleared) reads it bit for bit instead of building it; a truncated
    or altered file fails its checks and is rebuilt."""
    cat = short(4)
    first = CatenaryModel(cat)
    built = {b: first._table_block(b).copy() for b in range(first._n_blocks)}
    files = sorted(cache.glob("*.table"))
    assert len(files) == first._n_blocks
    setup_cache.clear_memory()
    second = CatenaryModel(cat)

    def no_build(b):
        raise AssertionError(f"block {b} rebuilt")
    monkeypatch.setattr(second, "_build_block", no_build)
    for b, blk in built.items():
        assert np.array_equal(second._table_block(b), blk)
    data = bytearray(files[1].read_bytes())
    data[len(data) // 2] ^= 0x10                               # one bit of the data
    files[1].write_bytes(bytes(data))
    files[2].write_bytes(files[2].read_bytes()[:-100])        # truncated
    index = {f: int(f.name.split(".")[1]) for f in files}
    for f in files[1:3]:
        b = index[f]
        assert setup_cache.read_table(second._setup_key, b, built[b].shape) is None
    third = CatenaryModel(cat)
    for f in files[1:3]:
        b = index[f]
        assert np.array_equal(third._table_block(b), built[b])               # rebuilt ...
        assert np.array_equal(setup_cache.read_table(third._setup_key, b, built[b].shape), built[b])


def test_contact_solve_satisfies_the_complementarity_conditions():
    """solve_contacts (first pass with every point in contact, then the active set): F >= 0,
    F = k_c (y_head - w) where F > 0 and y_head <= w where F = 0, for random systems of 2-4
    points on 1-2 heads with compliant wires (C SPD) and heads."""
    rng = np.random.default_rng(7)
    for _ in range(300):
        n = rng.integers(2, 5)
        head = np.sort(rng.integers(0, 2, n))
        A = rng.standard_normal((n, n)) * 1e-4
        C = A @ A.T + np.diag(rng.uniform(1e-5, 1e-4, n))
        y_free, comp = rng.uniform(-0.01, 0.01, 2), -rng.uniform(0, 1e-4, 2)
        w_free, k_c = rng.uniform(-0.01, 0.01, n), rng.uniform(2e4, 8e4, n)
        F = solve_contacts(y_free, comp, head, w_free, C, k_c)
        y = y_free[head] + comp[head] * np.array([F[head == h].sum() for h in head])
        w = w_free + C @ F
        assert np.all(F >= 0)
        on = F > 0
        assert np.allclose(F[on], k_c[on] * (y - w)[on], rtol=1e-9, atol=1e-9)
        assert np.all((y - w)[~on] <= 1e-12)


# The 8 figures of dc35a39 (`modalcat run` of the shipped scenarios: --monolithic at 250 and
# 300 km/h, through the FMUs at 250 km/h), full precision.
DC35A39 = {
    ("monolithic", 250): {"mean_N": 115.95767945549096, "std_N": 30.32555648616108,
                          "stat_max_N": 206.9343489139742, "stat_min_N": 24.981009997007718,
                          "max_N": 194.4929212732734, "min_N": 39.99507751195218,
                          "uplift_max_mm": 45.12525529436644, "loss_of_contact_pct": 0.0},
    ("monolithic", 300): {"mean_N": 116.18851594097104, "std_N": 34.95483012461678,
                          "stat_max_N": 221.05300631482137, "stat_min_N": 11.324025567120714,
                          "max_N": 192.60874351996094, "min_N": 42.898503434659084,
                          "uplift_max_mm": 56.733893679235635, "loss_of_contact_pct": 0.0},
    ("cosim", 250): {"mean_N": 115.95726227493961, "std_N": 30.33791598127188,
                     "stat_max_N": 206.97101021875525, "stat_min_N": 24.943514331123964,
                     "max_N": 194.56118194345927, "min_N": 40.03859400353467,
                     "uplift_max_mm": 45.12256455560053, "loss_of_contact_pct": 0.0},
}


def _within(figures, expected):
    for key, want in expected.items():
        got = figures[key]
        assert abs(got - want) <= 1e-3 * abs(want), (key, got, want)


def test_en50318_figures_within_0p1_percent_of_dc35a39(en_monolithic, en_cosim_250):
    for speed in (250, 300):
        _within(en_monolithic[speed][0][0], DC35A39[("monolithic", speed)])
    _within(en_cosim_250[0][0], DC35A39[("cosim", 250)])


def _contact_system(rng, n, heads, scale=1e-4):
    head = np.sort(rng.integers(0, heads, n))
    A = rng.standard_normal((n, n)) * scale
    C = A @ A.T + np.diag(rng.uniform(0.1, 1.0, n) * scale ** 2)
    y_free, comp = rng.uniform(-0.01, 0.01, heads), -rng.uniform(0, 1e-4, heads)
    return y_free, comp, head, rng.uniform(-0.01, 0.01, n), C, rng.uniform(2e4, 8e4, n)


def test_small_contact_solve_equals_the_numpy_active_set():
    """solve_contacts of 2-8 points (Python floats, systems of two in closed form) against its
    reference (numpy arrays, np.ix_, LAPACK): the same points in contact and the same forces
    to 1e-12 of the largest, on random systems of 1-4 heads (held or compliant), on degenerate
    ones (one point loses contact, all do, two points of one head at nearly the same wire
    position: a near-singular compliance, left to LAPACK: bit for bit) and a singular one
    (both raise)."""
    rng = np.random.default_rng(11)
    cases = []
    for _ in range(400):
        n = int(rng.integers(2, 9))
        cases.append(_contact_system(rng, n, int(rng.integers(1, min(n, 4) + 1))))
    for _ in range(100):                           # one or all points off: heads low
        y_free, comp, head, w_free, C, k_c = _contact_system(rng, 2, 2)
        cases.append((y_free - rng.choice([0.0, 0.02], 2), comp, head, w_free, C, k_c))
        cases.append((y_free - 0.05, comp, head, w_free, C, k_c))
        cases.append((y_free, np.zeros(2), np.array([0, 1]), w_free, C, k_c))   # held heads
    near_singular = []
    for eps in (1e-6, 1e-9, 1e-12):                # two points of one head on one wire
        u = rng.standard_normal(2) * 1e-2
        C = np.outer(u, u) + eps * np.eye(2)
        near_singular.append((np.array([0.01]), np.zeros(1), np.array([0, 0]),
                              np.array([0.0, 1e-4]), C, np.array([1e12, 1e12])))
    kinds = set()
    for y_free, comp, head, w_free, C, k_c in cases + near_singular:
        fast = solve_contacts(y_free, comp, head, w_free, C, k_c)
        ref = solve_contacts(y_free, comp, head, w_free, C, k_c, reference=True)
        assert np.array_equal(fast > 0, ref > 0)
        assert np.abs(fast - ref).max() <= 1e-12 * np.abs(ref).max()
        kinds.add((len(w_free), int((ref > 0).sum())))
    assert {(2, 0), (2, 1), (2, 2)} <= kinds and max(k[0] for k in kinds) == 8
    for case in near_singular[1:]:                 # ill-conditioned: LAPACK's own solution
        A = case[4] + np.eye(2) / case[5]
        assert np.linalg.det(A) < 0.01 * (A ** 2).sum()
        assert np.array_equal(solve_contacts(*case), solve_contacts(*case, reference=True))
    singular = (np.array([0.01]), np.zeros(1), np.array([0, 0]), np.zeros(2),
                np.ones((2, 2)), np.array([np.inf, np.inf]))
    for ref in (False, True):
        with pytest.raises(np.linalg.LinAlgError):
            solve_contacts(*singular, reference=ref)


def test_closed_form_2x2_solve_equals_lapack():
    """_solve_small's Cramer rule against np.linalg.solve on random systems of Frobenius
    condition <= 100 (the ones it solves): within 1e-13 of the largest unknown; worse ones, a
    zero or a non-finite determinant go to LAPACK (bit for bit, or None when singular)."""
    from fmu_catenary.line import _solve_small
    rng = np.random.default_rng(5)
    solved = 0
    for _ in range(20000):
        A = rng.standard_normal((2, 2)) * 10.0 ** rng.uniform(-8, 2)
        r = rng.standard_normal(2) * 10.0 ** rng.uniform(-6, 2)
        x = np.array(_solve_small(A.tolist(), r.tolist(), (0, 1)))
        ref = np.linalg.solve(A, r)
        if np.abs(np.linalg.det(A)) >= 0.01 * (A ** 2).sum() * (1 + 1e-9):
            solved += 1
            assert np.abs(x - ref).max() <= 1e-13 * np.abs(ref).max()
        elif np.abs(np.linalg.det(A)) < 0.01 * (A ** 2).sum() * (1 - 1e-9):
            assert np.array_equal(x, ref)
    assert solved > 5000
    assert _solve_small([[1.0, 2.0], [2.0, 4.0]], [1.0, 1.0], (0, 1)) is None
