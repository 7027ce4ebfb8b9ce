"""A session's clinical report: what the therapist signs, computed from the stored session,
its recording and its events (``GET /api/v1/sessions/{id}/report``).

The report holds who and what (patient code, date, therapist, device, routine and its
settings), the dose (repetitions or gait cycles done of those planned, active and paused
time, cycle duration or gait period and amplitude), per leg and joint the range of motion
reached against the routine's target and against the patient's previous completed session
of the same routine, the tracking error, the peak *applied* torque against the cap, the
events in words (pauses, stops with their reason and time into the session), the
therapist's scores and notes, and the technical figures the report folds away (metrics
schema, chattering, loop timing, skipped periods, stop category).

JSON is SI (s, N·m, fractions) except the fields whose names end in ``_deg`` (clinical
angles in degrees, the therapist's unit).

Decisions:

* **ROM reached and tracking error over the routine itself, before any stop**: the recorded
  samples running (or paused in) the routine that carry no latched fault. The lead-in and
  lead-out are transitions between the leg's rest pose and the routine, which the target
  does not hold (a short routine's reached range would be the lead-in's); after an E-STOP
  or a fault the leg is braked, held and released, and may swing or sag under gravity:
  neither is the exercise nor the controller's tracking. The stored metrics
  (``metrics.rom_reached``) span every non-idle sample, the lead times and the stop
  included, so the report computes its own from the recording; without a recording it
  falls back to the stored figures and says so (``rom_source``).
* **Applied torque** is the recording's ``tau`` (what the device was sent, after the
  supervisor's cap, rate limit and saturation), over the whole recording — a hold after a
  stop pushes on the patient too. The controller's command (``tau_cmd``, before the cap) may
  exceed the cap: that is saturation, not a fault, and is shown only among the details.
  The cap is the actuator's limit, or the patient's lower cap the session was planned with.
* **Time into the session** counts from the first recorded sample that was not idle (the
  Start); a session with no such sample counts from the loop's start.
* **Previous session**: the newest *finished* session of the same patient, created before
  this one, of the same routine (the same uploaded table for a custom routine) that ran at
  least one of this session's legs. Its figures are compared leg by leg and joint by joint
  (a right knee with a right knee, never with a left one, whether either session ran one
  leg or both): a leg it did not run, or a joint it holds no figure for, has none
  (``rom_previous_deg`` null), and ``previous_session.legs_compared`` names the legs that
  have one (empty: nothing to compare, which the console says in words instead of
  claiming a comparison).
* **Dose counted in whole repetitions or cycles**: ``cycles_planned`` is the number of
  *complete* repetitions or gait cycles the routine holds, never a fraction. A routine
  planned by its duration that does not end on a whole cycle (20 s of 17.95-s ACL
  repetitions) ends with a partial one: its length is ``partial_cycle`` (s; null when the
  routine ends on a whole cycle) and ``partial_cycle_done`` says whether it was run; the
  console writes "1 of 1 repetitions, plus a partial one of 2.0 s". ``cycles_done`` counts
  the complete ones done. (The live screen's "n of n" counts the partial one as a cycle.)
* **Dose after a change**: a change during the session (``adjusted`` events the loop took)
  re-plans the routine: the planned routine time is the last change's ``routine_s``, the
  cycles before its ``from_cycle`` keep their old length and those after take the new
  one, so the cycles planned are the cycles before the change plus the whole new cycles
  that fit in the rest. ``dose.routine_time_planned`` and ``dose.cycles_planned`` are the
  one planned figure of the report (``routine.duration`` and ``routine.repetitions`` stay
  the settings as set at the start; ``dose.adjusted_from_cycle`` is the first change's
  cycle, null without a change).
* **Target ROM**: the range of the routine's reference as planned (fitted into the
  patient's effective ROM), rebuilt from the stored configuration; ``null`` when that
  configuration can no longer be planned.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from exocore.catalogue import Catalogue
from exocore.lifecycle import ACTIVE, FAULT_MESSAGES, STATE_CODES, Fault, SessionState
from exocore.models.device import DeviceSpec
from exocore.routines.acl import PAPER_CYCLE
from exocore.routines.base import routine_range
from exocore.service import leg_names
from exocore.session.config import GAIT_PERIOD, SessionConfig
from exocore.session.plan import build_session
from server.app.services import recordings
from server.app.services.fhir_export import DEVICE_KINDS, ROUTINE_PROCEDURES, procedure_status
from server.storage import Storage
from server.storage.events import EventRow
from server.storage.patients import Patient
from server.storage.sessions import SessionRow

logger = logging.getLogger(__name__)

#: The states in which the controller drives the leg (lead-in, routine, pauses, lead-out).
ACTIVE_CODES = sorted(STATE_CODES[s] for s in ACTIVE)
IDLE_CODE = STATE_CODES[SessionState.IDLE]
RUNNING_CODE = STATE_CODES[SessionState.RUNNING]
PAUSED_CODE = STATE_CODES[SessionState.PAUSED]
#: The states of the routine itself (the lead-in and lead-out are transitions to and from
#: the rest pose).
ROUTINE_CODES = [RUNNING_CODE, PAUSED_CODE]
#: [°] Below this much planned motion a joint's share of its target says nothing.
MIN_TARGET_SPAN_DEG = 2.0
#: How far an applied torque may pass its cap and still read as "within" [N·m]
#: (floating-point rounding of the clip, nothing more).
CAP_TOLERANCE = 1e-6
UNITS = {"time": "s", "torque": "N·m", "angle": "degrees in fields ending _deg",
         "share": "fraction 0–1"}
ROM_FROM_RECORDING = ("recording: the routine (running or paused, lead-in and lead-out "
                      "excluded) before any latched stop or fault")
ROM_FROM_METRICS = "stored metrics: every non-idle sample (no recording to read)"
ESTOP_REASONS = {"estop_command": "emergency stop commanded from the console",
                 "estop_input": "hardware emergency-stop button pressed"}


@dataclass(frozen=True, slots=True)
class RoutinePlan:
    """What the stored configuration planned: the cycle, the routine's length and lead
    times, and per leg each joint's target range (clinical radians)."""

    cycle: float  # [s] one repetition or gait cycle
    routine_time: float  # [s] the routine, lead-in and lead-out excluded
    lead_in: float  # [s]
    lead_out: float  # [s]
    targets: dict[str, list[tuple[float, float]]]


