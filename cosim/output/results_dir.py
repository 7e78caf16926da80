"""The results directory of a run: metrics.json, timeseries.csv, report.png (and animation.gif)
with a manifest of them, ``.modalcat-results.json``, replacing the output directory atomically
(cosim.process.tempdirs).

Ownership: ModalCat replaces a results directory only if everything in it is its own: the files
its manifest lists (with their sizes), or, without a manifest (older versions, a kill during an
in-place update), regular files named as its results (RESULT_FILES).  A directory holding
anything else is refused before the run (:func:`check_owned`) and again just before the results
are put in place.  A directory that cannot be renamed (a mount point, EBUSY) or is the working
directory is updated in place, file by file, each atomically, the manifest written last.
"""
from __future__ import annotations

import errno
import json
import os
import shutil
from pathlib import Path

import numpy as np

from fmu_catenary.line import Line

from cosim.assess.figures import lowpass_filter
from cosim.output.files import write_metrics_json, write_timeseries_csv
from cosim.output.report import ReportSheet, report_figure, write_report_png
from cosim.process import tempdirs
from cosim.process.signals import raise_if_interrupted
from cosim.version import installed_version
from cosim.errors import InputError

#: the files a run writes into its results directory
RESULT_FILES = ("metrics.json", "timeseries.csv", "report.png", "animation.gif")
#: the manifest of a results directory: {"written_by": "modalcat run", "files": {name: bytes}}
MANIFEST = ".modalcat-results.json"


def _listed(out: Path) -> dict | None:
    """{name: size} of the manifest in ``out``, or None without a readable one."""
    try:
        files = json.loads((out / MANIFEST).read_text(encoding="utf-8"))["files"]
        return {str(k): int(v) for k, v in files.items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def foreign_entries(out) -> list[str]:
    """Names of the entries of the directory ``out`` that ModalCat did not write (sorted; none
    if ``out`` does not exist): anything but its results (the manifest's files with their sizes,
    or without a manifest the RESULT_FILES names as regular files), its manifest, lock and
    temporary parts."""
    out = Path(out)
    listed = _listed(out)
    foreign = []
    try:
        entries = list(os.scandir(out))
    except (FileNotFoundError, NotADirectoryError):
        return []
    for entry in entries:
        name = entry.name
        if name in (MANIFEST, tempdirs.OutputLock.INSIDE) or name.startswith(tempdirs.PART_PREFIX):
            continue
        ours = name in RESULT_FILES and entry.is_file(follow_symlinks=False)
        if ours and listed is not None:
            ours = listed.get(name) == entry.stat(follow_symlinks=False).st_size
        if not ours:
            foreign.append(name)
    return sorted(foreign)


def check_owned(out, file: str, key: str, value) -> None:
    """Before the run: InputError "FILE: KEY = VALUE: reason" if the existing directory ``out``
    holds anything ModalCat did not write (it would be lost when the results replace it)."""
    foreign = foreign_entries(out)
    if foreign:
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3
                                          else "")
        raise InputError.at(file, key, str(value),
                            f"holds files that are not ModalCat results ({shown}); ModalCat "
                            "replaces only its own results directories: give a new or empty "
                            "directory")


def write_outputs(out_dir, result, scenario, figures, acceptance, plot=True, catenary=None,
                  windows=None, animation=None):
    """metrics.json, timeseries.csv and report.png, replacing ``out_dir`` atomically (see the
    module docstring for what may be replaced).
    ``catenary`` (the loaded description) gives the support and dropper lines of the plot; by
    default they are the result's own (the co-simulation knows only the uplift it observed); a
    line also gives its section ends and overlaps. ``windows``: window_figures() or None.
    ``animation(path)``: writes animation.gif with the other files (None: no animation).
    Raises InputError if ``out_dir`` holds something else than ModalCat's results."""
    out_dir = Path(os.path.abspath(out_dir))
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    inside = out_dir.is_dir() and tempdirs.is_mount(out_dir)   # the parent may not be ours
    tmp = (tempdirs.make_dir(out_dir, tempdirs.PART_PREFIX) if inside
           else tempdirs.make_dir(out_dir.parent, f".{out_dir.name}.tmp-"))
    try:
        write_metrics_json(tmp / "metrics.json", figures, acceptance, result.run, windows)
        cols = {"t_s": result.t}
        for k in range(len(result.names)):
            i = k + 1
            cols.update({f"x_{i}_m": result.x[:, k], f"F_{i}_N": result.F[:, k],
                         f"w_{i}_m": result.w[:, k], f"y_head_{i}_m": result.y_head[:, k]})
        cols["uplift_max_m"] = result.uplift.max(axis=1)
        cols["n_slack"] = result.n_slack.astype(float)
        write_timeseries_csv(tmp / "timeseries.csv", cols)
        if plot:
            write_report_png(tmp / "report.png", _report_sheet(result, scenario, figures, acceptance,
                                                             catenary, windows))
        if animation is not None:
            animation(tmp / "animation.gif")
        files = {p.name: p.stat().st_size for p in sorted(tmp.iterdir())}
        (tmp / MANIFEST).write_text(json.dumps({"written_by": "modalcat run", "files": files},
                                               indent=1) + "\n", encoding="utf-8")
        os.chmod(tmp / MANIFEST, tempdirs.file_mode())
        raise_if_interrupted()
        _publish(tmp, out_dir, in_place=inside or _is_cwd(out_dir))
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def _is_cwd(path: Path) -> bool:
    try:
        return os.path.samefile(path, os.getcwd())
    except OSError:
        return False


