"""The catenary FMU with a line file and with catenary-side contact (fmpy, our master).

* a line file as ``catenary_file`` (detected by its [[tension_section]] tables): the FMU's
  outputs (w_1, F_contact_1_wire1/2) are those of the LineModel core fed the same inputs;
* ``contact_on_catenary = true``: inputs y_k, the penalty contact solved with the catenary step;
  its force is that of the core with the heads held at y_k;
* the built-in pantograph in force-input mode (internal_contact = false) with three plain
  connections (pant.x -> cat.x_1, pant.y_head -> cat.y_1, cat.F_contact_1_next ->
  pant.F_contact_in; extrapolate_heads = true) and two start values (cat.F_1 = 120 N, pant.w_wire = the cat.w_1 of that static start) gives
  the 8 EN 50318 figures of ``modalcat run`` within 1 %.
"""
from __future__ import annotations

import numpy as np
import pytest

from cosim.assess import figures as metrics
from cosim.fmus.build import cached_fmus
from cosim.engine.fmu_slave import FmuSlave
from cosim.engine.master import Master
from cosim.engine.observers import Recorder
from fmu_catenary.line import LineModel, PenaltyHeads, line_from_dict

from conftest import write_toml
from test_core_catenary_line import F_CUT, K_C, line_dict


@pytest.fixture(scope="module")
def fmus():
    return cached_fmus()


def _line_file(tmp_path):
    d = line_dict()
    sec = d["tension_section"][0]["catenary"]
    write_toml(tmp_path / "sec.toml", sec)
    text = "\n".join(
        [f'[[tension_section]]\nname = "{n}"\nfile = "sec.toml"\nstart_m = {x}\n' for n, x in (("A", 0.0), ("B", 180.0))]
        + ['[[overlap]]\nsections = ["A", "B"]\nspans = 2\nrise_out_mm = [0, 0, 300]\nrise_in_mm = [300, 0, 0]\n'])
    (tmp_path / "line.toml").write_text(text)
    return tmp_path / "line.toml"


def _drive(fmus, path, n, x_of, inputs, on_catenary, extrapolate=False):
    """Step the catenary FMU alone through n steps of 0.5 ms with prescribed inputs."""
    cat = FmuSlave(fmus["ModalCatenary"], "catenary")
    try:
        cat.set("catenary_file", str(path))
        cat.set("f_cutoff_hz", F_CUT)
        cat.set("contact_on_catenary", on_catenary)
        cat.set("extrapolate_heads", extrapolate)
        cat.setup_experiment(0.0)
        cat.enter_initialization_mode()
        cat.set("x_1", x_of(0))
        cat.set("y_1" if on_catenary else "F_1", inputs(0))
        cat.exit_initialization_mode()
        out = []
        for i in range(1, n + 1):
            cat.set("x_1", x_of(i))
            cat.set("y_1" if on_catenary else "F_1", inputs(i))
            cat.do_step((i - 1) * 5e-4, 5e-4)
            out.append([cat.get(v) for v in ("w_1", "F_contact_1", "F_contact_1_wire1",
                                             "F_contact_1_wire2")])
        return np.array(out)
    finally:
        cat.close()


def _core(n, x_of, start, step):
    """The same n steps with the LineModel core: start(core), then F = step(core, i)."""
    core = LineModel(line_from_dict(line_dict()), F_CUT)
    start(core)
    ref = []
    for i in range(1, n + 1):
        F = step(core, i)
        ref.append([core.contact_height([x_of(i)])[0][0], F[0], *core.F_wire[0]])
    return np.array(ref)


def test_line_file_through_the_fmu_is_the_line_core(tmp_path, fmus):
    """Force input through the overlap (150 .. 290 m): the FMU shares F_1 among the wires like
    the core and reports the lowest wire's height."""
    n = 4000
    x_of = lambda i: 150.0 + 70.0 * i * 5e-4          # noqa: E731
    F_of = lambda i: 120.0 + 30.0 * np.sin(40.0 * i * 5e-4)  # noqa: E731
    got = _drive(fmus, _line_file(tmp_path), n, x_of, F_of, False)
    ref = _core(n, x_of, lambda c: c.set_static_contact([x_of(0)], [F_of(0)]),
                lambda c, i: c.step(5e-4, [x_of(i)], [F_of(i)]))
    np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-12)
    shared = (got[:, 2] > 1) & (got[:, 3] > 1)
    assert shared.any()                                # the overlap shares the force


