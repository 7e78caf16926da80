"""The variable contract of LumpedPantograph.fmu and the penalty contact law.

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


def penalty_force(y_head: float, w_wire: float, k_c: float) -> float:
    """Penalty contact law ``F = k_c·max(0, y_head − w_wire)`` [N]: >= 0, pushes the head down
    and the wire up; 0 when the head [m] is below the wire [m]; k_c [N/m]."""
    gap = y_head - w_wire
    return k_c * gap if gap > 0.0 else 0.0