#: [s] How far a routine time may miss a whole cycle and still count it whole: the
#: ``adjusted`` event's ``routine_s`` is rounded to the millisecond.
WHOLE_TOLERANCE = 1e-3


def whole_cycles(seconds: float, cycle: float) -> int:
    """The complete cycles of ``cycle`` s in ``seconds`` (a cycle short by less than
    :data:`WHOLE_TOLERANCE` counts)."""
    return max(0, math.floor((seconds + WHOLE_TOLERANCE) / cycle))


def routine_plan(config: dict[str, Any], catalogue: Catalogue | None) -> RoutinePlan | None:
    """The plan rebuilt from the stored configuration (None when it no longer plans)."""
    try:
        session = SessionConfig.from_dict(config["session"], catalogue)
        plan = build_session(session)
    except Exception as err:  # an old or partial configuration: the report goes on without
        logger.info("report: the stored configuration does not plan: %s", err)
        return None
    targets: dict[str, list[tuple[float, float]]] = {}
    for leg_plan in plan.legs:
        lo, hi = routine_range(leg_plan.trajectory.routine)
        ends = np.asarray(plan.device.to_clinical(np.array([lo, hi])))
        targets[leg_plan.leg] = [(float(ends[:, j].min()), float(ends[:, j].max()))
                                 for j in range(2)]
    trajectory = plan.legs[0].trajectory
    routine_time = float(trajectory.routine.duration)
    if session.routine_table is not None:
        cycle = routine_time / session.repetitions
    elif session.cycle_duration is not None:
        cycle = session.cycle_duration
    else:
        cycle = PAPER_CYCLE if session.routine == "acl" else GAIT_PERIOD
    return RoutinePlan(cycle, routine_time, float(trajectory.lead_in),
                       float(trajectory.lead_out), targets)


