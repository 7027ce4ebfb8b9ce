"""Fault campaign: inject each simulator fault into a session and report how it ended.

The loop runs in this process on a manual clock (the fast pace), so the campaign is
deterministic for a seed and takes seconds. Each row says which fault latched, when, which
stop category followed, when torque was off, and whether every sample up to the fault's
onset was recorded (one per period).

:func:`supervisor_cases` add the supervisor's harder cases: an encoder
frozen at the routine's peak speed toward a ROM end (with the true joint's worst excursion
past the ROM end, which must stay within the braking margin), an out-of-range reading, a
hold that brakes but never gets still (a tremor during an e-stop), and a NaN speed estimate.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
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
from exocore.lifecycle import Command, Fault
from exocore.runtime.bilateral import BilateralLoop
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
from exocore.runtime.samples import LEG_CODES
from exocore.runtime.session_runtime import (
    RuntimeConfig,
    build_leg_parts,
    make_bridges,
    make_loop,
)
from exocore.session.config import SessionConfig
from exocore.supervisor import SafetyLimits
from exocore.validation import ConfigError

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
    label: str = ""
    also: tuple[FaultInjection, ...] = ()  # injected with ``fault`` (same session)
    true_q: np.ndarray | None = None  # (N, 1 + joints): plant time and true angles
    limits: SafetyLimits | None = None

    @property
    def bridge(self) -> SimulatorBridge:
        return self.bridges[0]

    def excursion(self) -> list[float]:
        """[rad] per joint, the true joint's worst excursion past its ROM end from onset."""
        assert self.true_q is not None and self.limits is not None
        after = self.true_q[self.true_q[:, 0] >= self.fault.start, 1:]
        lim = self.limits
        return [max(0.0, float(after[:, j].max()) - lim.rom_high[j],
                    lim.rom_low[j] - float(after[:, j].min())) for j in range(after.shape[1])]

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
        } | self._supervisor_columns()
        if len(codes) > 1:
            row["legs"] = legs
        return row

    def _supervisor_columns(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        marked = np.flatnonzero(self.samples["fault"] != 0)
        first = int(marked[0]) if marked.size else -1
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
    parts, plan = build_leg_parts(cfg)
    clock = ManualClock()
    bridges = make_bridges(cfg, plan, clock)
    ring = SampleRing((max_periods + 16) * len(parts))
    flight = FlightRecorder(round(cfg.loop.flight_seconds / sess.dt), sections=len(parts))
    commands = QueueCommands()
    commands.send(Command.START, 0.0)
    truth = None
    if label:
        assert isinstance(bridges[0], SimulatorBridge)
        truth = _TrueAngles(bridges[0])
    if nan_speed:
        if len(parts) != 1:
            raise ConfigError("session.legs", "the NaN-speed case runs one leg")
        nan_loop = _NanSpeedLoop(parts[0], bridges[0], clock, cfg.loop, ring, LatestSample(),
                                 StatusBlock(), flight, commands, leg=LEG_CODES[sess.legs])
        nan_loop.onset = fault.start
        loop: ControlLoop | BilateralLoop = nan_loop
    else:
        loop = make_loop(cfg, parts, bridges, clock, ring, LatestSample(), StatusBlock(),
                         flight, commands)
    outcome = run_loop(loop, max_periods=max_periods)
    code, frozen = flight.read()
    sims = tuple(b for b in bridges if isinstance(b, SimulatorBridge))
    return FaultRun(fault, ring.drain(), frozen, code, outcome.state.value, outcome.fault.slug,
                    outcome.message, sims, label, also,
                    np.array(truth.rows) if truth is not None else None, parts[0].limits)


def _run_with_torque(sp: Any, devices_on: Callable[[], bool], hold: float,
                     chunks: list[np.ndarray]) -> None:
    """Start the session of ``sp`` (a started-but-idle
    :class:`~exocore.runtime.process.SessionProcess`), heartbeat and drain (into ``chunks``)
    until the loop's torque is on and ``devices_on()``, then for ``hold`` [s] more. Raises
    :class:`~exocore.runtime.signal_drill.RigStartError` when the rig's session does not
    get that far (before anything under test happened)."""
    import time

    from exocore.runtime.channels import TORQUE_ON
    from exocore.runtime.signal_drill import RigStartError

    try:
        sp.start()
    except RuntimeError as exc:
        raise RigStartError(str(exc)) from exc
    sp.send("start")
    deadline = time.monotonic() + 20.0
    while not (sp.status[TORQUE_ON] == 1 and devices_on()) and time.monotonic() < deadline:
        if not sp.alive() or sp.fault is not Fault.NONE:
            raise RigStartError(f"the session ended before torque was on: {sp.fault.slug}")
        sp.heartbeat()
        chunks.append(sp.drain())
        time.sleep(0.005)
    end = time.monotonic() + hold
    while time.monotonic() < end:
        sp.heartbeat()
        chunks.append(sp.drain())
        time.sleep(0.005)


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
            _run_with_torque(sp, lambda: True, unplug_after, chunks)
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


#: The CiA 402 drive's faults on the emulated bench: its USB–CAN adapter pulled, an EMCY
#: (continuous over-current), and its TPDOs lost for 0.2 s
DRIVE_FAULTS = ("unplugged_adapter", "emcy", "lost_frames")
#: [s] how long the drive's frames are lost in ``lost_frames``
LOST_FRAMES_FOR = 0.2


def run_drive_fault(kind: str, inject_after: float = 0.2) -> dict[str, Any]:
    """See :func:`_drive_fault` (retried while the emulated bench fails to start)."""
    from exocore.runtime.signal_drill import with_rig_retries

    return with_rig_retries(_drive_fault, kind, inject_after)


def _drive_fault(kind: str, inject_after: float) -> dict[str, Any]:
    """The knee–ankle hardware bridge in real time (the loop in its own process) against the
    emulated bench in this process (:class:`~exocore.emulators.knee_bench.KneeBench`), one
    of :data:`DRIVE_FAULTS` ``inject_after`` [s] after both joints' torque came on: how it
    was detected, how the session stopped, and when the drive left OPERATION ENABLED and the
    servo's torque went off."""
    import time

    from exocore.emulators.knee_bench import KneeBench
    from exocore.runtime.process import SessionProcess
    from exocore.runtime.session_runtime import LimitOverrides
    from exocore.runtime.signal_drill import DRILL_WATCHDOG_TIMEOUT, RigStartError

    if kind not in DRIVE_FAULTS:
        raise ValueError(f"kind {kind!r}: one of {', '.join(DRIVE_FAULTS)}")
    chunks: list[np.ndarray] = []
    with KneeBench(MonotonicClock()) as bench:
        cfg = RuntimeConfig(session=SessionConfig(duration=30.0), bridge="knee_ankle",
                            hardware=bench.hardware(),
                            limits=LimitOverrides(overrun_budget=50, stall_time=0.25),
                            loop=LoopConfig(exit_when_latched=True))
        with SessionProcess(cfg, watchdog_timeout=DRILL_WATCHDOG_TIMEOUT) as sp:
            _run_with_torque(sp, lambda: bench.drive_enabled and bench.servo_enabled,
                             inject_after, chunks)
            if sp.fault is not Fault.NONE or not bench.drive_enabled:
                raise RigStartError(f"{sp.fault.slug} latched before the fault")
            drive = bench.knee.drive
            adapter = bench.knee.adapter
            assert drive is not None and adapter is not None
            t_fault = time.monotonic()
            if kind == "unplugged_adapter":
                adapter.unplug()
            elif kind == "emcy":
                drive.inject_emcy(0x2310)
            else:
                drive.silent = True
            drive_off = servo_off = math.nan
            restored = False
            while sp.alive() and time.monotonic() - t_fault < 20.0:
                now = time.monotonic()
                if kind == "lost_frames" and not restored and now - t_fault >= LOST_FRAMES_FOR:
                    drive.silent, restored = False, True
                if math.isnan(drive_off) and not bench.drive_enabled:
                    drive_off = now - t_fault
                if math.isnan(servo_off) and not bench.servo_enabled:
                    servo_off = now - t_fault
                with contextlib.suppress(BrokenPipeError, OSError):  # the loop has exited
                    sp.heartbeat()
                chunks.append(sp.drain())
                time.sleep(0.002)
            result = sp.wait(timeout=20.0, on_samples=chunks.append)
            watchdog = sp.watchdog_fired
            if math.isnan(drive_off) and not bench.drive_enabled:
                drive_off = time.monotonic() - t_fault  # off by the loop's close
            drive_state = bench.drive_state
    s = np.concatenate(chunks)
    after = s["wall"] >= t_fault
    marked = np.flatnonzero((s["fault"] != 0) & after)
    first = int(marked[0]) if marked.size else -1
    phases = set(s["stop_phase"][first:].tolist()) if first >= 0 else set()
    row: dict[str, Any] = {
        "fault": {"kind": f"drive_{kind}", "start": inject_after, "duration": None,
                  "magnitude": 0.0, "joint": 0},
        "device": "cia402_drive", "crashed": None if result else "no outcome",
        "watchdog_fired": watchdog,
        "detected_after_s": float(s["wall"][first] - t_fault) if first >= 0 else None,
        "stop_category": ("0" if STOP_CUT in phases else "1" if STOP_HOLD in phases
                          else "none"),
        "drive_off_after_s": None if math.isnan(drive_off) else drive_off,
        "servo_off_after_s": None if math.isnan(servo_off) else servo_off,
        "torque_off_after_s": (None if math.isnan(drive_off) or math.isnan(servo_off)
                               else max(drive_off, servo_off)),
        "drive_state_at_end": drive_state, "samples": int(s.size)}
    if result is None:
        return row | {"state": "crashed", "latched": "none", "message": "the loop died"}
    return row | {"state": result["state"], "latched": result["fault"],
                  "message": result["message"]}


def peak_speed_toward_rom_end(session: SessionConfig, joint: int = 0) -> float:
    """[s] when the routine's reference is fastest on ``joint`` (the worst moment for an
    encoder to freeze: the most speed to lose, heading for the end the motion goes to)."""
    parts, _ = build_leg_parts(RuntimeConfig(session=session, pace="fast"))
    traj = parts[0].trajectory
    t0, t1 = traj.routine_window
    t = np.arange(t0, t1, session.dt)
    ref = traj.evaluate(t)
    return float(t[int(np.argmax(np.abs(ref[:, 2 + joint])))])


def soonest_at_rom_end(session: SessionConfig) -> tuple[float, int]:
    """([s], joint) when a joint of the routine's reference, heading for a ROM end, would
    reach it soonest at its speed then (distance to that end / speed toward it).

    The worst moment for an encoder to freeze is at speed *near* the end the
    motion goes to. At the ACL knee's peak speed (:func:`peak_speed_toward_rom_end`) the
    knee is mid-range, 65° from its end; here the least time to an end wins, whichever
    joint it is (ACL: the knee 10° from full extension at 0.25 rad/s; gait: the knee 16°
    from full extension at 0.51 rad/s).
    """
    parts, _ = build_leg_parts(RuntimeConfig(session=session, pace="fast"))
    traj, lim = parts[0].trajectory, parts[0].limits
    t0, t1 = traj.routine_window
    t = np.arange(t0, t1, session.dt)
    ref = traj.evaluate(t)
    best = (math.inf, 0.0, 0)
    for j in range(lim.n_joints):
        q, v = ref[:, j], ref[:, 2 + j]
        to_end = np.where(v > 0.0, lim.rom_high[j] - q, q - lim.rom_low[j])
        speed = np.abs(v)
        moving = speed > 1e-3  # [rad/s] a reference at rest heads nowhere
        if not moving.any():
            continue
        time_to_end = np.full(t.size, math.inf)
        time_to_end[moving] = to_end[moving] / speed[moving]
        k = int(np.argmin(time_to_end))
        if time_to_end[k] < best[0]:
            best = (float(time_to_end[k]), float(t[k]), j)
    return best[1], best[2]


def supervisor_cases(session: SessionConfig, at: float = 8.0
                     ) -> list[tuple[str, FaultInjection, tuple[FaultInjection, ...], bool]]:
    """(label, fault, faults injected with it, NaN speed) of the supervisor's cases."""
    peak = peak_speed_toward_rom_end(session, 0)
    near, _ = soonest_at_rom_end(session)
    return [
        ("frozen at peak speed", FaultInjection("encoder_freeze", peak), (), False),
        ("frozen near ROM end", FaultInjection("encoder_freeze", near), (), False),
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
    # The same worst case on a gait leg (THOSMC, as the bilateral rows): its knee swings
    # into full extension twice as fast as the ACL knee extends.
    gait = replace(sess, routine="gait", controller="thosmc")
    near, _ = soonest_at_rom_end(gait)
    rows.append(run_fault(FaultInjection("encoder_freeze", near), gait,
                          label="frozen near ROM end, gait").row()
                | {"session": "gait"})
    return rows


def run_campaign(faults: tuple[FaultInjection, ...] = DEFAULT_FAULTS,
                 session: SessionConfig | None = None) -> list[dict[str, Any]]:
    return [run_fault(f, session).row() for f in faults]


#: The bilateral rows: gait on both legs (THOSMC: see tests/exocore/runtime/test_bilateral.py),
#: the device's e-stop button, and a sensor fault on the right leg only — both legs must stop
#: in the same period (the row's ``legs`` give each leg's stop period).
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
    adapter against the emulated MX-106 (Protocol 1.0 and 2.0), the CiA 402 drive's faults
    on the emulated bench (:data:`DRIVE_FAULTS`), and with ``signals`` the signal drill
    (group SIGTERM/SIGHUP/SIGINT, SIGKILL of the loop, the watchdog, the parent; the MX-106
    on Protocol 1.0 and 2.0, and the drive) — slow (a real-time stop each), so off by
    default."""
    from exocore.runtime.signal_drill import (
        SIGNAL_ACTIONS,
        run_drive_signal_drill,
        run_signal_drill,
    )

    one_leg = SessionConfig(duration=duration, lead_in=2.0, lead_out=2.0)
    rows = run_campaign(DEFAULT_FAULTS, one_leg) + run_supervisor_cases(one_leg)
    rows += [r | {"session": "bilateral gait"}
             for r in run_campaign(BILATERAL_FAULTS, bilateral_session(duration))]
    rows += [run_unplugged_adapter(p) for p in (1, 2)]
    rows += [run_drive_fault(k) for k in DRIVE_FAULTS]
    if signals:
        rows += [run_signal_drill(a, p) for p in (1, 2) for a in SIGNAL_ACTIONS]
        rows += [run_drive_signal_drill(a) for a in SIGNAL_ACTIONS]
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
            drive = "drive_state_before" in r
            name = f"{r['action']} ({'drive' if drive else 'P' + str(r['protocol'])})"
            stop = r["stop"].split(" (")[0]
            tail = (f"drive {r['drive_state_before']} → {r['drive_state_at_end']} after "
                    f"{_seconds(r['drive_off_after_s'])}; servo "
                    f"{r['servo_torque_before']} → {r['servo_torque_at_end']}" if drive
                    else f"Torque Enable {r['torque_enable_before']} → "
                         f"{r['torque_enable_at_end']}")
            out.append(f"{name:<30}{o.get('state', '-'):<11}{o.get('fault', '-'):<16}"
                       f"{'-':>10}  {stop:<18}{_seconds(r['torque_off_after_s']):>11}"
                       f"  {tail}\n")
            continue
        f = r["fault"]
        name = r.get("label") or f["kind"] + (f" {f['magnitude']:g}" if f["magnitude"] else "")
        if "protocol" in r:
            name += f" (P{r['protocol']})"
        if "legs" in r:
            name += " [both legs]" if f["kind"] == "estop_button" else f" [leg {f['leg']} of 2]"
        if "samples_before_onset_complete" in r:
            tail = "all" if r["samples_before_onset_complete"] else "GAPS"
            past = r.get("worst_excursion_past_rom_deg")
            if past is not None:  # the true joints' worst excursion past a ROM end
                tail += "; past ROM end " + ", ".join(f"{x:.2f}°" for x in past) + \
                    f" (margin {r['braking_margin_deg']:.0f}°)"
        elif "drive_state_at_end" in r:
            tail = (f"drive {r['drive_state_at_end']} after "
                    f"{_seconds(r['drive_off_after_s'])}, servo off after "
                    f"{_seconds(r['servo_off_after_s'])}")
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
