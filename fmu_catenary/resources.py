"""Resources of a catenary model and of a run, known before they are spent (numpy-free).

:func:`estimate` gives, from the catenary description, the cutoff and the number of pantographs
(and, for a run, the macro step and the duration), the number of modes, the peak memory of the
model set-up, the number of steps and the memory of the recorded series.  :func:`check` refuses
(:class:`ResourceError`, one line with the estimate and the limit) what exceeds a limit:

- memory: ``MODALCAT_MEMORY_LIMIT_GB`` (environment, GB = 1e9 bytes) if set, else half of the
  machine's available memory (``MemAvailable`` of /proc/meminfo, else ``MemTotal``, else 4 GB):
  the other half is left to the rest of the machine and to the error of the estimate;
- modes: ``MODALCAT_MAX_MODES`` if set, else 8000 (all wires together).  The coupled
  eigenproblem costs ~n^3 (2.4 s at 2953 modes on the 2-core machine, so ~1 min at 8000), and
  no pantograph study needs more (60 Hz: 1248 modes for 10 spans, 2953 for 25, ~4700 for 40);
  a cutoff of 1e4 Hz (11162 modes on 3 spans, 30798 on 10) is a mistake, not a study;
- a cutoff below the first mode of the contact wire or the messenger (no modes) is refused too.

Mode count: a clamped-clamped tensioned beam (``modes.BeamModes``) has trig wavenumbers with
a_n (l - 2/b_n) = n pi to first order in a/b (the clamped ends shift the phase by 2 a/b), so the
modes below the cutoff number floor(a_max (l - 2/b_max) / pi), with a_max, b_max those of the
cutoff frequency.  That is exact for the EN 50318:2002 catenary: 680 + 568 modes at 60 Hz,
235 + 195 at 20 Hz, 1849 + 1572 at 200 Hz.

Memory (float64 arrays of ``model.CatenaryModel``; n = all modes): the set-up peaks in the
coupled eigenproblem at about 2.4 n^2 values plus ~2.5 MB (wire modes, kernels); stepping adds
the shape-table blocks kept around the pantographs, (2 n_p + 2) blocks of (span/0.2 m + 1) x 2 x
(n + 1) values, beside what the model keeps (``_held_bytes``); the eigenproblem's temporaries
are freed before the first block is built, so the array peak is the larger of the two phases.
The process peak is the base of a run's process (~110 MB: Python, numpy, scipy, fmpy, the cosim
modules) plus 1.25 times the array peak (allocator) plus the recorder.  Measured peak RSS
(VmHWM, cold set-up, 2026-12-17) of ``modalcat run --monolithic`` on the EN 50318:2002 section
(10 spans, 60 Hz, 17280 steps): 126-132 MB, through the FMUs 145 MB, estimate 0.16 GB; a bare
model of 25 spans: 255 MB, estimate 0.32 GB.  The estimate errs on the safe side (above the
measured peak, by up to ~30 %).

A line (several tension sections, ``line.LineModel``: one ``CatenaryModel`` each) is estimated
by what it really holds (:func:`estimate_line`): sections with identical values share one
set-up (``setup_cache`` gives them the same read-only arrays), so its arrays are counted once
per distinct section -- the contact-wire shape coefficients nc x (n + 1), the dropper and arm
rows, the table kernels -- and its eigenproblem peak only once, for the largest (they are
built one after another); every section adds its own small state (the grid side of the table
kernels, the oscillator state and step coefficients), and the table blocks only in the
sections a pantograph reaches during the run (a frozen section keeps the blocks it built).
Measured: 100 sections of 20 spans (3 distinct: the two line ends and the middle ones), 60 Hz,
cold set-up cache, 2000 steps: VmHWM 296 MB, estimate 0.69 GB (summed section by section: 14 GB;
tests/test_core_catenary_line_memory.py).
"""
from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass

from .description import Catenary, CatenaryInputError

