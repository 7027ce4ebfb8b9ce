"""The therapist's change of the routine during a session, in the loop: spliced in at the
cycle named, the reference the new routine's from there, refused in words when it cannot
apply (exocore.runtime.loop.RoutineChange, exocore.service.routine_adjustment)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from exocore.bridges.simulated import SimulatorBridgeConfig
from exocore.clock import ManualClock
from exocore.routines.spliced import splice_at_cycle
from exocore.runtime.channels import FlightRecorder, LatestSample, SampleRing, StatusBlock
from exocore.runtime.loop import LoopConfig, QueueCommands, RoutineChange
from exocore.runtime.session_runtime import (
    RuntimeConfig,
    build_leg_parts,
    make_bridges,
    make_loop,
)
from exocore.runtime.states import Command, SessionState
from exocore.service.routine_adjustment import (
    adjusted_config,
    changed_settings,
    routine_change,
)
from exocore.session import SessionConfig
from exocore.validation import ConfigError


class Run:
    """A whole session's loop in this process at the fast pace, on a manual clock."""

    def __init__(self, session: SessionConfig) -> None:
        self.config = RuntimeConfig(session=session, pace="fast",
                                    simulator=SimulatorBridgeConfig(),
                                    loop=LoopConfig(pace="fast", exit_when_latched=True))
        parts, plan = build_leg_parts(self.config)
        self.clock = ManualClock()
        bridges = make_bridges(self.config, plan, self.clock)
        self.commands = QueueCommands()
        self.loop = make_loop(self.config, parts, bridges, self.clock, SampleRing(4096),
                              LatestSample(), StatusBlock(),
                              FlightRecorder(round(5.0 / session.dt), sections=len(parts)),
                              self.commands)
        self.chunks: list[np.ndarray] = []
        self.loop.open()
        self.commands.send(Command.START, 0.0)

    def until(self, t: float) -> None:
        loop = self.loop
        t = min(t, 120.0)  # no session here lasts longer
        while self.clock.now() < t and not loop.done:
            loop.step(self.clock.now(), 0.0, False)
            self.chunks.append(loop.ring.drain())
            self.clock.advance(loop.period)

    def samples(self) -> np.ndarray:
        return np.concatenate(self.chunks)


def _acl() -> SessionConfig:
    return SessionConfig(routine="acl", repetitions=3, cycle_duration=10.0, lead_in=2.0,
                         lead_out=2.0)


def test_a_faster_acl_cycle_from_the_second_runs_the_rest_of_the_session_with_it() -> None:
    run = Run(_acl())
    run.until(5.0)  # the first repetition (routine time 3 s)
    new = adjusted_config(run.config, {"cycle_duration": 8.0, "rom_scale": [1.0, 0.5]})
    run.commands.send_change(routine_change(new, 1))
    run.until(1e9)
    loop = run.loop
    assert loop.state is SessionState.FINISHED and not loop.refusals
    s = run.samples()
    # 2 s lead-in, one 10 s cycle, two of 8 s, then the lead-out.
    running = s[s["state"] == SessionState.RUNNING.code]
    assert running["t"][-1] - running["t"][0] == pytest.approx(10.0 + 2 * 8.0, abs=2e-3)
    # The reference: the first cycle as planned, the rest the new routine's (after the
    # blend), each joint continuous throughout (no step anywhere bigger than its speed).
    old = build_leg_parts(run.config)[0][0].trajectory.routine
    changed = routine_change(new, 1).routines[0]
    sp = splice_at_cycle(old, changed, 1)
    lead_in = loop.timing.trajectory.lead_in  # the start's own, from the leg's pose
    rt = running["t"] - lead_in
    np.testing.assert_allclose(running["q_ref"], sp.evaluate(rt)[:, 0:2], atol=1e-9)
    early, late = rt < 10.0, rt > 11.0
    np.testing.assert_allclose(running["q_ref"][early], old.evaluate(rt[early])[:, 0:2],
                               atol=1e-12)
    np.testing.assert_allclose(running["q_ref"][late],
                               changed.evaluate(rt[late] - 10.0 + 8.0)[:, 0:2], atol=1e-9)
    dq = np.abs(np.diff(s["q_ref"], axis=0))
    assert dq.max() < 3.0 * np.abs(s["qd_ref"]).max() * loop.period
    # The ankle's excursion is half what it was in the first cycle.
    ankle = running["q_ref"][:, 1]
    rest = ankle[0]
    assert np.ptp(ankle[late]) == pytest.approx(0.5 * np.ptp(ankle[early]), rel=0.02)
    assert abs(ankle[late][0] - rest) < 1e-3
    # The supervisor never saw anything wrong: no fault, tracking as before.
    assert int(s["fault"].max()) == 0


