"""Reading a session's recording back: whole, by time range, decimated, by channel.

The stored chunks are the core's sample records (:mod:`exocore.runtime.samples`); joint
columns are in the device's model coordinates. :func:`clinical_columns` maps them to the
clinical angles in degrees that every export and the live view show.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from typing import Any

import numpy as np

from exocore.metrics import leg_metrics, metrics_document
from exocore.models.device import DeviceSpec
from exocore.runtime.loop import STOP_CUT, STOP_HOLD, STOP_OFF, STOP_RELEASE
from exocore.runtime.samples import SAMPLE_DTYPE, SAMPLE_FIELDS
from exocore.runtime.states import ACTIVE, STATES, SessionState
from exocore.service.loop_health import loop_health
from exocore.session import ROUTINE_DEVICES
from server.storage import FINAL_STATUSES, Storage, decode_chunk, decode_chunks_into
from server.storage.samples import SampleChunks
from server.storage.sessions import SessionRow

logger = logging.getLogger(__name__)

#: Channels a client may ask for (the sample record's fields); units as the core defines.
CHANNELS: dict[str, str] = {name: doc.split(":")[0] if ":" in doc else ""
                            for name, _, _, doc in SAMPLE_FIELDS}
#: Angle channels also offered in clinical degrees (``q_deg`` …).
ANGLE_CHANNELS = ("q", "q_ref")


def read_samples(samples: SampleChunks, session_id: int, leg: str | None = None,
                 t0: float | None = None, t1: float | None = None,
                 every: int = 1, *, clinic_id: int | None) -> dict[str, np.ndarray]:
    """Every stored sample of each leg (in ``[t0, t1]`` when given; every ``every``-th
    period, see :func:`decimate`), by leg. Decimated chunk by chunk, so a decimated read
    never joins the whole recording; at full rate every chunk is decoded into its place in
    one array (:func:`server.storage.decode_chunks_into`)."""
    rows = samples.chunks(session_id, leg, t0, t1, clinic_id=clinic_id)
    if every <= 1:
        by_leg = decode_chunks_into(rows)
    else:
        parts: dict[str, list[np.ndarray]] = {}
        for row in rows:
            parts.setdefault(row.leg, []).append(decimate(decode_chunk(row.codec, row.data),
                                                          every))
        by_leg = {name: np.concatenate(p) if len(p) > 1 else p[0]
                  for name, p in parts.items()}
    out: dict[str, np.ndarray] = {}
    for name, arr in by_leg.items():
        if t0 is not None or t1 is not None:
            lo = -math.inf if t0 is None else t0
            hi = math.inf if t1 is None else t1
            arr = arr[(arr["t"] >= lo) & (arr["t"] <= hi)]
        out[name] = arr
    return out


def read_raw(samples: SampleChunks, session_id: int, *, clinic_id: int | None
             ) -> dict[str, np.ndarray]:
    """Every stored sample record of each leg, the legs consecutive slices of one array
    (:func:`server.storage.decode_chunks_into`): the fastest way to hand a whole recording
    to a client, whose body is that array's memory as it is."""
    return decode_chunks_into(samples.chunks(session_id, None, None, None,
                                             clinic_id=clinic_id))


def decimate(samples: np.ndarray, every: int) -> np.ndarray:
    """Every ``every``-th control period (by period index, so the pick is the same however
    the recording was chunked)."""
    if every <= 1:
        return samples
    return samples[samples["period"] % every == 0]


def device_for(config: dict[str, Any]) -> DeviceSpec:
    return ROUTINE_DEVICES[config["session"]["routine"]]


def clinical_degrees(device: DeviceSpec, q: np.ndarray) -> np.ndarray:
    return np.degrees(device.to_clinical(q))


_ESTOPPED_CODES = [i for i, s in enumerate(STATES) if s is SessionState.ESTOPPED]


class StopCategory:
    """The stop category (IEC 60204-1) of a recording fed in order, batch by batch: what
    :func:`stop_category` says of the whole. The recorder keeps one per session and stores
    the category the moment it changes, so a server that dies mid-session leaves it written."""

    def __init__(self) -> None:
        self.latched = False  # a latched fault (or an e-stop) has been seen
        self.phases: set[int] = set()  # stop phases since then

    def feed(self, samples: np.ndarray) -> str | None:
        """Take the next samples; the category so far."""
        if samples.size:
            if not self.latched:
                marked = np.flatnonzero((samples["fault"] != 0)
                                        | np.isin(samples["state"], _ESTOPPED_CODES))
                if marked.size:
                    self.latched = True
                    samples = samples[int(marked[0]):]
            if self.latched:
                self.phases.update(np.unique(samples["stop_phase"]).tolist())
        return self.category

    @property
    def category(self) -> str | None:
        if not self.latched:
            return None
        controlled = {STOP_HOLD, STOP_RELEASE, STOP_OFF} & self.phases
        if STOP_CUT in self.phases:
            return "1 then 0" if controlled else "0"
        # A leg already still skips the hold and is released, then torque off: category 1.
        return "1" if controlled else None


def stop_category(samples: np.ndarray) -> str | None:
    """The stop that followed the first latched fault (IEC 60204-1 categories), as the
    fault campaign reports it; None when nothing latched."""
    return StopCategory().feed(samples)


def skipped_periods(samples: np.ndarray) -> int:
    """Control periods the loop skipped (their deadline passed entirely)."""
    if samples.size < 2:
        return 0
    gaps = np.diff(samples["period"]) - 1
    return int(gaps[gaps > 0].sum())


