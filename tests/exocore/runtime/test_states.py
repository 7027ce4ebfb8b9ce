"""Session states: one list, legal transitions accepted, illegal ones refused with a reason."""

from __future__ import annotations

import pytest

from exocore.runtime.states import (
    ACTIVE,
    CATEGORY_0,
    COMMANDS,
    FAULT_MESSAGES,
    LATCHED,
    STATES,
    TERMINAL,
    Command,
    Fault,
    SessionState,
    apply_command,
)

S, C = SessionState, Command


def test_the_states_are_the_ten_named_once() -> None:
    assert [s.value for s in STATES] == ["idle", "lead_in", "running", "paused", "lead_out",
                                         "finished", "stopped", "faulted", "estopped",
                                         "interrupted"]
    assert len({s.code for s in STATES}) == len(STATES)


@pytest.mark.parametrize(("state", "command", "after"), [
    (S.IDLE, C.START, S.LEAD_IN),
    (S.LEAD_IN, C.PAUSE, S.PAUSED),
    (S.RUNNING, C.PAUSE, S.PAUSED),
    (S.RUNNING, C.STOP, S.LEAD_OUT),
    (S.PAUSED, C.STOP, S.LEAD_OUT),
    (S.LEAD_IN, C.STOP, S.LEAD_OUT),
    (S.RUNNING, C.ESTOP, S.ESTOPPED),
    (S.IDLE, C.ESTOP, S.ESTOPPED),
    (S.FAULTED, C.ESTOP, S.ESTOPPED),
    (S.FAULTED, C.ACKNOWLEDGE, S.IDLE),
    (S.ESTOPPED, C.ACKNOWLEDGE, S.IDLE),
])
def test_legal_transitions(state: SessionState, command: Command, after: SessionState) -> None:
    tr = apply_command(state, command)
    assert tr.accepted and tr.state is after


def test_resume_returns_to_the_phase_that_was_paused() -> None:
    assert apply_command(S.PAUSED, C.RESUME, resume_to=S.LEAD_IN).state is S.LEAD_IN
    assert apply_command(S.PAUSED, C.RESUME, resume_to=S.RUNNING).state is S.RUNNING


@pytest.mark.parametrize(("state", "command"), [
    (S.IDLE, C.PAUSE), (S.IDLE, C.RESUME), (S.IDLE, C.STOP), (S.IDLE, C.ACKNOWLEDGE),
    (S.RUNNING, C.START), (S.RUNNING, C.RESUME), (S.LEAD_OUT, C.PAUSE),
    (S.FAULTED, C.START), (S.ESTOPPED, C.START), (S.ESTOPPED, C.RESUME),
    (S.FINISHED, C.START), (S.STOPPED, C.START), (S.INTERRUPTED, C.START),
    (S.INTERRUPTED, C.ACKNOWLEDGE),
])
def test_illegal_transitions_are_refused_with_a_reason(state: SessionState, command: Command
                                                       ) -> None:
    tr = apply_command(state, command)
    assert not tr.accepted
    assert tr.state is state
    assert len(tr.reason) > 10


def test_acknowledging_never_restarts_motion() -> None:
    for state in LATCHED:
        tr = apply_command(state, C.ACKNOWLEDGE)
        assert tr.state not in ACTIVE
    refused = apply_command(S.ESTOPPED, C.ACKNOWLEDGE, cause_cleared=False)
    assert not refused.accepted and "still" in refused.reason


def test_every_state_answers_every_command() -> None:
    for state in STATES:
        for command in COMMANDS:
            tr = apply_command(state, command)
            assert tr.state in STATES
            if command is C.HEARTBEAT:
                assert tr.accepted and tr.state is state


def test_an_ended_session_stays_ended_even_on_estop() -> None:
    for state in TERMINAL - {S.INTERRUPTED}:
        assert apply_command(state, C.ESTOP).state is state


def test_an_acknowledgement_is_refused_while_a_stop_still_drives_the_leg() -> None:
    for state in LATCHED:
        tr = apply_command(state, C.ACKNOWLEDGE, stopping="braking and holding the leg")
        assert not tr.accepted and tr.state is state
        assert "braking and holding" in tr.reason and "torque is off" in tr.reason
        # The stop's refusal comes first: it names what the operator must wait for.
        tr = apply_command(state, C.ACKNOWLEDGE, stopping="releasing", cause_cleared=False)
        assert "releasing" in tr.reason
    # Other commands are not affected by it.
    assert apply_command(S.FAULTED, C.ESTOP, stopping="releasing").state is S.ESTOPPED


