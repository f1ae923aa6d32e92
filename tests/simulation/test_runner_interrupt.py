"""Ctrl-C inside a long CVODES chunk: the run stops in that chunk, as interrupted, with
no message of CasADi's on stderr."""

from __future__ import annotations

import os
import signal
import threading

import numpy as np

from posforce.simulation import runner
from posforce.simulation.runner import simulate
from posforce.simulation.scenario import paper_scenario


def test_ctrl_c_inside_a_diverging_chunk_interrupts_it(monkeypatch, capfd):
    """K_d of the wrong sign: from t = 0.15 s the state runs away; with a first chunk of
    the whole horizon, that one CVODES call takes seconds of stiff steps.  A SIGINT sent
    while it runs ends the CVODES call itself (CasADi looks for Ctrl-C in the right-hand
    side), and the run is "interrupted" (it had been "failed ... CV_RHSFUNC_FAIL", with
    CasADi's "rhs failed: KeyboardInterrupt" as a second line on stderr)."""
    s = paper_scenario()
    s.gains.Kd = -100.0 * np.eye(3)
    s.horizon = 5.0
    long_chunk = threading.Event()
    calls: list[str] = []
    integrate = runner._CvodesStepper._integrate

    def watched(self, t0, H, tau, x0):
        if H >= 1.0:  # the chunk in which the state runs away
            long_chunk.set()
        try:
            out = integrate(self, t0, H, tau, x0)
        except KeyboardInterrupt:
            calls.append("interrupted")
            raise
        calls.append("returned")
        return out

    monkeypatch.setattr(runner._CvodesStepper, "_integrate", watched)
    monkeypatch.setattr(runner, "FIRST_CHUNK", 4096)
    # Python's handler for the test (a runner started in the background by a shell
    # without job control inherits SIGINT ignored)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)

    def fire():
        if long_chunk.wait(timeout=600):
            threading.Event().wait(0.3)
            os.kill(os.getpid(), signal.SIGINT)

    sender = threading.Thread(target=fire, daemon=True)
    sender.start()
    capfd.readouterr()
    try:
        run = simulate(s, "nonadaptive", progress=False)
    finally:
        signal.signal(signal.SIGINT, previous)
    sender.join(timeout=5)
    err = capfd.readouterr().err
    assert long_chunk.is_set()
    assert run.status == "interrupted", run.message
    assert run.message == "interrupted (Ctrl-C)"
    assert calls[-1] == "interrupted"  # the CVODES call was cut short, not finished
    assert "rhs failed" not in err and "KeyboardInterrupt" not in err
    # nothing was flushed before that first chunk but the initial point
    assert run.t.size <= 1 and np.all(np.isfinite(run.signals.get("e", np.zeros(0))))