def exercise_part(samples: np.ndarray) -> np.ndarray:
    """The samples of the exercise: running or paused in the routine, no latched fault."""
    return samples[np.isin(samples["state"], ROUTINE_CODES) & (samples["fault"] == 0)]


def session_origin(samples: dict[str, np.ndarray], events: list[EventRow]) -> float:
    """[s] the loop time the session's own time counts from: its first non-idle sample, or
    (no recording) its first lead-in, or the loop's start."""
    for s in samples.values():
        moving = s["t"][s["state"] != IDLE_CODE]
        if moving.size:
            return float(moving[0])
    for e in events:
        if e.kind == "state" and e.detail.get("state") == "lead_in" and e.t is not None:
            return float(e.t)
    return 0.0


def _finite_range(values: np.ndarray) -> tuple[float, float] | None:
    values = values[np.isfinite(values)]
    return (float(values.min()), float(values.max())) if values.size else None


def _finite_peak(values: np.ndarray) -> float | None:
    values = np.abs(values[np.isfinite(values)])
    return float(values.max()) if values.size else None


def leg_figures(device: DeviceSpec, samples: np.ndarray) -> list[dict[str, Any]]:
    """Per joint of one leg's recording: ROM reached and tracking error over the exercise
    (clinical radians), peak applied and commanded torque over all of it (N·m)."""
    active = exercise_part(samples)
    # Shaped by the joints, not inferred: a session that ended before its routine (a fault
    # in the lead-in) has no exercise samples at all.
    clinical = np.asarray(device.to_clinical(active["q"])).reshape(
        len(active), len(device.joint_names))
    error = active["q_ref"] - active["q"]
    out = []
    for j in range(len(device.joint_names)):
        e = error[:, j][np.isfinite(error[:, j])]
        out.append({
            "rom": _finite_range(clinical[:, j]),
            "rms": float(math.sqrt(float(np.mean(e ** 2)))) if e.size else None,
            "worst": float(np.abs(e).max()) if e.size else None,
            "applied": _finite_peak(samples["tau"][:, j]),
            "commanded": _finite_peak(samples["tau_cmd"][:, j]),
        })
    return out


def torque_caps(device: DeviceSpec, config: dict[str, Any]) -> list[float]:
    """[N·m] per joint: the actuator's limit, or the patient's lower cap."""
    cap = (config.get("limits") or {}).get("torque_cap")
    act = [float(x) for x in device.torque_limits]
    return act if cap is None else [min(a, float(c)) for a, c in zip(act, cap, strict=True)]


def _deg_range(r: tuple[float, float] | list[float] | None) -> dict[str, float] | None:
    return None if r is None else {"min": math.degrees(r[0]), "max": math.degrees(r[1])}


def _deg(x: float | None) -> float | None:
    return None if x is None else math.degrees(x)


def _stored_rom(row: SessionRow, key: str) -> tuple[float, float] | None:
    got = ((row.metrics or {}).get("rom_reached") or {}).get(key)
    return None if got is None else (float(got["min"]), float(got["max"]))


def _stored_joint(row: SessionRow, key: str) -> dict[str, Any]:
    return dict(((row.metrics or {}).get("joints") or {}).get(key) or {})


