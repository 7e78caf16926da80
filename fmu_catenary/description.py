"""Catenary description: TOML file -> validated dataclasses (SI units throughout).

The file has the tables ``[section]``, ``[contact_wire]``, ``[messenger]``, ``[droppers]``,
``[registration_arms]``, ``[supports]`` and optionally ``[[stitch_wire]]`` (see
``data/en50318_2002.toml`` for every key with its unit). Unknown tables or keys are an error.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

from .textfile import read_toml

BUILTIN_CATENARY = Path(__file__).with_name("data") / "en50318_2002.toml"
COMPRESSION_MODES = ("buckling", "none", "linear")


class CatenaryInputError(ValueError):
    """Bad catenary input; the message is one line naming file, key and value (any whitespace
    run in it, a newline in a key or a file name too, is written as one space)."""

    def __init__(self, message=""):
        super().__init__(" ".join(str(message).split()))

    @classmethod
    def at(cls, file, key, value, reason):
        key = key if key.isprintable() else repr(key)      # a key holding a newline, ...
        return cls(f"{file}: {key} = {value!r}: {reason}")


@dataclass(frozen=True)
class Section:
    n_spans: int
    span_length_m: float
    extra_spans: int = 1          # contact-wire spans added beyond each end of the section
    encumbrance_m: float = 1.2    # messenger height above the contact wire at the supports [m]
    stagger_m: float = 0.2        # +- stagger at the registration arms [m] (Eq. 14)
    presag_per_span: float = 0.0  # mid-span presag / span length [-]
    gravity_mps2: float = 9.81
    # design height of the contact wire above its nominal height at each support (n_spans + 1
    # values, or none), linear between supports: the rise of an out-of-running wire in an
    # overlap towards its anchor [mm]; the registration arms hold the wire at that height
    support_rise_mm: tuple = ()


@dataclass(frozen=True)
class Wire:
    mass_kg_per_m: float
    tension_N: float
    EI_Nm2: float
    damping_alpha_per_s: float = 0.0  # Rayleigh modal damping c_i = alpha + beta * omega_i^2 [1/s]
    damping_beta_s: float = 0.0

    @property
    def wave_speed_mps(self) -> float:
        return math.sqrt(self.tension_N / self.mass_kg_per_m)


@dataclass(frozen=True)
class Droppers:
    positions_m: tuple           # dropper positions within each span, from the span's first support [m]
    stiffness_N_per_m: float
    damping_Ns_per_m: float = 0.0
    mass_kg: float = 0.0         # whole dropper; half lumped on each clamp
    clamp_mass_contact_kg: float = 0.0
    clamp_mass_messenger_kg: float = 0.0
    compression: str = "buckling"  # "buckling" | "none" (slack at zero tension) | "linear"
    bending_stiffness_Nm2: float = 0.5  # dropper EI for the Euler buckling force pi^2 EI / L^2
    # contact-wire height error at every dropper of the section [m], added to the design profile
    # (in dropper_x order: span by span); () = none. The dead-load initialisation then finds the
    # dropper lengths that give this height (geometry errors, measured profiles).
    height_offsets_m: tuple = ()


@dataclass(frozen=True)
class RegistrationArms:
    mass_kg: float = 0.0
    mass_fraction: float = 1.0 / 3.0
    length_m: float = 1.0
    stiffness_N_per_m: float | None = None  # None = Eq. 14


@dataclass(frozen=True)
class Supports:
    messenger_stiffness_N_per_m: float = 1.0e7
    messenger_damping_Ns_per_m: float = 0.0


@dataclass(frozen=True)
class StitchWire:
    """A stitch wire at every interior support (seed §3.3): a tensioned beam centred on the
    support, tied to the messenger at both ends; the droppers within its length hang from it."""
    length_m: float               # total length, centred on the support [m]
    mass_kg_per_m: float
    tension_N: float
    EI_Nm2: float = 1.0           # small but > 0: the modes are those of a tensioned beam
    connection_stiffness_N_per_m: float = 1.0e6  # k_st of the two end ties to the messenger


@dataclass(frozen=True)
class Catenary:
    section: Section
    contact_wire: Wire
    messenger: Wire
    droppers: Droppers
    registration_arms: RegistrationArms
    supports: Supports
    stitch_wires: tuple = ()
    source: str = "<built-in>"

    @property
    def support_x(self):
        """Support positions in section coordinates [m] (0 = first support)."""
        s = self.section
        return [i * s.span_length_m for i in range(s.n_spans + 1)]

    @property
    def dropper_x(self):
        """Dropper positions in section coordinates [m]."""
        s = self.section
        return [i * s.span_length_m + p for i in range(s.n_spans) for p in self.droppers.positions_m]

    @property
    def section_length_m(self) -> float:
        return self.section.n_spans * self.section.span_length_m

    def registration_arm_stiffness(self) -> float:
        """Eq. 14 (or the file's override) [N/m]."""
        ra, s = self.registration_arms, self.section
        if ra.stiffness_N_per_m is not None:
            return ra.stiffness_N_per_m
        T = self.contact_wire.tension_N
        return 2 * T * (s.stagger_m / (ra.length_m * s.span_length_m) + 1 / s.span_length_m)


_TABLES = {"section": Section, "contact_wire": Wire, "messenger": Wire, "droppers": Droppers,
           "registration_arms": RegistrationArms, "supports": Supports}
# keys that must be > 0, >= 0, or in [0, 1)
_POSITIVE = {"n_spans", "span_length_m", "mass_kg_per_m", "tension_N", "stiffness_N_per_m",
             "length_m", "gravity_mps2", "messenger_stiffness_N_per_m", "EI_Nm2",
             "connection_stiffness_N_per_m"}


# plausible physics [SI, key's unit]: each range is orders of magnitude wider than any overhead
# line (docs/robustness.md, "Input limits"); a value outside is bad input, refused before any
# work instead of overflowing in the set-up or giving a meaningless result
_RANGES = {
    "n_spans": (0, 10_000), "extra_spans": (0, 100),
    "span_length_m": (1.0, 1000.0), "encumbrance_m": (0.0, 100.0), "stagger_m": (0.0, 10.0),
    "gravity_mps2": (0.1, 100.0),
    "mass_kg_per_m": (1e-3, 1e3), "tension_N": (1.0, 1e7), "EI_Nm2": (1e-3, 1e7),
    "damping_alpha_per_s": (0.0, 1e4), "damping_beta_s": (0.0, 1.0),
    "stiffness_N_per_m": (1e-3, 1e7), "damping_Ns_per_m": (0.0, 1e7), "mass_kg": (0.0, 1e3),
    "clamp_mass_contact_kg": (0.0, 1e3), "clamp_mass_messenger_kg": (0.0, 1e3),
    "bending_stiffness_Nm2": (0.0, 1e7), "length_m": (1e-3, 1000.0),
    "messenger_stiffness_N_per_m": (1.0, 1e12), "messenger_damping_Ns_per_m": (0.0, 1e9),
    "connection_stiffness_N_per_m": (1.0, 1e12),
}


def _build(cls, table: dict, where: str, file: str):
    names = {f.name: f for f in fields(cls)}
    if not isinstance(table, dict):
        raise CatenaryInputError.at(file, where, table, "must be a table")
    for key in table:
        if key not in names:
            raise CatenaryInputError.at(file, f"{where}.{key}", table[key], "unknown key")
    missing = [n for n, f in names.items()
               if f.default is f.default_factory and n not in table
               and f.default.__class__.__name__ == "_MISSING_TYPE"]
    if missing:
        raise CatenaryInputError.at(file, f"{where}.{missing[0]}", None, "required key missing")
    kw = {}
    for key, value in table.items():
        name = f"{where}.{key}"
        if key in ("positions_m", "height_offsets_m", "support_rise_mm"):
            if not isinstance(value, list) or not all(_is_number(v) for v in value):
                raise CatenaryInputError.at(file, name, value, "must be a list of numbers [" + key.rsplit("_", 1)[1] + "]")
            kw[key] = tuple(_finite(file, name, v) for v in value)
        elif key == "compression":
            if value not in COMPRESSION_MODES:
                raise CatenaryInputError.at(file, name, value, f"must be one of {COMPRESSION_MODES}")
            kw[key] = value
        elif key in ("n_spans", "extra_spans"):
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise CatenaryInputError.at(file, name, value, "must be a non-negative integer")
            kw[key] = _in_range(file, name, key, value)
        else:
            if not _is_number(value):
                raise CatenaryInputError.at(file, name, value, "must be a number")
            value = _finite(file, name, value)
            if key in _POSITIVE and value <= 0:
                raise CatenaryInputError.at(file, name, value, "must be > 0")
            if value < 0 and key != "presag_per_span":
                raise CatenaryInputError.at(file, name, value, "must be >= 0")
            kw[key] = _in_range(file, name, key, value)
    return cls(**kw)


def _finite(file: str, name: str, value) -> float:
    """``value`` (a TOML int or float) as a finite float, else CatenaryInputError."""
    if not finite_number(value):
        raise CatenaryInputError.at(file, name, value, "must be finite")
    return float(value)


def _in_range(file: str, name: str, key: str, value):
    lo, hi = _RANGES.get(key, (-math.inf, math.inf))
    if not lo <= value <= hi:
        raise CatenaryInputError.at(file, name, value, f"outside the plausible range "
                                    f"[{lo:g}, {hi:g}] (impossible physics)")
    return value


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def finite_number(v) -> bool:
    """A TOML int or float (not a boolean) within the float range and finite."""
    try:
        return _is_number(v) and math.isfinite(v)
    except OverflowError:                 # an integer beyond the float range
        return False


def load_catenary(path=None) -> Catenary:
    """Read and validate a catenary TOML file; ``None`` or ``""`` = built-in EN 50318:2002.
    The file is read within the bounds of :mod:`fmu_catenary.textfile`."""
    path = Path(path) if path else BUILTIN_CATENARY
    return catenary_from_dict(read_toml(path, "catenary file", CatenaryInputError), str(path))


def catenary_from_dict(data: dict, file: str = "<dict>") -> Catenary:
    """Validate a parsed catenary description (same layout as the TOML file)."""
    for key in data:
        if key not in _TABLES and key != "stitch_wire":
            raise CatenaryInputError.at(file, key, data[key], "unknown table")
    parts = {}
    for key, cls in _TABLES.items():
        if key not in data and key not in ("registration_arms", "supports"):
            raise CatenaryInputError.at(file, key, None, "required table missing")
        parts[key] = _build(cls, data.get(key, {}), key, file)
    stitch = data.get("stitch_wire", [])
    if not isinstance(stitch, list):
        raise CatenaryInputError.at(file, "stitch_wire", stitch, "must be an array of tables [[stitch_wire]]")
    parts["stitch_wires"] = tuple(_build(StitchWire, t, f"stitch_wire[{i}]", file)
                                  for i, t in enumerate(stitch))
    cat = Catenary(**parts, source=file)
    check_geometry(cat, file)
    return cat


def check_geometry(cat: Catenary, file: str) -> None:
    """CatenaryInputError naming file and key if the section, droppers or arms of cat do not
    fit together (the checks of the assembled catenary, after those of each value)."""
    s, d = cat.section, cat.droppers
    if s.n_spans < 1:
        raise CatenaryInputError.at(file, "section.n_spans", s.n_spans, "must be >= 1")
    pos = d.positions_m
    if not pos:
        raise CatenaryInputError.at(file, "droppers.positions_m", [], "no droppers: at least one "
                                    "per span carries the contact wire from the messenger")
    if list(pos) != sorted(pos) or len(set(pos)) != len(pos):
        raise CatenaryInputError.at(file, "droppers.positions_m", list(pos), "must be strictly increasing")
    if pos and (pos[0] <= 0 or pos[-1] >= s.span_length_m):
        raise CatenaryInputError.at(file, "droppers.positions_m", list(pos),
                                    f"must lie strictly inside the span (0, {s.span_length_m})")
    n_drop = s.n_spans * len(pos)
    if d.height_offsets_m and len(d.height_offsets_m) != n_drop:
        raise CatenaryInputError.at(file, "droppers.height_offsets_m", list(d.height_offsets_m),
                                    f"needs one value per dropper of the section ({n_drop}), "
                                    f"got {len(d.height_offsets_m)}")
    if any(abs(h) > 0.5 for h in d.height_offsets_m):
        raise CatenaryInputError.at(file, "droppers.height_offsets_m", list(d.height_offsets_m),
                                    "must be within +-0.5 m of the design height")
    if not 0 <= cat.registration_arms.mass_fraction <= 1:
        raise CatenaryInputError.at(file, "registration_arms.mass_fraction",
                                    cat.registration_arms.mass_fraction, "must be within [0, 1]")
    rise = s.support_rise_mm
    if rise and (len(rise) != s.n_spans + 1 or min(rise) < 0
                 or max(rise) >= 1000 * s.encumbrance_m):
        raise CatenaryInputError.at(file, "section.support_rise_mm", list(rise),
                                    f"must be n_spans + 1 = {s.n_spans + 1} values in "
                                    f"[0, 1000 * encumbrance_m) mm")
    if abs(s.presag_per_span) > 0.01:
        raise CatenaryInputError.at(file, "section.presag_per_span", s.presag_per_span,
                                    "must be within +-0.01 (1/100 of the span)")
    for i, st in enumerate(cat.stitch_wires):
        if st.length_m >= s.span_length_m:
            raise CatenaryInputError.at(file, f"stitch_wire[{i}].length_m", st.length_m,
                                        "must be shorter than a span")
