"""ModalCatenary.fmu: FMI 2.0 co-simulation slave around the fmu_catenary core (pythonfmu).

Thin adapter: registers the fmu_catenary/contract.py variables, copies inputs in, steps the core, copies
outputs out.  The modal basis is built in exit_initialization_mode, after the master set the
parameters; the catenary then starts in static equilibrium under the forces F_k set before
exitInitializationMode (CatenaryModel.set_static_contact: with F_k = 0 that is the dead-load state),
or, for a pantograph k whose static law is given (F_static_k > 0) or whose F_k was not set, under
the force of that law in joint equilibrium with the wire.
do_step(t, h) takes the current inputs x_k, F_k as their values at the END of the step t + h.
``catenary_file`` may also be a line file of several tension sections (fmu_catenary.line), and
``contact_on_catenary`` = true replaces the force inputs F_k by the head heights y_k: the penalty
contact (``contact_stiffness`` per wire) is then solved with the catenary step (docs/lines.md).
Error reporting and the pythonfmu 0.7.0 work-arounds: fmi_slave/fmi_support.py.
"""
from __future__ import annotations

import math
import operator

import numpy as np

from fmu_catenary.contract import N_MAX, F_contact, variables, vy, y
from fmu_catenary.line import LineModel, PenaltyHeads, as_line, build_model, load_description
from pythonfmu.enums import Fmi2Causality

from fmu_catenary.fmi_support import F_MAX_N, INITIALIZATION, SlaveSupport, check_value, hook_exit


