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
from exocore.clock import ManualClock, MonotonicClock
from exocore.runtime.channels import FlightRecorder, LatestSample, SampleRing, StatusBlock
from exocore.runtime.loop import (
    STOP_CUT,
    STOP_HOLD,
    LoopConfig,
    QueueCommands,
    run_loop,
)
from exocore.runtime.samples import LEG_CODES
from exocore.runtime.session_runtime import (
    RuntimeConfig,
    build_leg_parts,
    make_bridges,
    make_loop,
)
from exocore.runtime.states import Command, Fault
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


def _leg_row(s: np.ndarray, onset: float) -> dict[str, Any]:
    """How one leg's samples ended: first marked period, stop category, torque off."""
    marked = np.flatnonzero(s["fault"] != 0)
    first = int(marked[0]) if marked.size else -1
    phases = set(s["stop_phase"][first:].tolist()) if first >= 0 else set()
    category = ("0" if STOP_CUT in phases and STOP_HOLD not in phases
                else "1 then 0" if STOP_CUT in phases
                else "1" if STOP_HOLD in phases else "none")
    on = np.flatnonzero(s["torque_on"] == 1)
    off_at = float(s["t"][on[-1] + 1]) if on.size and on[-1] + 1 < s.size else math.nan
    return {
        "latched": Fault(int(s["fault"][first])).slug if first >= 0 else "none",
        "stop_period": int(s["period"][first]) if first >= 0 else None,
        "detected_after_s": float(s["t"][first] - onset) if first >= 0 else None,
        "stop_category": category,
        "torque_off_after_s": off_at - onset if math.isfinite(off_at) else None,
    }


@dataclass(frozen=True, slots=True)
class FaultRun:
    fault: FaultInjection
    samples: np.ndarray
    flight: np.ndarray
    flight_fault: int
    state: str
    latched: str
    message: str
    bridges: tuple[SimulatorBridge, ...]  # one per leg

    @property
    def bridge(self) -> SimulatorBridge:
        return self.bridges[0]

    def row(self) -> dict[str, Any]:
        s = self.samples
        onset = self.fault.start
        codes = sorted(set(s["leg"].tolist())) if s.size else [0]
        names = {v: k for k, v in LEG_CODES.items()}
        legs = {names[c]: _leg_row(s[s["leg"] == c], onset) for c in codes}
        # The row's headline is the leg whose stop came first (the fault's own leg).
        lead = min(legs.values(), key=lambda r: (r["stop_period"] is None,
                                                 r["stop_period"] or 0))
        one = s[s["leg"] == codes[0]]
        n_before = round(onset / (one["t"][1] - one["t"][0])) if one.size > 1 else 0
        row = {
            "fault": self.fault.to_dict(),
            "state": self.state,
            "latched": self.latched,
            "detected_after_s": lead["detected_after_s"],
            "stop_category": lead["stop_category"],
            "torque_off_after_s": max((r["torque_off_after_s"] for r in legs.values()
                                       if r["torque_off_after_s"] is not None),
                                      default=None),
            "samples_before_onset_complete": all(
                np.array_equal(s[s["leg"] == c]["period"][:n_before], np.arange(n_before))
                for c in codes),
            "flight_recorder_samples": int(self.flight.size),
            "torque_applied_at_end": [b.applied_torque.tolist() for b in self.bridges]
            if len(self.bridges) > 1 else self.bridge.applied_torque.tolist(),
            "message": self.message,
        }
        if len(codes) > 1:
            row["legs"] = legs
        return row


def run_fault(fault: FaultInjection, session: SessionConfig | None = None,
              max_periods: int = 60_000) -> FaultRun:
    sess = session or SessionConfig(duration=12.0, lead_in=2.0, lead_out=2.0)
    cfg = RuntimeConfig(session=sess, pace="fast",
                        simulator=SimulatorBridgeConfig(faults=(fault,)),
                        loop=LoopConfig(pace="fast", exit_when_latched=True))
    parts, plan = build_leg_parts(cfg)
    clock = ManualClock()
    bridges = make_bridges(cfg, plan, clock)
    ring = SampleRing((max_periods + 16) * len(parts))
    flight = FlightRecorder(round(cfg.loop.flight_seconds / sess.dt), sections=len(parts))
    commands = QueueCommands()
    commands.send(Command.START, 0.0)
    loop = make_loop(cfg, parts, bridges, clock, ring, LatestSample(), StatusBlock(), flight,
                     commands)
    outcome = run_loop(loop, max_periods=max_periods)
    code, frozen = flight.read()
    sims = tuple(b for b in bridges if isinstance(b, SimulatorBridge))
    return FaultRun(fault, ring.drain(), frozen, code, outcome.state.value, outcome.fault.slug,
                    outcome.message, sims)


