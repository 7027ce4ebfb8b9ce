"""Session states: one list, legal transitions accepted, illegal ones refused with a reason."""

from __future__ import annotations

import pytest

from exocore.runtime.states import (
    ACTIVE,
    COMMANDS,
    LATCHED,
    STATES,
    TERMINAL,
    Command,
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
