"""Monolithic reference: the catenary and pantograph cores stepped together in one process,
with the penalty contact solved implicitly at the end of every step (no FMI, no splitting error).
This is the reference the co-simulation is compared with.
"""
from __future__ import annotations

import time

import numpy as np

from fmu_catenary.line import LineModel, PenaltyHeads, build_model, load_description, solve_contacts
from fmu_pantograph import LumpedPantograph, load_pantograph
from fmu_pantograph.contract import DEFAULT_CONTACT_STIFFNESS

from cosim.errors import InputError
from cosim.run.results import RunResult, n_steps_for


def builtin_pantograph(params: dict, speed_kmh: float):
    """Reference pantograph with scenario overrides -> (PantographParams, contact stiffness [N/m])."""
    over = dict(params)
    k_c = float(over.pop("contact_stiffness", DEFAULT_CONTACT_STIFFNESS))
    return load_pantograph(None).replace(speed_kmh=speed_kmh, **over), k_c


def check_monolithic(scenario) -> None:
    """The monolithic reference steps the built-in pantograph core: any other pantograph FMU is
    an InputError naming it (never substituted)."""
    for k, p in enumerate(scenario.pantographs, start=1):
        if not p.is_builtin:
            raise InputError.at(str(scenario.path), f"[[pantograph]][{k}].fmu", p.fmu,
                                f"pantograph {p.name!r}: the monolithic reference "
                                "(--monolithic, --compare-monolithic) runs only the built-in "
                                "pantograph, not an FMU")


def run_monolithic(scenario, progress=None, observer=None) -> RunResult:
    """Run a scenario with the cores directly. ``progress(fraction)`` is called now and then;
    ``observer(i, t, model, x)`` (optional) after every step i at time t [s] with the catenary
    model and the pantograph positions x [m] (for animations). Only built-in pantographs
    (check_monolithic)."""
    check_monolithic(scenario)
    sim = scenario.simulation
    cat = load_description(scenario.catenary_file)          # a catenary or a line
    t_setup = time.perf_counter()
    model = build_model(cat, sim.f_cutoff_hz, n_pantographs=len(scenario.pantographs))
    setup_s = time.perf_counter() - t_setup
    model.check_step(sim.macro_step_s)      # droppers too stiff for the step: before stepping
    v = sim.speed_mps
    h = sim.macro_step_s
    x0 = np.array([p.x0_m for p in scenario.pantographs], dtype=float)
    pants, k_c = [], []
    for p in scenario.pantographs:
        params, kc = builtin_pantograph(p.params, sim.speed_kmh)
        pants.append(LumpedPantograph(params))
        k_c.append(kc)
    # start pressed against the wire at static equilibrium (fixed point of wire and pantograph)
    F = np.zeros(len(pants))
    for _ in range(20):
        model.set_static_contact(x0, F)
        w, _ = model.contact_height(x0)
        F_new = np.array([pt.set_static(wk, kc) for pt, wk, kc in zip(pants, w, k_c)])
        if np.allclose(F_new, F, rtol=1e-12, atol=1e-12):
            break
        F = F_new
    n = n_steps_for(scenario, model.section_end_m)
    res = RunResult.allocate(n + 1, [p.name for p in scenario.pantographs], model)
    res.record(0, 0.0, x0, F, w, [pt.y_head for pt in pants], model.support_uplift(), model.n_slack)
    wall0 = time.perf_counter()
    every = max(1, n // 100)
    # per head: free end-of-step height and compliance (lists: a contact of one point reads
    # them as Python floats)
    y_free, comp = [0.0] * len(pants), [0.0] * len(pants)
    heads = list(range(len(pants)))   # one contact point per head

    def contact(w_free, C):
        return solve_contacts(y_free, comp, heads, w_free, C, k_c)

    if isinstance(model, LineModel):        # contact points per (pantograph, wire)
        contact = PenaltyHeads(y_free, comp, k_c)
    arms = np.arange(len(model.support_x))
    starts = x0.tolist()

    ts = np.arange(1, n + 1) * h             # the samples' times and positions, as in the loop
    res.t[1:], res.x[1:] = ts, x0 + v * ts[:, None]
    F_out, w_out, y_out, up_out, slack_out = res.F, res.w, res.y_head, res.uplift, res.n_slack
    step, probe = model.step, model.probe
    for i in range(1, n + 1):
        t = i * h
        x = tuple([xk + v * t for xk in starts])  # a tuple: the catenary's shapes at x are reused
        for k, pt in enumerate(pants):
            y_free[k], comp[k] = pt.predict(h)
        F = step(h, x, contact=contact)
        for pt, Fk in zip(pants, F.tolist()):
            pt.step(h, Fk)
        w, _, uplift = probe(x, arms)          # heights and uplift from one product
        F_out[i], w_out[i], up_out[i] = F, w, uplift   # RunResult.record (t and x above)
        for k, pt in enumerate(pants):
            y_out[i, k] = pt.y_head
        slack = model.n_slack
        if slack:                                       # (the rows start at 0)
            slack_out[i] = slack
        if observer is not None:
            observer(i, t, model, x)
        if progress and i % every == 0:
            progress(i / n)
    wall = time.perf_counter() - wall0
    res.run.update(wall_s=wall, setup_s=setup_s, simulated_s=n * h,
                   real_time_factor=n * h / wall if wall > 0 else float("inf"),
                   macro_step_s=h, macro_steps=n, master="monolithic")
    return res