def previous_session(storage: Storage, row: SessionRow) -> SessionRow | None:
    """The patient's newest finished session before ``row`` of the same routine that ran
    at least one of its legs."""
    table = (row.config.get("session") or {}).get("routine_table")
    legs = set(leg_names(row.legs_run))
    offset, page = 0, 200
    while True:
        rows, total = storage.sessions.page(row.clinic_id, row.patient_id, "finished",
                                            offset, page)
        for other in rows:  # newest first
            if other.id == row.id or other.created_at > row.created_at or (
                    other.created_at == row.created_at and other.id > row.id):
                continue
            if other.routine == row.routine and (
                    (other.config.get("session") or {}).get("routine_table") == table) and (
                    legs & set(leg_names(other.legs_run))):
                return other
        offset += page
        if offset >= total:
            return None


def _leg_joint(row: SessionRow, key: str) -> tuple[str, str]:
    """``(leg, joint)`` of a stored figure's key: ``left_knee``, or ``knee`` of the one leg
    the session ran."""
    for leg in ("left", "right"):
        if key.startswith(f"{leg}_"):
            return leg, key[len(leg) + 1:]
    return leg_names(row.legs_run)[0], key


def rom_reached(storage: Storage, row: SessionRow
                ) -> tuple[dict[tuple[str, str], tuple[float, float]], str]:
    """``{(leg, joint): (min, max)}`` clinical radians over the exercise, from the
    recording (or the stored metrics when there is none), and where it came from."""
    legs = recordings.read_samples(storage.samples, row.id, clinic_id=row.clinic_id)
    if not legs or "session" not in row.config:
        stored = ((row.metrics or {}).get("rom_reached") or {})
        return {_leg_joint(row, k): (float(v["min"]), float(v["max"]))
                for k, v in stored.items()}, ROM_FROM_METRICS
    device = recordings.device_for(row.config)
    out: dict[tuple[str, str], tuple[float, float]] = {}
    for leg, s in legs.items():
        for name, fig in zip(device.joint_names, leg_figures(device, s), strict=True):
            if fig["rom"] is not None:
                out[(leg, name)] = fig["rom"]
    return out, ROM_FROM_RECORDING


# -- the events, in words --------------------------------------------------------------------
def _at(e: EventRow, origin: float) -> float | None:
    return None if e.t is None else max(0.0, float(e.t) - origin)


def _seconds(t: float | None) -> str:
    return "" if t is None else f" at {t:.1f} s"


def _fault_reason(fault: str | None) -> str:
    if fault in ESTOP_REASONS:
        return ESTOP_REASONS[fault]
    try:
        return FAULT_MESSAGES[Fault[(fault or "").upper()]]
    except KeyError:
        return fault or "reason not recorded"


class _EventWords:
    """Reads the events in order and keeps what a clinician needs of them."""

    def __init__(self, origin: float) -> None:
        self.origin = origin
        self.items: list[dict[str, Any]] = []
        self.pause: dict[str, Any] | None = None
        self.fault: str | None = None
        self.latched = False

    def state(self, t: float | None, state: str) -> None:
        if state == "paused":
            self.pause = {"kind": "pause", "t": t, "resumed_t": None}
            self.items.append(self.pause)
        elif state in ("lead_in", "running") and self.pause is not None:
            self.pause["resumed_t"] = t
            self.pause = None
        elif state in ("estopped", "faulted"):
            self.pause, self.latched = None, True
            self.items.append({"kind": "estop" if state == "estopped" else "fault", "t": t,
                               "fault": self.fault, "reason": _fault_reason(self.fault)})
        elif state == "finished":
            self.items.append({"kind": "finished", "t": t})

    def command(self, t: float | None, command: str) -> None:
        if command == "stop":
            self.items.append({"kind": "stop", "t": t, "after_latch": self.latched})
        elif command == "acknowledge":
            self.latched = False
            self.items.append({"kind": "acknowledge", "t": t})

    def feed(self, e: EventRow) -> None:
        t = _at(e, self.origin)
        d = e.detail
        if e.kind == "fault":
            self.fault = str(d.get("fault"))
        elif e.kind == "state":
            self.state(t, str(d.get("state")))
        elif e.kind == "command":
            self.command(t, str(d.get("command")))
        elif e.kind == "marker":
            self.items.append({"kind": "marker", "t": t, "label": str(d.get("label", ""))})
        elif e.kind == "adjusted":
            self.items.append({"kind": "adjusted", "t": t, "from_cycle": d.get("from_cycle"),
                               "unit": d.get("unit"), "settings": d.get("settings") or {}})
        elif e.kind == "unattended":
            self.items.append({"kind": "unattended", "t": t, "state": d.get("state"),
                               "unattended_s": d.get("unattended_s")})
        elif e.kind in ("interrupted", "failed", "command_refused"):
            self.items.append({"kind": e.kind, "t": t,
                               "reason": str(d.get("reason") or d.get("message") or "")})


