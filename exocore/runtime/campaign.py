"""Fault campaign: inject each simulator fault into a session and report how it ended.

The loop runs in this process on a manual clock (the fast pace), so the campaign is
deterministic for a seed and takes seconds. Each row says which fault latched, when, which
stop category followed, when torque was off, and whether every sample up to the fault's
onset was recorded (one per period).

:func:`supervisor_cases` add the supervisor's harder cases (issues 9 and 13): an encoder
frozen at the routine's peak speed toward a ROM end (with the true joint's worst excursion
past the ROM end, which must stay within the braking margin), an out-of-range reading, a
hold that brakes but never gets still (a tremor during an e-stop), and a NaN speed estimate.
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
    STOP_RELEASE,
    ControlLoop,
    LoopConfig,
    QueueCommands,
    run_loop,
)
from exocore.runtime.session_runtime import RuntimeConfig, build_parts, make_bridge
from exocore.runtime.states import Command
from exocore.session import SessionConfig
from exocore.supervisor import SafetyLimits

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
    label: str = ""
    also: tuple[FaultInjection, ...] = ()  # injected with ``fault`` (same session)
    true_q: np.ndarray | None = None  # (N, 1 + joints): plant time and true angles
    limits: SafetyLimits | None = None

    def excursion(self) -> list[float]:
        """[rad] per joint, the true joint's worst excursion past its ROM end from onset."""
        assert self.true_q is not None and self.limits is not None
        after = self.true_q[self.true_q[:, 0] >= self.fault.start, 1:]
        lim = self.limits
        return [max(0.0, float(after[:, j].max()) - lim.rom_high[j],
                    lim.rom_low[j] - float(after[:, j].min())) for j in range(after.shape[1])]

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
        } | self._supervisor_columns(first)

    def _supervisor_columns(self, first: int) -> dict[str, Any]:
        out: dict[str, Any] = {}
        if self.label:
            out["label"] = self.label
            out["also"] = [f.to_dict() for f in self.also]
            phases = set(self.samples["stop_phase"][first:].tolist()) if first >= 0 else set()
            out["released"] = STOP_RELEASE in phases
        if self.true_q is not None and self.limits is not None:
            exc = self.excursion()
            out["worst_excursion_past_rom_deg"] = [math.degrees(x) for x in exc]
            out["braking_margin_deg"] = math.degrees(self.limits.braking_zone)
            out["within_braking_margin"] = all(x <= self.limits.braking_zone for x in exc)
        return out


class _TrueAngles:
    """Logs the simulated plant's true angles at every read (the campaign's ground truth)."""

    def __init__(self, bridge: SimulatorBridge) -> None:
        self.rows: list[tuple[float, ...]] = []
        self._read = bridge.read
        self._bridge = bridge
        bridge.read = self  # type: ignore[method-assign]

    def __call__(self) -> Any:
        reading = self._read()
        self.rows.append((self._bridge.plant_time, *self._bridge.plant_state[0:2].tolist()))
        return reading


class _NanSpeedLoop(ControlLoop):
    """A loop whose speed estimate is NaN from ``onset`` on: the estimator failing (the
    simulator bridge reports no speed of its own, so the failure is put where it arises)."""

    onset = math.inf

    def _reference(self, t: float) -> None:
        super()._reference(t)
        if t >= self.onset:
            self.qd[:] = math.nan


def run_fault(fault: FaultInjection, session: SessionConfig | None = None,
              max_periods: int = 60_000, *, also: tuple[FaultInjection, ...] = (),
              label: str = "", nan_speed: bool = False) -> FaultRun:
    sess = session or SessionConfig(duration=12.0, lead_in=2.0, lead_out=2.0)
    cfg = RuntimeConfig(session=sess, pace="fast",
                        simulator=SimulatorBridgeConfig(faults=(fault, *also)),
                        loop=LoopConfig(pace="fast", exit_when_latched=True))
    parts, plan = build_parts(cfg)
    clock = ManualClock()
    bridge = make_bridge(cfg, plan, clock)
    assert isinstance(bridge, SimulatorBridge)
    ring = SampleRing(max_periods + 16)
    flight = FlightRecorder(round(cfg.loop.flight_seconds / sess.dt))
    commands = QueueCommands()
    commands.send(Command.START, 0.0)
    truth = _TrueAngles(bridge) if label else None
    kind = _NanSpeedLoop if nan_speed else ControlLoop
    loop = kind(parts, bridge, clock, cfg.loop, ring, LatestSample(), StatusBlock(),
                flight, commands)
    if nan_speed:
        loop.onset = fault.start  # type: ignore[attr-defined]
    outcome = run_loop(loop, max_periods=max_periods)
    code, frozen = flight.read()
    return FaultRun(fault, ring.drain(), frozen, code, outcome.state.value, outcome.fault.slug,
                    outcome.message, bridge, label, also,
                    np.array(truth.rows) if truth is not None else None, loop.parts.limits)


def peak_speed_toward_rom_end(session: SessionConfig, joint: int = 0) -> float:
    """[s] when the routine's reference is fastest on ``joint`` (the worst moment for an
    encoder to freeze: the most speed to lose, heading for the end the motion goes to)."""
    parts, _ = build_parts(RuntimeConfig(session=session, pace="fast"))
    traj = parts.trajectory
    t0, t1 = traj.routine_window
    t = np.arange(t0, t1, session.dt)
    ref = traj.evaluate(t)
    return float(t[int(np.argmax(np.abs(ref[:, 2 + joint])))])


def supervisor_cases(session: SessionConfig, at: float = 8.0
                     ) -> list[tuple[str, FaultInjection, tuple[FaultInjection, ...], bool]]:
    """(label, fault, faults injected with it, NaN speed) of the supervisor's cases."""
    peak = peak_speed_toward_rom_end(session, 0)
    return [
        ("frozen at peak speed", FaultInjection("encoder_freeze", peak), (), False),
        # 2 rad past a knee that spans 1.9 rad: far outside the plausible range.
        ("out-of-range reading", FaultInjection("reading_offset", at, magnitude=2.0), (),
         False),
        # An e-stop with a 2 Hz, 1.5 N·m tremor on the knee: the hold brakes it below the
        # brake speed but never gets it still, so the release starts at the hold timeout.
        ("never-still hold", FaultInjection("estop_button", at),
         (FaultInjection("tremor", at, magnitude=1.5),), False),
        # The loop's speed estimate is NaN from ``at``; a zero-length slow reply (no effect)
        # carries the onset time.
        ("nan speed", FaultInjection("slow_replies", at, magnitude=0.0), (), True),
    ]


def run_supervisor_cases(session: SessionConfig | None = None,
                         at: float = 8.0) -> list[dict[str, Any]]:
    sess = session or SessionConfig(duration=12.0, lead_in=2.0, lead_out=2.0)
    rows = []
    for label, fault, also, nan_speed in supervisor_cases(sess, at):
        rows.append(run_fault(fault, sess, also=also, label=label, nan_speed=nan_speed).row())
    return rows


def run_campaign(faults: tuple[FaultInjection, ...] = DEFAULT_FAULTS,
                 session: SessionConfig | None = None) -> list[dict[str, Any]]:
    return [run_fault(f, session).row() for f in faults]

