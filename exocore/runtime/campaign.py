"""Fault campaign: inject each simulator fault into a session and report how it ended.

The loop runs in this process on a manual clock (the fast pace), so the campaign is
deterministic for a seed and takes seconds. Each row says which fault latched, when, which
stop category followed, when torque was off, and whether every sample up to the fault's
onset was recorded (one per period).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from exocore.bridges.simulated import (
    DEFAULT_MAGNITUDE,
    SPASM_DURATION,
    FaultInjection,
    SimulatorBridge,
    SimulatorBridgeConfig,
)
from exocore.clock import ManualClock
from exocore.runtime.channels import FlightRecorder, LatestSample, SampleRing, StatusBlock
from exocore.runtime.loop import (
    STOP_CUT,
    STOP_HOLD,
    ControlLoop,
    LoopConfig,
    QueueCommands,
    run_loop,
)
from exocore.runtime.session_runtime import RuntimeConfig, build_parts, make_bridge
from exocore.runtime.states import Command
from exocore.session import SessionConfig

#: The default campaign: every fault kind, at 8 s into the session (mid-routine).
DEFAULT_FAULTS: tuple[FaultInjection, ...] = (
    FaultInjection("encoder_freeze", 8.0),
    FaultInjection("nan", 8.0),
    FaultInjection("dropped_link", 8.0),
    FaultInjection("slow_replies", 8.0, magnitude=DEFAULT_MAGNITUDE["slow_replies"]),
    FaultInjection("stalled_loop", 8.0, magnitude=DEFAULT_MAGNITUDE["stalled_loop"]),
    FaultInjection("spasm", 8.0, duration=SPASM_DURATION, magnitude=DEFAULT_MAGNITUDE["spasm"],
                   joint=0),
    FaultInjection("spasm", 8.0, duration=0.3, magnitude=12.0, joint=0),
    FaultInjection("estop_button", 8.0),
)


@dataclass(frozen=True, slots=True)
class FaultRun:
    fault: FaultInjection
    samples: np.ndarray
    flight: np.ndarray
    flight_fault: int
    state: str
    latched: str
    message: str
    bridge: SimulatorBridge

    def row(self) -> dict[str, Any]:
        s = self.samples
        marked = np.flatnonzero(s["fault"] != 0)
        first = int(marked[0]) if marked.size else -1
        onset = self.fault.start
        phases = set(s["stop_phase"][first:].tolist()) if first >= 0 else set()
        category = ("0" if STOP_CUT in phases and STOP_HOLD not in phases
                    else "1 then 0" if STOP_CUT in phases
                    else "1" if STOP_HOLD in phases else "none")
        on = np.flatnonzero(s["torque_on"] == 1)
        off_at = float(s["t"][on[-1] + 1]) if on.size and on[-1] + 1 < s.size else math.nan
        n_before = round(onset / (s["t"][1] - s["t"][0])) if s.size > 1 else 0
        return {
            "fault": self.fault.to_dict(),
            "state": self.state,
            "latched": self.latched,
            "detected_after_s": float(s["t"][first] - onset) if first >= 0 else None,
            "stop_category": category,
            "torque_off_after_s": off_at - onset if math.isfinite(off_at) else None,
            "samples_before_onset_complete": bool(
                np.array_equal(s["period"][:n_before], np.arange(n_before))),
            "flight_recorder_samples": int(self.flight.size),
            "torque_applied_at_end": self.bridge.applied_torque.tolist(),
            "message": self.message,
        }


def run_fault(fault: FaultInjection, session: SessionConfig | None = None,
              max_periods: int = 60_000) -> FaultRun:
    sess = session or SessionConfig(duration=12.0, lead_in=2.0, lead_out=2.0)
    cfg = RuntimeConfig(session=sess, pace="fast",
                        simulator=SimulatorBridgeConfig(faults=(fault,)),
                        loop=LoopConfig(pace="fast", exit_when_latched=True))
    parts, plan = build_parts(cfg)
    clock = ManualClock()
    bridge = make_bridge(cfg, plan, clock)
    assert isinstance(bridge, SimulatorBridge)
    ring = SampleRing(max_periods + 16)
    flight = FlightRecorder(round(cfg.loop.flight_seconds / sess.dt))
    commands = QueueCommands()
    commands.send(Command.START, 0.0)
    loop = ControlLoop(parts, bridge, clock, cfg.loop, ring, LatestSample(), StatusBlock(),
                       flight, commands)
    outcome = run_loop(loop, max_periods=max_periods)
    code, frozen = flight.read()
    return FaultRun(fault, ring.drain(), frozen, code, outcome.state.value, outcome.fault.slug,
                    outcome.message, bridge)


def run_campaign(faults: tuple[FaultInjection, ...] = DEFAULT_FAULTS,
                 session: SessionConfig | None = None) -> list[dict[str, Any]]:
    return [run_fault(f, session).row() for f in faults]