def test_a_change_for_a_cycle_already_begun_is_refused_and_changes_nothing() -> None:
    run = Run(_acl())
    run.until(14.0)  # routine time 12 s: the second cycle has begun
    new = adjusted_config(run.config, {"cycle_duration": 8.0})
    before = run.loop.timing.trajectory
    run.commands.send_change(routine_change(new, 1))
    run.until(14.1)
    assert run.loop.timing.trajectory is before
    (command, reason), = run.loop.refusals
    assert command is Command.ADJUST and "cycle 2 had begun" in reason
    run.commands.send_change(routine_change(new, 2))  # the next cycle: applies
    run.until(1e9)
    assert run.loop.state is SessionState.FINISHED and len(run.loop.refusals) == 1
    running = run.samples()
    running = running[running["state"] == SessionState.RUNNING.code]
    assert running["t"][-1] - running["t"][0] == pytest.approx(2 * 10.0 + 8.0, abs=2e-3)


def test_a_change_is_refused_outside_the_routine_and_without_its_settings() -> None:
    run = Run(_acl())
    new = adjusted_config(run.config, {"cycle_duration": 8.0})
    run.commands.send(Command.ADJUST, 0.0)  # no settings: nothing to change to
    run.until(1.0)
    run.commands.send(Command.STOP, 1.0)
    run.until(1.1)
    run.commands.send_change(routine_change(new, 1))  # ramping down: too late
    run.until(1e9)
    reasons = [r for c, r in run.loop.refusals if c is Command.ADJUST]
    assert len(reasons) == 2
    assert "new settings" in reasons[0] and "lead_out" in reasons[1]


def test_both_legs_of_a_gait_session_change_at_the_same_cycle() -> None:
    run = Run(SessionConfig(routine="gait", legs="both", repetitions=4, lead_in=2.0,
                            lead_out=2.0, ramp_time=0.0))
    run.until(3.0)
    new = adjusted_config(run.config, {"cycle_duration": 4.0, "amplitude": 0.4})
    change = routine_change(new, 1)
    assert change.legs == (0, 1)
    run.commands.send_change(change)
    run.until(1e9)
    assert run.loop.state is SessionState.FINISHED and not run.loop.refusals
    s = run.samples()
    for leg in (0, 1):
        mine = s[(s["leg"] == leg) & (s["state"] == SessionState.RUNNING.code)]
        assert mine["t"][-1] - mine["t"][0] == pytest.approx(6.0 + 3 * 4.0, abs=2e-3)
        late = mine[mine["t"] > 2.0 + 6.0 + 1.0]
        early = mine[mine["t"] < 2.0 + 6.0]
        # A 0.4 amplitude against 0.6: two thirds the hip's excursion.
        assert np.ptp(late["q_ref"][:, 0]) == pytest.approx(
            np.ptp(early["q_ref"][:, 0]) * 0.4 / 0.6, rel=0.03)
    assert int(s["fault"].max()) == 0


def test_the_settings_a_change_may_carry_are_checked_by_name_and_range() -> None:
    acl = RuntimeConfig(session=_acl())
    with pytest.raises(ConfigError) as err:
        adjusted_config(acl, {"amplitude": 0.4})
    assert err.value.field == "amplitude" and "cycle_duration, rom_scale" in str(err.value)
    with pytest.raises(ConfigError) as err:
        adjusted_config(acl, {"cycle_duration": 4.0})
    assert err.value.field == "cycle_duration" and "8 to 120 s" in str(err.value)
    with pytest.raises(ConfigError) as err:
        adjusted_config(acl, {})
    assert err.value.field == "changes"
    gait = RuntimeConfig(session=SessionConfig(routine="gait"))
    with pytest.raises(ConfigError) as err:
        adjusted_config(gait, {"amplitude": math.nan})
    assert err.value.field == "amplitude"
    new = adjusted_config(gait, {"cycle_duration": 5.0})
    assert changed_settings(gait, new) == {"cycle_duration": [6.0, 5.0]}
    with pytest.raises(ConfigError):
        RoutineChange((0,), (), 1)
