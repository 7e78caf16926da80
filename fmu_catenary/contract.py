"""The variable contract of ModalCatenary.fmu (FMI 2.0 co-simulation): names, limits, defaults,
and the table of its variables in value-reference order (:data:`TABLE`, :func:`variables`).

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
#: Highest natural frequency of the wire modes kept when nothing sets ``f_cutoff_hz`` [Hz].
DEFAULT_F_CUTOFF_HZ = 60.0
#: Penalty contact stiffness per wire when nothing sets ``contact_stiffness`` [N/m] (the same
#: default as LumpedPantograph.fmu's, fmu_pantograph/contract.py: the FMUs share no module).
DEFAULT_CONTACT_STIFFNESS = 50e3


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


# --- the variable table -----------------------------------------------------------------------
#: The columns of a row of :func:`variables`. ``causality``, ``variability`` and ``type`` are FMI
#: 2.0 names; ``unit`` is also written at the end of the description ("... [m]"; "-": none);
#: ``start`` is the value the slave starts with (the modelDescription's start). Every output is
#: ``initial = exact``.
COLUMNS = ("name", "causality", "variability", "type", "unit", "start", "description")
#: Rows of :data:`TABLE` that follow this marker stand for contact points k = 1..N_MAX: "{k}" in
#: their name and description is k (k outer, the rows inner: x_1, F_1, x_2, F_2, ...).
EACH_POINT = "each contact point"
_ON_WIRE = " of pantograph {k} at the end of the step, upward on the wire"

#: The variables in value-reference order (value reference = position in :func:`variables`):
#: append new variables at the end, so the references of the others stay. "{F_MAX_N:g}" in a
#: description is the force-input limit of the slave (:func:`variables`).
TABLE = (
    ("catenary_file", "parameter", "fixed", "String", "-", "",
     "path of a catenary TOML file (relative: to the host's working directory); empty = "
     "built-in EN 50318:2002 reference catenary"),
    ("f_cutoff_hz", "parameter", "fixed", "Real", "Hz", DEFAULT_F_CUTOFF_HZ,
     "highest natural frequency of the wire modes kept"),
    ("n_pantographs", "parameter", "fixed", "Integer", "-", 1,
     f"number of contact points k = 1..n served, 1-{N_MAX}"),
    ("uplift_start_m", "parameter", "fixed", "Real", "m", 0.0,
     "registration arms at x >= uplift_start_m count for uplift_max"),
    ("uplift_end_m", "parameter", "fixed", "Real", "m", 1.0e9,
     "registration arms at x <= uplift_end_m count for uplift_max"),
    (EACH_POINT,
     ("x_{k}", "input", "continuous", "Real", "m", 0.0,
      "position of pantograph {k} along the section at the end of the step"),
     ("F_{k}", "input", "continuous", "Real", "N", 0.0,
      "contact force of pantograph {k} on the contact wire at the end of the step, upward "
      "positive; |F_{k}| <= {F_MAX_N:g} N")),
    (EACH_POINT,
     ("w_{k}", "output", "continuous", "Real", "m", 0.0,
      "contact-wire height at x_{k} relative to the nominal height (static sag included), "
      "upward positive"),
     ("v_{k}", "output", "continuous", "Real", "m/s", 0.0,
      "vertical velocity of the contact wire at x_{k}, upward positive")),
    ("uplift_max", "output", "continuous", "Real", "m", 0.0,
     "largest uplift of the contact wire over its static height at the registration arms "
     "within [uplift_start_m, uplift_end_m], now"),
    ("section_start", "output", "continuous", "Real", "m", 0.0, "first support of the section"),
    ("section_end", "output", "continuous", "Real", "m", 0.0, "last support of the section"),
    ("wave_speed", "output", "continuous", "Real", "m/s", 0.0,
     "wave speed sqrt(T/rhoA) of the contact wire"),
    ("n_modes_contact", "output", "discrete", "Integer", "-", 0,
     "number of contact wire modes below f_cutoff_hz"),
    ("n_modes_messenger", "output", "discrete", "Integer", "-", 0,
     "number of messenger modes below f_cutoff_hz"),
    ("n_slack", "output", "discrete", "Integer", "-", 0,
     "number of droppers at their compression limit, now"),
    ("n_slack_real", "output", "continuous", "Real", "-", 0.0,
     "n_slack as a Real, so that one fmi2GetReal reads it with w_k and uplift_max"),
    (EACH_POINT,
     ("x0_{k}", "parameter", "fixed", "Real", "m", 0.0,
      "start position of contact point {k}, used when x_{k} is not set before "
      "exitInitializationMode"),
     ("F_static_{k}", "parameter", "fixed", "Real", "N", 0.0,
      "static law of pantograph {k}, used when > 0 (then in place of an F_{k} set during "
      "initialisation) or when F_{k} is not set before exitInitializationMode: the catenary "
      "starts in joint static equilibrium with the force F_static_{k} - k_static_{k} w_{k} (its "
      "static contact force against a rigid wire at height w_{k}); 0 <= F_static_{k} <= "
      "{F_MAX_N:g} N"),
     ("k_static_{k}", "parameter", "fixed", "Real", "N/m", 0.0,
      "static stiffness of pantograph {k}'s law (see F_static_{k}), >= 0")),
    ("contact_on_catenary", "parameter", "fixed", "Boolean", "-", False,
     "true: inputs y_k (head heights), the penalty contact is solved here and F_contact_k is "
     "its force; false: inputs F_k"),
    ("contact_stiffness", "parameter", "fixed", "Real", "N/m", DEFAULT_CONTACT_STIFFNESS,
     "penalty contact stiffness per wire k_c; with F_k inputs it shares a force among the "
     "wires of an overlap"),
    (EACH_POINT,
     ("y_{k}", "input", "continuous", "Real", "m", 0.0,
      "head height of pantograph {k} at the end of the step, relative to the nominal "
      "contact-wire height, upward positive; used when contact_on_catenary = true"),
     ("vy_{k}", "input", "continuous", "Real", "m/s", 0.0,
      "head velocity of pantograph {k}: the head height at the end of the step is taken as "
      "y_{k} + vy_{k} h; connect it when the master gives y_{k} of the step's start (Jacobi), "
      "leave it 0 when y_{k} is that of the step's end")),
    (EACH_POINT,
     ("F_contact_{k}", "output", "continuous", "Real", "N", 0.0,
      "total contact force" + _ON_WIRE),
     ("F_contact_{k}_wire1", "output", "continuous", "Real", "N", 0.0,
      "contact force on the first wire reached (along the line)" + _ON_WIRE),
     ("F_contact_{k}_wire2", "output", "continuous", "Real", "N", 0.0,
      "contact force on the second wire reached (in an overlap; else 0)" + _ON_WIRE),
     ("F_contact_{k}_next", "output", "continuous", "Real", "N", 0.0,
      "F_contact_k extrapolated linearly to the next communication point (2 F(t) - F(t-h)), "
      "for a Jacobi master's pantograph input" + _ON_WIRE)),
    ("extrapolate_heads", "parameter", "fixed", "Boolean", "-", False,
     "with contact_on_catenary: true takes the head height at the end of the step as y_k + h "
     "(y_k - y_k_prev) / h_prev, extrapolated from the last two inputs (for a master that gives "
     "y_k of the step's start, with no vy_k connection); false (default) takes y_k + vy_k h"),
    ("n_errors", "output", "discrete", "Integer", "-", 0,
     "number of calls this instance refused since fmi2Instantiate (a step refused or failed, a "
     "bad parameter, a call out of order), each logged; for masters that carry on after a "
     "failed fmi2DoStep"),
)


def variables(f_max_n: float) -> list[tuple]:
    """The rows (:data:`COLUMNS`) of every variable, in value-reference order: :data:`TABLE`
    with the contact-point groups expanded; f_max_n [N] is the largest |force input| the slave
    accepts (fmi_support.F_MAX_N), quoted in the descriptions."""
    rows = []
    for entry in TABLE:
        group = [(k, row) for k in range(1, N_MAX + 1) for row in entry[1:]] \
            if entry[0] == EACH_POINT else [(None, entry)]
        for k, (name, *cells, description) in group:
            rows.append((name.format(k=k), *cells, description.format(k=k, F_MAX_N=f_max_n)))
    return rows
