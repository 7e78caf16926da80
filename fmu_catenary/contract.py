"""The variable contract of ModalCatenary.fmu (FMI 2.0 co-simulation): names, limits, defaults.

Pure Python, no imports: the slave, the master, the scenario reader and the SSP export all import
these names, and `modalcat build` ships this file inside the FMU (docs/architecture.md §2).

Parameters ``catenary_file`` (String; "" = the built-in EN 50318:2002 reference catenary),
``f_cutoff_hz`` [Hz], ``n_pantographs`` (1..N_MAX); optional ``uplift_start_m``/``uplift_end_m``
[m] (registration arms counted by ``uplift_max``).  For contact point k = 1..N_MAX: inputs
``x_k`` [m] (position along the section) and ``F_k`` [N] (contact force on the wire, upward
positive); outputs ``w_k`` [m] (wire height at x_k relative to the nominal height, static sag
included, upward positive) and ``v_k`` [m/s].

Lines and catenary-side contact (docs/lines.md): ``catenary_file`` may be a line file; parameters
``contact_on_catenary`` (Boolean) and ``contact_stiffness`` [N/m]; inputs ``y_k`` [m] (head
height) and ``vy_k`` [m/s] (head velocity); outputs ``F_contact_k``, ``F_contact_k_wire1``,
``F_contact_k_wire2`` and ``F_contact_k_next`` [N].
"""

MODEL = "ModalCatenary"
#: Contact points one instance serves.
N_MAX = 4
PARAMETERS = ("catenary_file", "f_cutoff_hz", "n_pantographs")
#: Optional parameters: the analysis window of ``uplift_max`` [m].
UPLIFT_WINDOW = ("uplift_start_m", "uplift_end_m")
#: Outputs for the whole section (read by the master when the FMU has them).
SECTION_OUTPUTS = ("section_start", "section_end", "wave_speed", "n_modes_contact",
                   "n_modes_messenger")
UPLIFT_OUTPUT = "uplift_max"
#: n_slack as Real (read with w_k in one fmi2GetReal) and as Integer.
SLACK_OUTPUTS = (("n_slack_real", "Real"), ("n_slack", "Integer"))
#: Section end assumed when the FMU has no ``section_end`` output [m] (the 10 x 60 m
#: EN 50318:2002 reference section).
DEFAULT_SECTION_END_M = 600.0


def x(k: int) -> str:
    """Input: position of pantograph k along the section [m]."""
    return f"x_{k}"


def F(k: int) -> str:
    """Input: contact force of pantograph k on the wire, upward positive [N]."""
    return f"F_{k}"


def w(k: int) -> str:
    """Output: contact-wire height at x_k [m]."""
    return f"w_{k}"


def v(k: int) -> str:
    """Output: vertical velocity of the contact wire at x_k [m/s]."""
    return f"v_{k}"


#: Catenary-side contact (docs/lines.md).
CONTACT_PARAMETERS = ("contact_on_catenary", "contact_stiffness")
#: With catenary-side contact: extrapolate the head heights from the last two y_k (Boolean).
EXTRAPOLATE_HEADS = "extrapolate_heads"


def y(k: int) -> str:
    """Input (contact_on_catenary): head height of pantograph k, catenary frame [m]."""
    return f"y_{k}"


def vy(k: int) -> str:
    """Input (contact_on_catenary): head velocity of pantograph k [m/s]."""
    return f"vy_{k}"


def F_contact(k: int, part: str = "") -> str:
    """Output: contact force of pantograph k [N]; part "" (total), "_wire1", "_wire2" (first and
    second wire reached along the line) or "_next" (extrapolated to the next communication
    point)."""
    return f"F_contact_{k}{part}"