__all__ = ["ResourceError", "Estimate", "estimate", "estimate_line", "check", "memory_limit", "mode_limit",
           "mode_count", "MEMORY_LIMIT_ENV", "MAX_MODES_ENV", "MAX_MODES", "TABLE_DX_M"]

MEMORY_LIMIT_ENV = "MODALCAT_MEMORY_LIMIT_GB"
MAX_MODES_ENV = "MODALCAT_MAX_MODES"
MAX_MODES = 8000            # default limit of all modes together (set-up time grows as n^3)
TABLE_DX_M = 0.2            # shape-table grid spacing of model.py [m]
BASE_BYTES = 110e6          # a run's process without the model: Python, numpy, scipy, fmpy,
                            # the cosim modules, BLAS buffers [bytes] (measured ~100 MB)
OVERHEAD = 1.25             # process peak / array peak above the base (measured)
EIGEN_VALUES_PER_N2 = 2.4   # float64 values per n^2 at the set-up's peak (measured 2.0-2.35)
SETUP_FIXED_BYTES = 2.5e6   # set-up arrays that do not grow with n^2 (measured 2-2.6 MB)
_GB = 1e9


class ResourceError(CatenaryInputError):
    """A model or run whose estimated memory exceeds the limit (bad input: exit 2 in the CLI)."""


def mode_count(length_m: float, tension_N: float, EI_Nm2: float, mass_kg_per_m: float,
               f_cutoff_hz: float) -> int:
    """Clamped-clamped modes of a tensioned beam below ``f_cutoff_hz`` (see the module doc)."""
    s = tension_N / EI_Nm2
    omega = 2 * math.pi * f_cutoff_hz
    a = math.sqrt((-s + math.sqrt(s * s + 4 * mass_kg_per_m * omega ** 2 / EI_Nm2)) / 2)
    b = math.sqrt(a * a + s)
    count = a * (length_m - 2 / b) / math.pi
    return max(0, math.floor(min(count, 2.0 ** 62)))   # a cutoff of 1e308 Hz: inf, refused as too many


@dataclass(frozen=True)
class Estimate:
    """Estimated resources: modes, model and recorder memory [bytes], macro steps."""
    modes_contact: int
    modes_messenger: int
    modes_stitch: int           # all stitch-wire coordinates (modes + 2 end heights each)
    model_bytes: float          # model peak (set-up or stepping with its table blocks), above the base
    steps: int = 0              # macro steps of the run (0: no run given)
    recorder_bytes: float = 0.0  # recorded series and their CSV output

    @property
    def n_modes(self) -> int:
        return self.modes_contact + self.modes_messenger + self.modes_stitch

    @property
    def total_bytes(self) -> float:
        """Estimated peak memory of the process [bytes]."""
        return BASE_BYTES + self.model_bytes + self.recorder_bytes