def run_unplugged_adapter(protocol: int, unplug_after: float = 0.05) -> dict[str, Any]:
    """See :func:`_unplugged_adapter` (retried while the emulated rig fails to start)."""
    from exocore.runtime.signal_drill import with_rig_retries

    return with_rig_retries(_unplugged_adapter, protocol, unplug_after)


def _unplugged_adapter(protocol: int, unplug_after: float) -> dict[str, Any]:
    """The knee–ankle bridge in real time (the loop in its own process) against the emulated
    MX-106 whose adapter is pulled out — the pseudo-terminal's other side closes —
    ``unplug_after`` [s] after the servo's torque came on: the loop must latch a ``bridge``
    fault and cut torque (category 0: no command path), not die with a traceback."""
    import time

    from exocore.emulators.mx106 import Mx106Emulator
    from exocore.runtime.channels import TORQUE_ON
    from exocore.runtime.process import SessionProcess
    from exocore.runtime.signal_drill import (
        DRILL_WATCHDOG_TIMEOUT,
        RigStartError,
        drill_config,
    )

    with Mx106Emulator(protocol, MonotonicClock()) as emu:
        base = drill_config(emu.port, protocol, emu.params.initial_position)
        cfg = RuntimeConfig(session=base.session, bridge=base.bridge, hardware=base.hardware,
                            limits=base.limits, loop=LoopConfig(exit_when_latched=True))
        chunks: list[np.ndarray] = []
        with SessionProcess(cfg, watchdog_timeout=DRILL_WATCHDOG_TIMEOUT) as sp:
            try:
                sp.start()
            except RuntimeError as exc:
                raise RigStartError(str(exc)) from exc
            sp.send("start")
            deadline = time.monotonic() + 20.0
            while sp.status[TORQUE_ON] != 1 and time.monotonic() < deadline:
                if not sp.alive() or sp.fault is not Fault.NONE:
                    raise RigStartError(f"the session ended before torque was on: "
                                         f"{sp.fault.slug}")
                sp.heartbeat()
                chunks.append(sp.drain())
                time.sleep(0.01)
            end = time.monotonic() + unplug_after
            while time.monotonic() < end:
                sp.heartbeat()
                chunks.append(sp.drain())
                time.sleep(0.01)
            if sp.fault is not Fault.NONE:  # the unloaded emulated servo spun up first
                raise RigStartError(f"{sp.fault.slug} latched before the unplug")
            t_unplug = time.monotonic()
            emu.stop()  # the adapter is gone
            result = sp.wait(timeout=20.0, on_samples=chunks.append)
            watchdog = sp.watchdog_fired
    s = np.concatenate(chunks)
    row: dict[str, Any] = {"fault": {"kind": "unplugged_adapter", "start": unplug_after,
                                     "duration": None, "magnitude": 0.0, "joint": 1},
                           "protocol": protocol, "crashed": None if result else "no outcome",
                           "watchdog_fired": watchdog}
    if result is None:
        return row | {"state": "crashed", "latched": "none", "message": "the loop died"}
    after = s["wall"] >= t_unplug
    marked = np.flatnonzero((s["fault"] != 0) & after)
    first = int(marked[0]) if marked.size else -1
    on = np.flatnonzero(s["torque_on"] == 1)
    return row | {
        "state": result["state"], "latched": result["fault"], "message": result["message"],
        "detected_after_s": float(s["wall"][first] - t_unplug) if first >= 0 else None,
        "stop_category": "0" if first >= 0 and STOP_CUT in set(
            s["stop_phase"][first:].tolist()) else "none",
        "torque_off_after_s": (float(s["wall"][on[-1] + 1] - t_unplug)
                               if on.size and on[-1] + 1 < s.size else None),
        "torque_on_at_end": int(s["torque_on"][-1]) if s.size else None,
        "samples": int(s.size),
    }


