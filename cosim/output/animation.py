"""``modalcat run --animate``: a GIF of the contact-wire deflection along the section with the
moving pantograph(s), the view CatAna users know.

The frames come from a monolithic run of the scenario (the cores stepped directly: the FMUs
report the wire height only under the pantographs), which agrees with the co-simulation to
within its splitting error (docs/accuracy.md).  matplotlib's PillowWriter (pillow comes with
matplotlib); written to a temporary file and renamed, so no half-written GIF is left.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from fmu_catenary import load_catenary

from cosim.run.monolithic import run_monolithic
from cosim.run.results import n_steps_for

__all__ = ["record_frames", "write_animation"]


def record_frames(scenario, n_frames: int = 60, grid_dx_m: float = 1.0):
    """Run the scenario monolithically and sample the contact-wire height on a grid.

    Returns (x_grid [m], times [s] (n_frames,), heights [m] (n_frames, len(x_grid)) relative to
    the nominal height, static sag included, pantograph positions [m] (n_frames, n_pant)) and the
    run result.  Frames are evenly spaced over the run."""
    cat = load_catenary(scenario.catenary_file)
    n_steps = n_steps_for(scenario, cat.section_length_m)
    every = max(1, n_steps // n_frames)
    x_grid = np.linspace(0.0, cat.section_length_m, int(round(cat.section_length_m / grid_dx_m)) + 1)
    table = {}
    frames = {"t": [], "w": [], "x": []}

    def observe(i, t, model, x):
        if i % every:
            return
        if not table:
            table["P"] = np.array([model.shape_at(xg) for xg in x_grid])
            table["ws"] = np.array([model.static_height(xg) for xg in x_grid])
        frames["t"].append(t)
        frames["w"].append(table["P"] @ model.eta + table["ws"])
        frames["x"].append(np.array(x, dtype=float))

    result = run_monolithic(scenario, observer=observe)
    return (x_grid, np.array(frames["t"]), np.array(frames["w"]), np.array(frames["x"])), result


def write_animation(path, scenario, n_frames: int = 60, fps: int = 10, dpi: int = 72) -> Path:
    """Write the GIF to ``path``; returns it."""
    # here: matplotlib takes ~0.8 s to import, and only an animation needs it
    from matplotlib.animation import PillowWriter
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    (x, t, w, xp), _ = record_frames(scenario, n_frames)
    path = Path(path)
    fig = Figure(figsize=(9.0, 3.2), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    w_mm = 1000.0 * w
    ax.set_xlim(x[0], x[-1])
    pad = 0.1 * (w_mm.max() - w_mm.min() + 1.0)
    ax.set_ylim(w_mm.min() - pad, w_mm.max() + pad)
    ax.set_xlabel("position along the section [m]")
    ax.set_ylabel("contact-wire height [mm]")
    a = scenario.analysis
    ax.axvspan(a.start_m, a.end_m, color="tab:blue", alpha=0.08, lw=0, label="analysis window")
    line, = ax.plot(x, w_mm[0], color="navy", lw=1.0, label="contact wire")
    marks, = ax.plot([], [], "^", color="tab:red", ms=9, label="pantograph")
    title = ax.set_title("")
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.08), ncol=3, fontsize=7, frameon=False)
    ax.grid(alpha=0.25)
    fig.tight_layout()
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".gif")
    os.close(fd)
    try:
        writer = PillowWriter(fps=fps)
        with writer.saving(fig, tmp, dpi):
            for k in range(len(t)):
                line.set_ydata(w_mm[k])
                marks.set_data(xp[k], np.interp(xp[k], x, w_mm[k]))
                title.set_text(f"{scenario.path.name}: t = {t[k]:.2f} s, "
                               f"{scenario.simulation.speed_kmh:g} km/h")
                writer.grab_frame()
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
