"""Time series of a run (monolithic or co-simulation) and the run facts that go to metrics.json."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def n_steps_for(scenario, section_end_m: float) -> int:
    """Macro steps until the leading pantograph reaches the section end (or simulation.duration_s)."""
    sim = scenario.simulation
    if sim.duration_s is not None:
        duration = sim.duration_s
    else:
        duration = (section_end_m - max(p.x0_m for p in scenario.pantographs)) / sim.speed_mps
    return max(1, int(math.floor(duration / sim.macro_step_s + 1e-9)))


@dataclass
class RunResult:
    """Samples at t_i = i * macro_step: per pantograph k columns of x [m], F [N] (contact force,
    upward on the wire), w [m] (wire height at the contact), y_head [m]; uplift [m] at every
    registration arm; n_slack droppers at their compression limit."""
    names: list
    support_x: np.ndarray
    dropper_x: np.ndarray
    t: np.ndarray
    x: np.ndarray
    F: np.ndarray
    w: np.ndarray
    y_head: np.ndarray
    uplift: np.ndarray
    n_slack: np.ndarray
    run: dict = field(default_factory=dict)

    @classmethod
    def allocate(cls, n_samples, names, model=None, support_x=(), dropper_x=(),
                 modes_contact=None, modes_messenger=None):
        if model is not None:
            support_x, dropper_x = model.support_x, model.dropper_x
            modes_contact, modes_messenger = model.n_modes_contact, model.n_modes_messenger
        n_p, n_s = len(names), len(support_x)
        z = lambda *shape: np.zeros(shape)  # noqa: E731
        return cls(list(names), np.asarray(support_x, float), np.asarray(dropper_x, float),
                   z(n_samples), z(n_samples, n_p), z(n_samples, n_p), z(n_samples, n_p),
                   z(n_samples, n_p), z(n_samples, n_s), np.zeros(n_samples, dtype=int),
                   run={"modes_contact_wire": modes_contact, "modes_messenger": modes_messenger})

    def record(self, i, t, x, F, w, y_head, uplift, n_slack=0):
        self.t[i] = t
        self.x[i], self.F[i], self.w[i], self.y_head[i] = x, F, w, y_head
        self.uplift[i] = uplift
        self.n_slack[i] = n_slack
