"""How much the evaluation method moves the EN 50318 figures (docs/evaluation.md, "Other filters").

    python benchmarks/filter_sensitivity.py

Runs the shipped EN 50318:2002 scenarios (250 and 300 km/h) once each through the monolithic
reference (no co-simulation error), then evaluates the same contact force with ModalCat's method
(order-4 zero-phase Butterworth, sosfiltfilt, 20 Hz, over the whole record, then the window) and
with common alternatives, and prints a Markdown table of the mean, sigma, actual max and actual
min, each with its difference from ModalCat's method.
"""
import sys
from pathlib import Path

import numpy as np
from scipy import signal

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim.inputs.scenario import load_scenario
from cosim.run.monolithic import run_monolithic


def _sos(order, fc, fs):
    return signal.butter(order, fc, fs=fs, output="sos")


def _zero_phase_3db(fc, fs):
    """Order 4 with its cut-off raised so that the forward-backward pass is -3 dB at fc."""
    # |H|^2 of one pass at fc must be 1/sqrt(2): (fc/fd)^8 = sqrt(2) - 1
    return _sos(4, fc / (np.sqrt(2.0) - 1.0) ** (1.0 / 8.0), fs)


def methods(fs, fc=20.0):
    """{name: F -> filtered F over the whole record}; "window first" variants are below."""
    return {
        "ModalCat: Butterworth 4, zero-phase (sosfiltfilt), 20 Hz": lambda F: signal.sosfiltfilt(_sos(4, fc, fs), F),
        "Butterworth 4, zero-phase, -3 dB at 20 Hz (cut-off 22.4 Hz)": lambda F: signal.sosfiltfilt(_zero_phase_3db(fc, fs), F),
        "Butterworth 2, zero-phase, 20 Hz": lambda F: signal.sosfiltfilt(_sos(2, fc, fs), F),
        "Butterworth 8, zero-phase, 20 Hz": lambda F: signal.sosfiltfilt(_sos(8, fc, fs), F),
        "Butterworth 4, causal (one pass, sosfilt), 20 Hz": lambda F: signal.sosfilt(_sos(4, fc, fs), F),
        "Butterworth 4, zero-phase, 15 Hz": lambda F: signal.sosfiltfilt(_sos(4, 15.0, fs), F),
        "Butterworth 4, zero-phase, 25 Hz": lambda F: signal.sosfiltfilt(_sos(4, 25.0, fs), F),
        "no filter (raw force)": lambda F: F,
    }


def figures(Ff):
    return {"mean_N": Ff.mean(), "std_N": Ff.std(), "max_N": Ff.max(), "min_N": Ff.min()}


def rows_for(speed):
    sc = load_scenario(ROOT / "scenarios" / f"en50318_2002_{speed}.toml")
    res = run_monolithic(sc)
    t, x, F = res.t, res.x[:, 0], res.F[:, 0]
    a = sc.analysis
    fs = 1.0 / (t[1] - t[0])
    inside = (x >= a.start_m) & (x <= a.end_m)
    out = [(name, figures(f(F)[inside])) for name, f in methods(fs, a.lowpass_hz).items()]
    # the window cut first, then the filter (start-up transients inside the window)
    out.append(("Butterworth 4, zero-phase, 20 Hz, on the window only",
                figures(signal.sosfiltfilt(_sos(4, a.lowpass_hz, fs), F[inside]))))
    return out


def main():
    keys = ("mean_N", "std_N", "max_N", "min_N")
    print("| speed | evaluation | " + " | ".join(keys) + " |")
    print("|---|---|" + "---|" * len(keys))
    for speed in (250, 300):
        rows = rows_for(speed)
        ref = rows[0][1]
        for name, f in rows:
            cells = [f"{f[k]:.2f}" + ("" if f is ref else f" ({f[k] - ref[k]:+.2f})") for k in keys]
            print(f"| {speed} km/h | {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