def _publish(tmp: Path, out: Path, in_place: bool) -> None:
    """Put the complete results ``tmp`` at ``out``: one atomic exchange of the directories, or,
    where ``out`` cannot be renamed (``in_place``, or EBUSY: a mount point), file by file."""
    foreign = foreign_entries(out)
    if foreign:          # written into while the run went on: keep the user's files
        raise InputError(f"{out}: {', '.join(foreign[:3])} appeared in the output directory "
                         "during the run; it is not replaced and the results are not written")
    if not in_place:
        try:
            tempdirs.replace_dir(tmp, out)
            return
        except OSError as exc:
            if exc.errno != errno.EBUSY:
                raise
    tempdirs.replace_in_place(tmp, out, MANIFEST, stale=RESULT_FILES)


def run_report(result, scenario, figures, acceptance, catenary=None, windows=None):
    """The figure of report.png (a matplotlib ``Figure``); arguments as :func:`write_outputs`."""
    return report_figure(_report_sheet(result, scenario, figures, acceptance, catenary, windows))


def _report_sheet(result, scenario, figures, acceptance, catenary, windows) -> ReportSheet:
    """What the report sheet of a run shows (cosim.output.report.ReportSheet)."""
    a = scenario.analysis
    pants = [{"name": n, "x_m": result.x[:, k], "F_N": result.F[:, k],
              "F_filtered_N": lowpass_filter(result.t, result.F[:, k], a.lowpass_hz),
              "w_m": result.w[:, k], "figures": figures[k]}
             for k, n in enumerate(result.names)]
    sx, dx = ((catenary.support_x, catenary.dropper_x) if catenary is not None
              else (result.support_x, result.dropper_x))
    return ReportSheet(pants, window_m=(a.start_m, a.end_m), uplift_m=_window_uplift(result, a),
                       support_x=sx, dropper_x=dx, acceptance=acceptance,
                       title=f"{scenario.path.name}: {result.run.get('master')}",
                       parameters=run_parameters(scenario, result),
                       windows=[(w["name"], w["start_m"], w["end_m"]) for w in windows or ()],
                       **_line_marks(catenary))


def _window_uplift(result, analysis):
    """Uplift [m] per sample: the maximum over the steady arms in the analysis window (the
    co-simulation's catenary FMU reports that maximum already, as its one column)."""
    u, sx = result.uplift, np.asarray(result.support_x, dtype=float)
    if u.shape[1] == 0:
        return None
    if u.shape[1] == len(sx):
        inside = (sx >= analysis.start_m) & (sx <= analysis.end_m)
        if inside.any():
            u = u[:, inside]
    return u.max(axis=1)


def run_parameters(scenario, result) -> dict:
    """What a report sheet states about the run: {label: text}."""
    sim, a = scenario.simulation, scenario.analysis
    pants = "; ".join(
        f"{p.name}: {'built-in' if p.is_builtin else Path(p.fmu).name}"
        + (" " + ", ".join(f"{k}={v:g}" for k, v in p.params.items()) if p.params else "")
        + f" from x0={p.x0_m:g} m" for p in scenario.pantographs)
    return {"speed": f"{sim.speed_kmh:g} km/h",
            "catenary": Path(scenario.catenary_file).name if scenario.catenary_file
            else "built-in EN 50318:2002 reference",
            "pantograph": pants,
            "step": f"{sim.macro_step_s * 1e3:g} ms ({result.run.get('master')}"
                    + ("; contact solved in the catenary" if result.run.get("contact") == "catenary"
                       else "") + ")",
            "cut-off": f"modes to {sim.f_cutoff_hz:g} Hz",
            "filter": f"low-pass {a.lowpass_hz:g} Hz; window {a.start_m:g}-{a.end_m:g} m",
            "ModalCat": installed_version()}


def _line_marks(desc):
    """Section ends and overlaps of a line for the report (nothing for one catenary)."""
    if not isinstance(desc, Line):
        return {}
    return {"section_ends_m": sorted({x for s in desc.sections for x in (s.start_m, s.end_m)}),
            "overlaps_m": [(o.start_m, o.end_m) for o in desc.overlaps]}