def loop_health_document(outcome: dict[str, Any] | None, samples: dict[str, np.ndarray]
                         ) -> dict[str, Any]:
    """The loop's health as stored with the session and carried by its exports
    (:func:`exocore.service.loop_health.loop_health` over the first leg's records: both legs
    of a bilateral loop share each period's timing); ``partial`` when ``outcome`` is None."""
    first = next(iter(samples.values()), np.zeros(0, dtype=SAMPLE_DTYPE))
    return loop_health(outcome, first).to_dict()


def with_loop_health(storage: Storage, row: SessionRow) -> SessionRow:
    """``row`` with its loop health: the stored one, or, for an ended session whose end
    did not write one (interrupted by a server's end: its outcome never came; or recorded
    before the column existed), one computed now from its recording and the outcome it
    stored, then written so that it is computed once. A session still running (or a
    start that failed: it never ran) has none."""
    if row.loop_health is not None or row.ended_at is None \
            or row.status not in FINAL_STATUSES:
        return row
    try:
        doc = loop_health_document(row.outcome, read_samples(storage.samples, row.id,
                                                                 clinic_id=row.clinic_id))
    except Exception:  # a recording that cannot be read must not hide the session
        logger.exception("session %d: loop health could not be computed", row.id)
        return row
    storage.sessions.set_loop_health(row.id, doc)
    return dataclasses.replace(row, loop_health=doc)


def session_metrics(config: dict[str, Any], samples: dict[str, np.ndarray]
                    ) -> dict[str, Any] | None:
    """The core's metrics document over what ran (from the first non-idle sample).

    Decision: the runtime's session time counts from the loop's start, idle included; the
    metrics window is the whole active part (lead-in, routine, lead-out), because the
    offline plan's window is relative to a trajectory start the recording does not mark.
    """
    device = device_for(config)
    margin = float(config["session"]["rom_margin"])
    idle = [i for i, s in enumerate(STATES) if s is SessionState.IDLE]
    joints: dict[str, dict[str, float]] = {}
    reached: dict[str, dict[str, float]] = {}
    window = (0.0, 0.0)
    for leg, s in samples.items():
        active = s[~np.isin(s["state"], idle)]
        if active.size < 2:
            continue
        t = active["t"] - active["t"][0]
        window = (0.0, float(t[-1]))
        prefix = f"{leg}_" if len(samples) > 1 else ""
        lo, hi = device.model_rom()
        joints.update(leg_metrics(t, active["q_ref"] - active["q"], active["tau_cmd"],
                                  active["q"], device.torque_limits, lo, hi, margin,
                                  device.joint_names, window, prefix))
        driven = before_any_stop(active)
        if driven.size:  # a leg stopped at its very start reached nothing
            reached.update(rom_reached(device, driven["q"], prefix))
    if not joints:
        return None
    doc = metrics_document(joints, window, "active part of the session", margin)
    doc["rom_reached"] = reached
    doc["rom_reached_part"] = ROM_REACHED_PART
    doc["units"] = {**doc["units"], "rom_reached": "rad"}
    return doc


#: What a session's stored ``rom_reached`` is taken over (the metrics document says so; a
#: stopped session stored without it took its extremes over the stop's swing too).
ROM_REACHED_PART = "active part before any stop"
_DRIVEN_CODES = [i for i, s in enumerate(STATES) if s in ACTIVE]


def before_any_stop(samples: np.ndarray) -> np.ndarray:
    """The samples (in order, from the session's start) up to the first one where the
    controller no longer drives the leg: a state other than lead-in, running, paused or
    lead-out (E-STOP, fault, the end), a latched fault, or a stop sequence begun. Why: the
    leg's swing after an E-STOP or a fault (held, released, falling under gravity) is not
    motion the patient made, and it can pass the effective ROM."""
    stopped = (~np.isin(samples["state"], _DRIVEN_CODES) | (samples["fault"] != 0)
               | (samples["stop_phase"] != 0))
    first = np.flatnonzero(stopped)
    return samples[:int(first[0])] if first.size else samples


def rom_reached(device: DeviceSpec, q: np.ndarray, prefix: str = ""
                ) -> dict[str, dict[str, float]]:
    """``{prefix + joint: {"min", "max"}}``: the range of the measured angle, clinical
    radians (the model's coordinates may run the other way: the extremes are taken after
    the conversion). Stored with the session's metrics when it ends, so the patient's
    progress never re-reads a recording."""
    clinical = np.asarray(device.to_clinical(q)).reshape(len(q), -1)
    finite = np.isfinite(clinical)
    out: dict[str, dict[str, float]] = {}
    for j, name in enumerate(device.joint_names):
        col = clinical[finite[:, j], j]
        if col.size:
            out[f"{prefix}{name}"] = {"min": float(col.min()), "max": float(col.max())}
    return out


def to_columns(samples: np.ndarray, device: DeviceSpec, channels: list[str] | None
               ) -> dict[str, Any]:
    """Selected channels as JSON-ready lists (angles also as clinical degrees)."""
    names = channels or ["t", "state", "q", "q_ref", "tau", "q_deg", "q_ref_deg"]
    out: dict[str, Any] = {}
    for name in names:
        if name.endswith("_deg") and name[:-4] in ANGLE_CHANNELS:
            out[name] = clinical_degrees(device, samples[name[:-4]]).tolist()
        elif name in SAMPLE_DTYPE.names:  # type: ignore[operator]
            out[name] = samples[name].tolist()
        else:
            raise KeyError(name)
    return out
