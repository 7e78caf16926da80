"""study.png (cosim.output.study_plot): laid out with fixed margins and the widest legend
instead of tight_layout, it keeps every label, title and legend inside the figure, the legends
beside their panels and the panels apart, for each kind of study."""
from pathlib import Path

import pytest

from cosim.assess.figures import FIGURES
from cosim.output.study_plot import study_figure
from cosim.study.variants import Study

SPEED = "simulation.speed_kmh"


def _acceptance(i: int) -> dict:
    """An assessment (the criteria of tsi_ene_ac.toml) with a placeholder uplift limit, failing
    two criteria at every third variant."""
    fail = i % 3 == 0
    rows = [{"figure": "mean_N", "criterion": "mean_force_max", "high": 100.0 + i, "passed": True},
            {"figure": "std_N", "criterion": "std_max",
             "high": 30.0, "passed": not fail},
            {"figure": "stat_min_N", "criterion": "stat_min_positive",
             "low": 0.0, "passed": not fail},
            {"figure": "uplift_max_mm", "criterion": "steady_arm_uplift", "high": 60.0,
             "passed": True, "placeholder": True}]
    for r in rows:
        r.update(pantograph="P1", applicable=True, expected_deviation=False)
        r.setdefault("placeholder", False)
    return {"standard": "TSI ENE AC", "passed": not fail, "verdict": "failed" if fail else "passed",
            "parameters": {"steady_arm_free_space_mm": 120.0}, "rows": rows}


def _row(i: int, values: dict) -> dict:
    figs = {f: 100.0 + 3.0 * i + k for k, f in enumerate(FIGURES)}
    return {"id": f"{i:04d}", "values": values, "sample": None, "seed": None, "status": "ok",
            "error": None, "figures": [{"name": "P1", **figs}], "acceptance": _acceptance(i),
            "wall_s": 1.0, "run": {}}


def _case(kind: str):
    if kind == "speed_sweep":
        keys, mc = [SPEED], None
        rows = [_row(i, {SPEED: 200.0 + 10 * i}) for i in range(13)]
    elif kind == "monte_carlo":
        keys, mc = [], {"samples": 40, "seed": 1, "height_sigma_mm": 10.0}
        rows = [_row(i, {}) for i in range(40)]
    elif kind == "parameters":
        keys, mc = [SPEED, "pantograph.params.F_static", "catenary.contact_wire.tension_N",
                    "pantograph.params.m1 + pantograph.params.m2"], None
        rows = [_row(0, {})] + [_row(i + 1, {k: [10.0 * i, 2.0] if "+" in k else 10.0 * i})
                                for i, k in enumerate(keys * 2)]
    else:                                        # nothing finished
        keys, mc = [SPEED], None
        rows = [dict(_row(0, {SPEED: 200.0}), status="failed", figures=None, acceptance=None)]
    study = Study(path=Path("study.toml"), name="a_study_with_a_name", scenario=Path("base.toml"),
                  mode="grid", keys=keys, monte_carlo=mc, standard="TSI ENE AC", out_dir=Path("out"))
    ok = sum(r["status"] == "ok" for r in rows)
    return study, {"summary": {"ok": ok}, "variants": rows}


@pytest.mark.parametrize("kind", ["speed_sweep", "monte_carlo", "parameters", "nothing"])
def test_study_png_keeps_labels_and_legends_inside_and_the_panels_apart(kind):
    study, doc = _case(kind)
    assert study.kind == (kind if kind != "nothing" else "speed_sweep")
    fig = study_figure(study, doc)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height

    def inside(b, what):
        assert b.x0 >= 0 and b.y0 >= 0 and b.x1 <= W and b.y1 <= H, (what, b.bounds, (W, H))

    sup = fig._suptitle.get_window_extent(r)
    inside(sup, "suptitle")
    boxes = []
    for ax in fig.axes:
        tight = ax.get_tightbbox(r)            # tick labels, axis labels, title, legend
        inside(tight, ax.get_title())
        assert tight.y1 <= sup.y0, ("panel under the suptitle", tight.bounds, sup.bounds)
        legend = ax.get_legend()
        if legend is not None:
            lb = legend.get_window_extent(r)
            inside(lb, f"legend of {ax.get_title()!r}")
            assert lb.x0 >= ax.bbox.x1, ("legend over the panel", lb.bounds, ax.bbox.bounds)
        boxes.append(ax.get_tightbbox(r, bbox_extra_artists=[]))
    for upper, lower in zip(boxes, boxes[1:]):  # top to bottom: labels of one clear of the next
        assert lower.y1 <= upper.y0, (upper.bounds, lower.bounds)
    if kind == "monte_carlo":                   # the failed criteria, wrapped onto more lines
        assert fig.axes[0].get_title().count("\n") >= 1


def test_study_png_has_the_pixels_of_the_figure_saved_at_the_default_compression(tmp_path):
    """study.png is written at zlib level 3 (as report.png), not PIL's 6: the same pixels as
    the figure saved with matplotlib's defaults (the reference)."""
    import matplotlib.image
    import numpy as np
    from cosim.output.study_plot import write_study_png
    study, doc = _case("speed_sweep")
    write_study_png(tmp_path / "study.png", study, doc)
    study_figure(study, doc).savefig(tmp_path / "ref.png", format="png")
    got, ref = (matplotlib.image.imread(tmp_path / n) for n in ("study.png", "ref.png"))
    assert got.shape == ref.shape == (780, 1000, 4) and np.array_equal(got, ref)