def run_campaign(faults: tuple[FaultInjection, ...] = DEFAULT_FAULTS,
                 session: SessionConfig | None = None) -> list[dict[str, Any]]:
    return [run_fault(f, session).row() for f in faults]


#: The bilateral rows: gait on both legs (THOSMC: see tests/test_bilateral.py), the device's
#: e-stop button, and a sensor fault on the right leg only — both legs must stop in the same
#: period (the row's ``legs`` give each leg's stop period).
BILATERAL_FAULTS: tuple[FaultInjection, ...] = (
    FaultInjection("estop_button", 8.0),
    FaultInjection("nan", 8.0, leg=1),
)


def bilateral_session(duration: float = 12.0) -> SessionConfig:
    return SessionConfig(routine="gait", controller="thosmc", legs="both", duration=duration,
                         lead_in=2.0, lead_out=2.0)


def run_full_campaign(*, signals: bool = False, duration: float = 12.0
                      ) -> list[dict[str, Any]]:
    """Every row: each simulator fault (one leg, ACL), the bilateral rows, an unplugged
    adapter against the emulated MX-106 (Protocol 1.0 and 2.0), and with ``signals`` the
    signal drill (group SIGTERM/SIGHUP/SIGINT, SIGKILL of the loop, the watchdog, the
    parent; Protocol 1.0 and 2.0) — slow (a real-time stop each), so off by default."""
    from exocore.runtime.signal_drill import SIGNAL_ACTIONS, run_signal_drill

    one_leg = SessionConfig(duration=duration, lead_in=2.0, lead_out=2.0)
    rows = run_campaign(DEFAULT_FAULTS, one_leg)
    rows += [r | {"session": "bilateral gait"}
             for r in run_campaign(BILATERAL_FAULTS, bilateral_session(duration))]
    rows += [run_unplugged_adapter(p) for p in (1, 2)]
    if signals:
        rows += [run_signal_drill(a, p) for p in (1, 2) for a in SIGNAL_ACTIONS]
    return rows


def _seconds(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f} s"


def campaign_table(rows: list[dict[str, Any]]) -> str:
    """The campaign as a text table (``exoconsole faults``)."""
    out = [f"{'fault':<30}{'end state':<11}{'latched':<16}{'detected':>10}  "
           f"{'stop cat.':<18}{'torque off':>11}  samples before onset / servo\n"]
    for r in rows:
        if "action" in r:  # a signal drill row
            o = r.get("loop_outcome") or {}
            name = f"{r['action']} (P{r['protocol']})"
            stop = r["stop"].split(" (")[0]
            out.append(f"{name:<30}{o.get('state', '-'):<11}{o.get('fault', '-'):<16}"
                       f"{'-':>10}  {stop:<18}{_seconds(r['torque_off_after_s']):>11}"
                       f"  Torque Enable {r['torque_enable_before']} → "
                       f"{r['torque_enable_at_end']}\n")
            continue
        f = r["fault"]
        name = f["kind"] + (f" {f['magnitude']:g}" if f["magnitude"] else "")
        if "protocol" in r:
            name += f" (P{r['protocol']})"
        if "legs" in r:
            name += " [both legs]" if f["kind"] == "estop_button" else f" [leg {f['leg']} of 2]"
        if "samples_before_onset_complete" in r:
            tail = "all" if r["samples_before_onset_complete"] else "GAPS"
        else:
            tail = f"torque on at end: {r['torque_on_at_end']}"
        out.append(f"{name:<30}{r['state']:<11}{r['latched']:<16}"
                   f"{_seconds(r['detected_after_s']):>10}  {r['stop_category']:<18}"
                   f"{_seconds(r['torque_off_after_s']):>11}  {tail}\n")
        for leg, lr in r.get("legs", {}).items():
            out.append(f"{'':<4}{leg}: stop period {lr['stop_period']}, {lr['latched']}, "
                       f"category {lr['stop_category']}, torque off after "
                       f"{_seconds(lr['torque_off_after_s'])}\n")
    return "".join(out)
