"""LumpedPantograph.fmu: FMI 2.0 co-simulation slave around the fmu_pantograph core (pythonfmu).

Thin adapter: registers the fmu_pantograph/contract.py variables, copies inputs in, steps the core, copies
outputs out.  The core is built in exit_initialization_mode, after the master set the parameters.
Error reporting and the pythonfmu 0.7.0 work-arounds: fmu_pantograph/fmi_support.py, a copy of
fmi_slave/fmi_support.py that `modalcat build` ships in this FMU (the two FMUs share no module).
"""
from __future__ import annotations

import math
import weakref

from fmu_pantograph import LumpedPantograph as _Core
from fmu_pantograph import PantographParams, load_pantograph
from fmu_pantograph.contract import CORE_PARAMETERS as _CORE_PARAMS
from fmu_pantograph.contract import FORCE_NEXT, OUTPUTS, W_MAX_M, variables
from fmu_pantograph.fmi_support import F_MAX_N, SlaveSupport, check_value, hook_exit


class LumpedPantograph(SlaveSupport):
    """Lumped-mass pantograph (2 or 3 stages, Newmark), optionally with the penalty contact inside."""

    STATE_KEY = "~lumpedpantograph core"
    author = "modalcat"
    description = ("Lumped-mass pantograph (stage 1 = head), Newmark average acceleration; "
                   "heights relative to the nominal contact-wire height, upward positive")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        ref = load_pantograph(None)
        for name in _CORE_PARAMS:        # their start: the reference pantograph's values
            setattr(self, name, float(getattr(ref, name)))
        self._w_hist = None               # (w_wire, dt) of the last internal-contact step
        self._F_before = None             # F_contact at the start of the last step [N]
        self._core = None
        self._seat_pending = False
        self._t_start = 0.0
        self._time = 0.0
        getters = {name: self._output_getter(name) for name in OUTPUTS + (FORCE_NEXT,)}
        getters.update(F_static_contact=self._law_getter(0), k_static=self._law_getter(1))
        self.register_table(variables(F_MAX_N), getters)
        hook_exit(self.modelName)

    # --- FMI plumbing ---------------------------------------------------------------------
    def _init_outputs(self) -> None:
        self._build()

    def _initialize(self) -> str | None:
        """Build and start; if w_wire was not set before, the pantograph takes its static seat
        against the first w_wire it is given, at its first step (a master that exchanges nothing
        during initialisation then starts it on the wire's static height)."""
        msg = self._build()
        self._seat_pending = msg is None and not self._was_set("w_wire")
        return msg

    def _law_getter(self, i: int):
        """Getter of the static law (F0 [N], k [N/m]): F = F0 - k w against a rigid wire at
        height w (two static seats 5 cm apart; the law is linear while in contact); NaN while
        the parameters are not valid."""
        ref = weakref.ref(self)

        def get() -> float:
            slave = ref()
            if slave._build(dry=True) is not None:
                return math.nan
            core = _Core(slave._params)
            f0 = core.set_static(0.0, slave.contact_stiffness)
            return f0 if i == 0 else (f0 - core.set_static(0.05, slave.contact_stiffness)) / 0.05
        return get

    def _build(self, dry: bool = False) -> str | None:
        """Build the core from the parameters and set it static against w_wire; None or a message
        (dry: only check, keeping the parameters in self._params)."""
        values = {}
        for name in _CORE_PARAMS:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                return f"parameter {name} = {v!r}: must be a finite number"
            values[name] = float(v)
        try:
            params = PantographParams(**values).validate()
        except ValueError as exc:
            return f"parameter {exc}"
        kc = self.contact_stiffness
        if not (isinstance(kc, (int, float)) and math.isfinite(kc) and kc > 0):
            return f"parameter contact_stiffness = {kc!r}: must be finite and > 0 N/m"
        if not (isinstance(self.x0, (int, float)) and math.isfinite(self.x0)):
            return f"parameter x0 = {self.x0!r}: must be finite"
        msg = self._check_inputs()
        if msg is not None or dry:
            self._params = params
            return msg
        core = _Core(params)
        core.set_static(w_wire=float(self.w_wire), k_contact=float(kc))
        self._core, self._w_hist, self._F_before = core, None, None
        self._fixed()
        self._outputs()
        return None

    def _fixed(self) -> None:
        """The parameters the step loop uses, converted once (fixed after initialisation)."""
        self._x0, self._v = float(self.x0), float(self.speed_kmh) / 3.6
        self._kc, self._internal = float(self.contact_stiffness), bool(self.internal_contact)
        self._extrapolate = bool(self.extrapolate_wire)

    def _outputs(self) -> None:
        core = self._core
        self.y_head = core.y_head
        self.v_head = core.v_head
        self.F_contact = F = core.F_contact
        self.F_contact_next = F if self._F_before is None else max(0.0, 2.0 * F - self._F_before)
        self.x = self._x0 + self._v * (self._time - self._t_start)

    def _advance(self, dt: float) -> None:
        if self._seat_pending:
            self._core.set_static(w_wire=float(self.w_wire), k_contact=self._kc)
            self._seat_pending = False
        if self._internal:
            self._step_internal(dt)
        else:
            self._F_before = self._core.F_contact
            self._core.step(dt, self.F_contact_in)

    def _step_internal(self, dt: float) -> None:
        """A step of dt [s] with the penalty contact inside, against w_wire (extrapolated over
        the step from the last two if extrapolate_wire)."""
        core = self._core
        self._F_before = core.F_contact
        w, hist = float(self.w_wire), self._w_hist
        rate = (w - hist[0]) / hist[1] if self._extrapolate and hist is not None else 0.0
        core.step_internal(dt, w, self._kc, rate)
        self._w_hist = (w, dt)

    def _step_fast(self, t, dt) -> bool:
        """The usual step with the contact inside, seated (FAST_PATHS): the checked path's
        tests (_usual_time, _check_inputs), then _advance's and _outputs' work; the same numbers
        as the checked path (tests/test_fmi_slave_fast_paths.py)."""
        if not (self.FAST_PATHS and self._usual_time(t, dt) and self._internal
                and not self._seat_pending and self._check_inputs() is None):
            return False
        t, dt = float(t), float(dt)
        self._step_internal(dt)
        self._time = t + dt
        self._outputs()
        return True

    def _ready(self) -> bool:
        return self._core is not None

    def _check_inputs(self) -> str | None:
        """None, or why an input (finite, within its physical bound) cannot be taken."""
        w, F = self.w_wire, self.F_contact_in
        if abs(w) <= W_MAX_M and abs(F) <= F_MAX_N:    # the usual case (NaN fails it too)
            return None
        return (check_value("input", "w_wire", w, -W_MAX_M, W_MAX_M, "m")
                or check_value("input", "F_contact_in", F, -F_MAX_N, F_MAX_N, "N"))

    # --- FMU state ------------------------------------------------------------------------
    def _core_state(self) -> dict:
        return {"core": None if self._core is None else self._core.get_state(),
                "time": self._time, "t_start": self._t_start, "seat": self._seat_pending,
                "w_hist": self._w_hist, "F_before": self._F_before}

    def _restore_core(self, extra: dict) -> None:
        self._time, self._t_start = float(extra["time"]), float(extra["t_start"])
        self._seat_pending = bool(extra.get("seat", False))
        hist = extra.get("w_hist")
        self._F_before = extra.get("F_before")
        self._w_hist = None if hist is None else (float(hist[0]), float(hist[1]))
        if extra["core"] is None:
            self._core = None
            return
        values = {name: float(getattr(self, name)) for name in _CORE_PARAMS}
        if self._core is None or self._core.params != PantographParams(**values):
            self._core = _Core(PantographParams(**values).validate())
        self._core.set_state(extra["core"])
        self._fixed()
