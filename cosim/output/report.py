"""Result files of a run: ``metrics.json``, ``timeseries.csv`` and ``report.png``.

No FMI here. ``metrics.json`` follows docs/architecture.md §2 exactly; every file is written atomically
(temporary file in the target directory, flushed and fsync'ed, then ``os.replace``), so a reader
never sees a half-written result and a failed write leaves no file behind.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence

import numpy as np

from cosim.assess.figures import FIGURE_LABELS, FIGURE_UNITS, FIGURES, in_range
from cosim.process.files import atomic_write_bytes

__all__ = ["write_report_png", "report_figure"]


# --------------------------------------------------------------------------- helpers


# --------------------------------------------------------------------------- metrics.json


# --------------------------------------------------------------------------- timeseries.csv


# --------------------------------------------------------------------------- report.png

def _limits(acceptance, name: str, figs) -> dict:
    """{figure: (limit text, passed)} of one pantograph: EN 50318 ranges, or the applicable
    criteria of a criteria set (several on one figure are joined)."""
    out = {}
    if acceptance is None:
        return out
    for r in acceptance["rows"]:
        if "pantograph" in r and (r["pantograph"] != name or not r["applicable"]):
            continue
        if "pantograph" not in r:
            text = f"{float(r['low']):g} .. {float(r['high']):g}"
            ok = figs.get(r["figure"]) is not None and in_range(figs[r["figure"]], r["low"], r["high"])
        else:
            parts = []
            if r["low"] is not None:
                parts.append(f"{'>' if r['strict_low'] else '>='} {r['low']:.4g}")
            if r["high"] is not None:
                parts.append(f"{'<' if r['strict_high'] else '<='} {r['high']:.4g}")
            text, ok = ", ".join(parts), bool(r["passed"])
        if r["figure"] in out:
            text, ok = out[r["figure"]][0] + "; " + text, out[r["figure"]][1] and ok
        out[r["figure"]] = (text, ok)
    return out


def write_report_png(path, pantographs, **kwargs) -> None:
    """Write the figure of :func:`report_figure` (same arguments) as a PNG file, atomically."""
    buf = io.BytesIO()
    report_figure(pantographs, **kwargs).savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())


def report_figure(pantographs, *, support_x=(), dropper_x=(), window_m=None,
                  uplift_m=None, acceptance=None, title=None, parameters=None,
                  dpi: int = 110, section_ends_m=(), overlaps_m=()):
    """A one-figure report (a matplotlib ``Figure``), one column per pantograph.

    ``pantographs``: sequence of mappings with
      * ``name`` (str), ``x_m`` (position [m] per sample), ``F_N`` (raw contact force [N]);
      * optional ``F_filtered_N`` (low-pass force [N]), ``w_m`` (contact-wire height at the
        contact point [m]) and ``figures`` (the eight figures, for the table).
    ``support_x`` / ``dropper_x``: positions [m] drawn as solid grey / dotted vertical lines.
    ``window_m``: ``(start_m, end_m)`` analysis window, shaded. ``uplift_m``: optional
    (time × supports) support uplift [m] on the same samples, drawn in mm against each
    pantograph's position. ``section_ends_m``: first and last supports of the tension sections
    of a line [m] (dashed black lines); ``overlaps_m``: their overlaps as (start_m, end_m),
    shaded orange. ``acceptance``: the :func:`cosim.assess.standards.evaluate_acceptance` dict
    or None; panel 3 shows each pantograph's figures, ranges and OK/FAIL in green/red cells.
    ``parameters``: optional {label: text} of the run (speed, catenary, pantograph, step,
    cut-off, filter, version), printed as the sheet's header.  With figures, the force panel
    carries Fm and Fm ± 3σ over the window and markers on the actual maximum and minimum; a
    one-column ``uplift_m`` is labelled as the maximum over the steady arms in the window.
    Legends sit outside the plotting areas, so they hide no data.

    matplotlib is optional for the package: RuntimeError if it is not installed. Uses the Agg
    canvas directly (no pyplot, no global backend switch).
    """
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - exercised only without matplotlib
        raise RuntimeError(f"report.png needs matplotlib, which is not importable: {exc}") from exc

    if isinstance(pantographs, Mapping) or not isinstance(pantographs, Sequence) or not pantographs:
        raise ValueError("pantographs must be a non-empty sequence of mappings")
    up = None
    if uplift_m is not None:
        up = np.asarray(uplift_m, dtype=float)
        if up.ndim == 1:
            up = up[:, None]

    ncol = len(pantographs)
    fig = Figure(figsize=(7.5 * ncol, 12.5 if parameters else 11.0), dpi=dpi)
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(4 if parameters else 3, ncol,
                          height_ratios=([0.22] if parameters else []) + [1.0, 1.0, 0.95])
    top = 1 if parameters else 0
    if title:
        fig.suptitle(title)
    if parameters:
        axp = fig.add_subplot(gs[0, :])
        axp.axis("off")
        items = list(parameters.items())
        half = (len(items) + 1) // 2
        for c, chunk in enumerate((items[:half], items[half:])):
            axp.text(0.0 + 0.56 * c, 1.0, "\n".join(f"{k}: {v}" for k, v in chunk),
                     va="top", ha="left", fontsize=8, family="monospace", transform=axp.transAxes)

    for j, p in enumerate(pantographs):
        name = str(p.get("name", f"pantograph {j + 1}"))
        x = np.asarray(p["x_m"], dtype=float)
        F = np.asarray(p["F_N"], dtype=float)
        ax1 = fig.add_subplot(gs[top, j])
        ax2 = fig.add_subplot(gs[top + 1, j], sharex=ax1)
        for ax in (ax1, ax2):
            if window_m is not None:
                ax.axvspan(float(window_m[0]), float(window_m[1]), color="tab:blue", alpha=0.10,
                           lw=0, label="analysis window" if ax is ax1 else None)
            for k, (a, b) in enumerate(overlaps_m):
                ax.axvspan(float(a), float(b), color="tab:orange", alpha=0.15, lw=0,
                           label="overlap" if ax is ax1 and k == 0 else None)
            if len(section_ends_m):
                ax.vlines(np.asarray(section_ends_m, dtype=float), 0, 1, color="k", lw=1.2,
                          ls="--", transform=ax.get_xaxis_transform(),
                          label="section end" if ax is ax1 else None)
            # one collection per kind (hundreds of axvline artists make the figure slow)
            for xs, label, style in ((support_x, "support", dict(color="0.55", lw=0.9, ls="-")),
                                     (dropper_x, "dropper", dict(color="0.7", lw=0.6, ls=":"))):
                xs = np.asarray(xs, dtype=float)
                if xs.size:
                    ax.vlines(xs, 0, 1, transform=ax.get_xaxis_transform(), **style,
                              label=label if ax is ax1 else None)
        ax1.plot(x, F, color="tab:blue", alpha=0.35, lw=0.6, label="raw")
        if p.get("F_filtered_N") is not None:
            ax1.plot(x, np.asarray(p["F_filtered_N"], dtype=float), color="navy", lw=1.1,
                     label="filtered")
        figs = p.get("figures")
        if figs is not None and window_m is not None:
            lo, hi = float(window_m[0]), float(window_m[1])
            fm, sd = float(figs["mean_N"]), float(figs["std_N"])
            ax1.hlines([fm], lo, hi, color="k", lw=1.2, label=f"Fm = {fm:.1f} N")
            ax1.hlines([fm - 3 * sd, fm + 3 * sd], lo, hi, color="k", lw=1.0, ls="--",
                       label=f"Fm ± 3σ (σ = {sd:.1f} N)")
            if p.get("F_filtered_N") is not None:
                Ff = np.asarray(p["F_filtered_N"], dtype=float)
                inside = np.nonzero((x >= lo) & (x <= hi))[0]
                if inside.size:
                    i_max, i_min = inside[np.argmax(Ff[inside])], inside[np.argmin(Ff[inside])]
                    ax1.plot(x[i_max], Ff[i_max], "^", color="tab:red", ms=8,
                             label=f"max {Ff[i_max]:.1f} N at {x[i_max]:.1f} m")
                    ax1.plot(x[i_min], Ff[i_min], "v", color="tab:green", ms=8,
                             label=f"min {Ff[i_min]:.1f} N at {x[i_min]:.1f} m")
        ax1.set_xlabel("pantograph position [m]")
        ax1.set_ylabel("contact force [N]")
        ax1.set_title(name)
        ax1.legend(loc="lower center", bbox_to_anchor=(0.5, 1.06), fontsize=7, ncol=4,
                   frameon=False)
        ax1.grid(alpha=0.2)

        if p.get("w_m") is not None:
            ax2.plot(x, 1000.0 * np.asarray(p["w_m"], dtype=float), color="tab:green", lw=1.0,
                     label="contact-wire height at contact point")
        if up is not None and up.shape[0] == x.size:
            one = up.shape[1] == 1
            for k in range(up.shape[1]):
                ax2.plot(x, 1000.0 * up[:, k], color="tab:red", lw=0.7, alpha=0.7,
                         label=("steady-arm uplift: maximum over the arms in the window, at "
                                "each instant" if one else "steady-arm uplift, per arm")
                         if k == 0 else None)
        ax2.set_xlabel("pantograph position [m]")
        ax2.set_ylabel("height / uplift [mm]")
        if ax2.get_legend_handles_labels()[0]:
            ax2.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), fontsize=7, ncol=2,
                       frameon=False)
        ax2.grid(alpha=0.2)

        ax3 = fig.add_subplot(gs[top + 2, j])
        ax3.axis("off")
        if figs is None:
            ax3.text(0.5, 0.5, "no figures", ha="center", va="center")
            continue
        cells, colours = [], []
        ranges = _limits(acceptance, name, figs)
        for key in FIGURES:
            v = figs.get(key)
            val = "-" if v is None else f"{float(v):.2f}"
            if key in ranges:
                limit, ok = ranges[key]
                cells.append([FIGURE_LABELS[key], FIGURE_UNITS[key], val, limit,
                              "OK" if ok else "FAIL"])
                c = "#c8f0c8" if ok else "#f5c0c0"
                colours.append(["white", "white", c, "white", c])
            else:
                cells.append([FIGURE_LABELS[key], FIGURE_UNITS[key], val, "", ""])
                colours.append(["white"] * 5)
        table = ax3.table(cellText=cells, cellColours=colours,
                          colLabels=["figure", "unit", "value", "range", "result"],
                          loc="center", cellLoc="center",
                          colWidths=[0.38, 0.08, 0.16, 0.22, 0.12])
        table.auto_set_font_size(False)
        table.set_fontsize(8)
        table.scale(1.0, 1.35)
        if acceptance is not None:
            ax3.set_title(f"{acceptance.get('standard', '')} at "
                          f"{acceptance.get('speed_kmh', '')} km/h", fontsize=9)

    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.97) if title else None)
    return fig