def estimate(cat: Catenary, f_cutoff_hz: float, n_pantographs: int = 1,
             macro_step_s: float | None = None, duration_s: float | None = None) -> Estimate:
    """Modes, memory and steps of ``CatenaryModel(cat, f_cutoff_hz, n_pantographs)`` and, with
    ``macro_step_s`` and ``duration_s`` [s], of a run recording every macro step."""
    s, cw, mw = cat.section, cat.contact_wire, cat.messenger
    l_c = cat.section_length_m + 2 * s.extra_spans * s.span_length_m
    n_c = mode_count(l_c, cw.tension_N, cw.EI_Nm2, cw.mass_kg_per_m, f_cutoff_hz)
    n_m = mode_count(cat.section_length_m, mw.tension_N, mw.EI_Nm2, mw.mass_kg_per_m, f_cutoff_hz)
    n_st = 0
    for sw in cat.stitch_wires[:1]:   # one at every interior support
        n_st = (s.n_spans - 1) * (2 + mode_count(sw.length_m, sw.tension_N, sw.EI_Nm2,
                                                 sw.mass_kg_per_m, f_cutoff_hz))
    n = n_c + n_m + n_st
    setup = 8.0 * EIGEN_VALUES_PER_N2 * n * n + SETUP_FIXED_BYTES
    held, own, block = _held_bytes(cat, Estimate(n_c, n_m, n_st, 0.0))
    stepping = held + own + (2 * n_pantographs + 2) * block
    model = OVERHEAD * max(setup, stepping)      # the eigenproblem's arrays are gone when
                                                 # the table blocks are built, while stepping
    steps, recorder = 0, 0.0
    if macro_step_s and duration_s:
        steps = max(1, math.floor(duration_s / macro_step_s + 1e-9))
        n_p = n_pantographs
        # recorder: t, x/F/w/y_head per pantograph, uplift per support, slack count (8 bytes
        # each); CSV: t, 4 per pantograph, uplift, slack as stacked floats and ~20-byte text twice
        per_sample = 8.0 * (2 + 4 * n_p + s.n_spans + 1) + 48.0 * (3 + 4 * n_p)
        recorder = per_sample * (steps + 1)
    return Estimate(n_c, n_m, n_st, model, steps, recorder)


def _held_bytes(cat: Catenary, est: Estimate) -> tuple[float, float, float]:
    """(set-up arrays a model keeps, its own state, one table block) [bytes] of one section.
    Kernel rank r <= min(n_c, block rows + 1)."""
    n, n_c = est.n_modes, est.modes_contact
    rows = max(2, round(cat.section.span_length_m / TABLE_DX_M)) + 1
    r = min(n_c, rows)
    held = 8.0 * (n_c * (n + 1) + (len(cat.dropper_x) + len(cat.support_x)) * n
                  + 2 * r * (n_c + rows) + 8 * n) + SETUP_FIXED_BYTES
    own = 8.0 * (rows * 2 * r + 24 * (n + 1))        # kernels' grid side, state, step coefficients
    return held, own, 8.0 * rows * 2 * (n + 1)


def estimate_line(cats, f_cutoff_hz: float, n_pantographs: int = 1,
                  macro_step_s: float | None = None, duration_s: float | None = None,
                  reached=None) -> Estimate:
    """Estimate of a line whose sections are ``cats`` (all held at once, see the module doc):
    identical sections share one set-up; ``reached`` (bools, one per section; default all)
    marks the sections a pantograph reaches, which hold table blocks."""
    cats = list(cats)
    reached = [True] * len(cats) if reached is None else list(reached)
    ests = [estimate(c, f_cutoff_hz, n_pantographs, macro_step_s, duration_s) for c in cats]
    distinct, peak, total = {}, 0.0, 0.0
    for c, e, hit in zip(cats, ests, reached):
        held, own, block = _held_bytes(c, e)
        key = repr(dataclasses.replace(c, source=""))   # the set-up key's part that varies
        if key not in distinct:
            distinct[key] = held
            peak = max(peak, 8.0 * EIGEN_VALUES_PER_N2 * e.n_modes ** 2 + SETUP_FIXED_BYTES)
        total += own + (2 * n_pantographs + 2) * block * bool(hit)
    model = OVERHEAD * (peak + sum(distinct.values()) + total)
    return Estimate(sum(e.modes_contact for e in ests), sum(e.modes_messenger for e in ests),
                    sum(e.modes_stitch for e in ests), model, ests[0].steps, ests[0].recorder_bytes)


def _env_number(name: str) -> float | None:
    """Positive number from the environment variable ``name``, None if unset."""
    text = os.environ.get(name, "").strip()
    if not text:
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ResourceError(f"environment: {name} = {text!r}: must be a number > 0")
    return value


