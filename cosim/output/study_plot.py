"""study.png: speed sweeps (figures against speed, with the limits of the assessment), Monte
Carlo studies (histograms with P5/P50/P95) and parameter studies (figures against each varied
value).  matplotlib's Agg canvas, no pyplot; written atomically."""
from __future__ import annotations

import io
import json
import textwrap

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from cosim.assess.tables import failed_criteria, verdict_cell
from cosim.process.files import atomic_write_bytes as _atomic_write_bytes

__all__ = ["study_figure", "write_study_png"]


def _ok_rows(doc):
    return [r for r in doc["variants"] if r["status"] == "ok"]


def _fig(key, rows):
    return np.array([r["figures"][0][key] for r in rows], dtype=float)


def _limit(rows, figure, side):
    """Per-row limit of the first applicable criterion on ``figure`` (NaN where none), and
    whether any of them comes from a placeholder value."""
    out, placeholder = [], False
    for r in rows:
        acc, v = r["acceptance"], np.nan
        for row in (acc or {}).get("rows", []):
            if row["figure"] == figure and row.get("applicable", True) and row.get(side) is not None:
                v = float(row[side])
                placeholder |= bool(row.get("placeholder"))
                break
        out.append(v)
    return np.array(out), placeholder


def _draw_limit(ax, v, rows, figure, label, side="high"):
    """A limit line: dotted black, or dashed grey and labelled where it is a placeholder."""
    lim, placeholder = _limit(rows, figure, side)
    if not np.any(np.isfinite(lim)):
        return
    if placeholder:
        params = next(r["acceptance"].get("parameters", {}) for r in rows if r["acceptance"])
        values = ", ".join(f"{k} = {val:g}" for k, val in params.items())
        ax.plot(v, lim, "--", color="0.45", lw=1.5,
                label=f"{label}\nPLACEHOLDER ({values}):\nnot the line's value")
    else:
        ax.plot(v, lim, "k:", lw=1.5, label=label)


def _failure_bands(axes, rows, speeds):
    """Red bands at the speeds whose assessment fails, named by the failed criteria."""
    for r, v in zip(rows, speeds):
        failed = failed_criteria(r["acceptance"])
        if not failed:
            continue
        for ax in axes:
            ax.axvline(v, color="tab:red", alpha=0.12, lw=6)
        axes[0].text(v, 0.98, "\n".join(failed), rotation=90, va="top", ha="center", fontsize=6,
                     color="tab:red", transform=axes[0].get_xaxis_transform(),
                     bbox=dict(facecolor="white", alpha=0.8, lw=0, pad=1.0))


def _speed_sweep(fig, study, doc):
    rows = sorted(_ok_rows(doc), key=lambda r: r["values"]["simulation.speed_kmh"])
    v = np.array([r["values"]["simulation.speed_kmh"] for r in rows], dtype=float)
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True)
    mean, std = _fig("mean_N", rows), _fig("std_N", rows)
    ax1.plot(v, _fig("max_N", rows), "^-", color="tab:red", label="actual max")
    ax1.plot(v, mean + 3 * std, "--", color="tab:red", label="Fm + 3σ")
    ax1.plot(v, mean, "o-", color="navy", label="mean Fm")
    ax1.plot(v, mean - 3 * std, "--", color="tab:green", label="Fm − 3σ")
    ax1.plot(v, _fig("min_N", rows), "v-", color="tab:green", label="actual min")
    _draw_limit(ax1, v, rows, "mean_N", "limit on Fm")
    ax1.axhline(0.0, color="k", lw=0.8)
    ax1.set_ylabel("contact force [N]")
    ax1.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)
    ax2.plot(v, std, "o-", color="tab:purple", label="σ")
    _draw_limit(ax2, v, rows, "std_N", "limit σ ≤ 0.3 Fm")
    ax2.set_ylabel("standard deviation σ [N]")
    ax2.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)
    ax3.plot(v, _fig("uplift_max_mm", rows), "o-", color="tab:orange",
             label="max uplift at the\nsteady arms in the window")
    _draw_limit(ax3, v, rows, "uplift_max_mm", "limit (free space / 2)")
    ax3.set_ylabel("uplift [mm]")
    ax3.set_xlabel("train speed [km/h]")
    ax3.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)
    for ax in (ax1, ax2, ax3):
        ax.grid(alpha=0.25)
    _failure_bands((ax1, ax2, ax3), rows, v)
    ax1.set_title("speed sweep" + (f": {study.standard} (red bands: assessment failed, "
                                    "named by the failed criteria)" if study.standard else ""),
                  fontsize=10)


