"""Acceptance ranges of the validation standards (EN 50318:2002, seed Table 3) and their check."""

from __future__ import annotations

from collections.abc import Mapping
from cosim.assess.figures import FIGURES, in_range



#: Acceptance ranges ``(low, high)`` per standard, speed [km/h] and figure (inclusive bounds).
#: EN 50318:2002 reference-model ranges as printed in the seed's Table 3.
ACCEPTANCE: dict[str, dict[int, dict[str, tuple[float, float]]]] = {
    "EN 50318:2002": {
        250: {
            "mean_N": (110.0, 120.0),
            "std_N": (26.0, 31.0),
            "stat_max_N": (190.0, 210.0),
            "stat_min_N": (20.0, 40.0),
            "max_N": (175.0, 210.0),
            "min_N": (50.0, 70.0),
            "uplift_max_mm": (40.0, 55.0),
            "loss_of_contact_pct": (0.0, 0.0),
        },
        300: {
            "mean_N": (110.0, 120.0),
            "std_N": (32.0, 40.0),
            "stat_max_N": (210.0, 230.0),
            "stat_min_N": (-5.0, 20.0),
            "max_N": (190.0, 225.0),
            "min_N": (30.0, 55.0),
            "uplift_max_mm": (55.0, 65.0),
            "loss_of_contact_pct": (0.0, 0.0),
        },
    },
}


def _ranges(standard: str, speed_kmh) -> tuple[int, dict[str, tuple[float, float]]]:
    if standard not in ACCEPTANCE:
        raise ValueError(
            f"unknown acceptance standard {standard!r}; known: {', '.join(map(repr, ACCEPTANCE))}"
        )
    table = ACCEPTANCE[standard]
    for speed, ranges in table.items():
        try:
            if float(speed_kmh) == float(speed):
                return speed, ranges
        except (TypeError, ValueError):
            break
    raise ValueError(
        f"standard {standard!r} has no acceptance ranges for speed_kmh = {speed_kmh!r}; "
        f"available: {', '.join(str(s) for s in table)} km/h"
    )


def acceptance_rows(figures: Mapping, standard: str, speed_kmh) -> list[dict]:
    """Compare the eight figures with the ranges of ``standard`` at ``speed_kmh``.

    Returns one ``{"figure", "value", "low", "high", "passed"}`` dict per figure, in
    :data:`FIGURES` order. The whole passes when every row passes (see
    :func:`evaluate_acceptance`). Raises ValueError naming an unknown standard, a speed
    without ranges, or a missing figure.
    """
    _, ranges = _ranges(standard, speed_kmh)
    rows = []
    for key in FIGURES:
        if key not in ranges:
            continue
        if key not in figures:
            raise ValueError(f"figures lack {key!r} needed for {standard} acceptance")
        low, high = ranges[key]
        value = float(figures[key])
        rows.append({"figure": key, "value": value, "low": float(low), "high": float(high),
                     "passed": in_range(value, low, high)})
    return rows


def evaluate_acceptance(figures: Mapping, standard: str, speed_kmh) -> dict:
    """The ``acceptance`` object of ``metrics.json``:
    ``{"standard", "speed_kmh", "passed", "rows"}`` with ``passed = all(row["passed"])``."""
    speed, _ = _ranges(standard, speed_kmh)
    rows = acceptance_rows(figures, standard, speed_kmh)
    return {"standard": standard, "speed_kmh": speed,
            "passed": all(r["passed"] for r in rows), "rows": rows}

