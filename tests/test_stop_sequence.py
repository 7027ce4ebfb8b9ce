"""The category-1 stop sequence in the loop (brake and hold, release, torque off) and what
may and may not interrupt it: an acknowledgement, a second fault, an e-stop, a lost host."""

from __future__ import annotations

import math

import numpy as np
from _runtime import run

from exocore.runtime.loop import STOP_HOLD, STOP_OFF, STOP_RELEASE
from exocore.runtime.states import Fault, SessionState

DT = 1e-3


def test_an_acknowledgement_during_the_hold_is_refused_and_the_leg_is_not_dropped() -> None:
    """Issue 13: an ACL session e-stopped at 6 s and acknowledged 50 ms later went to idle
    with torque on and zero torque commanded: the leg fell 34° (knee) and 38° (ankle)."""
    r = run([(0.0, "start"), (6.0, "estop"), (6.05, "acknowledge")], max_periods=15_000)
    s = r.samples
    reasons = dict(r.outcome.refusals)
    assert "acknowledge" in reasons, r.outcome.refusals
    assert "stop" in reasons["acknowledge"] and "torque" in reasons["acknowledge"]
    # The stop ran to its end as if nothing had been sent.
    assert r.outcome.state is SessionState.ESTOPPED
    after = s["t"] >= 6.0
    assert {STOP_HOLD, STOP_RELEASE, STOP_OFF} <= set(s["stop_phase"][after].tolist())
    # Never idle while torque is on, and the hold law kept the leg where it was stopped.
    idle = s["state"] == SessionState.IDLE.code
    assert not np.any(idle & (s["torque_on"] == 1))
    window = (s["t"] >= 6.0) & (s["t"] <= 7.05)
    moved = np.degrees(np.ptp(s["q"][window], axis=0))
    assert moved.max() < 6.0, moved
    assert not r.bridge.torque_on


def test_an_acknowledgement_once_torque_is_off_returns_to_idle() -> None:
    r = run([(0.0, "start"), (6.0, "estop"), (9.5, "acknowledge")], max_periods=10_500,
            exit_when_latched=False)
    s = r.samples
    assert "acknowledge" not in dict(r.outcome.refusals)
    assert r.outcome.state is SessionState.IDLE
    assert r.outcome.fault is Fault.NONE
    off = np.flatnonzero(s["stop_phase"] == STOP_OFF)
    assert off.size and s["t"][off[0]] < 9.5
    assert np.all(s["torque_on"][s["t"] >= 9.5] == 0)
    assert math.isfinite(float(s["q"][-1, 0]))


def test_the_real_time_runtime_refuses_an_acknowledgement_during_the_hold() -> None:
    """The same case through the loop in its own process, at real time."""
    import time

    from exocore.runtime.loop import LoopConfig
    from exocore.runtime.process import SessionProcess
    from exocore.runtime.session_runtime import RuntimeConfig
    from exocore.session import SessionConfig

    cfg = RuntimeConfig(session=SessionConfig(duration=6.0, lead_in=1.0, lead_out=1.0),
                        loop=LoopConfig(exit_when_latched=True))
    chunks: list[np.ndarray] = []
    with SessionProcess(cfg) as sp:
        sp.start()
        sp.send("start")
        deadline = time.monotonic() + 60
        while sp.state is not SessionState.RUNNING and time.monotonic() < deadline:
            sp.heartbeat()
            chunks.append(sp.drain())
            time.sleep(0.01)
        sp.send("estop")
        while sp.state is not SessionState.ESTOPPED and time.monotonic() < deadline:
            chunks.append(sp.drain())
            time.sleep(0.002)
        time.sleep(0.05)
        sp.send("acknowledge")
        result = sp.wait(timeout=60, on_samples=chunks.append)
    assert result is not None
    assert result["state"] == "estopped", result
    assert any(c == "acknowledge" and "torque is off" in why for c, why in result["refusals"])
    s = np.concatenate(chunks)
    assert {STOP_HOLD, STOP_RELEASE, STOP_OFF} <= set(s["stop_phase"].tolist())
    assert not np.any((s["state"] == SessionState.IDLE.code) & (s["torque_on"] == 1))
    assert s["torque_on"][-1] == 0
