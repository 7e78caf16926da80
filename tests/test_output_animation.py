"""``modalcat run --animate``: the GIF of the wire deflection with the moving pantograph."""
import numpy as np
from PIL import Image

from conftest import short_catenary_dict, write_toml
from cosim.output.animation import record_frames
from cosim.cli import main
from cosim.inputs.scenario import load_scenario

SCEN = """[simulation]
speed_kmh = 250.0
duration_s = 2.0
macro_step_s = 1.0e-3
[catenary]
file = "cat.toml"
[[pantograph]]
x0_m = 0.0
[analysis]
start_m = 60.0
end_m = 120.0
"""


def test_frames_show_the_wire_under_the_pantograph_and_the_gif_has_them(tmp_path):
    write_toml(tmp_path / "cat.toml", short_catenary_dict())
    (tmp_path / "s.toml").write_text(SCEN)
    s = load_scenario(tmp_path / "s.toml")
    (x, t, w, xp), res = record_frames(s, n_frames=20, grid_dx_m=0.25)
    assert len(t) == 20 and w.shape == (20, len(x)) and xp.shape == (20, 1)
    steps = np.rint(t / s.simulation.macro_step_s).astype(int)
    assert np.allclose(xp[:, 0], res.x[steps, 0])            # the pantograph where the run had it
    # the frame's wire height under the pantograph is the contact height the run recorded
    # (linear interpolation between grid points 0.25 m apart: within 1 mm)
    w_at = np.array([np.interp(xp[k, 0], x, w[k]) for k in range(len(t))])
    assert np.max(np.abs(w_at - res.w[steps, 0])) < 1e-3
    assert np.ptp(w_at) > 0.01                               # the wire moves up to ~cm
    out = tmp_path / "out"
    assert main(["run", str(tmp_path / "s.toml"), "--monolithic", "--no-plot", "--animate",
                 "--out", str(out)]) == 0
    with Image.open(out / "animation.gif") as gif:
        assert gif.n_frames >= 50                             # default 60 frames over the run
    assert not list(out.glob(".animation*"))                  # no temporary file left
