"""Lines of several tension sections joined by overlaps (numpy only; no FMI).

A line file (TOML) lists ``[[tension_section]]`` tables, each a catenary as in a catenary file
(``file = "x.toml"``, relative to the line file, or the catenary tables inline under
``[tension_section.catenary]``) with its ``start_m`` along the line, and one ``[[overlap]]`` per
pair of consecutive sections::

    [[tension_section]]
    name = "A"                     # unique; letters, digits, _ . -
    file = "section.toml"          # or "builtin" (EN 50318:2002), or the catenary tables
                                   # inline: [tension_section.catenary.section] ...
    start_m = 0.0                  # line position of its first support [m]
    n_spans = 20                   # optional: replaces the catenary's section.n_spans

    [[overlap]]
    sections = ["A", "B"]          # the section running out, the next one running in
    spans = 3                      # spans where both contact wires run side by side
    rise_out_mm = [0, 0, 0, 500]   # design height of A's wire at the spans + 1 overlap supports
    rise_in_mm = [500, 0, 0, 0]    # of B's wire at the same supports, in line order [mm]

The overlap supports of both sections must coincide (within 1 mm), and the overlaps of a section
must not share a span, so a position reaches at most two contact wires. The rises go into each
section's ``section.support_rise_mm``: its dead loads then give the raised design profile and its
registration arms hold the wire at the raised heights.

:class:`LineModel` runs one :class:`CatenaryModel` (its own modal basis) per section; the
sections interact only through the pantographs. Contact points are (pantograph, wire) pairs: a
pantograph reaches the wire of a section between its first and last support, and beyond them over
the extra spans at the two ends of the line. ``w`` of a pantograph is the height of the LOWEST
wire it reaches: the one a head rising from below meets first, which carries the force (or the
larger share of it, see :func:`split_force`).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .contract import DEFAULT_CONTACT_STIFFNESS, DEFAULT_F_CUTOFF_HZ
from .description import (_RANGES, Catenary, CatenaryInputError, catenary_from_dict, check_geometry,
                          finite_number, load_catenary)
from .model import CatenaryModel
from .resources import check as check_resources
from .textfile import read_toml

_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")
_SECTION_KEYS = ("name", "file", "catenary", "start_m", "n_spans")
_OVERLAP_KEYS = ("sections", "spans", "rise_out_mm", "rise_in_mm")
SUPPORT_TOL_M = 1e-3   # overlap supports of two sections must coincide within this [m]
MAX_POSITION_M = 1e7   # |start_m| of a section (10 000 km): positions keep a 2 nm resolution


@dataclass(frozen=True)
class TensionSection:
    name: str
    catenary: Catenary       # with the overlap rises in section.support_rise_mm
    start_m: float           # line position of its first support [m]

    @property
    def end_m(self) -> float:
        return self.start_m + self.catenary.section_length_m


@dataclass(frozen=True)
class Overlap:
    first: int               # index of the section running out
    second: int              # index of the section running in (first + 1)
    spans: int
    start_m: float           # line position of the first overlap support [m]
    end_m: float             # of the last [m]


@dataclass(frozen=True)
class Line:
    sections: tuple
    overlaps: tuple = ()
    source: str = "<line>"

    @property
    def support_x(self):
        """Every registration arm along the line [m], section by section (overlap supports
        appear once per wire)."""
        return [s.start_m + x for s in self.sections for x in s.catenary.support_x]

    @property
    def dropper_x(self):
        return [s.start_m + x for s in self.sections for x in s.catenary.dropper_x]

    @property
    def start_m(self) -> float:
        return self.sections[0].start_m

    @property
    def end_m(self) -> float:
        return self.sections[-1].end_m

    @property
    def wave_speed_mps(self) -> float:
        """The lowest contact-wire wave speed of the sections [m/s]."""
        return min(s.catenary.contact_wire.wave_speed_mps for s in self.sections)


def is_line(data: dict) -> bool:
    """A parsed TOML document is a line file when it has [[tension_section]] tables."""
    return "tension_section" in data


def load_description(path=None):
    """A catenary or a line file (told apart by content: a line has [[tension_section]]),
    read once, within the bounds of :mod:`fmu_catenary.textfile`."""
    if not path:
        return load_catenary(None)
    file = str(path)
    data = read_toml(path, "catenary file", CatenaryInputError)
    return line_from_dict(data, file, Path(path).parent) if is_line(data) else catenary_from_dict(data, file)


def extent(desc):
    """(start [m], end [m], lowest wave speed [m/s]) of a catenary or a line."""
    if isinstance(desc, Line):
        return desc.start_m, desc.end_m, desc.wave_speed_mps
    return 0.0, desc.section_length_m, desc.contact_wire.wave_speed_mps


def line_from_dict(data: dict, file: str = "<dict>", directory=Path(".")) -> Line:
    """Validate a parsed line file (layout: module docstring)."""
    def err(key, value, reason):
        return CatenaryInputError.at(file, key, value, reason)

    for key in data:
        if key not in ("tension_section", "overlap"):
            raise err(key, data[key], "unknown table (a line file has [[tension_section]] and [[overlap]])")
    raw = data["tension_section"]
    if not isinstance(raw, list) or not raw or not all(isinstance(t, dict) for t in raw):
        raise err("tension_section", raw, "must be one or more [[tension_section]] tables")
    sections, names = [], {}
    for i, t in enumerate(raw):
        p = f"tension_section[{i}]"
        for key in t:
            if key not in _SECTION_KEYS:
                raise err(f"{p}.{key}", t[key], "unknown key (allowed: " + ", ".join(_SECTION_KEYS) + ")")
        name = t.get("name", f"S{i + 1}")
        if not isinstance(name, str) or not _NAME_RE.match(name) or name in names:
            raise err(f"{p}.name", name, "must be a unique name of letters, digits, _ . -")
        names[name] = i
        start = t.get("start_m")
        if not finite_number(start) or abs(start) > MAX_POSITION_M:
            raise err(f"{p}.start_m", start, f"required finite number [m], within +-{MAX_POSITION_M:g} m")
        if ("file" in t) == ("catenary" in t):
            raise err(p, name, "give exactly one of file = \"...\" or [tension_section.catenary]")
        if "file" in t:
            f = t["file"]
            if not isinstance(f, str) or not f.strip():
                raise err(f"{p}.file", f, "must be a catenary file path")
            path = Path(f).expanduser()
            try:
                cat = load_catenary(None if f == "builtin" else
                                    path if path.is_absolute() else Path(directory) / path)
            except CatenaryInputError as exc:
                raise err(f"{p}.file", f, str(exc)) from None
        elif not isinstance(t["catenary"], dict):
            raise err(f"{p}.catenary", t["catenary"], "must be a table of catenary tables")
        else:
            cat = catenary_from_dict(t["catenary"], f"{file}: {p}.catenary")
        if "n_spans" in t:
            n = t["n_spans"]
            if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= _RANGES["n_spans"][1]:
                raise err(f"{p}.n_spans", n, f"must be an integer 1..{_RANGES['n_spans'][1]}")
            cat = replace(cat, section=replace(cat.section, n_spans=n))
            check_geometry(cat, file)
        sections.append(TensionSection(name, cat, float(start)))
    for a, b in zip(sections, sections[1:]):
        if not b.start_m > a.start_m:
            raise err("tension_section.start_m", b.start_m,
                      f"sections must follow each other along the line ({b.name!r} after {a.name!r})")
    overlaps, rises = _overlaps(data.get("overlap", []), sections, names, err)
    sections = [replace(s, catenary=_with_rise(s.catenary, r)) if any(r) else s
                for s, r in zip(sections, rises)]
    return Line(tuple(sections), tuple(overlaps), file)


def _overlaps(raw, sections, names, err):
    if not isinstance(raw, list) or not all(isinstance(t, dict) for t in raw):
        raise err("overlap", raw, "must be [[overlap]] tables")
    rises = [[0.0] * (s.catenary.section.n_spans + 1) for s in sections]
    found = {}
    for j, t in enumerate(raw):
        p = f"overlap[{j}]"
        for key in t:
            if key not in _OVERLAP_KEYS:
                raise err(f"{p}.{key}", t[key], "unknown key (allowed: " + ", ".join(_OVERLAP_KEYS) + ")")
        pair = t.get("sections")
        if (not isinstance(pair, list) or len(pair) != 2
                or not all(isinstance(n, str) and n in names for n in pair)
                or names[pair[1]] != names[pair[0]] + 1):
            raise err(f"{p}.sections", pair, "must name two consecutive tension sections, in line order")
        ia, ib = names[pair[0]], names[pair[1]]
        if ia in found:
            raise err(f"{p}.sections", pair, f"second overlap of the same pair (see overlap[{found[ia][0]}])")
        a, b = sections[ia], sections[ib]
        na, nb = a.catenary.section.n_spans, b.catenary.section.n_spans
        n = t.get("spans")
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= min(na, nb):
            raise err(f"{p}.spans", n, f"must be an integer 1..{min(na, nb)}")
        xa = [a.start_m + x for x in a.catenary.support_x[na - n:]]
        xb = [b.start_m + x for x in b.catenary.support_x[:n + 1]]
        if max(abs(u - v) for u, v in zip(xa, xb)) > SUPPORT_TOL_M:
            raise err(f"{p}.spans", n, f"the last {n + 1} supports of {a.name!r} (at {xa[0]:g}.."
                      f"{xa[-1]:g} m) and the first of {b.name!r} (at {xb[0]:g}..{xb[-1]:g} m) "
                      "do not coincide: check start_m and the span lengths")
        for key, sec, first in (("rise_out_mm", ia, na - n), ("rise_in_mm", ib, 0)):
            r = t.get(key)
            if (not isinstance(r, list) or len(r) != n + 1
                    or not all(finite_number(v) and v >= 0 for v in r)):
                raise err(f"{p}.{key}", r, f"must be {n + 1} finite heights >= 0 [mm], one per overlap support")
            for k, v in enumerate(r):
                rises[sec][first + k] += float(v)
        found[ia] = (j, Overlap(ia, ib, n, xa[0], xa[-1]))
    overlaps = []
    for i in range(len(sections) - 1):
        if i not in found:
            raise err("overlap", None, f"no [[overlap]] joins {sections[i].name!r} and {sections[i + 1].name!r}")
        overlaps.append(found[i][1])
    for o, o2 in zip(overlaps, overlaps[1:]):
        if o2.start_m < o.end_m - SUPPORT_TOL_M:
            raise err("overlap.spans", o2.spans, f"the overlaps of section {sections[o.second].name!r} "
                      "share a span (a position may reach at most two wires)")
    return overlaps, rises


def _with_rise(cat: Catenary, rise) -> Catenary:
    s = cat.section
    base = s.support_rise_mm or (0.0,) * (s.n_spans + 1)
    section = replace(s, support_rise_mm=tuple(a + b for a, b in zip(base, rise)))
    out = replace(cat, section=section)
    check_geometry(out, cat.source)
    return out


# ---------------------------------------------------------------------------- contact laws

def solve_contacts(y_free, comp, head, w_free, C, k_c, reference=False):
    """End-of-step forces F >= 0 [N] of penalty springs k_c (per contact point) between heads and
    wires. Point c belongs to head ``head[c]``; head p: y_p = y_free_p + comp_p * (sum of its
    forces) (comp <= 0 [m/N]; 0 for a prescribed head); wires: w = w_free + C @ F [m].
    F_c = k_c max(0, y_head[c] - w_c), solved exactly by an active-set loop: with a few points
    (<= 8) on Python floats (:func:`_solve_contacts_small`: the same steps, systems of two in
    closed form), ``reference`` (or more points): on numpy arrays."""
    if len(w_free) == 1:                                  # one point: closed form
        h = int(head[0])
        F = (float(y_free[h]) - float(w_free[0])) / (1.0 / float(k_c[0]) + float(C[0][0]) - float(comp[h]))
        return np.array([max(F, 0.0)])
    if not reference and len(w_free) <= 8:
        F = _solve_contacts_small(y_free, comp, head, w_free, C, k_c)
        if F is not None:                                 # else singular: numpy says so
            return np.array(F)
    y_free, comp, k_c = (np.asarray(a, dtype=float) for a in (y_free, comp, k_c))
    head = np.asarray(head, dtype=int)
    n = len(w_free)
    G = (head[:, None] == head[None, :]).astype(float)    # points sharing a head
    A_full = C - G * comp[head][:, None] + np.diag(1.0 / k_c)
    y0 = y_free[head]
    F = np.linalg.solve(A_full, y0 - w_free)            # first pass: every point in contact,
    if F.min() > 0.0:                                    # the usual case: consistent, done
        return F
    active = F > 0
    for _ in range(4 * n + 1):
        F[:] = 0.0
        a = np.nonzero(active)[0]
        if len(a):
            F[a] = np.linalg.solve(A_full[np.ix_(a, a)], y0[a] - w_free[a])
        gap = y0 + comp[head] * (G @ F) - (w_free + C @ F)
        new = (F > 0) | (~active & (gap > 0))
        if np.array_equal(new, active) and np.all(F >= 0):
            return np.maximum(F, 0.0)
        active = new
    return np.maximum(F, 0.0)


def _solve_small(A, r, a):
    """x with A[a, a] x = r[a] (lists of Python floats), or None if singular: r / A for one
    unknown (what LAPACK's solve gives, bit for bit); for two, Cramer's rule (forward stable
    for 2 x 2) where the system is well conditioned, |det| >= 0.01 ||A||_F^2 (a Frobenius
    condition number <= 100: within some 1e-14 of LAPACK's solution); else and beyond numpy's
    solve (LAPACK)."""
    if len(a) == 1:
        d = A[a[0]][a[0]]
        return [r[a[0]] / d] if d != 0.0 else None
    if len(a) == 2:
        i, j = a
        p, q, s, t = A[i][i], A[i][j], A[j][i], A[j][j]
        det = p * t - q * s
        if abs(det) >= 0.01 * (p * p + q * q + s * s + t * t) and det != 0.0:   # not for NaN
            return [(t * r[i] - q * r[j]) / det, (p * r[j] - s * r[i]) / det]
    try:
        return np.linalg.solve(np.array([[A[i][j] for j in a] for i in a]),
                               np.array([r[i] for i in a])).tolist()
    except np.linalg.LinAlgError:
        return None


def _solve_contacts_small(y_free, comp, head, w_free, C, k_c):
    """solve_contacts' active-set loop for a few points on Python floats (the same system, the
    same first pass and updates of the active set), or None if a system is singular."""
    n = len(w_free)
    head = [int(h) for h in head]
    Cl = C.tolist() if isinstance(C, np.ndarray) else [[float(c) for c in row] for row in C]
    ch = [float(comp[h]) for h in head]                 # comp of each point's head
    y0 = [float(y_free[h]) for h in head]
    w = [float(v) for v in w_free]
    A = [[Cl[i][j] - (ch[i] if head[i] == head[j] else 0.0) for j in range(n)] for i in range(n)]
    for i in range(n):
        A[i][i] += 1.0 / float(k_c[i])
    r = [y0[i] - w[i] for i in range(n)]
    F = _solve_small(A, r, range(n))                    # first pass: every point in contact
    if F is None or min(F) > 0.0:
        return F
    active = [f > 0 for f in F]
    for _ in range(4 * n + 1):
        a = [i for i in range(n) if active[i]]
        F = [0.0] * n
        if a:
            sol = _solve_small(A, r, a)
            if sol is None:
                return None
            for i, f in zip(a, sol):
                F[i] = f
        new = []
        for i in range(n):
            if F[i] > 0:
                new.append(True)
            elif active[i]:
                new.append(False)
            else:
                on_head = sum(F[j] for j in range(n) if head[j] == head[i])
                gap = y0[i] + ch[i] * on_head - (w[i] + sum(Cl[i][j] * F[j] for j in range(n)))
                new.append(gap > 0)
        if new == active and min(F) >= 0:
            return [max(f, 0.0) for f in F]
        active = new
    return [max(f, 0.0) for f in F]


def split_force(F, w, k_c):
    """Share a pantograph's total force F [N] among the wires at heights w [m] it reaches, as
    penalty springs k_c [N/m] would: the head height y with sum k_c max(0, y - w_i) = F gives
    F_i = k_c max(0, y - w_i). Continuous in F and w; equal heights share equally; a wire
    higher than the lowest by more than F/k_c gets nothing. F <= 0 goes to the lowest wire."""
    w = np.asarray(w, dtype=float)
    out = np.zeros(len(w))
    if len(w) == 1 or F <= 0:
        out[np.argmin(w)] = F
        return out
    order = np.argsort(w, kind="stable")
    ws = w[order]
    for m in range(len(ws), 0, -1):                    # the m lowest wires carry force
        y = (F / k_c + ws[:m].sum()) / m
        if m == 1 or y > ws[m - 1]:
            out[order[:m]] = k_c * (y - ws[:m])
            return out
    return out


# ---------------------------------------------------------------------------- the model

class LineModel:
    """A line of tension sections, one CatenaryModel each, serving ``n_pantographs`` (1-4).

    Same interface as CatenaryModel for a master or slave (step, probe, contact_height,
    support_uplift, set_static_contact, get_state/set_state, n_slack, support_x, ...), with
    positions along the line and contact points per (pantograph, wire). ``k_split`` [N/m] is the
    penalty stiffness by which a given total force is shared in an overlap (:func:`split_force`).

    Cost: a section is *frozen* (not stepped) while it is at rest (no pantograph has reached it
    since the start), and again once no pantograph has reached it for ``t_left_s`` [s] and its
    force is off. Its motion is then free: independent linear oscillators (as long as no dropper
    reaches its compression limit, which is checked at the end of a catch-up), advanced exactly
    in one step only when needed: when a pantograph reaches it again, or for get_state. Its
    uplift and slack droppers are not evaluated while frozen (``probe``/``support_uplift``
    report 0 at its arms): after ``t_left_s`` its free vibration is not what a pantograph
    passage at a support produces, and it cannot act on any pantograph until one reaches it,
    when it is first caught up. The contact forces are therefore those of stepping every
    section at every step (tests/test_core_catenary_line.py).
    """

    def __init__(self, line: Line, f_cutoff_hz: float = DEFAULT_F_CUTOFF_HZ, n_pantographs: int = 1,
                 k_split: float = DEFAULT_CONTACT_STIFFNESS, t_left_s: float = 0.5):
        self.line = line
        check_resources([s.catenary for s in line.sections], f_cutoff_hz, n_pantographs,
                        where=f"{line.source}: f_cutoff_hz = {f_cutoff_hz!r}")   # all at once
        self.sections = [CatenaryModel(s.catenary, f_cutoff_hz, n_pantographs) for s in line.sections]
        self.n_pantographs, self.k_split, self.t_left_s = n_pantographs, float(k_split), float(t_left_s)
        self.start = np.array([s.start_m for s in line.sections])
        # reach of each wire along the line: first to last support, and the extra spans at the
        # two line ends (an overlap end's wire goes up to its anchor: not reachable)
        self.reach = np.array([[s.start_m, s.end_m] for s in line.sections])
        first, last = line.sections[0].catenary.section, line.sections[-1].catenary.section
        self.reach[0, 0] -= first.extra_spans * first.span_length_m
        self.reach[-1, 1] += last.extra_spans * last.span_length_m
        self.support_x = np.concatenate([m.support_x + x0 for m, x0 in zip(self.sections, self.start)])
        self.dropper_x = np.concatenate([m.dropper_x + x0 for m, x0 in zip(self.sections, self.start)])
        self.arm_section = np.concatenate([np.full(len(m.support_x), i) for i, m in enumerate(self.sections)])
        self._arm0 = np.cumsum([0] + [len(m.support_x) for m in self.sections])
        self.section_start_m, self.section_end_m = line.start_m, line.end_m
        self.wave_speed_mps = line.wave_speed_mps
        self.n_modes_contact = sum(m.n_modes_contact for m in self.sections)
        self.n_modes_messenger = sum(m.n_modes_messenger for m in self.sections)
        self._arms_cache = self._arm_rows = (None, None)
        self._all_arms = np.arange(len(self.support_x))
        self._reach = [tuple(r) for r in self.reach.tolist()]
        self._start = self.start.tolist()
        self._layouts = {}
        self.reset()

    # ------------------------------------------------------------------ bookkeeping
    def reset(self):
        for m in self.sections:
            m.reset()
        ns = len(self.sections)
        self.time = 0.0
        self.frozen = np.ones(ns, dtype=bool)      # not stepped; advanced exactly when needed
        self.loaded = np.zeros(ns, dtype=bool)     # carried force at the end of the last step
        self.at_rest = np.ones(ns, dtype=bool)     # never loaded since the reset: static state
        self.last_reached = np.full(ns, -np.inf)   # line time a pantograph last reached it [s]
        self.F_wire = np.zeros((self.n_pantographs, 2))
        self._points = None
        self._sec_x = (None, None)                 # (x, {section: its local positions}) of the last step

    def points(self, x):
        """Contact points at line positions x: [(pantograph k, section s, local x)], in
        pantograph then section order. Raises ValueError for a position no wire reaches.
        Kept for the last x given as a tuple (a slave's step and outputs pass the same one)."""
        last = self._points
        if last is not None and x is last[0]:
            return last[1]
        xs = [float(v) for v in x] if type(x) is tuple else np.atleast_1d(np.asarray(x, dtype=float)).tolist()
        pts = []
        for k, xk in enumerate(xs):
            hit = [s for s, (lo, hi) in enumerate(self._reach) if lo <= xk <= hi]
            if not math.isfinite(xk) or not hit:
                raise ValueError(f"x = {xk!r} m: outside the line [{self.reach[0, 0]:g}, "
                                 f"{self.reach[-1, 1]:g}] m")
            pts += [(k, s, xk - self._start[s]) for s in hit]
        if type(x) is tuple:
            self._points = (x, pts)
        return pts

    def _layout(self, pts):
        """What a step and the outputs need to know of the points' (pantograph, section) pairs,
        kept per pairing (it changes only where a pantograph enters or leaves a wire): by_sec
        {section: point indices}, the index arrays, each point's wire (0 first, 1 second) ..."""
        key = tuple((k, s) for k, s, _ in pts)
        lay = self._layouts.get(key)
        if lay is None:
            by_sec = {}
            for c, (k, s) in enumerate(key):
                by_sec.setdefault(s, []).append(c)
            wire = [int(c > 0 and key[c - 1][0] == k) for c, (k, _) in enumerate(key)]
            head = np.array([k for k, _ in key])
            lay = {"by_sec": by_sec, "order": list(by_sec), "head": head, "wire": wire,
                   "n_x": key[-1][0] + 1, "free": [s for s in range(len(self.sections)) if s not in by_sec],
                   "solve": {}}
            if len(self._layouts) > 64:
                self._layouts.clear()
            self._layouts[key] = lay
        return lay

    def _catch_up(self, s):
        """Advance a frozen section to the line time: one exact step of its free motion."""
        m = self.sections[s]
        lag = self.time - m.time
        if lag > 1e-12 * max(1.0, self.time):
            if self.at_rest[s]:
                m.time = self.time                 # the static state at any time
            else:
                m.step(lag, (0.0,), (0.0,))

    # ------------------------------------------------------------------ stepping
    def step(self, dt, x, F=None, contact=None):
        """Advance by dt [s]; returns the end-of-step total force per pantograph [N].

        F: end-of-step total upward force per pantograph [N], shared among the wires it reaches
        by :func:`split_force` at the wire heights of the start of the step. Or ``contact(w_free,
        C, head, fixed=(heads, forces)) -> F`` per contact point (e.g. PenaltyHeads), solved
        jointly with the step of every section a pantograph reaches; ``fixed``: forces already
        applied this step on other points of those heads. Per-wire forces: ``F_wire`` (n_p, 2).
        With ``contact`` (and not ``reference``): :meth:`_step_contact`, the same steps with the
        bookkeeping of the points kept per pairing of pantographs and wires."""
        if contact is not None and not self.reference:
            return self._step_contact(dt, x, contact)
        pts = self.points(x)
        by_sec = {}
        for c, (k, s, xl) in enumerate(pts):
            by_sec.setdefault(s, []).append(c)
        for s in by_sec:
            if self.frozen[s]:
                self._catch_up(s)
                self.frozen[s] = False
            self.last_reached[s] = self.time + dt
        Fp = np.zeros(len(pts))
        if contact is None:
            F = np.asarray(F, dtype=float).reshape(-1)
            for k in range(len(F)):
                cs = [c for c in range(len(pts)) if pts[c][0] == k]
                if len(cs) == 1:
                    Fp[cs[0]] = F[k]
                else:
                    w = [self._height(pts[c][1], pts[c][2]) for c in cs]
                    Fp[cs] = split_force(F[k], w, self.k_split)
        if contact is not None:
            self._step_implicit(dt, by_sec, np.array([k for k, _, _ in pts]),
                                {s: tuple(pts[c][2] for c in cs) for s, cs in by_sec.items()}, contact, Fp)
        else:
            for s, cs in by_sec.items():
                self.sections[s].step(dt, tuple(pts[c][2] for c in cs), Fp[cs])
        for s, m in enumerate(self.sections):        # free sections: force ramped off, then frozen
            if s in by_sec or self.frozen[s]:
                continue
            m.step(dt, (0.0,), (0.0,))
            self.loaded[s] = False
            self.frozen[s] = self.time + dt - self.last_reached[s] >= self.t_left_s
        for s, cs in by_sec.items():
            self.loaded[s] = bool(np.any(Fp[cs] != 0.0))
            self.at_rest[s] &= not self.loaded[s]
        self.time += dt
        return self._per_pantograph(pts, Fp)

    reference = False   # True: every step and probe by the plain reference code (tests compare)

    def _step_contact(self, dt, x, contact):
        """step(dt, x, contact=...) as the reference code computes it (the same calls of the
        sections and of ``contact``, with the same arguments), the bookkeeping of the points
        from :meth:`_layout`; each section's positions kept for :meth:`probe`."""
        pts = self.points(x)
        lay = self._layout(pts)
        by_sec, frozen = lay["by_sec"], self.frozen
        t_end = self.time + dt
        for s in lay["order"]:
            if frozen[s]:
                self._catch_up(s)
                frozen[s] = False
            self.last_reached[s] = t_end
        sec_x = {s: tuple([pts[c][2] for c in cs]) for s, cs in by_sec.items()}
        self._sec_x = (x, sec_x)
        Fp = np.zeros(len(pts))
        self._step_implicit(dt, by_sec, lay["head"], sec_x, contact, Fp, lay["solve"])
        for s in lay["free"]:                        # free sections: force ramped off, then frozen
            if frozen[s]:
                continue
            self.sections[s].step(dt, (0.0,), (0.0,))
            self.loaded[s] = False
            frozen[s] = t_end - self.last_reached[s] >= self.t_left_s
        Fl = Fp.tolist()
        for s, cs in by_sec.items():
            loaded = any(Fl[c] != 0.0 for c in cs)
            self.loaded[s] = loaded
            if loaded:
                self.at_rest[s] = False
        self.time += dt
        return self._per_pantograph(pts, Fp, lay)

    def _per_pantograph(self, pts, Fp, lay=None):
        """Total force per pantograph [N]; fills F_wire (first and second wire reached)."""
        n_x = pts[-1][0] + 1
        if self.F_wire.shape[0] != n_x:
            self.F_wire = np.zeros((n_x, 2))
        self.F_wire[:] = 0.0
        if lay is not None:                              # the layout knows each point's wire
            Fw = self.F_wire
            for (k, _, _), wire, f in zip(pts, lay["wire"], Fp.tolist()):
                Fw[k, wire] = f
            return Fw.sum(axis=1)
        second = False
        for c, ((k, s, xl), f) in enumerate(zip(pts, Fp)):
            second = c > 0 and pts[c - 1][0] == k
            self.F_wire[k, int(second)] = f
        return self.F_wire.sum(axis=1)

    def _step_implicit(self, dt, by_sec, head, sec_x, contact, Fp, plans=None):
        """Step the reached sections one inside the other's contact callback, so that the
        innermost call sees every section's free heights and compliance and solves all contact
        points jointly. A re-solve asked for by a section whose inner sections have finished
        their step (dropper slack found late) keeps those sections' forces (``fixed``).
        by_sec {section: its point indices}, head: each point's pantograph, sec_x {section: its
        positions}; ``plans``: a dict keeping each solve's index arrays (else built per solve)."""
        order = list(by_sec)
        plans = {} if plans is None else plans
        data, done = {}, set()

        def solve():
            pending = tuple(s for s in order if s not in done and s in data)
            plan = plans.get(pending)
            if plan is None:
                cs = [c for s in pending for c in by_sec[s]]
                fixed = [c for c in range(len(head)) if c not in cs]
                plan = plans[pending] = (np.array(cs), head[cs], np.array(fixed, dtype=int), head[fixed])
            cs, head_cs, fixed, head_fixed = plan
            if len(pending) == 1:
                w_free, C = data[pending[0]]
            else:
                C = np.zeros((len(cs), len(cs)))
                i = 0
                for s in pending:
                    j = len(by_sec[s])
                    C[i:i + j, i:i + j] = data[s][1]
                    i += j
                w_free = np.concatenate([data[s][0] for s in pending])
            Fp[cs] = contact(w_free, C, head_cs, fixed=(head_fixed, Fp[fixed]))

        def nest(i):
            s = order[i]

            def cb(w_free, C):
                inner = s not in data and i + 1 < len(order)
                data[s] = (np.asarray(w_free, dtype=float), np.asarray(C, dtype=float))
                if inner:
                    nest(i + 1)                      # the innermost section solves for all
                else:
                    solve()
                return Fp[by_sec[s]]

            self.sections[s].step(dt, sec_x[s], contact=cb)
            done.add(s)

        nest(0)

    # ------------------------------------------------------------------ outputs
    def _height(self, s, xl):
        w, _ = self.sections[s].contact_height((xl,))
        return float(w[0])

    def contact_height(self, x):
        """(w, v) per pantograph at line positions x: the lowest wire it reaches [m], [m/s]."""
        pts = self.points(x)
        n_p = max(k for k, _, _ in pts) + 1
        w, v = np.full(n_p, np.inf), np.zeros(n_p)
        for k, s, xl in pts:
            if self.frozen[s]:
                self._catch_up(s)
            wk, vk = self.sections[s].contact_height((xl,))
            if wk[0] < w[k]:
                w[k], v[k] = wk[0], vk[0]
        return w, v

    def wire_heights(self, x):
        """(n_p, 2) heights of the first and second wire each pantograph reaches (NaN: none)."""
        out = np.full((len(np.atleast_1d(x)), 2), np.nan)
        n_wire = np.zeros(len(out), dtype=int)
        for k, s, xl in self.points(x):
            if self.frozen[s]:
                self._catch_up(s)
            out[k, n_wire[k]] = self._height(s, xl)
            n_wire[k] += 1
        return out

    def _arm_groups(self, arms):
        """[(section, positions in arms, its local arm indices)] of the sections with arms in
        ``arms``, cached for the last arms object."""
        key, groups = self._arms_cache
        if key is not arms:
            a = np.asarray(arms, dtype=int)
            groups = [(s, np.nonzero(self.arm_section[a] == s)[0]) for s in range(len(self.sections))]
            groups = [(s, sel, a[sel] - self._arm0[s]) for s, sel in groups if len(sel)]
            self._arms_cache = (arms, groups)
        return groups

    def support_uplift(self, arms=None):
        """Dynamic uplift [m] at the registration arms (indices into support_x; all by default);
        0 at the arms of frozen sections (not evaluated, see the class doc)."""
        arms = self._all_arms if arms is None else arms
        up = np.zeros(len(arms))
        for s, sel, local in self._arm_groups(arms):
            if not self.frozen[s]:
                up[sel] = self.sections[s].support_uplift(local)
        return up

    def probe(self, x, arms):
        """(w, v, uplift at ``arms``) as CatenaryModel.probe: the slave's per-step outputs. Not
        ``reference``: the same products (the same values, bit for bit) from the shapes the step
        looked up (CatenaryModel.contact_height_each) and the arms' rows of B_arm kept."""
        if self.reference:
            w, v = self.contact_height(x)
            return w, v, self.support_uplift(arms)
        pts = self.points(x)
        lay = self._layout(pts)
        by_sec = lay["by_sec"]
        last_x, sec_x = self._sec_x
        if last_x is not x:
            sec_x = {s: tuple([pts[c][2] for c in cs]) for s, cs in by_sec.items()}
        hv = {}
        for s in by_sec:
            if self.frozen[s]:
                self._catch_up(s)
            hv[s] = iter(self.sections[s].contact_height_each(sec_x[s]))
        n_p = lay["n_x"]
        w, v = np.full(n_p, np.inf), np.zeros(n_p)
        for k, s, _ in pts:                              # the lowest wire of each pantograph
            wk, vk = next(hv[s])
            if wk < w[k]:
                w[k], v[k] = wk, vk
        key, rows = self._arm_rows
        if key is not arms:                              # the arms' rows of B_arm, per section
            rows = {s: self.sections[s].B_arm[local] for s, _, local in self._arm_groups(arms)}
            self._arm_rows = (arms, rows)
        up = np.zeros(len(arms))
        for s, sel, _ in self._arm_groups(arms):
            if not self.frozen[s]:
                up[sel] = rows[s] @ self.sections[s].eta_view
        return w, v, up

    def check_step(self, dt) -> None:
        """CatenaryModel.check_step of every section (CatenaryInputError naming the first whose
        droppers are too stiff for steps of dt [s])."""
        for m in self.sections:
            m.check_step(dt)

    @property
    def n_slack(self) -> int:
        """Droppers at their compression limit now, in the sections not frozen."""
        return sum(m.n_slack for s, m in enumerate(self.sections) if not self.frozen[s])

    # ------------------------------------------------------------------ statics
    def set_static_contact(self, x, F):
        """Static equilibrium under total forces F [N] at line positions x, shared among the
        wires each pantograph reaches by split_force at the dead-load heights."""
        self.reset()
        pts = self.points(x)
        F = np.asarray(F, dtype=float).reshape(-1)
        Fp = np.zeros(len(pts))
        for k in range(len(F)):
            cs = [c for c in range(len(pts)) if pts[c][0] == k]
            w = [self.sections[pts[c][1]].static_height(pts[c][2]) for c in cs]
            Fp[cs] = split_force(F[k], w, self.k_split) if len(cs) > 1 else F[k]
        self._apply_static(pts, Fp)
        return self._per_pantograph(pts, Fp)

    def set_static_heads(self, x, y, k_c):
        """Static equilibrium with penalty springs k_c [N/m] to heads held at heights y [m]
        (catenary-side contact); returns the total force per pantograph [N]."""
        self.reset()
        pts = self.points(x)
        head = np.array([k for k, _, _ in pts])
        w0 = np.array([self.sections[s].static_height(xl) for _, s, xl in pts])
        C = np.zeros((len(pts), len(pts)))         # static compliance, block per section
        for j, (_, s, _) in enumerate(pts):
            same = [i for i, p in enumerate(pts) if p[1] == s]
            unit = [1.0 if i == j else 0.0 for i in same]
            C[same, j] = self.sections[s].static_response([pts[i][2] for i in same], unit)
        y = np.asarray(y, dtype=float)
        Fp = solve_contacts(y, np.zeros(len(y)), head, w0, C, np.full(len(pts), float(k_c)),
                            reference=self.reference)
        self._apply_static(pts, Fp)
        return self._per_pantograph(pts, Fp)

    def static_compliance(self, x, probe_N: float = 100.0):
        """(w0 [m], C [m/N]) at line positions x: static heights of the wire reached without
        contact forces and the compliance w = w0 + C·F for total upward forces F (from n + 1
        static solves; linear droppers, the overlap share of set_static_contact)."""
        x = [float(v) for v in np.atleast_1d(x)]
        n = len(x)

        def heights(F):
            self.set_static_contact(x, F)
            return np.asarray(self.contact_height(x)[0], dtype=float)

        w0 = heights(np.zeros(n))
        C = np.column_stack([(heights(probe_N * np.eye(n)[j]) - w0) / probe_N for j in range(n)])
        return w0, C

    def _apply_static(self, pts, Fp):
        for s, m in enumerate(self.sections):
            cs = [c for c, p in enumerate(pts) if p[1] == s]
            if cs and np.any(Fp[cs] != 0.0):
                m.set_static_contact([pts[c][2] for c in cs], Fp[cs])
                self.frozen[s] = self.at_rest[s] = False
                self.loaded[s] = True

    def static_height(self, x) -> float:
        """Static height of the lowest wire reached at line position x [m]."""
        return min(self.sections[s].static_height(xl) for _, s, xl in self.points([x]))

    # ------------------------------------------------------------------ state
    def get_state(self) -> dict:
        """JSON-serialisable state (every section advanced to the line time)."""
        for s in range(len(self.sections)):
            if self.frozen[s]:
                self._catch_up(s)
        return {"time": self.time, "frozen": self.frozen.tolist(), "loaded": self.loaded.tolist(),
                "at_rest": self.at_rest.tolist(), "last_reached": [max(t, -1e300) for t in self.last_reached],
                "F_wire": self.F_wire.tolist(),
                "sections": [m.get_state() for m in self.sections]}

    def set_state(self, state: dict) -> None:
        if len(state["sections"]) != len(self.sections):
            raise ValueError(f"state: {len(state['sections'])} sections, the line has {len(self.sections)}")
        for m, st in zip(self.sections, state["sections"]):
            m.set_state(st)
        self.time = float(state["time"])
        self.frozen = np.array(state["frozen"], dtype=bool)
        self.loaded = np.array(state["loaded"], dtype=bool)
        self.at_rest = np.array(state["at_rest"], dtype=bool)
        self.last_reached = np.array(state["last_reached"], dtype=float)
        self.F_wire = np.array(state["F_wire"], dtype=float).reshape(-1, 2)


def build_model(desc, f_cutoff_hz: float = DEFAULT_F_CUTOFF_HZ, n_pantographs: int = 1, **line_options):
    """CatenaryModel for a catenary, LineModel for a line (``line_options``: LineModel's)."""
    if isinstance(desc, Line):
        return LineModel(desc, f_cutoff_hz, n_pantographs, **line_options)
    return CatenaryModel(desc, f_cutoff_hz, n_pantographs)


def as_line(desc) -> Line:
    """A catenary as a line of one section starting at 0 (a line stays as it is)."""
    return desc if isinstance(desc, Line) else Line((TensionSection("1", desc, 0.0),), (), desc.source)


class PenaltyHeads:
    """contact(w_free, C, head) for LineModel.step: penalty springs k_c [N/m] to heads at
    y_free + comp * (their total force) [m] (comp = 0: heads held at y, catenary-side contact)."""

    reference = False   # True: numpy arrays and solve_contacts' reference solves (tests compare)

    def __init__(self, y_free, comp, k_c):
        self.y_free, self.comp, self.k_c = y_free, comp, k_c

    def __call__(self, w_free, C, head, fixed=((), ())):
        if not self.reference:                       # the same values as Python floats
            y, comp = [float(v) for v in self.y_free], self.comp
            for k, f in zip(*fixed):
                y[k] += float(comp[k]) * float(f)
            k_c = [float(self.k_c[h]) for h in head]
            return solve_contacts(y, comp, head, w_free, C, k_c)
        y = np.array(self.y_free, dtype=float)
        comp = np.asarray(self.comp, dtype=float)
        for k, f in zip(*fixed):                     # forces already applied elsewhere
            y[k] += comp[k] * f
        k_c = np.asarray(self.k_c, dtype=float)[head]
        return solve_contacts(y, comp, head, w_free, C, k_c, reference=True)