@pytest.mark.parametrize("extrapolate", [False, True])
def test_catenary_side_contact_is_the_core_with_heads_held_at_y(tmp_path, fmus, extrapolate):
    """The heads at y_k (vy_k = 0), or with extrapolate_heads at 2 y_k - y_k_prev (y_k from
    the second step on: none before)."""
    n = 3000
    x_of = lambda i: 170.0 + 70.0 * i * 5e-4          # noqa: E731
    y_of = lambda i: 0.004 + 0.003 * np.sin(30.0 * i * 5e-4)  # noqa: E731
    head = (lambda i: y_of(i) if i == 1 else 2 * y_of(i) - y_of(i - 1)) if extrapolate else y_of
    got = _drive(fmus, _line_file(tmp_path), n, x_of, y_of, True, extrapolate)
    ref = _core(n, x_of, lambda c: c.set_static_heads([x_of(0)], [y_of(0)], K_C),
                lambda c, i: c.step(5e-4, [x_of(i)], contact=PenaltyHeads([head(i)], [0.0], [K_C])))
    np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-12)
    assert got[:, 1].max() > 100.0 and np.all(got[:, 1] >= 0.0)


@pytest.mark.slow
def test_catenary_side_contact_gives_the_en50318_figures_within_1_percent(fmus, en_monolithic,
                                                                         en_cosim_250):
    """EN 50318:2002, 250 km/h, Jacobi 1 ms (libcosim's algorithm): the pantograph FMU in
    force-input mode connected by three plain connections (x -> x_1, y_head -> y_1,
    F_contact_1_next -> F_contact_in; extrapolate_heads = true). All 8 figures within 1 % of
    `modalcat run` (force input, Gauss–Seidel 1 ms; measured: within 0.7 %) and of the
    monolithic reference."""
    ref = en_monolithic[250][0][0]
    cosim = en_cosim_250[0]
    cat = FmuSlave(fmus["ModalCatenary"], "catenary")
    pan = FmuSlave(fmus["LumpedPantograph"], "P1")
    try:
        rec = Recorder([("catenary", "F_contact_1"), ("P1", "x"), ("catenary", "uplift_max")],
                       ["F", "x", "uplift"])
        m = Master([cat, pan], 1e-3, observers=[rec],
                   connections=[("P1", "x", "catenary", "x_1"), ("P1", "y_head", "catenary", "y_1"),
                                ("catenary", "F_contact_1_next", "P1", "F_contact_in")])
        params = {("catenary", "contact_on_catenary"): True, ("catenary", "f_cutoff_hz"): 60.0,
                  ("catenary", "extrapolate_heads"): True,
                  ("catenary", "uplift_start_m"): 240.0, ("catenary", "uplift_end_m"): 360.0,
                  ("P1", "internal_contact"): False, ("P1", "speed_kmh"): 250.0,
                  ("P1", "F_static"): 120.0, ("P1", "x0"): 0.0}
        n = 8640
        # start values of two unconnected inputs: the catenary starts pressed by F_1 = 120 N,
        # and the pantograph (ground spring: its absolute height matters) starts on the wire
        # height the catenary then reports
        m.initialize(planned_steps=n, parameters=params,
                     init_values={("catenary", "F_1"): 120.0,
                                  ("P1", "w_wire"): lambda master: cat.get("w_1")})
        m.run(n)
        fig = metrics.contact_figures(rec.t, rec["x"], rec["F"], start_m=240.0, end_m=360.0,
                                      lowpass_hz=20.0)
        fig["uplift_max_mm"] = metrics.uplift_max_mm(rec["uplift"])
    finally:
        cat.close()
        pan.close()
    assert fig["loss_of_contact_pct"] == ref["loss_of_contact_pct"] == 0.0
    for key in metrics.FIGURES[:-1]:
        rel = abs(fig[key] - ref[key]) / abs(ref[key])
        assert rel <= 0.01, f"{key}: catenary-side {fig[key]:.3f}, monolithic {ref[key]:.3f}"
    for key in metrics.FIGURES[:-1]:
        rel = abs(fig[key] - cosim[0][key]) / abs(cosim[0][key])
        assert rel <= 0.01, f"{key}: catenary-side {fig[key]:.3f}, modalcat run {cosim[0][key]:.3f}"
    print("\n" + "  ".join(f"{k} {fig[k]:.3f} (mono {ref[k]:.3f}, modalcat run {cosim[0][k]:.3f})"
                           for k in metrics.FIGURES))


@pytest.mark.parametrize("name, value, needle", [
    ("contact_stiffness", -1.0, "contact_stiffness = -1.0"),
    ("catenary_file", "BAD", "overlap[0].spans"),
])
def test_bad_parameters_are_named_at_initialisation(tmp_path, fmus, name, value, needle):
    from cosim.engine.fmu_slave import FmuError
    bad = tmp_path / "bad_line.toml"
    bad.write_text(_line_file(tmp_path).read_text().replace("start_m = 180.0", "start_m = 170.0"))
    cat = FmuSlave(fmus["ModalCatenary"], "catenary")
    try:
        cat.set(name, str(bad) if value == "BAD" else value)
        cat.setup_experiment(0.0)
        cat.enter_initialization_mode()
        with pytest.raises(FmuError, match=needle.replace("[", r"\[").replace(".", r"\.")):
            cat.exit_initialization_mode()
    finally:
        cat.close()
