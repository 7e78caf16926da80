"""ModalCat from Python: the EN 50318:2002 reference case run at 300 km/h instead of the file's
250 km/h, its figures and verdict, and the same figures recomputed from the time series.

    python examples/python_api.py [OUT_DIR]      # OUT_DIR: also write metrics.json, report.png
"""
import sys
from pathlib import Path

import modalcat

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "en50318_2002_250.toml"

result = modalcat.run(SCENARIO, set={"simulation.speed_kmh": 300})
print(result.summary())

p1 = result.figures[0]                          # the first (here the only) pantograph
print(f"\n{p1['name']}: mean {p1['mean_N']:.2f} N, sigma {p1['std_N']:.2f} N, "
      f"uplift {p1['uplift_max_mm']:.1f} mm; EN 50318 passed: {result.passed}")

# any tool's contact force is assessed the same way: here our own series (t [s], x [m], F [N])
again = modalcat.evaluate(result.t, result.x[:, 0], result.F[:, 0], uplift_m=result.uplift[:, 0],
                          standard="EN 50318:2002", speed_kmh=300)
assert again.figures == result.figures and again.passed == result.passed

if len(sys.argv) > 1:
    print(f"results in {result.write(sys.argv[1])}")
