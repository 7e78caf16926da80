"""Recorded contact-force series from a CSV file, ours or another tool's (``modalcat evaluate``).

Columns, by header name (others are ignored; docs/evaluation.md):

* time [s]: ``t_s`` (ModalCat's timeseries.csv) or ``t``;
* per pantograph k = 1, 2, ...: position [m] ``x_k_m`` or ``x_k``, contact force [N] ``F_k_N``
  or ``F_k``; a single pantograph may also be ``x`` and ``F``;
* optional, the largest steady-arm uplift over the supports of the window at each instant [m]:
  ``uplift_max_m`` or ``uplift``.
"""
from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.errors import InputError

__all__ = ["Series", "read_series_csv"]

_TIME = ("t_s", "t")
_UPLIFT = ("uplift_max_m", "uplift")


@dataclass(frozen=True)
class Series:
    t: np.ndarray          # (n,) [s]
    x: np.ndarray          # (n, k) [m]
    F: np.ndarray          # (n, k) [N]
    uplift: np.ndarray | None   # (n,) [m] or None
    names: list            # P1, P2, ...

    def speed_kmh(self) -> float:
        """The mean speed of the first pantograph [km/h], rounded to 0.001 km/h."""
        dt = float(self.t[-1] - self.t[0])
        return round(3.6 * float(self.x[-1, 0] - self.x[0, 0]) / dt, 3) if dt > 0 else float("nan")


def _pantograph_columns(header: list) -> list[tuple[int, int]]:
    """[(x column, F column)] per pantograph, in order."""
    if "x" in header and "F" in header:
        return [(header.index("x"), header.index("F"))]
    out, k = [], 1
    while True:
        xs = [c for c in (f"x_{k}_m", f"x_{k}") if c in header]
        Fs = [c for c in (f"F_{k}_N", f"F_{k}") if c in header]
        if not (xs and Fs):
            return out
        out.append((header.index(xs[0]), header.index(Fs[0])))
        k += 1


def read_series_csv(path) -> Series:
    """Read a series CSV (columns above). InputError (file, column, reason) for a missing file,
    missing columns or a value that is not a finite number."""
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            header = [h.strip() for h in next(csv.reader(fh), [])]
            body = fh.read()
    except OSError as exc:
        raise InputError.at(path, None, reason=exc.strerror or str(exc)) from None
    except UnicodeDecodeError:
        raise InputError.at(path, None, reason="not a UTF-8 text CSV file") from None
    t_col = next((header.index(c) for c in _TIME if c in header), None)
    pants = _pantograph_columns(header)
    if t_col is None or not pants:
        raise InputError.at(path, "header", ",".join(header)[:80],
                            "needs a time column t_s (or t) and x_1_m, F_1_N (or x, F)")
    try:
        data = np.loadtxt(body.splitlines(), delimiter=",", ndmin=2)
    except ValueError as exc:
        line = re.search(r"line (\d+)", str(exc))
        where = f"line {int(line.group(1)) + 1}" if line else "data"
        raise InputError.at(path, where, reason=f"not a table of numbers: {exc}") from None
    if data.shape[0] < 2 or data.shape[1] != len(header):
        raise InputError.at(path, "data", f"{data.shape[0]} rows x {data.shape[1]} columns",
                            f"needs at least 2 rows of the {len(header)} header columns")
    bad = np.argwhere(~np.isfinite(data))
    if bad.size:
        i, j = bad[0]
        raise InputError.at(path, f"line {i + 2}, column {header[j]}", float(data[i, j]),
                            "must be a finite number")
    u_col = next((header.index(c) for c in _UPLIFT if c in header), None)
    return Series(t=data[:, t_col], x=data[:, [i for i, _ in pants]],
                  F=data[:, [j for _, j in pants]],
                  uplift=None if u_col is None else data[:, u_col],
                  names=[f"P{k + 1}" for k in range(len(pants))])
