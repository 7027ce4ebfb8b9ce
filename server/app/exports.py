"""A recorded session as files: CSV, MCAP (Foxglove), OpenSim ``.mot``, de-identified bundle.

Angles leave the console as clinical degrees (CSV, MCAP) or in OpenSim's gait2392
convention (``.mot``); torques in N·m; time in seconds from the session's loop start.

OpenSim coordinates (gait2392): ``hip_flexion_<side>`` is hip flexion (positive, as ours);
``knee_angle_<side>`` is negative in flexion, so it is minus our knee flexion;
``ankle_angle_<side>`` is dorsiflexion positive — our knee–ankle device reports the ankle on
its own scale (paper 000, Table 1: 0–65°, zero along the shank's axis), whose zero is not
gait2392's neutral; decision: the ``.mot`` carries that angle minus 90° (foot at right
angles to the shank = 0, plantarflexion negative) and the README says so.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import struct
import zipfile
from typing import Any

import numpy as np

from exocore.runtime.samples import SAMPLE_DTYPE
from exocore.runtime.states import STATES
from server.app import recordings

_STATE_NAMES = np.array([s.value for s in STATES])
#: gait2392 coordinate per our joint name, and the sign/offset [°] from our clinical angle.
OPENSIM_COORDINATES: dict[str, tuple[str, float, float]] = {
    "hip": ("hip_flexion", 1.0, 0.0),
    "knee": ("knee_angle", -1.0, 0.0),
    "ankle": ("ankle_angle", 1.0, -90.0),
}


def json_bytes(doc: Any) -> bytes:
    def clean(x: Any) -> Any:
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list):
            return [clean(v) for v in x]
        return x
    return json.dumps(clean(doc), separators=(",", ":")).encode()


def binary_samples(legs: dict[str, np.ndarray] | dict[str, list[bytes]]
                   ) -> tuple[bytes, dict[str, str]]:
    """The sample records, legs one after another; the headers say how to read them.
    A leg is an array of records or its raw chunks (:func:`recordings.read_raw`), which
    are joined once, all legs together."""
    le = SAMPLE_DTYPE.newbyteorder("<")
    parts: list[bytes] = []
    counts: dict[str, int] = {}
    for leg, a in legs.items():
        if isinstance(a, np.ndarray):
            parts.append(np.ascontiguousarray(a, dtype=le).tobytes())
            counts[leg] = int(a.size)
        else:
            parts.extend(a)
            counts[leg] = sum(len(p) for p in a) // le.itemsize
    headers = {"X-Sample-Dtype": json.dumps(le.descr),
               "X-Leg-Counts": ",".join(f"{leg}:{n}" for leg, n in counts.items())}
    return (parts[0] if len(parts) == 1 else b"".join(parts)), headers


#: ``format=lz4``: each stored chunk as it is on disk, framed as (u32 little-endian byte
#: count, u8 leg code: 0 left, 1 right, the LZ4 frame); the records' dtype is in the
#: ``X-Sample-Dtype`` header. About 1.6× smaller than the raw records, and nothing is
#: decompressed on the server.
LEG_BYTE = {"left": 0, "right": 1}


def lz4_frames(rows: list[dict[str, Any]]) -> list[bytes]:
    """The pieces of :func:`lz4_stream` (frame header, stored chunk, …): the server sends
    them as they are, without joining (copying) the recording."""
    parts: list[bytes] = []
    for row in rows:
        parts.append(struct.pack("<IB", len(row["data"]), LEG_BYTE[row["leg"]]))
        parts.append(row["data"])
    return parts


def lz4_stream(rows: list[dict[str, Any]]) -> bytes:
    return b"".join(lz4_frames(rows))


def read_lz4_stream(body: bytes) -> dict[str, np.ndarray]:
    """A client's decoder of :func:`lz4_stream` (the bench and the tests use it)."""
    import lz4.frame

    le = SAMPLE_DTYPE.newbyteorder("<")
    names = {v: k for k, v in LEG_BYTE.items()}
    parts: dict[str, list[bytes]] = {}
    view = memoryview(body)  # slices without copying the compressed bytes
    pos = 0
    while pos < len(body):
        size, leg = struct.unpack_from("<IB", body, pos)
        pos += 5
        parts.setdefault(names[leg], []).append(lz4.frame.decompress(view[pos:pos + size]))
        pos += size
    return {leg: np.frombuffer(b"".join(p), dtype=le) for leg, p in parts.items()}


