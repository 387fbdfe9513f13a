"""Cooperative interrupts: a stop signal ends a deflation at a safe point, not wherever it lands.

An exception raised from a signal handler surfaces at whatever Python bytecode runs next. Inside
a callback from compiled code (numba unpickling or compiling a cached kernel, a sparse solver's
Python hook) it does not propagate as ``KeyboardInterrupt`` but as ``SystemError ... returned a
result with an exception set``, so the caller that would save the run's checkpoint never sees it
(measured on a fresh virtual environment: SIGTERM a few seconds after the first checkpoint landed
in ``_numba_unpickle``). During a deflation the handler therefore only records the request;
``StopRequest.check`` raises ``KeyboardInterrupt`` where the Newton loop can stop cleanly (at the
start of an iteration and between the factorisations of a shift search, one factorisation apart).
A second signal of the same run raises at once, as before, for a user who will not wait.
"""

from __future__ import annotations

import contextlib
import signal
import threading


class StopRequest:
    """Set by a signal handler; checked by the solver between Newton iterations."""

    def __init__(self):
        self.signum: int | None = None

    def __bool__(self) -> bool:
        return self.signum is not None

    def check(self) -> None:
        """Raise KeyboardInterrupt if a stop was requested (a safe point of the caller)."""
        if self.signum is not None:
            raise KeyboardInterrupt(f"signal {self.signum}")


@contextlib.contextmanager
def deferred_stop(signals=(signal.SIGINT, signal.SIGTERM)):
    """Within the block, the first of ``signals`` sets the yielded StopRequest and the second
    raises KeyboardInterrupt; the previous handlers are restored after it. Signal handlers are
    per process and can only be set from the main thread: elsewhere the request is never set."""
    request = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield request
        return

    def handler(signum, frame):
        if request.signum is not None:
            raise KeyboardInterrupt(f"signal {signum} (second)")
        request.signum = signum

    previous = {s: signal.signal(s, handler) for s in signals}
    try:
        yield request
    finally:
        for s, h in previous.items():
            signal.signal(s, signal.SIG_DFL if h is None else h)  # None: a handler set from C
