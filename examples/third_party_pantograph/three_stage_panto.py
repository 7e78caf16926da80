"""A "third-party" pantograph FMU (pythonfmu slave, written independently of ModalCat).

It does NOT use ``fmu_pantograph``: plain Python floats, its own integrator and its own variable
names, so that it exercises the scenario's ``[pantograph.mapping]`` the way a vendor's FMU would.
Build it with ``python -m pythonfmu build -f three_stage_panto.py`` (see README.md here); the
tests build it the same way.

Model: three lumped masses in series, stage 1 = head (contact), stage 3 = base on the car roof::

    head  m1 ─ k1, c1 ─ frame m2 ─ k2, c2 ─ base m3 ─ k3, c3 ─ roof (fixed)

The static uplift force ``uplift_force_N`` acts upward on the lowest mass present.
``mass_base = 0`` removes stage 3 (the frame then hangs on ``k2, c2`` directly on the roof and the
uplift acts on the frame), which makes the model the same 2-stage system as the built-in
EN 50318:2002 reference pantograph.

Integration: semi-implicit (symplectic) Euler at fixed sub-steps of at most ``max_substep_s``
inside every communication step (velocities first, then positions).

Two contact modes (Integer parameter ``contact_mode``):

* ``0`` — force in: input ``contact_force_N`` [N] (force of the wire on the head, pushing the head
  down when positive) held constant over the step; output ``head_height_m``.
* ``1`` — displacement in: input ``wire_height_m`` [m]; the FMU applies the penalty law
  ``F = penalty_stiffness·max(0, y_head − wire_height_m)`` at every sub-step and outputs the force
  of the last sub-step as ``force_on_wire_N``.

Kinematics: parameters ``train_speed_kmh`` [km/h] (default 0: a scenario must map it, see
``mapping.speed``) and ``start_position_m`` [m]; output ``position_m`` = start_position_m +
v·(t − t_start) [m] at the end of every step.

Initialisation: in ``exit_initialization_mode`` the model sets its static equilibrium, in mode 0
under the contact force present at its input, in mode 1 pressed against ``wire_height_m`` with
the penalty law.  Heights are upward positive; in mode 0 the zero is the unloaded rest position.
"""

from __future__ import annotations

import math

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real

_PARAMETERS = (
    # name, default, description
    ("mass_head", 7.2, "head mass [kg]"),
    ("stiff_head", 4200.0, "head suspension stiffness [N/m]"),
    ("damp_head", 10.0, "head suspension damping [N s/m]"),
    ("mass_frame", 15.0, "frame mass [kg]"),
    ("stiff_frame", 50.0, "frame stiffness [N/m]"),
    ("damp_frame", 90.0, "frame damping [N s/m]"),
    ("mass_base", 0.0, "base mass [kg], 0 = two stages"),
    ("stiff_base", 0.0, "base stiffness [N/m]"),
    ("damp_base", 0.0, "base damping [N s/m]"),
    ("uplift_force_N", 120.0, "static uplift force on the lowest stage [N]"),
    ("penalty_stiffness", 50e3, "contact stiffness in contact_mode 1 [N/m]"),
    ("max_substep_s", 1e-4, "largest internal integration step [s]"),
    ("train_speed_kmh", 0.0, "train speed [km/h]"),
    ("start_position_m", 0.0, "position along the line at the start time [m]"),
)


