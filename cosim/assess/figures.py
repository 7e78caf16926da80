"""EN 50318 contact-force figures (numpy/scipy only, no FMI); the method: docs/evaluation.md.

Definitions used here (and relied on by ``metrics.json``, see docs/architecture.md §2):

* The contact force is low-pass filtered with a zero-phase Butterworth filter: order 4
  (``scipy.signal.butter(4, lowpass_hz, fs=1/dt, output="sos")``) applied forward and backward
  with ``scipy.signal.sosfiltfilt`` (default odd-extension padding). The forward–backward pass
  doubles the attenuation (|H|² of the order-4 design, i.e. −6 dB at ``lowpass_hz``) and
  introduces no phase lag. The filter runs over the *whole* record so that the analysis window
  is not disturbed by filter start-up transients; only afterwards are the samples restricted
  to the analysis window ``start_m <= x <= end_m`` (x = pantograph position).
* Mean ``Fm`` and standard deviation ``σ`` are taken over the windowed filtered samples, with
  ``σ`` the population standard deviation (``ddof=0``). Statistical maximum / minimum are
  ``Fm ± 3σ``. Actual maximum / minimum are the extremes of the windowed filtered force.
* Loss of contact is the percentage of windowed samples whose *raw* (unfiltered) force is
  ``<= 0`` (a penalty contact law gives exactly 0 N when the head leaves the wire). It is a
  sample percentage, which equals the time percentage on the uniform grid required here.
* Uplift at the support is the maximum over time and over the given supports of the
  registration-arm uplift ``w(t) − w_static``, in mm.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["FIGURES", "FIGURE_LABELS", "FIGURE_UNITS", "lowpass_filter", "contact_figures",
           "uplift_max_mm"]

#: The eight figures of a pantograph, in reporting order (keys of ``metrics.json``).
FIGURES: tuple[str, ...] = (
    "mean_N",
    "std_N",
    "stat_max_N",
    "stat_min_N",
    "max_N",
    "min_N",
    "uplift_max_mm",
    "loss_of_contact_pct",
)

FIGURE_LABELS: dict[str, str] = {
    "mean_N": "mean contact force Fm",
    "std_N": "standard deviation sigma",
    "stat_max_N": "statistical max Fm+3sigma",
    "stat_min_N": "statistical min Fm-3sigma",
    "max_N": "actual maximum",
    "min_N": "actual minimum",
    "uplift_max_mm": "max uplift at support",
    "loss_of_contact_pct": "loss of contact",
}

FIGURE_UNITS: dict[str, str] = {
    "mean_N": "N",
    "std_N": "N",
    "stat_max_N": "N",
    "stat_min_N": "N",
    "max_N": "N",
    "min_N": "N",
    "uplift_max_mm": "mm",
    "loss_of_contact_pct": "%",
}


_BUTTER_ORDER = 4
_GRID_RTOL = 1e-6  # allowed relative spread of the time steps for a "uniform" grid


def _as_1d(name: str, a) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise ValueError(f"{name} holds a non-finite value at sample {bad}: {arr[bad]!r}")
    return arr


def _sample_interval(t: np.ndarray) -> float:
    """Return the step of a uniform, strictly increasing time grid, else raise ValueError."""
    if t.size < 2:
        raise ValueError(f"t needs at least 2 samples for a sample interval, got {t.size}")
    d = np.diff(t)
    dt = (t[-1] - t[0]) / (t.size - 1)
    if not dt > 0 or np.any(d <= 0):
        raise ValueError("t must be strictly increasing")
    spread = float(np.max(np.abs(d - dt)))
    if spread > _GRID_RTOL * dt:
        raise ValueError(
            f"t must be a uniform time grid: steps range {d.min():.6g}..{d.max():.6g} s "
            f"around {dt:.6g} s (relative tolerance {_GRID_RTOL:g})"
        )
    return float(dt)


def lowpass_filter(t, F, lowpass_hz: float = 20.0) -> np.ndarray:
    """Zero-phase order-4 Butterworth low-pass of ``F`` sampled on the uniform grid ``t``.

    ``scipy.signal.butter(4, lowpass_hz, fs=1/dt, output="sos")`` + ``sosfiltfilt``.
    Raises ValueError if ``t`` is not uniform, ``lowpass_hz`` is not in (0, Nyquist) or the
    record is too short for the filter's edge padding.
    """
    t = _as_1d("t", t)
    F = _as_1d("F", F)
    if F.shape != t.shape:
        raise ValueError(f"F has {F.size} samples but t has {t.size}")
    dt = _sample_interval(t)
    fs = 1.0 / dt
    nyquist = 0.5 * fs
    try:
        fc = float(lowpass_hz)
    except (TypeError, ValueError):
        raise ValueError(f"lowpass_hz must be a number, got {lowpass_hz!r}") from None
    if not (fc > 0 and math.isfinite(fc)):
        raise ValueError(f"lowpass_hz must be positive, got {lowpass_hz!r}")
    if fc >= nyquist:
        raise ValueError(
            f"lowpass_hz = {fc:g} Hz must be below the Nyquist frequency {nyquist:g} Hz "
            f"of the sampling interval {dt:g} s"
        )
    from scipy import signal      # here: importing scipy.signal takes ~0.6 s, and a study's
                                  # client (cosim.study) needs this module but not the filter
    sos = signal.butter(_BUTTER_ORDER, fc, btype="low", fs=fs, output="sos")
    padlen = 3 * (2 * len(sos) + 1)
    if F.size <= padlen:
        raise ValueError(
            f"record too short for the {fc:g} Hz low-pass: {F.size} samples, "
            f"need more than {padlen}"
        )
    return signal.sosfiltfilt(sos, F)


def contact_figures(t, x, F, *, start_m: float, end_m: float, lowpass_hz: float = 20.0) -> dict:
    """EN 50318 contact-force figures of one pantograph.

    Parameters
    ----------
    t : array [s], uniform time grid (strictly increasing).
    x : array [m], pantograph position at each sample.
    F : array [N], raw contact force at each sample (upward on the wire positive).
    start_m, end_m : analysis window on the position, inclusive: ``start_m <= x <= end_m``.
    lowpass_hz : cut-off of the zero-phase order-4 Butterworth filter (applied to the whole
        record before windowing); must be below the Nyquist frequency.

    Returns
    -------
    dict with float values: ``mean_N``, ``std_N`` (ddof=0), ``stat_max_N`` (= mean + 3σ),
    ``stat_min_N`` (= mean − 3σ), ``max_N``, ``min_N`` (filtered force in the window) and
    ``loss_of_contact_pct`` (percentage of window samples whose raw force is ``<= 0``).

    Raises
    ------
    ValueError for mismatched or non-finite arrays, a non-uniform time grid, a cut-off at or
    above Nyquist, or a window that holds no samples.
    """
    t = _as_1d("t", t)
    x = _as_1d("x", x)
    F = _as_1d("F", F)
    if not (x.shape == t.shape == F.shape):
        raise ValueError(f"t, x and F must have equal lengths, got {t.size}, {x.size}, {F.size}")
    start, end = float(start_m), float(end_m)
    if not (math.isfinite(start) and math.isfinite(end)) or end < start:
        raise ValueError(f"analysis window start_m = {start_m!r}, end_m = {end_m!r} is not a range")
    window = (x >= start) & (x <= end)
    n = int(np.count_nonzero(window))
    if n == 0:
        raise ValueError(
            f"analysis window {start:g}..{end:g} m holds no samples "
            f"(positions run {x.min():g}..{x.max():g} m)"
        )
    Ff = lowpass_filter(t, F, lowpass_hz)[window]
    mean = float(np.mean(Ff))
    std = float(np.std(Ff, ddof=0))
    loss = 100.0 * np.count_nonzero(F[window] <= 0.0) / n
    return {
        "mean_N": mean,
        "std_N": std,
        "stat_max_N": mean + 3.0 * std,
        "stat_min_N": mean - 3.0 * std,
        "max_N": float(np.max(Ff)),
        "min_N": float(np.min(Ff)),
        "loss_of_contact_pct": float(loss),
    }


def uplift_max_mm(uplift_m, *, support_x=None, start_m=None, end_m=None, time_mask=None) -> float:
    """Maximum support uplift [mm] over time and supports.

    ``uplift_m`` is a (time × supports) array [m] of ``w(t) − w_static`` at the registration
    arms (a 1-D array is taken as one support). The caller normally passes only the supports
    inside the analysis section; alternatively give ``support_x`` [m] (one per column) with
    ``start_m``/``end_m`` to keep the columns with ``start_m <= support_x <= end_m``.
    ``time_mask`` (boolean, one per row) optionally restricts the time samples.
    """
    u = np.asarray(uplift_m, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    if u.ndim != 2:
        raise ValueError(f"uplift_m must be a (time x supports) array, got shape {u.shape}")
    if time_mask is not None:
        m = np.asarray(time_mask, dtype=bool)
        if m.shape != (u.shape[0],):
            raise ValueError(f"time_mask must have {u.shape[0]} entries, got shape {m.shape}")
        u = u[m]
    if support_x is not None:
        sx = np.asarray(support_x, dtype=float)
        if sx.shape != (u.shape[1],):
            raise ValueError(f"support_x must have {u.shape[1]} entries, got shape {sx.shape}")
        lo = -np.inf if start_m is None else float(start_m)
        hi = np.inf if end_m is None else float(end_m)
        u = u[:, (sx >= lo) & (sx <= hi)]
    elif start_m is not None or end_m is not None:
        raise ValueError("start_m/end_m need support_x to select supports")
    if u.size == 0:
        raise ValueError(f"no support uplift samples to evaluate (shape {u.shape})")
    if not np.all(np.isfinite(u)):
        raise ValueError("uplift_m holds non-finite values")
    return float(np.max(u) * 1000.0)