def event_text(item: dict[str, Any]) -> str:
    """One event in words: "E-STOP at 12.4 s (…)", "Paused at 5.0 s, resumed at 8.2 s"."""
    kind, t = item["kind"], item.get("t")
    if kind == "pause":
        resumed = item["resumed_t"]
        return (f"Paused{_seconds(t)}, resumed{_seconds(resumed)}" if resumed is not None
                else f"Paused{_seconds(t)}, not resumed")
    if kind == "estop":
        return f"E-STOP{_seconds(t)} ({item['reason']})"
    if kind == "fault":
        return f"Protective stop{_seconds(t)}: {item['reason']}"
    if kind == "stop":
        return (f"Session ended with Stop{_seconds(t)}" if item["after_latch"] else
                f"Stopped by the therapist{_seconds(t)}: controlled return to rest")
    if kind == "acknowledge":
        return f"Stop acknowledged{_seconds(t)}"
    if kind == "finished":
        return f"Routine completed, leg at rest{_seconds(t)}"
    if kind == "marker":
        return f"Marker “{item['label']}”{_seconds(t)}"
    if kind == "adjusted":
        return (f"Changed{_seconds(t)}, from {item['unit']} {item['from_cycle']} on: "
                f"{settings_text(item['settings'])}")
    if kind == "unattended":
        return (f"Ended automatically{_seconds(t)}: left {item['state']} and unattended "
                f"for {item['unattended_s']} s")
    if kind == "interrupted":
        return "Interrupted: the console's server stopped while the session ran"
    if kind == "failed":
        return f"The session could not start: {item['reason']}"
    return f"Command refused{_seconds(t)}: {item['reason']}"


def settings_text(settings: dict[str, Any]) -> str:
    """A change's settings in clinical words: "cycle 17.9 s → 12.0 s, amplitude 60 % →
    40 %", "ankle excursion 100 % → 50 %"."""
    parts: list[str] = []
    for name in ("cycle_duration", "amplitude", "rom_scale"):
        if name not in settings:
            continue
        a, b = settings[name]
        if name == "cycle_duration":
            parts.append(f"cycle {a:.1f} s → {b:.1f} s")
        elif name == "amplitude":
            parts.append(f"amplitude {100 * a:.0f} % → {100 * b:.0f} %")
        elif name == "rom_scale":
            for joint, x, y in zip(("knee", "ankle"), a, b, strict=True):
                if x != y:
                    parts.append(f"{joint} excursion {100 * x:.0f} % → {100 * y:.0f} %")
    return ", ".join(parts) or "no change"


def applied_changes(events: list[EventRow]) -> list[dict[str, Any]]:
    """The routine's changes the loop took, oldest first: each ``adjusted`` event's
    detail, unless the loop refused it (an ``adjust`` refusal before the next change)."""
    out: list[dict[str, Any]] = []
    pending: dict[str, Any] | None = None
    for e in events:
        if e.kind == "adjusted":
            if pending is not None:
                out.append(pending)
            pending = dict(e.detail)
        elif e.kind == "command_refused" and e.detail.get("command") == "adjust":
            pending = None
    if pending is not None:
        out.append(pending)
    return out