class ModalCatenary(SlaveSupport):
    """Modal catenary (contact wire + messenger, droppers, registration arms) for 1-4 pantographs."""

    STATE_KEY = "~modalcatenary core"
    author = "modalcat"
    description = ("Modal pantograph-catenary model: contact wire and messenger as tensioned "
                   "beams in modal coordinates, droppers with a compression limit; heights "
                   "relative to the nominal contact-wire height, upward positive")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # the outputs of n contact points, in the order _outputs sets them: w_1..w_n,
        # v_1..v_n, F_contact_1..n, F_contact_1..n_wire1, .._wire2, .._next
        self._out_names = {n: [f"{name}_{k}" for name in ("w", "v") for k in range(1, n + 1)]
                           + [F_contact(k, part) for part in ("", "_wire1", "_wire2", "_next")
                              for k in range(1, n + 1)] for n in range(1, N_MAX + 1)}
        self._F_prev = None      # total forces of the previous communication point
        self._y_hist = None      # (heads y_k, dt) of the last catenary-side contact step
        self._input_getter = (None, None)   # (n, getter of x_1..x_n, F_1..F_n)
        self._x_names = [f"x_{k}" for k in range(1, N_MAX + 1)]
        self._F_names = [f"F_{k}" for k in range(1, N_MAX + 1)]
        self._y_names = [y(k) for k in range(1, N_MAX + 1)]
        self._vy_names = [vy(k) for k in range(1, N_MAX + 1)]
        self._y = [0.0]
        self._arms = None
        self._model = None
        self._line = False          # the model is a LineModel (several tension sections)
        self._one = False           # one contact point, forces given (FAST_PATHS): _step_fast
        self._built_with = None
        self._time = 0.0
        # outputs read in initialization mode see the static start (SlaveSupport._output_getter)
        self.register_table(variables(F_MAX_N), {name: self._output_getter(name)
                                                 for name in self._out_names[N_MAX]})
        hook_exit(self.modelName)

    # --- FMI plumbing ---------------------------------------------------------------------
    def _init_outputs(self) -> None:
        """Static start for the parameters and inputs set so far (the modal basis is built on
        first use and reused at exit unless a parameter changes)."""
        if self._check_parameters() is None and self._check_inputs() is None:
            self._start()

    def _initialize(self) -> str | None:
        msg = self._check_parameters() or self._check_inputs()
        if msg is None:
            self._start()
        return msg

    def _start(self) -> None:
        """Build the model (if needed) and put it in static equilibrium: contact point k at x_k,
        or x0_k if x_k was not set, under the force F_k, or, if F_static_k > 0 or F_k was not
        set, the force of the static law F_static_k - k_static_k w_k in equilibrium with the wire
        (one linear solve: the static wire is linear, w = w0 + C F). A given law wins over an F_k
        set during initialisation: a master's exchange there (one pass in libcosim and ecospy)
        has not converged, the law is its fixed point. The inputs not used take those values."""
        self._build()
        self._arms, self._y_hist = None, None
        n = self.n_pantographs
        self._one = n == 1 and not self._line and not self.contact_on_catenary and self.FAST_PATHS
        for k in range(1, n + 1):
            if not self._was_set(f"x_{k}"):
                setattr(self, f"x_{k}", float(getattr(self, f"x0_{k}")))
        law = [k - 1 for k in range(1, n + 1)
               if not self._was_set(f"F_{k}") or getattr(self, f"F_static_{k}") > 0.0]
        if law:
            x = [getattr(self, f"x_{k}") for k in range(1, n + 1)]
            F = np.array([getattr(self, f"F_{k}") for k in range(1, n + 1)], dtype=float)
            f0 = np.array([getattr(self, f"F_static_{k}") for k in range(1, n + 1)], dtype=float)
            ks = np.array([getattr(self, f"k_static_{k}") for k in range(1, n + 1)], dtype=float)
            w0, C = self._model.static_compliance(x)
            active = law
            for _ in range(n):          # pantographs whose law gives F < 0 leave the wire: F = 0
                F[law] = 0.0
                if active:
                    A = np.eye(len(active)) + ks[active, None] * C[np.ix_(active, active)]
                    F[active] = np.linalg.solve(A, f0[active] - ks[active] * (w0[active]
                                                                              + C[active] @ F))
                if F.min() >= 0.0:
                    break
                active = [i for i in active if F[i] > 0.0]
            for i, f in enumerate(np.maximum(F, 0.0).tolist()):
                setattr(self, f"F_{i + 1}", f)
        msg = self._check_inputs()
        if msg is not None:
            raise ValueError(msg)
        model = self._model
        if isinstance(model, LineModel):
            model.k_split = float(self.contact_stiffness)
        if self.contact_on_catenary and not any(f > 0 for f in self._xF[1]):
            model.set_static_heads(self._xF[0], self._y, float(self.contact_stiffness))
        else:             # catenary-side contact with start forces F_k > 0: static under them
            model.set_static_contact(*self._xF)
        self._outputs()

    def _check_parameters(self) -> str | None:
        n = self.n_pantographs
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= N_MAX:
            return f"parameter n_pantographs = {n!r}: must be an integer 1-{N_MAX}"
        f = self.f_cutoff_hz
        if not (isinstance(f, (int, float)) and math.isfinite(f) and f > 0):
            return f"parameter f_cutoff_hz = {f!r}: must be finite and > 0 Hz"
        for name in ("uplift_start_m", "uplift_end_m"):
            if not math.isfinite(getattr(self, name)):
                return f"parameter {name} = {getattr(self, name)!r}: must be finite"
        if not isinstance(self.catenary_file, str):
            return f"parameter catenary_file = {self.catenary_file!r}: must be a string"
        for k in range(1, n + 1):
            msg = (check_value("parameter", f"x0_{k}", getattr(self, f"x0_{k}"), -math.inf,
                               math.inf, "m")
                   or check_value("parameter", f"F_static_{k}", getattr(self, f"F_static_{k}"),
                                  0.0, F_MAX_N, "N")
                   or check_value("parameter", f"k_static_{k}", getattr(self, f"k_static_{k}"),
                                  0.0, math.inf, "N/m"))
            if msg is not None:
                return msg
        kc = self.contact_stiffness
        if isinstance(kc, bool) or not isinstance(kc, (int, float)) or not (math.isfinite(kc) and kc > 0):
            return f"parameter contact_stiffness = {kc!r}: must be finite and > 0 N/m"
        return None

    def _build(self) -> None:
        """(Re)build the modal model for the current parameters; raises on a bad catenary."""
        key = (self.catenary_file, float(self.f_cutoff_hz), int(self.n_pantographs),
               bool(self.contact_on_catenary))
        if self._model is not None and self._built_with == key:
            return
        try:
            desc = load_description(self.catenary_file or None)    # a catenary or a line
            model = build_model(as_line(desc) if key[3] else desc, key[1], key[2])
        except ValueError as exc:  # CatenaryInputError names file, key and value
            raise ValueError(f"parameter catenary_file = {self.catenary_file!r}: {exc}") from None
        self._model, self._built_with = model, key
        self._line = isinstance(model, LineModel)
        self.section_start, self.section_end = model.section_start_m, model.section_end_m
        self.wave_speed = model.wave_speed_mps
        self.n_modes_contact, self.n_modes_messenger = model.n_modes_contact, model.n_modes_messenger

    def _check_inputs(self) -> str | None:
        """None if the inputs of the served pantographs are finite (they are then kept in
        self._xF for the step), else the message naming the first bad one. One contact point
        with forces given (FAST_PATHS): its two inputs tested at once."""
        n = self.n_pantographs
        if n == 1 and not self.contact_on_catenary and self.FAST_PATHS:
            x, F = self.x_1, self.F_1
            if math.isfinite(x) and -F_MAX_N <= F <= F_MAX_N:     # NaN fails too
                self._xF = ((x,), (F,))
                self._y = self._vy = (0.0,)
                return None
        if self._input_getter[0] != n:
            self._input_getter = (n, operator.attrgetter(*self._x_names[:n], *self._F_names[:n]))
        xF = self._input_getter[1](self)    # x_1..x_n, F_1..F_n: floats set by fmi2SetReal
        F = xF[n:]
        if self.contact_on_catenary:
            ys = [getattr(self, name) for name in self._y_names[:n]]
            vys = [getattr(self, name) for name in self._vy_names[:n]]
            total = sum(xF) + sum(ys) + sum(vys)
        else:
            ys = vys = (0.0,)
            total = sum(xF)
        if not (math.isfinite(total) and -F_MAX_N <= min(F) and max(F) <= F_MAX_N):
            for k in range(1, n + 1):
                msg = (check_value("input", f"x_{k}", getattr(self, f"x_{k}"), -math.inf,
                                   math.inf, "m")
                       or check_value("input", f"F_{k}", getattr(self, f"F_{k}"), -F_MAX_N,
                                      F_MAX_N, "N")
                       or check_value("input", f"y_{k}", getattr(self, f"y_{k}"), -math.inf,
                                      math.inf, "m")
                       or check_value("input", f"vy_{k}", getattr(self, f"vy_{k}"), -math.inf,
                                      math.inf, "m/s"))
                if msg is not None:
                    return msg
        self._xF = (xF[:n], F)
        self._y, self._vy = ys, vys
        return None

    def _outputs(self) -> None:
        """The outputs after a step (or at the static start) from one probe of the model: per
        contact point in one update of the instance's attributes (names per contact-point
        count: self._out_names); one contact point on one section (FAST_PATHS) by plain
        attribute stores, the same values without the lists."""
        model = self._model
        if len(self._xF[0]) == 1 and not self._line and self.FAST_PATHS:
            self._outputs_one(self._xF[1][0], *model.probe_one(self._xF[0], self._uplift_arms()))
            return
        w, v, uplift = model.probe(self._xF[0], self._uplift_arms())
        if self._line:          # per pantograph its first and second wire's force, their sum
            F1, F2 = zip(*model.F_wire.tolist())
            F = [a + b for a, b in zip(F1, F2)]
        else:
            F = F1 = list(self._xF[1])
            F2 = [0.0] * len(F)
        prev = F if self._F_prev is None or self._mode == INITIALIZATION else self._F_prev
        self._F_prev = F
        vars(self).update(zip(self._out_names[len(F)], [
            *w.tolist(), *v.tolist(), *F, *F1, *F2, *[2.0 * f - p for f, p in zip(F, prev)]]))
        uplift = uplift.tolist()
        self.uplift_max = max(uplift) if uplift else 0.0
        self.n_slack = slack = model.n_slack
        self.n_slack_real = float(slack)

    def _outputs_one(self, f: float, w: float, v: float, uplift_max: float) -> None:
        """_outputs of one contact point on one section (FAST_PATHS): its force f [N], the wire
        height w [m] and rate v [m/s] there and the largest uplift [m], by plain stores."""
        prev = f if self._F_prev is None or self._mode == INITIALIZATION else self._F_prev[0]
        self._F_prev = [f]
        self.w_1, self.v_1, self.uplift_max = w, v, uplift_max
        self.F_contact_1 = self.F_contact_1_wire1 = f
        self.F_contact_1_wire2 = 0.0
        self.F_contact_1_next = 2.0 * f - prev
        self.n_slack = slack = self._model.n_slack
        self.n_slack_real = float(slack)

    def _step_fast(self, t, dt) -> bool:
        """The usual step of one contact point with its force given (FAST_PATHS): the checked
        path's tests (_usual_time, _check_inputs), the step and the probe of its outputs in one
        call (CatenaryModel.step_probe), the outputs stored at once; the same numbers as the
        checked path (tests/test_fmi_slave_fast_paths.py)."""
        if not (self._one and self._usual_time(t, dt) and self._check_inputs() is None):
            return False
        t, dt = float(t), float(dt)
        (x,), (f,) = self._xF
        w, v, uplift_max = self._model.step_probe(dt, x, f, self._uplift_arms())
        self._time = t + dt
        self._outputs_one(f, w, v, uplift_max)
        return True

    def _uplift_arms(self) -> np.ndarray:
        """Indices of the registration arms in [uplift_start_m, uplift_end_m] (kept)."""
        if self._arms is None:
            x = self._model.support_x
            self._arms = np.nonzero((x >= self.uplift_start_m) & (x <= self.uplift_end_m))[0]
        return self._arms

    def _advance(self, dt: float) -> None:
        if self.contact_on_catenary:
            n, hist = len(self._y), self._y_hist
            if not self.extrapolate_heads:
                heads = [a + b * dt for a, b in zip(self._y, self._vy)]
            elif hist is None:                     # the first step: no history yet
                heads = list(self._y)
            else:
                heads = [a + (a - b) * dt / hist[1] for a, b in zip(self._y, hist[0])]
            self._y_hist = (list(self._y), dt)
            self._model.step(dt, self._xF[0], contact=PenaltyHeads(
                heads, [0.0] * n, [float(self.contact_stiffness)] * n))
        else:
            self._model.step(dt, *self._xF)

    def _ready(self) -> bool:
        return self._model is not None

    # --- FMU state ------------------------------------------------------------------------
    def _core_state(self) -> dict:
        return {"core": None if self._model is None else self._model.get_state(), "time": self._time,
                "F_prev": self._F_prev, "y_hist": self._y_hist}

    def _set_fmu_state(self, state):
        """Restore a state, refusing one of an instance with other parameters (another
        catenary, cutoff, pantograph count ...) once this one is initialised: its modal
        coordinates belong to another model. The instance then goes on unchanged."""
        msg = self._foreign_state(state)
        if msg is not None:
            self._raise_to_host(f"fmi2SetFMUstate: {msg}")
        super()._set_fmu_state(state)

    def _foreign_state(self, state) -> str | None:
        """None, or why ``state`` cannot be restored into this initialised instance."""
        if self._model is None or not isinstance(state, dict):
            return None                   # not built yet: the state brings its parameters
        for var in self.vars.values():
            if var.causality == Fmi2Causality.parameter and var.name in state:
                mine, theirs = getattr(self, var.name), state[var.name]
                if mine != theirs:
                    return (f"the state is of an instance with parameter {var.name} = "
                            f"{theirs!r}, this one has {mine!r}: a state can be restored only "
                            "into an instance of the same parameters; state not restored")
        return None

    def _restore_core(self, extra: dict) -> None:
        self._arms = None                 # the uplift arms of the restored model
        self._time = float(extra["time"])
        self._F_prev = extra.get("F_prev")
        hist = extra.get("y_hist")
        self._y_hist = None if hist is None else ([float(v) for v in hist[0]], float(hist[1]))
        if extra["core"] is None:
            self._model = None
            return
        msg = self._check_parameters()
        if msg is not None:
            raise ValueError(msg)
        self._build()
        self._model.set_state(extra["core"])
