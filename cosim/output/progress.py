"""A one-line progress bar on stderr for long runs."""
from __future__ import annotations

import sys
import time
from cosim.process.signals import raise_if_interrupted





class Progress:
    """A one-line progress bar on stderr (only on a terminal, and only after 2 s); raises
    Interrupted if a signal came."""

    def __init__(self, label, stream=None):
        stream = sys.stderr if stream is None else stream     # the stderr of now, not of import
        self.label, self.stream, self.t0 = label, stream, time.perf_counter()
        self.enabled = hasattr(stream, "isatty") and stream.isatty()
        self.shown = False

    def __call__(self, fraction):
        raise_if_interrupted()
        if not self.enabled or time.perf_counter() - self.t0 < 2.0:
            return
        n = int(30 * fraction)
        self.stream.write(f"\r{self.label} [{'#' * n}{'.' * (30 - n)}] {100 * fraction:5.1f} %")
        self.stream.flush()
        self.shown = True

    def done(self):
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()