class ThreeStagePanto(Fmi2Slave):
    """Three-stage lumped-mass pantograph with vendor-style variable names (see module doc)."""

    author = "modalcat tests"
    description = "Independent 3-stage lumped pantograph (test FMU)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name, default, _ in _PARAMETERS:
            setattr(self, name, default)
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))
        self.contact_mode = 0
        self.register_variable(Integer("contact_mode", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed))
        self.contact_force_N = 0.0
        self.wire_height_m = 0.0
        self.register_variable(Real("contact_force_N", causality=Fmi2Causality.input))
        self.register_variable(Real("wire_height_m", causality=Fmi2Causality.input))
        self.head_height_m = 0.0
        self.head_velocity_mps = 0.0
        self.force_on_wire_N = 0.0
        self.frame_height_m = 0.0
        self.position_m = 0.0
        self._t_start = self._t = 0.0
        for name in ("head_height_m", "head_velocity_mps", "force_on_wire_N", "frame_height_m",
                     "position_m"):
            self.register_variable(Real(name, causality=Fmi2Causality.output,
                                        initial=Fmi2Initial.exact))
        self._y = [0.0, 0.0, 0.0]
        self._v = [0.0, 0.0, 0.0]

    # -- model -------------------------------------------------------------------------------
    def _stages(self) -> int:
        return 3 if self.mass_base > 0.0 else 2

    def _spring_forces(self, y, v):
        """Net spring/damper/uplift force on every mass (without the contact force)."""
        m = self._stages()
        k = (self.stiff_head, self.stiff_frame, self.stiff_base)
        c = (self.damp_head, self.damp_frame, self.damp_base)
        f = [0.0, 0.0, 0.0]
        for i in range(m):
            # element i joins mass i to mass i+1 (or to the roof for the last one)
            dy = y[i] - (y[i + 1] if i + 1 < m else 0.0)
            dv = v[i] - (v[i + 1] if i + 1 < m else 0.0)
            s = k[i] * dy + c[i] * dv
            f[i] -= s
            if i + 1 < m:
                f[i + 1] += s
        f[m - 1] += self.uplift_force_N
        return f

    def _static(self, contact_force: float) -> None:
        """Static equilibrium with *contact_force* pressing the head down."""
        m = self._stages()
        k = (self.stiff_head, self.stiff_frame, self.stiff_base)
        # element i carries the load of masses 0..i: -F on every element above the uplift,
        # the last one carries uplift - F
        y = [0.0, 0.0, 0.0]
        below = 0.0
        for i in reversed(range(m)):
            tension = (self.uplift_force_N - contact_force) if i == m - 1 else -contact_force
            below += tension / k[i]
            y[i] = below
        self._y = y
        self._v = [0.0, 0.0, 0.0]

    def _static_pressed(self, wire: float) -> None:
        """Static equilibrium pressed on a wire at height *wire* with the penalty law."""
        # F = kc (y0 - wire) and y0 = a - F*b (linear in F): solve once
        self._static(0.0)
        a = self._y[0]
        self._static(1.0)
        b = a - self._y[0]
        kc = self.penalty_stiffness
        force = max(0.0, kc * (a - wire) / (1.0 + kc * b))
        self._static(force)
        self.force_on_wire_N = force

    def _publish(self) -> None:
        self.position_m = self.start_position_m + self.train_speed_kmh / 3.6 * (self._t -
                                                                                self._t_start)
        self.head_height_m = self._y[0]
        self.head_velocity_mps = self._v[0]
        self.frame_height_m = self._y[1]

    # -- FMI ---------------------------------------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        self._t_start = self._t = float(start_time)

    def exit_initialization_mode(self):
        if self.contact_mode == 1:
            self._static_pressed(self.wire_height_m)
        else:
            self._static(self.contact_force_N)
            self.force_on_wire_N = self.contact_force_N
        self._publish()

    def do_step(self, current_time: float, step_size: float) -> bool:
        if not step_size > 0.0:
            raise ValueError(f"ThreeStagePanto: step_size = {step_size!r} must be > 0")
        m = self._stages()
        mass = (self.mass_head, self.mass_frame, self.mass_base)
        n_sub = max(1, math.ceil(step_size / self.max_substep_s - 1e-9))
        dt = step_size / n_sub
        y, v = list(self._y), list(self._v)
        mode1 = self.contact_mode == 1
        force = self.contact_force_N
        for _ in range(n_sub):
            if mode1:
                force = self.penalty_stiffness * max(0.0, y[0] - self.wire_height_m)
            f = self._spring_forces(y, v)
            f[0] -= force
            for i in range(m):
                v[i] += dt * f[i] / mass[i]
            for i in range(m):
                y[i] += dt * v[i]
        if mode1:
            force = self.penalty_stiffness * max(0.0, y[0] - self.wire_height_m)
        self._y, self._v = y, v
        self._t = current_time + step_size
        self.force_on_wire_N = force
        if not math.isfinite(y[0]):
            raise FloatingPointError(f"ThreeStagePanto diverged at t={current_time:.6f} s")
        self._publish()
        return True
