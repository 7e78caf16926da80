"""report.png: the report sheet of a run, one column per pantograph.

No FMI here. matplotlib's Agg canvas directly (no pyplot, no global backend switch); written
atomically. What the sheet shows is a :class:`ReportSheet`.
"""

from __future__ import annotations

import io
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from cosim.assess.figures import FIGURE_LABELS, FIGURE_UNITS, FIGURES
from cosim.assess.tables import figure_limits, figure_marks, verdict_lines
from cosim.process.files import atomic_write_bytes

__all__ = ["ReportSheet", "write_report_png", "report_figure"]

_MARK_TEXT = {"OK": "OK", "FAIL": "FAIL", "XFAIL": "FAIL, expected"}
_MARK_COLOUR = {"OK": "#c8f0c8", "FAIL": "#f5c0c0", "XFAIL": "#f8dcb0"}


@dataclass
class ReportSheet:
    """What report.png shows.

    ``pantographs``: sequence of mappings with ``name`` (str), ``x_m`` (position [m] per sample),
    ``F_N`` (raw contact force [N]) and optionally ``F_filtered_N`` (low-pass force [N]),
    ``w_m`` (contact-wire height at the contact point [m]) and ``figures`` (the eight figures).
    ``window_m``: ``(start_m, end_m)`` analysis window, shaded. ``uplift_m``: optional
    (time x supports) support uplift [m] on the same samples, drawn in mm against each
    pantograph's position (one column: the maximum over the arms in the window).
    ``support_x`` / ``dropper_x``: positions [m], solid grey / dotted lines. ``section_ends_m``:
    first and last supports of the tension sections of a line [m] (dashed black);
    ``overlaps_m``: their overlaps as (start_m, end_m), shaded orange; ``windows``: the
    windows of a line as (name, start_m, end_m), each drawn in a panel of its own.
    ``acceptance``: the :func:`cosim.assess.standards.evaluate_acceptance` dict or None: the
    table shows each pantograph's figures, limits and OK / FAIL / "FAIL, expected" cells, with
    the verdict and notes under it. ``parameters``: optional {label: text} of the run, the
    sheet's header; ``title``: the sheet's title.
    """
    pantographs: Sequence[Mapping]
    window_m: tuple | None = None
    uplift_m: np.ndarray | None = None
    support_x: Sequence[float] = ()
    dropper_x: Sequence[float] = ()
    section_ends_m: Sequence[float] = ()
    overlaps_m: Sequence[tuple] = ()
    windows: Sequence[tuple] = ()
    acceptance: Mapping | None = None
    parameters: Mapping | None = None
    title: str | None = None
    _uplift: np.ndarray | None = field(default=None, init=False, repr=False)

    def __post_init__(self):
        p = self.pantographs
        if isinstance(p, Mapping) or not isinstance(p, Sequence) or not p:
            raise ValueError("pantographs must be a non-empty sequence of mappings")
        if self.uplift_m is not None:
            up = np.asarray(self.uplift_m, dtype=float)
            self._uplift = up[:, None] if up.ndim == 1 else up


def write_report_png(path, sheet: ReportSheet, dpi: int = 110) -> None:
    """Write ``sheet`` to ``path`` (PNG, atomically). Legends sit outside the plotting areas, so
    they hide no data. RuntimeError if matplotlib is not installed.

    Compressed at zlib level 3, not PIL's 6: the same pixels, the file 6-10 % larger, encoded
    in about half the time (a line's sheet, ~3.2 Mpixel at 110 dpi: ~0.12 s instead of ~0.21 s)."""
    buf = io.BytesIO()
    report_figure(sheet, dpi).savefig(buf, format="png", pil_kwargs={"compress_level": 3})
    atomic_write_bytes(path, buf.getvalue())