def _monte_carlo(fig, study, doc):
    rows = _ok_rows(doc)
    axes = fig.subplots(3, 1)
    for ax, (key, label, unit) in zip(axes, (("std_N", "standard deviation σ", "N"),
                                             ("min_N", "actual minimum", "N"),
                                             ("uplift_max_mm", "max uplift at the steady arms", "mm"))):
        vals = _fig(key, rows)
        ax.hist(vals, bins=max(5, min(30, len(vals) // 2)), color="tab:blue", alpha=0.7,
                label=f"{len(vals)} samples")
        for p, ls in ((5, ":"), (50, "-"), (95, ":")):
            q = np.percentile(vals, p)
            ax.axvline(q, color="k", ls=ls, lw=1.2, label=f"P{p} = {q:.2f} {unit}")
        ax.set_xlabel(f"{label} [{unit}]")
        ax.set_ylabel("variants")
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)
        ax.grid(alpha=0.25)
    mc = study.monte_carlo or {}
    what = (f"σ_height = {mc['height_sigma_mm']:g} mm at every dropper, seed {mc['seed']}"
            if "height_sigma_mm" in mc else "measured height profile")
    counts = {}
    for r in rows:
        for c in failed_criteria(r["acceptance"]):
            counts[c] = counts.get(c, 0) + 1
    fails = ("\n" + textwrap.fill("failed: " + ", ".join(f"{c} in {n}" for c, n in counts.items()), 100)
             if counts else "")
    axes[0].set_title(f"Monte Carlo: {what}{fails}", fontsize=10)


_CHANGE_FIGS = (("mean_N", "Fm"), ("std_N", "σ"), ("stat_max_N", "Fm+3σ"),
                ("stat_min_N", "Fm−3σ"), ("max_N", "max"), ("min_N", "min"),
                ("uplift_max_mm", "uplift [mm]"))


def _parameters(fig, study, doc):
    """One panel per varied key: the change of each figure from the base case (bars, one per
    value), or the figures themselves when there is no base case (grid mode)."""
    rows = _ok_rows(doc)
    base = next((r for r in rows if not r["values"]), None)
    keys = study.keys or ["(base)"]
    axes = np.atleast_1d(fig.subplots(len(keys), 1, squeeze=False)[:, 0])
    pos = np.arange(len(_CHANGE_FIGS))
    for ax, key in zip(axes, keys):
        sel = [r for r in rows if key in r["values"]]
        width = 0.8 / max(len(sel), 1)
        for i, r in enumerate(sel):
            f = r["figures"][0]
            vals = [f[k] - (base["figures"][0][k] if base else 0.0) for k, _ in _CHANGE_FIGS]
            label = r["values"][key]
            label = json.dumps(label)[:28] if isinstance(label, list) else f"{label:g}"
            if r["acceptance"]:
                label += f" ({verdict_cell(r['acceptance'])})"
            ax.bar(pos + (i - (len(sel) - 1) / 2) * width, vals, width, label=label)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xticks(pos, [lbl for _, lbl in _CHANGE_FIGS], fontsize=8)
        ax.set_ylabel("change from base [N, mm]" if base else "value [N, mm]")
        ax.set_title(key, fontsize=9)
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)
        ax.grid(alpha=0.25, axis="y")


# space between the panels [fraction of a panel's height]: what tight_layout finds for each kind
_HSPACE = {"speed_sweep": 0.10, "monte_carlo": 0.34, "parameters": 0.31}


def _layout(fig, hspace: float) -> None:
    """The margins tight_layout finds for these figures, without its own draw of the whole
    figure (~0.1-0.2 s): fixed ones [in] for the tick and axis labels and the titles (a line
    more at the top for each further line of the first panel's title), and on the right the
    widest legend (only the legends are laid out for it)."""
    w, h = fig.get_size_inches()
    renderer = fig.canvas.get_renderer()
    legend_in = max((ax.get_legend().get_window_extent(renderer).width for ax in fig.axes
                     if ax.get_legend() is not None), default=0.0) / fig.dpi
    title_lines = fig.axes[0].get_title().count("\n") + 1
    fig.subplots_adjust(left=0.75 / w, right=max(0.5, 1.0 - (legend_in + 0.2) / w), bottom=0.6 / h,
                        top=1.0 - (0.88 + 0.17 * (title_lines - 1)) / h, hspace=hspace)


def study_figure(study, doc, dpi: int = 100) -> Figure:
    """The figure of study.png for ``doc`` (the study.json document), on an Agg canvas."""
    kind = study.kind
    n = len(study.keys) if kind == "parameters" else 3
    fig = Figure(figsize=(10.0, max(7.0, 2.6 * n)), dpi=dpi)
    FigureCanvasAgg(fig)
    if not _ok_rows(doc):
        ax = fig.subplots()
        ax.axis("off")
        ax.text(0.5, 0.5, "no variant finished", ha="center")
    elif kind == "speed_sweep":
        _speed_sweep(fig, study, doc)
    elif kind == "monte_carlo":
        _monte_carlo(fig, study, doc)
    else:
        _parameters(fig, study, doc)
    fig.suptitle(f"{study.name} ({doc['summary']['ok']} of {len(doc['variants'])} variants)",
                 fontsize=11)
    _layout(fig, _HSPACE[kind])
    return fig


def write_study_png(path, study, doc, dpi: int = 100) -> None:
    """Write study.png for ``doc`` (the study.json document); zlib level 3, as report.png
    (cosim.output.report.write_report_png): the same pixels as PIL's level 6, ~0.01 s sooner
    (of ~0.18 s), the file ~3 % larger."""
    buf = io.BytesIO()
    study_figure(study, doc, dpi).savefig(buf, format="png", pil_kwargs={"compress_level": 3})
    _atomic_write_bytes(path, buf.getvalue())