def _expected(state: SessionState, command: Command) -> tuple[SessionState, bool]:
    """The transition table, written out from the module docstring (independently of the
    code): (state after, accepted)."""
    if command is C.HEARTBEAT:
        return state, True
    if state is S.INTERRUPTED:
        return state, False
    if command is C.ESTOP:
        return (state, True) if state in TERMINAL | {S.ESTOPPED} else (S.ESTOPPED, True)
    if command is C.START:
        return (S.LEAD_IN, True) if state is S.IDLE else (state, False)
    if command is C.PAUSE:
        return (S.PAUSED, True) if state in (S.LEAD_IN, S.RUNNING) else (state, False)
    if command is C.RESUME:
        return (S.RUNNING, True) if state is S.PAUSED else (state, False)
    if command is C.STOP:
        if state in (S.LEAD_IN, S.RUNNING, S.PAUSED):
            return S.LEAD_OUT, True
        return state, state is S.LEAD_OUT
    if command is C.ACKNOWLEDGE:
        return (S.IDLE, True) if state in LATCHED else (state, False)
    if command is C.ADJUST:  # a change of the routine's settings: no transition
        return state, state in (S.LEAD_IN, S.RUNNING, S.PAUSED)
    raise AssertionError(command)


@pytest.mark.parametrize("state", STATES, ids=[s.value for s in STATES])
def test_the_whole_transition_table(state: SessionState) -> None:
    for command in COMMANDS:
        tr = apply_command(state, command)
        after, accepted = _expected(state, command)
        assert tr.state is after and tr.accepted is accepted, command
        if not tr.accepted:
            assert isinstance(tr.reason, str) and tr.reason
        elif tr.state is not state:
            assert tr.reason == ""  # a plain transition carries no note
        elif command is not C.HEARTBEAT:
            assert isinstance(tr.reason, str) and tr.reason  # accepted, nothing to do: why
    # Refusals say what to do instead.
    if state in LATCHED:
        assert "acknowledge" in apply_command(state, C.START).reason
    if state in TERMINAL - {S.INTERRUPTED}:
        assert "new session" in apply_command(state, C.START).reason


def test_resume_refuses_a_phase_it_cannot_return_to_and_a_cause_still_present() -> None:
    tr = apply_command(S.PAUSED, C.RESUME, resume_to=S.LEAD_OUT)
    assert tr.accepted is False and tr.state is S.PAUSED and "lead_out" in tr.reason
    assert apply_command(S.PAUSED, C.RESUME, resume_to=None).state is S.RUNNING
    for state in LATCHED:
        tr = apply_command(state, C.ACKNOWLEDGE, cause_cleared=False)
        assert tr.accepted is False and tr.state is state and "still" in tr.reason
        tr = apply_command(state, C.ACKNOWLEDGE, stopping="releasing")
        assert tr.accepted is False and tr.state is state
        assert apply_command(state, C.ACKNOWLEDGE, cause_cleared=True, stopping="").accepted


def test_the_state_groups_and_codes() -> None:
    assert {S.LEAD_IN, S.RUNNING, S.PAUSED, S.LEAD_OUT} == ACTIVE
    assert {S.FINISHED, S.STOPPED, S.INTERRUPTED} == TERMINAL
    assert {S.FAULTED, S.ESTOPPED} == LATCHED
    assert [s.code for s in STATES] == list(range(10))
    assert {Fault.SENSOR_NAN, Fault.SENSOR_RANGE, Fault.SENSOR_STUCK,
                          Fault.BRIDGE, Fault.STOP_FAILED, Fault.SENSOR_DISAGREE} == CATEGORY_0
    assert Fault.SENSOR_NAN.slug == "sensor_nan" and Fault.CONTROL_NAN == 18
    assert Fault.SENSOR_DISAGREE == 19 and Fault.SENSOR_DISAGREE.slug == "sensor_disagree"
    assert set(FAULT_MESSAGES) == set(Fault)