def mode_limit() -> tuple[int, str]:
    """(most modes, where it comes from): $MODALCAT_MAX_MODES, else MAX_MODES."""
    value = _env_number(MAX_MODES_ENV)
    if value is not None:
        return int(value), MAX_MODES_ENV
    return MAX_MODES, f"default: the set-up grows as n^3, about 1 min at {MAX_MODES} modes " \
                      f"on 2 cores; set {MAX_MODES_ENV} to change it"


def _meminfo_bytes(key: str) -> float | None:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return float(line.split()[1]) * 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return None


def memory_limit() -> tuple[float, str]:
    """(limit [bytes], where it comes from): $MODALCAT_MEMORY_LIMIT_GB, else half of the
    available memory.  A malformed variable raises ResourceError."""
    gb = _env_number(MEMORY_LIMIT_ENV)
    if gb is not None:
        return gb * _GB, MEMORY_LIMIT_ENV
    for key in ("MemAvailable", "MemTotal"):
        avail = _meminfo_bytes(key)
        if avail:
            return 0.5 * avail, f"half of {key}; set {MEMORY_LIMIT_ENV} to change it"
    return 4 * _GB, f"default; set {MEMORY_LIMIT_ENV} to change it"


def _size(n_bytes: float) -> str:
    return f"{n_bytes / _GB:.3g} GB" if n_bytes >= 0.1 * _GB else f"{n_bytes / 1e6:.3g} MB"


def _modes(est: Estimate) -> str:
    text = f"{est.n_modes} modes: {est.modes_contact} contact wire + {est.modes_messenger} messenger"
    return text + (f" + {est.modes_stitch} stitch wires" if est.modes_stitch else "")


def describe(est: Estimate) -> str:
    """'0.288 GB (1248 modes: 680 contact wire + 568 messenger, 17281 steps recording 8.16 MB)'."""
    steps = f", {est.steps} steps recording {_size(est.recorder_bytes)}" if est.steps else ""
    return f"{_size(est.total_bytes)} ({_modes(est)}{steps})"


def check(cat: Catenary, f_cutoff_hz: float, n_pantographs: int = 1,
          macro_step_s: float | None = None, duration_s: float | None = None,
          where: str | None = None, where_run: str | None = None, reached=None) -> Estimate:
    """The estimate, or ResourceError if it exceeds :func:`mode_limit` or :func:`memory_limit`.
    ``cat``: a catenary, or the sections of a line (a list: the mode limit applies to each, the
    memory to what they hold together, :func:`estimate_line`, with ``reached`` the sections a
    pantograph reaches). ``where`` ("FILE: KEY = VALUE") starts the message (default: the
    catenary file and the cutoff); ``where_run`` instead when the recorded series dominate the
    memory."""
    cats = list(cat) if isinstance(cat, (list, tuple)) else [cat]
    ests = [estimate(c, f_cutoff_hz, n_pantographs, macro_step_s, duration_s) for c in cats]
    max_modes, source = mode_limit()
    for c, one in zip(cats, ests):
        at = where or f"{c.source}: f_cutoff_hz = {f_cutoff_hz!r}"
        if one.modes_contact < 1 or one.modes_messenger < 1:
            raise ResourceError(f"{at}: below the first mode of the contact wire or the "
                                f"messenger ({_modes(one)})")
        if one.n_modes > max_modes:
            raise ResourceError(f"{at}: {_modes(one)}, more than the limit of {max_modes} "
                                f"({source})")
    est = ests[0] if len(ests) == 1 else estimate_line(cats, f_cutoff_hz, n_pantographs,
                                                       macro_step_s, duration_s, reached)
    where = where or f"{cats[0].source}: f_cutoff_hz = {f_cutoff_hz!r}"
    limit, source = memory_limit()
    if est.total_bytes > limit:
        if where_run and est.recorder_bytes > est.model_bytes:
            where = where_run
        raise ResourceError(f"{where}: needs an estimated {describe(est)}, above the memory "
                            f"limit {_size(limit)} ({source})")
    return est
