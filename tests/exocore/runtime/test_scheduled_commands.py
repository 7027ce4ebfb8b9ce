"""Scheduled commands: a command carrying the session time ``at`` it applies at lands in the
first period whose session time since the latest start reaches ``at`` — exactly, whatever
the period it was sent in (if before), on one leg or both."""

from __future__ import annotations

import math
import multiprocessing as mp
from typing import Any

import numpy as np
import pytest

from exocore.clock import ManualClock
from exocore.lifecycle import Command, SessionState
from exocore.runtime.channels import (
    ESTOP_SEEN,
    FlightRecorder,
    LatestSample,
    SampleRing,
    StatusBlock,
)
from exocore.runtime.loop import CommandItem, QueueCommands, check_scheduled, run_loop
from exocore.runtime.process import PipeCommands
from exocore.runtime.session_runtime import RuntimeConfig, build_leg_parts, make_bridges, make_loop
from exocore.validation import ConfigError
from tests.support.runtime import session


class PeriodCommands:
    """Raw command items released at given poll counts (= period indices at the fast pace,
    one poll per period)."""

    def __init__(self, by_poll: dict[int, list[CommandItem]]) -> None:
        self.by_poll, self.n = by_poll, 0

    def poll(self) -> list[CommandItem]:
        out = self.by_poll.get(self.n, [])
        self.n += 1
        return out


def _run(by_poll: dict[int, list[CommandItem]], legs: str = "right",
         max_periods: int = 6000) -> tuple[np.ndarray, Any, StatusBlock]:
    cfg = RuntimeConfig(session=session(duration=6.0, lead_in=1.0, lead_out=1.0, legs=legs),
                        pace="fast")
    parts, plan = build_leg_parts(cfg)
    clock = ManualClock()
    bridges = make_bridges(cfg, plan, clock)
    ring = SampleRing((max_periods + 16) * len(parts))
    status = StatusBlock()
    loop = make_loop(cfg, parts, bridges, clock, ring, LatestSample(), status,
                     FlightRecorder(100, sections=len(parts)), PeriodCommands(by_poll))
    run_loop(loop, max_periods=max_periods)
    return ring.drain(), loop, status


def _started_and_stopped(samples: np.ndarray) -> tuple[int, int]:
    started = int(samples["period"][samples["state"] != 0][0])
    stopped = int(samples["period"][samples["fault"] != 0][0])
    return started, stopped


def _estop(at: float, sent: float = 0.0) -> CommandItem:
    return (Command.ESTOP, sent, at)


@pytest.mark.parametrize("at, periods", [(1.234, 1234), (0.3, 300), (2.0, 2000),
                                         (0.0005, 1), (0.0, 0)])
def test_a_scheduled_estop_lands_in_the_first_period_that_reaches_its_time(
        at: float, periods: int) -> None:
    samples, loop, status = _run({7: [(Command.START, 0.0)], 9: [_estop(at)]})
    started, stopped = _started_and_stopped(samples)
    assert started == 7
    # at = 0 applies in the start's own period; a command sent after its time at once.
    assert stopped == started + max(periods, 2)
    assert status[ESTOP_SEEN] == stopped
    assert loop.state is SessionState.ESTOPPED


def test_the_period_it_is_sent_in_does_not_matter_if_before_its_time() -> None:
    ends = set()
    for sent_at in (0, 3, 7, 500, 1499):  # before, with and after the start
        by_poll: dict[int, list[CommandItem]] = {7: [(Command.START, 0.0)]}
        by_poll.setdefault(sent_at, []).append(_estop(1.5))
        samples, _, _ = _run(by_poll)
        ends.add(_started_and_stopped(samples))
    assert ends == {(7, 1507)}


def test_it_waits_for_the_start_and_counts_from_the_latest_one() -> None:
    # Sent while idle: nothing happens until a start; a restart after an acknowledged
    # e-stop is the new session time 0 for a command scheduled after it.
    samples, loop, _ = _run({2: [_estop(0.5)], 400: [(Command.START, 0.0)],
                             1000: [(Command.ACKNOWLEDGE, 0.0)]}, max_periods=1500)
    started, stopped = _started_and_stopped(samples)
    assert (started, stopped) == (400, 900)
    assert loop.state is SessionState.ESTOPPED  # the acknowledge came mid-stop: refused


def test_commands_due_in_one_period_apply_in_their_order_of_arrival() -> None:
    samples, loop, _ = _run({5: [(Command.START, 0.0), (Command.PAUSE, 0.0, 1.0)],
                             6: [(Command.RESUME, 0.0, 1.0)], 7: [(Command.STOP, 0.0, 0.9)]},
                            max_periods=1200)
    state = samples["state"]
    codes = {s.code: s for s in SessionState}
    # The stop (0.9 s) comes first and starts the lead-out; the pause, then the resume,
    # in the period 1 s after the start, leave the lead-out as it was.
    assert codes[int(state[5 + 900])] is SessionState.LEAD_OUT
    assert codes[int(state[5 + 899])] is not SessionState.LEAD_OUT
    assert [r[0] for r in loop.refusals] == [Command.PAUSE, Command.RESUME]


def test_both_legs_stop_in_the_scheduled_period() -> None:
    samples, loop, _ = _run({3: [(Command.START, 0.0)], 4: [_estop(0.75)]}, legs="both",
                            max_periods=1200)
    for leg in np.unique(samples["leg"]):
        mine = samples[samples["leg"] == leg]
        assert _started_and_stopped(mine) == (3, 753)
    assert loop.state is SessionState.ESTOPPED


def test_applying_a_scheduled_command_is_no_heartbeat() -> None:
    """Its arrival says the host is alive; the period it applies in, much later, does not."""
    _, loop, _ = _run({3: [(Command.START, 0.0)], 4: [_estop(0.75)]}, max_periods=1200)
    assert loop.last_heartbeat == pytest.approx(4 * loop.period)


@pytest.mark.parametrize("at", [math.nan, math.inf, -math.inf, -0.001, "5", True])
def test_a_scheduled_time_must_be_finite_and_not_negative(at: Any) -> None:
    with pytest.raises(ConfigError) as err:
        QueueCommands().send("estop", at=at)
    assert err.value.field == "at"
    assert str(err.value).startswith(f"at = {at!r}")


def test_an_unscheduled_command_has_no_time() -> None:
    q = QueueCommands()
    q.send("estop", 1.0)
    q.send("estop", 1.0, at=0.0)
    assert q.poll() == [(Command.ESTOP, 1.0), (Command.ESTOP, 1.0, 0.0)]


@pytest.mark.parametrize("command", [Command.START, Command.HEARTBEAT])
def test_a_start_or_a_heartbeat_cannot_be_scheduled(command: Command) -> None:
    with pytest.raises(ConfigError) as err:
        check_scheduled(command, 1.0)
    assert err.value.field == "at"


def test_a_scheduled_command_crosses_the_pipe_with_its_time() -> None:
    recv, send = mp.Pipe(duplex=False)
    try:
        send.send(("estop", 1.5, 2.25))
        send.send(("stop", 1.75))
        pipe = PipeCommands(recv)
        got: list[CommandItem] = []
        for _ in range(100):  # the pipe's data is there once sent (same process)
            got += pipe.poll()
            if len(got) == 2:
                break
        assert got == [(Command.ESTOP, 1.5, 2.25), (Command.STOP, 1.75)]
    finally:
        send.close()
        recv.close()
