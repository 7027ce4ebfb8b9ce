"""Shared set-up for the runtime tests: a whole loop in this process on a manual clock."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from exocore.bridges.simulated import FaultInjection, SimulatorBridge, SimulatorBridgeConfig
from exocore.clock import Clock, ManualClock
from exocore.runtime.channels import FlightRecorder, LatestSample, SampleRing, StatusBlock
from exocore.runtime.loop import ControlLoop, LoopConfig, LoopOutcome, run_loop
from exocore.runtime.session_runtime import (
    RuntimeConfig,
    build_leg_parts,
    make_bridges,
    make_loop,
)
from exocore.runtime.states import STATES, Command
from exocore.session import SessionConfig

#: A long session at the fast pace (simulated time, no deadlines to miss on a shared
#: machine): still in its lead-in or routine when a test signals it.
FAST_PROCESS = RuntimeConfig(session=SessionConfig(duration=600.0, lead_in=60.0), pace="fast",
                             loop=LoopConfig(pace="fast"))


def realtime_session(duration: float = 30.0) -> RuntimeConfig:
    """A real-time session of ``duration`` seconds with the default limits: a session the
    machine cannot keep on time faults, and the test fails."""
    return RuntimeConfig(session=SessionConfig(duration=duration))


class PreemptedClock(ManualClock):
    """A manual clock that loses ``gaps`` [(at, seconds)]: the first advance past each ``at``
    lands ``seconds`` later — the loop's process taken off its CPU between two periods, as a
    loaded machine does (the loop then starts its next period that late, its reading
    spanning the gap)."""

    def __init__(self, gaps: list[tuple[float, float]]) -> None:
        super().__init__()
        self.gaps = sorted(gaps)

    def advance(self, seconds: float) -> None:
        super().advance(seconds)
        while self.gaps and self.now() >= self.gaps[0][0]:
            super().advance(self.gaps.pop(0)[1])


class TimedCommands:
    """Commands released when the (manual) clock reaches their time."""

    def __init__(self, clock: ManualClock, schedule: list[tuple[float, str]],
                 heartbeat_every: float | None = None, closed_at: float | None = None) -> None:
        self.clock = clock
        self.pending = sorted(schedule)
        self.heartbeat_every = heartbeat_every
        self.next_hb = 0.0
        self.closed_at = closed_at

    def poll(self) -> list[tuple[Command, float]]:
        now = self.clock.now()
        if self.closed_at is not None and now >= self.closed_at:
            raise EOFError("sender gone")
        out = []
        while self.pending and self.pending[0][0] <= now:
            t, name = self.pending.pop(0)
            out.append((Command(name), t))
        if self.heartbeat_every is not None and now >= self.next_hb:
            out.append((Command.HEARTBEAT, now))
            self.next_hb = now + self.heartbeat_every
        return out


@dataclass
class Run:
    outcome: LoopOutcome
    samples: np.ndarray
    loop: ControlLoop
    bridge: SimulatorBridge
    status: StatusBlock
    flight: FlightRecorder
    states: list[str] = field(default_factory=list)
    bridges: tuple[SimulatorBridge, ...] = ()  # one per leg

    def state_at(self, t: float) -> str:
        i = int(np.searchsorted(self.samples["t"], t))
        return STATES[self.samples["state"][min(i, self.samples.size - 1)]].value


def session(**kw: Any) -> SessionConfig:
    base: dict[str, Any] = {"duration": 12.0, "lead_in": 2.0, "lead_out": 2.0}
    base.update(kw)
    return SessionConfig(**base)


def run(schedule: list[tuple[float, str]] | None = None, *, faults: tuple[FaultInjection, ...] = (),
        pace: str = "fast", ring_capacity: int = 200_000, max_periods: int | None = 60_000,
        heartbeat_every: float | None = None, closed_at: float | None = None,
        sim: dict[str, Any] | None = None, exit_when_latched: bool = True,
        clock: ManualClock | None = None, **runtime: Any) -> Run:
    sess = runtime.pop("session", session())
    runtime.setdefault("loop", LoopConfig(pace=pace, exit_when_latched=exit_when_latched))  # type: ignore[arg-type]
    cfg = RuntimeConfig(session=sess, pace=pace,  # type: ignore[arg-type]
                        simulator=SimulatorBridgeConfig(faults=faults, **(sim or {})), **runtime)
    parts, plan = build_leg_parts(cfg)
    clock = clock if clock is not None else ManualClock()
    bridges = make_bridges(cfg, plan, clock)
    assert all(isinstance(b, SimulatorBridge) for b in bridges)
    ring = SampleRing(ring_capacity * len(parts))
    status, flight = StatusBlock(), FlightRecorder(5000, sections=len(parts))
    cmds = TimedCommands(clock, schedule if schedule is not None else [(0.0, "start")],
                         heartbeat_every, closed_at)
    loop = make_loop(cfg, parts, bridges, clock, ring, LatestSample(), status, flight, cmds)
    outcome = run_loop(loop, max_periods=max_periods)
    return Run(outcome, ring.drain(), loop, bridges[0], status, flight,  # type: ignore[arg-type]
               bridges=bridges)  # type: ignore[arg-type]


class ConsoleBeats:
    """The console's part for a loop run in the test's own process: start, then a
    heartbeat every five periods."""

    def __init__(self, clock: Clock) -> None:
        self.clock, self.n = clock, 0

    def poll(self) -> list[tuple[Command, float]]:
        self.n += 1
        if self.n == 1:
            return [(Command.START, self.clock.now())]
        return [(Command.HEARTBEAT, self.clock.now())] if self.n % 5 == 0 else []