def event_lines(events: list[EventRow], origin: float) -> list[dict[str, Any]]:
    """The pauses, stops, faults, markers and ends, each with its words (``text``); times
    in s into the session."""
    words = _EventWords(origin)
    for e in events:
        words.feed(e)
    return [{**item, "text": event_text(item)} for item in words.items]


# -- the dose ----------------------------------------------------------------------------------
def state_times(samples: np.ndarray | None, dt: float) -> dict[str, float | None]:
    """[s] of the recording running the routine, active but not paused, and paused."""
    if samples is None or not samples.size:
        return {"running": None, "active": None, "paused": None}
    state = samples["state"]
    paused = state == PAUSED_CODE
    return {"running": float(np.count_nonzero(state == RUNNING_CODE)) * dt,
            "active": float(np.count_nonzero(np.isin(state, ACTIVE_CODES) & ~paused)) * dt,
            "paused": float(np.count_nonzero(paused)) * dt}


def dose(row: SessionRow, plan: RoutinePlan | None, samples: np.ndarray | None,
         dt: float, changes: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """Repetitions or cycles done of those planned, the routine's time done, active and
    paused time (s), from the first leg's recording (both legs share every period). A
    finished session did its whole routine; another counts its running time, cycles done
    being the complete ones. Planned and done are whole counts, the routine's last
    partial cycle apart, and are those of the routine as changed during the session
    (module docstring)."""
    session = row.config.get("session") or {}
    times = state_times(samples, dt)
    out: dict[str, Any] = {
        "unit": "repetition" if session.get("routine") == "acl" else "gait cycle",
        "planned_by": "duration" if session.get("duration") is not None else "repetitions",
        "active_time": times["active"], "paused_time": times["paused"],
        "cycle_duration": None, "cycles_planned": None, "cycles_done": None,
        "partial_cycle": None, "partial_cycle_done": None, "adjusted_from_cycle": None,
        "routine_time_planned": None, "routine_time_done": None,
        "lead_in": None, "lead_out": None,
        "amplitude": session.get("amplitude") if session.get("routine") == "gait" else None,
    }
    if plan is None:
        return out
    # The therapist's changes: cycles from ``from_cycle`` on take the new cycle each.
    segments = [(0, 0.0, plan.cycle)]
    routine_time = plan.routine_time
    for change in changes or []:
        first = int(change["from_cycle"]) - 1
        cycle = (change.get("settings") or {}).get("cycle_duration", [None, None])[1]
        k0, at0, c0 = next(seg for seg in reversed(segments) if seg[0] <= first)
        at = at0 + (first - k0) * c0
        segments = [seg for seg in segments if seg[0] < first] + [(first, at, cycle or c0)]
        routine_time = float(change.get("routine_s") or routine_time)
    done = (routine_time if row.status == "finished"
            else min(times["running"] or 0.0, routine_time))
    # Planned: the cycles before the last change, then the whole ones of the new length
    # that fit in the rest of the routine as changed; what is left over is a partial one.
    k1, at1, c1 = segments[-1]
    rest = max(0.0, routine_time - at1)
    planned = k1 + whole_cycles(rest, c1)
    partial = rest - (planned - k1) * c1
    partial_cycle = partial if partial > WHOLE_TOLERANCE else None
    k0, at0, c0 = next(seg for seg in reversed(segments) if done >= seg[1])
    out.update(cycle_duration=c1, routine_time_planned=routine_time,
               routine_time_done=done, cycles_planned=planned,
               cycles_done=min(planned, k0 + whole_cycles(done - at0, c0)),
               partial_cycle=partial_cycle,
               partial_cycle_done=(None if partial_cycle is None
                                   else done >= routine_time - WHOLE_TOLERANCE),
               adjusted_from_cycle=(int(changes[0]["from_cycle"]) if changes else None),
               lead_in=plan.lead_in, lead_out=plan.lead_out)
    return out


# -- the report --------------------------------------------------------------------------------
def routine_settings(row: SessionRow) -> dict[str, Any]:
    """The routine and the settings it ran with (SI)."""
    s = row.config.get("session") or {}
    routine = str(s.get("routine", row.routine))
    custom = row.routine == "custom" or s.get("routine_table") is not None
    title = ROUTINE_PROCEDURES.get(routine, ("", routine))[1]
    return {
        "name": row.routine, "title": f"Custom routine on the {routine} device" if custom
        else title, "custom": custom, "controller": s.get("controller"),
        "legs": row.legs_run, "pace": row.pace, "repetitions": s.get("repetitions"),
        "duration": s.get("duration"), "cycle_duration": s.get("cycle_duration"),
        "amplitude": s.get("amplitude") if routine == "gait" else None,
        "ramp_time": s.get("ramp_time") if routine == "gait" else None,
        "rom_scale": s.get("rom_scale") if routine == "acl" else None,
        "rom_margin_deg": _deg(s.get("rom_margin")),
    }


def device_facts(row: SessionRow) -> dict[str, Any]:
    spec = recordings.device_for(row.config) if "session" in row.config else None
    name = spec.name if spec is not None else None
    return {"bridge": row.device, "simulated": row.device == "sim", "name": name,
            "title": DEVICE_KINDS.get(name or "", ("", name or row.device))[1],
            "torque_limits": None if spec is None else [float(x) for x in spec.torque_limits]}


def target_share(rom: tuple[float, float] | None, target: tuple[float, float] | None
                 ) -> float | None:
    """The share of the target range the reached range covers (0–1: reaching past an end
    adds nothing); None without both, or for a target of almost no motion."""
    if rom is None or target is None or math.degrees(target[1] - target[0]) < MIN_TARGET_SPAN_DEG:
        return None
    overlap = min(rom[1], target[1]) - max(rom[0], target[0])
    return max(0.0, overlap) / (target[1] - target[0])


def _joint_entry(leg: str, joint: str, fig: dict[str, Any] | None, stored: dict[str, Any],
                 rom: tuple[float, float] | None, target: tuple[float, float] | None,
                 previous: tuple[float, float] | None, cap: float | None) -> dict[str, Any]:
    span = None if rom is None else rom[1] - rom[0]
    target_span = None if target is None else target[1] - target[0]
    applied = fig["applied"] if fig else None
    commanded = fig["commanded"] if fig else stored.get("torque_peak")
    return {
        "leg": leg, "joint": joint,
        "rom_reached_deg": _deg_range(rom), "rom_target_deg": _deg_range(target),
        "rom_span_deg": _deg(span), "rom_target_span_deg": _deg(target_span),
        "rom_of_target": target_share(rom, target),
        "rom_previous_deg": _deg_range(previous),
        "rom_span_change_deg": (_deg(span - (previous[1] - previous[0]))
                                if span is not None and previous is not None else None),
        "tracking_rms_deg": _deg(fig["rms"] if fig else stored.get("rmse")),
        "tracking_worst_deg": _deg(fig["worst"] if fig else stored.get("max_abs")),
        "torque_applied_peak": applied, "torque_cap": cap,
        "torque_within_cap": (None if applied is None or cap is None
                              else applied <= cap + CAP_TOLERANCE),
        "torque_commanded_peak": commanded,
        "commanded_above_cap": (None if commanded is None or cap is None
                                else commanded > cap + CAP_TOLERANCE),
    }


def joint_entries(row: SessionRow, samples: dict[str, np.ndarray], plan: RoutinePlan | None,
                  previous: dict[tuple[str, str], tuple[float, float]]
                  ) -> list[dict[str, Any]]:
    if "session" not in row.config:
        return []
    device = recordings.device_for(row.config)
    caps = torque_caps(device, row.config)
    legs = leg_names(row.legs_run)
    out = []
    for leg in legs:
        prefix = f"{leg}_" if len(legs) > 1 else ""
        figs = leg_figures(device, samples[leg]) if leg in samples else None
        for j, joint in enumerate(device.joint_names):
            key = prefix + joint
            fig = figs[j] if figs else None
            # No recording: what the session stored when it ended.
            rom = fig["rom"] if fig else _stored_rom(row, key)
            targets = plan.targets.get(leg) if plan else None
            out.append(_joint_entry(leg, joint, fig, _stored_joint(row, key), rom,
                                    targets[j] if targets else None,
                                    previous.get((leg, joint)),
                                    caps[j]))
    return out


def technical_details(row: SessionRow) -> dict[str, Any]:
    """What the report folds away: the metrics' schema and per-joint effort figures, the
    loop's timing, skipped periods, the stop category and fault codes."""
    metrics = row.metrics or {}
    joints = {name: {k: m.get(k) for k in ("chattering", "saturation_fraction", "torque_rms",
                                           "rom_margin_time", "mae_deg", "std_deg")}
              for name, m in (metrics.get("joints") or {}).items()}
    return {"schema_version": metrics.get("schema_version"), "window": metrics.get("window"),
            "joints": joints, "stop_category": row.stop_category,
            "skipped_periods": row.skipped_periods, "fault": row.fault,
            "fault_message": row.fault_message, "loop_health": row.loop_health,
            "software_version": row.software_version, "config_hash": row.config_hash,
            "rate_hz": row.rate_hz}


def session_report(storage: Storage, row: SessionRow, patient: Patient,
                   catalogue: Catalogue | None) -> dict[str, Any]:
    """The session's clinical report (module docstring), JSON-ready."""
    samples = recordings.read_samples(storage.samples, row.id, clinic_id=row.clinic_id)
    events = storage.events.for_session(row.id, clinic_id=row.clinic_id)
    plan = routine_plan(row.config, catalogue) if "session" in row.config else None
    before = previous_session(storage, row)
    previous, previous_source = rom_reached(storage, before) if before else ({}, None)
    therapist = storage.accounts.user(row.created_by) if row.created_by else None
    dt = float((row.config.get("session") or {}).get("dt") or 1.0 / (row.rate_hz or 1000.0))
    legs = leg_names(row.legs_run)
    first = samples.get(legs[0]) if legs else None
    _, _, status_words = procedure_status(row)
    changes = applied_changes(events)
    joints = joint_entries(row, samples, plan, previous)
    return {
        "session_id": row.id, "status": row.status, "status_text": status_words,
        "patient": {"id": patient.id, "code": patient.code},
        "date": row.started_at if row.started_at is not None else row.created_at,
        "started_at": row.started_at, "ended_at": row.ended_at,
        "therapist": None if therapist is None else therapist.username,
        "device": device_facts(row),
        "routine": {**routine_settings(row), "changes": [
            {**c, "text": settings_text(c.get("settings") or {})} for c in changes]},
        "dose": dose(row, plan, first, dt, changes),
        "joints": joints,
        "rom_source": ROM_FROM_RECORDING if samples else ROM_FROM_METRICS,
        "previous_session": None if before is None else {
            "id": before.id, "date": before.started_at or before.created_at,
            "rom_source": previous_source, "legs_run": before.legs_run,
            # The legs of this report with a previous figure to compare (module docstring).
            "legs_compared": [leg for leg in leg_names(row.legs_run) if any(
                j["leg"] == leg and j["rom_previous_deg"] is not None for j in joints)]},
        "events": event_lines(events, session_origin(samples, events)),
        "pain_score": row.pain_score, "comfort_score": row.comfort_score, "notes": row.notes,
        "details": technical_details(row), "units": UNITS,
    }
