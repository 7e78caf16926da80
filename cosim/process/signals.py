"""SIGINT / SIGTERM: :func:`handle_signals` turns them into :class:`Interrupted`, raised once,
and remembers the signal whatever code it lands in (exit status 128 + signum)."""
from __future__ import annotations

import contextlib
import signal
import sys


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived (``signum``); exit status 128 + signum."""

    def __init__(self, signum):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class _Signals:
    received: int | None = None
    armed = True


def handle_signals(armed: bool = True) -> dict:
    """SIGINT and SIGTERM: remember the first one and raise Interrupted once, where the main
    thread runs (``armed``), or only remember it (during the final clean-up).  Returns the
    previous handlers {signal: handler}."""
    _Signals.armed = armed
    if armed:
        _Signals.received = None

    def on_signal(signum, frame):
        if _Signals.received is None:
            _Signals.received = signum
            if _Signals.armed:
                raise Interrupted(signum)

    if sys.unraisablehook is not _unraisable:
        _unraisable.previous = sys.unraisablehook
        sys.unraisablehook = _unraisable
    return {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}


def _unraisable(unraisable) -> None:
    """sys.unraisablehook: an Interrupted raised where Python cannot propagate it (the signal
    landed in a finaliser, e.g. a generator's close: "Exception ignored in ...") is remembered
    already (received_signal) and ends the run where it is checked, so it is not printed;
    anything else goes to the hook that was there before."""
    if isinstance(unraisable.exc_value, Interrupted):
        return
    _unraisable.previous(unraisable)


_unraisable.previous = sys.unraisablehook


def received_signal() -> int | None:
    """The signal received since handle_signals(), or None."""
    return _Signals.received


def raise_if_interrupted() -> None:
    """Raise Interrupted if a signal came (in case the code it landed in swallowed it: an FMU
    reports a Python exception as a failed call)."""
    if _Signals.received is not None:
        raise Interrupted(_Signals.received)



@contextlib.contextmanager
def deferred():
    """A block a signal does not cut in two: a SIGINT / SIGTERM arriving inside it is raised as
    Interrupted when the block ends (e.g. a result file written and counted, or neither)."""
    armed, before = _Signals.armed, _Signals.received
    _Signals.armed = False
    try:
        yield
    finally:
        _Signals.armed = armed
    if armed and before is None and _Signals.received is not None:     # it came in the block
        raise Interrupted(_Signals.received)