def _columns(row: dict[str, Any], legs: dict[str, np.ndarray]
             ) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Header names (units in brackets), the numeric matrix and the state names."""
    device = recordings.device_for(row["config"])
    names = ["t [s]"]
    n = min((a.size for a in legs.values()), default=0)
    cols: list[np.ndarray] = []
    states = np.empty(0, dtype=str)
    for k, (leg, arr) in enumerate(legs.items()):
        arr = arr[:n]
        if k == 0:
            cols.append(arr["t"])
            states = _STATE_NAMES[arr["state"].astype(int)]
        q = recordings.clinical_degrees(device, arr["q"])
        q_ref = recordings.clinical_degrees(device, arr["q_ref"])
        for j, joint in enumerate(device.joint_names):
            p = f"{leg}_{joint}"
            names += [f"{p}_angle [deg]", f"{p}_reference [deg]", f"{p}_error [deg]",
                      f"{p}_speed [deg/s]", f"{p}_torque [N·m]", f"{p}_torque_cmd [N·m]"]
            cols += [q[:, j], q_ref[:, j], q_ref[:, j] - q[:, j],
                     np.degrees(arr["qd"][:, j]) * device.joints[j].sign,
                     arr["tau"][:, j], arr["tau_cmd"][:, j]]
        names.append(f"{leg}_lateness [s]")
        cols.append(arr["lateness"])
    matrix = np.column_stack(cols) if cols else np.zeros((0, 1))
    return names, matrix, states


def to_csv(row: dict[str, Any], legs: dict[str, np.ndarray]) -> bytes:
    names, matrix, states = _columns(row, legs)
    out = io.StringIO()
    out.write(",".join(["t [s]", "state", *names[1:]]) + "\n")
    if matrix.size:
        body = io.StringIO()
        np.savetxt(body, matrix, fmt="%.6g", delimiter=",")
        for state, line in zip(states, body.getvalue().splitlines(), strict=True):
            t, _, rest = line.partition(",")
            out.write(f"{t},{state},{rest}\n")
    return out.getvalue().encode()


def to_mot(row: dict[str, Any], legs: dict[str, np.ndarray]) -> bytes:
    device = recordings.device_for(row["config"])
    n = min((a.size for a in legs.values()), default=0)
    names, cols = ["time"], []
    for k, (leg, arr) in enumerate(legs.items()):
        arr = arr[:n]
        if k == 0:
            cols.append(arr["t"])
        q = recordings.clinical_degrees(device, arr["q"])
        for j, joint in enumerate(device.joint_names):
            coord, sign, offset = OPENSIM_COORDINATES[joint]
            names.append(f"{coord}_{leg[0]}")
            cols.append(sign * q[:, j] + offset)
    matrix = np.column_stack(cols) if cols else np.zeros((0, 1))
    out = io.StringIO()
    out.write(f"session-{row['id']}\nversion=1\nnRows={matrix.shape[0]}\n"
              f"nColumns={len(names)}\ninDegrees=yes\nendheader\n")
    out.write("\t".join(names) + "\n")
    if matrix.size:
        np.savetxt(out, matrix, fmt="%.6f", delimiter="\t")
    return out.getvalue().encode()


def to_mcap(row: dict[str, Any], legs: dict[str, np.ndarray],
            events: list[dict[str, Any]]) -> bytes:
    from mcap.writer import Writer

    device = recordings.device_for(row["config"])
    buf = io.BytesIO()
    writer = Writer(buf)
    writer.start(profile="", library="exoconsole")
    joint_props = {j: {"type": "number"} for j in device.joint_names}
    schema = {"type": "object", "title": "exoconsole.JointSample", "properties": {
        "timestamp": {"type": "object"}, "state": {"type": "string"},
        "angle_deg": {"type": "object", "properties": joint_props},
        "reference_deg": {"type": "object", "properties": joint_props},
        "torque_nm": {"type": "object", "properties": joint_props}}}
    sid = writer.register_schema("exoconsole.JointSample", "jsonschema",
                                 json.dumps(schema).encode())
    channels = {leg: writer.register_channel(f"/{leg}/joints", "json", sid) for leg in legs}
    ev_schema = writer.register_schema("exoconsole.Event", "jsonschema", json.dumps(
        {"type": "object", "properties": {"kind": {"type": "string"},
                                          "detail": {"type": "object"}}}).encode())
    ev_channel = writer.register_channel("/events", "json", ev_schema)
    start_ns = int((row.get("started_at") or row["created_at"]) * 1e9)
    joints = device.joint_names
    for leg, arr in legs.items():
        q = recordings.clinical_degrees(device, arr["q"])
        q_ref = recordings.clinical_degrees(device, arr["q_ref"])
        t_ns = (arr["t"] * 1e9).astype(np.int64) + start_ns
        states = _STATE_NAMES[arr["state"].astype(int)]
        for i in range(arr.size):
            ts = int(t_ns[i])
            msg = {"timestamp": {"sec": ts // 1_000_000_000, "nsec": ts % 1_000_000_000},
                   "state": str(states[i]),
                   "angle_deg": {joints[0]: float(q[i, 0]), joints[1]: float(q[i, 1])},
                   "reference_deg": {joints[0]: float(q_ref[i, 0]),
                                     joints[1]: float(q_ref[i, 1])},
                   "torque_nm": {joints[0]: float(arr["tau"][i, 0]),
                                 joints[1]: float(arr["tau"][i, 1])}}
            writer.add_message(channels[leg], log_time=ts, publish_time=ts,
                               data=json.dumps(msg).encode(), sequence=i)
    for ev in events:
        ts = int(ev["at"] * 1e9)
        writer.add_message(ev_channel, log_time=ts, publish_time=ts, data=json.dumps(
            {"kind": ev["kind"], "detail": ev["detail"], "t": ev["t"]}).encode())
    writer.add_metadata("exoconsole.config", {
        "config": json.dumps(row["config"]), "config_hash": row["config_hash"],
        "software_version": row["software_version"], "session_id": str(row["id"])})
    writer.finish()
    return buf.getvalue()


def deidentified(row: dict[str, Any], patient: dict[str, Any], legs: dict[str, np.ndarray],
                 events: list[dict[str, Any]]) -> bytes:
    """A zip for research: no name, code, free-text diagnosis, user ids or wall-clock dates.

    The subject is a one-way pseudonym (SHA-256 of clinic, patient id and profile creation
    time, 12 hex digits), stable across a patient's sessions so they can be grouped; the
    birth year becomes a 10-year age band at the session; times are relative to the start.
    """
    profile = dict(patient["profile"])
    for key in ("name", "code", "diagnosis"):
        profile.pop(key, None)
    year = profile.pop("birth_year", None)
    started = row.get("started_at") or row["created_at"]
    if year is not None:
        import datetime as _dt
        age = _dt.datetime.fromtimestamp(started, _dt.UTC).year - int(year)
        profile["age_band"] = f"{(age // 10) * 10}-{(age // 10) * 10 + 9}"
    subject = hashlib.sha256(f"{patient['clinic_id']}:{patient['id']}:"
                             f"{patient['created_at']}".encode()).hexdigest()[:12]
    meta = {"subject": subject, "profile": profile, "config": row["config"],
            "config_hash": row["config_hash"], "software_version": row["software_version"],
            "status": row["status"], "fault": row["fault"], "stop_category": row["stop_category"],
            "skipped_periods": row["skipped_periods"], "metrics": row["metrics"],
            "pain_score": row["pain_score"], "comfort_score": row["comfort_score"]}
    ev = [{"t": e["t"], "after_start_s": e["at"] - started, "kind": e["kind"],
           "detail": e["detail"]} for e in events]
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("README.txt", "De-identified exoconsole session: session.json (profile "
                   "without name/code/diagnosis text, configuration, metrics), events.json "
                   "(times relative to the start), samples.csv (clinical degrees, N·m).\n")
        z.writestr("session.json", json_bytes(meta))
        z.writestr("events.json", json_bytes(ev))
        z.writestr("samples.csv", to_csv(row, legs))
    return buf.getvalue()


def export(kind: str, row: dict[str, Any], patient: dict[str, Any],
           legs: dict[str, np.ndarray], events: list[dict[str, Any]]
           ) -> tuple[bytes, str, str]:
    if kind == "csv":
        return to_csv(row, legs), "text/csv", "csv"
    if kind == "mot":
        return to_mot(row, legs), "text/plain", "mot"
    if kind == "mcap":
        return to_mcap(row, legs, events), "application/octet-stream", "mcap"
    return deidentified(row, patient, legs, events), "application/zip", "zip"
