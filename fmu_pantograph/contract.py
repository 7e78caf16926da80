"""The variable contract of LumpedPantograph.fmu (the table of its variables in value-reference
order: :data:`TABLE`, :func:`variables`) and the penalty contact law.

Pure Python, no imports: the slave, the core, the master, the scenario reader and the SSP export
all import these names, and `modalcat build` ships this file inside the FMU
(docs/architecture.md §2).  Heights are in the catenary's frame: relative to the nominal
contact-wire height, upward positive [m].
"""

MODEL = "LumpedPantograph"
#: Parameters of the lumped-mass core (SI units; stage 1 = head, m3 = 0: two stages).
CORE_PARAMETERS = ("m1", "k1", "c1", "m2", "k2", "c2", "m3", "k3", "c3", "F_static", "c_aero",
                   "speed_kmh")
#: Every parameter of the FMU.
PARAMETERS = CORE_PARAMETERS + ("x0", "contact_stiffness", "internal_contact")
#: Parameters a scenario's [pantograph.params] may override (speed and x0 come from the scenario).
OVERRIDABLE = tuple(p for p in CORE_PARAMETERS if p != "speed_kmh") + ("contact_stiffness",)
INPUTS = ("w_wire", "F_contact_in")
#: Optional parameter (this FMU has it; a contract FMU need not): with internal contact, meet
#: the wire at its height extrapolated from the last two w_wire inputs (default true).
EXTRAPOLATE_WIRE = "extrapolate_wire"
#: Optional output (this FMU has it): F_contact extrapolated to the next communication point,
#: the catenary's force input in a Jacobi master.
FORCE_NEXT = "F_contact_next"
OUTPUTS = ("x", "y_head", "v_head", "F_contact")
#: Penalty contact stiffness k_c when nothing overrides it [N/m].
DEFAULT_CONTACT_STIFFNESS = 50e3
#: Largest |w_wire| the FMU accepts [m]: a pantograph's whole working range.
W_MAX_M = 3.0


def penalty_force(y_head: float, w_wire: float, k_c: float) -> float:
    """Penalty contact law ``F = k_c·max(0, y_head − w_wire)`` [N]: >= 0, pushes the head down
    and the wire up; 0 when the head [m] is below the wire [m]; k_c [N/m]."""
    gap = y_head - w_wire
    return k_c * gap if gap > 0.0 else 0.0


# --- the variable table -----------------------------------------------------------------------
#: The columns of a row of :data:`TABLE`. ``causality``, ``variability`` and ``type`` are FMI
#: 2.0 names; ``unit`` is also written at the end of the description ("... [m]"; "-": none);
#: ``start`` is the value the slave starts with (the modelDescription's start; None: the slave
#: sets it, the reference pantograph's value for CORE_PARAMETERS, computed for the calculated
#: parameters). Every output is ``initial = exact``.
COLUMNS = ("name", "causality", "variability", "type", "unit", "start", "description")

#: The variables in value-reference order (value reference = position): append new variables at
#: the end, so the references of the others stay. "{F_MAX_N:g}" in a description is the
#: force-input limit of the slave (:func:`variables`).
TABLE = (
    ("m1", "parameter", "fixed", "Real", "kg", None, "head mass (stage 1)"),
    ("k1", "parameter", "fixed", "Real", "N/m", None, "head suspension stiffness, stage 1 to 2"),
    ("c1", "parameter", "fixed", "Real", "N s/m", None, "head suspension damping, stage 1 to 2"),
    ("m2", "parameter", "fixed", "Real", "kg", None, "stage 2 (frame) mass"),
    ("k2", "parameter", "fixed", "Real", "N/m", None,
     "stage 2 stiffness (to ground if m3 = 0, else to stage 3)"),
    ("c2", "parameter", "fixed", "Real", "N s/m", None, "stage 2 damping"),
    ("m3", "parameter", "fixed", "Real", "kg", None, "stage 3 mass (0 = two stages)"),
    ("k3", "parameter", "fixed", "Real", "N/m", None, "stage 3 stiffness to ground"),
    ("c3", "parameter", "fixed", "Real", "N s/m", None, "stage 3 damping to ground"),
    ("F_static", "parameter", "fixed", "Real", "N", None,
     "static uplift force on the lowest stage"),
    ("c_aero", "parameter", "fixed", "Real", "N s2/m2", None,
     "aerodynamic uplift coefficient, F = c_aero v^2 on the lowest stage"),
    ("speed_kmh", "parameter", "fixed", "Real", "km/h", None, "train speed, x = x0 + v t"),
    ("x0", "parameter", "fixed", "Real", "m", 0.0, "position along the section at the start time"),
    ("contact_stiffness", "parameter", "fixed", "Real", "N/m", DEFAULT_CONTACT_STIFFNESS,
     "penalty contact stiffness k_c (also used for the static start)"),
    ("internal_contact", "parameter", "fixed", "Boolean", "-", True,
     "true (default: alone, the FMU rests against a wire at w_wire = 0): F_contact = k_c "
     "max(0, y_head - w_wire) solved in the step; false: F_contact = F_contact_in"),
    ("w_wire", "input", "continuous", "Real", "m", 0.0,
     f"contact-wire height under the head, upward positive; |w_wire| <= {W_MAX_M:g} m"),
    ("F_contact_in", "input", "continuous", "Real", "N", 0.0,
     "contact force on the head at the end of the step (>= 0 pushes the head down), used when "
     "internal_contact = false; |F_contact_in| <= {F_MAX_N:g} N"),
    ("x", "output", "continuous", "Real", "m", 0.0, "position along the section, x0 + v t"),
    ("y_head", "output", "continuous", "Real", "m", 0.0, "head height, upward positive"),
    ("v_head", "output", "continuous", "Real", "m/s", 0.0,
     "head vertical velocity, upward positive"),
    ("F_contact", "output", "continuous", "Real", "N", 0.0,
     "contact force between head and wire at the end of the step (>= 0: pressing)"),
    ("F_static_contact", "calculatedParameter", "fixed", "Real", "N", None,
     "static law: static contact force against a rigid wire at the nominal height, for the "
     "catenary's F_static_k"),
    ("k_static", "calculatedParameter", "fixed", "Real", "N/m", None,
     "static law: decrease of the static contact force per metre of wire height, for the "
     "catenary's k_static_k"),
    ("extrapolate_wire", "parameter", "fixed", "Boolean", "-", True,
     "with internal_contact: true (default) meets the wire at the end of the step at w_wire + h "
     "(w_wire - w_wire_prev) / h_prev, its height extrapolated along the head's path from the "
     "last two inputs (the coupling error is then second order in h); false holds it at w_wire"),
    ("F_contact_next", "output", "continuous", "Real", "N", 0.0,
     "F_contact extrapolated to the end of the next step, max(0, 2 F(t) - F(t - h)): the "
     "catenary's F_k input for a Jacobi master, which steps the catenary from t to t + h with "
     "the values of t"),
    ("n_errors", "output", "discrete", "Integer", "-", 0,
     "number of calls this instance refused since fmi2Instantiate (a step refused or failed, a "
     "bad parameter, a call out of order), each logged; for masters that carry on after a "
     "failed fmi2DoStep"),
)


def variables(f_max_n: float) -> list[tuple]:
    """The rows (:data:`COLUMNS`) of every variable in value-reference order; f_max_n [N] is the
    largest |force input| the slave accepts (fmi_support.F_MAX_N), quoted in the descriptions."""
    return [(*row[:-1], row[-1].format(F_MAX_N=f_max_n)) for row in TABLE]
