"""The compiled steady period against the loop's Python path (the oracle supervisor, every
period in Python): the same session, fault and stop give the same recording, bit for bit —
every sample, the flight recorder, the outcome and the supervisor's state — and the compiled
loop ran most of its periods compiled."""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np
import pytest

from exocore.bridges.base import BridgeReading
from exocore.bridges.simulated import FaultInjection
from exocore.runtime.loop import ControlLoop, LoopConfig
from exocore.runtime.states import Fault, SessionState
from tests.exocore.runtime.test_fault_campaign import CAMPAIGN
from tests.support.runtime import Run, run, session


def _legs(r: Run) -> tuple[ControlLoop, ...]:
    loop: Any = r.loop
    return tuple(loop.legs) if hasattr(loop, "legs") else (loop,)


def _both(**kw: Any) -> tuple[Run, Run]:
    """The same run on the compiled loop and on the Python path."""
    runs = []
    for compiled in (True, False):
        runs.append(run(loop=LoopConfig(pace="fast", exit_when_latched=True,
                                        compiled=compiled), **kw))
    return runs[0], runs[1]


def _assert_identical(a: Run, b: Run) -> None:
    assert a.samples.size == b.samples.size
    assert a.samples.tobytes() == b.samples.tobytes()
    code_a, flight_a = a.flight.read()
    code_b, flight_b = b.flight.read()
    assert code_a == code_b
    assert flight_a.tobytes() == flight_b.tobytes()
    assert a.outcome == b.outcome
    for leg_a, leg_b in zip(_legs(a), _legs(b), strict=True):
        assert leg_a._sup_state.tobytes() == leg_b._sup_state.tobytes()
        assert leg_a._vec.tobytes() == leg_b._vec.tobytes()
        assert leg_a.timing.s.tobytes() == leg_b.timing.s.tobytes()
        assert leg_a.c_state.tobytes() == leg_b.c_state.tobytes()


def _compiled_share(r: Run) -> float:
    """The share of the run's periods every leg ran compiled."""
    return min(leg.steady_periods for leg in _legs(r)) / r.outcome.periods


@pytest.mark.parametrize("legs", ["right", "both"])
def test_a_session_with_a_fault_and_its_stop_records_the_same_on_both_paths(legs: str
                                                                            ) -> None:
    # A brief spasm trips the tracking limit mid-routine; the category-1 stop holds,
    # releases and turns torque off.
    spasm = FaultInjection("spasm", 5.0, duration=0.3, magnitude=12.0, joint=0)
    a, b = _both(faults=(spasm,), session=session(duration=8.0, lead_in=1.0, lead_out=1.0,
                                                  legs=legs))
    assert a.outcome.state is SessionState.FAULTED
    assert a.outcome.fault in (Fault.TRACKING, Fault.OVERSPEED)
    assert a.loop.stop_phases_seen & 0b1110 == 0b1110  # hold, release, off
    _assert_identical(a, b)
    assert _compiled_share(a) > 0.5
    assert all(leg.steady_periods == 0 for leg in _legs(b))


def test_commands_and_a_stop_record_the_same_on_both_paths() -> None:
    # Pause and resume (the reference ramps: Python periods), then a stop's ramp to rest.
    schedule = [(0.0, "start"), (3.0, "pause"), (4.2, "resume"), (6.0, "stop")]
    a, b = _both(schedule=schedule, session=session(duration=10.0, lead_in=1.0,
                                                    lead_out=1.0))
    assert a.outcome.state is SessionState.STOPPED
    _assert_identical(a, b)
    assert _compiled_share(a) > 0.5


@pytest.mark.parametrize(("fault", "codes", "stop"), CAMPAIGN,
                         ids=[f"{f.kind}-{f.magnitude:g}" for f, _, _ in CAMPAIGN])
def test_the_fault_campaign_records_the_same_on_both_paths(fault: FaultInjection,
                                                           codes: set[Fault],
                                                           stop: str) -> None:
    a, b = _both(faults=(fault,))
    assert a.outcome.fault in codes
    _assert_identical(a, b)


#: Readings no sensor should give, and the edges of the doubles.
SPECIALS = (math.nan, math.inf, -math.inf, 5e-324, -5e-324, 2.2250738585072014e-308, 0.0,
            -0.0, 1e308)


class SpecialReadings:
    """A bridge whose readings, at seeded random periods, carry a special value on one
    joint (NaN, ±inf, a subnormal, ±0, a huge number) or a subnormal nudge."""

    def __init__(self, inner: Any, seed: int, p: float) -> None:
        self.inner, self.rng, self.p = inner, np.random.default_rng(seed), p
        self.specials = 0  # readings changed

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def read(self) -> BridgeReading:
        r = self.inner.read()
        draw = self.rng.random(3)
        if draw[0] >= self.p:
            return r
        self.specials += 1
        q = r.q.copy()
        j = int(draw[1] * 2)
        if draw[2] < 0.5:
            q[j] = SPECIALS[int(draw[2] * 2 * len(SPECIALS))]
        else:
            q[j] = q[j] + 5e-324 * (1 if draw[2] < 0.75 else -1)
        return BridgeReading(q, r.qd, r.tau, r.interaction, r.estop_pressed)


# A huge reading overflows the hold law's arithmetic (inf, then the supervisor's cut), on
# both paths alike.
@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
@pytest.mark.parametrize("seed", range(6))
def test_random_special_readings_give_the_same_outputs_and_states(seed: int,
                                                                  monkeypatch: Any) -> None:
    import tests.support.runtime as support

    made = support.make_bridges

    def special_bridges(*args: Any) -> tuple[Any, ...]:
        return tuple(SpecialReadings(b, seed, 0.002) for b in made(*args))

    monkeypatch.setattr(support, "make_bridges", special_bridges)
    monkeypatch.setattr(support, "SimulatorBridge", SpecialReadings)
    a, b = _both(session=session(duration=4.0, lead_in=0.5, lead_out=0.5))
    _assert_identical(a, b)
    assert cast(SpecialReadings, a.bridge).specials > 0
    assert _compiled_share(a) > 0.0
