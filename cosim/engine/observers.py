"""Observers of the step engine: objects that look at the values after every macro step
(:class:`Recorder` keeps the time series a run reports)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

import numpy as np
from cosim.engine.computed import Expr

if TYPE_CHECKING:
    from cosim.engine.master import Master




class Observer(Protocol):
    """What the master calls on an observer: ``signals`` ((slave, variable) pairs or Exprs the
    master must keep up to date), ``attach(master)`` once at construction, ``start(planned
    steps or None)`` after initialisation, then ``observe(n, t_n, values)`` for row 0 and after
    every macro step (``values``: the master's value vector; raise to stop the run)."""
    signals: Sequence

    def attach(self, master: "Master") -> None: ...
    def start(self, planned_steps: int | None) -> None: ...
    def observe(self, n: int, t: float, values: np.ndarray) -> None: ...


class Recorder:
    """Records chosen values after initialisation (row 0, t = 0) and after every macro step.

    ``signals``: (slave, variable) pairs (any variable the slave can read: outputs, inputs,
    parameters) or :class:`Expr` instances (evaluated from the current values).  ``names``
    defaults to ``"slave.variable"`` / ``expr.name``.  Storage is a preallocated float array of
    ``capacity`` rows (default: the number of steps the master plans, see Master.initialize);
    it grows by doubling if the run goes further.

    After the run: ``rec.t`` (n_rows,) [s], ``rec.data`` (n_rows × n_signals), ``rec[name]``
    (one column), ``rec.as_dict()``.
    """

    def __init__(self, signals: Sequence, names: Sequence[str] | None = None,
                 capacity: int | None = None):
        self.signals = list(signals)
        if names is None:
            names = [s.name if isinstance(s, Expr) else f"{s[0]}.{s[1]}" for s in self.signals]
        if len(names) != len(self.signals):
            raise ValueError(f"names: {len(names)} given for {len(self.signals)} signals")
        self.names = list(names)
        self._col = {n: i for i, n in enumerate(self.names)}
        self._capacity = capacity
        self._rows = 0
        self._buf = np.zeros((0, len(self.signals)))
        self._tbuf = np.zeros(0)
        self._var_cols = np.zeros(0, dtype=np.intp)
        self._var_idx = np.zeros(0, dtype=np.intp)
        self._exprs: list = []

    # protocol used by Master
    def attach(self, master: "Master") -> None:
        var_cols, var_idx, exprs = [], [], []
        for col, s in enumerate(self.signals):
            if isinstance(s, Expr):
                exprs.append((col, s, np.array([master.index_of(*src) for src in s.sources],
                                               dtype=np.intp)))
            else:
                var_cols.append(col)
                var_idx.append(master.index_of(*s))
        self._var_cols = np.array(var_cols, dtype=np.intp)
        self._var_idx = np.array(var_idx, dtype=np.intp)
        self._contiguous = bool(len(var_cols) == len(self.signals))
        self._exprs = exprs

    def start(self, planned_steps: int | None) -> None:
        cap = self._capacity if self._capacity is not None else (planned_steps or 1023) + 1
        self._buf = np.zeros((max(int(cap), 1), len(self.signals)))
        self._tbuf = np.zeros(max(int(cap), 1))
        self._rows = 0

    def reserve(self, rows: int) -> None:
        """Make room for at least *rows* rows in total (avoids growing during the run)."""
        if rows > self._tbuf.shape[0]:
            buf = np.zeros((int(rows), self._buf.shape[1]))
            buf[: self._rows] = self._buf[: self._rows]
            tbuf = np.zeros(int(rows))
            tbuf[: self._rows] = self._tbuf[: self._rows]
            self._buf, self._tbuf = buf, tbuf

    def observe(self, n: int, t: float, values: np.ndarray) -> None:
        k = self._rows
        if k >= self._tbuf.shape[0]:
            self._grow()
        self._tbuf[k] = t
        row = self._buf[k]
        if self._contiguous:
            values.take(self._var_idx, out=row)
        else:
            row[self._var_cols] = values[self._var_idx]
            for col, expr, idx in self._exprs:
                row[col] = expr(t, *values[idx])
        self._rows = k + 1

    def _grow(self) -> None:
        self.reserve(max(2 * self._tbuf.shape[0], 16))

    # results
    @property
    def t(self) -> np.ndarray:
        return self._tbuf[: self._rows]

    @property
    def data(self) -> np.ndarray:
        return self._buf[: self._rows]

    def __getitem__(self, name: str) -> np.ndarray:
        return self._buf[: self._rows, self._col[name]]

    def as_dict(self) -> dict[str, np.ndarray]:
        return {n: self[n] for n in self.names}

