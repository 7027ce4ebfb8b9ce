"""A loop preempted between two periods (a loaded machine takes its process off the CPU for
tens of ms, short of the 50 ms stall limit): the reading then spans the gap while the
observer takes it as one period's change, and its speed is off for a while. The
frozen-reading watch must not call that a frozen encoder, and must still catch one frozen
just after the gap (:func:`exocore.supervisor._frozen_watch`, *after a gap*)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from exocore.bridges.simulated import FaultInjection
from exocore.lifecycle import Fault
from exocore.session.config import Patient
from exocore.supervisor import FROZEN_GAP_WINDOWS, SafetyLimits
from tests.support.runtime import PreemptedClock, run, session

#: The console's patient of the live e2e tests: preempted 19.7 ms at 11.5 s or 11.7 s, its
#: healthy gait session's knee reads still while the observer's speed is off.
PATIENT = Patient(sex="female", height=1.68, body_mass=62.0)
#: [s] the frozen-reading watch's window, as the runtime's default limits set it
WINDOW = next(f.default for f in dataclasses.fields(SafetyLimits) if f.name == "frozen_window")


def _session(routine: str, duration: float = 16.0) -> dict[str, object]:
    controller = "antsmc" if routine == "gait" else "thosmc"
    return {"session": session(routine=routine, legs="left", duration=duration,
                               patient=PATIENT, controller=controller)}


# Each onset stopped the healthy session sensor_stuck before the watch held after a gap.
@pytest.mark.parametrize("at", [11.5, 11.7])
def test_a_preempted_loop_is_not_a_frozen_encoder(at: float) -> None:
    r = run(clock=PreemptedClock([(at, 0.0197)]), max_periods=30_000, **_session("gait"))
    assert r.outcome.skipped_periods >= 18, r.outcome  # the gap happened
    assert r.outcome.fault is Fault.NONE, (r.outcome.fault, r.outcome.message)
    assert r.outcome.state.value == "finished"


@pytest.mark.parametrize("routine", ["gait", "acl"])
def test_gaps_throughout_a_session_stop_nothing(routine: str) -> None:
    # Gaps of 3–45 ms every 0.37 s over the whole session (seeded).
    rng = np.random.default_rng(7)
    gaps = [(float(t), float(rng.uniform(0.003, 0.045))) for t in np.arange(0.5, 15.5, 0.37)]
    r = run(clock=PreemptedClock(gaps), max_periods=30_000, **_session(routine))
    assert r.outcome.skipped_periods > 100, r.outcome
    assert r.outcome.fault is Fault.NONE, (r.outcome.fault, r.outcome.message)


@pytest.mark.parametrize("routine,at", [("gait", 7.0), ("gait", 10.4), ("acl", 5.0)])
def test_an_encoder_frozen_just_after_a_gap_is_still_caught(routine: str, at: float) -> None:
    # Preempted 20 ms, then the knee's encoder freezes 10 ms later: the watch holds for
    # FROZEN_GAP_WINDOWS windows after the gap, then judges (the period after the late one
    # is late against its due time too, so the hold runs from there).
    freeze = at + 0.03
    r = run(clock=PreemptedClock([(at, 0.02)]), max_periods=30_000,
            faults=(FaultInjection(kind="encoder_freeze", start=freeze),), **_session(routine))
    assert r.outcome.fault is Fault.SENSOR_STUCK, (r.outcome.fault, r.outcome.message)
    s = r.samples
    caught = float(s["t"][np.flatnonzero(s["fault"] != 0)[0]])
    hold = FROZEN_GAP_WINDOWS * WINDOW
    # Caught no later than the hold after the gap plus the watch's own time outside one.
    assert caught - freeze <= hold + 0.1, caught - freeze
    assert caught > freeze