def report_figure(sheet: ReportSheet, dpi: int = 110):
    """The matplotlib Figure of ``sheet`` (Agg canvas): per pantograph the force over the
    distance it ran, the wire height and uplift, a force panel per window of a line, and the
    table."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - exercised only without matplotlib
        raise RuntimeError(f"report.png needs matplotlib, which is not importable: {exc}") from exc
    head = [0.22] if sheet.parameters else []
    ratios = head + [1.0, 1.0] + ([0.8] if sheet.windows else []) + [1.15]
    ncol = len(sheet.pantographs)
    fig = Figure(figsize=(7.5 * ncol, 2.0 + 3.6 * (len(ratios) - len(head)) + 1.5 * len(head)),
                 dpi=dpi)
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(len(ratios), ncol, height_ratios=ratios)
    if sheet.title:
        fig.suptitle(sheet.title)
    if sheet.parameters:
        _header(fig.add_subplot(gs[0, :]), sheet.parameters)
    top = len(head)
    for j, p in enumerate(sheet.pantographs):
        name = str(p.get("name", f"pantograph {j + 1}"))
        ax1 = fig.add_subplot(gs[top, j])
        ax2 = fig.add_subplot(gs[top + 1, j], sharex=ax1)
        _force_panel(ax1, p, name, sheet)
        _height_panel(ax2, p, sheet)
        if sheet.windows:
            _window_panels(fig, gs[top + 2, j], p, sheet)
        _table_panel(fig.add_subplot(gs[-1, j]), p, name, sheet)
    _lay_out(fig, sheet)
    return fig


def _lay_out(fig, sheet: ReportSheet) -> None:
    """Tight layout, leaving the space the suptitle needs, by the engine itself and not kept on
    the figure: ``fig.tight_layout`` leaves a placeholder layout engine for which savefig draws
    the whole figure once more (~0.2 s on a line's sheet, ~0.05 s on a section's; the same
    axes and pixels)."""
    from matplotlib.layout_engine import TightLayoutEngine
    TightLayoutEngine(rect=(0.0, 0.0, 1.0, 0.97) if sheet.title else None).execute(fig)


def _header(ax, parameters: Mapping) -> None:
    ax.axis("off")
    items = list(parameters.items())
    half = (len(items) + 1) // 2
    for c, chunk in enumerate((items[:half], items[half:])):
        ax.text(0.56 * c, 1.0, "\n".join(f"{k}: {v}" for k, v in chunk), va="top", ha="left",
                fontsize=8, family="monospace", transform=ax.transAxes)


def _run_extent(x: np.ndarray) -> tuple[float, float]:
    """The x range [m] a pantograph ran, with 2 % margin: the axis covers what was run."""
    lo, hi = float(np.min(x)), float(np.max(x))
    pad = 0.02 * (hi - lo) if hi > lo else 1.0
    return lo - pad, hi + pad


def _line_marks(ax, sheet: ReportSheet, legend: bool, xlim) -> None:
    """The window, overlaps, section ends, supports and droppers inside ``xlim``."""
    lbl = (lambda text: text) if legend else (lambda text: None)
    if sheet.window_m is not None:
        ax.axvspan(float(sheet.window_m[0]), float(sheet.window_m[1]), color="tab:blue",
                   alpha=0.10, lw=0, label=lbl("analysis window"))
    for k, (a, b) in enumerate(sheet.overlaps_m):
        ax.axvspan(float(a), float(b), color="tab:orange", alpha=0.15, lw=0,
                   label=lbl("overlap") if k == 0 else None)
    from matplotlib.collections import LineCollection
    # one collection per kind (hundreds of axvline artists make the figure slow); what
    # ax.vlines(xs, 0, 1, ...) adds, without its masked arrays and data-limit update (the x
    # limits are the caller's)
    for xs, label, style in ((sheet.section_ends_m, "section end", ("k", 1.2, "--")),
                             (sheet.support_x, "support", ("0.55", 0.9, "-")),
                             (sheet.dropper_x, "dropper", ("0.7", 0.6, ":"))):
        xs = np.asarray(xs, dtype=float)
        xs = xs[(xs >= xlim[0]) & (xs <= xlim[1])]
        if xs.size:
            seg = np.zeros((xs.size, 2, 2))
            seg[:, :, 0], seg[:, 1, 1] = xs[:, None], 1.0
            colour, lw, ls = style
            ax.add_collection(LineCollection(seg, colors=colour, linewidths=lw, linestyles=ls,
                                             transform=ax.get_xaxis_transform(),
                                             label=lbl(label)), autolim=False)


def _force_panel(ax, p: Mapping, name: str, sheet: ReportSheet) -> None:
    x, F = np.asarray(p["x_m"], dtype=float), np.asarray(p["F_N"], dtype=float)
    xlim = _run_extent(x)
    _line_marks(ax, sheet, True, xlim)
    ax.plot(x, F, color="tab:blue", alpha=0.35, lw=0.6, label="raw")
    Ff = None if p.get("F_filtered_N") is None else np.asarray(p["F_filtered_N"], dtype=float)
    if Ff is not None:
        ax.plot(x, Ff, color="navy", lw=1.1, label="filtered")
    figs = p.get("figures")
    if figs is not None and sheet.window_m is not None:
        lo, hi = float(sheet.window_m[0]), float(sheet.window_m[1])
        fm, sd = float(figs["mean_N"]), float(figs["std_N"])
        ax.hlines([fm], lo, hi, color="k", lw=1.2, label=f"Fm = {fm:.1f} N")
        ax.hlines([fm - 3 * sd, fm + 3 * sd], lo, hi, color="k", lw=1.0, ls="--",
                  label=f"Fm ± 3σ (σ = {sd:.1f} N)")
        if Ff is not None:
            _extremes(ax, x, Ff, lo, hi)
    ax.set_xlim(*xlim)
    ax.set_xlabel("pantograph position [m]")
    ax.set_ylabel("contact force [N]")
    ax.set_title(name)
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.06), fontsize=7, ncol=4, frameon=False)
    ax.grid(alpha=0.2)


def _extremes(ax, x, Ff, lo: float, hi: float) -> None:
    """Markers on the actual maximum and minimum of the filtered force in [lo, hi]."""
    inside = np.nonzero((x >= lo) & (x <= hi))[0]
    if inside.size:
        i_max, i_min = inside[np.argmax(Ff[inside])], inside[np.argmin(Ff[inside])]
        ax.plot(x[i_max], Ff[i_max], "^", color="tab:red", ms=8,
                label=f"max {Ff[i_max]:.1f} N at {x[i_max]:.1f} m")
        ax.plot(x[i_min], Ff[i_min], "v", color="tab:green", ms=8,
                label=f"min {Ff[i_min]:.1f} N at {x[i_min]:.1f} m")


def _height_panel(ax, p: Mapping, sheet: ReportSheet) -> None:
    x = np.asarray(p["x_m"], dtype=float)
    xlim = _run_extent(x)
    _line_marks(ax, sheet, False, xlim)
    if p.get("w_m") is not None:
        ax.plot(x, 1000.0 * np.asarray(p["w_m"], dtype=float), color="tab:green", lw=1.0,
                label="contact-wire height at contact point")
    up = sheet._uplift
    if up is not None and up.shape[0] == x.size:
        one = up.shape[1] == 1
        for k in range(up.shape[1]):
            ax.plot(x, 1000.0 * up[:, k], color="tab:red", lw=0.7, alpha=0.7,
                    label=("steady-arm uplift: maximum over the arms in the window, at each "
                           "instant" if one else "steady-arm uplift, per arm") if k == 0 else None)
    ax.set_xlim(*xlim)
    ax.set_xlabel("pantograph position [m]")
    ax.set_ylabel("height / uplift [mm]")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), fontsize=7, ncol=2,
                  frameon=False)
    ax.grid(alpha=0.2)


def _window_panels(fig, cell, p: Mapping, sheet: ReportSheet) -> None:
    """One force panel per window of a line (running part of a section, or an overlap)."""
    x, F = np.asarray(p["x_m"], dtype=float), np.asarray(p["F_N"], dtype=float)
    Ff = None if p.get("F_filtered_N") is None else np.asarray(p["F_filtered_N"], dtype=float)
    from matplotlib.ticker import MaxNLocator
    sub = cell.subgridspec(1, len(sheet.windows), wspace=0.08)
    first = None
    for i, (wname, lo, hi) in enumerate(sheet.windows):
        ax = fig.add_subplot(sub[0, i], sharey=first)
        first = first or ax
        inside = (x >= lo) & (x <= hi)
        ax.set_xlim(lo, hi)
        _line_marks(ax, sheet, False, (lo, hi))
        ax.plot(x[inside], F[inside], color="tab:blue", alpha=0.35, lw=0.6)
        stats = ""
        if Ff is not None and inside.any():
            ax.plot(x[inside], Ff[inside], color="navy", lw=1.0)
            ax.axhline(float(np.mean(Ff[inside])), color="k", lw=0.9)
            stats = f"\nFm {np.mean(Ff[inside]):.1f} N, σ {np.std(Ff[inside]):.1f} N"
        # y=1.0: the title's place is fixed (matplotlib's automatic placement, which finds the
        # same place here, re-measures the y axis of the panel at every layout pass and draw)
        ax.set_title(f"{wname}: {lo:g}-{hi:g} m{stats}", fontsize=7, y=1.0)
        ax.xaxis.set_major_locator(MaxNLocator(3, prune="both"))
        ax.tick_params(labelsize=6)
        if i:
            ax.tick_params(labelleft=False)
        else:
            ax.set_ylabel("force [N]", fontsize=7)
        ax.grid(alpha=0.2)


def _table_panel(ax, p: Mapping, name: str, sheet: ReportSheet) -> None:
    """The figures with their limits and verdict cells, and the notes under them."""
    ax.axis("off")
    figs = p.get("figures")
    if figs is None:
        ax.text(0.5, 0.5, "no figures", ha="center", va="center")
        return
    acc = sheet.acceptance
    rows = list(acc["rows"]) if acc is not None else []
    marks, limits = figure_marks(rows, name, figs), figure_limits(rows)
    cells, colours = [], []
    for key in FIGURES:
        v = figs.get(key)
        mark = marks.get(key)
        cells.append([FIGURE_LABELS[key], FIGURE_UNITS[key], "-" if v is None else f"{float(v):.2f}",
                      limits.get(key, ""), _MARK_TEXT.get(mark, "")])
        c = _MARK_COLOUR.get(mark, "white")
        colours.append(["white", "white", c, "white", c])
    table = ax.table(cellText=cells, cellColours=colours, bbox=(0.0, 0.30, 1.0, 0.70),
                     colLabels=["figure", "unit", "value", "limit", "result"], cellLoc="center",
                     colWidths=[0.34, 0.07, 0.13, 0.28, 0.18])
    table.auto_set_font_size(False)
    table.set_fontsize(8)
    if acc is not None:
        ax.set_title(f"{acc.get('standard', '')} at {float(acc.get('speed_kmh', 0)):g} km/h",
                     fontsize=9)
        notes = [t for line in verdict_lines(acc, [r for r in rows if r.get("pantograph") in (name, None)])
                 for t in textwrap.wrap(line, 105, subsequent_indent="  ")]
        ax.text(0.0, 0.27, "\n".join(notes), va="top", ha="left", fontsize=7,
                transform=ax.transAxes)
