"""A line's memory estimate counts what the line really holds (issue 18, D12): identical tension
sections share one set-up (one eigenproblem peak, one copy of its arrays), and only the
sections a pantograph reaches hold shape-table blocks."""
import os
import subprocess
import sys

import pytest

from conftest import ROOT

SCENARIO = """[simulation]
speed_kmh = 250.0
macro_step_s = 1e-3
duration_s = {duration}
[catenary]
file = "line.toml"
[[pantograph]]
x0_m = 5.0
[pantograph.params]
F_static = 120.0
[analysis]
start_m = 60.0
end_m = 120.0
"""


def _line(n_sections, n_spans):
    span = 60.0
    out = [f'[[tension_section]]\nname = "S{i}"\nfile = "builtin"\nn_spans = {n_spans}\n'
           f'start_m = {i * (n_spans - 3) * span}\n' for i in range(n_sections)]
    out += [f'[[overlap]]\nsections = ["S{i}", "S{i + 1}"]\nspans = 3\n'
            'rise_out_mm = [0, 0, 0, 500]\nrise_in_mm = [500, 0, 0, 0]\n'
            for i in range(n_sections - 1)]
    return "\n".join(out)


def _scenario(tmp_path, n_sections, n_spans, duration=2.0):
    (tmp_path / "line.toml").write_text(_line(n_sections, n_spans))
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO.format(duration=duration))
    return path


def test_a_long_line_of_identical_sections_is_not_refused(tmp_path, monkeypatch):
    """100 sections of 20 spans (three distinct: the two ends and the middle ones) and a short
    run: the estimate counts 3 set-ups and blocks in the 2 sections reached, well under 1.5 GB
    (summed section by section: 14 GB); run to the line's end, every section holds
    blocks and the estimate grows by what they take."""
    from cosim.inputs.scenario import load_scenario
    from cosim.run.checks import check_scenario
    from fmu_catenary import resources
    from fmu_catenary.line import load_description
    monkeypatch.setenv(resources.MEMORY_LIMIT_ENV, "1.5")
    check_scenario(load_scenario(_scenario(tmp_path, 100, 20)))      # accepted
    cats = [s.catenary for s in load_description(tmp_path / "line.toml").sections]
    summed = sum(resources.estimate(c, 60.0).model_bytes for c in cats)
    short = resources.estimate_line(cats, 60.0, reached=[i < 2 for i in range(100)])
    full = resources.estimate_line(cats, 60.0)
    assert summed > 13e9 and short.total_bytes < 1.0e9
    block = 8.0 * (round(60.0 / resources.TABLE_DX_M) + 1) * 2 * (short.n_modes // 100 + 1)
    assert full.model_bytes - short.model_bytes == pytest.approx(
        resources.OVERHEAD * 98 * 4 * block, rel=0.02)        # 98 more sections x 4 blocks


_MEASURE = """
import sys
from fmu_catenary import resources
from fmu_catenary.line import LineModel, load_description
line = load_description(sys.argv[1])
steps = int(sys.argv[2])
model = LineModel(line, 60.0, 1)
x = 5.0
for k in range(steps):
    x += 250 / 3.6 * 1e-3
    model.step(1e-3, [x], [120.0])
reached = [s.start_m - 2 * 60.0 <= x for s in line.sections]
est = resources.estimate_line([s.catenary for s in line.sections], 60.0, 1, reached=reached)
hwm = next(int(l.split()[1]) * 1024 for l in open("/proc/self/status") if l.startswith("VmHWM"))
print(hwm, est.total_bytes, sum(reached))
"""


@pytest.mark.parametrize("n_sections, n_spans, steps", [
    (20, 10, 3000),
    pytest.param(100, 20, 2000, marks=pytest.mark.slow),
])
def test_the_line_estimate_bounds_the_measured_peak(tmp_path, n_sections, n_spans, steps):
    """Measured peak RSS (VmHWM, cold set-up cache) of a LineModel stepped through its first
    sections is at or below the estimate, and the estimate within 3x of it."""
    _scenario(tmp_path, n_sections, n_spans)
    env = dict(os.environ, PYTHONPATH=str(ROOT), XDG_CACHE_HOME=str(tmp_path / "cache"),
               OPENBLAS_NUM_THREADS="1")
    run = subprocess.run([sys.executable, "-c", _MEASURE, str(tmp_path / "line.toml"), str(steps)],
                         capture_output=True, text=True, timeout=600, env=env)
    assert run.returncode == 0, run.stderr[-2000:]
    hwm, est, reached = (float(v) for v in run.stdout.split())
    assert reached >= 1
    assert hwm <= est < 3 * hwm, (hwm / 1e6, est / 1e6)
