"""Cooperative interrupts (solver/interrupt.py): a signal during a deflation is recorded and the
run stops at the next Newton iteration, never inside compiled code."""

import os
import signal

import numpy as np
import pytest

from shellinfer.solver.deflate import DeflationSettings, deflate
from shellinfer.solver.interrupt import StopRequest, deferred_stop
from shellinfer.solver.material import Material
from shellinfer.solver.model import build_model


def test_first_signal_is_recorded_second_raises_and_handlers_come_back():
    before = signal.getsignal(signal.SIGTERM)
    with deferred_stop() as request:
        assert not request
        os.kill(os.getpid(), signal.SIGTERM)  # delivered before kill returns (same thread)
        assert request and request.signum == signal.SIGTERM
        with pytest.raises(KeyboardInterrupt):
            request.check()
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGTERM) is before


def test_deflate_stops_at_the_next_newton_iteration():
    model = build_model(Material(1000, 0.3), 162)
    request = StopRequest()
    seen = []

    def on_eq(rec, x):
        seen.append(rec.dv_over_v)
        if len(seen) == 2:
            request.signum = signal.SIGTERM  # as the handler would

    with pytest.raises(KeyboardInterrupt):
        deflate(model, DeflationSettings(dv_max=0.1), on_equilibrium=on_eq, stop=request)
    assert len(seen) == 2  # the equilibrium after the request was never finished
    assert np.isclose(seen[0], 0.0)
