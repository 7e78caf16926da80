"""The acceptance of a case against a standard: one route for every standard.

The standards are data (cosim/assess/data/*.toml, read by :mod:`cosim.assess.criteria`): the
EN 50318:2002 validation ranges (seed Table 3) and the EN 50367 / TSI ENE criteria sets alike.
"""

from __future__ import annotations

from collections.abc import Mapping

from cosim.assess.criteria import case_error, criteria_sets, evaluate_criteria, find_set

__all__ = ["standard_names", "evaluate_acceptance", "acceptance_rows", "strict_failure"]


def standard_names() -> list[str]:
    """Every name (and alias) ``[acceptance] standard`` accepts."""
    return list(criteria_sets())


def evaluate_acceptance(figures, standard: str, speed_kmh, parameters: Mapping | None = None) -> dict:
    """The ``acceptance`` object of ``metrics.json`` for ``figures`` (one figures mapping, or one
    per pantograph, each with a ``"name"``) against ``standard`` at ``speed_kmh`` [km/h].

    ``{"standard", "speed_kmh", "passed", "rows"}`` with ``passed = all(applicable rows
    pass)``, extended as :func:`cosim.assess.criteria.evaluate_criteria` describes (``verdict``,
    per row ``expected_deviation`` ...). ``parameters`` override the set's parameters. Raises
    ValueError naming an unknown standard, a speed or pantograph count the standard does not
    cover, or a missing figure.
    """
    cset = find_set(standard)
    if cset is None:
        raise ValueError(f"unknown acceptance standard {standard!r}; known: "
                         + ", ".join(map(repr, standard_names())))
    pants = [figures] if isinstance(figures, Mapping) else list(figures)
    try:
        speed = float(speed_kmh)
    except (TypeError, ValueError):
        raise ValueError(f"speed_kmh must be a number, got {speed_kmh!r}") from None
    problem = case_error(cset, speed, len(pants))
    if problem is not None:
        raise ValueError(f"speed_kmh = {speed_kmh!r}: {problem[1]}" if problem[0] == "speed"
                         else f"{standard}: {problem[1]}")
    return evaluate_criteria(pants, cset, speed, dict(parameters or {}))


def acceptance_rows(figures, standard: str, speed_kmh) -> list[dict]:
    """The rows of :func:`evaluate_acceptance` (one per figure for EN 50318:2002, in FIGURES
    order)."""
    return evaluate_acceptance(figures, standard, speed_kmh)["rows"]


def strict_failure(acceptance: Mapping | None) -> bool:
    """Whether ``modalcat run --strict`` fails (exit 3) on this acceptance: some applicable row
    is outside its limit and is not a documented, expected deviation."""
    return acceptance is not None and acceptance.get("verdict") == "failed"
